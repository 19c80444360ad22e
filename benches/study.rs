//! Speed of the design studies (target: a 20 × 20 sweep of the plant in < 2 s on two cores).
//! `optimize` is timed by the command itself (it prints its run time).

use criterion::{criterion_group, criterion_main, Criterion};
use launchbench::config;
use launchbench::design::study::{self, Axis};
use launchbench::model::ModelKind;

fn sweeps(c: &mut Criterion) {
    let cfg = config::reference();
    let axes: Vec<Axis> = ["P0=0.22e6:0.581e6:20", "S=0.032:0.072:20"]
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10);
    g.bench_function("plant_20x20", |b| {
        b.iter(|| study::sweep(&cfg, &axes, ModelKind::Plant, false).unwrap())
    });
    g.finish();
}

criterion_group!(benches, sweeps);
criterion_main!(benches);
