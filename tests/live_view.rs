//! The live view: a Foxglove WebSocket client connected during a demo firing receives the twin
//! and the measurement as recorded; a client that stops reading costs the bench nothing; the
//! shipped Foxglove layout plots channels and fields that exist.

use futures_util::{SinkExt, StreamExt};
use launchbench::can::Codec;
use launchbench::config;
use launchbench::live::{self, DemoPlan};
use launchbench::liveview::LiveView;
use launchbench::recorder::{self, Recorder, RecordingInfo, SessionStats};
use std::collections::{BTreeMap, HashMap};
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(port: u16) -> Ws {
    let mut req = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
    req.headers_mut()
        .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (ws, resp) = tokio_tungstenite::connect_async(req).await.expect("connects");
    assert_eq!(
        resp.headers()
            .get("sec-websocket-protocol")
            .map(|v| v.to_str().unwrap()),
        Some("foxglove.sdk.v1")
    );
    ws
}

/// Subscribes to every channel advertised on `topics` as they appear; collects the payloads
/// per topic until `until` resolves. With `stuck`, subscribes and then never reads again.
async fn client(
    port: u16,
    topics: &[&str],
    stuck: bool,
    done: tokio::sync::watch::Receiver<bool>,
) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut ws = connect(port).await;
    let mut by_sub: HashMap<u32, String> = HashMap::new();
    let mut got: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    let mut next_sub = 1u32;
    let mut done = done;
    loop {
        let msg = tokio::select! {
            m = ws.next() => m,
            _ = done.wait_for(|d| *d) => break,
        };
        let Some(Ok(msg)) = msg else { break };
        match msg {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    let mut subs = Vec::new();
                    for c in v["channels"].as_array().unwrap() {
                        let topic = c["topic"].as_str().unwrap();
                        if topics.contains(&topic) || topics.is_empty() {
                            by_sub.insert(next_sub, topic.to_string());
                            subs.push(serde_json::json!({"id": next_sub, "channelId": c["id"]}));
                            next_sub += 1;
                        }
                    }
                    if !subs.is_empty() {
                        let m = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(Message::Text(m.to_string().into())).await.unwrap();
                        if stuck {
                            // Never read again: the server's backlog for us fills and drops.
                            let _ = done.wait_for(|d| *d).await;
                            return got;
                        }
                    }
                }
            }
            Message::Binary(b) if b.first() == Some(&1) && b.len() >= 13 => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                if let Some(topic) = by_sub.get(&sub) {
                    got.entry(topic.clone()).or_default().push(b[13..].to_vec());
                }
            }
            _ => {}
        }
    }
    got
}

fn recorded(path: &std::path::Path, topic: &str) -> Vec<Vec<u8>> {
    let buf = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&buf)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == topic)
        .map(|m| m.data.to_vec())
        .collect()
}

#[test]
fn a_viewer_sees_what_is_recorded_and_a_stuck_one_costs_nothing() {
    let cfg = config::reference();
    let dir = std::env::temp_dir().join(format!("launchbench-live-{}", std::process::id()));
    let path = dir.join("demo.mcap");
    let info = RecordingInfo {
        config_name: "reference".into(),
        config_text: cfg.text.clone(),
        ..Default::default()
    };
    let rec = Recorder::create(&path, info, Codec::launcher(), 1 << 18, Duration::from_millis(100)).unwrap();
    let view = LiveView::start("127.0.0.1:0".parse().unwrap(), Codec::launcher(), 1 << 18).unwrap();
    let port = view.port();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (done_tx, done_rx) = tokio::sync::watch::channel(false);
    // (Channels are advertised with their first message; a one-off like /trials comes and goes
    // before a subscription can follow it.)
    const TOPICS: [&str; 4] = ["/twin", "/estimate/upper", "/can/CYL_PRESSURE", "/status"];
    let topics = TOPICS;
    let reader = rt.spawn(client(port, &TOPICS, false, done_rx.clone()));
    let stuck = rt.spawn(client(port, &[], true, done_rx));
    std::thread::sleep(Duration::from_millis(300));
    let plan = DemoPlan {
        firings: 1,
        fault: None,
        ..DemoPlan::default()
    };
    let (summary, _) = rt.block_on(live::demo(&cfg, Some(&rec), Some(&view), plan)).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let (sent, view_dropped) = (view.sent(), view.dropped());
    view.finish();
    let _ = done_tx.send(true);
    let got = rt.block_on(reader).unwrap();
    let _ = rt.block_on(stuck);
    rec.finish(SessionStats {
        frames_received: summary.frames_received,
        ..Default::default()
    })
    .unwrap();

    // The bench lost nothing and recorded everything, the stuck viewer notwithstanding.
    assert_eq!(summary.recorder_dropped, 0);
    let i = recorder::inspect(&path).unwrap();
    assert_eq!(i.channels["/can/raw"], summary.frames_received);
    assert_eq!(view_dropped, 0, "the view's own queue kept up");
    eprintln!(
        "live view: {sent} messages served; the reading client got {:?}",
        got.iter().map(|(k, v)| (k.clone(), v.len())).collect::<Vec<_>>()
    );
    // What the reader received is what was recorded: the same messages, in order (it may have
    // subscribed after the first few of a channel).
    for topic in topics {
        let live = got.get(topic).cloned().unwrap_or_default();
        let file = recorded(&path, topic);
        assert!(!live.is_empty(), "{topic}: nothing received");
        // Where the live stream sits in the recording (identical status messages repeat, so
        // look for the whole run, not the first match).
        let start = (0..file.len().saturating_sub(live.len()) + 1)
            .find(|&s| file[s..s + live.len()] == live[..])
            .unwrap_or_else(|| {
                panic!(
                    "{topic}: the {} live messages are not a run of the {} recorded",
                    live.len(),
                    file.len()
                )
            });
        assert!(
            file.len() - start - live.len() <= 5,
            "{topic}: the viewer missed the end ({} of {})",
            live.len(),
            file.len()
        );
    }
    assert!(got["/twin"].len() > 100 && got["/estimate/upper"].len() > 500);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_foxglove_layout_plots_channels_and_fields_that_exist() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/bench-configs/foxglove-layout.json"
    ))
    .unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).expect("the layout is JSON");
    let panels = layout["configById"].as_object().unwrap();
    // Every panel in the tree is configured, and every configured panel is in the tree.
    fn leaves(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Object(o) => {
                leaves(&o["first"], out);
                leaves(&o["second"], out);
            }
            _ => panic!("bad layout node {v}"),
        }
    }
    let mut tree = Vec::new();
    leaves(&layout["layout"], &mut tree);
    tree.sort();
    let mut ids: Vec<String> = panels.keys().cloned().collect();
    ids.sort();
    assert_eq!(tree, ids);
    let codec = Codec::launcher();
    let field_exists = |path: &str| {
        let (topic, field) = path.rsplit_once('.').unwrap();
        if let Some(msg) = topic.strip_prefix("/can/").filter(|m| *m != "raw" && *m != "sent") {
            return codec
                .messages()
                .iter()
                .any(|m| m.name == msg && m.signal(field).is_some());
        }
        recorder::schema(topic)["properties"].get(field).is_some()
    };
    let mut checked = 0;
    for (id, cfg) in panels {
        for p in cfg["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().unwrap();
            assert!(field_exists(path), "{id}: {path} is not a recorded field");
            checked += 1;
        }
        if let Some(topic) = cfg["topicPath"].as_str() {
            assert!(recorder::schema(topic).is_object(), "{id}: {topic}");
            assert!(["/flags", "/events", "/trials"].contains(&topic), "{id}: {topic}");
        }
    }
    assert!(checked >= 15, "{checked} plotted paths");
}
