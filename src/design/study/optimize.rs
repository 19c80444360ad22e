//! The optimisation (paper Eqs. 7–9): the penalised cost over scaled variables (and, with the
//! wedge free, the target acceleration shape), Nelder–Mead from several starts in parallel, and
//! the config text of the optimum.

use super::{configure, StudyError, Variable};
use crate::config::BenchConfig;
use crate::design::calibrate::{self, AccelShape};
use crate::model::{self, LaunchMetrics, ModelKind};
use argmin::core::{CostFunction, Executor};
use argmin::solver::neldermead::NelderMead;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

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
    let mut keys: Vec<&str> = Vec::new();
    for (name, _) in &d.variables {
        keys.extend(Variable::parse(name)?.keys()?);
    }
    let vars: Vec<String> = d.variables.iter().map(|(n, v)| format!("{n}={v}")).collect();
    let note = [
        format!(
            "Optimised by `launchbench optimize{}` from {}: {}.",
            if wedge { " --wedge" } else { "" },
            d.config.origin,
            if vars.is_empty() {
                "wedge only".to_string()
            } else {
                vars.join(", ")
            },
        ),
        format!(
            "Maximum acceleration {:.2} m/s², launch velocity {:.3} m/s.",
            d.metrics.max_acceleration_mps2, d.metrics.launch_velocity_mps,
        ),
    ];
    let what = crate::config::Written {
        keys: &keys,
        wedge,
        // The optimum's own values, as the optimiser found them.
        digits: 17,
        note: &note,
    };
    crate::config::write_text(&d.config, &what).map_err(|source| StudyError::Config {
        assignment: vars.join(", "),
        source,
    })
}
