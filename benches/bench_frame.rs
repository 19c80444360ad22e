//! Per-frame cost of the bench core (decode, estimate, twin comparison, monitor, queue for the
//! recorder) and replay throughput. Frames come from a lock-step session of the virtual launcher
//! (one nominal firing), so the mix is the real one: 4 kHz of sensor frames plus state and ambient.
//!
//! Prints the median and p99.9 of the per-frame time, and the replay rate. Timing each frame with
//! `Instant` adds about 20–40 ns, so the figures are upper bounds.

use launchbench::bench::{Bench, Record};
use launchbench::can::TimedFrame;
use launchbench::config;
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;
use launchbench::shell::liveview::{Capacity, LiveView};
use launchbench::shell::recorder::{Recorder, RecordingInfo};
use std::time::{Duration, Instant};

fn main() {
    let cfg = config::reference();
    let mut s = Lockstep::new(
        &cfg,
        LauncherOptions {
            auto_fire_s: Some(0.6),
            ..Default::default()
        },
    );
    s.run_until(2_000_000_000);
    let frames: Vec<TimedFrame> = s
        .records
        .iter()
        .filter_map(|r| if let Record::Raw(f) = r { Some(*f) } else { None })
        .collect();
    println!("{} frames from a lock-step session (one firing)", frames.len());

    // Per frame, with a recorder behind the queue (as in a live run); then with the live view
    // too, a Foxglove client connected that subscribed to everything and stopped reading.
    let (mut records, mut send) = (Vec::with_capacity(64), Vec::with_capacity(8));
    let mut per_frame = |view: Option<&LiveView>| {
        let path = std::env::temp_dir().join(format!("launchbench-bench-{}.mcap", std::process::id()));
        let rec = Recorder::create(
            &path,
            RecordingInfo::default(),
            launchbench::protocol::codec().clone(),
            1 << 20,
            Duration::from_millis(100),
        )
        .unwrap();
        let mut times = Vec::with_capacity(frames.len() * 3);
        for round in 0..3 {
            let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
            for f in &frames {
                let t0 = Instant::now();
                bench.on_frame(f, &mut records, &mut send);
                if let Some(v) = view {
                    records.iter().for_each(|r| v.push(r));
                }
                for r in records.drain(..) {
                    rec.push(r);
                }
                let dt = t0.elapsed();
                send.clear();
                if round > 0 {
                    times.push(dt.as_nanos() as u64);
                }
            }
            assert_eq!(bench.trials().len(), 1);
        }
        let dropped = rec.dropped();
        rec.finish(Default::default()).unwrap();
        let _ = std::fs::remove_file(&path);
        times.sort_unstable();
        let q = |p: f64| times[((times.len() as f64 - 1.0) * p) as usize];
        (q(0.5), q(0.99), q(0.999), q(1.0), dropped)
    };
    let (m, p99, p999, max, dropped) = per_frame(None);
    println!(
        "per frame (with recorder queue): median {m} ns, p99 {p99} ns, p99.9 {p999} ns, max {max} ns; recorder dropped {dropped}"
    );
    let capacity = Capacity {
        queue: 1 << 20,
        ..Default::default()
    };
    let view = LiveView::start(
        "127.0.0.1:0".parse().unwrap(),
        launchbench::protocol::codec().clone(),
        capacity,
    )
    .unwrap();
    stuck_client(view.port());
    // A first pass creates (and advertises) the channels; the client subscribes and goes quiet.
    per_frame(Some(&view));
    std::thread::sleep(Duration::from_millis(2000));
    let (m, p99, p999, max, dropped) = per_frame(Some(&view));
    let s = view.finish();
    println!(
        "per frame (recorder queue + live view, a stuck client subscribed to everything): median {m} ns, p99 {p99} ns, p99.9 {p999} ns, max {max} ns; recorder dropped {dropped}, live view queue dropped {}, {} messages; the stuck viewer: {:?}",
        s.queue_dropped,
        s.messages,
        s.viewers
    );

    // Replay throughput: the core alone over the recorded frames.
    let n_rounds = 10;
    let t0 = Instant::now();
    for _ in 0..n_rounds {
        let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
        for f in &frames {
            bench.on_frame(f, &mut records, &mut send);
            records.clear();
            send.clear();
        }
    }
    let rate = (n_rounds * frames.len()) as f64 / t0.elapsed().as_secs_f64();
    println!(
        "replay through the core: {:.0} frames/s ({:.0}x real time at this session's rate)",
        rate,
        rate / (frames.len() as f64 / 2.0)
    );
}

/// A Foxglove client that subscribes to every channel it is told of and never reads again.
fn stuck_client(port: u16) {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::{client::IntoClientRequest, Message};
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let mut req = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
            req.headers_mut()
                .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
            let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
            let _ = ready_tx.send(());
            let mut id = 0u32;
            // Read only advertisements (they come first) for a moment, subscribing to all; then stop.
            let until = tokio::time::Instant::now() + Duration::from_millis(1500);
            while let Ok(Some(Ok(msg))) = tokio::time::timeout_at(until, ws.next()).await {
                if let Message::Text(t) = msg {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if v["op"] == "advertise" {
                        let subs: Vec<_> = v["channels"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|c| {
                                id += 1;
                                serde_json::json!({"id": id, "channelId": c["id"]})
                            })
                            .collect();
                        let m = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(Message::Text(m.to_string().into())).await.unwrap();
                    }
                }
            }
            std::future::pending::<()>().await;
        });
    });
    ready_rx.recv().unwrap();
}
