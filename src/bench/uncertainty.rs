//! What an ambiguous sample time costs: a **value uncertainty**, the time ambiguity times the
//! signal's local rate of change, carried to the figures the trial is judged on. A sample the
//! clock could not date (bench/clock.rs: [`SampleClock::ambiguity_ns`]) whose signal did not
//! change over the ambiguity (the charged pressure before release, a slider at rest) costs
//! nothing; one in the middle of the launch costs what the signal moved.
//!
//! **The sample's value.** Its true time lies within the ambiguity `A` of the date given (on
//! one side); as a standard uncertainty of the date, `u_t = A/√3` (the RMS distance over such a
//! stretch). The value's is `u_t × |dy/dt|`: the estimated velocity for an encoder position, the
//! slope of the last pressure samples (a least-squares line over [`RATE_WINDOW_NS`], or the
//! last [`RATE_SAMPLES`] after a silence, so the sensor's noise does not pass for a rate), the estimated acceleration as a bound on the IMU's.
//!
//! **To the figures.** An encoder position off by `δ` moves the filter's velocity and
//! acceleration by `δ × gain` (the correction's own Kalman gain); a pressure off by `δ` moves
//! the inflation pressure (before the release) or the pressure residual by `δ`. A trial's timing
//! contribution to each figure is the largest of its samples' (one misdated stretch drives a
//! peak figure; they do not add up as independent errors would). Each figure's standard
//! uncertainty combines it with the sensor's own: the filter's variance for the velocity and
//! acceleration, the pressure noise (seen before the release) over the samples averaged.
//!
//! **Not judged.** Only where a timing contribution exceeds [`JUDGEABLE_FRACTION`] of the
//! threshold its figure is judged against (the monitor's tube width at the twin's figure), and
//! the reason says the numbers.
//!
//! [`SampleClock::ambiguity_ns`]: super::clock::SampleClock::ambiguity_ns

use super::clock::Unresolved;
use super::monitor::Quantity;
use super::Bench;
use crate::protocol::map::Role;

/// A figure is not judged when the uncertainty its sample times leave it exceeds this fraction
/// of the threshold it is judged against: a deviation of the threshold's size is still seen
/// through it (the tube is 4 standard uncertainties wide).
pub const JUDGEABLE_FRACTION: f64 = 0.25;

/// The pressure's rate of change is the slope of its samples over this long (least squares).
pub const RATE_WINDOW_NS: u64 = 50_000_000;
/// ...or of at least this many of its last samples.
pub const RATE_SAMPLES: usize = 10;

/// The largest standard uncertainties ambiguous sample times left on each estimate, over a
/// trial (or the stretch before its release).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct TimingUncertainty {
    /// When the last contribution came (0: none).
    pub(super) last_ns: u64,
    pub(super) velocity_mps: f64,
    pub(super) acceleration_mps2: f64,
    /// Of the upper encoder's sample times themselves (the launch time's).
    pub(super) time_s: f64,
    pub(super) pressure_pa: f64,
    pub(super) uav_accel_mps2: f64,
}

impl TimingUncertainty {
    pub(super) fn any(&self) -> bool {
        self.last_ns > 0
    }

    /// The larger of each.
    pub(super) fn merge(&mut self, o: &TimingUncertainty) {
        self.last_ns = self.last_ns.max(o.last_ns);
        self.velocity_mps = self.velocity_mps.max(o.velocity_mps);
        self.acceleration_mps2 = self.acceleration_mps2.max(o.acceleration_mps2);
        self.time_s = self.time_s.max(o.time_s);
        self.pressure_pa = self.pressure_pa.max(o.pressure_pa);
        self.uav_accel_mps2 = self.uav_accel_mps2.max(o.uav_accel_mps2);
    }
}

/// The least-squares slope of `(t_ns, y)` samples (per second); 0 with fewer than two.
pub(super) fn slope(samples: impl Iterator<Item = (u64, f64)> + Clone) -> f64 {
    let n = samples.clone().count();
    if n < 2 {
        return 0.0;
    }
    let t0 = samples.clone().next().map_or(0, |s| s.0);
    let ts = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    let (mt, my) = samples.clone().fold((0.0, 0.0), |(a, b), (t, y)| (a + ts(t), b + y));
    let (mt, my) = (mt / n as f64, my / n as f64);
    let (sxy, sxx) = samples.fold((0.0, 0.0), |(a, b), (t, y)| {
        let dt = ts(t) - mt;
        (a + dt * (y - my), b + dt * dt)
    });
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// The standard uncertainty of a date known within `ambiguity_ns` on one side of it (s).
pub(super) fn date_u_s(ambiguity_ns: u64) -> f64 {
    ambiguity_ns as f64 * 1e-9 / 3f64.sqrt()
}

impl Bench {
    /// A frame of `role` whose sample time is ambiguous by `ambiguity_ns`: its value
    /// uncertainty, added to the trial's (or the stretch before a release); `Some(why)` when a
    /// figure it bears on can no longer be judged (the numbers said).
    pub(super) fn timing_uncertainty(
        &mut self,
        t: u64,
        role: Role,
        why: Unresolved,
        ambiguity_ns: u64,
    ) -> Option<String> {
        let u_t = date_u_s(ambiguity_ns);
        let mut c = TimingUncertainty {
            last_ns: t.max(1),
            ..Default::default()
        };
        let (rate, unit, value_u) = match role {
            Role::UpperPosition => {
                // A delay found not confirmed is the sample before this one's: at its rate.
                let v = match why {
                    Unresolved::Delay => self.upper.v_before_mps.abs(),
                    _ => self.upper.estimate().v_mps.abs(),
                };
                let u_x = v * u_t;
                // At rest before a release the filter starts afresh at the release: only the
                // rest position keeps the sample (by `u_x`, a fraction of a millimetre).
                if self.trial.is_some() || !self.upper.at_rest() {
                    let g = self.upper.gain;
                    c.velocity_mps = u_x * g[1].abs();
                    c.acceleration_mps2 = u_x * g[2].abs();
                    c.time_s = u_t;
                }
                (v, "m/s", format!("{:.2} mm", u_x * 1e3))
            }
            Role::Pressure => {
                // Over the last 50 ms; after a silence (fewer samples than that holds), over
                // the last [`RATE_SAMPLES`] before it.
                let from = t.saturating_sub(RATE_WINDOW_NS);
                let recent = self.pressure.iter().filter(|&&(tp, _)| tp >= from).count();
                let skip = self.pressure.len().saturating_sub(RATE_SAMPLES.max(recent));
                let rate = slope(self.pressure.iter().copied().skip(skip)).abs();
                c.pressure_pa = rate * u_t;
                (rate, "Pa/s", format!("{:.0} Pa", c.pressure_pa))
            }
            Role::UavAcceleration => {
                // No IMU history is kept: while the slider moves, the acceleration's own size
                // bounds how far it can change; at rest, nothing changes.
                let a = if self.upper.at_rest() {
                    0.0
                } else {
                    self.upper.estimate().a_mps2.abs()
                };
                c.uav_accel_mps2 = a;
                (a / u_t.max(1e-9), "m/s³", format!("{a:.1} m/s²"))
            }
            _ => return None,
        };
        let limits = self.judged_limits();
        let over = [
            (Quantity::Velocity, c.velocity_mps, limits.velocity_mps, "m/s"),
            (
                Quantity::Acceleration,
                c.acceleration_mps2,
                limits.acceleration_mps2,
                "m/s²",
            ),
            (Quantity::Pressure, c.pressure_pa, limits.pressure_pa, "Pa"),
            (Quantity::UavAccel, c.uav_accel_mps2, limits.uav_accel_mps2, "m/s²"),
        ]
        .into_iter()
        .find(|&(_, u, limit, _)| u > JUDGEABLE_FRACTION * limit);
        match self.trial.as_mut() {
            Some(tr) => tr.timing.merge(&c),
            None => self.pending_timing.merge(&c),
        }
        over.map(|(q, u, limit, u_unit)| {
            format!(
                "a sample time ambiguous by {:.1} ms at a rate of {rate:.3} {unit} ({value_u}) leaves the {} an uncertainty of {u:.3} {u_unit}, more than {JUDGEABLE_FRACTION} of the {limit:.3} {u_unit} it is judged against",
                ambiguity_ns as f64 * 1e-6,
                match q {
                    Quantity::Velocity => "velocity",
                    Quantity::Acceleration => "acceleration",
                    Quantity::Pressure => "pressure",
                    _ => "UAV acceleration",
                },
            )
        })
    }

    /// The thresholds the trial's figures are judged against: the monitor's tube widths at the
    /// twin's figures (before a trial: at the configured launcher's, from the latest pressure).
    pub(super) fn judged_limits(&self) -> JudgedLimits {
        let m = &self.settings.monitor;
        let (v, a) = self
            .trial
            .as_ref()
            .and_then(|tr| tr.prediction.as_ref())
            .map_or((0.0, 0.0), |p| {
                (p.metrics.launch_velocity_mps, p.metrics.max_acceleration_mps2)
            });
        let p = self.pressure.back().map_or(0.0, |x| x.1);
        JudgedLimits {
            velocity_mps: m.tube(Quantity::Velocity).width(v),
            acceleration_mps2: m.tube(Quantity::Acceleration).width(a),
            pressure_pa: m.tube(Quantity::Pressure).width(p),
            uav_accel_mps2: m.tube(Quantity::UavAccel).width(a),
        }
    }

    /// A pre-release contribution recent enough to bear on a trial released at `t` (the rest
    /// position and the inflation pressure come from that stretch).
    pub(super) fn take_pending_timing(&mut self, t: u64) -> Option<TimingUncertainty> {
        let p = std::mem::take(&mut self.pending_timing);
        (p.any() && p.last_ns + super::flags::PENDING_INVALID_NS >= t).then_some(p)
    }
}

/// See [`Bench::judged_limits`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct JudgedLimits {
    pub(super) velocity_mps: f64,
    pub(super) acceleration_mps2: f64,
    pub(super) pressure_pa: f64,
    pub(super) uav_accel_mps2: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_signal_has_no_rate_and_a_ramp_its_own() {
        let flat = (0..20u64).map(|k| (k * 5_000_000, 500_000.0 + if k % 2 == 0 { 1500.0 } else { -1500.0 }));
        // ±1.5 kPa of noise over 0.1 s: a slope of order σ·√(12/n)/T (12 kPa/s), not the
        // 600 kPa/s two neighbouring samples would say.
        let s = slope(flat);
        assert!(s.abs() < 20_000.0, "noise is not a rate: {s}");
        let ramp = (0..20u64).map(|k| (k * 5_000_000, 1e5 * k as f64 * 5e-3));
        assert!((slope(ramp) - 1e5).abs() < 1e-6);
        assert_eq!(slope(std::iter::once((0, 1.0))), 0.0);
        assert!((date_u_s(3_000_000) - 3e-3 / 3f64.sqrt()).abs() < 1e-12);
    }
}
