//! `launchbench simulate` and `launchbench calibrate`.

use crate::common::ConfigArgs;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use launchbench::design::paper;
use launchbench::model::{self, Curves, LaunchMetrics, ModelKind};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelChoice {
    /// The one-degree-of-freedom Lagrange model (the digital twin).
    Twin,
    /// The multi-body model with cable compliance and friction (what the virtual launcher runs).
    Plant,
    /// Both, side by side.
    Both,
}

/// Simulate one launch and compare it with the paper's figures.
///
/// Prints, for each model, the launch velocity, maximum overload, maximum acceleration, launch
/// distance, launch time and acceleration fluctuation beside the paper's value (Sect. 3) and the
/// difference in percent.
///
/// Examples:
///   launchbench simulate --config bench-configs/reference.toml
///   launchbench simulate --config bench-configs/reference.toml --model both --json
///   launchbench simulate --config bench-configs/reference.toml --set cylinder.inflation_pressure_pa=450000
///   launchbench simulate --config bench-configs/reference.toml --model plant --plot launch.svg --csv launch.csv
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct SimulateArgs {
    #[command(flatten)]
    cfg: ConfigArgs,
    /// Which model to run.
    #[arg(long, value_enum, default_value = "both")]
    model: ModelChoice,
    /// Print JSON instead of the table: one object per model, an array when both run.
    #[arg(long)]
    json: bool,
    /// Write the curves (t, x, v, a of both sliders, cylinder pressure) as CSV.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Draw v(t) and a(t) as an SVG (both sliders for the plant).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    out: crate::common::Force,
}

fn kinds(choice: ModelChoice) -> Vec<ModelKind> {
    match choice {
        ModelChoice::Twin => vec![ModelKind::Twin],
        ModelChoice::Plant => vec![ModelKind::Plant],
        ModelChoice::Both => vec![ModelKind::Twin, ModelKind::Plant],
    }
}

pub fn simulate(a: SimulateArgs) -> Result<ExitCode> {
    // Checked together before the run (the same path twice refused), written all or none.
    let paths: Vec<&Path> = a.csv.iter().chain(&a.plot).map(PathBuf::as_path).collect();
    let mut files = a.out.outputs(&paths, &[&a.cfg.config])?;
    let cfg = a.cfg.load()?;
    let mut runs: Vec<(ModelKind, LaunchMetrics, Curves)> = Vec::new();
    for kind in kinds(a.model) {
        let (m, c) = model::simulate_with_curves(kind, &cfg.launcher, &cfg.solver)
            .with_context(|| format!("{} model", kind.name()))?;
        runs.push((kind, m, c));
    }
    let out = std::io::stdout();
    let mut out = out.lock();
    if a.json {
        let objs: Vec<serde_json::Value> = runs
            .iter()
            .map(|(k, m, _)| {
                serde_json::to_value(MetricsJson {
                    model: k.name(),
                    metrics: m,
                })
            })
            .collect::<Result<_, _>>()?;
        let v = if objs.len() == 1 {
            objs.into_iter().next().unwrap()
        } else {
            serde_json::Value::Array(objs)
        };
        crate::common::print_json(&v)?;
    } else {
        writeln!(out, "{}", table(&runs))?;
    }
    if let Some(path) = &a.csv {
        let mut w = Vec::new();
        writeln!(
            w,
            "model,t_s,upper_x_m,upper_v_mps,upper_a_mps2,lower_x_m,lower_v_mps,lower_a_mps2,pressure_pa"
        )?;
        for (k, _, c) in &runs {
            for s in &c.samples {
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{}",
                    k.name(),
                    s.t_s,
                    s.upper_x_m,
                    s.upper_v_mps,
                    s.upper_a_mps2,
                    s.lower_x_m,
                    s.lower_v_mps,
                    s.lower_a_mps2,
                    s.pressure_pa
                )?;
            }
        }
        files.write(path, &w)?;
    }
    if let Some(path) = &a.plot {
        let series: Vec<(ModelKind, &Curves)> = runs.iter().map(|(k, _, c)| (*k, c)).collect();
        let svg =
            launchbench::shell::plot::launch_svg(&series).with_context(|| format!("drawing {}", path.display()))?;
        files.write(path, svg.as_bytes())?;
    }
    files.commit()?;
    Ok(ExitCode::SUCCESS)
}

/// One model's figures in `simulate --json`.
#[derive(serde::Serialize)]
struct MetricsJson<'a> {
    model: &'static str,
    #[serde(flatten)]
    metrics: &'a LaunchMetrics,
}

fn table(runs: &[(ModelKind, LaunchMetrics, Curves)]) -> String {
    let mut s = String::new();
    for (kind, m, _) in runs {
        let p = match kind {
            ModelKind::Twin => paper::TWIN,
            ModelKind::Plant => paper::PLANT,
        };
        let label = match kind {
            ModelKind::Twin => "twin (Lagrange, Sect. 2.1)",
            ModelKind::Plant => "plant (multi-body, Sect. 2.2)",
        };
        s += &format!("{label}\n");
        s += &format!("  {:<28} {:>10} {:>10} {:>9}\n", "figure", "model", "paper", "diff %");
        let row = |name: &str, unit: &str, got: f64, want: Option<f64>| {
            let name = format!("{name} [{unit}]");
            match want {
                Some(w) => format!(
                    "  {:<28} {:>10.3} {:>10.3} {:>+9.2}\n",
                    name,
                    got,
                    w,
                    (got - w) / w * 100.0
                ),
                None => format!("  {:<28} {:>10.3} {:>10} {:>9}\n", name, got, "-", "-"),
            }
        };
        s += &row(
            "launch velocity",
            "m/s",
            m.launch_velocity_mps,
            Some(p.launch_velocity_mps),
        );
        s += &row("max overload", "g", m.max_overload_g, Some(p.max_overload_g));
        s += &row(
            "max acceleration",
            "m/s²",
            m.max_acceleration_mps2,
            Some(p.max_overload_g * model::STANDARD_GRAVITY_MPS2),
        );
        s += &row("launch distance", "m", m.launch_distance_m, Some(p.launch_distance_m));
        s += &row("launch time", "s", m.launch_time_s, Some(p.launch_time_s));
        s += &row("accel. fluctuation", "m/s²", m.acceleration_fluctuation_mps2, None);
        s += &row("pressure at release", "kPa", m.release_pressure_pa / 1000.0, None);
        s += &format!(
            "  launch ended by: {}\n\n",
            match m.end_reason {
                model::EndReason::PeakVelocity => "peak velocity of the upper slider",
                model::EndReason::RailStop => "rail stop",
            }
        );
    }
    s.trim_end().to_string()
}

/// Re-derive the reference launcher's wedge and cable from the paper.
///
/// Keeps the config's masses, cylinder, angle and friction; fits the wedge profile so the twin
/// reproduces the paper's twin figures (Sect. 3), then the plant's link stiffness, damping and
/// moving mass so the plant reproduces the paper's ADAMS figures. The method is described in
/// the `launchbench::design::calibrate` module. With --write, the result is written as a bench config.
///
/// Example:
///   launchbench calibrate --config bench-configs/reference.toml --write bench-configs/reference.toml
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct CalibrateArgs {
    /// Bench config to start from.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Write the calibrated config here (may be the input file, with --force: the comments are
    /// kept, the calibrated values replaced).
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
    #[command(flatten)]
    out: crate::common::Force,
}

pub fn calibrate(a: CalibrateArgs) -> Result<ExitCode> {
    // Writing the calibration back into its own config is what --write is for.
    let mut files = a
        .out
        .outputs(&a.write.iter().map(PathBuf::as_path).collect::<Vec<_>>(), &[])?;
    let cfg = launchbench::shell::files::load_config(&a.config, &[])?;
    let started = std::time::Instant::now();
    let cal = launchbench::design::calibrate::calibrate(&cfg.launcher, &cfg.solver)?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "calibrated in {:.1} s ({} model evaluations)",
        started.elapsed().as_secs_f64(),
        cal.evaluations
    )?;
    writeln!(out, "target acceleration shape: {:?}", cal.shape)?;
    let runs = vec![
        (ModelKind::Twin, cal.twin, Curves::default()),
        (ModelKind::Plant, cal.plant, Curves::default()),
    ];
    writeln!(out, "{}", table(&runs))?;
    if let Some(path) = &a.write {
        let text = launchbench::design::calibrate::write_config(&cfg, &cal.launcher)?;
        let text = launchbench::shell::files::relocate_config(&text, &a.config, path)
            .context("the calibrated config does not validate")?;
        files.write(path, text.as_bytes())?;
        files.commit()?;
        writeln!(out, "wrote {}", path.display())?;
    }
    Ok(ExitCode::SUCCESS)
}
