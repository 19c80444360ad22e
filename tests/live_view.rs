//! The live view: Foxglove WebSocket clients connected during a demo firing. One that reads
//! receives exactly what is recorded on its channels; one that stops reading loses messages,
//! and the view counts them exactly, while the bench and the recording lose nothing. The
//! shipped Foxglove layout plots channels and fields that exist.

mod common;

use futures_util::{SinkExt, StreamExt};
use launchbench::config;
use launchbench::shell::demo::{self, DemoPlan};
use launchbench::shell::live::RunSummary;
use launchbench::shell::liveview::{Capacity, LiveView, ViewerStats};
use launchbench::shell::recorder::{Recorder, RecordingInfo, SessionStats};
use launchbench::topics;
use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(port: u16, offer: &str) -> Result<Ws, tokio_tungstenite::tungstenite::Error> {
    let mut req = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
    if !offer.is_empty() {
        req.headers_mut()
            .insert("sec-websocket-protocol", offer.parse().unwrap());
    }
    // A small receive buffer, as over a slow link: a client that stops reading soon stops the
    // server's writes (loopback would otherwise buffer megabytes).
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(64 << 10).unwrap();
    let tcp = socket.connect(([127, 0, 0, 1], port).into()).await.unwrap();
    let (ws, resp) = tokio_tungstenite::client_async(req, tokio_tungstenite::MaybeTlsStream::Plain(tcp)).await?;
    assert_eq!(
        resp.headers()
            .get("sec-websocket-protocol")
            .map(|v| v.to_str().unwrap()),
        Some("foxglove.sdk.v1"),
        "the newest subprotocol offered is chosen"
    );
    Ok(ws)
}

/// A subscription to every channel an `advertise` message offers.
fn subscribe_all(advertise: &serde_json::Value) -> Message {
    let subs: Vec<_> = advertise["channels"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(i, c)| serde_json::json!({"id": i, "channelId": c["id"]}))
        .collect();
    let m = serde_json::json!({"op": "subscribe", "subscriptions": subs});
    Message::Text(m.to_string().into())
}

fn local_addr(ws: &Ws) -> SocketAddr {
    match ws.get_ref() {
        tokio_tungstenite::MaybeTlsStream::Plain(s) => s.local_addr().unwrap(),
        _ => unreachable!("plain ws://"),
    }
}

/// What a client saw: payloads per topic, its own address, and the status messages.
#[derive(Default, Debug)]
struct Seen {
    addr: Option<SocketAddr>,
    by_topic: BTreeMap<String, Vec<Vec<u8>>>,
    statuses: Vec<String>,
}

impl Seen {
    fn messages(&self) -> u64 {
        self.by_topic.values().map(|v| v.len() as u64).sum()
    }
}

/// Subscribes to the advertised channels on `topics` (all, if empty) and reads until the server
/// closes. With `stuck`, it stops reading once subscribed and resumes only when `resume` fires.
async fn client(port: u16, topics: &[&str], stuck: bool, resume: tokio::sync::watch::Receiver<bool>) -> Seen {
    let mut ws = connect(port, "foxglove.websocket.v1, foxglove.sdk.v1")
        .await
        .expect("connects");
    let mut seen = Seen {
        addr: Some(local_addr(&ws)),
        ..Default::default()
    };
    let mut by_sub: HashMap<u32, String> = HashMap::new();
    let mut resume = resume;
    while let Some(Ok(msg)) = ws.next().await {
        match msg {
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "status" {
                    seen.statuses.push(v["message"].as_str().unwrap().to_string());
                }
                if v["op"] == "advertise" {
                    let mut subs = Vec::new();
                    for c in v["channels"].as_array().unwrap() {
                        let topic = c["topic"].as_str().unwrap();
                        if topics.contains(&topic) || topics.is_empty() {
                            let id = by_sub.len() as u32 + 1;
                            by_sub.insert(id, topic.to_string());
                            subs.push(serde_json::json!({"id": id, "channelId": c["id"]}));
                        }
                    }
                    if !subs.is_empty() {
                        let m = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(Message::Text(m.to_string().into())).await.unwrap();
                        if stuck {
                            // Stop reading: the socket's buffers fill, then the view's outbox.
                            let _ = resume.wait_for(|d| *d).await;
                        }
                    }
                }
            }
            Message::Binary(b) if b.first() == Some(&1) && b.len() >= 13 => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let topic = by_sub.get(&sub).expect("data only on our subscriptions");
                seen.by_topic.entry(topic.clone()).or_default().push(b[13..].to_vec());
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    seen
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

/// Whether `part` is `whole` with some messages left out (order kept).
fn is_subsequence(part: &[Vec<u8>], whole: &[Vec<u8>]) -> bool {
    let mut it = whole.iter();
    part.iter().all(|p| it.any(|w| w == p))
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// One nominal demo firing on the in-process bus, recorded by `rec` and served by `view`.
fn one_firing(rt: &tokio::runtime::Runtime, cfg: &config::BenchConfig, rec: &Recorder, view: &LiveView) -> RunSummary {
    let plan = DemoPlan {
        firings: 1,
        fault: None,
        ..DemoPlan::default()
    };
    rt.block_on(demo::demo(cfg, Some(rec), Some(view), plan)).unwrap().0
}

fn finish_recording(rec: Recorder, summary: &RunSummary) {
    rec.finish(SessionStats {
        frames_received: summary.frames_received,
        ..Default::default()
    })
    .unwrap();
}

/// The demos run in real time against a launcher on a thread of its own: two at once on a
/// two-core machine would starve each other's launcher.
static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn a_viewer_sees_what_is_recorded_and_a_stuck_one_loses_only_its_own_counted_messages() {
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config::reference();
    let dir = common::scratch("live");
    let path = dir.join("demo.mcap");
    let info = RecordingInfo {
        config_name: "reference".into(),
        config_text: cfg.text.clone(),
        ..Default::default()
    };
    let rec = Recorder::create(
        &path,
        info,
        launchbench::protocol::codec().clone(),
        1 << 18,
        Duration::from_millis(100),
    )
    .unwrap();
    // A small backlog per viewer, so that the stuck one overflows within one firing.
    let capacity = Capacity {
        viewer_backlog: 256,
        drain: Duration::from_secs(5),
        ..Default::default()
    };
    let view = LiveView::start(
        "127.0.0.1:0".parse().unwrap(),
        launchbench::protocol::codec().clone(),
        capacity,
    )
    .unwrap();
    let port = view.port();
    let rt = runtime();
    let (resume_tx, resume_rx) = tokio::sync::watch::channel(false);
    // Every channel is advertised from the start, one-off ones (/trials) included.
    const TOPICS: [&str; 6] = [
        "/twin",
        "/estimate/upper",
        "/can/CYL_PRESSURE",
        "/status",
        "/trials",
        "/events",
    ];
    let reader = rt.spawn(client(port, &TOPICS, false, resume_rx.clone()));
    let stuck = rt.spawn(client(port, &[], true, resume_rx));
    let t0 = std::time::Instant::now();
    while view.stats().viewers.len() < 2 {
        assert!(t0.elapsed() < Duration::from_secs(10), "the clients did not connect");
        std::thread::sleep(Duration::from_millis(20));
    }
    // (Their subscriptions follow the greeting within a few milliseconds.)
    std::thread::sleep(Duration::from_millis(300));
    let summary = one_firing(&rt, &cfg, &rec, &view);
    let _ = resume_tx.send(true);
    let stats = view.finish();
    let got = rt.block_on(reader).unwrap();
    let late = rt.block_on(stuck).unwrap();
    finish_recording(rec, &summary);
    eprintln!("{stats:#?}");
    let account = |seen: &Seen| -> ViewerStats {
        stats
            .viewers
            .iter()
            .find(|v| Some(v.addr) == seen.addr)
            .cloned()
            .expect("the view accounts for every viewer")
    };
    let (reader_account, stuck_account) = (account(&got), account(&late));

    // The bench lost nothing and recorded everything, the stuck viewer notwithstanding.
    assert_eq!(summary.recorder_dropped, 0);
    assert_eq!(stats.queue_dropped, 0, "the view's own queue kept up");
    let i = launchbench::shell::inspect::inspect(&path).unwrap();
    assert_eq!(i.channels["/can/raw"], summary.frames_received);

    // The reader, subscribed before the firing, received every recorded message of its
    // channels, byte for byte and in order; the view's account says so too.
    for topic in TOPICS {
        let live = got.by_topic.get(topic).cloned().unwrap_or_default();
        let file = recorded(&path, topic);
        assert!(!file.is_empty(), "{topic}: nothing recorded");
        assert!(
            live == file,
            "{topic}: {} live messages, {} recorded, or not the same",
            live.len(),
            file.len()
        );
    }
    assert_eq!(reader_account.lost, 0);
    assert_eq!(reader_account.sent, got.messages());
    assert_eq!(reader_account.offered, reader_account.sent);
    assert!(got.statuses.is_empty(), "{:?}", got.statuses);

    // The stuck one lost messages, exactly as many as counted: everything sent to it arrived,
    // the rest is its loss, and what it got is the recording with gaps.
    assert!(stuck_account.lost > 0, "{stuck_account:?}");
    assert_eq!(stuck_account.offered, stuck_account.sent + stuck_account.lost);
    assert_eq!(stuck_account.queued, 0);
    assert_eq!(late.messages(), stuck_account.sent, "received = sent");
    for (topic, live) in &late.by_topic {
        assert!(
            is_subsequence(live, &recorded(&path, topic)),
            "{topic}: not the recording with gaps"
        );
    }
    assert!(
        late.statuses.iter().any(|s| s.contains("reads too slowly")),
        "the stuck viewer is told: {:?}",
        late.statuses
    );
    assert!(stats.viewers_lost() == stuck_account.lost);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Viewers that come and go mid-firing (cut off without a goodbye) and one that sends nonsense:
/// the bench and the recording lose nothing, the nonsense is answered, and every viewer's
/// account adds up.
#[test]
fn viewers_that_come_and_go_or_misbehave_cost_nothing() {
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = config::reference();
    let dir = common::scratch("live-churn");
    let path = dir.join("demo.mcap");
    let rec = Recorder::create(
        &path,
        RecordingInfo::default(),
        launchbench::protocol::codec().clone(),
        1 << 18,
        Duration::from_millis(100),
    )
    .unwrap();
    let view = LiveView::start(
        "127.0.0.1:0".parse().unwrap(),
        launchbench::protocol::codec().clone(),
        Capacity::default(),
    )
    .unwrap();
    let port = view.port();
    let rt = runtime();
    const COMERS: usize = 20;
    let churn = rt.spawn(async move {
        for _ in 0..COMERS {
            let mut ws = connect(port, "foxglove.sdk.v1").await.unwrap();
            let mut data = 0;
            while let Some(Ok(m)) = ws.next().await {
                match m {
                    Message::Text(t) if t.contains("\"advertise\"") => {
                        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                        ws.send(subscribe_all(&v)).await.unwrap();
                    }
                    Message::Binary(_) => {
                        data += 1;
                        if data == 200 {
                            break;
                        }
                    }
                    _ => {}
                }
            }
            drop(ws); // cut off: no close handshake
        }
    });
    let rude = rt.spawn(async move {
        let mut ws = connect(port, "foxglove.sdk.v1").await.unwrap();
        for junk in [
            "{",
            r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":4096}]}"#,
            r#"{"op":"getParameters","parameterNames":[]}"#,
        ] {
            ws.send(Message::Text(junk.into())).await.unwrap();
        }
        ws.send(Message::Binary(vec![2, 0, 0, 0, 0].into())).await.unwrap();
        let mut statuses = 0;
        while let Some(Ok(m)) = ws.next().await {
            if let Message::Text(t) = m {
                if t.contains("\"status\"") {
                    statuses += 1;
                }
            }
        }
        statuses
    });
    std::thread::sleep(Duration::from_millis(200));
    let summary = one_firing(&rt, &cfg, &rec, &view);
    rt.block_on(churn).unwrap();
    let stats = view.finish();
    let statuses = rt.block_on(rude).unwrap();
    finish_recording(rec, &summary);
    assert_eq!(summary.recorder_dropped, 0);
    assert_eq!(stats.queue_dropped, 0);
    assert_eq!(
        launchbench::shell::inspect::inspect(&path).unwrap().channels["/can/raw"],
        summary.frames_received
    );
    assert_eq!(
        statuses, 3,
        "each piece of nonsense is answered (a binary message is ignored)"
    );
    assert_eq!(stats.viewers.len(), COMERS + 1);
    for v in &stats.viewers {
        assert_eq!(v.queued, 0, "{v:?}");
        assert_eq!(v.offered, v.sent + v.lost, "{v:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_client_that_does_not_speak_the_foxglove_protocol_is_turned_away() {
    let view = LiveView::start(
        "127.0.0.1:0".parse().unwrap(),
        launchbench::protocol::codec().clone(),
        Capacity::default(),
    )
    .unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    for offer in ["", "chat"] {
        match rt.block_on(connect(view.port(), offer)) {
            Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                assert_eq!(resp.status(), 400);
                let body = String::from_utf8(resp.body().clone().unwrap_or_default()).unwrap();
                assert!(body.contains("foxglove.sdk.v1"), "{body}");
            }
            other => panic!("offering {offer:?}: {:?}", other.map(|_| ())),
        }
    }
    // And it is not counted as a viewer.
    assert!(view.finish().viewers.is_empty());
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
    let codec = launchbench::protocol::codec().clone();
    let field_exists = |path: &str| {
        let (topic, field) = path.rsplit_once('.').unwrap();
        if let Some(msg) = topic.strip_prefix("/can/").filter(|m| *m != "raw" && *m != "sent") {
            return codec
                .messages()
                .iter()
                .any(|m| m.name == msg && m.signal(field).is_some());
        }
        topics::schema(topic)["properties"].get(field).is_some()
    };
    let mut checked = 0;
    for (id, cfg) in panels {
        for p in cfg["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().unwrap();
            assert!(field_exists(path), "{id}: {path} is not a recorded field");
            checked += 1;
        }
        if let Some(topic) = cfg["topicPath"].as_str() {
            assert!(topics::schema(topic).is_object(), "{id}: {topic}");
            assert!(["/flags", "/events", "/trials"].contains(&topic), "{id}: {topic}");
        }
    }
    assert!(checked >= 15, "{checked} plotted paths");
}

/// This process's resident memory now, in bytes (Linux).
fn rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap();
    kb * 1024
}

/// `clients` viewers try to connect; those let in subscribe to every channel and never read
/// again, while the view is fed frames as fast as it takes them. Returns the viewers let in,
/// those turned away (with the reason given), the view's account and the growth of this
/// process's resident memory while they were stuck.
fn stuck_viewers(
    clients: usize,
    capacity: Capacity,
) -> (usize, Vec<String>, launchbench::shell::liveview::LiveViewStats, u64) {
    let codec = launchbench::protocol::codec().clone();
    let view = LiveView::start("127.0.0.1:0".parse().unwrap(), codec.clone(), capacity).unwrap();
    let port = view.port();
    let rt = runtime();
    let before = rss_bytes();
    let outcomes = rt.block_on(async move {
        let tries = (0..clients).map(|_| async move {
            let mut ws = match connect(port, "foxglove.sdk.v1").await {
                Ok(ws) => ws,
                Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                    let body = String::from_utf8(resp.body().clone().unwrap_or_default()).unwrap();
                    return Err(format!("{} {body}", resp.status().as_u16()));
                }
                Err(e) => return Err(e.to_string()),
            };
            while let Some(Ok(m)) = ws.next().await {
                if let Message::Text(t) = m {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if v["op"] == "advertise" {
                        ws.send(subscribe_all(&v)).await.unwrap();
                        // Subscribed to everything, and never reads again.
                        return Ok(ws);
                    }
                }
            }
            Err("closed before the channels were advertised".into())
        });
        futures_util::future::join_all(tries).await
    });
    let mut held = Vec::new();
    let mut refused = Vec::new();
    for o in outcomes {
        match o {
            Ok(ws) => held.push(ws),
            Err(why) => refused.push(why),
        }
    }
    // Let the subscriptions arrive.
    std::thread::sleep(Duration::from_millis(300));
    let encoder = codec.message_by_name("UPPER_ENCODER").map_or(0x110, |m| m.id);
    let pushed = 400_000u64;
    for i in 0..pushed {
        let frame = launchbench::can::Frame::data(encoder, &i.to_le_bytes()).unwrap();
        view.push(&launchbench::bench::Record::Raw(launchbench::can::TimedFrame {
            t_ns: i * 250_000,
            frame,
        }));
        if i % 4096 == 0 {
            // No faster than the feeder: the view's own queue is not what is measured here.
            while view.stats().messages < i {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
    // Until the feeder has turned every record into its messages (raw and decoded).
    let mut last = u64::MAX;
    while view.stats().messages != last {
        last = view.stats().messages;
        std::thread::sleep(Duration::from_millis(100));
    }
    let grown = rss_bytes().saturating_sub(before);
    let stats = view.stats();
    drop(held);
    let _ = view.finish();
    (stats.viewers.len(), refused, stats, grown)
}

#[test]
fn three_hundred_viewers_that_never_read_are_bounded_in_number_and_memory() {
    // Alone: the memory measured is this test's.
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let capacity = Capacity::default();
    let (admitted, refused, stats, grown) = stuck_viewers(300, capacity);
    eprintln!(
        "300 stuck viewers: {admitted} served, {} turned away; memory grew {:.1} MB; {} messages, {} lost by the viewers",
        refused.len(),
        grown as f64 / 1e6,
        stats.messages,
        stats.viewers_lost()
    );
    assert_eq!(admitted, launchbench::shell::liveview::DEFAULT_MAX_VIEWERS);
    assert_eq!(refused.len(), 300 - admitted);
    assert!(
        refused
            .iter()
            .all(|r| r.starts_with("503") && r.contains("8 viewers are connected")),
        "{:?}",
        refused.first()
    );
    // Each stuck viewer lost what its outbox could not hold, counted; the view kept no more
    // than its bound (8 × 4 MiB) and its own few MB.
    assert_eq!(stats.queue_dropped, 0);
    for v in &stats.viewers {
        assert!(v.lost > 0, "{v:?}");
        assert_eq!(v.offered, v.sent + v.lost + v.queued, "{v:?}");
    }
    let bound = (admitted * capacity.viewer_bytes) as u64 + (64 << 20);
    assert!(grown < bound, "memory grew {grown} bytes, bound {bound}");
}
