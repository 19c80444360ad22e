//! The detectors beyond the tubes, shaped to the faults they look for: a two-sided sequential
//! test (CUSUM) on each channel's normalised residual during the launch, and end-of-firing
//! tests of the launch figures against the twin's prediction and its scatter. Their
//! thresholds come from the unit's noise model for a stated false-alarm rate per firing.

use super::noise::{ChannelNoise, FigureNoise, NoiseModel};

/// False flags per nominal firing a config gets unless it says otherwise: 1e-4, so that an
/// acceptance line's thousand nominal firings raise none with probability ≥ e^−0.1 ≈ 90 % (with
/// the pre-release checks' 2 × 1e-5, [`super::prerelease::PRE_RELEASE_FALSE_ALARM`], 89 %). At
/// 1e-3 one false flag per thousand is expected, and a flag is evidence against a good unit.
/// The cost is thresholds about 10 % higher (the normal quantile of α/2 over 40 rather than 4.1).
pub const DEFAULT_FALSE_ALARM_PER_FIRING: f64 = 1e-4;

/// One channel's CUSUM limits, in σ of the channel's normalised residual over an effective
/// sample: reference value k (the test is best at shifts near 2k; `derive` picks it for the
/// smallest shift that channel's firing can show) and decision threshold h.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CusumLimits {
    pub k: f64,
    pub h: f64,
}

/// The detectors' settings (written by `identify --write` into `[detect]`, or by hand).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DetectorSettings {
    /// The false-alarm probability per nominal firing the thresholds were derived for.
    pub false_alarm_per_firing: f64,
    /// Each channel's CUSUM limits (a channel's steps per firing are its own `n_eff`, so its
    /// threshold is its own).
    pub cusum_velocity: CusumLimits,
    pub cusum_acceleration: CusumLimits,
    pub cusum_pressure: CusumLimits,
    pub cusum_mechanical: CusumLimits,
    pub cusum_uav_accel: CusumLimits,
    /// End-of-firing tests: |measured − twin − bias| / σ above this flags the figure.
    pub end_z: f64,
    /// Signature tests: a fault's fitted amplitude over its standard error above this (in the
    /// fault's direction; either way for a pressure bias) flags the fault.
    pub signature_z: f64,
}

impl DetectorSettings {
    /// The CUSUMs' limits, one `channel k/h` per channel, for a summary line.
    pub fn cusum_summary(&self) -> String {
        super::monitor::Quantity::ALL
            .iter()
            .map(|&q| {
                let l = self.cusum(q);
                format!("{} {:.2}/{:.3}", q.name(), l.k, l.h)
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Channel `q`'s CUSUM limits.
    pub fn cusum(&self, q: super::monitor::Quantity) -> CusumLimits {
        use super::monitor::Quantity as Q;
        match q {
            Q::Velocity => self.cusum_velocity,
            Q::Acceleration => self.cusum_acceleration,
            Q::Pressure => self.cusum_pressure,
            Q::Mechanical => self.cusum_mechanical,
            Q::UavAccel => self.cusum_uav_accel,
        }
    }
}

/// Which detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Detector {
    /// The hand-set tolerance tubes (gross faults, the abort).
    Tube,
    /// The sequential test on normalised residuals.
    Cusum,
    /// The launch velocity against the twin's.
    EndLaunchVelocity,
    /// The peak acceleration against the twin's.
    EndPeakAcceleration,
    /// The charged pressure's decay while armed.
    LeakArmed,
    /// The pressure sensor's reading at rest before charging.
    PressureBias,
    /// A fault's signature fitted to the whole launch's residuals (a matched filter).
    Signature,
}

/// When in a firing a detector looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    BeforeRelease,
    Launch,
    End,
}

/// A detector's largest statistic in one trial, against its threshold (for `power`'s ROC and
/// for the record: the statistic may be below the threshold).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DetectorReading {
    pub detector: Detector,
    /// The residual channel it watched, for per-channel detectors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channel: Option<super::monitor::Quantity>,
    /// The fault it looks for, for the signature tests.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cause: Option<Cause>,
    pub phase: Phase,
    pub statistic: f64,
    pub threshold: f64,
}

/// The detectors that share the false-alarm probability per firing (Bonferroni): one CUSUM per
/// compared channel (five), the two end-of-firing tests, and the signature tests (one share,
/// split again over the faults they test, [`SIGNATURE_TESTS`]). The tubes and the pre-release
/// checks keep their own budgets (hand-set; [`super::prerelease::PRE_RELEASE_FALSE_ALARM`]).
pub const DETECTORS_SHARING_THE_FALSE_ALARM: u32 = 8;

/// The faults with a smooth signature, each tested at the end of the launch.
pub const SIGNATURE_TESTS: u32 = 5;

/// Siegmund's correction of the CUSUM's threshold for the overshoot of a discrete random walk
/// (ρ₊ − ρ₋ ≈ 2 × 0.583 for Gaussian steps).
const SIEGMUND_OVERSHOOT: f64 = 1.166;

/// Siegmund's approximation of a one-sided CUSUM's average run length in control: steps of mean
/// 0 and variance 1, reference `k`, threshold `h` (Siegmund 1985; Basseville & Nikiforov §5.2):
/// `ARL₀ = (e^{2kb} − 2kb − 1)/(2k²)`, `b = h + 1.166`.
pub fn siegmund_arl0(k: f64, h: f64) -> f64 {
    let b = h + SIEGMUND_OVERSHOOT;
    let u = 2.0 * k * b;
    if k.abs() < 1e-9 {
        // The limit for k → 0: b².
        return b * b;
    }
    (u.exp() - u - 1.0) / (2.0 * k * k)
}

/// The threshold `h` for which a two-sided CUSUM over `n` independent steps raises a false alarm
/// with probability `alpha` (per firing): `P ≈ 2n/ARL₀(k, h)`. The alarm time of a CUSUM in
/// control is close to geometric with mean ARL₀, so n steps alarm with probability ≈ n/ARL₀ per
/// side; a CUSUM starting at zero alarms later than that, so the bound is conservative.
pub fn cusum_threshold(k: f64, n: f64, alpha: f64) -> f64 {
    let target = 2.0 * n.max(1.0) / alpha.clamp(1e-15, 1.0);
    let (mut lo, mut hi) = (0.0, 1.0);
    while siegmund_arl0(k, hi) < target && hi < 1e6 {
        hi *= 2.0;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if siegmund_arl0(k, mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// The CUSUM's false-alarm share per channel and the end tests' per figure, for
/// `false_alarm_per_firing` ([`DETECTORS_SHARING_THE_FALSE_ALARM`] equal shares).
pub fn false_alarm_share(false_alarm_per_firing: f64) -> f64 {
    false_alarm_per_firing / f64::from(DETECTORS_SHARING_THE_FALSE_ALARM)
}

impl DetectorSettings {
    /// The thresholds for `false_alarm_per_firing` on a unit with this noise model (derived in
    /// docs/detection.md):
    ///
    /// - **Split.** Eight detectors share the probability equally (Bonferroni): α = P/8 each.
    /// - **CUSUM.** It runs on block means of the normalised residual, a block being the
    ///   `(1+ρ)/(1−ρ)` samples an AR(1) residual needs for one independent sample, so a firing
    ///   gives `N = n_eff` steps of variance ≤ 1, each channel its own (`cusum_limits`). `h(k)` from Siegmund's ARL₀ so that `2N/ARL₀ = α`; `k` minimises the
    ///   smallest shift held over the whole firing that crosses `h`, `δ = k + h(k)/N`: with few
    ///   steps a firing cannot be caught late, and this is the shift the test is best at.
    /// - **End tests.** Two-sided on `(measured − twin − bias)/σ`, σ estimated from `n` firings:
    ///   a prediction interval, `t(α/2, n−1)·√(1+1/n)`.
    /// - **Signature tests.** Each fault's amplitude fitted to the launch's residuals, over its
    ///   standard error (`isolation::signature_z`, standard normal without the fault): the normal
    ///   quantile of `α/5/2`.
    pub fn derive(noise: &NoiseModel, false_alarm_per_firing: f64) -> Self {
        let alpha = false_alarm_share(false_alarm_per_firing);
        let limits = |q| cusum_limits(noise.channel(q).n_eff, alpha);
        let firings = noise
            .launch_velocity
            .firings
            .min(noise.peak_acceleration.firings)
            .max(2);
        let nf = f64::from(firings);
        let end_z = super::stats::t_upper_quantile(alpha / 2.0, nf - 1.0) * (1.0 + 1.0 / nf).sqrt();
        // Each fault's share of the signature tests' α, two-sided (a bias has either sign; the
        // one-sided tests of the others are then conservative by half).
        let signature_z = super::stats::normal_upper_quantile(alpha / f64::from(SIGNATURE_TESTS) / 2.0);
        use super::monitor::Quantity as Q;
        DetectorSettings {
            false_alarm_per_firing,
            cusum_velocity: limits(Q::Velocity),
            cusum_acceleration: limits(Q::Acceleration),
            cusum_pressure: limits(Q::Pressure),
            cusum_mechanical: limits(Q::Mechanical),
            cusum_uav_accel: limits(Q::UavAccel),
            end_z,
            signature_z,
        }
    }
}

/// A channel's CUSUM limits for false-alarm share `alpha` over a firing of `n_eff` steps:
/// `h(k)` from Siegmund's ARL₀ so that `2N/ARL₀ = α`, `k` the one that minimises the smallest
/// shift held over the whole firing that crosses, `δ = k + h(k)/N`.
pub fn cusum_limits(n_eff: f64, alpha: f64) -> CusumLimits {
    let n = if n_eff.is_finite() { n_eff.max(1.0) } else { 1.0 };
    let (mut best, mut best_delta) = (
        CusumLimits {
            k: 0.5,
            h: cusum_threshold(0.5, n, alpha),
        },
        f64::INFINITY,
    );
    for i in 1..=60 {
        let k = 0.05 * f64::from(i);
        let h = cusum_threshold(k, n, alpha);
        let delta = k + h / n;
        if delta < best_delta {
            (best, best_delta) = (CusumLimits { k, h }, delta);
        }
    }
    best
}

/// A two-sided CUSUM on one channel's normalised residual `z = (r − bias)/σ`, stepped on block
/// means of `B = (1+ρ)/(1−ρ)` samples (scaled by `√(B/f)`, `f` the same inflation, so that a
/// step has variance ≤ 1 whatever rounding `B` had): an AR(1) residual's block means are close to
/// independent, which the threshold's derivation assumes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cusum {
    k: f64,
    h: f64,
    bias: f64,
    sigma: f64,
    block: u32,
    scale: f64,
    sum: f64,
    count: u32,
    /// S⁺ and S⁻.
    pub up: f64,
    pub down: f64,
    /// The largest of S⁺, S⁻ so far.
    pub peak: f64,
    /// Whether it has crossed h (it keeps running, for the peak).
    pub alarmed: bool,
    /// Block steps taken.
    pub steps: u32,
}

/// The most samples a block takes (ρ ≥ 0.999 is a residual that does not decorrelate within a
/// firing: one block is then its mean).
const MAX_BLOCK: f64 = 2_000.0;

impl Cusum {
    pub fn new(k: f64, h: f64, noise: ChannelNoise) -> Self {
        let rho = if noise.rho1.is_finite() {
            noise.rho1.clamp(0.0, 0.999)
        } else {
            0.999
        };
        let f = ((1.0 + rho) / (1.0 - rho)).min(MAX_BLOCK);
        let block = f.ceil().max(1.0);
        Cusum {
            k,
            h,
            bias: noise.bias,
            sigma: noise.sigma,
            block: block as u32,
            scale: (block / f).sqrt(),
            sum: 0.0,
            count: 0,
            up: 0.0,
            down: 0.0,
            peak: 0.0,
            alarmed: false,
            steps: 0,
        }
    }

    pub fn threshold(&self) -> f64 {
        self.h
    }

    /// The samples in a block.
    pub fn block(&self) -> u32 {
        self.block
    }

    /// One residual sample; true when this sample made it cross `h` for the first time.
    pub fn push(&mut self, r: f64) -> bool {
        // A channel the noise model has no scatter for (not compared on the unit's firings) is
        // not judged by it.
        if !(r.is_finite() && self.sigma > 0.0 && self.sigma.is_finite() && self.bias.is_finite()) {
            return false;
        }
        self.sum += (r - self.bias) / self.sigma;
        self.count += 1;
        if self.count < self.block {
            return false;
        }
        let y = self.sum / f64::from(self.count) * self.scale;
        self.sum = 0.0;
        self.count = 0;
        self.step(y)
    }

    /// One step of unit variance in control.
    pub fn step(&mut self, y: f64) -> bool {
        self.steps += 1;
        self.up = (self.up + y - self.k).max(0.0);
        self.down = (self.down - y - self.k).max(0.0);
        self.peak = self.peak.max(self.up).max(self.down);
        if !self.alarmed && self.up.max(self.down) > self.h {
            self.alarmed = true;
            return true;
        }
        false
    }

    /// The side that crossed or leads: +1 for a residual above the twin, −1 below.
    pub fn direction(&self) -> f64 {
        if self.up >= self.down {
            1.0
        } else {
            -1.0
        }
    }
}

/// An end-of-firing test: `z = (measured − twin − bias)/σ`; None without a usable σ (the
/// figure is then not tested).
pub fn end_z(measured: f64, twin: f64, noise: FigureNoise) -> Option<f64> {
    let z = (measured - twin - noise.bias) / noise.sigma;
    (noise.sigma > 0.0 && z.is_finite()).then_some(z)
}

/// A fault the bench can name, ranked by how well its signature fits what was seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    Leak,
    Efficiency,
    Friction,
    CableSlip,
    PressureBias,
    EncoderFault,
}

impl Cause {
    /// Its name in recordings and reports (as serialised).
    pub fn name(self) -> &'static str {
        match self {
            Cause::Leak => "leak",
            Cause::Efficiency => "efficiency",
            Cause::Friction => "friction",
            Cause::CableSlip => "cable_slip",
            Cause::PressureBias => "pressure_bias",
            Cause::EncoderFault => "encoder_fault",
        }
    }
}

/// One candidate cause and its score (higher fits better; the ranking's order is the answer).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RankedCause {
    pub cause: Cause,
    pub score: f64,
}

/// The detectors of one trial: a CUSUM per compared channel, and the residual sequences the
/// isolation fits signatures to.
#[derive(Debug, Clone)]
pub struct TrialDetectors {
    pub settings: DetectorSettings,
    pub noise: NoiseModel,
    /// In [`super::monitor::Quantity`] order.
    pub cusum: [Cusum; 5],
    pub motion: Vec<super::isolation::MotionSample>,
    pub pressure: Vec<super::isolation::PressureSample>,
    /// Computed at the first need (a flag), then kept: `Some(None)` where they cannot be.
    pub signatures: Option<Option<super::isolation::Signatures>>,
}

/// Samples kept for the isolation (a launch at 1 kHz takes a few hundred; beyond this, the
/// latest are not kept).
const MAX_SEQUENCE: usize = 4_096;

impl TrialDetectors {
    pub fn new(settings: DetectorSettings, noise: NoiseModel) -> Self {
        let c = |q| {
            let l = settings.cusum(q);
            Cusum::new(l.k, l.h, noise.channel(q))
        };
        use super::monitor::Quantity as Q;
        TrialDetectors {
            settings,
            noise,
            cusum: [
                c(Q::Velocity),
                c(Q::Acceleration),
                c(Q::Pressure),
                c(Q::Mechanical),
                c(Q::UavAccel),
            ],
            motion: Vec::with_capacity(1_024),
            pressure: Vec::with_capacity(1_024),
            signatures: None,
        }
    }

    /// Residual `r` of `q` at travel `x_m` less the noise model's mean profile there, if it has
    /// one (what the CUSUM and the isolation see).
    pub fn corrected(&self, q: super::monitor::Quantity, x_m: f64, r: f64) -> f64 {
        self.noise.profile.map_or(r, |p| r - p.at(q, x_m))
    }

    /// One compared motion sample (raw residuals; corrected here).
    pub fn push_motion(&mut self, s: super::isolation::MotionSample) {
        use super::monitor::Quantity as Q;
        if self.motion.len() < MAX_SEQUENCE {
            let x = s.x_m;
            self.motion.push(super::isolation::MotionSample {
                x_m: x,
                velocity: self.corrected(Q::Velocity, x, s.velocity),
                acceleration: self.corrected(Q::Acceleration, x, s.acceleration),
                mechanical: self.corrected(Q::Mechanical, x, s.mechanical),
            });
        }
    }

    /// One compared pressure sample (raw residual; corrected here).
    pub fn push_pressure(&mut self, s: super::isolation::PressureSample) {
        if self.pressure.len() < MAX_SEQUENCE {
            let pressure = self.corrected(super::monitor::Quantity::Pressure, s.x_m, s.pressure);
            self.pressure
                .push(super::isolation::PressureSample { x_m: s.x_m, pressure });
        }
    }

    /// The CUSUMs' readings so far (their largest statistic against the threshold).
    pub fn cusum_readings(&self) -> impl Iterator<Item = DetectorReading> + '_ {
        super::monitor::Quantity::ALL.iter().map(|&q| DetectorReading {
            detector: Detector::Cusum,
            channel: Some(q),
            cause: None,
            phase: Phase::Launch,
            statistic: self.cusum[q as usize].peak,
            threshold: self.cusum[q as usize].threshold(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic Gaussian source.
    struct Gauss(u64);
    impl Gauss {
        fn next(&mut self) -> f64 {
            let mut u = || {
                self.0 ^= self.0 << 13;
                self.0 ^= self.0 >> 7;
                self.0 ^= self.0 << 17;
                ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        }
    }

    fn white(sigma: f64) -> ChannelNoise {
        ChannelNoise {
            bias: 0.0,
            sigma,
            rho1: 0.0,
            n_eff: 100.0,
        }
    }

    #[test]
    fn siegmund_matches_the_tabulated_run_lengths() {
        // Two-sided tables (Montgomery, Table 9.3, k = 0.5): h = 4 → ARL₀ 168, h = 5 → 465;
        // one-sided is twice that. Siegmund's approximation is within a few per cent there.
        for (h, two_sided) in [(4.0, 168.0), (5.0, 465.0)] {
            let arl = siegmund_arl0(0.5, h) / 2.0;
            assert!((arl / two_sided - 1.0).abs() < 0.05, "h {h}: {arl} vs {two_sided}");
        }
        let h = cusum_threshold(0.5, 10.0, 1e-3);
        assert!((2.0 * 10.0 / siegmund_arl0(0.5, h) - 1e-3).abs() < 1e-9);
    }

    /// A shift of 1σ from step 0 crosses after Siegmund's run length out of control,
    /// `(e^{−2Δb} + 2Δb − 1)/(2Δ²)`, `Δ = δ − k`, `b = h + 1.166` (10.3 steps for k = 0.5,
    /// h = 5; the tables say 10.4).
    #[test]
    fn a_known_shift_is_detected_after_the_expected_delay() {
        let (k, h) = (0.5, 5.0);
        let mut g = Gauss(7);
        let mut delays = Vec::new();
        for _ in 0..2_000 {
            let mut c = Cusum::new(k, h, white(1.0));
            let mut n = 0;
            while !c.push(1.0 + g.next()) {
                n += 1;
                assert!(n < 1_000);
            }
            delays.push(f64::from(n + 1));
        }
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        let (d, b) = (1.0 - k, h + SIEGMUND_OVERSHOOT);
        let expected = ((-2.0 * d * b).exp() + 2.0 * d * b - 1.0) / (2.0 * d * d);
        assert!((expected - 10.4).abs() < 0.2, "{expected}");
        assert!((mean / expected - 1.0).abs() < 0.05, "mean delay {mean} vs {expected}");
        // A shift below: the lower side.
        let mut c = Cusum::new(k, h, white(2.0));
        let mut n = 0;
        while !c.push(-2.0 + 2.0 * g.next()) {
            n += 1;
        }
        assert!(c.direction() < 0.0 && n < 40);
    }

    /// Zero-mean AR(1) noise (ρ = 0.9, as an estimator's residual is) rarely crosses a threshold
    /// derived for 1e-3 per firing of 400 samples: the blocks of (1+ρ)/(1−ρ) make the steps close to
    /// independent. Without the blocks, it would cross in most firings.
    #[test]
    fn autocorrelated_noise_rarely_crosses() {
        let (rho, n, p) = (0.9, 400, 1e-3);
        let noise = ChannelNoise {
            bias: 0.0,
            sigma: 1.0,
            rho1: rho,
            n_eff: n as f64 * (1.0 - rho) / (1.0 + rho),
        };
        let k = 0.5;
        let h = cusum_threshold(k, noise.n_eff, p);
        let mut g = Gauss(11);
        let innovation = (1.0f64 - rho * rho).sqrt();
        let (mut crossed, mut crossed_white, firings) = (0, 0, 5_000);
        for _ in 0..firings {
            let mut c = Cusum::new(k, h, noise);
            let mut w = Cusum::new(k, h, white(1.0));
            let mut e = g.next();
            let (mut a, mut b) = (false, false);
            for _ in 0..n {
                e = rho * e + innovation * g.next();
                a |= c.push(e);
                b |= w.push(e);
            }
            crossed += u32::from(a);
            crossed_white += u32::from(b);
        }
        // 5 expected at 1e-3; the bound is conservative, allow a few more.
        assert!(crossed <= 15, "{crossed} of {firings} crossed (h = {h:.2})");
        assert!(
            crossed_white > firings / 10,
            "without blocks {crossed_white} of {firings}"
        );
    }

    /// A channel without a usable σ (not compared on the unit's firings) never alarms, and an
    /// end figure without one is not tested: no flag from a noise model that cannot say.
    #[test]
    fn a_channel_without_scatter_is_not_judged() {
        for sigma in [0.0, f64::NAN, -1.0] {
            let mut c = Cusum::new(0.5, 5.0, white(sigma));
            assert!((0..1_000).all(|_| !c.push(10.0)) && c.peak == 0.0);
            let fig = FigureNoise {
                bias: 0.0,
                sigma,
                firings: 3,
            };
            assert_eq!(end_z(27.0, 26.0, fig), None);
        }
    }

    #[test]
    fn derived_thresholds_grow_with_the_effective_samples_and_shrink_with_the_rate() {
        let ch = |n_eff| ChannelNoise {
            bias: 0.0,
            sigma: 1.0,
            rho1: 0.5,
            n_eff,
        };
        let fig = FigureNoise {
            bias: 0.0,
            sigma: 0.01,
            firings: 20,
        };
        let model = |n| NoiseModel {
            velocity: ch(n),
            acceleration: ch(n),
            pressure: ch(n),
            mechanical: ch(n),
            uav_accel: ch(n),
            launch_velocity: fig,
            peak_acceleration: fig,
            profile: None,
        };
        let a = DetectorSettings::derive(&model(10.0), 1e-3);
        let b = DetectorSettings::derive(&model(100.0), 1e-3);
        let c = DetectorSettings::derive(&model(10.0), 1e-5);
        use crate::bench::monitor::Quantity;
        let h = |d: &DetectorSettings| d.cusum(Quantity::Velocity).h;
        assert!(h(&b) > h(&a) && h(&c) > h(&a), "{a:?} {b:?} {c:?}");
        assert!(c.end_z > a.end_z);
        // The end test's threshold: t(1e-3/16, 19)·√(1 + 1/20), above the normal's 3.8.
        assert!(a.end_z > 4.0 && a.end_z < 6.0, "{a:?}");
        // The share: each of the 8 detectors α = P/8, two-sided CUSUM 2N/ARL₀ = α.
        let l = a.cusum(Quantity::Velocity);
        let arl = siegmund_arl0(l.k, l.h);
        assert!((2.0 * 10.0 / arl - 1e-3 / 8.0).abs() < 1e-9);
        // The signature tests: the normal quantile of α/5/2 = 1.25e-5 (4.21).
        assert!((a.signature_z - 4.214).abs() < 0.01, "{a:?}");
        // Each channel its own: one with fewer effective samples gets a lower threshold.
        let mut mixed = model(100.0);
        mixed.velocity = ch(10.0);
        let m = DetectorSettings::derive(&mixed, 1e-3);
        assert_eq!(m.cusum(Quantity::Velocity), a.cusum(Quantity::Velocity));
        assert_eq!(m.cusum(Quantity::Pressure), b.cusum(Quantity::Pressure));
    }
}
