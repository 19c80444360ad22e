//! `ledger export --parquet` at a line's scale: 1 000 000 synthetic measurements (10 000
//! campaigns of 10 trials over 1 000 units, ten measurements and a flag per trial, a campaign an
//! hour: 417 UTC days) exported once, timed whole (reading the ledger and writing the files) and
//! the files' size said. Run once, not sampled: one export is the figure a user waits for.
//! `cargo bench --bench ledger_export`; without `--bench` (cargo's test mode) a hundredth of it.

use launchbench::ledger::{FlagRow, Identity, LedgerRows, MeasurementRow, SessionStart, TrialRow};
use launchbench::shell::ledger::{parquet, Ledger, TrialFilter};
use std::path::Path;
use std::time::Instant;

const TRIALS: i64 = 10;
const NAMES: [&str; 10] = [
    "launch_velocity",
    "twin_velocity_error",
    "max_overload",
    "launch_time",
    "peak_pressure",
    "stroke",
    "brake_distance",
    "reservoir_drop",
    "release_delay",
    "zero_dropped_frames",
];

fn rows(key: &str, unit: &str, idx: i64, x: f64) -> LedgerRows {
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
        measurements: NAMES
            .iter()
            .enumerate()
            .map(|(i, name)| MeasurementRow {
                session: key.into(),
                trial: idx,
                name: (*name).into(),
                value: i as f64 + x,
                uncertainty: Some(0.01),
                unit: "m/s".into(),
                low: Some(i as f64 - 0.01),
                high: Some(i as f64 + 0.01),
                pass: x.abs() < 0.01,
            })
            .collect(),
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

/// A pseudo-random deviation in ±1.5 % (an LCG: spread, not quality).
fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.03
}

fn fill(path: &Path, campaigns: usize) {
    let _ = std::fs::remove_file(path);
    let mut l = Ledger::open(path).unwrap();
    let mut state = 1u64;
    for c in 0..campaigns {
        let unit = format!("SN-{:04}", c % 1000);
        let id = Identity {
            unit: Some(launchbench::config::Unit {
                serial: unit.clone(),
                part_number: Some("WL-1".into()),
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
                started_ns: 1_797_000_000_000_000_000 + (c as i64) * 3_600_000_000_000,
            }
            .row(),
        )
        .unwrap();
        let all: Vec<LedgerRows> = (1..=TRIALS).map(|t| rows(&key, &unit, t, noise(&mut state))).collect();
        l.add_all(&all).unwrap();
        l.finish_session(&key, "pass", None).unwrap();
    }
}

fn size(p: &Path) -> u64 {
    std::fs::read_dir(p).map_or(0, |d| {
        d.flatten()
            .map(|e| {
                let m = e.metadata().unwrap();
                if m.is_dir() {
                    size(&e.path())
                } else {
                    m.len()
                }
            })
            .sum()
    })
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let campaigns = if full { 10_000 } else { 100 };
    let dir = std::env::temp_dir().join(format!("launchbench-bench-export-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("line.sqlite");
    let t = Instant::now();
    fill(&path, campaigns);
    let filled = t.elapsed().as_secs_f64();
    let l = Ledger::open_existing(&path).unwrap();
    let lake = dir.join("lake");
    let t = Instant::now();
    let done = parquet::export(&l, &TrialFilter::default(), &lake, false).unwrap();
    let took = t.elapsed().as_secs_f64();
    let measurements = done.tables.iter().find(|t| t.table == "measurements").unwrap();
    assert_eq!(measurements.rows, campaigns * TRIALS as usize * NAMES.len());
    println!(
        "ledger export: {} measurements, {} trials, {} flags in {} daily partitions: {took:.2} s ({:.0} measurements/s), {:.1} MB of Parquet (the ledger {:.1} MB, filled in {filled:.1} s)",
        measurements.rows,
        done.tables[1].rows,
        done.tables[3].rows,
        measurements.partitions.len(),
        measurements.rows as f64 / took,
        size(&lake) as f64 / 1e6,
        std::fs::metadata(&path).unwrap().len() as f64 / 1e6,
    );
    let _ = std::fs::remove_dir_all(&dir);
}
