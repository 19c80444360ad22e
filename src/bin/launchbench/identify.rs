//! `launchbench identify`: fit the twin's unknowns to recorded firings (the shell: files, clock,
//! output; the fit is `launchbench::identify`).

use crate::common::ConfigArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use launchbench::bench::detect::{DetectorSettings, DEFAULT_FALSE_ALARM_PER_FIRING};
use launchbench::bench::monitor::Quantity;
use launchbench::config::BenchConfig;
use launchbench::identify::{
    self, Fit, FitOptions, NoiseEstimate, NoiseWrite, Recording, Selection, TrialData, TrialFit, TrialResiduals,
};
use launchbench::replay::Session;
use launchbench::shell::identify_report::{
    channel_name, file_name, identify_report, pct, sig, ResidualView, REPORT_FILE,
};
use launchbench::shell::recorder::sha256_hex;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Fit the twin's unknowns to a unit's recorded firings.
///
/// Reads every trial of the recordings (MCAP: with the inflation pressure, ambient pressure and
/// UAV mass recorded; CAN logs, candump, Vector ASC or BLF, told by their content: decoded
/// through the config, the UAV mass from the config or --set; --channel picks one bus of a log
/// that holds several), numbers them across the inputs in order, and fits the --free config keys so the twin
/// matches the measured v(x) and p(x) at the measured positions, weighted by the sensors' noise
/// (measured at rest before each release). Levenberg–Marquardt within the bounds the config's
/// key table declares, the trials in parallel, and a robust weight per firing: a firing that does
/// not agree with the others (a leak) is weighed down and named an outlier.
///
/// Says: the fitted values with standard errors and their correlation (and which parameters these
/// firings cannot tell apart), each trial's launch-velocity error and residual RMS before and
/// after, the held-out trials' prediction errors (--validate), and a warning for a value on its
/// bound. --write writes the config with the fitted values (comments kept, a comment naming the
/// recordings with their SHA-256 and the date; a `[bus] dbc` path rewritten to be found from the
/// written file's directory); it never overwrites a file without --force.
///
/// Then the unit's noise model: the fitted trials (outliers left out) replayed through the bench
/// with the fitted config, each compared channel's residual (velocity, acceleration, pressure,
/// mechanical, UAV acceleration) with its bias, σ, lag-1 autocorrelation ρ₁ and effective
/// samples per firing, and the launch figures' bias and σ (docs/noise-model.md). --write writes
/// it as `[noise]`, and the detectors' thresholds derived from it for --false-alarm false flags
/// per nominal firing as `[detect]`, each under a comment saying how.
///
/// Keys: any numeric key the config's table declares a launcher unknown that the twin uses (e.g.
/// cylinder.efficiency, friction.slider_rail, friction.pulley_bearing, cylinder.volume_m3; a trial's
/// own inputs, the bench's settings, counts and keys only the plant uses are refused) and
/// wedge.slope_scale (a factor on every wedge slope, within [0.5, 2]).
///
/// Exit code: 0 done, 2 error.
///
/// Examples:
///   launchbench identify --config bench-configs/reference.toml reports/nominal/campaign.mcap
///   launchbench identify --config bench-configs/reference.toml \
///       --trials 1-3 --validate 4 --write fitted.toml campaign.mcap
///   launchbench identify --config unit7.toml --set uav.mass_kg=18 \
///       --free cylinder.efficiency,wedge.slope_scale candump.log
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct IdentifyArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Config keys to fit, comma-separated.
    #[arg(long, value_name = "KEY,...", value_delimiter = ',', default_values_t = identify::DEFAULT_FREE.map(String::from))]
    free: Vec<String>,
    /// Trials to fit, by number across the recordings (e.g. 1,2,5 or 1-3); default: every trial
    /// with motion that is not held out.
    #[arg(long, value_name = "LIST")]
    trials: Option<String>,
    /// Trials to hold out: not fitted, their prediction error reported.
    #[arg(long, value_name = "LIST")]
    validate: Option<String>,
    /// Write the config with the fitted values here.
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
    /// Let --write overwrite an existing file (also the input config), and --report an existing
    /// identify.html.
    #[arg(long)]
    force: bool,
    /// Write identify.html (measured vs twin before and after, per trial) into this directory.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// False flags per nominal firing the written [detect] thresholds are derived for, in (0, 0.5).
    #[arg(long, value_name = "P", default_value_t = DEFAULT_FALSE_ALARM_PER_FIRING)]
    false_alarm: f64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// The unit, station and operator, and the ledger the fitted parameters go to (the unit:
    /// --unit, the config's [unit], or the one the recordings name).
    #[command(flatten)]
    ledger: crate::common::LedgerArgs,
    /// MCAP recordings of launchbench, or CAN logs: candump, Vector ASC or BLF.
    #[arg(value_name = "RECORDING", required = true)]
    recordings: Vec<PathBuf>,
    /// Of logs holding several buses, the one to read (BLF, ASC: its number, from 1; candump:
    /// the interface). Default: all.
    #[arg(long, value_name = "N")]
    channel: Option<String>,
}

fn list(s: &Option<String>, what: &str) -> Result<Option<Vec<usize>>> {
    s.as_deref()
        .map(|s| identify::parse_list(s).map_err(|e| anyhow::anyhow!("--{what}: {e}")))
        .transpose()
}

/// `identify --json`.
#[derive(serde::Serialize)]
struct Output<'a> {
    config: &'a str,
    recordings: &'a [Recording],
    #[serde(flatten)]
    selection: &'a Selection,
    params: &'a [identify::FittedParam],
    correlation: &'a [Vec<f64>],
    inseparable: &'a [identify::Inseparable],
    trials: &'a [TrialFit],
    held_out: &'a [TrialFit],
    outliers: Vec<usize>,
    on_bound: Vec<&'a str>,
    residual_autocorrelation: f64,
    noise: Option<&'a NoiseEstimate>,
    detect: Option<DetectorSettings>,
    twin_launches: u64,
    iterations: usize,
    reweightings: usize,
    written: Option<String>,
    report: Option<String>,
    elapsed_s: f64,
}

pub fn identify(a: IdentifyArgs) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    if !(a.false_alarm > 0.0 && a.false_alarm < 0.5) {
        bail!(
            "--false-alarm {}: the false-alarm probability per firing must lie in (0, 0.5) (e.g. 1e-4, one false flag in ten thousand nominal firings)",
            a.false_alarm
        );
    }
    let cfg = a.config.load()?;
    let mut identity = a.ledger.identity(&cfg)?;
    // The lists are read before the recordings (each is bounded in length), and held to the
    // recordings' count once it is known.
    let (trials, validate) = (list(&a.trials, "trials")?, list(&a.validate, "validate")?);
    let mut inputs: Vec<Recording> = Vec::new();
    // The outputs, checked before the fit: an earlier report or config is evidence, replaced
    // only with --force; the recordings are never one, nor is one path both.
    let recordings: Vec<&Path> = a.recordings.iter().map(PathBuf::as_path).collect();
    if let Some(path) = &a.write {
        check_not_input_config(&a, path)?;
    }
    let outputs: Vec<PathBuf> = a
        .write
        .iter()
        .cloned()
        .chain(a.report.iter().map(|d| d.join(REPORT_FILE)))
        .collect();
    // Written together at the end, both or neither.
    let mut files = crate::common::Force { force: a.force }
        .outputs(&outputs.iter().map(PathBuf::as_path).collect::<Vec<_>>(), &recordings)?;
    let mut all: Vec<TrialData> = Vec::new();
    let mut sessions: Vec<Session> = Vec::new();
    for path in &a.recordings {
        let bytes = launchbench::shell::input::read_bytes(path, &launchbench::shell::input::RECORDING)
            .with_context(|| format!("{}: cannot read the recording", path.display()))?;
        let session = launchbench::shell::reader::read_channel(path, a.channel.as_deref())?;
        for note in &session.notes {
            eprintln!("identify: {}: {note}", path.display());
        }
        let trials = identify::trials_from_session(&session, &cfg, all.len() + 1);
        inputs.push(Recording {
            path: path.display().to_string(),
            sha256: sha256_hex(&bytes),
            trials: trials.len(),
        });
        all.extend(trials);
        sessions.push(session);
    }
    Recording::check_distinct(&inputs)?;
    if identity.unit.is_none() {
        let ids: Vec<_> = sessions
            .iter()
            .map(|s| launchbench::ledger::Identity::from_metadata(&s.metadata))
            .collect();
        identity.unit = launchbench::ledger::rows::shared_unit(&ids).map_err(anyhow::Error::msg)?;
    }
    for (what, l) in [("trials", &trials), ("validate", &validate)] {
        if let Some(n) = l.iter().flatten().copied().find(|&n| n > all.len()) {
            bail!("--{what}: trial {n}: the recordings hold {} trial(s)", all.len());
        }
    }
    if !all.iter().any(TrialData::has_motion) {
        return Err(identify::IdentifyError::NoMotion.into());
    }
    let sel = identify::select(&all, trials.as_deref(), validate.as_deref())?;
    let (fit_trials, held_trials) = (Selection::pick(&all, &sel.fitted), Selection::pick(&all, &sel.held_out));
    let params = identify::free_params(&cfg, &a.free)?;
    let fit = identify::identify(&cfg, &params, &fit_trials, &held_trials, &FitOptions::default())?;

    // The noise model: the fitted trials as the bench compares them with the fitted config.
    let after = replay_all(&sessions, &fit.fitted);
    let fitted_after = find(&after, &fit_trials);
    let noise = identify::noise_model(&cfg, &params, &fit, &fit_trials, &fitted_after);
    let detect = noise
        .as_ref()
        .map(|n| DetectorSettings::derive(&n.model, a.false_alarm));

    let written = match &a.write {
        Some(path) => {
            let tables = noise.as_ref().zip(detect).map(|(estimate, detect)| NoiseWrite {
                estimate,
                detect,
                recordings: &inputs,
            });
            let text = config_text(&a, &cfg, &fit, &inputs, &sel.fitted, tables.as_ref(), path)?;
            files.write(path, text.as_bytes())?;
            Some(path.clone())
        }
        None => None,
    };
    let report = match &a.report {
        Some(dir) => {
            let before = replay_all(&sessions, &cfg);
            let shown: Vec<TrialData> = fit_trials.iter().chain(&held_trials).cloned().collect();
            let view = ResidualView {
                noise: noise.as_ref(),
                detect: detect.as_ref(),
                before: &find(&before, &shown),
                after: &find(&after, &shown),
            };
            let html = identify_report(&cfg, &fit, &fit_trials, &held_trials, &inputs, &view)?;
            let path = dir.join(REPORT_FILE);
            files.write(&path, html.as_bytes())?;
            Some(path)
        }
        None => None,
    };
    files.commit()?;
    // The fit goes to the ledger, dated by its newest recording (a unit's fits stay in firing
    // order however late they are made).
    if let Some(w) = a.ledger.writer() {
        let shas: Vec<&str> = inputs.iter().map(|i| i.sha256.as_str()).collect();
        let free = a.free.join(",");
        let picked = format!("{:?}", sel.fitted);
        let config_sha = sha256_hex(cfg.text.as_bytes());
        let mut parts = vec![config_sha.as_str(), free.as_str(), picked.as_str()];
        parts.extend(&shas);
        let key = launchbench::ledger::session_key("identify", &parts);
        let started_ns = sessions
            .iter()
            .filter_map(|s| s.metadata.get("started_ns")?.parse::<i64>().ok())
            .max()
            .unwrap_or(launchbench::shell::unix_time_ns() as i64);
        w.session(crate::common::session_row(
            &key,
            "identify",
            &identity,
            None,
            &cfg,
            started_ns as u64,
        ));
        w.rows(
            "the fitted parameters".into(),
            launchbench::ledger::rows::fit_rows(&key, identity.serial(), &fit.params),
        );
        w.finish_session(&key, "fitted", None);
        let problems = w.close();
        for p in &problems {
            eprintln!("ledger: {p}");
        }
    }
    let elapsed_s = started.elapsed().as_secs_f64();
    let mut out = std::io::stdout().lock();
    if a.json {
        let v = Output {
            config: &cfg.origin,
            recordings: &inputs,
            selection: &sel,
            params: &fit.params,
            correlation: &fit.correlation,
            inseparable: &fit.inseparable,
            trials: &fit.trials,
            held_out: &fit.held_out,
            outliers: fit.trials.iter().filter(|t| t.outlier).map(|t| t.trial).collect(),
            on_bound: fit
                .params
                .iter()
                .filter(|p| p.on_bound)
                .map(|p| p.name.as_str())
                .collect(),
            residual_autocorrelation: fit.residual_autocorrelation,
            noise: noise.as_ref(),
            detect,
            twin_launches: fit.evaluations,
            iterations: fit.iterations,
            reweightings: fit.reweightings,
            written: written.as_ref().map(|p| p.display().to_string()),
            report: report.as_ref().map(|p| p.display().to_string()),
            elapsed_s,
        };
        crate::common::print_json(&v)?;
    } else {
        print_text(&mut out, &fit, &inputs, &sel)?;
        print_noise(&mut out, noise.as_ref(), detect.as_ref())?;
        if let Some(p) = &written {
            writeln!(out, "wrote {}", p.display())?;
        }
        if let Some(p) = &report {
            writeln!(out, "report: {}", p.display())?;
        }
        writeln!(
            out,
            "identified in {elapsed_s:.2} s: {} twin launches, {} iterations, {} reweightings",
            fit.evaluations, fit.iterations, fit.reweightings
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

fn print_text(out: &mut impl Write, fit: &Fit, inputs: &[Recording], sel: &Selection) -> Result<()> {
    let (fit_numbers, held_numbers, skipped) = (&sel.fitted, &sel.held_out, &sel.skipped_without_motion);
    let nums = |v: &[usize]| v.iter().map(usize::to_string).collect::<Vec<_>>().join(", ");
    for i in inputs {
        writeln!(out, "{}: {} trial(s), sha256 {}", i.path, i.trials, i.sha256)?;
    }
    write!(out, "fitted trials {}", nums(fit_numbers))?;
    if !held_numbers.is_empty() {
        write!(out, "; held out {}", nums(held_numbers))?;
    }
    if !skipped.is_empty() {
        write!(out, "; skipped (no motion) {}", nums(skipped))?;
    }
    writeln!(out)?;
    writeln!(
        out,
        "\n  {:<24} {:>12} {:>12} {:>12}   bounds",
        "parameter", "config", "fitted", "std. error"
    )?;
    for p in &fit.params {
        writeln!(
            out,
            "  {:<24} {:>12} {:>12.6} {:>12.6}   {}{}",
            p.name,
            p.initial,
            p.value,
            p.standard_error,
            p.allowed,
            if p.on_bound { "  ON ITS BOUND" } else { "" }
        )?;
    }
    let n = fit.params.len();
    for i in 0..n {
        for j in i + 1..n {
            writeln!(
                out,
                "  correlation {} ~ {}: {:.3}",
                fit.params[i].name, fit.params[j].name, fit.correlation[i][j]
            )?;
        }
    }
    for s in &fit.inseparable {
        writeln!(out, "\n{}", s.describe())?;
    }
    writeln!(
        out,
        "\n  {:>5}  {:<22} {:>7} {:>6} {:>8}  {:>26}  {:>22}  {:>20}  {:>6}",
        "trial",
        "source",
        "p [kPa]",
        "m [kg]",
        "v [m/s]",
        "twin v before → after",
        "v RMS [m/s] bef → aft",
        "p RMS [kPa] bef → aft",
        "weight"
    )?;
    let row = |out: &mut dyn Write, t: &TrialFit| -> std::io::Result<()> {
        writeln!(
            out,
            "  {:>5}  {:<22} {:>7.1} {:>6.2} {:>8.3}  {:>26}  {:>22}  {:>20}  {:>6}{}",
            t.trial,
            format!("{} #{}", file_name(Path::new(&t.source)), t.source_trial),
            t.inflation_pressure_pa / 1e3,
            t.uav_mass_kg,
            t.measured_launch_velocity_mps,
            format!(
                "{} → {}",
                pct(t.launch_velocity_error_before_rel),
                pct(t.launch_velocity_error_after_rel)
            ),
            format!("{:.3} → {:.3}", t.velocity_rms_before_mps, t.velocity_rms_after_mps),
            format!(
                "{:.2} → {:.2}",
                t.pressure_rms_before_pa / 1e3,
                t.pressure_rms_after_pa / 1e3
            ),
            if t.held_out {
                "—".to_string()
            } else {
                format!("{:.3}", t.weight)
            },
            if t.held_out {
                "  held out"
            } else if t.outlier {
                "  OUTLIER"
            } else {
                ""
            }
        )
    };
    for t in fit.trials.iter().chain(&fit.held_out) {
        row(out, t)?;
    }
    if !fit.held_out.is_empty() {
        let worst = fit
            .held_out
            .iter()
            .map(|t| t.launch_velocity_error_after_rel.abs())
            .fold(0.0, f64::max);
        writeln!(
            out,
            "\nheld out: the fitted twin predicts their launch velocity within {:.3} % (the config as given: {:.3} %)",
            worst * 100.0,
            fit.held_out
                .iter()
                .map(|t| t.launch_velocity_error_before_rel.abs())
                .fold(0.0, f64::max)
                * 100.0
        )?;
    }
    for t in fit.trials.iter().filter(|t| t.outlier) {
        writeln!(
            out,
            "\noutlier: trial {} ({} trial {}): its residuals are {:.1}× the median trial's, weighed down to {:.4}; \
             it did not behave like the other firings (a fault on that firing?{})",
            t.trial,
            t.source,
            t.source_trial,
            t.rms_ratio,
            t.weight,
            if t.flags.is_empty() {
                String::new()
            } else {
                format!(" the bench flagged: {}", t.flags.join(", "))
            }
        )?;
    }
    for p in fit.params.iter().filter(|p| p.on_bound) {
        writeln!(
            out,
            "\nwarning: {} = {} sits on its bound {}: the firings ask for a value beyond what the config allows, \
             and its standard error does not hold there; another parameter may be missing from --free",
            p.name, p.value, p.allowed
        )?;
    }
    writeln!(
        out,
        "\n(standard errors allow for the residuals' autocorrelation, {:.3})",
        fit.residual_autocorrelation
    )?;
    Ok(())
}

/// Each session replayed with `cfg`: its source and its trials' residuals.
fn replay_all<'s>(sessions: &'s [Session], cfg: &BenchConfig) -> Vec<(&'s str, Vec<TrialResiduals>)> {
    sessions
        .iter()
        .map(|s| (s.source.as_str(), identify::residuals_from_session(s, cfg)))
        .collect()
}

/// Each trial's replayed residuals (by its source and its trial number there), if found.
fn find<'r>(replayed: &'r [(&str, Vec<TrialResiduals>)], trials: &[TrialData]) -> Vec<Option<&'r TrialResiduals>> {
    trials
        .iter()
        .map(|t| {
            replayed
                .iter()
                .filter(|(source, _)| *source == t.source)
                .flat_map(|(_, r)| r)
                .find(|r| r.source_trial == t.source_trial)
        })
        .collect()
}

fn print_noise(out: &mut impl Write, noise: Option<&NoiseEstimate>, detect: Option<&DetectorSettings>) -> Result<()> {
    let Some(n) = noise else {
        writeln!(
            out,
            "\nno noise model: no fitted trial (outliers left out) was found replaying the recordings"
        )?;
        return Ok(());
    };
    let trials: Vec<String> = n.trials.iter().map(usize::to_string).collect();
    writeln!(
        out,
        "\nnoise model (residual = measured − twin; trial(s) {} replayed with the fitted config):",
        trials.join(", ")
    )?;
    writeln!(
        out,
        "  {:<18} {:>28} {:>14} {:>7} {:>13} {:>8}",
        "channel", "bias ± s.e.", "σ", "ρ₁", "n_eff/firing", "samples"
    )?;
    for q in Quantity::ALL {
        let c = n.model.channel(q);
        let u = q.unit();
        writeln!(
            out,
            "  {:<18} {:>28} {:>14} {:>7.3} {:>13.1} {:>8}",
            channel_name(q),
            format!("{} ± {} {u}", sig(c.bias, 3), sig(n.bias_standard_error[q as usize], 2)),
            format!("{} {u}", sig(c.sigma, 3)),
            c.rho1,
            c.n_eff,
            n.samples[q as usize]
        )?;
    }
    for (name, unit, f, b) in n.figures() {
        writeln!(
            out,
            "  {:<18} {:>28} {:>14}   {} firing(s), σ set by the {} (firings' s {}; floor {})",
            name,
            format!("{} {unit}", sig(f.bias, 3)),
            format!("{} {unit}", sig(f.sigma, 3)),
            f.firings,
            b.set_by,
            sig(b.sample_sigma, 2),
            sig(b.floor, 2)
        )?;
    }
    if let Some(d) = detect {
        writeln!(
            out,
            "detectors for {} false flags per firing: CUSUM k/h {}; end-of-firing |z| > {:.3}",
            d.false_alarm_per_firing,
            d.cusum_summary(),
            d.end_z
        )?;
    }
    Ok(())
}

/// The input config as --write's target only with --force.
fn check_not_input_config(a: &IdentifyArgs, path: &Path) -> Result<()> {
    let same_as_input = matches!((path.canonicalize(), a.config.config.canonicalize()), (Ok(p), Ok(c)) if p == c);
    if same_as_input && !a.force {
        bail!(
            "--write {} is the input config: give --force to overwrite it",
            path.display()
        );
    }
    Ok(())
}

/// The config with the fitted values (and the noise model), as it will be written at `path`.
fn config_text(
    a: &IdentifyArgs,
    cfg: &BenchConfig,
    fit: &Fit,
    inputs: &[Recording],
    fit_numbers: &[usize],
    noise: Option<&NoiseWrite<'_>>,
    path: &Path,
) -> Result<String> {
    // Writing the fitted values back into the config itself is allowed, with --force (like
    // calibrate --write); the recordings are never an output.
    let recordings: Vec<&Path> = a.recordings.iter().map(PathBuf::as_path).collect();
    check_not_input_config(a, path)?;
    crate::common::Force { force: a.force }.check(path, &recordings)?;
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let mut note = vec![format!(
        "launchbench identify, {}: {} fitted to trial(s) {} of",
        crate::common::utc_date(now),
        fit.params
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        fit_numbers.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")
    )];
    for i in inputs {
        note.push(format!("  {} (sha256 {})", file_name(Path::new(&i.path)), i.sha256));
    }
    for p in &fit.params {
        note.push(format!(
            "  {} = {:.6} ± {:.6} (was {})",
            p.name, p.value, p.standard_error, p.initial
        ));
    }
    note.push(format!("starting from {}", cfg.origin));
    let text = identify::write_config(fit, &note, noise)?;
    // The written file must load as it stands, where it stands (its DBC found from there).
    let text = launchbench::shell::files::relocate_config(&text, &a.config.config, path)
        .context("the written config does not validate")?;
    Ok(text)
}
