//! `identify` on a campaign of the virtual launcher whose plant is not the config's: its piston
//! efficiency is 0.82 (the config says 0.9) and its rail friction 4× the config's. The launcher
//! and the bench run in lock step on simulated time (exact, independent of machine load); the
//! campaign is recorded to MCAP (as `accept` records) and to a candump log.
//!
//! Firings: 400, 460 and 531 kPa (fitted), 490 kPa (held out), and a fifth at 450 kPa with
//! 400 N of extra friction (the outlier: a leak would now be caught before the release, the
//! permit withheld, the firing never made), all with the config's 20 kg UAV (so that the candump log, which
//! carries no mass, is the same campaign).

mod common;

use launchbench::bench::TrialSummary;
use launchbench::campaign;
use launchbench::config::{self, BenchConfig, Override};
use launchbench::identify::{self, FitOptions, TrialData, DEFAULT_FREE};
use launchbench::launcher::LauncherOptions;
use launchbench::replay;
use launchbench::shell::reader;
use launchbench::shell::recorder::RecordingInfo;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const PLAN: &str = r#"
[campaign]
name = "identify"
charge_time_s = 0.2
pause_s = 0.2

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 400000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 460000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 531000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 490000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 450000.0
label = "extra friction"

[criteria]
# The campaign only drives the firings; identify judges nothing. A plan needs a criterion.
launch_velocity_min_mps = 0.0
"#;

/// The plant's truth: what the test changed in the launcher.
const TRUE_EFFICIENCY: f64 = 0.82;
const TRUE_RAIL_FRICTION: f64 = 0.02;

struct Files {
    mcap: PathBuf,
    candump: PathBuf,
    /// The plant's own launch velocities, per firing.
    plant_velocities: Vec<f64>,
}

fn plant_config() -> BenchConfig {
    let set = |s: &str| s.parse::<Override>().unwrap();
    config::parse(
        "plant",
        config::REFERENCE_TOML,
        &[
            set(&format!("cylinder.efficiency={TRUE_EFFICIENCY}")),
            set(&format!("friction.slider_rail={TRUE_RAIL_FRICTION}")),
        ],
    )
    .unwrap()
}

/// Runs the campaign once (in lock step) and records it; shared by the tests.
fn campaign() -> &'static Files {
    static FILES: OnceLock<Files> = OnceLock::new();
    FILES.get_or_init(|| {
        let cfg = config::reference();
        let plant = plant_config();
        let plan = campaign::parse_plan("identify-plan.toml", PLAN).unwrap();
        let opts = LauncherOptions {
            charge_time_s: plan.charge_time_s,
            faults: vec!["friction:n=400,firing=5".parse().unwrap()],
            ..LauncherOptions::default()
        };
        let dir = std::env::temp_dir().join(format!("launchbench-identify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mcap = dir.join("campaign.mcap");
        let info = RecordingInfo {
            config_name: "reference".into(),
            config_text: cfg.text.clone(),
            interface: "lockstep".into(),
            ..RecordingInfo::default()
        };
        let candump_path = dir.join("campaign.log");
        let recorded = common::campaign::record(&cfg, &plant, plan, opts, &mcap, info, Some(&candump_path));
        Files {
            mcap,
            candump: candump_path,
            plant_velocities: recorded.plant_velocities,
        }
    })
}

fn trials_of(path: &Path, cfg: &BenchConfig) -> (replay::Session, Vec<TrialData>) {
    let s = reader::read(path).unwrap();
    let t = identify::trials_from_session(&s, cfg, 1);
    (s, t)
}

fn pick(trials: &[TrialData], numbers: &[usize]) -> Vec<TrialData> {
    numbers.iter().map(|&n| trials[n - 1].clone()).collect()
}

fn fit(cfg: &BenchConfig, trials: &[TrialData], fitted: &[usize], held: &[usize]) -> identify::Fit {
    let params = identify::free_params(cfg, &DEFAULT_FREE.map(String::from)).unwrap();
    identify::identify(
        cfg,
        &params,
        &pick(trials, fitted),
        &pick(trials, held),
        &FitOptions::default(),
    )
    .unwrap()
}

fn describe(f: &identify::Fit) {
    for p in &f.params {
        eprintln!(
            "  {} = {:.5} ± {:.5} (from {}){}",
            p.name,
            p.value,
            p.standard_error,
            p.initial,
            if p.on_bound { " ON BOUND" } else { "" }
        );
    }
    eprintln!("  correlation {:?}", f.correlation);
    for t in f.trials.iter().chain(&f.held_out) {
        eprintln!(
            "  trial {} {:.0} kPa: measured {:.3}, twin {:.3} → {:.3} ({:+.3} % → {:+.3} %), v rms {:.3} → {:.3}, p rms {:.0} → {:.0}, weight {:.3}, ratio {:.2}{}{}",
            t.trial,
            t.inflation_pressure_pa / 1e3,
            t.measured_launch_velocity_mps,
            t.twin_launch_velocity_before_mps,
            t.twin_launch_velocity_after_mps,
            t.launch_velocity_error_before_rel * 100.0,
            t.launch_velocity_error_after_rel * 100.0,
            t.velocity_rms_before_mps,
            t.velocity_rms_after_mps,
            t.pressure_rms_before_pa,
            t.pressure_rms_after_pa,
            t.weight,
            t.rms_ratio,
            if t.outlier { " OUTLIER" } else { "" },
            if t.held_out { " (held out)" } else { "" }
        );
    }
    for i in &f.inseparable {
        eprintln!("  inseparable {i:?}");
    }
    eprintln!(
        "  {} twin launches, {} iterations, {} reweightings, residual autocorrelation {:.4}",
        f.evaluations, f.iterations, f.reweightings, f.residual_autocorrelation
    );
}

fn replayed_trial(session: &replay::Session, cfg: BenchConfig, n: usize) -> TrialSummary {
    replay::replay(session, cfg).trials[n - 1].clone()
}

#[test]
fn recovers_the_changed_plant_and_predicts_the_held_out_firing() {
    let files = campaign();
    let cfg = config::reference();
    let (session, trials) = trials_of(&files.mcap, &cfg);
    assert_eq!(trials.len(), 5, "five trials in the recording");
    for t in &trials {
        // Its own launch window finds the launch the bench found.
        assert_eq!(
            t.measured_launch_velocity_mps, t.bench_launch_velocity_mps,
            "trial {}",
            t.number
        );
    }
    eprintln!("plant launch velocities {:?}", files.plant_velocities);
    for t in &trials {
        eprintln!(
            "trial {}: {:.0} Pa, {} kg, v {:.3}, {} v samples, {} p samples, noise {:.4} m/s {:.0} Pa, flags {:?}",
            t.number,
            t.inflation_pressure_pa,
            t.uav_mass_kg,
            t.measured_launch_velocity_mps,
            t.velocity.len(),
            t.pressure.len(),
            t.velocity_noise_mps,
            t.pressure_noise_pa,
            t.flags
        );
    }
    let f = fit(&cfg, &trials, &[1, 2, 3], &[4]);
    eprintln!("fit on 1, 2, 3, held out 4:");
    describe(&f);
    let held = &f.held_out[0];
    assert!(
        held.launch_velocity_error_after_rel.abs() < 0.003,
        "held-out twin launch velocity {:.3} vs measured {:.3}",
        held.twin_launch_velocity_after_mps,
        held.measured_launch_velocity_mps
    );
    // The unfitted config was far off (else the test proves nothing).
    assert!(held.launch_velocity_error_before_rel.abs() > 0.02, "{held:?}");

    // Replayed with the written config, the held-out firing raises no flag; with the config as
    // it was, it does.
    let text = identify::write_config(&f, &["identified by a test".into()], None).unwrap();
    let written = config::parse("written.toml", &text, &[]).unwrap();
    let before = replayed_trial(&session, cfg.clone(), 4);
    let after = replayed_trial(&session, written, 4);
    eprintln!(
        "held-out flags before: {:?}",
        before.flags.iter().map(|f| f.kind).collect::<Vec<_>>()
    );
    eprintln!(
        "held-out flags after: {:?}",
        after.flags.iter().map(|f| f.kind).collect::<Vec<_>>()
    );
    assert!(
        !before.flags.is_empty(),
        "the unfitted config flags the held-out firing"
    );
    assert!(after.flags.is_empty(), "{:#?}", after.flags);
}

#[test]
fn a_faulty_firing_is_named_and_does_not_move_the_fit() {
    let files = campaign();
    let cfg = config::reference();
    let (_, trials) = trials_of(&files.mcap, &cfg);
    let clean = fit(&cfg, &trials, &[1, 2, 3], &[]);
    let with_fault = fit(&cfg, &trials, &[1, 2, 3, 5], &[]);
    eprintln!("fit on 1, 2, 3:");
    describe(&clean);
    eprintln!("fit on 1, 2, 3, 5 (extra friction):");
    describe(&with_fault);
    let faulty = with_fault.trials.iter().find(|t| t.trial == 5).unwrap();
    assert!(faulty.outlier, "{faulty:?}");
    assert!(with_fault.trials.iter().filter(|t| t.outlier).count() == 1);
    for (a, b) in clean.params.iter().zip(&with_fault.params) {
        let se = a.standard_error.min(b.standard_error);
        assert!(
            (a.value - b.value).abs() < se,
            "{}: {} without the faulty firing, {} with it, standard error {se}",
            a.name,
            a.value,
            b.value
        );
    }
}

#[test]
fn the_same_from_a_candump_log_of_the_campaign() {
    let files = campaign();
    let cfg = config::reference();
    let (session, from_log) = trials_of(&files.candump, &cfg);
    assert_eq!(from_log.len(), 5);
    assert!(
        from_log.iter().all(|t| t.uav_mass_kg == cfg.launcher.uav_mass_kg),
        "the config's mass"
    );
    let f = fit(&cfg, &from_log, &[1, 2, 3, 5], &[4]);
    eprintln!("candump: fit on 1, 2, 3, 5, held out 4:");
    describe(&f);
    assert!(
        f.held_out[0].launch_velocity_error_after_rel.abs() < 0.003,
        "{:?}",
        f.held_out[0]
    );
    assert!(f.trials[3].outlier, "{:?}", f.trials[3]);
    assert_eq!(f.trials.iter().filter(|t| t.outlier).count(), 1);
    let text = identify::write_config(&f, &[], None).unwrap();
    let written = config::parse("written.toml", &text, &[]).unwrap();
    assert!(!replayed_trial(&session, cfg.clone(), 4).flags.is_empty());
    let after = replayed_trial(&session, written, 4);
    assert!(after.flags.is_empty(), "{:#?}", after.flags);
}

fn launchbench(args: &[&str]) -> (i32, String, String) {
    let out = common::bin().args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn reference_path() -> String {
    format!("{}/bench-configs/reference.toml", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_command_fits_names_the_outlier_writes_the_config_and_never_overwrites() {
    let files = campaign();
    let dir = files.mcap.parent().unwrap();
    let written = dir.join("fitted.toml");
    let _ = std::fs::remove_file(&written);
    let (mcap, out_path) = (files.mcap.to_str().unwrap(), written.to_str().unwrap());
    let reference = reference_path();
    let args = [
        "identify",
        "--config",
        &reference,
        "--trials",
        "1-3,5",
        "--validate",
        "4",
        "--write",
        out_path,
        "--json",
        mcap,
    ];
    let (code, stdout, stderr) = launchbench(&args);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["outliers"], serde_json::json!([5]));
    assert_eq!(v["held_out"][0]["trial"], 4);
    assert!(
        v["held_out"][0]["launch_velocity_error_after_rel"]
            .as_f64()
            .unwrap()
            .abs()
            < 0.003
    );
    assert!(v["elapsed_s"].as_f64().unwrap() > 0.0);
    let text = std::fs::read_to_string(&written).unwrap();
    let sha = launchbench::shell::recorder::sha256_hex(&std::fs::read(&files.mcap).unwrap());
    assert!(text.contains(&format!("campaign.mcap (sha256 {sha})")), "{text}");
    assert!(text.starts_with("# launchbench identify, 20"), "dated: {text}");
    let cfg = config::parse("fitted.toml", &text, &[]).unwrap();
    assert_eq!(
        cfg.launcher.cylinder.efficiency,
        v["params"][0]["value"]
            .as_f64()
            .map(|x| (x * 1e6).round() / 1e6)
            .unwrap()
    );
    // Again: the file exists now, and it is not overwritten.
    let (code, _, stderr) = launchbench(&args);
    assert_eq!(code, 2);
    assert!(stderr.contains("exists") && stderr.contains("--force"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&written).unwrap(), text);
    // Nor the input config.
    let input = dir.join("input.toml");
    std::fs::write(&input, config::REFERENCE_TOML).unwrap();
    let input = input.to_str().unwrap();
    let (code, _, stderr) = launchbench(&["identify", "--config", input, "--write", input, mcap]);
    assert_eq!(code, 2);
    assert!(stderr.contains("is the input config"), "{stderr}");
    assert_eq!(std::fs::read_to_string(input).unwrap(), config::REFERENCE_TOML);
    // The text output says the same in words, and its own run time; the report has a plot of
    // every trial.
    let report = dir.join("identify-report");
    let (code, stdout, stderr) = launchbench(&[
        "identify",
        "--config",
        &reference,
        "--trials",
        "1-3,5",
        "--validate",
        "4",
        "--report",
        report.to_str().unwrap(),
        mcap,
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("OUTLIER") && stdout.contains("outlier: trial 5"),
        "{stdout}"
    );
    assert!(stdout.contains("cannot be told apart"), "{stdout}");
    assert!(stdout.contains("identified in "), "{stdout}");
    let html = std::fs::read_to_string(report.join("identify.html")).unwrap();
    // Per trial its v(x)/p(x) and its residuals along x.
    assert_eq!(html.matches("<svg").count(), 10, "two plots per trial");
    assert!(html.contains("Velocity residual, fitted") && html.contains("bias ± σ"));
    assert!(html.contains("<h2>Noise model</h2>"), "the noise model's table");
    assert!(html.contains("Trial 4 (held out)") && html.contains("(outlier)"));
}

#[test]
fn refusals_name_the_problem() {
    let files = campaign();
    let dir = files.mcap.parent().unwrap();
    let log = std::fs::read_to_string(&files.candump).unwrap();
    let reference = reference_path();
    // Without the pressure sensor's frames.
    let no_pressure = dir.join("no-pressure.log");
    let kept: String = log
        .lines()
        .filter(|l| !l.contains(" 101#"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&no_pressure, kept).unwrap();
    let (code, _, stderr) = launchbench(&["identify", "--config", &reference, no_pressure.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("trial 1") && stderr.contains("no cylinder pressure data"),
        "{stderr}"
    );
    // Only the time before the first firing: no trial moved.
    let before = dir.join("before-firing.log");
    let kept: String = log.lines().take(3000).map(|l| format!("{l}\n")).collect();
    std::fs::write(&before, kept).unwrap();
    let (code, _, stderr) = launchbench(&["identify", "--config", &reference, before.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(stderr.contains("no trial with motion"), "{stderr}");
    // Three free parameters, two trials.
    let (code, _, stderr) = launchbench(&[
        "identify",
        "--config",
        &reference,
        "--free",
        "cylinder.efficiency,friction.slider_rail,wedge.slope_scale",
        "--trials",
        "1,2",
        files.mcap.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(stderr.contains("2 trial(s) to fit but 3 free parameter(s)"), "{stderr}");
}

/// The noise model of the unit (efficiency 0.82, rail friction 4×) from its three nominal
/// firings, written with thresholds into the config; the written file loads with both tables.
#[test]
fn the_noise_model_of_three_firings_is_written_with_its_thresholds() {
    let files = campaign();
    let dir = files.mcap.parent().unwrap();
    let written = dir.join("noise.toml");
    let _ = std::fs::remove_file(&written);
    let reference = reference_path();
    let mcap = files.mcap.to_str().unwrap();
    let args = [
        "identify",
        "--config",
        &reference,
        "--trials",
        "1-3",
        "--false-alarm",
        "1e-4",
        "--write",
        written.to_str().unwrap(),
        "--json",
        mcap,
    ];
    let (code, stdout, stderr) = launchbench(&args);
    assert_eq!(code, 0, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["noise"]["trials"], serde_json::json!([1, 2, 3]));
    assert!(
        v["noise"]["samples"]["velocity"].as_u64().unwrap() > 100,
        "{}",
        v["noise"]
    );
    assert!(v["noise"]["model"]["velocity"]["sigma"].as_f64().unwrap() > 0.0);
    assert_eq!(v["detect"]["false_alarm_per_firing"], 1e-4);
    let text = std::fs::read_to_string(&written).unwrap();
    eprintln!("{}", &text[text.find("# The unit's noise model").unwrap()..]);
    let cfg = config::parse("noise.toml", &text, &[]).unwrap();
    let (noise, detect) = (cfg.bench.noise.unwrap(), cfg.bench.detect.unwrap());
    assert_eq!(detect.false_alarm_per_firing, 1e-4);
    // The written thresholds are the derivation's from the noise model (as written: to six
    // significant digits, both).
    let derived = launchbench::bench::detect::DetectorSettings::derive(&noise, 1e-4);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * a.abs().max(b.abs());
    assert!(
        launchbench::bench::monitor::Quantity::ALL.iter().all(|&q| {
            let (a, b) = (detect.cusum(q), derived.cusum(q));
            close(a.k, b.k) && close(a.h, b.h)
        }) && close(detect.end_z, derived.end_z),
        "{detect:?} vs {derived:?}"
    );
    // The fitted twin leaves residuals of the sensors' noise and its filtering, far inside the
    // hand-set tube's 0.5 m/s.
    let sigma = noise.velocity.sigma;
    assert!(sigma > 0.0 && sigma < 0.05, "velocity σ {sigma} m/s");
    assert!(
        noise.velocity.n_eff >= 1.0 && noise.velocity.rho1 > 0.0,
        "{:?}",
        noise.velocity
    );
    assert!(
        noise.pressure.sigma > 0.0 && noise.pressure.sigma < 10e3,
        "{:?}",
        noise.pressure
    );
    assert_eq!(noise.launch_velocity.firings, 3);
    assert!(
        noise.launch_velocity.sigma > 0.0 && noise.launch_velocity.sigma < 0.5,
        "{:?}",
        noise.launch_velocity
    );
    // The library's path gives the same model; with the config as given the same replay's
    // residuals are far larger (the replay is with the fitted config, as the written file judges).
    let reference_cfg = config::reference();
    let (session, trials) = trials_of(&files.mcap, &reference_cfg);
    let params = identify::free_params(&reference_cfg, &DEFAULT_FREE.map(String::from)).unwrap();
    let f = fit(&reference_cfg, &trials, &[1, 2, 3], &[]);
    let rms = |cfg: &BenchConfig| {
        let r = identify::residuals_from_session(&session, cfg);
        assert_eq!(r.len(), 5, "every trial replayed");
        let v: Vec<f64> = r[..3]
            .iter()
            .flat_map(|t| {
                t.channel(launchbench::bench::monitor::Quantity::Velocity)
                    .iter()
                    .map(|p| p.1)
            })
            .collect();
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    };
    let (before, after) = (rms(&reference_cfg), rms(&f.fitted));
    eprintln!("velocity residual RMS replayed: config as given {before:.4} m/s, fitted {after:.4} m/s");
    assert!(before > 10.0 * after, "{before} vs {after}");
    let replayed = identify::residuals_from_session(&session, &f.fitted);
    let found: Vec<Option<&identify::TrialResiduals>> = replayed[..3].iter().map(Some).collect();
    let lib = identify::noise_model(&reference_cfg, &params, &f, &pick(&trials, &[1, 2, 3]), &found).unwrap();
    assert_eq!(config::round(lib.model.velocity.sigma, 6), noise.velocity.sigma);
    assert_eq!(
        config::round(lib.model.launch_velocity.sigma, 6),
        noise.launch_velocity.sigma
    );
    // The comments say where it came from.
    assert!(text.contains("trial(s) 1, 2, 3 of campaign.mcap"), "{text}");
    assert!(text.contains("for 0.0001 false flags per nominal firing"), "{text}");
    // Written again over itself (--force), the tables are replaced, not repeated.
    let again = dir.join("noise-again.toml");
    let (code, _, stderr) = launchbench(&[
        "identify",
        "--config",
        written.to_str().unwrap(),
        "--trials",
        "1-3",
        "--write",
        again.to_str().unwrap(),
        "--force",
        mcap,
    ]);
    assert_eq!(code, 0, "{stderr}");
    let text2 = std::fs::read_to_string(&again).unwrap();
    assert_eq!(text2.matches("\n[noise]").count(), 1, "{text2}");
    assert_eq!(text2.matches("\n[detect]").count(), 1, "{text2}");
    let cfg2 = config::parse("again.toml", &text2, &[]).unwrap();
    assert_eq!(
        cfg2.bench.detect.unwrap().false_alarm_per_firing,
        launchbench::bench::detect::DEFAULT_FALSE_ALARM_PER_FIRING
    );
    // A config without the tables has no noise model, as before.
    let plain = config::parse("reference.toml", config::REFERENCE_TOML, &[]).unwrap();
    assert!(plain.bench.noise.is_none() && plain.bench.detect.is_none());
    // The text output shows the model per channel and the thresholds.
    let (code, stdout, stderr) = launchbench(&["identify", "--config", &reference, "--trials", "1-3", mcap]);
    assert_eq!(code, 0, "{stderr}");
    eprintln!("{stdout}");
    assert!(stdout.contains("noise model (residual = measured − twin"), "{stdout}");
    assert!(
        stdout.contains("UAV acceleration") && stdout.contains("n_eff/firing"),
        "{stdout}"
    );
    assert!(
        stdout.contains("detectors for 0.0001 false flags per firing"),
        "{stdout}"
    );
}

#[test]
fn a_false_alarm_rate_outside_its_range_is_refused() {
    let reference = reference_path();
    for p in ["0", "0.5", "-1e-3", "NaN", "2"] {
        let arg = format!("--false-alarm={p}");
        let (code, _, stderr) = launchbench(&["identify", "--config", &reference, &arg, "x.mcap"]);
        assert_eq!(code, 2, "{p}");
        assert!(
            stderr.contains("--false-alarm") && stderr.contains("(0, 0.5)"),
            "{p}: {stderr}"
        );
    }
}
