//! `identify`, `sweep`, `optimize` and `identify --write` (then `replay` with the written file)
//! on a launcher with its own DBC (Kestrel, `bench-configs/kestrel/`), from the command line as a
//! user runs them. The firings are Kestrel's virtual launcher with a piston efficiency of 0.84
//! (its config says 0.9), in lock step, logged as candump logs (which carry no mass: the UAV's
//! is the config's).

mod common;

use launchbench::bench::Record;
use launchbench::can::candump;
use launchbench::config::BenchConfig;
use launchbench::launcher::{LauncherOptions, VirtualLauncher};
use launchbench::lockstep::Lockstep;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const MS: u64 = 1_000_000;
const TRUE_EFFICIENCY: f64 = 0.84;
const PRESSURES_PA: [f64; 3] = [420_000.0, 480_000.0, 531_000.0];

fn kestrel_path() -> PathBuf {
    common::repo("bench-configs/kestrel/kestrel.toml")
}

fn kestrel() -> BenchConfig {
    launchbench::shell::files::load_config(&kestrel_path(), &[]).unwrap()
}

/// One candump log per firing, made once for the tests of this file.
fn logs() -> &'static [PathBuf] {
    static LOGS: OnceLock<Vec<PathBuf>> = OnceLock::new();
    LOGS.get_or_init(|| {
        let dir = common::scratch("own-dbc");
        let cfg = kestrel();
        PRESSURES_PA
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let plant = cfg
                    .with(&[
                        ("cylinder.efficiency", TRUE_EFFICIENCY),
                        ("cylinder.inflation_pressure_pa", p),
                    ])
                    .unwrap();
                let opts = LauncherOptions {
                    auto_fire_s: Some(0.6),
                    ..Default::default()
                };
                let mut ls = Lockstep::new(&plant, opts.clone());
                ls.launcher = VirtualLauncher::new(&plant.launcher, plant.solver.plant_step_s, &plant.bus, opts);
                ls.run_until(2_500 * MS);
                assert_eq!(ls.launcher.releases().len(), 1, "firing {i} fired");
                let path = dir.join(format!("kestrel-{i}.log"));
                let mut log =
                    candump::LogWriter::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap()), "can0");
                for r in &ls.records {
                    if let Record::Raw(f) = r {
                        log.write(f).unwrap();
                    }
                }
                log.flush().unwrap();
                path
            })
            .collect()
    })
}

fn run(args: &[&str]) -> (i32, serde_json::Value, String) {
    let out = common::bin().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let json = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out.status.code().unwrap_or(-1), json, stderr)
}

/// The bus of Kestrel's config, wherever the DBC was read from.
fn assert_same_bus(cfg: &BenchConfig) {
    let mut bus = cfg.bus.clone();
    let kestrel = kestrel().bus;
    bus.dbc_origin.clone_from(&kestrel.dbc_origin);
    assert_eq!(bus, kestrel, "the same bus");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn identify_fits_kestrel_and_its_written_config_replays_with_its_dbc() {
    let logs = logs();
    let config = kestrel_path();
    let out_dir = common::scratch("own-dbc").join("fitted");
    std::fs::create_dir_all(&out_dir).unwrap();
    let written = out_dir.join("kestrel-fitted.toml");
    let _ = std::fs::remove_file(&written);
    let mut args = vec!["identify", "--config", s(&config), "--write", s(&written), "--json"];
    args.extend(logs.iter().map(|p| s(p)));
    let (code, v, stderr) = run(&args);
    assert_eq!(code, 0, "identify on Kestrel: {stderr}");
    let efficiency = &v["params"][0];
    assert_eq!(efficiency["name"], "cylinder.efficiency");
    let fitted = efficiency["value"].as_f64().unwrap();
    assert!(
        (fitted - TRUE_EFFICIENCY).abs() < 0.01,
        "fitted {fitted}, truth {TRUE_EFFICIENCY}: {v:#}"
    );
    // The written file lies in another directory: it names Kestrel's DBC from there, and loads.
    let text = std::fs::read_to_string(&written).unwrap();
    let dbc = launchbench::config::dbc_path(&text).unwrap();
    assert!(
        out_dir.join(&dbc).canonicalize().unwrap()
            == common::repo("bench-configs/kestrel/kestrel.dbc")
                .canonicalize()
                .unwrap(),
        "the DBC path relocated: {dbc}"
    );
    let cfg = launchbench::shell::files::load_config(&written, &[]).unwrap();
    assert_same_bus(&cfg);
    assert!((cfg.launcher.cylinder.efficiency - fitted).abs() < 1e-6);

    // Replay with the written config: the twin agrees with the unit better than Kestrel's own.
    let error = |config: &Path| -> f64 {
        let (code, v, stderr) = run(&["replay", s(&logs[2]), "--config", s(config), "--json"]);
        assert!(code == 0 || code == 1, "replay: {stderr}");
        let t = &v["trials"][0];
        let measured = t["launch_velocity_mps"].as_f64().unwrap_or_else(|| panic!("{v:#}"));
        let twin = t["twin_launch_velocity_mps"]
            .as_f64()
            .unwrap_or_else(|| panic!("{v:#}"));
        (measured - twin).abs() / twin
    };
    let (before, after) = (error(&config), error(&written));
    assert!(before > 0.02, "the unit is slower than its config says: {before}");
    assert!(after < 0.005 && after < before / 4.0, "before {before}, after {after}");
}

#[test]
fn a_second_report_into_the_same_directory_needs_force() {
    let config = kestrel_path();
    let dir = common::scratch("own-dbc").join("report");
    let _ = std::fs::remove_dir_all(&dir);
    let mut args = vec!["identify", "--config", s(&config), "--report", s(&dir)];
    args.extend(logs().iter().map(|p| s(p)));
    let (code, _, stderr) = run(&args);
    assert_eq!(code, 0, "{stderr}");
    let first = std::fs::read_to_string(dir.join("identify.html")).unwrap();
    let (code, _, stderr) = run(&args);
    assert_eq!(code, 2, "refused: {stderr}");
    assert!(stderr.contains("exists") && stderr.contains("--force"), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(dir.join("identify.html")).unwrap(),
        first,
        "kept"
    );
    args.push("--force");
    let (code, _, stderr) = run(&args);
    assert_eq!(code, 0, "with --force: {stderr}");
}

#[test]
fn sweep_and_optimize_run_on_kestrel() {
    let config = kestrel_path();
    let (code, v, stderr) = run(&[
        "sweep",
        "--config",
        s(&config),
        "--vary",
        "P0=400000:531000:3",
        "--json",
    ]);
    assert_eq!(code, 0, "sweep on Kestrel: {stderr}");
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 3);
    let v0 = points[0]["launch_velocity_mps"].as_f64().unwrap();
    let v2 = points[2]["launch_velocity_mps"].as_f64().unwrap();
    assert!(v2 > v0, "more pressure, faster: {v0} → {v2}");

    let written = common::scratch("own-dbc").join("kestrel-optimised.toml");
    let _ = std::fs::remove_file(&written);
    let (code, v, stderr) = run(&[
        "optimize",
        "--config",
        s(&config),
        "--vary",
        "P0,V",
        "--json",
        "--write",
        s(&written),
    ]);
    assert!(code == 0 || code == 1, "optimize on Kestrel: {stderr}");
    let after = &v["after"]["variables"];
    let cfg = launchbench::shell::files::load_config(&written, &[]).unwrap();
    assert_same_bus(&cfg);
    assert_eq!(
        cfg.launcher.cylinder.inflation_pressure_pa,
        after["P0"].as_f64().unwrap()
    );
    assert_eq!(cfg.launcher.cylinder.volume_m3, after["V"].as_f64().unwrap());
}

#[test]
fn a_key_that_is_not_a_launcher_unknown_is_refused_on_kestrel_too() {
    let config = kestrel_path();
    let mut args = vec!["identify", "--config", s(&config), "--free", "monitor.velocity_rel"];
    args.extend(logs().iter().take(1).map(|p| s(p)));
    let (code, _, stderr) = run(&args);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("monitor.velocity_rel") && stderr.contains("setting of the bench"),
        "{stderr}"
    );
    // A trial named twice would count as two firings.
    let mut args = vec!["identify", "--config", s(&config), "--trials", "1,1"];
    args.extend(logs().iter().take(1).map(|p| s(p)));
    let (code, _, stderr) = run(&args);
    assert_eq!(code, 2);
    assert!(stderr.contains("trial 1 is named twice"), "{stderr}");
    // So would a recording given twice, under another name too.
    let copy = common::scratch("own-dbc").join("copy.log");
    std::fs::copy(&logs()[0], &copy).unwrap();
    let (code, _, stderr) = run(&[
        "identify",
        "--config",
        s(&config),
        s(&logs()[0]),
        s(&logs()[1]),
        s(&copy),
    ]);
    assert_eq!(code, 2);
    assert!(stderr.contains("is the same recording as"), "{stderr}");
}
