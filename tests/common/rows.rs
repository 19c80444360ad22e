//! Ledger rows for the store's tests (SQLite and PostgreSQL alike): a session of a unit and a
//! trial with one measured figure.

use launchbench::ledger::{self, LedgerRows, SessionRow, TrialRow};
use launchbench::shell::ledger::{Ledger, TrialFilter};

/// A session of `command` on `unit` at station `bench-1`, started at `started_ns`.
pub fn session(key: &str, unit: &str, command: &str, started_ns: i64) -> SessionRow {
    let id = ledger::Identity {
        unit: Some(launchbench::config::Unit {
            serial: unit.into(),
            part_number: None,
            revision: None,
        }),
        station: "bench-1".into(),
        operator: None,
    };
    ledger::SessionStart {
        key,
        command,
        identity: &id,
        plan: None,
        config: "c.toml",
        config_sha256: "c",
        dbc_sha256: "d",
        software: "launchbench test",
        started_ns,
    }
    .row()
}

/// Trial `idx` of session `key` (its unit named as the key), launch velocity `v` measured
/// against a lower limit; every third fails. Its values test the stores' types: a release
/// time beyond 32 bits, a launch time that a single-precision float would round.
pub fn trial(key: &str, idx: i64, v: f64) -> LedgerRows {
    LedgerRows {
        trials: vec![TrialRow {
            session: key.into(),
            idx,
            unit: Some(key.into()),
            label: format!("trial {idx}"),
            uav_mass_kg: 20.0,
            inflation_pressure_pa: 4e5,
            fired: true,
            pass: Some(idx % 3 != 0),
            verdict: Some("ok".into()),
            not_judged: None,
            // Beyond 32 bits: BIGINT, not INTEGER.
            release_ns: Some(1_797_000_000_000_000_000 + idx),
            launch_velocity_mps: Some(v),
            launch_velocity_u_mps: Some(0.01),
            twin_launch_velocity_mps: Some(27.0),
            max_overload_g: None,
            max_overload_u_g: None,
            launch_time_s: Some(0.1 + 1e-12),
            launch_time_u_s: None,
            cause: None,
        }],
        measurements: vec![ledger::MeasurementRow {
            session: key.into(),
            trial: idx,
            name: "launch_velocity".into(),
            value: v,
            uncertainty: Some(0.01),
            unit: "m/s".into(),
            low: Some(26.0),
            high: None,
            pass: true,
        }],
        ..LedgerRows::default()
    }
}

/// Every row of a ledger: sessions, trials, measurements, flags, parameters.
pub type AllRows = (
    Vec<SessionRow>,
    Vec<TrialRow>,
    Vec<ledger::MeasurementRow>,
    Vec<ledger::FlagRow>,
    Vec<ledger::ParameterRow>,
);

pub fn all_rows(l: &Ledger) -> AllRows {
    let f = TrialFilter::default();
    (
        l.sessions(None).unwrap(),
        l.trials(&f).unwrap().into_iter().map(|(_, t)| t).collect(),
        l.measurements(&f).unwrap().into_iter().map(|(_, m)| m).collect(),
        l.flags().unwrap(),
        l.parameters(None).unwrap().into_iter().map(|(_, p)| p).collect(),
    )
}
