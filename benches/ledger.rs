//! The ledger at a line's scale: 100 000 synthetic trials (10 000 campaigns of 10 trials over
//! 1 000 units, each trial with three measurements and one flag: `common::fill`) inserted one
//! transaction per trial, as a live session writes them (target ≥ 10 000 trials/s; three fills,
//! the median said), then `capability` and `yield` over all of them (target < 1 s each),
//! reading the rows as the CLI does.

mod common;

use common::{fill, full_scale, Rate, Write, TRIALS};
use criterion::{criterion_group, criterion_main, Criterion};
use launchbench::ledger::analysis::{self, GroupBy};
use launchbench::shell::ledger::{Ledger, TrialFilter};
use std::hint::black_box;
use std::time::Duration;

/// Measurements per trial.
const FIGURES: usize = 3;

/// 10 000 campaigns under `cargo bench`; under `cargo test --all-targets` (no `--bench`) a
/// hundred, so the test run checks the bench works without paying for the line's scale.
fn campaigns() -> usize {
    if full_scale() {
        10_000
    } else {
        100
    }
}

fn ledger(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("launchbench-bench-ledger-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("line.sqlite");
    let batched = fill(&path, campaigns(), FIGURES, Write::PerCampaign);
    let mut rates: Vec<Rate> = (0..3)
        .map(|_| fill(&path, campaigns(), FIGURES, Write::PerTrial))
        .collect();
    rates.sort_by(|a, b| a.wall.total_cmp(&b.wall));
    println!(
        "ledger: {} trials inserted, one transaction each: {:.0} trials/s (median of {:.0}, {:.0}, {:.0}; per CPU second {:.0}); a campaign's in one: {:.0} trials/s",
        campaigns() * TRIALS as usize,
        rates[1].wall,
        rates[0].wall,
        rates[1].wall,
        rates[2].wall,
        rates[1].cpu,
        batched.wall,
    );
    let l = Ledger::open_existing(&path).unwrap();
    let mut g = c.benchmark_group("ledger_100k_trials");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("capability", |b| {
        b.iter(|| black_box(l.capability(&TrialFilter::default()).unwrap()))
    });
    // The dashboard's way: every trial and measurement read whole, then grouped.
    g.bench_function("capability_from_rows", |b| {
        b.iter(|| {
            let f = TrialFilter::default();
            black_box(analysis::capability(
                &l.measurements(&f).unwrap(),
                &l.trials(&f).unwrap(),
            ))
        })
    });
    g.bench_function("yield_by_plan", |b| {
        b.iter(|| black_box(analysis::first_pass_yield(&l.sessions(None).unwrap(), GroupBy::Plan)))
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, ledger);
criterion_main!(benches);
