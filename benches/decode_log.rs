//! `launchbench decode`'s path: a candump log line parsed, decoded through the DBC and printed
//! as a JSON line (target: at least 3 M frames/s). The log is a virtual launcher's firing in lock
//! step, as candump would have written it.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use launchbench::can::candump::{self, LogWriter};
use launchbench::can::text::FrameText;
use launchbench::lockstep::Lockstep;
use std::hint::black_box;

fn log_lines() -> Vec<u8> {
    let cfg = launchbench::config::reference();
    let opts = launchbench::launcher::LauncherOptions {
        auto_fire_s: Some(0.5),
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    s.run_until(2_000_000_000);
    let mut buf = Vec::new();
    let mut w = LogWriter::new(&mut buf, "vcan0");
    for r in &s.records {
        if let launchbench::bench::Record::Raw(f) = r {
            w.write(&launchbench::can::TimedFrame {
                t_ns: f.t_ns + 1_765_000_000_000_000_000,
                frame: f.frame,
            })
            .unwrap();
        }
    }
    buf
}

fn decode_log(c: &mut Criterion) {
    let log = log_lines();
    let lines: Vec<&str> = std::str::from_utf8(&log).unwrap().lines().collect();
    let codec = launchbench::protocol::codec().clone();
    let text = FrameText::new(&codec);
    let mut values = Vec::with_capacity(8);
    let mut out = Vec::with_capacity(1 << 20);
    let mut g = c.benchmark_group("decode_log");
    g.throughput(Throughput::Elements(lines.len() as u64));
    g.bench_function("json_lines", |b| {
        b.iter(|| {
            out.clear();
            for line in &lines {
                let (tf, _) = candump::parse_line(black_box(line)).unwrap();
                if let Ok(m) = codec.decode_frame(&tf.frame, &mut values) {
                    text.json(&mut out, tf.t_ns, m, &values);
                }
            }
            out.len()
        })
    });
    g.bench_function("text_lines", |b| {
        b.iter(|| {
            out.clear();
            for line in &lines {
                let (tf, _) = candump::parse_line(black_box(line)).unwrap();
                if let Ok(m) = codec.decode_frame(&tf.frame, &mut values) {
                    text.text(&mut out, tf.t_ns, m, &values);
                }
            }
            out.len()
        })
    });
    g.finish();
}

criterion_group!(benches, decode_log);
criterion_main!(benches);
