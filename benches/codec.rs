//! Decoding one frame into signals (target: < 100 ns median).

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn decode(c: &mut Criterion) {
    let codec = launchbench::protocol::codec().clone();
    let mut out = Vec::with_capacity(8);
    let enc = codec.message(0x110).unwrap().encode(&[1.2345, 7.0]);
    c.bench_function("decode_upper_encoder", |b| {
        b.iter(|| {
            codec
                .decode_into(black_box(0x110), black_box(&enc), &mut out)
                .map(|m| m.id)
        })
    });
    let pressure = codec.message(0x101).unwrap().encode(&[451_000.0, 25.0, 3.0]);
    c.bench_function("decode_cyl_pressure", |b| {
        b.iter(|| {
            codec
                .decode_into(black_box(0x101), black_box(&pressure), &mut out)
                .map(|m| m.id)
        })
    });
    let ambient = codec.message(0x102).unwrap().encode(&[101_325.0, 20.0, 3.0]);
    c.bench_function("decode_ambient_motorola", |b| {
        b.iter(|| {
            codec
                .decode_into(black_box(0x102), black_box(&ambient), &mut out)
                .map(|m| m.id)
        })
    });
}

criterion_group!(benches, decode);
criterion_main!(benches);
