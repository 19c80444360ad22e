//! Per-frame cost of the bench core (decode, estimate, twin comparison, monitor, queue for the
//! recorder) and replay throughput. Frames come from a lock-step session of the virtual launcher
//! (one nominal firing), so the mix is the real one: 4 kHz of sensor frames plus state and ambient.
//!
//! Prints the median and p99.9 of the per-frame time, and the replay rate. Timing each frame with
//! `Instant` adds about 20–40 ns, so the figures are upper bounds.

use launchbench::bench::core::{Bench, Record};
use launchbench::can::{Codec, TimedFrame};
use launchbench::config;
use launchbench::launcher::LauncherOptions;
use launchbench::live::Lockstep;
use launchbench::recorder::{Recorder, RecordingInfo};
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

    // Per frame, with a recorder behind the queue (as in a live run).
    let path = std::env::temp_dir().join(format!("launchbench-bench-{}.mcap", std::process::id()));
    let rec = Recorder::create(
        &path,
        RecordingInfo::default(),
        Codec::launcher(),
        1 << 20,
        Duration::from_millis(100),
    )
    .unwrap();
    let mut times = Vec::with_capacity(frames.len() * 3);
    let (mut records, mut send) = (Vec::with_capacity(64), Vec::with_capacity(8));
    for round in 0..3 {
        let mut bench = Bench::new(cfg.clone(), Codec::launcher(), None);
        for f in &frames {
            let t0 = Instant::now();
            bench.on_frame(f, &mut records, &mut send);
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
    println!(
        "per frame (with recorder queue): median {} ns, p99 {} ns, p99.9 {} ns, max {} ns; recorder dropped {dropped}",
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    );

    // Replay throughput: the core alone over the recorded frames.
    let n_rounds = 10;
    let t0 = Instant::now();
    for _ in 0..n_rounds {
        let mut bench = Bench::new(cfg.clone(), Codec::launcher(), None);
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
