//! Design studies (the paper's Sect. 4): sweeps of the design variables and the optimisation of
//! the launcher, on either model. Pure: configs in, metrics out; the CLI draws and writes.
//!
//! **Variables.** The paper's design variables (Table 3) have short names — `V` (cylinder volume,
//! m³), `S` (piston area, m²), `P0` (inflation pressure, Pa gauge), `alpha` (launch angle, degrees,
//! as the config has it) and `u` (the mass ratio of lower to upper slider at a fixed total slider
//! mass) — and any numeric config key (`friction.slider_rail`, `uav.mass_kg`, …) can be varied
//! too. A value is applied as a config override and the config is validated again, so a value a
//! config would refuse is refused here with the same message.
//!
//! **Optimisation** (paper Eqs. 7–9): minimise the maximum acceleration of the UAV subject to the
//! launch velocity staying in [27, 27.2] m/s, the variables within Table 3's ranges. argmin's
//! Nelder–Mead on the variables scaled to [0, 1] by those ranges, with exact (L1) penalties for
//! the velocity window and the box, so the optimum of the penalised cost is feasible once the
//! weight exceeds the constraint's multiplier (about 2 a / v ≈ 13 m/s² per m/s here; we use
//! 1000). Several starts run in parallel; the best feasible one wins.
//!
//! **The wedge** (`wedge = true`): the profile is the real freedom of a wedge launcher. It is
//! designed backwards from a target acceleration along the rail (the calibration's
//! [`calibrate::profile_for`]) and the target's five shape parameters join the search. The
//! physical bound: reaching v over a launch distance d needs a peak of at least v²/(2d). Held
//! fixed while the wedge is free: the launch distance may not exceed the reference's, nor may the
//! piston stroke (the wedge's height at release, which the cylinder's rod length fixes); the
//! pressure and volume stay within Table 3.

use crate::config::{self, BenchConfig, ConfigError, Override};
use crate::design::calibrate::{self, AccelShape};
use crate::model::{self, Curves, LaunchMetrics, ModelError, ModelKind};
use argmin::core::{CostFunction, Executor};
use argmin::solver::neldermead::NelderMead;
use rayon::prelude::*;
use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};

/// A design variable: one of Table 3's, or any numeric config key.
#[derive(Debug, Clone, PartialEq)]
pub enum Variable {
    /// `V`: initial cylinder volume, m³ (`cylinder.volume_m3`).
    Volume,
    /// `S`: piston area, m² (`cylinder.piston_area_m2`).
    PistonArea,
    /// `P0`: inflation pressure, Pa gauge (`cylinder.inflation_pressure_pa`).
    InflationPressure,
    /// `alpha`: launch angle, degrees (`environment.launch_angle_deg`).
    LaunchAngle,
    /// `u`: lower over upper slider mass, their sum held at the config's.
    MassRatio,
    /// Any numeric config key, dotted.
    Key(String),
}

/// What the short names mean (for `--help` and errors).
pub const VARIABLE_HELP: &str = "V (cylinder volume, m³), S (piston area, m²), P0 (inflation pressure, Pa gauge), \
alpha (launch angle, °), u (lower/upper slider mass ratio, total slider mass fixed), or any numeric config key \
such as friction.slider_rail";

#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("{0}")]
    Spec(String),
    #[error("{assignment}: {source}")]
    Config {
        assignment: String,
        #[source]
        source: ConfigError,
    },
    #[error("the {model} model does not launch with the base config: {source}")]
    Base {
        model: &'static str,
        #[source]
        source: ModelError,
    },
    #[error("optimiser failed: {0}")]
    Optimiser(String),
}

impl Variable {
    pub fn parse(name: &str) -> Result<Variable, StudyError> {
        Ok(match name.trim() {
            "V" => Variable::Volume,
            "S" => Variable::PistonArea,
            "P0" => Variable::InflationPressure,
            "alpha" => Variable::LaunchAngle,
            "u" => Variable::MassRatio,
            k if k.contains('.') && !k.split('.').any(str::is_empty) => Variable::Key(k.to_string()),
            other => {
                return Err(StudyError::Spec(format!(
                    "unknown design variable `{other}`: use {VARIABLE_HELP}"
                )))
            }
        })
    }

    /// The short name (or the key).
    pub fn name(&self) -> &str {
        match self {
            Variable::Volume => "V",
            Variable::PistonArea => "S",
            Variable::InflationPressure => "P0",
            Variable::LaunchAngle => "alpha",
            Variable::MassRatio => "u",
            Variable::Key(k) => k,
        }
    }

    /// A label with the unit, for tables and plot axes.
    pub fn label(&self) -> String {
        match self {
            Variable::Volume => "V [m³]".into(),
            Variable::PistonArea => "S [m²]".into(),
            Variable::InflationPressure => "P0 [Pa]".into(),
            Variable::LaunchAngle => "alpha [°]".into(),
            Variable::MassRatio => "u [-]".into(),
            Variable::Key(k) => k.clone(),
        }
    }

    /// Table 3's range, in the variable's units (None for other keys).
    pub fn table3_range(&self) -> Option<(f64, f64)> {
        match self {
            Variable::Volume => Some((33.5e-3, 100.6e-3)),
            Variable::PistonArea => Some((3.2e-2, 7.2e-2)),
            Variable::InflationPressure => Some((0.22e6, 0.581e6)),
            Variable::LaunchAngle => Some((20.0, 30.0)),
            Variable::MassRatio => Some((0.3, 0.6)),
            Variable::Key(_) => None,
        }
    }

    fn key(&self) -> Option<&str> {
        match self {
            Variable::Volume => Some("cylinder.volume_m3"),
            Variable::PistonArea => Some("cylinder.piston_area_m2"),
            Variable::InflationPressure => Some("cylinder.inflation_pressure_pa"),
            Variable::LaunchAngle => Some("environment.launch_angle_deg"),
            Variable::MassRatio => None,
            Variable::Key(k) => Some(k),
        }
    }

    /// The variable's value in `cfg`.
    pub fn value(&self, cfg: &BenchConfig) -> Result<f64, StudyError> {
        let l = &cfg.launcher;
        Ok(match self {
            Variable::Volume => l.cylinder.volume_m3,
            Variable::PistonArea => l.cylinder.piston_area_m2,
            Variable::InflationPressure => l.cylinder.inflation_pressure_pa,
            Variable::LaunchAngle => l.launch_angle_rad.to_degrees(),
            Variable::MassRatio => l.lower_slider_mass_kg / l.upper_slider_mass_kg,
            Variable::Key(k) => key_value(&cfg.text, k)
                .ok_or_else(|| StudyError::Spec(format!("{}: {k}: no numeric value there", cfg.origin)))?,
        })
    }

    fn overrides(&self, value: f64, base: &BenchConfig, out: &mut Vec<Override>) {
        let set = |key: &str, v: f64| Override {
            key: key.to_string(),
            // Debug formatting keeps a decimal point, so TOML reads a float.
            value: format!("{v:?}"),
        };
        match self.key() {
            Some(k) => out.push(set(k, value)),
            None => {
                let l = &base.launcher;
                let total = l.upper_slider_mass_kg + l.lower_slider_mass_kg;
                out.push(set("sliders.upper_mass_kg", total / (1.0 + value)));
                out.push(set("sliders.lower_mass_kg", total * value / (1.0 + value)));
            }
        }
    }
}

impl fmt::Display for Variable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

fn key_value(text: &str, key: &str) -> Option<f64> {
    let doc: toml_edit::DocumentMut = text.parse().ok()?;
    let mut item = doc.as_item();
    for part in key.split('.') {
        item = item.get(part)?;
    }
    item.as_float().or_else(|| item.as_integer().map(|i| i as f64))
}

/// `base` with the variables set to the given values, validated like any config.
pub fn configure(base: &BenchConfig, assignments: &[(&Variable, f64)]) -> Result<BenchConfig, StudyError> {
    let mut overrides = Vec::with_capacity(assignments.len() + 1);
    for (var, value) in assignments {
        if !value.is_finite() {
            return Err(StudyError::Spec(format!("{var}={value}: not a finite number")));
        }
        var.overrides(*value, base, &mut overrides);
    }
    config::parse(&base.origin, &base.text, &overrides).map_err(|source| StudyError::Config {
        assignment: assignments
            .iter()
            .map(|(v, x)| format!("{v}={x}"))
            .collect::<Vec<_>>()
            .join(", "),
        source,
    })
}

/// One swept variable: `NAME=FROM:TO:STEPS`.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub variable: Variable,
    pub from: f64,
    pub to: f64,
    pub steps: usize,
}

impl std::str::FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let usage = || format!("`{s}` is not NAME=FROM:TO:STEPS (e.g. P0=0.22e6:0.581e6:20)");
        let (name, range) = s.split_once('=').ok_or_else(usage)?;
        let variable = Variable::parse(name).map_err(|e| e.to_string())?;
        let parts: Vec<&str> = range.split(':').collect();
        let [from, to, steps] = parts[..] else {
            return Err(usage());
        };
        let num = |t: &str| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("`{t}` in `{s}` is not a finite number"))
        };
        let steps: usize = steps
            .trim()
            .parse()
            .ok()
            .filter(|n| (1..=10_000).contains(n))
            .ok_or_else(|| format!("STEPS in `{s}` must be a whole number from 1 to 10000"))?;
        Ok(Axis {
            variable,
            from: num(from)?,
            to: num(to)?,
            steps,
        })
    }
}

impl Axis {
    /// The values, evenly spaced from `from` to `to` inclusive.
    pub fn values(&self) -> Vec<f64> {
        if self.steps == 1 {
            return vec![self.from];
        }
        let n = (self.steps - 1) as f64;
        (0..self.steps)
            .map(|i| self.from + (self.to - self.from) * i as f64 / n)
            .collect()
    }
}

/// One point of a sweep: the values (in axis order) and what the model made of them.
#[derive(Debug, Clone)]
pub struct SweepPoint {
    pub values: Vec<f64>,
    pub outcome: Result<LaunchMetrics, ModelError>,
    pub curves: Option<Curves>,
}

#[derive(Debug, Clone)]
pub struct Sweep {
    pub axes: Vec<Axis>,
    pub kind: ModelKind,
    /// Row-major over the axes: the last axis varies fastest.
    pub points: Vec<SweepPoint>,
}

/// Most points a sweep may have (a 1000 × 1000 grid).
pub const MAX_SWEEP_POINTS: usize = 1_000_000;

/// Runs `kind` at every point of the grid, in parallel. A value the config refuses ends the sweep
/// with that error; a point where the launcher does not launch is kept, with its model error.
pub fn sweep(base: &BenchConfig, axes: &[Axis], kind: ModelKind, keep_curves: bool) -> Result<Sweep, StudyError> {
    if axes.is_empty() {
        return Err(StudyError::Spec("a sweep needs at least one --vary".into()));
    }
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.variable == a.variable) {
            return Err(StudyError::Spec(format!("{} is varied twice", a.variable)));
        }
    }
    let total = axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.steps));
    let total = total
        .filter(|&n| n <= MAX_SWEEP_POINTS)
        .ok_or_else(|| StudyError::Spec(format!("the grid has more than {MAX_SWEEP_POINTS} points")))?;
    let values: Vec<Vec<f64>> = axes.iter().map(Axis::values).collect();
    let points = (0..total)
        .into_par_iter()
        .map(|index| {
            let mut rest = index;
            let mut at = vec![0.0; axes.len()];
            for (k, vals) in values.iter().enumerate().rev() {
                at[k] = vals[rest % vals.len()];
                rest /= vals.len();
            }
            let assignments: Vec<(&Variable, f64)> = axes.iter().map(|a| &a.variable).zip(at.iter().copied()).collect();
            let cfg = configure(base, &assignments)?;
            let (outcome, curves) = if keep_curves {
                match model::simulate_with_curves(kind, &cfg.launcher, &cfg.solver) {
                    Ok((m, c)) => (Ok(m), Some(c)),
                    Err(e) => (Err(e), None),
                }
            } else {
                (model::simulate(kind, &cfg.launcher, &cfg.solver, &mut ()), None)
            };
            Ok(SweepPoint {
                values: at,
                outcome,
                curves,
            })
        })
        .collect::<Result<Vec<_>, StudyError>>()?;
    Ok(Sweep {
        axes: axes.to_vec(),
        kind,
        points,
    })
}

// ---------------------------------------------------------------------------------------------
// Optimisation.

/// What to optimise.
#[derive(Debug, Clone)]
pub struct OptimizeSpec {
    pub kind: ModelKind,
    /// Table 3 variables to vary (the paper's Eq. 7: V, S, P0, u).
    pub variables: Vec<Variable>,
    /// Also shape the wedge profile.
    pub wedge: bool,
    /// The launch velocity window (paper Eq. 9: 27 to 27.2 m/s).
    pub velocity_window_mps: (f64, f64),
}

impl OptimizeSpec {
    pub fn paper(kind: ModelKind) -> Self {
        OptimizeSpec {
            kind,
            variables: vec![
                Variable::Volume,
                Variable::PistonArea,
                Variable::InflationPressure,
                Variable::MassRatio,
            ],
            wedge: false,
            velocity_window_mps: (27.0, 27.2),
        }
    }
}

/// One design and how it launches.
#[derive(Debug, Clone)]
pub struct Design {
    /// The varied variables and their values (Table 3 units).
    pub variables: Vec<(String, f64)>,
    pub metrics: LaunchMetrics,
    /// The wedge's height at release: the piston stroke used.
    pub piston_stroke_m: f64,
    pub config: BenchConfig,
}

/// The wedge result beside the physical bound v²/(2d).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct WedgeBound {
    /// v²/(2d) for the window's lower velocity over the reference launch distance.
    pub bound_mps2: f64,
    /// The optimum's peak over `bound_mps2`.
    pub ratio: f64,
    /// v²/(2d) for the optimum's own launch velocity and distance.
    pub achieved_bound_mps2: f64,
    pub achieved_ratio: f64,
    /// Held fixed: launch distance and piston stroke may not exceed the reference's.
    pub max_launch_distance_m: f64,
    pub max_piston_stroke_m: f64,
}

#[derive(Debug, Clone)]
pub struct Optimum {
    pub before: Design,
    pub after: Design,
    /// Whether `after` meets every constraint.
    pub feasible: bool,
    pub evaluations: u64,
    /// With the wedge free: the target acceleration shape and the bound.
    pub shape: Option<AccelShape>,
    pub bound: Option<WedgeBound>,
}

/// Knot spacing of an optimised wedge (finer than the calibrated table, so the fall at the end
/// can be short).
pub const WEDGE_KNOT_SPACING_M: f64 = 0.1;

fn wedge_knots(rail_stop_m: f64) -> Vec<f64> {
    let n = (rail_stop_m / WEDGE_KNOT_SPACING_M).round().max(2.0) as usize;
    (0..=n).map(|i| rail_stop_m * i as f64 / n as f64).collect()
}

/// Exact-penalty weight: m/s² of cost per unit of violation (m/s, m, or box fraction).
const PENALTY: f64 = 1000.0;
/// Aim this far inside the velocity window, so rounding in a written config stays inside.
const VELOCITY_MARGIN_MPS: f64 = 0.01;

struct Problem<'a> {
    base: &'a BenchConfig,
    spec: &'a OptimizeSpec,
    ranges: Vec<(f64, f64)>,
    knots: Vec<f64>,
    max_distance_m: f64,
    max_stroke_m: f64,
    evaluations: &'a AtomicU64,
}

struct Evaluated {
    cfg: BenchConfig,
    metrics: LaunchMetrics,
    stroke_m: f64,
    /// Sum of the constraint violations, each weighted.
    violation: f64,
}

impl Problem<'_> {
    fn n_vars(&self) -> usize {
        self.spec.variables.len()
    }

    /// Parameters → (design, box violation). The first `n_vars` are scaled to [0, 1].
    fn build(&self, p: &[f64]) -> Result<(BenchConfig, f64), StudyError> {
        let n = self.n_vars();
        let mut outside = 0.0;
        let mut assignments = Vec::with_capacity(n);
        for ((var, &(lo, hi)), &z) in self.spec.variables.iter().zip(&self.ranges).zip(&p[..n]) {
            outside += (-z).max(0.0) + (z - 1.0).max(0.0);
            assignments.push((var, lo + (hi - lo) * z.clamp(0.0, 1.0)));
        }
        let mut cfg = configure(self.base, &assignments)?;
        if self.spec.wedge {
            let shape = AccelShape::from_params(&p[n..]);
            if !shape_is_sane(&shape, &self.knots) {
                return Err(StudyError::Spec("shape out of bounds".into()));
            }
            cfg.launcher.wedge = calibrate::profile_for(&cfg.launcher, &shape, &self.knots);
        }
        Ok((cfg, outside))
    }

    fn evaluate(&self, p: &[f64]) -> Option<Evaluated> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let (cfg, outside) = self.build(p).ok()?;
        let metrics = model::simulate(self.spec.kind, &cfg.launcher, &cfg.solver, &mut ()).ok()?;
        let stroke_m = cfg.launcher.wedge.at(metrics.launch_distance_m).f_m;
        let (vmin, vmax) = self.spec.velocity_window_mps;
        let v = metrics.launch_velocity_mps;
        let mut violation =
            (vmin + VELOCITY_MARGIN_MPS - v).max(0.0) + (v - (vmax - VELOCITY_MARGIN_MPS)).max(0.0) + outside;
        if self.spec.wedge {
            violation += (metrics.launch_distance_m - self.max_distance_m).max(0.0);
            violation += (stroke_m - self.max_stroke_m).max(0.0);
        }
        Some(Evaluated {
            cfg,
            metrics,
            stroke_m,
            violation,
        })
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(match self.evaluate(p) {
            Some(e) => e.metrics.max_acceleration_mps2 + PENALTY * e.violation,
            None => 1e9,
        })
    }
}

fn shape_is_sane(s: &AccelShape, knots: &[f64]) -> bool {
    s.peak_mps2 > 10.0
        && (0.05..=1.0).contains(&s.start_ratio)
        && s.peak_at_m > 0.05
        && s.zero_at_m > s.peak_at_m + 0.05
        && s.zero_at_m < *knots.last().unwrap_or(&0.0)
        && (0.2..=5.0).contains(&s.rise_exponent)
}

fn design(
    problem: &Problem<'_>,
    cfg: BenchConfig,
    metrics: LaunchMetrics,
    stroke_m: f64,
) -> Result<Design, StudyError> {
    let variables = problem
        .spec
        .variables
        .iter()
        .map(|v| Ok((v.name().to_string(), v.value(&cfg)?)))
        .collect::<Result<Vec<_>, StudyError>>()?;
    Ok(Design {
        variables,
        metrics,
        piston_stroke_m: stroke_m,
        config: cfg,
    })
}

fn nelder_mead(problem: &Problem<'_>, start: &[f64], steps: &[f64], iters: u64) -> Result<Vec<f64>, StudyError> {
    let mut simplex = vec![start.to_vec()];
    for (i, &h) in steps.iter().enumerate() {
        let mut v = start.to_vec();
        v[i] += h;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-9)
        .map_err(|e| StudyError::Optimiser(e.to_string()))?;
    let res = Executor::new(problem, solver)
        .configure(|s| s.max_iters(iters))
        .run()
        .map_err(|e| StudyError::Optimiser(e.to_string()))?;
    res.state()
        .best_param
        .clone()
        .ok_or_else(|| StudyError::Optimiser("no best parameter".into()))
}

impl CostFunction for &Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        (*self).cost(p)
    }
}

/// Minimises the maximum acceleration subject to the velocity window (and, with the wedge free,
/// the launch distance and piston stroke of the base design).
pub fn optimize(base: &BenchConfig, spec: &OptimizeSpec) -> Result<Optimum, StudyError> {
    let mut ranges = Vec::new();
    for (i, v) in spec.variables.iter().enumerate() {
        if spec.variables[..i].contains(v) {
            return Err(StudyError::Spec(format!("{v} is listed twice")));
        }
        ranges.push(v.table3_range().ok_or_else(|| {
            StudyError::Spec(format!(
                "`{v}` cannot be optimised: optimize varies Table 3's design variables V, S, P0, alpha and u"
            ))
        })?);
    }
    if spec.variables.is_empty() && !spec.wedge {
        return Err(StudyError::Spec("nothing to optimise: give --vary or --wedge".into()));
    }
    let (vmin, vmax) = spec.velocity_window_mps;
    if !(vmin.is_finite() && vmax > vmin + 2.0 * VELOCITY_MARGIN_MPS) {
        return Err(StudyError::Spec(format!(
            "velocity window [{vmin}, {vmax}] m/s is empty"
        )));
    }
    let base_metrics =
        model::simulate(spec.kind, &base.launcher, &base.solver, &mut ()).map_err(|source| StudyError::Base {
            model: spec.kind.name(),
            source,
        })?;
    let base_stroke = base.launcher.wedge.at(base_metrics.launch_distance_m).f_m;
    let evaluations = AtomicU64::new(0);
    let problem = Problem {
        base,
        spec,
        ranges,
        knots: wedge_knots(base.launcher.rail_stop_m),
        max_distance_m: base_metrics.launch_distance_m,
        max_stroke_m: base_stroke,
        evaluations: &evaluations,
    };
    let before = design(&problem, base.clone(), base_metrics, base_stroke)?;

    // Starts: the base design, and the corners of a small Latin square around the box centre.
    let here: Vec<f64> = spec
        .variables
        .iter()
        .zip(&problem.ranges)
        .map(|(v, &(lo, hi))| v.value(base).map(|x| ((x - lo) / (hi - lo)).clamp(0.0, 1.0)))
        .collect::<Result<_, _>>()?;
    let n = here.len();
    let mut starts = vec![here.clone()];
    for k in 0..3 {
        starts.push((0..n).map(|i| 0.2 + 0.6 * (((i + k) % 3) as f64) / 2.0).collect());
    }
    let (shape0, shape_steps) = if spec.wedge {
        let d = base_metrics.launch_distance_m;
        let flat = vmin * vmin / (2.0 * d);
        let s = AccelShape {
            peak_mps2: 1.08 * flat,
            start_ratio: 0.97,
            peak_at_m: 0.85 * d,
            zero_at_m: 0.99 * d,
            rise_exponent: 1.0,
        };
        (s.params(), vec![0.03 * flat, -0.03, -0.2, -0.05, 0.3])
    } else {
        (Vec::new(), Vec::new())
    };
    if spec.wedge && n > 0 {
        // The wedge search is the slower one: fewer variable starts.
        starts.truncate(2);
    }
    let results: Vec<Result<Vec<f64>, StudyError>> = starts
        .par_iter()
        .map(|z| {
            let mut p: Vec<f64> = z.iter().chain(&shape0).copied().collect();
            for scale in [1.0, 0.3, 0.1] {
                let steps: Vec<f64> = (0..n)
                    .map(|i| if p[i] > 0.5 { -0.25 } else { 0.25 } * scale)
                    .chain(shape_steps.iter().map(|h| h * scale))
                    .collect();
                p = nelder_mead(&problem, &p, &steps, 400)?;
            }
            Ok(p)
        })
        .collect();
    let mut best: Option<(f64, Vec<f64>, Evaluated)> = None;
    for r in results {
        let p = r?;
        if let Some(e) = problem.evaluate(&p) {
            let score = e.metrics.max_acceleration_mps2 + PENALTY * e.violation;
            if best.as_ref().is_none_or(|(s, _, _)| score < *s) {
                best = Some((score, p, e));
            }
        }
    }
    let (_, p, e) = best.ok_or_else(|| StudyError::Optimiser("no start reached a launching design".into()))?;
    let feasible = e.violation == 0.0;
    let after = design(&problem, e.cfg, e.metrics, e.stroke_m)?;
    let (shape, bound) = if spec.wedge {
        let m = &after.metrics;
        let bound_mps2 = vmin * vmin / (2.0 * problem.max_distance_m);
        let achieved = m.launch_velocity_mps.powi(2) / (2.0 * m.launch_distance_m);
        (
            Some(AccelShape::from_params(&p[n..])),
            Some(WedgeBound {
                bound_mps2,
                ratio: m.max_acceleration_mps2 / bound_mps2,
                achieved_bound_mps2: achieved,
                achieved_ratio: m.max_acceleration_mps2 / achieved,
                max_launch_distance_m: problem.max_distance_m,
                max_piston_stroke_m: problem.max_stroke_m,
            }),
        )
    } else {
        (None, None)
    };
    Ok(Optimum {
        before,
        after,
        feasible,
        evaluations: evaluations.into_inner(),
        shape,
        bound,
    })
}

/// The bench config text of an optimised design, ready for `simulate` and `run`: the base file
/// with the new values (and wedge table), under a header that says where it came from.
pub fn config_text(d: &Design, wedge: bool) -> Result<String, StudyError> {
    let body = if wedge {
        calibrate::write_config(&d.config.text, &d.config.launcher)
            .map_err(|e| StudyError::Optimiser(format!("cannot write the wedge into the config: {e}")))?
    } else {
        d.config.text.clone()
    };
    let vars: Vec<String> = d.variables.iter().map(|(n, v)| format!("{n}={v}")).collect();
    Ok(format!(
        "# Optimised by `launchbench optimize{}` from {}: {}.\n\
         # Maximum acceleration {:.2} m/s², launch velocity {:.3} m/s.\n{body}",
        if wedge { " --wedge" } else { "" },
        d.config.origin,
        if vars.is_empty() {
            "wedge only".to_string()
        } else {
            vars.join(", ")
        },
        d.metrics.max_acceleration_mps2,
        d.metrics.launch_velocity_mps,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_parses_and_spaces_evenly() {
        let a: Axis = "P0=0.2e6:0.6e6:5".parse().unwrap();
        assert_eq!(a.variable, Variable::InflationPressure);
        assert_eq!(a.values(), vec![0.2e6, 0.3e6, 0.4e6, 0.5e6, 0.6e6]);
        let k: Axis = "friction.slider_rail=0:0.01:2".parse().unwrap();
        assert_eq!(k.variable, Variable::Key("friction.slider_rail".into()));
        for bad in ["P0", "P0=1:2", "P0=1:2:0", "P0=a:2:3", "Q=1:2:3", "P0=1:inf:3"] {
            assert!(bad.parse::<Axis>().is_err(), "{bad}");
        }
    }

    #[test]
    fn mass_ratio_keeps_total_slider_mass() {
        let base = config::reference();
        let cfg = configure(&base, &[(&Variable::MassRatio, 0.4)]).unwrap();
        let l = &cfg.launcher;
        let total = base.launcher.upper_slider_mass_kg + base.launcher.lower_slider_mass_kg;
        assert!((l.upper_slider_mass_kg + l.lower_slider_mass_kg - total).abs() < 1e-12);
        assert!((Variable::MassRatio.value(&cfg).unwrap() - 0.4).abs() < 1e-12);
    }

    #[test]
    fn refused_values_name_the_field() {
        let base = config::reference();
        let e = configure(&base, &[(&Variable::Volume, -1.0)]).unwrap_err().to_string();
        assert!(e.contains("V=-1") && e.contains("cylinder.volume_m3"), "{e}");
        let e = configure(&base, &[(&Variable::Key("cylinder.nope".into()), 1.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("cylinder.nope"), "{e}");
    }

    #[test]
    fn key_values_read_from_the_text() {
        let base = config::reference();
        let v = Variable::Key("friction.pulley_block".into()).value(&base).unwrap();
        assert_eq!(v, 0.05);
        assert!(Variable::Key("wedge.x_m".into()).value(&base).is_err());
    }
}
