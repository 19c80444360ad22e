//! The fit: bounded Levenberg–Marquardt (`lm.rs`) inside a robust (IRLS) loop, and what
//! it can say (standard errors, correlations and inseparable pairs: `stats.rs`).
//!
//! **Robust loss.** A Cauchy weight per *trial*, `w = 1 / (1 + (z/c)²)` with `z` the trial's
//! residual RMS over the median trial's (c = 2 by default): a firing whose residuals are many
//! times the others' (a leak) is weighed down and named an outlier (`z` above 3), while the
//! trials that agree keep equal weights. One weight per firing rather than per sample because a
//! fault spoils a whole firing, and per-sample weights would still let its many samples pull.

use super::lm::{lm, residuals, Problem};
use super::stats::{candidate_information, candidates, correlation_of, lag1_autocorrelation, median, rms};
pub use super::stats::{Inseparable, Separator};
use super::{config_with, FreeParam, IdentifyError, TrialData};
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
