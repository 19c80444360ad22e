//! `launchbench power`: the bench's detection power for a config, by Monte-Carlo lock-step
//! firings (parse, run, print).

use crate::common::{print_json, ConfigArgs, Force};
use anyhow::{Context, Result};
use clap::Args;
use launchbench::power::{self, PowerPlan, Timeline, Variation};
use launchbench::shell::power as shell_power;
use std::path::PathBuf;
use std::process::ExitCode;

/// The bench's detection power: what it catches and how often it flags falsely.
///
/// Nominal firings of the virtual launcher over varied conditions (inflation pressure, UAV
/// mass, a plant a little off its twin, sensor noise, the launcher's stalls), then each fault
/// over a grid of magnitudes, all in lock step, in parallel, judged by the config's bench.
/// Prints P_D against magnitude (with its 95 % interval and the launch-velocity deficit each
/// magnitude causes), the minimum detectable magnitudes, false flags per 1 000 nominal firings
/// with a 95 % upper bound, an ROC per detector, and the same for the hand-set tubes alone from
/// the same firings.
///
/// Examples:
///   launchbench power --config bench-configs/reference.toml
///   launchbench power --config unit7.toml --faults efficiency,friction --firings 400 --report power/
///   launchbench power --config unit7.toml --magnitudes friction=0:20:40:80 --json
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct PowerArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Faults to sweep, comma-separated (leak, efficiency, friction, cable-slip, pressure-bias,
    /// encoder-stuck, encoder-dropout); default all.
    #[arg(long, value_name = "LIST", default_value = "all")]
    faults: String,
    /// Firings at each magnitude of each fault.
    #[arg(long, value_name = "N", default_value_t = 200)]
    firings: u32,
    /// Nominal firings (the false flags).
    #[arg(long, value_name = "N", default_value_t = 1000)]
    nominal: u32,
    /// Derive the detectors' thresholds from the config's noise model for this false-alarm
    /// probability per nominal firing, instead of the config's own [detect] table (the
    /// thresholds a trial is judged with). Without [detect], the default is 0.001; without a
    /// noise model, the tubes judge and this changes nothing.
    #[arg(long, value_name = "P")]
    false_alarm: Option<f64>,
    /// Seed of the run: each firing is drawn from (seed, its index).
    #[arg(long, value_name = "S", default_value_t = 1)]
    seed: u64,
    /// A fault's grid instead of its default, FAMILY=M1:M2:… (repeatable), e.g. friction=0:50:100.
    #[arg(long, value_name = "FAMILY=M1:M2:…")]
    magnitudes: Vec<String>,
    /// The virtual launcher's plant differs from the config's twin by this (repeatable, like
    /// --set), e.g. --plant-set cylinder.efficiency=0.82: a unit that is not its twin. The
    /// nominal variation perturbs it further.
    #[arg(long = "plant-set", value_name = "KEY=VALUE")]
    plant_set: Vec<launchbench::config::Override>,
    /// Seconds each firing waits armed before the fire command (the procedure judged: the
    /// leak check's power grows with the wait; a 1 %/s leak needs about 0.26 s at 1 kHz).
    #[arg(long, value_name = "S", default_value_t = Timeline::default().armed_s)]
    armed: f64,
    /// Write power.json and power.html into this directory.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    #[command(flatten)]
    force: Force,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// The most firings one `power` run makes.
const MAX_FIRINGS: u64 = 1_000_000;

pub fn power(a: PowerArgs) -> Result<ExitCode> {
    let mut cfg = a.config.load()?;
    let mut plant_overrides = a.config.set.clone();
    plant_overrides.extend(a.plant_set.iter().cloned());
    let plant = launchbench::shell::files::load_config(&a.config.config, &plant_overrides)
        .context("the plant's config (--plant-set)")?;
    if let Some(p) = a.false_alarm.filter(|p| !(*p > 0.0 && *p < 1.0)) {
        anyhow::bail!("--false-alarm {p}: a probability in (0, 1)");
    }
    if !(a.armed > 0.0 && a.armed <= 10.0) {
        anyhow::bail!("--armed {}: seconds armed before the fire command, in (0, 10]", a.armed);
    }
    if a.firings == 0 || a.nominal == 0 {
        anyhow::bail!(power::PowerError::NoFirings(a.firings.min(a.nominal)));
    }
    let families = power::parse_families(&a.faults)?;
    let mut faults: Vec<_> = families.iter().map(|f| (*f, f.default_grid())).collect();
    for spec in &a.magnitudes {
        let (family, grid) = power::parse_grid(spec)?;
        match faults.iter_mut().find(|(f, _)| *f == family) {
            Some(slot) => slot.1 = grid,
            None => faults.push((family, grid)),
        }
    }
    if let Some(dir) = &a.report {
        // An earlier report is evidence: checked before the run, replaced only with --force.
        for name in [shell_power::POWER_JSON, shell_power::POWER_HTML] {
            a.force.check(&dir.join(name), &[&a.config.config])?;
        }
    }
    let (detect, detectors) = power::judged_by(cfg.bench.noise.as_ref(), cfg.bench.detect, a.false_alarm);
    cfg.bench.detect = detect;
    let plan = PowerPlan {
        seed: a.seed,
        nominal_firings: a.nominal,
        firings_per_point: a.firings,
        faults,
        variation: Variation::around(&cfg),
        timeline: Timeline {
            armed_s: a.armed,
            ..Timeline::default()
        },
    };
    // Counted before the run's list of firings is made: a count from the command line must not
    // become an allocation the machine cannot make.
    let total: u64 = plan.points().iter().map(|p| p.firings as u64).sum();
    if total > MAX_FIRINGS {
        anyhow::bail!(
            "{total} firings asked for (--nominal, --firings, the grids); at most {MAX_FIRINGS} in one run (about 30 min on 2 cores)"
        );
    }
    eprintln!(
        "power: {} firings ({} nominal, {} per magnitude) on {} threads…",
        plan.jobs().len(),
        plan.nominal_firings,
        plan.firings_per_point,
        rayon::current_num_threads()
    );
    let detectors = if a.plant_set.is_empty() {
        detectors
    } else {
        let set: Vec<String> = a.plant_set.iter().map(|o| o.to_string()).collect();
        format!("{detectors}; the plant differs from the twin by {}", set.join(", "))
    };
    let report = shell_power::run_on(&cfg, &plant, &plan, &detectors);
    if let Some(dir) = &a.report {
        shell_power::write_report(dir, &report, a.force.force)
            .with_context(|| format!("writing the report into {}", dir.display()))?;
        eprintln!("report: {}", dir.join(shell_power::POWER_HTML).display());
    }
    if a.json {
        print_json(&report)?;
    } else {
        print!("{}", shell_power::text(&report));
    }
    Ok(ExitCode::SUCCESS)
}
