//! What the fit can say about its parameters: residual statistics (RMS, median, the lag-1
//! autocorrelation the standard errors are inflated for), the correlation of the parameters,
//! and the search for a further firing that would tell an inseparable pair apart.
//!
//! **Standard errors.** `s² (JᵀWJ)⁻¹` with `s²` the weighted residual variance of the trials
//! that are not outliers, inflated by
//! `(1 + ρ)/(1 − ρ)` for the residuals' lag-1 autocorrelation ρ: the samples of one firing
//! (a filtered velocity at 1 kHz, a twin that differs from the hardware smoothly) are far from
//! independent, and counting them as independent would give errors too small by that factor.

use super::lm::{jacobian, stack, Problem};
use super::{config_with, FreeParam, TrialData};
use crate::config::BenchConfig;
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::AtomicU64;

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

impl Inseparable {
    /// What to say about the pair: that these firings cannot tell them apart, and which further
    /// firing would (or that none would).
    pub fn describe(&self) -> String {
        let head = format!(
            "{} and {} cannot be told apart with these firings (correlation {:.3})",
            self.a, self.b, self.correlation
        );
        let firing = |f: &Separator| {
            format!(
                "{:.0} kPa with a {:.1} kg UAV",
                f.inflation_pressure_pa / 1e3,
                f.uav_mass_kg
            )
        };
        match &self.best_firing {
            Some(f) if self.separates => format!(
                "{head}: a further firing at {} would bring it to {:.3}.",
                firing(f),
                f.correlation_after
            ),
            Some(f) => format!(
                "{head}: no further firing at 0.5–1.5× these inflation pressures and 0.5–2× this UAV mass \
                 would separate them (the best of {} tried, {}, leaves {:.3}): they act alike on every firing; \
                 fit one of them and keep the other at a value measured another way.",
                self.candidates_tried,
                firing(f),
                f.correlation_after
            ),
            None => format!("{head}: the twin did not launch at any of the further firings tried."),
        }
    }
}

pub(super) fn rms(r: &DVector<f64>) -> f64 {
    if r.is_empty() {
        0.0
    } else {
        (r.norm_squared() / r.len() as f64).sqrt()
    }
}

pub(super) fn median(v: &[f64]) -> f64 {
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
pub(super) fn lag1_autocorrelation(trials: &[TrialData], res: &[DVector<f64>], weights: &[f64]) -> f64 {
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

pub(super) fn correlation_of(inv: &DMatrix<f64>) -> Vec<Vec<f64>> {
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

/// Candidate further firings: the fitted trials' mean pressure and mass, scaled.
pub(super) fn candidates(trials: &[TrialData]) -> Vec<(f64, f64)> {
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
pub(super) fn candidate_information(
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
