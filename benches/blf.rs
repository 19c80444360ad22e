//! Reading a BLF log (python-can's layout: 128 KiB zlib containers): frames per second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use launchbench::can::{blf, Frame, TimedFrame};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    // Small under `cargo test` (the bench run once as a test), a real log's size otherwise.
    let n: u64 = if std::env::args().any(|a| a == "--bench") {
        1_000_000
    } else {
        1_000
    };
    let frames: Vec<(TimedFrame, u16)> = (0..n)
        .map(|i| {
            let f = Frame::data(0x100 + (i % 16) as u32, &(i * 2_654_435_761).to_le_bytes()).unwrap();
            (
                TimedFrame {
                    t_ns: 1_700_000_000_000_000_000 + i * 250_000,
                    frame: f,
                },
                1,
            )
        })
        .collect();
    let file = blf::write(&frames, 128 << 10, true);
    let mut g = c.benchmark_group("blf");
    g.throughput(Throughput::Elements(n));
    g.bench_function("read", |b| {
        b.iter(|| {
            let log = blf::read(black_box(&file)).unwrap();
            assert_eq!(log.frames.len() as u64, n);
            log
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
