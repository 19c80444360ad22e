//! Cost of one `power` firing (a nominal lock-step firing on the reference: at rest, charged,
//! armed, fired, judged; only flags and the trial kept) and of a parallel batch, as firings per
//! minute (target: ≥ 10 000 a minute on two cores).

use criterion::{criterion_group, criterion_main, Criterion};
use launchbench::config;
use launchbench::power::{run_firing, FaultFamily, PowerPlan, Scenario, Timeline, Variation};
use std::hint::black_box;
use std::time::Instant;

fn firings(c: &mut Criterion) {
    let cfg = config::reference();
    let variation = Variation::around(&cfg);
    let mut index = 0u64;
    c.bench_function("power_firing_nominal", |b| {
        b.iter(|| {
            index += 1;
            let s = Scenario::sample(1, index, &variation, Timeline::default(), None);
            black_box(run_firing(&cfg, &s))
        })
    });
    c.bench_function("power_firing_friction_400n", |b| {
        b.iter(|| {
            index += 1;
            let s = Scenario::sample(
                1,
                index,
                &variation,
                Timeline::default(),
                Some((FaultFamily::Friction, 400.0)),
            );
            black_box(run_firing(&cfg, &s))
        })
    });
    // A whole run on every thread rayon has: the rate `power` itself reaches.
    let plan = PowerPlan {
        seed: 1,
        nominal_firings: 1000,
        firings_per_point: 100,
        faults: vec![
            (FaultFamily::Efficiency, vec![1.0, 0.97, 0.9]),
            (FaultFamily::Leak, vec![0.0, 0.05]),
        ],
        variation,
        timeline: Timeline::default(),
    };
    let mut rates = Vec::new();
    for _ in 0..3 {
        let t0 = Instant::now();
        let r = launchbench::shell::power::run(&cfg, &plan, "tubes");
        rates.push(r.timing.firings as f64 / t0.elapsed().as_secs_f64() * 60.0);
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "power run: {} firings on {} threads, median {:.0} firings/min (runs: {:.0?})",
        plan.jobs().len(),
        rayon::current_num_threads(),
        rates[1],
        rates
    );
}

criterion_group!(benches, firings);
criterion_main!(benches);
