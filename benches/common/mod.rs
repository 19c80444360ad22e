//! The synthetic line both ledger benches fill a ledger with (`benches/ledger.rs`,
//! `benches/ledger_export.rs`): campaigns of [`TRIALS`] trials over 1 000 units on four
//! benches, a campaign an hour, each trial with some of [`FIGURES`] measured and one flag.
// Each bench uses a part.
#![allow(dead_code)]

use launchbench::ledger::{FlagRow, Identity, LedgerRows, MeasurementRow, SessionStart, TrialRow};
use launchbench::shell::ledger::Ledger;
use std::path::Path;
use std::time::Instant;

/// Trials per campaign.
pub const TRIALS: i64 = 10;

/// A figure a trial may measure: name, value at a deviation x, and limits.
pub type Figure = (&'static str, fn(f64) -> f64, f64, f64);

/// The figures a trial may measure.
pub const FIGURES: [Figure; 10] = [
    ("launch_velocity", |x| 27.0 * (1.0 + x), 26.0, 28.0),
    ("twin_velocity_error", |x| x, -0.01, 0.01),
    ("max_overload", |x| 18.0 + x, -20.0, 20.0),
    ("launch_time", |x| 0.23 + x, 0.2, 0.26),
    ("peak_pressure", |x| 4.0 + x, 3.9, 4.1),
    ("stroke", |x| 5.0 + x, 4.99, 5.01),
    ("brake_distance", |x| 0.6 + x, 0.5, 0.7),
    ("reservoir_drop", |x| 7.0 + x, 6.99, 7.01),
    ("release_delay", |x| 0.008 + x, 0.0, 0.02),
    ("zero_dropped_frames", |_| 0.0, 0.0, 0.0),
];

/// Trial `idx` of session `key` on `unit` at deviation `x`, measuring the first `figures` of
/// [`FIGURES`].
pub fn rows(key: &str, unit: &str, idx: i64, x: f64, figures: usize) -> LedgerRows {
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
        measurements: FIGURES[..figures]
            .iter()
            .map(|&(name, value, low, high)| {
                let value = value(x);
                MeasurementRow {
                    session: key.into(),
                    trial: idx,
                    name: name.into(),
                    value,
                    uncertainty: Some(0.01),
                    unit: "m/s".into(),
                    low: Some(low),
                    high: Some(high),
                    pass: (low..=high).contains(&value),
                }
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

/// A pseudo-random deviation in ±1.5 % (an LCG: the benches need spread, not quality).
pub fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.03
}

/// How a campaign's trials are written.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Write {
    /// Each trial in its own transaction, as a live session writes them.
    PerTrial,
    /// A campaign's in one, as `ledger rebuild` writes them.
    PerCampaign,
}

/// This process's CPU time so far, user and system, in seconds (`/proc/self/stat`, in the
/// kernel's clock ticks of 10 ms): beside the wall time, what the work cost on a machine whose
/// cores other work shares.
pub fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command's closing parenthesis: state is the 3rd, utime the 14th.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0.0)).collect();
    (f.get(11).unwrap_or(&0.0) + f.get(12).unwrap_or(&0.0)) / 100.0
}

/// A fill's rates: trials per second of wall time, and per second of this process's CPU.
#[derive(Clone, Copy, Debug)]
pub struct Rate {
    pub wall: f64,
    pub cpu: f64,
}

/// Makes `path` a new ledger of `campaigns` campaigns, each trial measuring `figures` figures;
/// returns the trials per second of the writing (sessions begun and finished included).
pub fn fill(path: &Path, campaigns: usize, figures: usize, write: Write) -> Rate {
    for p in ["", "-wal", "-shm"] {
        let mut f = path.as_os_str().to_owned();
        f.push(p);
        let _ = std::fs::remove_file(f);
    }
    let mut l = Ledger::open(path).unwrap();
    let mut state = 1u64;
    let (started, cpu) = (Instant::now(), cpu_seconds());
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
        let all: Vec<LedgerRows> = (1..=TRIALS)
            .map(|t| rows(&key, &unit, t, noise(&mut state), figures))
            .collect();
        let pass = all.iter().all(|r| r.trials[0].pass == Some(true));
        match write {
            Write::PerCampaign => l.add_all(&all).unwrap(),
            Write::PerTrial => {
                for r in &all {
                    l.add(r).unwrap();
                }
            }
        }
        l.finish_session(&key, if pass { "pass" } else { "fail" }, None)
            .unwrap();
    }
    let trials = (campaigns * TRIALS as usize) as f64;
    Rate {
        wall: trials / started.elapsed().as_secs_f64(),
        cpu: trials / (cpu_seconds() - cpu).max(0.01),
    }
}

/// Whether cargo runs the bench as one (`cargo bench`), not as a test (`cargo test
/// --all-targets`, which checks that it works at a hundredth of the scale).
pub fn full_scale() -> bool {
    std::env::args().any(|a| a == "--bench")
}
