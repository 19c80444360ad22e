//! The bounded Levenberg–Marquardt solver under the robust fit ([`super::fit`]): the trials'
//! normalised residuals, evaluated in parallel, their forward-difference Jacobian, and the
//! damped, bounded steps.
//!
//! **Why a Levenberg–Marquardt of our own.** The crates that have one do not fit this build:
//! `levenberg-marquardt` 0.15 and argmin-math 0.5's nalgebra backend are built on nalgebra 0.34
//! (this crate is locked to 0.35: a second nalgebra, whose matrices are not ours), and argmin's
//! `Vec` backend has no matrix inverse, so its `GaussNewton` cannot run on it. Neither handles
//! bounds, and the robust loop around it is ours anyway. What is left is small: the damped
//! normal equations `(JᵀJ + λ diag JᵀJ) δ = −Jᵀr`, solved by nalgebra's Cholesky, with the
//! parameters that sit on a bound and are pushed outwards held there (an active set).

use super::{config_with, FreeParam, IdentifyError, TrialData};
use crate::bench::twin::Prediction;
use crate::config::BenchConfig;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

/// Normalised residuals of one trial against a prediction: velocity samples, then pressure.
/// Past the twin's release point the twin holds its release values (its velocity is at its
/// peak there, so this is smooth), so that a parameter that shortens the launch still has
/// residuals to answer for every measured sample.
pub(super) fn residuals(pred: &Prediction, t: &TrialData) -> Option<DVector<f64>> {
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

pub(super) struct Problem<'a> {
    pub(super) cfg: &'a BenchConfig,
    pub(super) params: &'a [FreeParam],
    pub(super) trials: &'a [TrialData],
    pub(super) evaluations: AtomicU64,
}

impl Problem<'_> {
    /// Residuals of every trial for each parameter vector, all in parallel; None where the
    /// config refuses the values or the twin does not launch.
    pub(super) fn eval(&self, thetas: &[Vec<f64>]) -> Vec<Option<Vec<DVector<f64>>>> {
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

pub(super) fn stack(res: &[DVector<f64>], weights: &[f64]) -> DVector<f64> {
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
pub(super) fn jacobian(problem: &Problem, theta: &[f64], r0: &DVector<f64>, weights: &[f64]) -> Option<DMatrix<f64>> {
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

pub(super) struct LmOutcome {
    pub(super) theta: Vec<f64>,
    pub(super) residuals: Vec<DVector<f64>>,
    pub(super) jacobian: DMatrix<f64>,
    pub(super) iterations: usize,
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

pub(super) fn lm(
    problem: &Problem,
    theta0: &[f64],
    weights: &[f64],
    max_iterations: usize,
) -> Result<LmOutcome, IdentifyError> {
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
