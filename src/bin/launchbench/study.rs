//! `launchbench sweep` and `launchbench optimize`: the paper's Sect. 4 design studies.

use crate::common::ConfigArgs;
use anyhow::{bail, Context, Result};
use clap::Args;
use launchbench::design::study::{self, Axis, Design, OptimizeSpec, Sweep, Variable};
use launchbench::model::{LaunchMetrics, ModelKind};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Sweep design variables over a grid and tabulate the launch figures.
///
/// Each --vary NAME=FROM:TO:STEPS adds an axis (STEPS values from FROM to TO inclusive); the
/// grid is their product and runs in parallel on all cores. NAME is V (cylinder volume, m³),
/// S (piston area, m²), P0 (inflation pressure, Pa gauge), alpha (launch angle, °), u (lower to
/// upper slider mass ratio, their total held fixed) or any numeric config key. Values the config
/// would refuse are refused, naming the field; points where the launcher does not launch are
/// listed as such.
///
/// --plot draws one axis as curves of maximum overload and launch velocity, two axes as a heat
/// map of maximum overload (the paper's Fig. 9), and one axis with --curves as a(t) curves per
/// value (the paper's Fig. 10). A one-axis table also gives the change of the maximum
/// acceleration from each value to the next.
///
/// Examples:
///   launchbench sweep --config bench-configs/reference.toml --vary P0=0.22e6:0.581e6:20 --vary S=0.032:0.072:20 --plot fig9.svg
///   launchbench sweep --config bench-configs/reference.toml --vary u=0.2:0.6:5 --curves --plot fig10.svg
///   launchbench sweep --config bench-configs/reference.toml --model plant --vary alpha=20:30:6 --json
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct SweepArgs {
    #[command(flatten)]
    cfg: ConfigArgs,
    /// Which model to run.
    #[arg(long, value_enum, default_value = "twin")]
    model: ModelKind,
    /// An axis of the grid: NAME=FROM:TO:STEPS (repeatable).
    #[arg(long, value_name = "NAME=FROM:TO:STEPS", required = true)]
    vary: Vec<Axis>,
    /// Keep the a(t) curves (one axis only) for --plot.
    #[arg(long)]
    curves: bool,
    /// Write one row per grid point as CSV.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Draw the sweep as an SVG (see above for what is drawn).
    #[arg(long, value_name = "FILE.svg")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    out: crate::common::Force,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
}

const METRIC_COLUMNS: &str =
    "launch_velocity_mps,max_acceleration_mps2,max_overload_g,launch_distance_m,launch_time_s,acceleration_fluctuation_mps2";

pub fn sweep(a: SweepArgs) -> Result<ExitCode> {
    // Checked together before the sweep (the same path twice refused), written all or none.
    let paths: Vec<&Path> = a.csv.iter().chain(&a.plot).map(PathBuf::as_path).collect();
    let mut files = a.out.outputs(&paths, &[&a.cfg.config])?;
    if a.curves && a.vary.len() != 1 {
        bail!("--curves draws a(t) per value of one variable: give exactly one --vary");
    }
    if a.plot.is_some() && a.vary.len() > 2 {
        bail!("--plot draws one or two variables; this sweep has {}", a.vary.len());
    }
    let cfg = a.cfg.load()?;
    let started = std::time::Instant::now();
    let sw = study::sweep(&cfg, &a.vary, a.model, a.curves)?;
    let elapsed = started.elapsed().as_secs_f64();
    let mut out = std::io::stdout().lock();
    if a.json {
        crate::common::print_json(&sweep_json(&sw, elapsed))?;
    } else {
        write!(out, "{}", sweep_table(&sw))?;
        writeln!(
            out,
            "{} points of the {} model in {:.2} s on {} threads",
            sw.points.len(),
            sw.kind.name(),
            elapsed,
            rayon::current_num_threads()
        )?;
    }
    if let Some(path) = &a.csv {
        let mut w = Vec::new();
        let names: Vec<&str> = sw.axes.iter().map(|x| x.variable.name()).collect();
        writeln!(w, "{},{METRIC_COLUMNS},error", names.join(","))?;
        for p in &sw.points {
            let vals: Vec<String> = p.values.iter().map(|v| v.to_string()).collect();
            match &p.outcome {
                Ok(m) => writeln!(
                    w,
                    "{},{},{},{},{},{},{},",
                    vals.join(","),
                    m.launch_velocity_mps,
                    m.max_acceleration_mps2,
                    m.max_overload_g,
                    m.launch_distance_m,
                    m.launch_time_s,
                    m.acceleration_fluctuation_mps2
                )?,
                Err(e) => writeln!(w, "{},,,,,,,\"{e}\"", vals.join(","))?,
            }
        }
        files.write(path, &w)?;
    }
    if let Some(path) = &a.plot {
        let svg = launchbench::shell::plot::sweep_svg(&sw).with_context(|| format!("drawing {}", path.display()))?;
        files.write(path, svg.as_bytes())?;
    }
    files.commit()?;
    Ok(ExitCode::SUCCESS)
}

fn sweep_table(sw: &Sweep) -> String {
    let mut s = String::new();
    for a in &sw.axes {
        s += &format!("{:>14} ", a.variable.label());
    }
    s += &format!(
        "{:>10} {:>10} {:>9} {:>8} {:>8} {:>11}",
        "v [m/s]", "a_max", "n_max [g]", "d [m]", "T [s]", "fluct."
    );
    let one_axis = sw.axes.len() == 1;
    if one_axis {
        s += &format!(" {:>10}", "Δa_max %");
    }
    s += "\n";
    let mut prev: Option<f64> = None;
    for p in &sw.points {
        for v in &p.values {
            s += &format!("{:>14.6} ", v);
        }
        match &p.outcome {
            Ok(m) => {
                s += &format!(
                    "{:>10.3} {:>10.2} {:>9.3} {:>8.3} {:>8.4} {:>11.2}",
                    m.launch_velocity_mps,
                    m.max_acceleration_mps2,
                    m.max_overload_g,
                    m.launch_distance_m,
                    m.launch_time_s,
                    m.acceleration_fluctuation_mps2
                );
                if one_axis {
                    match prev {
                        Some(a0) => s += &format!(" {:>+10.2}", (m.max_acceleration_mps2 - a0) / a0 * 100.0),
                        None => s += &format!(" {:>10}", "-"),
                    }
                    prev = Some(m.max_acceleration_mps2);
                }
            }
            Err(e) => {
                s += &format!("  does not launch: {e}");
                prev = None;
            }
        }
        s += "\n";
    }
    s
}

/// `sweep --json`.
#[derive(serde::Serialize)]
struct SweepJson<'a> {
    model: &'static str,
    axes: Vec<AxisJson<'a>>,
    points: Vec<PointJson>,
    elapsed_s: f64,
}

#[derive(serde::Serialize)]
struct AxisJson<'a> {
    name: &'a str,
    from: f64,
    to: f64,
    steps: usize,
}

/// A grid point: its figures, or why the model did not launch there.
#[derive(serde::Serialize)]
struct PointJson {
    #[serde(flatten)]
    metrics: Option<LaunchMetrics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    values: BTreeMap<String, f64>,
}

fn sweep_json(sw: &Sweep, elapsed_s: f64) -> SweepJson<'_> {
    SweepJson {
        model: sw.kind.name(),
        axes: sw
            .axes
            .iter()
            .map(|a| AxisJson {
                name: a.variable.name(),
                from: a.from,
                to: a.to,
                steps: a.steps,
            })
            .collect(),
        points: sw
            .points
            .iter()
            .map(|p| PointJson {
                metrics: p.outcome.as_ref().ok().copied(),
                error: p.outcome.as_ref().err().map(ToString::to_string),
                values: sw
                    .axes
                    .iter()
                    .zip(&p.values)
                    .map(|(a, v)| (a.variable.name().to_string(), *v))
                    .collect(),
            })
            .collect(),
        elapsed_s,
    }
}

/// `optimize --json`.
#[derive(serde::Serialize)]
struct OptimizeJson<'a> {
    model: &'static str,
    before: DesignJson<'a>,
    after: DesignJson<'a>,
    change_percent: BTreeMap<&'static str, f64>,
    feasible: bool,
    velocity_window_mps: [f64; 2],
    evaluations: u64,
    elapsed_s: f64,
    wedge: Option<WedgeJson<'a>>,
}

#[derive(serde::Serialize)]
struct DesignJson<'a> {
    #[serde(flatten)]
    metrics: &'a LaunchMetrics,
    variables: BTreeMap<&'a str, f64>,
    piston_stroke_m: f64,
}

impl<'a> DesignJson<'a> {
    fn of(d: &'a Design) -> DesignJson<'a> {
        DesignJson {
            metrics: &d.metrics,
            variables: d.variables.iter().map(|(n, v)| (n.as_str(), *v)).collect(),
            piston_stroke_m: d.piston_stroke_m,
        }
    }
}

#[derive(serde::Serialize)]
struct WedgeJson<'a> {
    bound: &'a study::WedgeBound,
    shape: Option<String>,
}

/// Minimise the peak acceleration with the launch velocity held in a window.
///
/// The window is [27, 27.2] m/s by default (the paper's Eq. 9).
///
/// The paper's optimisation (Sect. 4, Eqs. 7–9): the design variables (by default V, S, P0 and u,
/// as in Eq. 7) move within Table 3's ranges; argmin's Nelder–Mead searches from several starts
/// in parallel. Prints the variables before and after (Table 4) and the maximum acceleration,
/// acceleration time and fluctuation before and after with the change in percent (Table 5).
///
/// --wedge shapes the wedge profile too, designed backwards from a target acceleration along the
/// rail. The launch distance and the piston stroke may not exceed the base design's (the rail
/// and the cylinder's rod stay as built); the result is reported against the physical bound
/// v²/(2d), the least peak acceleration that reaches v within d.
///
/// --write saves the optimised launcher as a bench config (the base file with the new values)
/// that `simulate` and `run` accept as is. Exit code 0 when the optimum meets the constraints,
/// 1 when it does not, 2 on error.
///
/// Examples:
///   launchbench optimize --config bench-configs/reference.toml
///   launchbench optimize --config bench-configs/reference.toml --wedge --write optimised.toml
///   launchbench optimize --config bench-configs/reference.toml --vary P0,V --model plant --json
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct OptimizeArgs {
    #[command(flatten)]
    cfg: ConfigArgs,
    /// Which model to optimise.
    #[arg(long, value_enum, default_value = "twin")]
    model: ModelKind,
    /// Design variables to vary, comma-separated, from V, S, P0, alpha, u; `none` with --wedge
    /// varies the wedge alone.
    #[arg(long, value_name = "LIST", value_delimiter = ',', default_value = "V,S,P0,u")]
    vary: Vec<String>,
    /// Shape the wedge profile too.
    #[arg(long)]
    wedge: bool,
    /// Lowest acceptable launch velocity [m/s].
    #[arg(long, value_name = "MPS", default_value_t = 27.0, value_parser = crate::common::positive)]
    min_velocity: f64,
    /// Highest acceptable launch velocity [m/s].
    #[arg(long, value_name = "MPS", default_value_t = 27.2, value_parser = crate::common::positive)]
    max_velocity: f64,
    /// Write the optimised launcher as a bench config here.
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
    #[command(flatten)]
    out: crate::common::Force,
    /// Print JSON (`before`, `after`, `change_percent`, …) instead of the tables.
    #[arg(long)]
    json: bool,
}

pub fn optimize(a: OptimizeArgs) -> Result<ExitCode> {
    let mut files = a.out.outputs(
        &a.write.iter().map(PathBuf::as_path).collect::<Vec<_>>(),
        &[&a.cfg.config],
    )?;
    let variables = if a.vary.len() == 1 && a.vary[0] == "none" {
        Vec::new()
    } else {
        a.vary
            .iter()
            .map(|n| Variable::parse(n))
            .collect::<Result<Vec<_>, _>>()?
    };
    let cfg = a.cfg.load()?;
    let spec = OptimizeSpec {
        kind: a.model,
        variables,
        wedge: a.wedge,
        velocity_window_mps: (a.min_velocity, a.max_velocity),
    };
    let started = std::time::Instant::now();
    let opt = study::optimize(&cfg, &spec)?;
    let elapsed = started.elapsed().as_secs_f64();
    let mut out = std::io::stdout().lock();
    let change = |f: fn(&LaunchMetrics) -> f64| {
        let (b, x) = (f(&opt.before.metrics), f(&opt.after.metrics));
        (x - b) / b * 100.0
    };
    type Pick = fn(&LaunchMetrics) -> f64;
    let rows: [(&str, &str, Pick); 4] = [
        ("max acceleration", "max_acceleration_mps2", |m| m.max_acceleration_mps2),
        ("launch velocity", "launch_velocity_mps", |m| m.launch_velocity_mps),
        ("acceleration time", "launch_time_s", |m| m.launch_time_s),
        ("acceleration fluctuation", "acceleration_fluctuation_mps2", |m| {
            m.acceleration_fluctuation_mps2
        }),
    ];
    if a.json {
        let v = OptimizeJson {
            model: a.model.name(),
            before: DesignJson::of(&opt.before),
            after: DesignJson::of(&opt.after),
            change_percent: rows.iter().map(|(_, k, f)| (*k, change(*f))).collect(),
            feasible: opt.feasible,
            velocity_window_mps: [a.min_velocity, a.max_velocity],
            evaluations: opt.evaluations,
            elapsed_s: elapsed,
            wedge: opt.bound.as_ref().map(|b| WedgeJson {
                bound: b,
                shape: opt.shape.map(|s| format!("{s:?}")),
            }),
        };
        crate::common::print_json(&v)?;
    } else {
        writeln!(
            out,
            "{} model, launch velocity held in [{}, {}] m/s",
            a.model.name(),
            a.min_velocity,
            a.max_velocity
        )?;
        writeln!(out, "\ndesign variables (Table 4)")?;
        writeln!(out, "  {:<28} {:>12} {:>12}", "variable", "before", "after")?;
        for ((n, b), (_, x)) in opt.before.variables.iter().zip(&opt.after.variables) {
            let label = Variable::parse(n).map(|v| v.label()).unwrap_or_else(|_| n.clone());
            writeln!(out, "  {:<28} {:>12.6} {:>12.6}", label, b, x)?;
        }
        if a.wedge {
            writeln!(
                out,
                "  {:<28} {:>12} {:>12}",
                "wedge profile",
                format!("{} knots", opt.before.config.launcher.wedge.knots_m().len()),
                format!("{} knots", opt.after.config.launcher.wedge.knots_m().len())
            )?;
            writeln!(
                out,
                "  {:<28} {:>12.4} {:>12.4}",
                "piston stroke used [m]", opt.before.piston_stroke_m, opt.after.piston_stroke_m
            )?;
        }
        writeln!(out, "\nresults (Table 5)")?;
        writeln!(
            out,
            "  {:<28} {:>12} {:>12} {:>9}",
            "figure", "before", "after", "change %"
        )?;
        let units = ["m/s²", "m/s", "s", "m/s²"];
        for ((name, _, f), unit) in rows.iter().zip(units) {
            writeln!(
                out,
                "  {:<28} {:>12.3} {:>12.3} {:>+9.2}",
                format!("{name} [{unit}]"),
                f(&opt.before.metrics),
                f(&opt.after.metrics),
                change(*f)
            )?;
        }
        if let Some(b) = &opt.bound {
            writeln!(out, "\nagainst the physical bound v²/(2d)")?;
            writeln!(
                out,
                "  {:.1} m/s² for {} m/s over {:.3} m: peak is {:.3}× the bound",
                b.bound_mps2, a.min_velocity, b.max_launch_distance_m, b.ratio
            )?;
            writeln!(
                out,
                "  {:.1} m/s² for the achieved {:.3} m/s over {:.3} m: {:.3}×",
                b.achieved_bound_mps2,
                opt.after.metrics.launch_velocity_mps,
                opt.after.metrics.launch_distance_m,
                b.achieved_ratio
            )?;
            writeln!(
                out,
                "  held: launch distance ≤ {:.3} m, piston stroke ≤ {:.4} m, P0 and V within Table 3",
                b.max_launch_distance_m, b.max_piston_stroke_m
            )?;
        }
        writeln!(
            out,
            "\n{} evaluations in {:.1} s; constraints {}",
            opt.evaluations,
            elapsed,
            if opt.feasible { "met" } else { "NOT met" }
        )?;
    }
    if let Some(path) = &a.write {
        let text = study::config_text(&opt.after, a.wedge)?;
        let text = launchbench::shell::files::relocate_config(&text, &a.cfg.config, path)
            .context("the optimised config does not validate")?;
        files.write(path, text.as_bytes())?;
        files.commit()?;
        if !a.json {
            writeln!(out, "wrote {}", path.display())?;
        }
    }
    Ok(if opt.feasible {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
