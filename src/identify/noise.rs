//! The unit's noise model: each compared channel's residual statistics on the fitted firings,
//! replayed through the bench with the fitted config (the residuals the monitor compares, as
//! the bench would see them with the written config), and the launch figures' scatter about
//! the fitted twin. `docs/noise-model.md` derives every estimator; in brief:
//!
//! **Channels.** On the samples the monitor compares (the powered phase; acceleration and the
//! UAV's after the settle time) pooled over the firings: the bias is the mean residual, σ the
//! standard deviation about it, ρ₁ the lag-1 autocorrelation of the deviations (pairs within a
//! firing only), and the effective number of independent samples per firing that of an AR(1)
//! series, `n_eff = n̄ · (1 − ρ₁)/(1 + ρ₁)`: the variance of a firing's mean residual is
//! `σ²/n_eff`, which is what a sequential test accumulating the residual has to beat.
//!
//! **Profile.** With two firings or more, each channel's mean residual along the rail (32
//! bins of travel, `residual_profile`) is the mismatch that repeats from firing to firing; the
//! statistics above are of the residuals about it, σ scaled by `√((m + 1)/(m − 1))` for a new
//! firing judged against a profile estimated from `m`. Lag-1 misses what persists through a
//! whole firing (its inflation moves its residual as one): ρ₁ is the larger of the lag-1
//! estimate and `(f − 1)/(f + 1)`, `f = n̄·Var(firing means)/σ²` the variance inflation the
//! firings' means show.
//!
//! **Launch figures** (launch velocity, peak acceleration; measured − twin per firing). Their
//! scatter from three firings alone has two degrees of freedom, so σ is the larger of:
//! * a floor from what is known well: the within-firing residual level `σ_ch/√n_eff` of the
//!   channel the figure is read from, and the twin's prediction uncertainty, the fit's parameter
//!   covariance propagated to the figure (`gᵀ C g`, `g` its gradient by central differences);
//! * the firings' own sample σ `s`;
//!
//! and the number of firings is written beside it: the end test's threshold (bench/detect.rs)
//! carries the Student-t of `n − 1` degrees of freedom and the `√(1 + 1/n)` of a new firing
//! judged against a bias from `n`.

use super::{config_with, Fit, FreeParam, TrialData};
use crate::bench::monitor::Quantity;
use crate::bench::noise::{ChannelNoise, FigureNoise, NoiseModel, ResidualProfile, PROFILE_BINS};
use crate::bench::record::{Record, Residuals};
use crate::bench::Bench;
use crate::config::BenchConfig;
use crate::model::STANDARD_GRAVITY_MPS2;
use crate::replay::{feed, Session};

/// Highest |ρ₁| an estimate is allowed (a residual that is a smooth curve would give 1 and no
/// effective samples at all; one in a thousand samples independent is where it stops).
pub const MAX_RHO1: f64 = 0.998;

/// One trial's residuals as the bench compared them, replayed with one config.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrialResiduals {
    /// The bench's trial number within its source.
    pub source_trial: u32,
    /// Each compared channel's residual series in time order (position since release,
    /// measured − reference), indexed by [`Quantity`] as `Quantity::ALL` orders them.
    pub channels: [Vec<(f64, f64)>; 5],
    /// Launch velocity, measured − twin (NaN for a trial not judged).
    pub launch_velocity_mps: f64,
    /// Peak acceleration of the upper slider, measured − twin.
    pub peak_acceleration_mps2: f64,
}

impl TrialResiduals {
    pub fn channel(&self, q: Quantity) -> &[(f64, f64)] {
        &self.channels[q as usize]
    }
}

fn value(r: &Residuals, q: Quantity) -> f64 {
    match q {
        Quantity::Velocity => r.velocity_mps,
        Quantity::Acceleration => r.acceleration_mps2,
        Quantity::Pressure => r.pressure_pa,
        Quantity::Mechanical => r.mechanical_mps,
        Quantity::UavAccel => r.uav_accel_mps2,
    }
}

/// Replays `session` through the bench with `cfg` (as `replay` does) and returns each trial's
/// compared residuals.
///
/// The bench records the residuals of every channel at each upper-slider estimate of the powered
/// phase, each channel's the last it compared (zero before its first): a channel's sample is
/// taken where its value changes, so the pressure and the IMU count at their own rates (two
/// of their samples between two estimates count once) and a channel not yet compared (the
/// acceleration in its settle time) counts not at all.
pub fn residuals_from_session(session: &Session, cfg: &BenchConfig) -> Vec<TrialResiduals> {
    let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
    let (mut records, mut send) = (Vec::with_capacity(64), Vec::with_capacity(8));
    let mut out = Vec::new();
    let mut current = TrialResiduals::default();
    let mut last = Residuals::default();
    let mut x_m = 0.0;
    for input in crate::replay::each(&session.inputs) {
        feed(&mut bench, &input, &mut records, &mut send);
        send.clear();
        for r in records.drain(..) {
            match r {
                Record::Twin { x_m: x, .. } => x_m = x,
                Record::Residuals { residuals, .. } => {
                    for q in Quantity::ALL {
                        let (v, before) = (value(&residuals, q), value(&last, q));
                        if v.is_finite() && v.to_bits() != before.to_bits() {
                            current.channels[q as usize].push((x_m, v));
                        }
                    }
                    last = residuals;
                }
                Record::Trial(s) => {
                    let judged = s.not_judged().is_none();
                    let nan_unless = |v: f64| if judged { v } else { f64::NAN };
                    current.source_trial = s.trial;
                    current.launch_velocity_mps = nan_unless(s.launch_velocity_mps - s.twin_launch_velocity_mps);
                    current.peak_acceleration_mps2 =
                        nan_unless((s.max_overload_g - s.twin_max_overload_g) * STANDARD_GRAVITY_MPS2);
                    out.push(std::mem::take(&mut current));
                    last = Residuals::default();
                }
                _ => {}
            }
        }
    }
    out
}

/// A channel's statistics from its residual series of each firing (see the module's text).
/// No sample: σ and n_eff 0 (the channel was not compared; a detector has nothing to watch).
pub fn channel_noise(firings: &[&[f64]]) -> ChannelNoise {
    let n: usize = firings.iter().map(|f| f.len()).sum();
    if n < 2 {
        return ChannelNoise {
            bias: firings.iter().flat_map(|f| f.iter()).sum::<f64>(),
            sigma: 0.0,
            rho1: 0.0,
            n_eff: 0.0,
        };
    }
    let bias = firings.iter().flat_map(|f| f.iter()).sum::<f64>() / n as f64;
    let ss: f64 = firings.iter().flat_map(|f| f.iter()).map(|x| (x - bias).powi(2)).sum();
    let sigma = (ss / (n - 1) as f64).sqrt();
    // Lag-1 pairs within each firing only (a firing's last sample is not followed by the next
    // firing's first), about the pooled bias: a firing that sits off the bias is a correlation
    // the sequential test accumulates, and it is counted as one.
    let lag: f64 = firings
        .iter()
        .map(|f| f.windows(2).map(|w| (w[0] - bias) * (w[1] - bias)).sum::<f64>())
        .sum();
    let rho1 = if ss > 0.0 {
        (lag / ss).clamp(-MAX_RHO1, MAX_RHO1)
    } else {
        0.0
    };
    let counted = firings.iter().filter(|f| !f.is_empty()).count().max(1);
    let per_firing = n as f64 / counted as f64;
    // Lag-1 misses what persists through a whole firing (its inflation pressure moves its
    // residual as one): the variance inflation the firings' means show, `n̄·Var(mean)/σ²`, taken
    // as the AR(1) coefficient that gives it, `(f − 1)/(f + 1)`, when that is the larger.
    let means: Vec<f64> = firings
        .iter()
        .filter(|f| !f.is_empty())
        .map(|f| f.iter().sum::<f64>() / f.len() as f64)
        .collect();
    let rho1 = if means.len() >= 2 && sigma > 0.0 {
        let var_means = means.iter().map(|m| (m - bias).powi(2)).sum::<f64>() / (means.len() - 1) as f64;
        let f = (per_firing * var_means / (sigma * sigma)).max(1.0);
        rho1.max(((f - 1.0) / (f + 1.0)).min(MAX_RHO1))
    } else {
        rho1
    };
    ChannelNoise {
        bias,
        sigma,
        rho1,
        n_eff: effective_samples(per_firing, rho1),
    }
}

/// Effective number of independent samples among `n` of an AR(1) series with lag-1
/// autocorrelation `rho1`: `n (1 − ρ₁)/(1 + ρ₁)`, at least one sample and at most `n`.
pub fn effective_samples(n: f64, rho1: f64) -> f64 {
    if n <= 0.0 {
        return 0.0;
    }
    (n * (1.0 - rho1) / (1.0 + rho1)).clamp(n.min(1.0), n)
}

/// The two-sided 97.5 % quantile of Student's t with `dof` degrees of freedom (the table to 30,
/// the Cornish–Fisher expansion beyond: within 1e-3 there).
pub fn student_t_975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match dof {
        0 => f64::INFINITY,
        d if d <= 30 => T[d - 1],
        d => {
            let (z, v) = (Z_975, d as f64);
            z + (z.powi(3) + z) / (4.0 * v) + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * v * v)
        }
    }
}

/// The standard normal's 97.5 % quantile.
pub const Z_975: f64 = 1.959_964;

/// How a launch figure's σ was bounded (all in the figure's unit).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FigureBound {
    /// The firings' sample σ (n − 1 degrees of freedom; NaN below two firings).
    pub sample_sigma: f64,
    /// The within-firing residual level, `σ_ch/√n_eff`.
    pub within_sigma: f64,
    /// The twin's prediction σ from the fit's parameter covariance.
    pub prediction_sigma: f64,
    /// `√(within² + prediction²)`.
    pub floor: f64,
    /// What set σ: "firings" or "floor".
    pub set_by: &'static str,
}

/// A launch figure's noise from its per-firing differences (measured − twin) and its floor's
/// two parts (see the module's text). No firing: σ 0, firings 0.
pub fn figure_noise(diffs: &[f64], within_sigma: f64, prediction_sigma: f64) -> (FigureNoise, FigureBound) {
    let d: Vec<f64> = diffs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = d.len();
    let floor = (within_sigma.powi(2) + prediction_sigma.powi(2)).sqrt();
    let mut bound = FigureBound {
        sample_sigma: f64::NAN,
        within_sigma,
        prediction_sigma,
        floor,
        set_by: "floor",
    };
    if n == 0 {
        let none = FigureNoise {
            bias: 0.0,
            sigma: 0.0,
            firings: 0,
        };
        return (none, bound);
    }
    let bias = d.iter().sum::<f64>() / n as f64;
    let mut sigma = floor;
    if n >= 2 {
        let s = (d.iter().map(|x| (x - bias).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        bound.sample_sigma = s;
        if s > floor {
            sigma = s;
            bound.set_by = "firings";
        }
    }
    // The estimate's own uncertainty (n − 1 degrees of freedom, a bias from n firings) is in the
    // end test's threshold, `t(α/2, n−1)·√(1 + 1/n)` (bench/detect.rs), not here.
    let figure = FigureNoise {
        bias,
        sigma,
        firings: n as u32,
    };
    (figure, bound)
}

/// The noise model and how it was found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NoiseEstimate {
    pub model: NoiseModel,
    /// The trials (numbers across the recordings) it was estimated on: the fitted trials that are
    /// not outliers and that the replay found.
    pub trials: Vec<usize>,
    /// Compared samples per channel, over all those trials (`Quantity::ALL`'s order; in JSON
    /// by the channel's name).
    #[serde(serialize_with = "per_channel")]
    pub samples: [usize; 5],
    /// Standard error of each channel's bias, `σ/√(n_eff · firings)`.
    #[serde(serialize_with = "per_channel")]
    pub bias_standard_error: [f64; 5],
    pub launch_velocity_bound: FigureBound,
    pub peak_acceleration_bound: FigureBound,
}

impl NoiseEstimate {
    /// The launch figures as reports list them: name, unit, noise, and how its σ was bounded.
    pub fn figures(&self) -> [(&'static str, &'static str, FigureNoise, FigureBound); 2] {
        [
            (
                "launch velocity",
                "m/s",
                self.model.launch_velocity,
                self.launch_velocity_bound,
            ),
            (
                "peak acceleration",
                "m/s²",
                self.model.peak_acceleration,
                self.peak_acceleration_bound,
            ),
        ]
    }
}

/// A per-channel array as a map by the channel's name (as `NoiseModel` names its fields).
fn per_channel<T: serde::Serialize, S: serde::Serializer>(v: &[T; 5], s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(5))?;
    for (q, x) in Quantity::ALL.iter().zip(v) {
        m.serialize_entry(q, x)?;
    }
    m.end()
}

/// The twin's figure prediction σ for `t` at the fit's optimum: `gᵀ C g`, with `C` the fit's
/// parameter covariance (its standard errors and correlations) and `g` by central differences.
fn prediction_sigma(
    cfg: &BenchConfig,
    params: &[FreeParam],
    fit: &Fit,
    t: &TrialData,
    figure: fn(&crate::model::LaunchMetrics) -> f64,
) -> Option<f64> {
    let theta: Vec<f64> = fit.params.iter().map(|p| p.value).collect();
    let mut g = Vec::with_capacity(theta.len());
    for (j, p) in fit.params.iter().enumerate() {
        let se = p.standard_error;
        if !(se.is_finite() && se > 0.0) {
            return None;
        }
        // A tenth of a standard error, inside the bounds.
        let h = 0.1 * se;
        let at = |v: f64| {
            let mut th = theta.clone();
            th[j] = v.clamp(p.lower, p.upper);
            let c = config_with(cfg, params, &th).ok()?;
            Some((th[j], figure(&t.predict(&c).ok()?.metrics)))
        };
        let ((a, fa), (b, fb)) = (at(p.value - h)?, at(p.value + h)?);
        if b <= a {
            return None;
        }
        g.push((fb - fa) / (b - a));
    }
    let mut var = 0.0;
    for (i, pi) in fit.params.iter().enumerate() {
        for (j, pj) in fit.params.iter().enumerate() {
            let c = if i == j { 1.0 } else { fit.correlation[i][j] };
            if !c.is_finite() {
                return None;
            }
            var += g[i] * g[j] * c * pi.standard_error * pj.standard_error;
        }
    }
    Some(var.max(0.0).sqrt())
}

/// Each channel's mean residual along the rail over the firings, in [`PROFILE_BINS`] bins of
/// the upper slider's travel up to the farthest compared position: the part of the twin's
/// mismatch with the unit that repeats from firing to firing, which the detectors take out
/// before they judge (a bias that is a constant would leave it in σ and blind them). None
/// below two firings (a profile from one firing is that firing's noise).
pub fn residual_profile(firings: &[&TrialResiduals]) -> Option<ResidualProfile> {
    if firings.len() < 2 {
        return None;
    }
    let end_m = firings
        .iter()
        .flat_map(|r| r.channels.iter().flatten())
        .map(|&(x, _)| x)
        .filter(|x| x.is_finite())
        .fold(0.0f64, f64::max);
    if end_m <= 0.0 {
        return None;
    }
    let mut p = ResidualProfile {
        end_m,
        mean: [[0.0; PROFILE_BINS]; 5],
    };
    for q in Quantity::ALL {
        let (mut sum, mut n) = ([0.0; PROFILE_BINS], [0u32; PROFILE_BINS]);
        for &(x, v) in firings.iter().flat_map(|r| r.channel(q)) {
            let b = p.bin(x);
            sum[b] += v;
            n[b] += 1;
        }
        for b in 0..PROFILE_BINS {
            // A bin no sample fell in: no mismatch known there.
            p.mean[q as usize][b] = if n[b] > 0 { sum[b] / f64::from(n[b]) } else { 0.0 };
        }
    }
    Some(p)
}

/// The noise model from the fitted trials' replayed residuals.
///
/// `fitted` are the fit's trials (as fitted, in the fit's order), `replayed` each one's residuals
/// replayed with the fitted config (None: the replay did not find the trial); outliers of the
/// fit are left out, as they are not nominal firings. `cfg` and `params` are the fit's, for the
/// prediction's covariance. None when no trial is left.
pub fn noise_model(
    cfg: &BenchConfig,
    params: &[FreeParam],
    fit: &Fit,
    fitted: &[TrialData],
    replayed: &[Option<&TrialResiduals>],
) -> Option<NoiseEstimate> {
    let used: Vec<(&TrialData, &TrialResiduals)> = fitted
        .iter()
        .zip(replayed)
        .zip(&fit.trials)
        .filter(|(_, tf)| !tf.outlier)
        .filter_map(|((t, r), _)| r.map(|r| (t, r)))
        .collect();
    if used.is_empty() {
        return None;
    }
    let mut channels = [ChannelNoise {
        bias: 0.0,
        sigma: 0.0,
        rho1: 0.0,
        n_eff: 0.0,
    }; 5];
    let mut samples = [0; 5];
    let mut bias_se = [f64::NAN; 5];
    let residuals: Vec<&TrialResiduals> = used.iter().map(|(_, r)| *r).collect();
    let profile = residual_profile(&residuals);
    // Residuals about a profile estimated from the same m firings have variance σ²(1 − 1/m); a
    // new firing's about it has σ²(1 + 1/m) (the profile's own error is in it): σ is scaled by
    // √((m + 1)/(m − 1)) to be the new firing's.
    let m = residuals.len() as f64;
    let profile_scale = if profile.is_some() {
        ((m + 1.0) / (m - 1.0)).sqrt()
    } else {
        1.0
    };
    for q in Quantity::ALL {
        let series: Vec<Vec<f64>> = used
            .iter()
            .map(|(_, r)| {
                r.channel(q)
                    .iter()
                    .map(|&(x, v)| v - profile.as_ref().map_or(0.0, |p| p.at(q, x)))
                    .collect()
            })
            .collect();
        let slices: Vec<&[f64]> = series.iter().map(Vec::as_slice).collect();
        let mut c = channel_noise(&slices);
        c.sigma *= profile_scale;
        let firings = slices.iter().filter(|s| !s.is_empty()).count();
        samples[q as usize] = slices.iter().map(|s| s.len()).sum();
        bias_se[q as usize] = if c.n_eff > 0.0 {
            c.sigma / (c.n_eff * firings as f64).sqrt()
        } else {
            f64::NAN
        };
        channels[q as usize] = c;
    }
    let within = |c: ChannelNoise| {
        if c.n_eff > 0.0 {
            c.sigma / c.n_eff.sqrt()
        } else {
            0.0
        }
    };
    let mean_prediction = |figure: fn(&crate::model::LaunchMetrics) -> f64| {
        let v: Vec<f64> = used
            .iter()
            .filter_map(|(t, _)| prediction_sigma(cfg, params, fit, t, figure))
            .collect();
        if v.is_empty() {
            0.0
        } else {
            // The root mean square over the firings' conditions.
            (v.iter().map(|s| s * s).sum::<f64>() / v.len() as f64).sqrt()
        }
    };
    let ch = |q: Quantity| channels[q as usize];
    let (launch_velocity, lv_bound) = figure_noise(
        &used.iter().map(|(_, r)| r.launch_velocity_mps).collect::<Vec<_>>(),
        within(ch(Quantity::Velocity)),
        mean_prediction(|m| m.launch_velocity_mps),
    );
    let (peak_acceleration, pa_bound) = figure_noise(
        &used.iter().map(|(_, r)| r.peak_acceleration_mps2).collect::<Vec<_>>(),
        within(ch(Quantity::Acceleration)),
        mean_prediction(|m| m.max_overload_g * STANDARD_GRAVITY_MPS2),
    );
    Some(NoiseEstimate {
        model: NoiseModel {
            velocity: ch(Quantity::Velocity),
            acceleration: ch(Quantity::Acceleration),
            pressure: ch(Quantity::Pressure),
            mechanical: ch(Quantity::Mechanical),
            uav_accel: ch(Quantity::UavAccel),
            launch_velocity,
            peak_acceleration,
            profile,
        },
        trials: used.iter().map(|(t, _)| t.number).collect(),
        samples,
        bias_standard_error: bias_se,
        launch_velocity_bound: lv_bound,
        peak_acceleration_bound: pa_bound,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gaussian samples (Box–Muller on a fixed LCG).
    fn gaussian(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        let mut uniform = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        move || (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos()
    }

    /// An AR(1) series `x_t = ρ x_{t−1} + e_t` of stationary σ `sigma` about `bias`.
    fn ar1(n: usize, rho: f64, sigma: f64, bias: f64, seed: u64) -> Vec<f64> {
        let mut g = gaussian(seed);
        let innovation = sigma * (1.0 - rho * rho).sqrt();
        let mut x = sigma * g();
        (0..n)
            .map(|_| {
                let v = x;
                x = rho * x + innovation * g();
                bias + v
            })
            .collect()
    }

    #[test]
    fn an_ar1_series_is_estimated_within_its_sampling_error() {
        // Three firings of 2 000 samples, ρ = 0.8, σ = 0.02, bias 0.005.
        let (rho, sigma, bias, n) = (0.8, 0.02, 0.005, 2000);
        let firings: Vec<Vec<f64>> = (0..3).map(|k| ar1(n, rho, sigma, bias, 11 + k)).collect();
        let slices: Vec<&[f64]> = firings.iter().map(Vec::as_slice).collect();
        let c = channel_noise(&slices);
        let total = (3 * n) as f64;
        // Sampling errors: of ρ̂ √((1 − ρ²)/N); of the mean σ/√N_eff; of σ̂ for AR(1)
        // σ √((1 + ρ²)/(2 N (1 − ρ²))). Four of them allowed.
        let n_eff_total = total * (1.0 - rho) / (1.0 + rho);
        assert!((c.rho1 - rho).abs() < 4.0 * ((1.0 - rho * rho) / total).sqrt(), "{c:?}");
        assert!((c.bias - bias).abs() < 4.0 * sigma / n_eff_total.sqrt(), "{c:?}");
        let se_sigma = sigma * ((1.0 + rho * rho) / (2.0 * total * (1.0 - rho * rho))).sqrt();
        assert!((c.sigma - sigma).abs() < 4.0 * se_sigma, "{c:?}");
        // n_eff per firing: n (1 − ρ)/(1 + ρ) = 222, with ρ̂'s error.
        let expect = n as f64 * (1.0 - rho) / (1.0 + rho);
        assert!((c.n_eff - expect).abs() < 0.15 * expect, "{} vs {expect}", c.n_eff);
    }

    #[test]
    fn white_noise_has_no_autocorrelation_and_nearly_every_sample_counts() {
        // Forty firings: the firings' means scatter as χ²₃₉/39 about σ²/n̄, which may raise ρ₁
        // a little above the lag-1 estimate (at its 99.9 % quantile, f = 1.8: ρ₁ = 0.29).
        let firings: Vec<Vec<f64>> = (0..40).map(|k| ar1(250, 0.0, 1.5e3, -200.0, 3 + k)).collect();
        let slices: Vec<&[f64]> = firings.iter().map(Vec::as_slice).collect();
        let c = channel_noise(&slices);
        assert!(c.rho1 > -4.0 / (1e4f64).sqrt() && c.rho1 < 0.29, "{c:?}");
        assert!((c.sigma - 1.5e3).abs() < 4.0 * 1.5e3 / (2e4f64).sqrt(), "{c:?}");
        assert!((c.bias + 200.0).abs() < 4.0 * 1.5e3 / 1e2, "{c:?}");
        assert!(c.n_eff > 0.55 * 250.0 && c.n_eff <= 250.0, "{c:?}");
    }

    #[test]
    fn a_firing_that_sits_off_the_others_is_counted_as_correlation() {
        // White within each firing, but each firing's mean 0.5 σ off the next: lag-1 sees
        // nothing, the firings' means say f = n̄·Var(mean)/σ² ≫ 1.
        let firings: Vec<Vec<f64>> = (0..4)
            .map(|k| ar1(400, 0.0, 1.0, if k % 2 == 0 { 0.5 } else { -0.5 }, 11 + k))
            .collect();
        let slices: Vec<&[f64]> = firings.iter().map(Vec::as_slice).collect();
        let c = channel_noise(&slices);
        assert!(c.rho1 > 0.9, "{c:?}");
        assert!(c.n_eff < 20.0, "{c:?}");
    }

    #[test]
    fn lag_pairs_do_not_cross_firings() {
        // Two firings each constant at ±1 about a zero bias: within a firing every pair is
        // (+1)(+1) or (−1)(−1), so ρ₁ is (n − 1)/n per firing, not dragged down by the jump.
        let a = vec![1.0; 10];
        let b = vec![-1.0; 10];
        let c = channel_noise(&[&a, &b]);
        assert_eq!(c.bias, 0.0);
        assert!((c.rho1 - 0.9).abs() < 1e-12, "{c:?}");
        // Concatenated into one series the jump would count: 17/20 instead of 18/20.
        let joined: Vec<f64> = a.iter().chain(&b).copied().collect();
        assert!((channel_noise(&[&joined]).rho1 - 0.85).abs() < 1e-12);
    }

    #[test]
    fn a_channel_without_samples_has_no_noise_to_judge_by() {
        let c = channel_noise(&[&[], &[]]);
        assert_eq!((c.sigma, c.n_eff), (0.0, 0.0));
        assert_eq!(effective_samples(0.0, 0.5), 0.0);
        // At most n, at least one.
        assert_eq!(effective_samples(100.0, -0.9), 100.0);
        assert_eq!(effective_samples(100.0, MAX_RHO1), 1.0);
        assert!((effective_samples(100.0, 0.5) - 100.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn student_t_quantiles() {
        assert_eq!(student_t_975(2), 4.303);
        assert!((student_t_975(31) - 2.040).abs() < 1e-3, "{}", student_t_975(31));
        assert!((student_t_975(120) - 1.980).abs() < 1e-3, "{}", student_t_975(120));
        assert!(student_t_975(0).is_infinite());
    }

    #[test]
    fn a_figure_from_three_firings_is_the_larger_of_their_scatter_and_the_floor() {
        // Three firings 0.01 m/s apart: s = 0.01 (the t and the new firing's √(1 + 1/n) are in
        // the end test's threshold, not here).
        let (f, b) = figure_noise(&[0.02, 0.03, 0.04], 0.001, 0.002);
        assert!((f.bias - 0.03).abs() < 1e-12);
        assert_eq!(f.firings, 3);
        assert!((b.sample_sigma - 0.01).abs() < 1e-12);
        assert!((f.sigma - 0.01).abs() < 1e-12, "{}", f.sigma);
        assert_eq!(b.set_by, "firings");
        // Firings that agree by chance cannot bring σ under what is known from within them.
        let (f, b) = figure_noise(&[0.03, 0.03, 0.0300001], 0.003, 0.004);
        assert!((f.sigma - 0.005).abs() < 1e-9, "{}", f.sigma);
        assert_eq!(b.set_by, "floor");
        // One firing: the floor; none: nothing; a trial not judged does not count.
        let (f, _) = figure_noise(&[0.1, f64::NAN], 0.003, 0.004);
        assert_eq!(f.firings, 1);
        assert!((f.sigma - 0.005).abs() < 1e-12);
        assert_eq!(figure_noise(&[], 1.0, 1.0).0.firings, 0);
    }
}
