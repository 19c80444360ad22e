//! `ledger export --parquet`: a ledger of real campaigns (three units of the virtual launcher,
//! recorded in lock step and rebuilt, plus a fit's parameters) exported, then read back with
//! the parquet crate and with DuckDB, whose counts and sums must be the ledger's own; and the
//! export's refusals (an existing export without --force, a directory of other files, a link).

mod common;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type};
use arrow_array::{Array, RecordBatch};
use common::bin;
use launchbench::campaign;
use launchbench::config::{self, Override};
use launchbench::launcher::LauncherOptions;
use launchbench::ledger::{self, analysis, LedgerRows, ParameterRow};
use launchbench::shell::ledger::{Ledger, TrialFilter};
use launchbench::shell::recorder::RecordingInfo;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const DAY: i64 = 86_400_000_000_000;
const DAY0: i64 = 1_797_000_000_000_000_000;

/// Three units, two campaigns each (unit C's second with extra friction, so it fails and is
/// flagged), over three UTC days; and a fit of unit C (its parameters) on the last day.
fn fleet(dir: &Path) -> PathBuf {
    let cfg = config::reference();
    let plan = campaign::parse_plan("parquet.toml", &common::campaign::three_pressures_plan("parquet")).unwrap();
    for (u, unit) in ["SN-A", "SN-B", "SN-C"].into_iter().enumerate() {
        for k in 0..2i64 {
            // Day 0: all three (hours apart); day 1: A and B; day 2: C.
            let day = if k == 1 && unit == "SN-C" { 2 } else { k };
            let started_ns = DAY0 + day * DAY + u as i64 * 3_600_000_000_000;
            let mut faults = Vec::new();
            if unit == "SN-C" && k == 1 {
                faults.push("friction:n=400".parse().unwrap());
            }
            let opts = LauncherOptions {
                charge_time_s: plan.charge_time_s,
                faults,
                ..LauncherOptions::default()
            };
            let id = ledger::Identity {
                unit: Some(config::Unit {
                    serial: unit.into(),
                    part_number: Some("WL-1".into()),
                    revision: None,
                }),
                station: format!("bench-{k}"),
                operator: Some("tester".into()),
            };
            let key = ledger::session_key("accept", &[unit, &k.to_string()]);
            let mut metadata = id.metadata();
            metadata.extend([
                ("command", "accept".to_string()),
                ("started_ns", started_ns.to_string()),
                ("session", key),
            ]);
            let info = RecordingInfo {
                config_name: "reference".into(),
                config_text: cfg.text.clone(),
                dbc_text: cfg.bus.dbc_text.clone(),
                interface: "lockstep".into(),
                metadata,
                ..RecordingInfo::default()
            };
            let plant = config::parse(
                "plant",
                config::REFERENCE_TOML,
                &[format!("cylinder.efficiency={}", [0.9, 0.901, 0.899][u])
                    .parse::<Override>()
                    .unwrap()],
            )
            .unwrap();
            let mcap = dir.join(format!("{unit}-{k}.mcap"));
            common::campaign::record(&cfg, &plant, plan.clone(), opts, &mcap, info, None);
        }
    }
    let l = dir.join("fleet.sqlite");
    let _ = std::fs::remove_file(&l);
    let out = bin()
        .args(["ledger", "rebuild"])
        .arg(dir)
        .arg("--ledger")
        .arg(&l)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A fit's parameters, as `identify` writes them.
    let mut ledger = Ledger::open(&l).unwrap();
    let id = ledger::Identity {
        unit: Some(config::Unit {
            serial: "SN-C".into(),
            part_number: Some("WL-1".into()),
            revision: None,
        }),
        station: "office".into(),
        operator: None,
    };
    ledger
        .begin_session(
            &ledger::SessionStart {
                key: "fit-c",
                command: "identify",
                identity: &id,
                plan: None,
                config: "reference.toml",
                config_sha256: "c",
                dbc_sha256: "d",
                software: "launchbench test",
                started_ns: DAY0 + 2 * DAY + 5 * 3_600_000_000_000,
            }
            .row(),
        )
        .unwrap();
    let p = |key: &str, value: f64, si: &str| ParameterRow {
        session: "fit-c".into(),
        unit: Some("SN-C".into()),
        key: key.into(),
        value,
        std_error: 0.01 * value,
        si_unit: si.into(),
    };
    ledger
        .add(&LedgerRows {
            parameters: vec![p("cylinder.efficiency", 0.88, ""), p("friction.slider_rail", 0.07, "")],
            ..LedgerRows::default()
        })
        .unwrap();
    ledger.finish_session("fit-c", "fitted", None).unwrap();
    l
}

/// The ledger's own figures, as the export must give them back.
#[derive(Debug, PartialEq)]
struct Figures {
    sessions: usize,
    trials: usize,
    sum_launch_velocity_mps: f64,
    trials_by_date: BTreeMap<String, usize>,
    measurements: usize,
    sum_measurement_value: f64,
    flags: usize,
    parameters: usize,
    sum_parameter_value: f64,
}

fn ledger_figures(path: &Path, f: &TrialFilter) -> Figures {
    let l = Ledger::open_existing(path).unwrap();
    let trials = l.trials(f).unwrap();
    let measurements = l.measurements(f).unwrap();
    let sessions: Vec<_> = l
        .sessions(f.unit.as_deref())
        .unwrap()
        .into_iter()
        .filter(|s| f.since_ns.is_none_or(|t| s.started_ns >= t))
        .collect();
    let keys: Vec<&str> = sessions.iter().map(|s| s.key.as_str()).collect();
    let mut by_date = BTreeMap::new();
    for (s, _) in &trials {
        *by_date.entry(analysis::utc_day(s.started_ns)).or_default() += 1;
    }
    let params = l.parameters(f.unit.as_deref()).unwrap();
    Figures {
        sessions: sessions.len(),
        trials: trials.len(),
        sum_launch_velocity_mps: trials.iter().filter_map(|(_, t)| t.launch_velocity_mps).sum(),
        trials_by_date: by_date,
        measurements: measurements.len(),
        sum_measurement_value: measurements.iter().map(|(_, m)| m.value).sum(),
        flags: l
            .flags()
            .unwrap()
            .iter()
            .filter(|r| keys.contains(&r.session.as_str()))
            .count(),
        parameters: params.len(),
        sum_parameter_value: params.iter().map(|(_, p)| p.value).sum(),
    }
}

/// Every batch of one table of an export, with the day of its partition; and each file's
/// key-value metadata checked.
fn read_table(dir: &Path, table: &str) -> Vec<(String, RecordBatch)> {
    let mut out = Vec::new();
    let Ok(days) = std::fs::read_dir(dir.join(table)) else {
        return out;
    };
    let mut days: Vec<PathBuf> = days.map(|d| d.unwrap().path()).collect();
    days.sort();
    for d in days {
        let name = d.file_name().unwrap().to_string_lossy().into_owned();
        let day = name
            .strip_prefix("date=")
            .unwrap_or_else(|| panic!("{name}"))
            .to_string();
        let files: Vec<_> = std::fs::read_dir(&d).unwrap().map(|f| f.unwrap().path()).collect();
        assert_eq!(files.len(), 1, "{files:?}");
        assert!(files[0].ends_with("part-0.parquet"), "{files:?}");
        let b = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&files[0]).unwrap()).unwrap();
        let kv: BTreeMap<String, String> = b
            .metadata()
            .file_metadata()
            .key_value_metadata()
            .unwrap()
            .iter()
            .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
            .collect();
        assert_eq!(kv.get("schema_version").map(String::as_str), Some("1"), "{kv:?}");
        assert_eq!(kv.get("table").map(String::as_str), Some(table), "{kv:?}");
        for batch in b.build().unwrap() {
            out.push((day.clone(), batch.unwrap()));
        }
    }
    out
}

fn f64_sum(batches: &[(String, RecordBatch)], col: &str) -> f64 {
    batches
        .iter()
        .flat_map(|(_, b)| {
            b.column_by_name(col)
                .unwrap()
                .as_primitive::<Float64Type>()
                .iter()
                .flatten()
                .collect::<Vec<_>>()
        })
        .sum()
}

fn rows(batches: &[(String, RecordBatch)]) -> usize {
    batches.iter().map(|(_, b)| b.num_rows()).sum()
}

/// The export read back with the parquet crate.
fn parquet_figures(dir: &Path) -> Figures {
    let trials = read_table(dir, "trials");
    let mut by_date = BTreeMap::new();
    for (d, b) in &trials {
        *by_date.entry(d.clone()).or_default() += b.num_rows();
    }
    // Every row names its session's start, in its own partition's day.
    for (d, b) in &trials {
        let starts = b
            .column_by_name("session_started_ns")
            .unwrap()
            .as_primitive::<Int64Type>();
        assert_eq!(starts.null_count(), 0);
        assert!(starts.iter().flatten().all(|t| analysis::utc_day(t) == *d), "{d}");
    }
    let measurements = read_table(dir, "measurements");
    let parameters = read_table(dir, "parameters");
    Figures {
        sessions: rows(&read_table(dir, "sessions")),
        trials: rows(&trials),
        sum_launch_velocity_mps: f64_sum(&trials, "launch_velocity_mps"),
        trials_by_date: by_date,
        measurements: rows(&measurements),
        sum_measurement_value: f64_sum(&measurements, "value"),
        flags: rows(&read_table(dir, "flags")),
        parameters: rows(&parameters),
        sum_parameter_value: f64_sum(&parameters, "value"),
    }
}

/// Equal, the sums to rounding (summed in another order).
fn assert_same(a: &Figures, b: &Figures, what: &str) {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(1.0);
    assert!(
        a.sessions == b.sessions
            && a.trials == b.trials
            && a.trials_by_date == b.trials_by_date
            && a.measurements == b.measurements
            && a.flags == b.flags
            && a.parameters == b.parameters
            && close(a.sum_launch_velocity_mps, b.sum_launch_velocity_mps)
            && close(a.sum_measurement_value, b.sum_measurement_value)
            && close(a.sum_parameter_value, b.sum_parameter_value),
        "{what}:\n ledger {a:?}\n export {b:?}"
    );
}

fn export(ledger: &Path, dir: &Path, extra: &[&str]) -> std::process::Output {
    bin()
        .args(["ledger", "export", "--parquet"])
        .arg(dir)
        .arg("--ledger")
        .arg(ledger)
        .args(extra)
        .output()
        .unwrap()
}

const DUCKDB: &str = r#"
import duckdb, json, sys
d = sys.argv[1]
def t(name):
    return f"read_parquet('{d}/{name}/*/*.parquet', hive_partitioning = true)"
c = duckdb.connect()
one = lambda q: c.execute(q).fetchone()
out = {
    "sessions": one(f"SELECT count(*) FROM {t('sessions')}")[0],
    "trials": one(f"SELECT count(*) FROM {t('trials')}")[0],
    "sum_launch_velocity_mps": one(f"SELECT sum(launch_velocity_mps) FROM {t('trials')}")[0],
    "trials_by_date": dict(c.execute(f"SELECT CAST(date AS VARCHAR), count(*) FROM {t('trials')} GROUP BY 1 ORDER BY 1").fetchall()),
    "measurements": one(f"SELECT count(*) FROM {t('measurements')}")[0],
    "sum_measurement_value": one(f"SELECT sum(value) FROM {t('measurements')}")[0],
    "flags": one(f"SELECT count(*) FROM {t('flags')}")[0],
    "parameters": one(f"SELECT count(*) FROM {t('parameters')}")[0],
    "sum_parameter_value": one(f"SELECT sum(value) FROM {t('parameters')}")[0],
    "types": dict((r[0], r[1]) for r in c.execute(f"DESCRIBE SELECT * FROM {t('trials')}").fetchall()),
    "failed_by_unit": dict(c.execute(f"SELECT unit, count(*) FILTER (WHERE NOT pass) FROM {t('measurements')} GROUP BY 1").fetchall()),
}
print(json.dumps(out))
"#;

/// DuckDB present (absent outside CI: skipped, said; absent in CI: a failure).
fn duckdb_present() -> bool {
    common::python_module("duckdb", "duckdb", "ledger_parquet")
}

#[test]
fn an_export_of_three_units_campaigns_reads_back_in_parquet_and_duckdb_as_the_ledger() {
    let dir = common::scratch("ledger-parquet");
    let l = fleet(&dir);
    let all = ledger_figures(&l, &TrialFilter::default());
    assert_eq!((all.sessions, all.trials, all.parameters), (7, 18, 2), "{all:?}");
    assert_eq!(all.trials_by_date.len(), 3, "{all:?}");
    assert!(all.flags > 0 && all.measurements == 36, "{all:?}");

    let lake = dir.join("lake");
    let _ = std::fs::remove_dir_all(&lake);
    let out = export(&l, &lake, &["--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["tables"][1]["table"], "trials", "{summary}");
    assert_eq!(summary["tables"][1]["rows"], 18, "{summary}");
    assert_same(&all, &parquet_figures(&lake), "parquet crate");
    // Nothing left beside it.
    let beside: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(beside.is_empty(), "{beside:?}");
    // Each trial carries its session's identity.
    for (_, b) in read_table(&lake, "trials") {
        for c in ["unit", "station", "campaign", "plan_sha256", "part_number"] {
            assert_eq!(b.column_by_name(c).unwrap().null_count(), 0, "{c}");
        }
    }

    if duckdb_present() {
        let out = Command::new("python3")
            .args(["-c", DUCKDB])
            .arg(&lake)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        let n = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k}: {v}")) as usize;
        let x = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
        let duck = Figures {
            sessions: n("sessions"),
            trials: n("trials"),
            sum_launch_velocity_mps: x("sum_launch_velocity_mps"),
            trials_by_date: v["trials_by_date"]
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, c)| (k.clone(), c.as_u64().unwrap() as usize))
                .collect(),
            measurements: n("measurements"),
            sum_measurement_value: x("sum_measurement_value"),
            flags: n("flags"),
            parameters: n("parameters"),
            sum_parameter_value: x("sum_parameter_value"),
        };
        assert_same(&all, &duck, "DuckDB");
        let types = &v["types"];
        for (c, t) in [
            ("launch_velocity_mps", "DOUBLE"),
            ("launch_velocity_u_mps", "DOUBLE"),
            ("pass", "BOOLEAN"),
            ("session_started_ns", "BIGINT"),
            ("release_ns", "BIGINT"),
            ("unit", "VARCHAR"),
            ("date", "DATE"),
        ] {
            assert_eq!(types[c], t, "{c}: {types}");
        }
        // Unit C's faulty campaign fails its twin error; A's and B's measurements all pass.
        let failed = &v["failed_by_unit"];
        assert!(failed["SN-C"].as_u64().unwrap() > 0, "{failed}");
        assert_eq!(
            (failed["SN-A"].as_u64(), failed["SN-B"].as_u64()),
            (Some(0), Some(0)),
            "{failed}"
        );
    }

    // Filtered: one unit, from day 1 on.
    let b = dir.join("lake-b");
    let _ = std::fs::remove_dir_all(&b);
    let since = analysis::utc_day(DAY0 + DAY);
    let out = export(&l, &b, &["--unit", "SN-B", "--since", &since]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let f = TrialFilter {
        unit: Some("SN-B".into()),
        since_ns: Some(DAY0 + DAY - DAY0.rem_euclid(DAY)),
        ..TrialFilter::default()
    };
    let fb = ledger_figures(&l, &f);
    assert_eq!((fb.sessions, fb.trials), (1, 3), "{fb:?}");
    assert_same(&fb, &parquet_figures(&b), "--unit SN-B --since");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("read_parquet("), "{text}");
}

#[test]
fn an_export_is_not_written_over_what_it_should_not_replace() {
    let dir = common::scratch("ledger-parquet-refused");
    let l = dir.join("l.sqlite");
    let _ = std::fs::remove_file(&l);
    let mut ledger = Ledger::open(&l).unwrap();
    let id = ledger::Identity {
        unit: None,
        station: "s".into(),
        operator: None,
    };
    ledger
        .begin_session(
            &ledger::SessionStart {
                key: "k",
                command: "run",
                identity: &id,
                plan: None,
                config: "c",
                config_sha256: "c",
                dbc_sha256: "d",
                software: "t",
                started_ns: DAY0,
            }
            .row(),
        )
        .unwrap();
    drop(ledger);
    let lake = dir.join("lake");
    let _ = std::fs::remove_dir_all(&lake);
    assert!(export(&l, &lake, &[]).status.success());
    let first = std::fs::read(lake.join(format!("sessions/date={}/part-0.parquet", analysis::utc_day(DAY0)))).unwrap();
    // Again: refused without --force, the earlier export untouched; replaced with it.
    let out = export(&l, &lake, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("exists") && err.contains("--force"), "{err}");
    assert!(export(&l, &lake, &["--force"]).status.success());
    let again = std::fs::read(lake.join(format!("sessions/date={}/part-0.parquet", analysis::utc_day(DAY0)))).unwrap();
    assert_eq!(first.len(), again.len());
    // No table of no rows: trials and the rest have no directory.
    assert!(!lake.join("trials").exists());
    // A directory of other files is not replaced, even with --force.
    let other = dir.join("home");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let out = export(&l, &other, &["--force"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("notes.txt"), "{err}");
    assert_eq!(std::fs::read_to_string(other.join("notes.txt")).unwrap(), "mine");
    // A link is not written through; a file is not a directory; an empty directory is fine.
    let link = dir.join("link");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&lake, &link).unwrap();
    let out = export(&l, &link, &["--force"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("symbolic link"));
    let out = export(&l, &l, &["--force"]);
    assert_eq!(out.status.code(), Some(2));
    let empty = dir.join("empty");
    let _ = std::fs::remove_dir_all(&empty);
    std::fs::create_dir_all(&empty).unwrap();
    assert!(export(&l, &empty, &[]).status.success());
    assert!(empty.join("sessions").is_dir());
    let leftovers: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
