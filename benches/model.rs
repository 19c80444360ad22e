//! Speed of one full launch of each model (target: twin < 100 µs, plant < 1 ms, median).

use criterion::{criterion_group, criterion_main, Criterion};
use launchbench::config;
use launchbench::model::{self, ModelKind};
use std::hint::black_box;

fn launches(c: &mut Criterion) {
    let cfg = config::reference();
    c.bench_function("twin_launch", |b| {
        b.iter(|| model::simulate(ModelKind::Twin, black_box(&cfg.launcher), &cfg.solver, &mut ()).unwrap())
    });
    c.bench_function("plant_launch", |b| {
        b.iter(|| model::simulate(ModelKind::Plant, black_box(&cfg.launcher), &cfg.solver, &mut ()).unwrap())
    });
}

criterion_group!(benches, launches);
criterion_main!(benches);
