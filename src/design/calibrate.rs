//! Calibration of the reference launcher to the paper's Sect. 3 figures.
//!
//! The paper does not give the wedge profile, the piston efficiency or the cable parameters, so
//! they are found here, reproducibly (`launchbench calibrate --config FILE --write FILE`).
//!
//! **Piston efficiency.** For the twin, μ and the scale of the slope are nearly interchangeable
//! (the generalised gas force is μ F f'), so the paper's figures cannot separate them; μ is held
//! at the config's value (0.9, typical of a pneumatic cylinder) and the profile absorbs the rest.
//!
//! **Wedge profile (twin).** The profile is designed backwards from a target acceleration along
//! the rail, `a*(x)`, a five-parameter shape: a start level `r0·A`, a rise to the peak `A` at
//! `x_p` (exponent `q`), a smooth fall to zero at `x_e`, and a gentle braking slope past it.
//! For a given `a*(x)`, the quasi-static twin equation (the `f''` term dropped)
//! `m2 a* s² − (P − m2 g cos α) s + (m1 + m2)(a* + g sin α) = 0` gives the slope `s = f'(x)`
//! while `f` is integrated along; the slopes at the knots become the table. The full twin is
//! then simulated and Nelder–Mead (argmin) adjusts the five parameters until its launch
//! velocity, maximum overload, launch distance and launch time match the paper's twin.
//!
//! **Cable (plant).** With the profile fixed (it is geometry, shared by both models), the plant's
//! link stiffness and damping and its moving mass are fitted the same way to the paper's ADAMS
//! figures.
//!
//! The paper's four twin figures pin the shape down more than one might expect: the mean
//! acceleration v/T is only 0.69 of the peak and its centroid lies at 0.44 T, so the acceleration
//! cannot be flat from the start; it rises from about two thirds of the peak to the peak, then
//! falls.

use crate::config::{self, BenchConfig, ConfigError, Written};
use crate::design::paper::{self, PaperFigures};
use crate::model::{self, CableSystem, LaunchMetrics, Launcher, ModelError, ModelKind, Solver, WedgeProfile};
use argmin::core::{CostFunction, Executor};
use argmin::solver::neldermead::NelderMead;
use std::sync::atomic::{AtomicU64, Ordering};

/// Knots of the calibrated profile (every 0.25 m up to the rail stop).
pub fn default_knots(rail_stop_m: f64) -> Vec<f64> {
    let n = (rail_stop_m / 0.25).round().max(2.0) as usize;
    (0..=n).map(|i| rail_stop_m * i as f64 / n as f64).collect()
}

/// The target acceleration shape along the rail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelShape {
    pub peak_mps2: f64,
    pub start_ratio: f64,
    pub peak_at_m: f64,
    pub zero_at_m: f64,
    pub rise_exponent: f64,
}

fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

impl AccelShape {
    pub fn at(&self, x: f64, g_sin: f64) -> f64 {
        let a = self.peak_mps2;
        if x <= self.peak_at_m {
            let u = (x / self.peak_at_m).clamp(0.0, 1.0);
            a * (self.start_ratio + (1.0 - self.start_ratio) * u.powf(self.rise_exponent))
        } else if x <= self.zero_at_m {
            a * (1.0 - smoothstep((x - self.peak_at_m) / (self.zero_at_m - self.peak_at_m)))
        } else {
            // Past the end: brake gently (half of gravity's pull), the twin then decelerates.
            -0.5 * g_sin
        }
    }

    /// From the five parameters, in the order of [`AccelShape::params`].
    pub fn from_params(p: &[f64]) -> Self {
        AccelShape {
            peak_mps2: p[0],
            start_ratio: p[1],
            peak_at_m: p[2],
            zero_at_m: p[3],
            rise_exponent: p[4],
        }
    }

    /// Peak, start ratio, peak position, zero position, rise exponent.
    pub fn params(&self) -> Vec<f64> {
        vec![
            self.peak_mps2,
            self.start_ratio,
            self.peak_at_m,
            self.zero_at_m,
            self.rise_exponent,
        ]
    }
}

/// Builds the wedge profile that makes the (quasi-static) twin follow `shape`.
pub fn profile_for(launcher: &Launcher, shape: &AccelShape, knots: &[f64]) -> WedgeProfile {
    let m1 = launcher.uav_mass_kg + launcher.upper_slider_mass_kg;
    let m2 = launcher.lower_slider_mass_kg;
    let g_sin = launcher.gravity_mps2 * launcher.launch_angle_rad.sin();
    let g_cos = launcher.gravity_mps2 * launcher.launch_angle_rad.cos();
    let x_end = *knots.last().expect("knots");
    let slope_at = |x: f64, f: f64| {
        let a = shape.at(x, g_sin);
        let b = launcher.cylinder.force_n(f) - m2 * g_cos;
        let c = (m1 + m2) * (a + g_sin);
        let disc = (b * b - 4.0 * m2 * a * c).max(0.0);
        // The small root, written so it stays accurate as a → 0.
        (2.0 * c / (b + disc.sqrt())).clamp(0.0, 10.0)
    };
    let n = 4000;
    let dx = x_end / n as f64;
    let mut f = 0.0;
    let mut slopes = Vec::with_capacity(knots.len());
    let mut k = 0;
    for i in 0..=n {
        let x = i as f64 * dx;
        while k < knots.len() && knots[k] <= x + 0.5 * dx {
            slopes.push(slope_at(knots[k], f));
            k += 1;
        }
        // Heun step for f' = s(x, f).
        let s0 = slope_at(x, f);
        let s1 = slope_at(x + dx, f + s0 * dx);
        f += 0.5 * (s0 + s1) * dx;
    }
    while slopes.len() < knots.len() {
        slopes.push(*slopes.last().unwrap_or(&0.0));
    }
    WedgeProfile::new(knots, &slopes).expect("calibrated profile is a valid table")
}

/// Weighted misfit of `m` against the paper's figures: 1.0 means every figure sits at the edge
/// of its tolerance.
pub fn misfit(m: &LaunchMetrics, target: &PaperFigures) -> f64 {
    let t = &paper::TOLERANCE;
    let r = |got: f64, want: f64, tol: f64| ((got - want) / want / tol).powi(2);
    (r(m.launch_velocity_mps, target.launch_velocity_mps, t.launch_velocity_mps)
        + r(m.max_overload_g, target.max_overload_g, t.max_overload_g)
        + r(m.launch_distance_m, target.launch_distance_m, t.launch_distance_m)
        + r(m.launch_time_s, target.launch_time_s, t.launch_time_s))
        / 4.0
}

/// Result of a calibration run.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub shape: AccelShape,
    pub launcher: Launcher,
    pub twin: LaunchMetrics,
    pub plant: LaunchMetrics,
    pub evaluations: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error("optimiser failed: {0}")]
    Optimiser(String),
    #[error("the calibrated launcher does not launch: {0}")]
    Model(#[from] ModelError),
}

struct TwinFit<'a> {
    evaluations: &'a AtomicU64,
    base: &'a Launcher,
    solver: &'a Solver,
    knots: &'a [f64],
}

impl CostFunction for TwinFit<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let shape = AccelShape::from_params(p);
        let sane = shape.peak_mps2 > 10.0
            && (0.05..=1.0).contains(&shape.start_ratio)
            && shape.peak_at_m > 0.05
            && shape.zero_at_m > shape.peak_at_m + 0.05
            && shape.zero_at_m < *self.knots.last().unwrap()
            && (0.2..=5.0).contains(&shape.rise_exponent);
        if !sane {
            return Ok(1e6);
        }
        let mut l = self.base.clone();
        l.wedge = profile_for(&l, &shape, self.knots);
        Ok(match model::simulate(ModelKind::Twin, &l, self.solver, &mut ()) {
            Ok(m) => misfit(&m, &paper::TWIN),
            Err(_) => 1e5,
        })
    }
}

struct PlantFit<'a> {
    evaluations: &'a AtomicU64,
    launcher: &'a Launcher,
    solver: &'a Solver,
}

impl PlantFit<'_> {
    fn apply(&self, p: &[f64]) -> Launcher {
        let mut l = self.launcher.clone();
        l.cable.link_stiffness_n_per_m = p[0].exp();
        l.cable.link_damping_n_s_per_m = p[1].exp();
        l.cable.moving_mass_kg = p[2].exp();
        l
    }
}

impl CostFunction for PlantFit<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let l = self.apply(p);
        let c: &CableSystem = &l.cable;
        if !(1e4..=1e8).contains(&c.link_stiffness_n_per_m)
            || !(1.0..=1e5).contains(&c.link_damping_n_s_per_m)
            || !(0.05..=20.0).contains(&c.moving_mass_kg)
        {
            return Ok(1e6);
        }
        Ok(match model::simulate(ModelKind::Plant, &l, self.solver, &mut ()) {
            Ok(m) => misfit(&m, &paper::PLANT),
            Err(_) => 1e5,
        })
    }
}

fn simplex(x0: &[f64], rel: f64) -> Vec<Vec<f64>> {
    let mut s = vec![x0.to_vec()];
    for i in 0..x0.len() {
        let mut v = x0.to_vec();
        v[i] += if v[i] == 0.0 { rel } else { v[i] * rel };
        s.push(v);
    }
    s
}

fn nelder_mead<C: CostFunction<Param = Vec<f64>, Output = f64>>(
    cost: C,
    x0: &[f64],
    rel: f64,
    iters: u64,
) -> Result<Vec<f64>, CalibrateError> {
    let solver = NelderMead::new(simplex(x0, rel))
        .with_sd_tolerance(1e-10)
        .map_err(|e| CalibrateError::Optimiser(e.to_string()))?;
    let res = Executor::new(cost, solver)
        .configure(|s| s.max_iters(iters))
        .run()
        .map_err(|e| CalibrateError::Optimiser(e.to_string()))?;
    let best = res
        .state()
        .best_param
        .clone()
        .ok_or_else(|| CalibrateError::Optimiser("no best parameter".into()))?;
    Ok(best)
}

/// The starting shape: 2/3 of the peak at release, peak at 2 m, zero at 3.4 m.
pub fn initial_shape() -> AccelShape {
    AccelShape {
        peak_mps2: 178.0,
        start_ratio: 0.65,
        peak_at_m: 2.2,
        zero_at_m: 3.4,
        rise_exponent: 0.7,
    }
}

/// Calibrates `base` (its masses, cylinder, angle, friction are kept) to the paper.
pub fn calibrate(base: &Launcher, solver: &Solver) -> Result<Calibration, CalibrateError> {
    let knots = default_knots(base.rail_stop_m);
    let evaluations = AtomicU64::new(0);
    let fit = TwinFit {
        evaluations: &evaluations,
        base,
        solver,
        knots: &knots,
    };
    let mut x = initial_shape().params();
    // Restarts shake Nelder–Mead out of a collapsed simplex.
    for rel in [0.1, 0.03, 0.01] {
        x = nelder_mead(TwinFit { ..fit }, &x, rel, 600)?;
    }
    let shape = AccelShape::from_params(&x);
    let mut launcher = base.clone();
    launcher.wedge = profile_for(&launcher, &shape, &knots);
    let twin = model::simulate(ModelKind::Twin, &launcher, solver, &mut ())?;

    let plant_fit = PlantFit {
        evaluations: &evaluations,
        launcher: &launcher,
        solver,
    };
    // A fixed start (not the config's values), so re-running on a calibrated file reproduces it.
    let mut p = vec![3.0e5_f64.ln(), 500.0_f64.ln(), 1.0_f64.ln()];
    for rel in [0.05, 0.01] {
        p = nelder_mead(PlantFit { ..plant_fit }, &p, rel, 300)?;
    }
    let launcher = plant_fit.apply(&p);
    let plant = model::simulate(ModelKind::Plant, &launcher, solver, &mut ())?;
    Ok(Calibration {
        shape,
        launcher,
        twin,
        plant,
        evaluations: evaluations.into_inner(),
    })
}

/// The keys calibration sets besides the wedge table.
pub const CALIBRATED_KEYS: [&str; 3] = [
    "plant.link_stiffness_n_per_m",
    "plant.link_damping_n_s_per_m",
    "plant.moving_mass_kg",
];

/// `cfg`'s text with the calibrated launcher `l`'s values (wedge table, plant cable) written
/// in, its layout and comments kept.
pub fn write_config(cfg: &BenchConfig, l: &Launcher) -> Result<String, ConfigError> {
    let mut calibrated = cfg.clone();
    calibrated.launcher = l.clone();
    config::write_text(
        &calibrated,
        &Written {
            keys: &CALIBRATED_KEYS,
            wedge: true,
            digits: 9,
            note: &[],
        },
    )
}
