//! MF4 bus logging: writing frames (streamed into data blocks, as `export` does) and reading
//! them back, frames per second on one core.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use launchbench::can::{mdf4, Frame, TimedFrame};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    // Small under `cargo test` (the bench run once as a test), a real log's size otherwise.
    let n: u64 = if std::env::args().any(|a| a == "--bench") {
        1_000_000
    } else {
        1_000
    };
    let frames: Vec<TimedFrame> = (0..n)
        .map(|i| TimedFrame {
            // The reference launcher's mix: 8-byte frames about 250 µs apart.
            t_ns: 1_700_000_000_000_000_000 + i * 246_305,
            frame: Frame::data(0x100 + (i % 16) as u32, &(i * 2_654_435_761).to_le_bytes()).unwrap(),
        })
        .collect();
    let mut g = c.benchmark_group("mdf4");
    g.throughput(Throughput::Elements(n));
    // Into memory (a file's cost is the kernel's copy on top).
    let mut buf = Vec::with_capacity(frames.len() * 32);
    g.bench_function("write", |b| {
        b.iter(|| {
            buf.clear();
            let mut w = mdf4::Writer::new(std::io::Cursor::new(std::mem::take(&mut buf)), frames[0].t_ns).unwrap();
            for f in &frames {
                w.frame(black_box(f), 1, false).unwrap();
            }
            buf = w.finish().unwrap().into_inner();
        })
    });
    let file = buf.clone();
    g.bench_function("read", |b| {
        b.iter(|| {
            let log = mdf4::read(black_box(&file)).unwrap();
            assert_eq!(log.frames.len() as u64, n);
            log
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
