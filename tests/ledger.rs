//! The trial ledger: its store (schema, migration, refusal of a newer or foreign file, two
//! writers at once), its rows from a live `accept` equal to those `ledger rebuild` makes from
//! the recording, and the questions (yield, capability, control, drift) on campaigns of three
//! units of the virtual launcher, one with a fault growing from campaign to campaign.

mod common;

use common::bin;
use common::rows::{all_rows, session, trial};
use launchbench::campaign;
use launchbench::config::{self, Override};
use launchbench::launcher::LauncherOptions;
use launchbench::ledger::{self, LedgerRows, SessionRow, SharedSession, TrialRow};
use launchbench::shell::ledger::{Ledger, LedgerError, Location, TrialFilter, SCHEMA_VERSION};
use launchbench::shell::recorder::RecordingInfo;
use serde_json::Value;
use std::path::Path;

#[test]
fn rows_written_are_read_back_and_a_session_rewritten_replaces_its_trials() {
    let dir = common::scratch("ledger-store");
    let path = dir.join("l.sqlite");
    let _ = std::fs::remove_file(&path);
    let mut l = Ledger::open(&path).unwrap();
    assert_eq!(l.version().unwrap(), SCHEMA_VERSION);
    let s = session("k1", "SN", "accept", 5);
    l.begin_session(&s).unwrap();
    for i in 1..=3 {
        l.add(&trial("k1", i, 27.0 + 0.01 * i as f64)).unwrap();
    }
    l.finish_session("k1", "pass", Some(("/r/campaign.mcap", "abc")))
        .unwrap();
    drop(l);
    let l = Ledger::open_existing(&path).unwrap();
    let sessions = l.sessions(None).unwrap();
    assert_eq!(sessions.len(), 1);
    assert_eq!(
        (sessions[0].outcome.as_str(), sessions[0].recording.as_deref()),
        ("pass", Some("/r/campaign.mcap"))
    );
    let trials = l.trials(&TrialFilter::default()).unwrap();
    assert_eq!(trials.len(), 3);
    assert_eq!(trials[2].1, trial("k1", 3, 27.03).trials[0]);
    assert_eq!(l.measurements(&TrialFilter::default()).unwrap().len(), 3);
    // The same session again (a rebuild): replaced, not doubled.
    let mut l = Ledger::open(&path).unwrap();
    l.begin_session(&s).unwrap();
    l.add(&trial("k1", 1, 27.5)).unwrap();
    assert_eq!(l.trials(&TrialFilter::default()).unwrap().len(), 1);
    assert_eq!(l.measurements(&TrialFilter::default()).unwrap().len(), 1);
}

#[test]
fn a_newer_schema_a_foreign_database_and_a_text_file_are_refused() {
    let dir = common::scratch("ledger-refused");
    let newer = dir.join("newer.sqlite");
    let _ = std::fs::remove_file(&newer);
    drop(Ledger::open(&newer).unwrap());
    let c = rusqlite::Connection::open(&newer).unwrap();
    c.execute_batch("PRAGMA user_version = 7").unwrap();
    drop(c);
    match Ledger::open(&newer) {
        Err(LedgerError::Newer { found: 7, .. }) => {}
        other => panic!("{:?}", other.err()),
    }
    let foreign = dir.join("foreign.sqlite");
    let _ = std::fs::remove_file(&foreign);
    rusqlite::Connection::open(&foreign)
        .unwrap()
        .execute_batch("CREATE TABLE cats (name TEXT)")
        .unwrap();
    assert!(matches!(Ledger::open(&foreign), Err(LedgerError::Foreign { .. })));
    let text = dir.join("notes.txt");
    std::fs::write(&text, "not a database, but long enough to have a header of its own.....................................................................").unwrap();
    let e = Ledger::open(&text).err().unwrap().to_string();
    assert!(e.contains("not a ledger") && !e.contains("long enough"), "{e}");
    assert!(matches!(
        Ledger::open_existing(&dir.join("absent.sqlite")),
        Err(LedgerError::Missing { .. })
    ));
    // Through the CLI: exit 2, the file named, nothing of it quoted.
    let out = bin()
        .args(["ledger", "units", "--ledger"])
        .arg(&newer)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("version 7, newer than"), "{err}");
}

/// A ledger of schema 1 (as the launchbench before version 2 made it: rowid tables, the
/// trials' and measurements' indexes) with a session of three trials, a flag and a fit's
/// parameter; migrated on opening, its rows kept, its tables then version 2's.
#[test]
fn an_older_ledger_is_migrated_with_its_rows() {
    let dir = common::scratch("ledger-migrate");
    let path = dir.join("v1.sqlite");
    for p in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(dir.join(format!("v1.sqlite{p}")));
    }
    let at = Location::of(&path);
    let mut l = Ledger::open_at_version(&at, true, 1).unwrap();
    assert_eq!(l.version().unwrap(), 1);
    l.begin_session(&session("k1", "SN-1", "accept", 5)).unwrap();
    for i in 1..=3 {
        let mut rows = trial("k1", i, 27.0 + 0.01 * i as f64);
        rows.flags.push(ledger::FlagRow {
            session: "k1".into(),
            trial: i,
            seq: 0,
            kind: "drift".into(),
            t_ns: i,
            since_release_s: 0.1,
            cause: "efficiency".into(),
            statistic: Some(1.0),
            threshold: None,
            detail: String::new(),
        });
        l.add(&rows).unwrap();
    }
    l.begin_session(&session("fit", "SN-1", "identify", 6)).unwrap();
    l.add(&LedgerRows {
        parameters: vec![ledger::ParameterRow {
            session: "fit".into(),
            unit: Some("SN-1".into()),
            key: "efficiency".into(),
            value: 0.9,
            std_error: 0.01,
            si_unit: String::new(),
        }],
        ..LedgerRows::default()
    })
    .unwrap();
    let before = all_rows(&l);
    drop(l);
    let schema = |what: &str| -> Vec<String> {
        let c = rusqlite::Connection::open(&path).unwrap();
        let mut st = c
            .prepare(&format!(
                "SELECT name || ': ' || sql FROM sqlite_master WHERE type = '{what}' AND sql IS NOT NULL ORDER BY name"
            ))
            .unwrap();
        st.query_map([], |r| r.get(0)).unwrap().map(Result::unwrap).collect()
    };
    assert!(schema("index").iter().any(|i| i.starts_with("trials_unit")));
    assert!(!schema("table").iter().any(|t| t.contains("WITHOUT ROWID")));
    // Opened by this launchbench: migrated, every row as it was.
    let mut l = Ledger::open(&path).unwrap();
    assert_eq!(l.version().unwrap(), SCHEMA_VERSION);
    assert_eq!(all_rows(&l), before);
    let tables = schema("table");
    for t in ["trials", "measurements", "flags", "parameters"] {
        let sql = tables.iter().find(|s| s.starts_with(&format!("{t}: "))).unwrap();
        assert!(sql.ends_with("WITHOUT ROWID"), "{sql}");
    }
    assert!(!tables.iter().any(|t| t.contains("_v2")), "{tables:?}");
    let indexes = schema("index");
    assert!(
        !indexes
            .iter()
            .any(|i| i.starts_with("trials_unit") || i.starts_with("measurements_name")),
        "{indexes:?}"
    );
    // The foreign keys survived the tables made again: a session rewritten takes its trials,
    // measurements and flags with it, and a trial of no session is refused.
    l.begin_session(&session("k1", "SN-1", "accept", 5)).unwrap();
    let (_, trials, measurements, flags, parameters) = all_rows(&l);
    assert_eq!(
        (trials.len(), measurements.len(), flags.len(), parameters.len()),
        (0, 0, 0, 1)
    );
    assert!(l.add(&trial("nobody", 1, 27.0)).is_err());
    // Opened again: nothing to do.
    drop(l);
    assert_eq!(Ledger::open(&path).unwrap().version().unwrap(), SCHEMA_VERSION);
}

#[test]
fn two_writers_at_once_lose_nothing() {
    let dir = common::scratch("ledger-two");
    let path = dir.join("l.sqlite");
    let _ = std::fs::remove_file(&path);
    drop(Ledger::open(&path).unwrap());
    let writers: Vec<_> = ["a", "b"]
        .into_iter()
        .map(|w| {
            let path = path.clone();
            std::thread::spawn(move || {
                // Each its own connection, as two benches' processes would have.
                let mut l = Ledger::open(&path).unwrap();
                l.begin_session(&session(w, w, "accept", 1)).unwrap();
                for i in 1..=200 {
                    l.add(&trial(w, i, 27.0)).unwrap();
                }
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    let l = Ledger::open_existing(&path).unwrap();
    let t = l.trials(&TrialFilter::default()).unwrap();
    assert_eq!(t.len(), 400);
    for w in ["a", "b"] {
        assert_eq!(t.iter().filter(|(s, _)| s.key == w).count(), 200, "{w}");
    }
}

fn ledger_json(l: &Path, args: &[&str]) -> (Option<i32>, Value) {
    let out = bin()
        .arg("ledger")
        .args(args)
        .arg("--ledger")
        .arg(l)
        .arg("--json")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let v =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}\n{}", String::from_utf8_lossy(&out.stderr)));
    (out.status.code(), v)
}

/// Every row of a ledger, keys and all (the recording's path aside: two ledgers may index one
/// recording from different places).
fn rows(path: &Path) -> (Vec<SessionRow>, Vec<(SharedSession, TrialRow)>, usize, usize) {
    let l = Ledger::open_existing(path).unwrap();
    let f = TrialFilter::default();
    (
        l.sessions(None).unwrap(),
        l.trials(&f).unwrap(),
        l.measurements(&f).unwrap().len(),
        l.flags().unwrap().len(),
    )
}

#[test]
fn a_live_campaigns_rows_are_those_rebuilt_from_its_recording() {
    let dir = common::scratch("ledger-live");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        common::campaign::three_pressures_plan("ledger")
            .replace("[[trial]]\nuav_mass_kg = 20.0\ninflation_pressure_pa = 531000.0\n", ""),
    )
    .unwrap();
    let live = dir.join("live.sqlite");
    let rebuilt = dir.join("rebuilt.sqlite");
    for p in [&live, &rebuilt] {
        let _ = std::fs::remove_file(p);
    }
    let out = bin()
        .args(["accept", "--iface", "virtual", "--config"])
        .arg(common::reference())
        .arg("--plan")
        .arg(&plan)
        .arg("--report")
        .arg(dir.join("r"))
        .args([
            "--force",
            "--unit",
            "SN-0001",
            "--station",
            "bench-7",
            "--operator",
            "tester",
            "--ledger",
        ])
        .arg(&live)
        .args(["--fault", "friction:n=400,firing=2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "the second firing fails: {err}");
    assert!(err.contains(&format!("ledger: {}", live.display())), "{err}");
    let (sessions, trials, measurements, flags) = rows(&live);
    assert_eq!(sessions.len(), 1);
    let s = &sessions[0];
    assert_eq!(
        (
            s.command.as_str(),
            s.unit.as_deref(),
            s.station.as_str(),
            s.operator.as_deref(),
            s.outcome.as_str()
        ),
        ("accept", Some("SN-0001"), "bench-7", Some("tester"), "fail")
    );
    assert_eq!(trials.len(), 2);
    assert_eq!(
        trials.iter().map(|(_, t)| t.pass).collect::<Vec<_>>(),
        [Some(true), Some(false)]
    );
    assert_eq!(
        measurements, 4,
        "launch velocity (both limits in one) and twin error, per trial"
    );
    assert!(flags > 0);
    // The report names the unit too.
    let report: Value = serde_json::from_slice(&std::fs::read(dir.join("r/report.json")).unwrap()).unwrap();
    assert_eq!(report["traceability"]["unit"], "SN-0001");
    // Rebuilt from the recording: the same rows.
    let out = bin()
        .args(["ledger", "rebuild"])
        .arg(dir.join("r"))
        .arg("--ledger")
        .arg(&rebuilt)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(rows(&rebuilt), rows(&live));
    // Rebuilt again into the same ledger: replaced, not doubled.
    assert!(bin()
        .args(["ledger", "rebuild"])
        .arg(dir.join("r/campaign.mcap"))
        .arg("--ledger")
        .arg(&rebuilt)
        .status()
        .unwrap()
        .success());
    assert_eq!(rows(&rebuilt), rows(&live));
}

#[test]
fn a_ledger_that_cannot_be_written_does_not_stop_the_campaign() {
    let dir = common::scratch("ledger-broken");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        common::campaign::three_pressures_plan("ledger")
            .replace("[[trial]]\nuav_mass_kg = 20.0\ninflation_pressure_pa = 531000.0\n", "")
            .replace("[[trial]]\nuav_mass_kg = 20.0\ninflation_pressure_pa = 460000.0\n", ""),
    )
    .unwrap();
    // A directory where the ledger should be.
    let bad = dir.join("ledger-is-a-dir");
    std::fs::create_dir_all(&bad).unwrap();
    let out = bin()
        .args(["accept", "--iface", "virtual", "--config"])
        .arg(common::reference())
        .arg("--plan")
        .arg(&plan)
        .arg("--report")
        .arg(dir.join("r"))
        .args(["--force", "--unit", "SN-9", "--ledger"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("ledger rebuild") && err.contains("rows will be missing"),
        "{err}"
    );
    assert!(dir.join("r/campaign.mcap").exists());
}

/// Three units, four campaigns each of three firings; unit C's extra friction grows by 40 N
/// from campaign to campaign. Recorded in lock step as `accept` records them, then indexed by
/// `ledger rebuild`.
#[test]
fn yield_capability_control_and_drift_show_the_unit_that_degrades() {
    let dir = common::scratch("ledger-fleet");
    let cfg = config::reference();
    let plan = campaign::parse_plan("fleet.toml", &common::campaign::three_pressures_plan("ledger")).unwrap();
    let day0: i64 = 1_797_000_000_000_000_000;
    let mut campaigns = 0;
    for (u, unit) in ["SN-A", "SN-B", "SN-C"].into_iter().enumerate() {
        for k in 0..4i64 {
            let started_ns = day0 + (k * 3 + u as i64) * 86_400_000_000_000;
            let mut faults = Vec::new();
            if unit == "SN-C" && k > 0 {
                faults.push(format!("friction:n={}", 40 * k).parse().unwrap());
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
                station: format!("bench-{}", k % 2),
                operator: None,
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
            let mcap = dir.join(format!("{unit}-{k}.mcap"));
            // A plant like the twin but for small unit-to-unit differences in efficiency.
            let plant = config::parse(
                "plant",
                config::REFERENCE_TOML,
                &[format!("cylinder.efficiency={}", [0.9, 0.901, 0.899][u])
                    .parse::<Override>()
                    .unwrap()],
            )
            .unwrap();
            common::campaign::record(&cfg, &plant, plan.clone(), opts, &mcap, info, None);
            campaigns += 1;
        }
    }
    let l = dir.join("fleet.sqlite");
    let _ = std::fs::remove_file(&l);
    let (code, v) = ledger_json(&l, &["rebuild", dir.to_str().unwrap()]);
    assert_eq!((code, v["sessions"].as_u64()), (Some(0), Some(campaigns)), "{v}");
    let (_, units) = ledger_json(&l, &["units"]);
    assert_eq!(units.as_array().unwrap().len(), 3, "{units}");
    // Yield by plan: A and B pass their first campaign; C's first (no fault yet) too, but it
    // fails later ones.
    let (_, y) = ledger_json(&l, &["yield"]);
    let y = &y[0];
    assert_eq!(
        (y["units"].as_u64(), y["first_pass"].as_u64()),
        (Some(3), Some(3)),
        "{y}"
    );
    assert!(y["attempts"].as_u64() == Some(12), "{y}");
    let (_, cap) = ledger_json(&l, &["capability"]);
    // Per condition: three pressures, twelve trials each.
    let tws: Vec<&Value> = cap
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["name"] == "twin_velocity_error")
        .collect();
    assert_eq!(tws.len(), 3, "{cap}");
    let tw = tws.iter().find(|r| r["condition"] == "20 kg at 460 kPa").unwrap();
    assert_eq!(tw["capability"]["n"].as_u64(), Some(12), "{tw}");
    // The growing fault moves unit C's twin error beyond its limit: the twin error is not
    // capable (both indices under 1), the launch velocity against its wide limits is.
    let c = &tw["capability"];
    assert!(tw["failed"].as_u64().unwrap() > 0, "{tw}");
    assert!(
        c["ppk"].as_f64().unwrap() < 1.0 && c["cpk"].as_f64().unwrap() < 1.0,
        "{tw}"
    );
    let lv = cap
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == "launch_velocity")
        .unwrap();
    assert!(lv["capability"]["ppk"].as_f64().unwrap() > 1.33, "{lv}");
    // The command's capability, each measurement read straight into its group, is that of the
    // rows read whole (the dashboard's), of the whole ledger and of one unit's.
    let store = Ledger::open_existing(&l).unwrap();
    for unit in [None, Some("SN-C")] {
        let f = TrialFilter {
            unit: unit.map(str::to_string),
            ..TrialFilter::default()
        };
        let whole = ledger::analysis::capability(&store.measurements(&f).unwrap(), &store.trials(&f).unwrap());
        assert!(!whole.is_empty());
        assert_eq!(store.capability(&f).unwrap(), whole, "{unit:?}");
        if unit.is_none() {
            assert_eq!(serde_json::to_value(&whole).unwrap(), cap);
        }
    }
    drop(store);
    // Drift: C's twin error falls campaign after campaign; A's and B's do not.
    let drifting = |unit: &str| {
        let (code, d) = ledger_json(&l, &["drift", unit]);
        let row = d
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["name"] == "twin_error_rel")
            .cloned()
            .unwrap_or_else(|| panic!("{d}"));
        (
            code,
            row["trend"]["drifting"].as_bool().unwrap(),
            row["trend"]["slope"].as_f64().unwrap(),
        )
    };
    let (code, c, slope) = drifting("SN-C");
    assert!(c && slope < 0.0 && code == Some(1), "C drifts slower: {slope}");
    for unit in ["SN-A", "SN-B"] {
        let (code, d, slope) = drifting(unit);
        assert!(!d && code == Some(0), "{unit} does not drift ({slope})");
    }
    // Unit C's twin fitted to each campaign (`identify`, the unit from the recordings): the
    // fits go to the ledger, and drift lists each parameter fit after fit.
    for k in 0..4 {
        let out = bin()
            .args(["identify", "--config"])
            .arg(common::reference())
            .arg(dir.join(format!("SN-C-{k}.mcap")))
            .arg("--ledger")
            .arg(&l)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let (_, d) = ledger_json(&l, &["drift", "SN-C"]);
    let fits: Vec<&Value> = d
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["over"] == "session")
        .collect();
    assert_eq!(fits.len(), 2, "two free parameters: {d}");
    assert!(fits.iter().all(|r| r["trend"]["n"] == 4), "{d}");
    // The growing friction is seen by the fit: the friction coefficient rises fit after fit.
    let mu = fits
        .iter()
        .find(|r| r["name"] == "friction.slider_rail")
        .expect("the rail friction's fits");
    assert!(mu["last"].as_f64().unwrap() > mu["first"].as_f64().unwrap(), "{mu}");
    // The control chart of the twin error over unit C's trials breaks a rule.
    let (_, chart) = ledger_json(&l, &["control", "twin_error_rel", "--unit", "SN-C"]);
    let points = chart["chart"]["points"].as_array().unwrap();
    assert_eq!(points.len(), 12);
    assert!(
        points.iter().any(|p| !p["violations"].as_array().unwrap().is_empty()),
        "{chart}"
    );
    // Per planned condition (`--condition`, as capability names them): the launch velocity at
    // 460 kPa is one process, its chart of those trials only; over all three pressures the
    // moving range jumps from pressure to pressure and the σ it gives is several times wider.
    // The same for a measured figure, whose condition is its trial's.
    for name in ["launch_velocity_mps", "launch_velocity"] {
        let (_, all) = ledger_json(&l, &["control", name]);
        assert_eq!(all["chart"]["points"].as_array().unwrap().len(), 36, "{name}");
        let (code, at) = ledger_json(&l, &["control", name, "--condition", "20 kg at 460 kPa"]);
        assert_eq!(code, Some(0));
        let points = at["series"]["points"].as_array().unwrap();
        assert_eq!(points.len(), 12, "{at}");
        assert!(points.iter().all(|p| p["condition"] == "20 kg at 460 kPa"), "{at}");
        let sigma = |c: &Value| c["chart"]["sigma"].as_f64().unwrap();
        assert!(
            sigma(&at) < sigma(&all) / 2.0,
            "{name}: {} vs {}",
            sigma(&at),
            sigma(&all)
        );
    }
    let out = bin()
        .args([
            "ledger",
            "control",
            "launch_velocity",
            "--condition",
            "20 kg at 1 kPa",
            "--ledger",
        ])
        .arg(&l)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no trials at condition") && err.contains("\"20 kg at 460 kPa\""),
        "{err}"
    );
    // History: every trial of one unit, oldest first.
    let (_, h) = ledger_json(&l, &["history", "SN-B"]);
    let starts: Vec<i64> = h
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["session"]["started_ns"].as_i64().unwrap())
        .collect();
    assert_eq!(starts.len(), 12);
    assert!(starts.windows(2).all(|w| w[0] <= w[1]));
}
