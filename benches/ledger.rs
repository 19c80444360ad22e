//! The ledger at a line's scale: 100 000 synthetic trials (10 000 campaigns of 10 trials over
//! 1 000 units, each trial with three measurements and one flag) inserted one transaction per
//! trial, as a live session writes them (target ≥ 10 000 trials/s), then `capability` and
//! `yield` over all of them (target < 1 s each), reading the rows as the CLI does.

use criterion::{criterion_group, criterion_main, Criterion};
use launchbench::ledger::analysis::{self, GroupBy};
use launchbench::ledger::{FlagRow, Identity, LedgerRows, MeasurementRow, SessionStart, TrialRow};
use launchbench::shell::ledger::{Ledger, TrialFilter};
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

const TRIALS: usize = 10;

/// 10 000 campaigns under `cargo bench`; under `cargo test --all-targets` (no `--bench`) a
/// hundred, so the test run checks the bench works without paying for the line's scale.
fn campaigns() -> usize {
    if std::env::args().any(|a| a == "--bench") {
        10_000
    } else {
        100
    }
}

fn rows(key: &str, unit: &str, idx: i64, x: f64) -> LedgerRows {
    let m = |name: &str, value: f64, lo: f64, hi: f64| MeasurementRow {
        session: key.into(),
        trial: idx,
        name: name.into(),
        value,
        uncertainty: Some(0.01),
        unit: "m/s".into(),
        low: Some(lo),
        high: Some(hi),
        pass: (lo..=hi).contains(&value),
    };
    LedgerRows {
        trials: vec![TrialRow {
            session: key.into(),
            idx,
            unit: Some(unit.into()),
            label: format!("20 kg at {} kPa", 400 + 20 * (idx % 3)),
            uav_mass_kg: 20.0,
            inflation_pressure_pa: 4e5 + 2e4 * (idx % 3) as f64,
            fired: true,
            pass: Some(x.abs() < 0.01),
            verdict: Some("ok".into()),
            not_judged: None,
            release_ns: Some(idx * 3_000_000_000),
            launch_velocity_mps: Some(27.0 * (1.0 + x)),
            launch_velocity_u_mps: Some(0.01),
            twin_launch_velocity_mps: Some(27.0),
            max_overload_g: Some(18.0),
            max_overload_u_g: Some(0.8),
            launch_time_s: Some(0.23),
            launch_time_u_s: Some(0.0003),
            cause: None,
        }],
        measurements: vec![
            m("launch_velocity", 27.0 * (1.0 + x), 26.0, 28.0),
            m("twin_velocity_error", x, -0.01, 0.01),
            m("max_overload", 18.0 + x, -20.0, 20.0),
        ],
        flags: vec![FlagRow {
            session: key.into(),
            trial: idx,
            seq: 0,
            kind: "drift".into(),
            t_ns: idx * 3_000_000_000,
            since_release_s: 0.1,
            cause: "efficiency".into(),
            statistic: Some(1.0),
            threshold: Some(2.0),
            detail: String::new(),
        }],
        parameters: Vec::new(),
    }
}

/// A pseudo-random deviation in ±1.5 % (an LCG: the bench needs spread, not quality).
fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.03
}

/// Fills `path` with the line's trials, each in its own transaction (`batched`: a campaign's in
/// one, as `ledger rebuild` writes them); returns the trials per second of the insertion.
fn fill(path: &Path, batched: bool) -> f64 {
    let _ = std::fs::remove_file(path);
    let mut l = Ledger::open(path).unwrap();
    let mut state = 1u64;
    let started = Instant::now();
    for c in 0..campaigns() {
        let unit = format!("SN-{:04}", c % 1000);
        let id = Identity {
            unit: Some(launchbench::config::Unit {
                serial: unit.clone(),
                part_number: None,
                revision: None,
            }),
            station: format!("bench-{}", c % 4),
            operator: None,
        };
        let key = format!("campaign-{c}");
        l.begin_session(
            &SessionStart {
                key: &key,
                command: "accept",
                identity: &id,
                plan: None,
                config: "unit.toml",
                config_sha256: "c",
                dbc_sha256: "d",
                software: "bench",
                started_ns: (c as i64) * 3_600_000_000_000,
            }
            .row(),
        )
        .unwrap();
        let all: Vec<LedgerRows> = (1..=TRIALS as i64)
            .map(|t| rows(&key, &unit, t, noise(&mut state)))
            .collect();
        let pass = all.iter().all(|r| r.trials[0].pass == Some(true));
        if batched {
            l.add_all(&all).unwrap();
        } else {
            for r in &all {
                l.add(r).unwrap();
            }
        }
        l.finish_session(&key, if pass { "pass" } else { "fail" }, None)
            .unwrap();
    }
    (campaigns() * TRIALS) as f64 / started.elapsed().as_secs_f64()
}

fn ledger(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("launchbench-bench-ledger-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("line.sqlite");
    let batched = fill(&path, true);
    let rate = fill(&path, false);
    println!(
        "ledger: {} trials inserted, one transaction each: {rate:.0} trials/s; a campaign's in one: {batched:.0} trials/s",
        campaigns() * TRIALS
    );
    let l = Ledger::open_existing(&path).unwrap();
    let mut g = c.benchmark_group("ledger_100k_trials");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("capability", |b| {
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
