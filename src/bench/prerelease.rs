//! Pre-release checks: the charged cylinder's decay while the launcher says armed (a leak: the
//! permit is withheld, so a leaking launcher is not fired) and the pressure sensor's reading at
//! rest while it says idle (a bias).
//!
//! Both are tests on the pressure samples of one phase (one armed phase, one idle phase), made at
//! a few looks, each with its share of the false-alarm probability, so that the whole phase stays
//! within [`PreReleaseSettings::false_alarm`]:
//!
//! - **Looks.** At `n = n_min·2^k` samples (k = 0, 1, …), look k spends `α_k = P_fa·2^−(k+1)`;
//!   `Σ α_k ≤ P_fa` however long the phase lasts (a union bound: the looks are correlated, so it
//!   is conservative). A phase shorter than `n_min` samples is not judged (the check abstains).
//! - **Leak.** Least-squares line `p = a + b·t` over the phase's samples; the slope's standard
//!   error `σ_b = √(s²/Stt · f)`, `s²` the residuals' variance, `Stt = Σ(t−t̄)²`, and
//!   `f = (1+ρ)/(1−ρ)` the variance inflation of residuals with lag-1 autocorrelation `ρ` (taken
//!   as 0 when the estimate is negative: never a narrower threshold than white noise gives).
//!   Flagged when the decay `−b` exceeds `max(t(α_k, ν)·σ_b, r_min·p_abs)`: one-sided, `ν =
//!   n/f − 2` effective degrees of freedom, `r_min` the smallest leak worth stopping a firing for
//!   (a fraction of the absolute charge per second, as a leak drains the gas).
//! - **Bias.** The mean gauge reading `m` with `σ_m = √(s²/n · f)`; flagged when
//!   `|m| > max(t(α_k/2, ν)·σ_m, b_min)`: two-sided (a bias of either sign), `ν = n/f − 1`.
//!   Only where the reading is gauge, or absolute with an ambient measured on the bus: against a
//!   configured ambient the weather would be a bias.

use super::record::{EventKind, Flag, FlagKind, Record};
pub use super::stats::{normal_upper_quantile, t_upper_quantile};
use super::Bench;
use crate::bench::monitor::Severity;
use crate::can::Frame;
use crate::protocol::map::Role;
use crate::protocol::LauncherState;

/// Probability of a false pre-release flag per phase (one armed phase for the leak check, one
/// idle phase for the bias check) on a launcher whose pressure is constant with white noise:
/// 1e-5, a tenth of the detectors' default per firing
/// ([`super::detect::DEFAULT_FALSE_ALARM_PER_FIRING`]), so both checks together add a fifth to
/// it. A withheld permit stops a good unit's firing: it must be rarer than a flag after one.
pub const PRE_RELEASE_FALSE_ALARM: f64 = 1e-5;

/// The smallest leak stopped: 0.2 %/s of the absolute charge. Over an armed wait of 0.5 s it
/// costs 0.1 % of the charge (0.6 kPa on the reference), under 0.1 % of launch velocity: within
/// the twin's own error, and the inflation is measured just before the release anyway. Slower
/// leaks are not worth a refused firing.
pub const MIN_LEAK_RATE_PER_S: f64 = 0.002;

/// The smallest bias flagged at rest: 1 kPa, 0.2 % of the reference's 531 kPa charge (twice the
/// sensor's 500 Pa noise), so that a bias flagged is one that shifts the twin's inflation.
pub const MIN_BIAS_PA: f64 = 1_000.0;

/// Samples before the first look: 32 ms at 1 kHz, 160 ms at 200 Hz. Fewer give a residual
/// variance too uncertain for the threshold's t quantile to mean much.
pub const MIN_SAMPLES: u32 = 32;

/// Effective samples (`n/f`) below which a look abstains: a strongly autocorrelated series has
/// too few independent samples to judge.
const MIN_EFFECTIVE_SAMPLES: f64 = 12.0;

/// The pre-release checks' settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreReleaseSettings {
    /// [`PRE_RELEASE_FALSE_ALARM`].
    pub false_alarm: f64,
    /// [`MIN_LEAK_RATE_PER_S`].
    pub min_leak_rate_per_s: f64,
    /// [`MIN_BIAS_PA`].
    pub min_bias_pa: f64,
    /// [`MIN_SAMPLES`].
    pub min_samples: u32,
}

impl Default for PreReleaseSettings {
    fn default() -> Self {
        PreReleaseSettings {
            false_alarm: PRE_RELEASE_FALSE_ALARM,
            min_leak_rate_per_s: MIN_LEAK_RATE_PER_S,
            min_bias_pa: MIN_BIAS_PA,
            min_samples: MIN_SAMPLES,
        }
    }
}

/// Running sums of one phase's samples, for a line or a mean and the residuals' lag-1
/// autocorrelation, in constant memory: times in seconds from the first sample, values from the
/// first value (no loss of digits over a long phase).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Series {
    n: u64,
    t0_ns: u64,
    p0: f64,
    st: f64,
    sp: f64,
    stt: f64,
    stp: f64,
    spp: f64,
    /// Over the n−1 consecutive pairs (i−1, i): Σ p_i p_{i−1}, Σ p_i, Σ p_{i−1}, Σ t_i, Σ t_{i−1},
    /// Σ t_i p_{i−1}, Σ t_{i−1} p_i, Σ t_i t_{i−1}.
    lag_pp: f64,
    lag_p_cur: f64,
    lag_p_prev: f64,
    lag_t_cur: f64,
    lag_t_prev: f64,
    lag_tp: f64,
    lag_pt: f64,
    lag_tt: f64,
    last: (f64, f64),
}

/// A line fitted to a phase: its slope (Pa/s) with the slope's standard error, allowing for the
/// residuals' autocorrelation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    pub n: u64,
    pub slope: f64,
    pub slope_se: f64,
    /// The mean value (Pa).
    pub mean: f64,
    /// The residuals' lag-1 autocorrelation as used (≥ 0).
    pub rho: f64,
    /// Effective samples, `n (1−ρ)/(1+ρ)`.
    pub n_eff: f64,
    /// The phase's length, s.
    pub span_s: f64,
}

/// A phase's mean with its standard error, allowing for autocorrelation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanFit {
    pub n: u64,
    pub mean: f64,
    pub mean_se: f64,
    pub rho: f64,
    pub n_eff: f64,
}

/// The variance inflation of a mean or slope for lag-1 autocorrelation `rho` (negative taken as 0,
/// at most 0.95): `(1+ρ)/(1−ρ)`.
fn inflation(rho: f64) -> (f64, f64) {
    let rho = if rho.is_finite() { rho.clamp(0.0, 0.95) } else { 0.95 };
    (rho, (1.0 + rho) / (1.0 - rho))
}

impl Series {
    pub fn len(&self) -> u64 {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn push(&mut self, t_ns: u64, p: f64) {
        if self.n == 0 {
            self.t0_ns = t_ns;
            self.p0 = p;
        }
        let t = t_ns.saturating_sub(self.t0_ns) as f64 * 1e-9;
        let x = p - self.p0;
        if self.n > 0 {
            let (tl, xl) = self.last;
            self.lag_pp += x * xl;
            self.lag_p_cur += x;
            self.lag_p_prev += xl;
            self.lag_t_cur += t;
            self.lag_t_prev += tl;
            self.lag_tp += t * xl;
            self.lag_pt += tl * x;
            self.lag_tt += t * tl;
        }
        self.n += 1;
        self.st += t;
        self.sp += x;
        self.stt += t * t;
        self.stp += t * x;
        self.spp += x * x;
        self.last = (t, x);
    }

    /// The least-squares line, once there are 3 samples spread in time.
    pub fn line(&self) -> Option<LineFit> {
        if self.n < 3 {
            return None;
        }
        let n = self.n as f64;
        let (tb, pb) = (self.st / n, self.sp / n);
        let stt = self.stt - n * tb * tb;
        if stt <= 0.0 {
            return None;
        }
        let stp = self.stp - n * tb * pb;
        let spp = self.spp - n * pb * pb;
        let b = stp / stt;
        let a = pb - b * tb;
        let ssr = (spp - b * stp).max(0.0);
        // Σ e_i e_{i−1} with e = x − a − b t, expanded over the pair sums.
        let m = n - 1.0;
        let c1 = self.lag_pp - a * (self.lag_p_cur + self.lag_p_prev) - b * (self.lag_pt + self.lag_tp)
            + m * a * a
            + a * b * (self.lag_t_cur + self.lag_t_prev)
            + b * b * self.lag_tt;
        let rho_hat = if ssr > 0.0 { (c1 / m) / (ssr / n) } else { 0.0 };
        let (rho, f) = inflation(rho_hat);
        let s2 = ssr / (n - 2.0);
        Some(LineFit {
            n: self.n,
            slope: b,
            slope_se: (s2 / stt * f).sqrt(),
            mean: self.p0 + pb,
            rho,
            n_eff: n / f,
            span_s: self.last.0,
        })
    }

    /// The mean, once there are 2 samples.
    pub fn mean(&self) -> Option<MeanFit> {
        if self.n < 2 {
            return None;
        }
        let n = self.n as f64;
        let pb = self.sp / n;
        let spp = (self.spp - n * pb * pb).max(0.0);
        let m = n - 1.0;
        let c1 = self.lag_pp - pb * (self.lag_p_cur + self.lag_p_prev) + m * pb * pb;
        let rho_hat = if spp > 0.0 { (c1 / m) / (spp / n) } else { 0.0 };
        let (rho, f) = inflation(rho_hat);
        let s2 = spp / (n - 1.0);
        Some(MeanFit {
            n: self.n,
            mean: self.p0 + pb,
            mean_se: (s2 / n * f).sqrt(),
            rho,
            n_eff: n / f,
        })
    }
}

/// When the looks fall: `n_min·2^k` samples, look k spending `P_fa·2^−(k+1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Looks {
    next_n: u64,
    k: u32,
}

impl Looks {
    pub fn new(min_samples: u32) -> Self {
        Looks {
            next_n: u64::from(min_samples.max(3)),
            k: 0,
        }
    }

    /// The false-alarm share of the look due at `n` samples, if one is (then the next is set).
    pub fn due(&mut self, n: u64, false_alarm: f64) -> Option<f64> {
        if n < self.next_n || self.k >= 48 {
            return None;
        }
        let alpha = false_alarm * 0.5f64.powi(self.k as i32 + 1);
        self.k += 1;
        self.next_n = self.next_n.saturating_mul(2);
        Some(alpha)
    }
}

/// The leak test at one look: the decay rate (Pa/s) and its threshold, and the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeakTest {
    pub fit: LineFit,
    pub decay_pa_s: f64,
    pub threshold_pa_s: f64,
    /// The statistical part, `t(α, ν)·σ_b`, and the floor, `r_min·p_abs`.
    pub statistical_pa_s: f64,
    pub floor_pa_s: f64,
    pub charge_abs_pa: f64,
    pub alpha: f64,
}

impl LeakTest {
    pub fn flagged(&self) -> bool {
        self.decay_pa_s > self.threshold_pa_s
    }
}

/// The leak test on `s` at false-alarm share `alpha`, with `ambient_pa` for the absolute charge;
/// None (abstains) with too few effective samples.
pub fn leak_test(s: &Series, alpha: f64, ambient_pa: f64, settings: &PreReleaseSettings) -> Option<LeakTest> {
    let fit = s.line()?;
    if fit.n_eff < MIN_EFFECTIVE_SAMPLES {
        return None;
    }
    let statistical = t_upper_quantile(alpha, fit.n_eff - 2.0) * fit.slope_se;
    let charge_abs_pa = (fit.mean + ambient_pa).max(0.0);
    let floor = settings.min_leak_rate_per_s * charge_abs_pa;
    Some(LeakTest {
        fit,
        decay_pa_s: -fit.slope,
        threshold_pa_s: statistical.max(floor),
        statistical_pa_s: statistical,
        floor_pa_s: floor,
        charge_abs_pa,
        alpha,
    })
}

/// The bias test at one look.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasTest {
    pub fit: MeanFit,
    pub threshold_pa: f64,
    pub statistical_pa: f64,
    pub alpha: f64,
}

impl BiasTest {
    pub fn flagged(&self) -> bool {
        self.fit.mean.abs() > self.threshold_pa
    }
}

/// The bias test on `s` (gauge readings at rest) at false-alarm share `alpha`; None (abstains)
/// with too few effective samples.
pub fn bias_test(s: &Series, alpha: f64, settings: &PreReleaseSettings) -> Option<BiasTest> {
    let fit = s.mean()?;
    if fit.n_eff < MIN_EFFECTIVE_SAMPLES {
        return None;
    }
    let statistical = t_upper_quantile(alpha / 2.0, fit.n_eff - 1.0) * fit.mean_se;
    Some(BiasTest {
        fit,
        threshold_pa: statistical.max(settings.min_bias_pa),
        statistical_pa: statistical,
        alpha,
    })
}

/// One phase's check: its samples, its looks, whether it has flagged.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Phase {
    series: Series,
    looks: Looks,
    flagged: bool,
    /// The carriage moved during the phase: no more samples taken.
    moved: bool,
    /// The last judged look's samples, statistic and threshold, for the release's record.
    last: Option<(u64, f64, f64)>,
}

impl Phase {
    fn new(min_samples: u32) -> Self {
        Phase {
            series: Series::default(),
            looks: Looks::new(min_samples),
            flagged: false,
            moved: false,
            last: None,
        }
    }
}

/// The bench's pre-release state.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PreRelease {
    /// The armed phase under way (leak), the idle phase under way (bias).
    armed: Option<Phase>,
    idle: Option<Phase>,
    /// What the last armed phase concluded, for the release that ends it.
    armed_summary: Option<String>,
    /// What the last idle phase concluded, for the next release.
    idle_summary: Option<String>,
    /// Flags raised with no trial under way, for the trial that follows.
    pub(super) pending: Vec<Flag>,
    /// Their status bits (BENCH_STATUS carries them until that trial starts).
    pub(super) bits: u16,
    /// The permit is withheld for this armed phase (a leak).
    pub(super) holds_permit: bool,
    /// A withholding decided by a pressure sample, carried out after the frame (with `why`).
    withhold: Option<String>,
    /// An ambient pressure has been measured on the bus.
    pub(super) ambient_measured: bool,
    /// The mean reading of the last idle phase, if it was flagged as a bias (for the cause of
    /// the next trial's deviations).
    pub(super) bias_pa: Option<f64>,
    /// The largest statistic over its threshold of the latest armed phase's looks (leak) and of
    /// the latest idle phase's (bias), for the trial's detector readings; None before a look.
    pub(super) leak_peak: Option<f64>,
    pub(super) bias_peak: Option<f64>,
    /// When the launcher said it was armed (kept through the firing that follows): the charge's
    /// ramp before it is not the charge the twin starts from.
    pub(super) armed_since_ns: Option<u64>,
}

impl PreRelease {
    pub(super) fn new() -> Self {
        PreRelease {
            armed: None,
            idle: None,
            armed_summary: None,
            idle_summary: None,
            pending: Vec::new(),
            bits: 0,
            holds_permit: false,
            withhold: None,
            ambient_measured: false,
            bias_pa: None,
            leak_peak: None,
            bias_peak: None,
            armed_since_ns: None,
        }
    }
}

fn kpa(pa: f64) -> String {
    format!("{:.2} kPa", pa * 1e-3)
}

impl Bench {
    /// A change of the launcher's state: a new armed or idle phase starts its check afresh;
    /// leaving the armed phase ends its hold on the permit.
    pub(super) fn prerelease_on_state(&mut self, previous: Option<LauncherState>, state: Option<LauncherState>) {
        let min = self.settings.pre_release.min_samples;
        let pr = &mut self.prerelease;
        if previous == Some(LauncherState::Armed) {
            pr.armed_summary = pr.armed.take().map(|ph| match (ph.flagged, ph.last) {
                (true, _) => "leak check: flagged".to_string(),
                (false, Some((n, decay, threshold))) => format!(
                    "leak check: passed, {} samples over {:.0} ms armed, the last judged look at {n} (decay {decay:.0} Pa/s ≤ threshold {threshold:.0} Pa/s)",
                    ph.series.len(),
                    ph.series.line().map_or(0.0, |f| f.span_s * 1e3)
                ),
                (false, None) => format!(
                    "leak check: not judged, {} samples armed (a look needs {}, {MIN_EFFECTIVE_SAMPLES} of them effectively independent)",
                    ph.series.len(),
                    min.max(3)
                ),
            });
            if pr.holds_permit {
                pr.holds_permit = false;
                pr.withhold = None;
                // Fired anyway (a launcher that does not read permits): the permit comes back
                // when that trial is over, as after an abort.
                if state != Some(LauncherState::Firing) {
                    self.rearm();
                }
            }
        }
        let gauge = self.bus.binding(Role::Pressure).is_some_and(|b| !b.absolute) || self.prerelease.ambient_measured;
        let pr = &mut self.prerelease;
        if previous == Some(LauncherState::Idle) {
            pr.idle_summary = Some(match pr.idle.take() {
                None => "bias check: not judged, idle straight from firing (maybe not vented)".to_string(),
                Some(_) if !gauge => "bias check: not judged, an absolute reading with no ambient measured".to_string(),
                Some(ph) => match (ph.flagged, ph.last) {
                    (true, _) => "bias check: flagged".to_string(),
                    (false, Some((n, mean, threshold))) => format!(
                        "bias check: passed, {} samples at rest, the last judged look at {n} (mean {mean:+.0} Pa within ±{threshold:.0} Pa)",
                        ph.series.len()
                    ),
                    (false, None) => format!(
                        "bias check: not judged, {} samples at rest (a look needs {})",
                        ph.series.len(),
                        min.max(3)
                    ),
                },
            });
        }
        pr.armed = (state == Some(LauncherState::Armed)).then(|| Phase::new(min));
        if pr.armed.is_some() {
            pr.leak_peak = None;
        }
        // Idle straight from firing (a map without a `stopped` state) may still hold the
        // launch's residual pressure: only an idle phase after a stop, a vent or at the start is
        // taken as vented.
        pr.idle =
            (state == Some(LauncherState::Idle) && previous != Some(LauncherState::Firing)).then(|| Phase::new(min));
        if pr.idle.is_some() {
            pr.bias_pa = None;
            pr.bias_peak = None;
        }
    }

    /// One pressure sample (sample time, gauge Pa) for the phase under way.
    pub(super) fn prerelease_on_pressure(&mut self, ts: u64, p: f64, records: &mut Vec<Record>) {
        let settings = self.settings.pre_release;
        if let Some(ph) = self.prerelease.armed.as_mut().filter(|ph| !ph.flagged) {
            if ph.moved || !self.upper.at_rest() {
                // The carriage moves: it fired, whatever the state says yet (a late or lost
                // LAUNCHER_STATE frame); the launch's falling pressure is not a leak.
                ph.moved = true;
                return;
            }
            ph.series.push(ts, p);
            let Some(alpha) = ph.looks.due(ph.series.len(), settings.false_alarm) else {
                return;
            };
            let Some(test) = leak_test(&ph.series, alpha, self.ambient_pa, &settings) else {
                return;
            };
            ph.last = Some((test.fit.n, test.decay_pa_s, test.threshold_pa_s));
            let ratio = test.decay_pa_s / test.threshold_pa_s;
            self.prerelease.leak_peak = Some(self.prerelease.leak_peak.map_or(ratio, |r| r.max(ratio)));
            if !test.flagged() {
                return;
            }
            ph.flagged = true;
            let f = test.fit;
            let detail = format!(
                "armed pressure decays at {:.0} Pa/s ({:.2} %/s of the {} absolute charge) over {} samples, {:.0} ms: beyond the threshold {:.0} Pa/s = max(t(α = {:.1e}, ν = {:.0}) {:.2} × σ_slope {:.0} Pa/s, floor {:.2} %/s = {:.0} Pa/s); ρ = {:.2}",
                test.decay_pa_s,
                100.0 * test.decay_pa_s / test.charge_abs_pa,
                kpa(test.charge_abs_pa),
                f.n,
                f.span_s * 1e3,
                test.threshold_pa_s,
                test.alpha,
                f.n_eff - 2.0,
                test.statistical_pa_s / f.slope_se.max(f64::MIN_POSITIVE),
                f.slope_se,
                100.0 * settings.min_leak_rate_per_s,
                test.floor_pa_s,
                f.rho,
            );
            let mut flag = self.pre_release_flag(
                FlagKind::LeakArmed,
                Severity::Abort,
                ts,
                detail.clone(),
                "air side: the charged cylinder loses pressure while armed (a leak at a seal, valve or fitting); the permit is withheld".into(),
            );
            if self.settings.noise.is_some() {
                flag.statistic = Some(test.decay_pa_s);
                flag.threshold = Some(test.threshold_pa_s);
            }
            self.raise(flag, records);
            self.prerelease.holds_permit = true;
            self.prerelease.withhold = Some(format!("leak while armed: {detail}"));
        } else if let Some(ph) = self.prerelease.idle.as_mut().filter(|ph| !ph.flagged) {
            let b = self.bus.binding(Role::Pressure);
            let gauge = b.is_some_and(|b| !b.absolute) || self.prerelease.ambient_measured;
            if !gauge {
                return;
            }
            ph.series.push(ts, p);
            let Some(alpha) = ph.looks.due(ph.series.len(), settings.false_alarm) else {
                return;
            };
            let Some(test) = bias_test(&ph.series, alpha, &settings) else {
                return;
            };
            ph.last = Some((test.fit.n, test.fit.mean, test.threshold_pa));
            let ratio = test.fit.mean.abs() / test.threshold_pa;
            self.prerelease.bias_peak = Some(self.prerelease.bias_peak.map_or(ratio, |r| r.max(ratio)));
            if !test.flagged() {
                return;
            }
            ph.flagged = true;
            let f = test.fit;
            self.prerelease.bias_pa = Some(f.mean);
            let detail = format!(
                "at rest (idle, vented) the gauge pressure reads {:+.0} Pa on average over {} samples: beyond the threshold ±{:.0} Pa = max(t(α/2 = {:.1e}, ν = {:.0}) {:.2} × σ_mean {:.0} Pa, floor {:.0} Pa); ρ = {:.2}",
                f.mean,
                f.n,
                test.threshold_pa,
                test.alpha / 2.0,
                f.n_eff - 1.0,
                test.statistical_pa / f.mean_se.max(f64::MIN_POSITIVE),
                f.mean_se,
                settings.min_bias_pa,
                f.rho,
            );
            let mut flag = self.pre_release_flag(
                FlagKind::PressureBiasAtRest,
                Severity::Warn,
                ts,
                detail,
                "pressure sensor: it reads other than zero with the cylinder vented (an offset, a drifted zero or a wrong ambient)".into(),
            );
            if self.settings.noise.is_some() {
                flag.statistic = Some(f.mean.abs());
                flag.threshold = Some(test.threshold_pa);
            }
            self.raise(flag, records);
        }
    }

    fn pre_release_flag(&self, kind: FlagKind, severity: Severity, t_ns: u64, detail: String, cause: String) -> Flag {
        Flag {
            trial: self.next_trial,
            kind,
            severity,
            t_ns,
            // Not yet known: the release has not happened (the trial's copy says how long before).
            since_release_s: f64::NAN,
            detail,
            cause,
            deviation: None,
            statistic: None,
            threshold: None,
        }
    }

    /// Carries out a withholding of the permit decided by the frame just handled.
    pub(super) fn prerelease_withhold(&mut self, t: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        if let Some(why) = self.prerelease.withhold.take() {
            self.withdraw_permit(t, why, records, send);
        }
    }

    /// At a release: the flags raised before it move to its trial, and what the checks concluded
    /// goes on record.
    pub(super) fn prerelease_to_trial(&mut self, t: u64, records: &mut Vec<Record>) {
        let pending = std::mem::take(&mut self.prerelease.pending);
        self.prerelease.bits = 0;
        let summary = self
            .prerelease
            .armed_summary
            .take()
            .unwrap_or_else(|| "leak check: not judged, no armed phase seen".into());
        let idle = self
            .prerelease
            .idle_summary
            .take()
            .unwrap_or_else(|| "bias check: not judged, no idle phase seen".into());
        records.push(Record::Event {
            t_ns: t,
            kind: EventKind::PreReleaseChecks,
            detail: format!("{summary}; {idle}; {} pre-release flags", pending.len()),
        });
        let Some(tr) = self.trial.as_mut() else { return };
        for mut f in pending {
            f.trial = tr.id;
            f.since_release_s = -(tr.release_ns.saturating_sub(f.t_ns) as f64 * 1e-9);
            let v = tr.raise_pre_release(f);
            self.verdict = self.verdict.max(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic Gaussian source for the statistics' tests.
    struct Noise(u64);
    impl Noise {
        fn gauss(&mut self) -> f64 {
            let mut next = || {
                self.0 ^= self.0 << 13;
                self.0 ^= self.0 >> 7;
                self.0 ^= self.0 << 17;
                ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (u1, u2) = (next(), next());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    #[test]
    fn the_line_fit_finds_a_slope_and_its_standard_error() {
        let mut s = Series::default();
        let mut g = Noise(7);
        for i in 0..1000u64 {
            s.push(
                5_000_000_000 + i * 1_000_000,
                531_000.0 - 6_000.0 * i as f64 * 1e-3 + 500.0 * g.gauss(),
            );
        }
        let f = s.line().unwrap();
        // σ_b = σ/√Stt = 500/√(1000·1²/12) ≈ 54.8 Pa/s.
        assert!((f.slope_se - 54.8).abs() < 8.0, "{f:?}");
        assert!((f.slope + 6_000.0).abs() < 4.0 * f.slope_se, "{f:?}");
        assert!((f.mean - 528_000.0).abs() < 100.0, "{f:?}");
        assert!(f.rho < 0.15, "white noise: {f:?}");
    }

    #[test]
    fn autocorrelated_residuals_widen_the_standard_error() {
        let (mut white, mut red) = (Series::default(), Series::default());
        let (mut g, mut ar) = (Noise(3), 0.0);
        for i in 0..2000u64 {
            let e = g.gauss();
            ar = 0.8 * ar + e * (1.0f64 - 0.64).sqrt();
            white.push(i * 1_000_000, 500.0 * e);
            red.push(i * 1_000_000, 500.0 * ar);
        }
        let (w, r) = (white.line().unwrap(), red.line().unwrap());
        // AR(1) with ρ = 0.8: the slope's variance ×(1.8/0.2) = 9, its σ ×3.
        assert!((r.rho - 0.8).abs() < 0.06, "{r:?}");
        assert!(r.slope_se > 2.5 * w.slope_se, "{w:?} {r:?}");
        let m = red.mean().unwrap();
        assert!((m.rho - 0.8).abs() < 0.06 && m.n_eff < 300.0, "{m:?}");
    }

    #[test]
    fn the_looks_spend_at_most_the_false_alarm_probability() {
        let mut looks = Looks::new(32);
        let mut spent = 0.0;
        let mut at = Vec::new();
        for n in 1..=100_000u64 {
            if let Some(a) = looks.due(n, 1e-3) {
                spent += a;
                at.push(n);
            }
        }
        assert_eq!(&at[..4], &[32, 64, 128, 256]);
        assert!(spent < 1e-3 && spent > 0.99e-3, "{spent}");
    }

    /// Many armed phases of constant pressure with white noise: the false flags within what the
    /// false-alarm probability allows; a 1 %/s leak over 0.3 s at 1 kHz caught nearly always.
    #[test]
    fn the_leak_test_keeps_its_false_alarm_rate_and_catches_a_one_percent_leak() {
        let settings = PreReleaseSettings {
            // The rate floor off: the statistical threshold alone is what is tested here, at a
            // false-alarm probability that 4 000 phases can measure.
            min_leak_rate_per_s: 0.0,
            false_alarm: 1e-3,
            ..Default::default()
        };
        let run = |rate: f64, phases: u32, samples: u64, seed: u64| {
            let mut g = Noise(seed);
            let mut flagged = 0;
            for _ in 0..phases {
                let (mut s, mut looks) = (Series::default(), Looks::new(settings.min_samples));
                for i in 0..samples {
                    let t = i as f64 * 1e-3;
                    let p = (531_000.0 + 101_325.0) * (-rate * t).exp() - 101_325.0 + 500.0 * g.gauss();
                    s.push(i * 1_000_000, p);
                    if let Some(alpha) = looks.due(s.len(), settings.false_alarm) {
                        if leak_test(&s, alpha, 101_325.0, &settings).is_some_and(|t| t.flagged()) {
                            flagged += 1;
                            break;
                        }
                    }
                }
            }
            flagged
        };
        // 4 000 phases at P_fa = 1e-3: 4 expected at most; more than 14 has probability < 1e-4
        // (Poisson).
        let false_flags = run(0.0, 4_000, 300, 11);
        eprintln!("false leak flags: {false_flags} of 4000 nominal armed phases");
        assert!(false_flags <= 14, "{false_flags}");
        let caught = run(0.01, 400, 300, 12);
        eprintln!("1 %/s leaks caught within 300 ms: {caught} of 400");
        assert!(caught >= 380, "{caught}");
    }

    #[test]
    fn the_bias_test_keeps_its_false_alarm_rate_and_catches_two_kilopascals() {
        let settings = PreReleaseSettings::default();
        let run = |bias: f64, phases: u32, samples: u64, seed: u64| {
            let mut g = Noise(seed);
            let mut flagged = 0;
            for _ in 0..phases {
                let (mut s, mut looks) = (Series::default(), Looks::new(settings.min_samples));
                for i in 0..samples {
                    s.push(i * 1_000_000, bias + 500.0 * g.gauss());
                    if let Some(alpha) = looks.due(s.len(), settings.false_alarm) {
                        if bias_test(&s, alpha, &settings).is_some_and(|t| t.flagged()) {
                            flagged += 1;
                            break;
                        }
                    }
                }
            }
            flagged
        };
        assert_eq!(run(0.0, 2_000, 300, 5), 0, "the 1 kPa floor is 2σ of one sample");
        // Without the floor, the statistical threshold alone (at a measurable 1e-3).
        let bare = PreReleaseSettings {
            min_bias_pa: 0.0,
            false_alarm: 1e-3,
            ..settings
        };
        let mut g = Noise(9);
        let mut false_flags = 0;
        for _ in 0..4_000 {
            let (mut s, mut looks) = (Series::default(), Looks::new(bare.min_samples));
            for i in 0..300u64 {
                s.push(i * 1_000_000, 500.0 * g.gauss());
                if let Some(alpha) = looks.due(s.len(), bare.false_alarm) {
                    if bias_test(&s, alpha, &bare).is_some_and(|t| t.flagged()) {
                        false_flags += 1;
                        break;
                    }
                }
            }
        }
        eprintln!("false bias flags without the floor: {false_flags} of 4000");
        assert!(false_flags <= 14, "{false_flags}");
        assert_eq!(run(2_000.0, 200, 32, 6), 200, "2 kPa caught at the first look");
        assert_eq!(run(-2_000.0, 200, 32, 7), 200, "and a negative one");
    }
}
