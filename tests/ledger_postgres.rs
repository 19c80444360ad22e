//! The trial ledger on PostgreSQL (`--ledger postgres://…`), against a real server each test
//! starts (`common::postgres`): a live campaign's rows there equal to those rebuilt into SQLite
//! from its recording, and the `ledger` commands' output the same from both; two writers at
//! once losing nothing; the schema made, migrated, or refused when newer or foreign; the URL's
//! password never said.

mod common;

use common::bin;
use common::postgres::Server;
use common::rows::{all_rows, session, trial, AllRows};
use launchbench::ledger::{LedgerRows, ParameterRow, TrialRow};
use launchbench::shell::ledger::{Ledger, LedgerError, Location, TrialFilter, SCHEMA_VERSION};
use std::path::Path;

fn all_rows_at(at: &Path) -> AllRows {
    all_rows(&Ledger::open_existing(at).unwrap())
}

/// A command's exit code, stdout and stderr.
fn run(args: &[&str], ledger: &str) -> (Option<i32>, String, String) {
    let out = bin().args(args).arg("--ledger").arg(ledger).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const PLAN: &str = r#"
[campaign]
name = "ledger"
charge_time_s = 0.2
pause_s = 0.2

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 400000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 460000.0

[criteria]
launch_velocity_min_mps = 10.0
launch_velocity_max_mps = 40.0
max_twin_velocity_error_rel = 0.01
"#;

#[test]
fn a_live_campaign_on_postgres_reads_as_its_rebuild_into_sqlite_and_the_commands_agree() {
    let Some(pg) = Server::start() else { return };
    let url = pg.database("live");
    let dir = common::scratch("ledger-pg-live");
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, PLAN).unwrap();
    let sqlite = dir.join("rebuilt.sqlite");
    let _ = std::fs::remove_file(&sqlite);
    let sqlite = sqlite.to_str().unwrap().to_string();
    // Two units' campaigns, the second failing its second firing.
    for (unit, fault) in [("SN-0001", None), ("SN-0002", Some("friction:n=400,firing=2"))] {
        let report = dir.join(unit);
        let mut cmd = vec![
            "accept",
            "--iface",
            "virtual",
            "--config",
            common::reference().to_str().unwrap(),
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
        cmd.extend(
            [
                "--plan",
                plan.to_str().unwrap(),
                "--report",
                report.to_str().unwrap(),
                "--force",
                "--unit",
                unit,
            ]
            .map(String::from),
        );
        if let Some(f) = fault {
            cmd.extend(["--fault".to_string(), f.to_string()]);
        }
        let args: Vec<&str> = cmd.iter().map(String::as_str).collect();
        let (code, _, err) = run(&args, &url);
        assert_eq!(code, Some(if fault.is_some() { 1 } else { 0 }), "{err}");
        assert!(err.contains(&format!("ledger: {url}")), "{err}");
    }
    // A fit's parameters, written alike to both (identify's rows).
    let fit = session("fit-1", "SN-0001", "identify", 1_797_000_000_000_000_000);
    let params = LedgerRows {
        parameters: vec![ParameterRow {
            session: "fit-1".into(),
            unit: Some("SN-0001".into()),
            key: "cylinder.efficiency".into(),
            value: 0.9012345678901234,
            std_error: 1.5e-4,
            si_unit: "1".into(),
        }],
        ..LedgerRows::default()
    };
    let (code, _, err) = run(&["ledger", "rebuild", dir.to_str().unwrap()], &sqlite);
    assert_eq!(code, Some(0), "{err}");
    for at in [&url, &sqlite] {
        let mut l = Ledger::open(Path::new(at)).unwrap();
        l.begin_session(&fit).unwrap();
        l.add(&params).unwrap();
    }
    let (pg_rows, lite_rows) = (all_rows_at(Path::new(&url)), all_rows_at(Path::new(&sqlite)));
    assert_eq!(pg_rows.0.len(), 3);
    assert_eq!(pg_rows.1.len(), 4);
    assert!(!pg_rows.3.is_empty(), "flags");
    assert_eq!(pg_rows.4.len(), 1);
    assert_eq!(pg_rows, lite_rows);
    // The commands read both alike: table, JSON and CSV.
    for args in [
        &["ledger", "units"][..],
        &["ledger", "trials"],
        &["ledger", "trials", "--unit", "SN-0002"],
        &["ledger", "history", "SN-0001"],
        &["ledger", "yield"],
        &["ledger", "yield", "--by", "station"],
        &["ledger", "capability"],
        &["ledger", "drift", "SN-0001"],
    ] {
        for fmt in [None, Some("--json"), Some("--csv")] {
            let mut a = args.to_vec();
            a.extend(fmt);
            // The ledger's name aside (`drift` says it).
            let (pg_out, lite_out) = (run(&a, &url), run(&a, &sqlite));
            let (pg_out, lite_out) = (
                (pg_out.0, pg_out.1.replace(&url, "LEDGER"), pg_out.2),
                (lite_out.0, lite_out.1.replace(&sqlite, "LEDGER"), lite_out.2),
            );
            assert_eq!(pg_out.0, lite_out.0, "{a:?}: {}", pg_out.2);
            assert_eq!(pg_out.1, lite_out.1, "{a:?}");
            assert!(!pg_out.1.is_empty(), "{a:?}: {}", pg_out.2);
        }
    }
    let (_, y, _) = run(&["ledger", "yield", "--json"], &url);
    let y: serde_json::Value = serde_json::from_str(&y).unwrap();
    assert_eq!(
        (y[0]["units"].as_u64(), y[0]["first_pass"].as_u64()),
        (Some(2), Some(1)),
        "{y}"
    );
}

#[test]
fn two_writers_at_once_lose_nothing() {
    let Some(pg) = Server::start() else { return };
    let url = pg.database("two");
    drop(Ledger::open(Path::new(&url)).unwrap());
    let writers: Vec<_> = ["a", "b"]
        .into_iter()
        .map(|w| {
            let url = url.clone();
            std::thread::spawn(move || {
                // Each its own connection, as two benches' processes would have.
                let mut l = Ledger::open(Path::new(&url)).unwrap();
                l.begin_session(&session(w, w, "accept", 1)).unwrap();
                for i in 1..=200 {
                    l.add(&trial(w, i, 27.0 + i as f64 * 1e-3)).unwrap();
                }
                l.finish_session(w, "pass", None).unwrap();
            })
        })
        .collect();
    for w in writers {
        w.join().unwrap();
    }
    let l = Ledger::open_existing(Path::new(&url)).unwrap();
    let t = l.trials(&TrialFilter::default()).unwrap();
    assert_eq!(t.len(), 400);
    for w in ["a", "b"] {
        let mine: Vec<&TrialRow> = t.iter().filter(|(s, _)| s.key == w).map(|(_, t)| t).collect();
        assert_eq!(mine.len(), 200, "{w}");
        assert_eq!(*mine[199], trial(w, 200, 27.2).trials[0]);
        assert_eq!(l.sessions(Some(w)).unwrap()[0].outcome, "pass");
    }
    assert_eq!(l.measurements(&TrialFilter::default()).unwrap().len(), 400);
    // Two rewrites of one session's row at once (a rebuild run twice): each replaces the
    // other's whole, none fails on the key.
    let rewriters: Vec<_> = ["x", "y"]
        .into_iter()
        .map(|station| {
            let url = url.clone();
            std::thread::spawn(move || {
                let mut l = Ledger::open(Path::new(&url)).unwrap();
                for _ in 0..50 {
                    let mut s = session("c", "c", "accept", 2);
                    s.station = station.into();
                    l.begin_session(&s).unwrap();
                }
            })
        })
        .collect();
    for w in rewriters {
        w.join().unwrap();
    }
    let c = l.sessions(Some("c")).unwrap();
    assert_eq!(c.len(), 1);
    assert!(["x", "y"].contains(&c[0].station.as_str()));
}

#[test]
fn a_new_database_is_made_a_ledger_an_older_migrated_a_newer_or_foreign_refused() {
    let Some(pg) = Server::start() else { return };
    // Empty: open_existing finds no ledger, open makes one.
    let url = pg.database("fresh");
    assert!(matches!(
        Ledger::open_existing(Path::new(&url)),
        Err(LedgerError::Missing { .. })
    ));
    let l = Ledger::open(Path::new(&url)).unwrap();
    assert_eq!(l.version().unwrap(), SCHEMA_VERSION);
    drop(l);
    // The types are PostgreSQL's own: 64-bit integers, doubles, booleans.
    let mut c = pg.client("fresh");
    let types: Vec<(String, String)> = c
        .query(
            "SELECT column_name::text, data_type::text FROM information_schema.columns \
             WHERE table_name = 'trials' AND column_name IN ('release_ns', 'uav_mass_kg', 'fired') ORDER BY 1",
            &[],
        )
        .unwrap()
        .iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
    assert_eq!(
        types,
        [
            ("fired".to_string(), "boolean".to_string()),
            ("release_ns".into(), "bigint".into()),
            ("uav_mass_kg".into(), "double precision".into())
        ]
    );
    // Older (version 0 of the schema table, no tables yet): migrated to this version.
    let old = pg.database("old");
    pg.client("old")
        .batch_execute(
            "CREATE TABLE launchbench_schema (one BOOLEAN PRIMARY KEY DEFAULT TRUE CHECK (one), version BIGINT NOT NULL);
             INSERT INTO launchbench_schema (version) VALUES (0)",
        )
        .unwrap();
    let mut l = Ledger::open(Path::new(&old)).unwrap();
    assert_eq!(l.version().unwrap(), SCHEMA_VERSION);
    l.begin_session(&session("k", "SN", "accept", 1)).unwrap();
    assert!(l.has_session("k").unwrap() && !l.has_session("j").unwrap());
    // Newer: refused, by the library and the CLI (exit 2, the ledger named).
    c.batch_execute("UPDATE launchbench_schema SET version = 7").unwrap();
    match Ledger::open(Path::new(&url)) {
        Err(LedgerError::Newer { found: 7, path }) => assert_eq!(path, url),
        other => panic!("{:?}", other.err()),
    }
    let (code, _, err) = run(&["ledger", "units"], &url);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&url) && err.contains("version 7, newer than"), "{err}");
    // Foreign: a database with other tables.
    let foreign = pg.database("alien");
    pg.client("alien")
        .batch_execute("CREATE TABLE cats (name TEXT)")
        .unwrap();
    assert!(matches!(
        Ledger::open(Path::new(&foreign)),
        Err(LedgerError::Foreign { .. })
    ));
    assert_eq!(
        pg.client("alien")
            .query("SELECT * FROM pg_tables WHERE tablename = 'trials'", &[])
            .unwrap()
            .len(),
        0
    );
}

/// A ledger of schema 1 (as the launchbench before version 2 made it, with the trials' and
/// measurements' indexes) and its rows: migrated on opening, every row kept, the indexes gone,
/// the foreign keys still deleting a rewritten session's trials.
#[test]
fn a_schema_1_ledger_is_migrated_with_its_rows() {
    let Some(pg) = Server::start() else { return };
    let url = pg.database("v1");
    let at = Location::of(Path::new(&url));
    let mut l = Ledger::open_at_version(&at, true, 1).unwrap();
    assert_eq!(l.version().unwrap(), 1);
    l.begin_session(&session("k1", "SN-1", "accept", 5)).unwrap();
    for i in 1..=3 {
        l.add(&trial("k1", i, 27.0 + 0.01 * i as f64)).unwrap();
    }
    let before = all_rows(&l);
    drop(l);
    let indexes = || -> Vec<String> {
        pg.client("v1")
            .query(
                "SELECT indexname::text FROM pg_indexes WHERE schemaname = current_schema() ORDER BY 1",
                &[],
            )
            .unwrap()
            .iter()
            .map(|r| r.get(0))
            .collect()
    };
    assert!(indexes().contains(&"trials_unit".to_string()), "{:?}", indexes());
    let mut l = Ledger::open(Path::new(&url)).unwrap();
    assert_eq!(l.version().unwrap(), SCHEMA_VERSION);
    assert_eq!(all_rows(&l), before);
    let now = indexes();
    assert!(
        !now.iter().any(|i| i == "trials_unit" || i == "measurements_name"),
        "{now:?}"
    );
    l.begin_session(&session("k1", "SN-1", "accept", 5)).unwrap();
    let (sessions, trials, measurements, ..) = all_rows(&l);
    assert_eq!((sessions.len(), trials.len(), measurements.len()), (1, 0, 0));
    assert!(l.add(&trial("nobody", 1, 27.0)).is_err());
}

#[test]
fn a_ledger_url_is_named_without_its_password_and_an_unreachable_one_is_said() {
    let Some(pg) = Server::start() else { return };
    // Trust authentication ignores the password; the database does not exist.
    let url = format!("postgresql://postgres:s3cret@127.0.0.1:{}/absent", pg.port);
    let e = Ledger::open(Path::new(&url)).err().unwrap().to_string();
    assert!(
        e.starts_with(&format!("postgresql://postgres@127.0.0.1:{}/absent: ", pg.port)) && !e.contains("s3cret"),
        "{e}"
    );
    assert!(e.contains("does not exist"), "{e}");
    let (code, out, err) = run(&["ledger", "units"], &url);
    assert_eq!(code, Some(2));
    assert!(!err.contains("s3cret") && !out.contains("s3cret"), "{err}");
    // A live session goes on without a ledger it cannot reach, and says so without the password.
    let dir = common::scratch("ledger-pg-unreachable");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        PLAN.replace("[[trial]]\nuav_mass_kg = 20.0\ninflation_pressure_pa = 460000.0\n", ""),
    )
    .unwrap();
    let closed = format!(
        "postgres://lab:s3cret@127.0.0.1:{}/ledger?connect_timeout=2",
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    );
    let (code, _, err) = run(
        &[
            "accept",
            "--iface",
            "virtual",
            "--config",
            common::reference().to_str().unwrap(),
            "--plan",
            plan.to_str().unwrap(),
            "--report",
            dir.join("r").to_str().unwrap(),
            "--force",
            "--unit",
            "SN-9",
        ],
        &closed,
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("rows will be missing") && err.contains("postgres://lab@127.0.0.1"),
        "{err}"
    );
    assert!(!err.contains("s3cret"), "{err}");
}
