//! The fit: bounded Levenberg–Marquardt inside a robust (IRLS) loop, and what it can say.
//!
//! **Why a Levenberg–Marquardt of our own.** The crates that have one do not fit this build:
//! `levenberg-marquardt` 0.15 and argmin-math 0.5's nalgebra backend are built on nalgebra 0.34
//! (this crate is locked to 0.35: a second nalgebra, whose matrices are not ours), and argmin's
//! `Vec` backend has no matrix inverse, so its `GaussNewton` cannot run on it. Neither handles
//! bounds, and the robust loop around it is ours anyway. What is left is small: the damped
//! normal equations `(JᵀJ + λ diag JᵀJ) δ = −Jᵀr`, solved by nalgebra's Cholesky, with the
//! parameters that sit on a bound and are pushed outwards held there (an active set).
//!
//! **Robust loss.** A Cauchy weight per *trial*, `w = 1 / (1 + (z/c)²)` with `z` the trial's
//! residual RMS over the median trial's (c = 2 by default): a firing whose residuals are many
//! times the others' (a leak) is weighed down and named an outlier (`z` above 3), while the
//! trials that agree keep equal weights. One weight per firing rather than per sample because a
//! fault spoils a whole firing, and per-sample weights would still let its many samples pull.
//!
//! **Standard errors.** `s² (JᵀWJ)⁻¹` with `s²` the weighted residual variance of the trials
//! that are not outliers, inflated by
//! `(1 + ρ)/(1 − ρ)` for the residuals' lag-1 autocorrelation ρ: the samples of one firing
//! (a filtered velocity at 1 kHz, a twin that differs from the hardware smoothly) are far from
//! independent, and counting them as independent would give errors too small by that factor.

use super::{config_with, FreeParam, IdentifyError, TrialData};
use crate::bench::twin::Prediction;
use crate::config::BenchConfig;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// Settings of the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Levenberg–Marquardt iterations per reweighting.
    pub max_iterations: usize,
    /// Reweightings of the robust loop (1: plain least squares).
    pub max_reweightings: usize,
    /// The Cauchy constant, in units of the median trial's residual RMS.
    pub cauchy_c: f64,
    /// A trial whose residual RMS is this many times the median's is named an outlier.
    pub outlier_ratio: f64,
    /// Correlation above which two parameters are said not to be told apart.
    pub inseparable_correlation: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            max_iterations: 40,
            max_reweightings: 8,
            cauchy_c: 2.0,
            outlier_ratio: 3.0,
            inseparable_correlation: 0.95,
        }
    }
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FittedParam {
    pub name: String,
    pub initial: f64,
    pub value: f64,
    pub standard_error: f64,
    pub lower: f64,
    pub upper: f64,
    pub allowed: String,
    /// The value sits on a bound: the optimum may lie beyond it, and the standard error does
    /// not hold there.
    pub on_bound: bool,
}

/// One trial before and after the fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrialFit {
    pub trial: usize,
    pub source: String,
    pub source_trial: u32,
    pub inflation_pressure_pa: f64,
    pub uav_mass_kg: f64,
    pub held_out: bool,
    /// The robust loop's weight (1 for held-out trials).
    pub weight: f64,
    /// Its residual RMS over the median fitted trial's, after the fit.
    pub rms_ratio: f64,
    pub outlier: bool,
    pub measured_launch_velocity_mps: f64,
    pub twin_launch_velocity_before_mps: f64,
    pub twin_launch_velocity_after_mps: f64,
    /// (twin − measured) / measured.
    pub launch_velocity_error_before_rel: f64,
    pub launch_velocity_error_after_rel: f64,
    pub velocity_rms_before_mps: f64,
    pub velocity_rms_after_mps: f64,
    pub pressure_rms_before_pa: f64,
    pub pressure_rms_after_pa: f64,
    pub flags: Vec<String>,
}

/// A further firing and what it would do to a correlation.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Separator {
    pub inflation_pressure_pa: f64,
    pub uav_mass_kg: f64,
    pub correlation_after: f64,
}

/// Two parameters these firings cannot tell apart.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Inseparable {
    pub a: String,
    pub b: String,
    pub correlation: f64,
    /// Of the candidate further firings (0.5–1.5× the fitted trials' mean inflation pressure,
    /// 0.5–2× their mean UAV mass), the one that would leave the lowest correlation.
    pub best_firing: Option<Separator>,
    /// Whether that firing would bring the correlation below the threshold.
    pub separates: bool,
    pub candidates_tried: usize,
}

/// What the fit found.
#[derive(Debug, Clone)]
pub struct Fit {
    pub params: Vec<FittedParam>,
    /// Correlation matrix of the parameters (NaN where it cannot be computed).
    pub correlation: Vec<Vec<f64>>,
    pub trials: Vec<TrialFit>,
    pub held_out: Vec<TrialFit>,
    pub inseparable: Vec<Inseparable>,
    /// The config with the fitted values.
    pub fitted: BenchConfig,
    /// Twin launches computed.
    pub evaluations: u64,
    pub iterations: usize,
    pub reweightings: usize,
    /// Lag-1 autocorrelation of the residuals (the standard errors are inflated for it).
    pub residual_autocorrelation: f64,
}

/// Normalised residuals of one trial against a prediction: velocity samples, then pressure.
/// Past the twin's release point the twin holds its release values (its velocity is at its
/// peak there, so this is smooth), so that a parameter that shortens the launch still has
/// residuals to answer for every measured sample.
fn residuals(pred: &Prediction, t: &TrialData) -> Option<DVector<f64>> {
    let last = pred.at(pred.end_m())?;
    let at = |x: f64| pred.at(x).unwrap_or(last);
    let v = t
        .velocity
        .iter()
        .map(|&(x, v)| (v - at(x).v_mps) / t.velocity_noise_mps);
    let p = t
        .pressure
        .iter()
        .map(|&(x, p)| (p - at(x).pressure_pa) / t.pressure_noise_pa);
    let r = DVector::from_iterator(t.velocity.len() + t.pressure.len(), v.chain(p));
    r.iter().all(|x| x.is_finite()).then_some(r)
}

struct Problem<'a> {
    cfg: &'a BenchConfig,
    params: &'a [FreeParam],
    trials: &'a [TrialData],
    evaluations: AtomicU64,
}

impl Problem<'_> {
    /// Residuals of every trial for each parameter vector, all in parallel; None where the
    /// config refuses the values or the twin does not launch.
    fn eval(&self, thetas: &[Vec<f64>]) -> Vec<Option<Vec<DVector<f64>>>> {
        let cfgs: Vec<Option<BenchConfig>> = thetas
            .par_iter()
            .map(|th| config_with(self.cfg, self.params, th).ok())
            .collect();
        let n = self.trials.len();
        let jobs: Vec<(usize, usize)> = (0..thetas.len()).flat_map(|i| (0..n).map(move |k| (i, k))).collect();
        self.evaluations.fetch_add(jobs.len() as u64, Ordering::Relaxed);
        let res: Vec<Option<DVector<f64>>> = jobs
            .par_iter()
            .map(|&(i, k)| {
                let c = cfgs[i].as_ref()?;
                let t = &self.trials[k];
                residuals(&t.predict(c).ok()?, t)
            })
            .collect();
        res.chunks(n.max(1)).map(|c| c.iter().cloned().collect()).collect()
    }
}

fn stack(res: &[DVector<f64>], weights: &[f64]) -> DVector<f64> {
    let n: usize = res.iter().map(|r| r.len()).sum();
    let mut out = DVector::zeros(n);
    let mut i = 0;
    for (r, w) in res.iter().zip(weights) {
        let s = w.sqrt();
        for x in r.iter() {
            out[i] = s * x;
            i += 1;
        }
    }
    out
}

/// The scale of a parameter's changes: its value, or a hundredth of its range near zero.
fn scale(p: &FreeParam, theta: f64) -> f64 {
    let width = if (p.upper - p.lower).is_finite() {
        p.upper - p.lower
    } else {
        1.0
    };
    theta.abs().max(1e-2 * width).max(1e-12)
}

/// A finite-difference step for a parameter at `theta` (inwards at its upper bound).
fn step(p: &FreeParam, theta: f64) -> f64 {
    let h = 1e-4 * scale(p, theta);
    if theta + h > p.upper {
        -h
    } else {
        h
    }
}

/// The stacked weighted Jacobian at `theta` (residuals `r0` there), by forward differences.
fn jacobian(problem: &Problem, theta: &[f64], r0: &DVector<f64>, weights: &[f64]) -> Option<DMatrix<f64>> {
    let hs: Vec<f64> = problem.params.iter().zip(theta).map(|(p, &t)| step(p, t)).collect();
    let thetas: Vec<Vec<f64>> = (0..theta.len())
        .map(|j| {
            let mut t = theta.to_vec();
            t[j] += hs[j];
            t
        })
        .collect();
    let evals = problem.eval(&thetas);
    let mut jac = DMatrix::zeros(r0.len(), theta.len());
    for (j, e) in evals.into_iter().enumerate() {
        let r = stack(&e?, weights);
        jac.set_column(j, &((r - r0) / hs[j]));
    }
    Some(jac)
}

struct LmOutcome {
    theta: Vec<f64>,
    residuals: Vec<DVector<f64>>,
    jacobian: DMatrix<f64>,
    iterations: usize,
}

/// Solves `(A + λ D) δ = −g` over the parameters not held on a bound.
fn damped_step(a: &DMatrix<f64>, g: &DVector<f64>, lambda: f64, free: &[bool]) -> Option<DVector<f64>> {
    let idx: Vec<usize> = (0..free.len()).filter(|&j| free[j]).collect();
    let mut delta = DVector::zeros(free.len());
    if idx.is_empty() {
        return Some(delta);
    }
    let dmax = a.diagonal().max().max(1e-300);
    let m = DMatrix::from_fn(idx.len(), idx.len(), |r, c| {
        let v = a[(idx[r], idx[c])];
        if r == c {
            v + lambda * a[(idx[r], idx[r])].max(1e-12 * dmax)
        } else {
            v
        }
    });
    let rhs = DVector::from_fn(idx.len(), |r, _| -g[idx[r]]);
    let sol = m.cholesky()?.solve(&rhs);
    for (r, &j) in idx.iter().enumerate() {
        delta[j] = sol[r];
    }
    Some(delta)
}

fn lm(problem: &Problem, theta0: &[f64], weights: &[f64], max_iterations: usize) -> Result<LmOutcome, IdentifyError> {
    let params = problem.params;
    let first = problem.eval(&[theta0.to_vec()]).pop().flatten();
    let mut res = match first {
        Some(r) => r,
        None => {
            // Name the trial the twin fails on.
            let cfg = config_with(problem.cfg, params, theta0)?;
            for t in problem.trials {
                if let Err(source) = t.predict(&cfg) {
                    return Err(IdentifyError::Twin {
                        trial: t.number,
                        source,
                    });
                }
            }
            return Err(IdentifyError::Model {
                message: "the twin's residuals are not finite with the config as given".into(),
            });
        }
    };
    let mut theta = theta0.to_vec();
    let mut r = stack(&res, weights);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut jac = jacobian(problem, &theta, &r, weights).ok_or_else(|| IdentifyError::Model {
        message: "the twin does not launch next to the starting values".into(),
    })?;
    if let Some(j) = (0..params.len()).find(|&j| jac.column(j).iter().all(|&x| x == 0.0)) {
        return Err(IdentifyError::BadKey {
            key: params[j].name.clone(),
            message: "the twin does not depend on it (a parameter of the plant only?): it cannot be fitted to the twin"
                .into(),
        });
    }
    for _ in 0..max_iterations {
        iterations += 1;
        let a = jac.transpose() * &jac;
        let g = jac.transpose() * &r;
        let mut improved = false;
        let mut small_step = false;
        for _ in 0..12 {
            // Hold a parameter on its bound while the descent pushes it outwards.
            let free: Vec<bool> = params
                .iter()
                .zip(&theta)
                .enumerate()
                .map(|(j, (p, &t))| !((t <= p.lower && g[j] > 0.0) || (t >= p.upper && g[j] < 0.0)))
                .collect();
            let Some(delta) = damped_step(&a, &g, lambda, &free) else {
                lambda *= 10.0;
                continue;
            };
            let cand: Vec<f64> = params
                .iter()
                .zip(&theta)
                .zip(delta.iter())
                .map(|((p, &t), &d)| (t + d).clamp(p.lower, p.upper))
                .collect();
            small_step = params
                .iter()
                .zip(&theta)
                .zip(&cand)
                .all(|((p, &t), &c)| (c - t).abs() <= 1e-9 * scale(p, t));
            if small_step {
                break;
            }
            if let Some(rn) = problem.eval(std::slice::from_ref(&cand)).pop().flatten() {
                let rs = stack(&rn, weights);
                let c = rs.norm_squared();
                if c < cost {
                    let gain = (cost - c) / cost.max(1e-300);
                    theta = cand;
                    res = rn;
                    r = rs;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-12);
                    improved = true;
                    small_step = gain < 1e-12;
                    break;
                }
            }
            lambda *= 4.0;
        }
        if improved {
            jac = jacobian(problem, &theta, &r, weights).ok_or_else(|| IdentifyError::Model {
                message: "the twin does not launch next to the fitted values".into(),
            })?;
        }
        if !improved || small_step {
            break;
        }
    }
    Ok(LmOutcome {
        theta,
        residuals: res,
        jacobian: jac,
        iterations,
    })
}

fn rms(r: &DVector<f64>) -> f64 {
    if r.is_empty() {
        0.0
    } else {
        (r.norm_squared() / r.len() as f64).sqrt()
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Pooled lag-1 autocorrelation of each trial's velocity and pressure residual series, each
/// trial counted with its robust weight (an outlier's residuals would otherwise set it).
fn lag1_autocorrelation(trials: &[TrialData], res: &[DVector<f64>], weights: &[f64]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for ((t, r), w) in trials.iter().zip(res).zip(weights) {
        let nv = t.velocity.len();
        for part in [&r.as_slice()[..nv], &r.as_slice()[nv..]] {
            if part.len() < 3 {
                continue;
            }
            let mean = part.iter().sum::<f64>() / part.len() as f64;
            num += w * part.windows(2).map(|p| (p[0] - mean) * (p[1] - mean)).sum::<f64>();
            den += w * part.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
        }
    }
    if den > 0.0 {
        (num / den).clamp(0.0, 0.999)
    } else {
        0.0
    }
}

fn correlation_of(inv: &DMatrix<f64>) -> Vec<Vec<f64>> {
    let n = inv.nrows();
    (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let d = (inv[(i, i)] * inv[(j, j)]).sqrt();
                    if d > 0.0 && d.is_finite() {
                        (inv[(i, j)] / d).clamp(-1.0, 1.0)
                    } else {
                        f64::NAN
                    }
                })
                .collect()
        })
        .collect()
}

/// Velocity and pressure RMS (physical units) and the twin's launch velocity for a trial.
fn trial_figures(t: &TrialData, cfg: &BenchConfig) -> (f64, f64, f64) {
    let Ok(pred) = t.predict(cfg) else {
        return (f64::NAN, f64::NAN, f64::NAN);
    };
    let Some(r) = residuals(&pred, t) else {
        return (f64::NAN, f64::NAN, pred.metrics.launch_velocity_mps);
    };
    let nv = t.velocity.len();
    let v = DVector::from_column_slice(&r.as_slice()[..nv]);
    let p = DVector::from_column_slice(&r.as_slice()[nv..]);
    (
        rms(&v) * t.velocity_noise_mps,
        rms(&p) * t.pressure_noise_pa,
        pred.metrics.launch_velocity_mps,
    )
}

fn trial_fit(t: &TrialData, before: &BenchConfig, after: &BenchConfig, held_out: bool) -> TrialFit {
    let (vb, pb, lb) = trial_figures(t, before);
    let (va, pa, la) = trial_figures(t, after);
    let m = t.measured_launch_velocity_mps;
    TrialFit {
        trial: t.number,
        source: t.source.clone(),
        source_trial: t.source_trial,
        inflation_pressure_pa: t.inflation_pressure_pa,
        uav_mass_kg: t.uav_mass_kg,
        held_out,
        weight: 1.0,
        rms_ratio: f64::NAN,
        outlier: false,
        measured_launch_velocity_mps: m,
        twin_launch_velocity_before_mps: lb,
        twin_launch_velocity_after_mps: la,
        launch_velocity_error_before_rel: (lb - m) / m,
        launch_velocity_error_after_rel: (la - m) / m,
        velocity_rms_before_mps: vb,
        velocity_rms_after_mps: va,
        pressure_rms_before_pa: pb,
        pressure_rms_after_pa: pa,
        flags: t.flags.clone(),
    }
}

/// Candidate further firings: the fitted trials' mean pressure and mass, scaled.
fn candidates(trials: &[TrialData]) -> Vec<(f64, f64)> {
    let n = trials.len().max(1) as f64;
    let p = trials.iter().map(|t| t.inflation_pressure_pa).sum::<f64>() / n;
    let m = trials.iter().map(|t| t.uav_mass_kg).sum::<f64>() / n;
    let mut out = Vec::new();
    for fp in [0.5, 0.75, 1.0, 1.25, 1.5] {
        for fm in [0.5, 1.0, 1.5, 2.0] {
            let pc = (p * fp).min(2.0e6);
            if pc > 0.0 {
                out.push((pc, m * fm));
            }
        }
    }
    out
}

/// The information (JᵀJ, normalised like a fitted trial's) a firing at `(pressure, mass)` would
/// add, sampled like the median fitted trial.
fn candidate_information(
    cfg: &BenchConfig,
    params: &[FreeParam],
    theta: &[f64],
    like: &[TrialData],
    weight: f64,
    (pressure_pa, mass_kg): (f64, f64),
) -> Option<DMatrix<f64>> {
    let base = &like[0];
    let mut t = TrialData {
        number: 0,
        source: String::new(),
        source_trial: 0,
        inflation_pressure_pa: pressure_pa,
        ambient_pressure_pa: base.ambient_pressure_pa,
        uav_mass_kg: mass_kg,
        measured_launch_velocity_mps: 0.0,
        bench_launch_velocity_mps: 0.0,
        velocity: Vec::new(),
        pressure: Vec::new(),
        velocity_noise_mps: median(&like.iter().map(|t| t.velocity_noise_mps).collect::<Vec<_>>()),
        pressure_noise_pa: median(&like.iter().map(|t| t.pressure_noise_pa).collect::<Vec<_>>()),
        flags: Vec::new(),
    };
    let fitted = config_with(cfg, params, theta).ok()?;
    let end = t.predict(&fitted).ok()?.end_m();
    let count = |f: fn(&TrialData) -> usize| median(&like.iter().map(|t| f(t) as f64).collect::<Vec<_>>()) as usize;
    let (nv, np) = (count(|t| t.velocity.len()).max(2), count(|t| t.pressure.len()).max(2));
    t.velocity = (0..nv).map(|i| (end * i as f64 / (nv - 1) as f64, 0.0)).collect();
    t.pressure = (0..np).map(|i| (end * i as f64 / (np - 1) as f64, 0.0)).collect();
    let problem = Problem {
        cfg,
        params,
        trials: std::slice::from_ref(&t),
        evaluations: AtomicU64::new(0),
    };
    let r0 = stack(&problem.eval(&[theta.to_vec()]).pop().flatten()?, &[weight]);
    let j = jacobian(&problem, theta, &r0, &[weight])?;
    Some(j.transpose() * j)
}

/// Fits `params` of `cfg` to `trials`, and reports on them and on `held_out`.
pub fn identify(
    cfg: &BenchConfig,
    params: &[FreeParam],
    trials: &[TrialData],
    held_out: &[TrialData],
    opts: &FitOptions,
) -> Result<Fit, IdentifyError> {
    if trials.is_empty() {
        return Err(IdentifyError::TooFewTrials {
            trials: 0,
            params: params.len(),
        });
    }
    if trials.iter().all(|t| !t.has_motion()) {
        return Err(IdentifyError::NoMotion);
    }
    for t in trials.iter().chain(held_out) {
        if !t.has_motion() {
            return Err(IdentifyError::TrialWithoutMotion {
                trial: t.number,
                source_name: t.source.clone(),
                source_trial: t.source_trial,
                velocity_mps: t.measured_launch_velocity_mps,
            });
        }
        if t.pressure.is_empty() {
            return Err(IdentifyError::NoPressure {
                trial: t.number,
                source_name: t.source.clone(),
                source_trial: t.source_trial,
            });
        }
    }
    if trials.len() < params.len() {
        return Err(IdentifyError::TooFewTrials {
            trials: trials.len(),
            params: params.len(),
        });
    }
    let problem = Problem {
        cfg,
        params,
        trials,
        evaluations: AtomicU64::new(0),
    };
    let mut theta: Vec<f64> = params.iter().map(|p| p.initial.clamp(p.lower, p.upper)).collect();
    let mut weights = vec![1.0; trials.len()];
    let mut iterations = 0;
    let mut reweightings = 0;
    let mut out;
    let mut ratios;
    loop {
        out = lm(&problem, &theta, &weights, opts.max_iterations)?;
        iterations += out.iterations;
        reweightings += 1;
        theta.clone_from(&out.theta);
        let rms_k: Vec<f64> = out.residuals.iter().map(rms).collect();
        let med = median(&rms_k).max(1e-300);
        ratios = rms_k.iter().map(|r| r / med).collect::<Vec<f64>>();
        if reweightings >= opts.max_reweightings.max(1) {
            break;
        }
        let new: Vec<f64> = ratios
            .iter()
            .map(|z| 1.0 / (1.0 + (z / opts.cauchy_c).powi(2)))
            .collect();
        let change = new.iter().zip(&weights).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        if change < 0.01 && reweightings > 1 {
            // Settled: keep the weights this fit (and its Jacobian) was made with.
            break;
        }
        weights = new;
    }

    // Outliers: far above the median trial (a median needs three trials to mean anything).
    let outlier: Vec<bool> = ratios
        .iter()
        .map(|z| trials.len() >= 3 && *z > opts.outlier_ratio)
        .collect();
    // Covariance at the optimum. The residual scale and autocorrelation are the agreeing
    // trials' (an outlier's residuals, even weighed down, would set them).
    let jac = &out.jacobian;
    let p = params.len();
    let (mut ss, mut count) = (0.0, 0usize);
    for ((r, w), &out_k) in out.residuals.iter().zip(&weights).zip(&outlier) {
        if !out_k {
            ss += w * r.norm_squared();
            count += r.len();
        }
    }
    let s2 = ss / (count.saturating_sub(p).max(1)) as f64;
    let agreeing: Vec<f64> = weights
        .iter()
        .zip(&outlier)
        .map(|(w, &o)| if o { 0.0 } else { *w })
        .collect();
    let rho = lag1_autocorrelation(trials, &out.residuals, &agreeing);
    let inflation = (1.0 + rho) / (1.0 - rho);
    let info = jac.transpose() * jac;
    let inv = info
        .clone()
        .try_inverse()
        .unwrap_or_else(|| DMatrix::from_element(p, p, f64::NAN));
    let correlation = correlation_of(&inv);
    let fitted = config_with(cfg, params, &theta)?;
    let fitted_params: Vec<FittedParam> = params
        .iter()
        .zip(&theta)
        .enumerate()
        .map(|(j, (fp, &v))| {
            let width = (fp.upper - fp.lower).abs();
            let near = |b: f64| (v - b).abs() <= 1e-6 * width.max(1e-12);
            FittedParam {
                name: fp.name.clone(),
                initial: fp.initial,
                value: v,
                standard_error: (s2 * inflation * inv[(j, j)]).max(0.0).sqrt(),
                lower: fp.lower,
                upper: fp.upper,
                allowed: fp.allowed.clone(),
                on_bound: near(fp.lower) || near(fp.upper),
            }
        })
        .collect();

    // Pairs these firings cannot tell apart, and the firing that would.
    let mut inseparable = Vec::new();
    let median_weight = median(&weights);
    // (pressure, mass) of each candidate firing and the information it would add.
    type Candidates = Vec<((f64, f64), DMatrix<f64>)>;
    let mut infos: Option<Candidates> = None;
    for a in 0..p {
        for b in a + 1..p {
            let c = correlation[a][b];
            if !(c.is_nan() || c.abs() > opts.inseparable_correlation) {
                continue;
            }
            let infos = infos.get_or_insert_with(|| {
                candidates(trials)
                    .into_par_iter()
                    .filter_map(|cand| {
                        candidate_information(cfg, params, &theta, trials, median_weight, cand).map(|i| (cand, i))
                    })
                    .collect()
            });
            let best = infos
                .iter()
                .filter_map(|(cand, add)| {
                    let inv = (&info + add).try_inverse()?;
                    let c = correlation_of(&inv)[a][b];
                    c.is_finite().then_some((*cand, c))
                })
                .min_by(|x, y| x.1.abs().total_cmp(&y.1.abs()));
            let best = best.map(|((pr, m), c2)| Separator {
                inflation_pressure_pa: pr,
                uav_mass_kg: m,
                correlation_after: c2,
            });
            inseparable.push(Inseparable {
                a: params[a].name.clone(),
                b: params[b].name.clone(),
                correlation: c,
                separates: best
                    .as_ref()
                    .is_some_and(|s| s.correlation_after.abs() <= opts.inseparable_correlation),
                best_firing: best,
                candidates_tried: infos.len(),
            });
        }
    }

    let mut trial_fits: Vec<TrialFit> = trials.par_iter().map(|t| trial_fit(t, cfg, &fitted, false)).collect();
    for (((tf, w), z), &o) in trial_fits.iter_mut().zip(&weights).zip(&ratios).zip(&outlier) {
        tf.weight = *w;
        tf.rms_ratio = *z;
        tf.outlier = o;
    }
    let held: Vec<TrialFit> = held_out.par_iter().map(|t| trial_fit(t, cfg, &fitted, true)).collect();
    Ok(Fit {
        params: fitted_params,
        correlation,
        trials: trial_fits,
        held_out: held,
        inseparable,
        fitted,
        evaluations: problem.evaluations.load(Ordering::Relaxed),
        iterations,
        reweightings,
        residual_autocorrelation: rho,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;
    use crate::identify::{free_params, DEFAULT_FREE};

    /// A trial measured from the twin itself with `truth`'s launcher (every 5 mm), with a
    /// deterministic pseudo-noise of `noise` m/s and 50 × that in Pa.
    fn synthetic(truth: &BenchConfig, number: usize, pressure_pa: f64, mass_kg: f64, noise: f64) -> TrialData {
        let mut t = TrialData {
            number,
            source: "synthetic".into(),
            source_trial: number as u32,
            inflation_pressure_pa: pressure_pa,
            ambient_pressure_pa: 101_325.0,
            uav_mass_kg: mass_kg,
            measured_launch_velocity_mps: 0.0,
            bench_launch_velocity_mps: 0.0,
            velocity: Vec::new(),
            pressure: Vec::new(),
            velocity_noise_mps: 0.01,
            pressure_noise_pa: 500.0,
            flags: Vec::new(),
        };
        let pred = t.predict(truth).unwrap();
        let mut seed = number as u64 * 7919 + 1;
        let mut wobble = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        let n = (pred.end_m() / 0.005) as usize;
        for i in 1..n {
            let x = i as f64 * 0.005;
            let at = pred.at(x).unwrap();
            t.velocity.push((x, at.v_mps + noise * wobble()));
            t.pressure.push((x, at.pressure_pa + 50.0 * noise * wobble()));
        }
        t.measured_launch_velocity_mps = pred.metrics.launch_velocity_mps;
        t
    }

    fn truth() -> BenchConfig {
        let cfg = config::reference();
        let p = free_params(&cfg, &DEFAULT_FREE.map(String::from)).unwrap();
        config_with(&cfg, &p, &[0.82, 0.02]).unwrap()
    }

    #[test]
    fn recovers_the_parameters_of_twin_made_data() {
        let cfg = config::reference();
        let truth = truth();
        let trials: Vec<TrialData> = [(380e3, 16.0), (450e3, 20.0), (531e3, 24.0)]
            .iter()
            .enumerate()
            .map(|(i, &(p, m))| synthetic(&truth, i + 1, p, m, 0.0))
            .collect();
        let params = free_params(&cfg, &DEFAULT_FREE.map(String::from)).unwrap();
        let fit = identify(&cfg, &params, &trials, &[], &FitOptions::default()).unwrap();
        let (eff, fr) = (fit.params[0].value, fit.params[1].value);
        assert!((eff - 0.82).abs() < 1e-4, "efficiency {eff}");
        assert!((fr - 0.02).abs() < 1e-4, "rail friction {fr}");
        for t in &fit.trials {
            assert!(t.launch_velocity_error_after_rel.abs() < 1e-4, "{t:?}");
            assert!(
                t.launch_velocity_error_before_rel.abs() > 0.01,
                "the config was off: {t:?}"
            );
            assert!(!t.outlier);
        }
    }

    #[test]
    fn a_bad_trial_is_weighed_down_and_named() {
        let cfg = config::reference();
        let truth = truth();
        let mut trials: Vec<TrialData> = [(380e3, 20.0), (450e3, 20.0), (531e3, 20.0), (490e3, 20.0)]
            .iter()
            .enumerate()
            .map(|(i, &(p, m))| synthetic(&truth, i + 1, p, m, 0.005))
            .collect();
        // Trial 4 lost 10 % of its velocity and 80 kPa along the way (a leak).
        for (x, v) in trials[3].velocity.iter_mut() {
            *v *= 1.0 - 0.1 * (*x / 3.0).min(1.0);
        }
        for (x, p) in trials[3].pressure.iter_mut() {
            *p -= 80e3 * (*x / 3.0).min(1.0);
        }
        let params = free_params(&cfg, &DEFAULT_FREE.map(String::from)).unwrap();
        let fit = identify(&cfg, &params, &trials, &[], &FitOptions::default()).unwrap();
        assert!(fit.trials[3].outlier, "{:?}", fit.trials[3]);
        assert!(fit.trials[..3].iter().all(|t| !t.outlier));
        assert!(fit.trials[3].weight < 0.1 * fit.trials[0].weight, "{:?}", fit.trials);
        let plain = identify(
            &cfg,
            &params,
            &trials,
            &[],
            &FitOptions {
                max_reweightings: 1,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let err = |f: &Fit| (f.params[0].value - 0.82).abs();
        assert!(
            err(&fit) < 0.2 * err(&plain),
            "robust {} vs plain {}",
            fit.params[0].value,
            plain.params[0].value
        );
    }

    #[test]
    fn a_value_pushed_past_its_bound_stays_on_it_and_says_so() {
        let cfg = config::reference();
        // Faster than the config's launcher with no rail friction at all: the fit pushes the
        // friction below zero, which the config does not allow.
        let p = free_params(&cfg, &["friction.slider_rail".into()]).unwrap();
        let truth = config_with(&cfg, &p, &[0.0]).unwrap();
        let mut trials: Vec<TrialData> = [(380e3, 20.0), (531e3, 20.0)]
            .iter()
            .enumerate()
            .map(|(i, &(pr, m))| synthetic(&truth, i + 1, pr, m, 0.0))
            .collect();
        for t in &mut trials {
            for (_, v) in t.velocity.iter_mut() {
                *v *= 1.01;
            }
        }
        let fit = identify(&cfg, &p, &trials, &[], &FitOptions::default()).unwrap();
        assert_eq!(fit.params[0].value, 0.0);
        assert!(fit.params[0].on_bound, "{:?}", fit.params);
        // Within its bounds it is not on one.
        let within = config_with(&cfg, &p, &[0.01]).unwrap();
        let inside = identify(
            &cfg,
            &p,
            &[synthetic(&within, 1, 450e3, 20.0, 0.0)],
            &[],
            &FitOptions::default(),
        )
        .unwrap();
        let v = inside.params[0].value;
        assert!(
            !inside.params[0].on_bound && (v - 0.01).abs() < 1e-5,
            "{:?}",
            inside.params
        );
    }

    #[test]
    fn a_key_the_twin_does_not_use_is_refused() {
        // The pulley block's friction is the plant's only.
        let cfg = config::reference();
        let p = free_params(&cfg, &["cylinder.efficiency".into(), "friction.pulley_block".into()]).unwrap();
        let trials = vec![
            synthetic(&truth(), 1, 400e3, 20.0, 0.0),
            synthetic(&truth(), 2, 500e3, 20.0, 0.0),
        ];
        let e = identify(&cfg, &p, &trials, &[], &FitOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("friction.pulley_block") && e.contains("does not depend on it"),
            "{e}"
        );
    }

    #[test]
    fn refusals() {
        let cfg = config::reference();
        let truth = truth();
        let p = free_params(&cfg, &DEFAULT_FREE.map(String::from)).unwrap();
        let one = vec![synthetic(&truth, 1, 450e3, 20.0, 0.0)];
        assert!(matches!(
            identify(&cfg, &p, &one, &[], &FitOptions::default()),
            Err(IdentifyError::TooFewTrials { trials: 1, params: 2 })
        ));
        assert!(matches!(
            identify(&cfg, &p, &[], &one, &FitOptions::default()),
            Err(IdentifyError::TooFewTrials { trials: 0, params: 2 })
        ));
        let mut still = one[0].clone();
        still.measured_launch_velocity_mps = 0.0;
        assert!(matches!(
            identify(&cfg, &p, &[still.clone(), still], &[], &FitOptions::default()),
            Err(IdentifyError::NoMotion)
        ));
        let mut no_p = one[0].clone();
        no_p.pressure.clear();
        no_p.number = 2;
        let e = identify(&cfg, &p, &[one[0].clone(), no_p], &[], &FitOptions::default()).unwrap_err();
        assert!(matches!(e, IdentifyError::NoPressure { trial: 2, .. }), "{e}");
    }

    #[test]
    fn efficiency_and_slope_scale_are_inseparable_in_velocity_alone() {
        // μ and the wedge's slope scale enter the twin nearly as a product (μ F f'); only the
        // pressure along the rail tells them apart. Without pressure weight they are one.
        let cfg = config::reference();
        let p = free_params(
            &cfg,
            &["cylinder.efficiency".into(), crate::identify::WEDGE_SCALE.into()],
        )
        .unwrap();
        let truth = config_with(&cfg, &p, &[0.85, 1.0]).unwrap();
        let mut trials: Vec<TrialData> = [(400e3, 20.0), (531e3, 20.0)]
            .iter()
            .enumerate()
            .map(|(i, &(pr, m))| synthetic(&truth, i + 1, pr, m, 0.002))
            .collect();
        for t in &mut trials {
            t.pressure_noise_pa = 1e9;
        }
        let fit = identify(&cfg, &p, &trials, &[], &FitOptions::default()).unwrap();
        assert_eq!(fit.inseparable.len(), 1, "{:?}", fit.correlation);
        assert!(fit.inseparable[0].correlation.abs() > 0.95);
    }
}
