//! Encoder counts → position, velocity and acceleration of one slider.
//!
//! A Kalman filter with a constant-acceleration model (state `[x, v, a]`, white jerk of
//! spectral density `q`) and the encoder position as the measurement (variance `σ²`: sensor
//! noise plus the 0.01 mm quantisation, `Δ²/12`). It runs at the frames' own timestamps, so a
//! lost frame only widens the step.
//!
//! Lag and noise (measured by the test below on the reference plant launch, 0.02 mm encoder
//! noise at 1 kHz, q = 2e4 m²/s⁵, tuned by sweeping q over 3e3..1e9): velocity RMS error
//! 0.011 m/s, acceleration RMS error 5.3 m/s² over the launch. A larger q follows the cable's
//! oscillations faster but lets the noise through (q = 1e6: 17 m/s²); a smaller one lags. The
//! velocity lags the true one by roughly a few milliseconds; the monitor's persistence time
//! (10 ms) is longer than that.
//!
//! **Sample times.** The filter runs at each frame's *sample* time, reconstructed like a sensor
//! clock: a grid of one nominal period per counter step, plus an offset that follows the *lower
//! envelope* of the kernel receive timestamps (a sample cannot arrive before it was taken, and
//! the least-delayed frames show when it was). The envelope takes an earlier arrival at once and
//! relaxes upwards by 50 ppm of a period per frame; the offset slews towards it by the same
//! (at once while the slider is at rest, faster for large errors), so consecutive sample times
//! differ from the nominal period by nanoseconds, not by the delivery jitter. This matters: a
//! sender or adapter that stalls and then delivers its backlog in a burst stamps those frames
//! within microseconds of each other, and 0.1 ms of clock error is 2.7 mm of position at 27 m/s,
//! a hundred times the encoder noise. A crystal off by up to 50 ppm is followed. After a long
//! silence with a counter gap (more than 20 periods per counter step), or more than a second
//! even with consecutive counters, the grid restarts at the arrival time.
//!
//! The frame stream is checked at the same time: rolling-counter gaps (lost frames, counter
//! wrap included), repeated counters (duplicates, dropped), timestamps going back
//! (out-of-order, dropped), and silence for three periods (stale sensor, see [`SliderEstimator::stale`]).

use nalgebra::{Matrix3, RowVector3, Vector3};

/// Jerk spectral density that fits a wedge launcher's encoders (see the module doc).
pub const DEFAULT_JERK_DENSITY: f64 = 2e4;

/// A frame later than this many periods (per counter step) restarts the sample clock at its
/// arrival (a sensor coming back after a dropout); anything sooner is taken as a delivery delay
/// (a backlog sent late), whose samples still belong to their own periods.
const RESYNC_PERIODS: u64 = 20;
/// Consecutive counters this late are still taken as a backlog; later, the grid restarts.
const RESYNC_BACKLOG_NS: u64 = 1_000_000_000;

/// The arrival envelope relaxes, and the applied offset slews, by 1/SLEW_DIVISOR of a period
/// per frame: 50 ppm, more than a sensor crystal drifts, far less than delivery jitter.
const SLEW_DIVISOR: i64 = 20_000;

/// One estimate.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Estimate {
    pub t_ns: u64,
    pub x_m: f64,
    pub v_mps: f64,
    pub a_mps2: f64,
}

/// What happened to one encoder frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameCheck {
    Ok,
    /// `lost` frames are missing before this one (counter gap).
    Gap {
        lost: u8,
    },
    Duplicate,
    OutOfOrder,
}

#[derive(Debug, Clone)]
pub struct SliderEstimator {
    x: Vector3<f64>,
    p: Matrix3<f64>,
    q: f64,
    r: f64,
    /// Sample time of the last frame (see the module doc) and its arrival time.
    last_t_ns: Option<u64>,
    last_arrival_ns: Option<u64>,
    /// The sensor's grid: the last sample's nominal time (counter steps × period).
    grid_ns: u64,
    /// Lower envelope of (arrival − grid), and the offset applied to the grid.
    envelope_ns: i64,
    offset_ns: i64,
    last_counter: Option<u8>,
    last_position: Option<f64>,
    pub repeated_positions: u32,
    period_ns: u64,
    pub lost_frames: u64,
    pub duplicates: u64,
    pub out_of_order: u64,
}

impl SliderEstimator {
    pub fn new(noise_m: f64, jerk_density: f64, period_ns: u64) -> Self {
        let quant = 1e-5_f64 * 1e-5 / 12.0;
        SliderEstimator {
            x: Vector3::zeros(),
            p: Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-2, 1e2)),
            q: jerk_density,
            r: noise_m * noise_m + quant,
            last_t_ns: None,
            last_arrival_ns: None,
            grid_ns: 0,
            envelope_ns: 0,
            offset_ns: 0,
            last_counter: None,
            last_position: None,
            repeated_positions: 0,
            period_ns,
            lost_frames: 0,
            duplicates: 0,
            out_of_order: 0,
        }
    }

    /// Restarts the filter at rest at `x_m` (a new trial).
    pub fn reset_at(&mut self, x_m: f64) {
        self.x = Vector3::new(x_m, 0.0, 0.0);
        self.p = Matrix3::from_diagonal(&Vector3::new(self.r, 1e-4, 1e2));
    }

    pub fn estimate(&self) -> Estimate {
        Estimate {
            t_ns: self.last_t_ns.unwrap_or(0),
            x_m: self.x[0],
            v_mps: self.x[1],
            a_mps2: self.x[2],
        }
    }

    /// True when no frame came for three periods by `now_ns`.
    pub fn stale(&self, now_ns: u64) -> bool {
        // By arrival: a frame delivered late but on its grid was still heard.
        self.last_arrival_ns
            .is_some_and(|t| now_ns.saturating_sub(t) > 3 * self.period_ns)
    }

    /// Kernel timestamp of the last frame taken.
    pub fn last_arrival_ns(&self) -> Option<u64> {
        self.last_arrival_ns
    }

    pub fn last_t_ns(&self) -> Option<u64> {
        self.last_t_ns
    }

    /// One encoder frame: checks the stream, then updates the filter (unless dropped).
    pub fn update(&mut self, t_ns: u64, position_m: f64, counter: u8) -> FrameCheck {
        let check = match (self.last_arrival_ns, self.last_counter) {
            (Some(t), _) if t_ns < t => FrameCheck::OutOfOrder,
            (_, Some(c)) if c == counter => FrameCheck::Duplicate,
            (_, Some(c)) => match (counter + 16 - c) % 16 {
                1 => FrameCheck::Ok,
                d => FrameCheck::Gap { lost: d - 1 },
            },
            _ => FrameCheck::Ok,
        };
        match check {
            FrameCheck::OutOfOrder => {
                self.out_of_order += 1;
                return check;
            }
            FrameCheck::Duplicate => {
                self.duplicates += 1;
                return check;
            }
            FrameCheck::Gap { lost } => self.lost_frames += lost as u64,
            FrameCheck::Ok => {}
        }
        if self.last_position == Some(position_m) {
            self.repeated_positions += 1;
        } else {
            self.repeated_positions = 0;
        }
        self.last_position = Some(position_m);
        let steps = match check {
            FrameCheck::Gap { lost } => lost as u64 + 1,
            _ => 1,
        };
        let sample_t = match self.last_t_ns {
            // Consecutive counters that come late are a delivery delay (a backlog), however
            // late; a counter gap after a long silence is a sensor back from a dropout.
            Some(t0)
                if t_ns <= self.grid_ns + (RESYNC_PERIODS + 1) * steps * self.period_ns
                    || (steps == 1 && t_ns <= self.grid_ns + RESYNC_BACKLOG_NS) =>
            {
                self.grid_ns += steps * self.period_ns;
                let lead = t_ns as i64 - self.grid_ns as i64;
                // The envelope follows an earlier arrival at once and relaxes slowly; the offset
                // applied to the grid slews towards it, so a sample step differs from the nominal
                // period by nanoseconds, not by the delivery jitter.
                self.envelope_ns = (self.envelope_ns + self.relax_ns()).min(lead);
                let gap = self.envelope_ns - self.offset_ns;
                // At rest the sample times do not matter for the estimate: take the envelope at
                // once (a late first frame, a sensor back after a dropout). In motion, slew.
                let at_rest = self.x[1].abs() < 0.05;
                let slew = if at_rest {
                    gap.abs()
                } else {
                    self.relax_ns().max(gap.abs() / 256)
                };
                self.offset_ns += gap.clamp(-slew, slew);
                let t = ((self.grid_ns as i64 + self.offset_ns).max(0) as u64).max(t0 + 1);
                self.predict((t - t0) as f64 * 1e-9);
                self.correct(position_m);
                t
            }
            resync => {
                // The first frame, or a sensor back after a long silence: a new grid at arrival.
                if resync.is_none() {
                    self.reset_at(position_m);
                } else {
                    let t0 = resync.unwrap_or(t_ns);
                    self.predict(t_ns.saturating_sub(t0) as f64 * 1e-9);
                    self.correct(position_m);
                }
                self.grid_ns = t_ns;
                self.envelope_ns = 0;
                self.offset_ns = 0;
                t_ns
            }
        };
        self.last_t_ns = Some(sample_t);
        self.last_arrival_ns = Some(t_ns);
        self.last_counter = Some(counter);
        check
    }

    /// 50 ppm of a period: the envelope's relaxation and the offset's slew per frame.
    fn relax_ns(&self) -> i64 {
        self.period_ns as i64 / SLEW_DIVISOR
    }

    fn predict(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let f = Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
        let (d2, d3, d4, d5) = (dt * dt, dt * dt * dt, dt.powi(4), dt.powi(5));
        let q = Matrix3::new(
            d5 / 20.0,
            d4 / 8.0,
            d3 / 6.0,
            d4 / 8.0,
            d3 / 3.0,
            d2 / 2.0,
            d3 / 6.0,
            d2 / 2.0,
            dt,
        ) * self.q;
        self.x = f * self.x;
        self.p = f * self.p * f.transpose() + q;
    }

    fn correct(&mut self, z: f64) {
        let h = RowVector3::new(1.0, 0.0, 0.0);
        let s = self.p[(0, 0)] + self.r;
        let k = self.p.column(0) / s;
        let innovation = z - self.x[0];
        self.x += k * innovation;
        self.p -= k * (h * self.p);
        // Keep P symmetric against round-off.
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;
    use crate::model::{self, ModelKind};

    #[test]
    fn tracks_the_plant_launch_with_stated_lag_and_noise() {
        let c = config::reference();
        let mut solver = c.solver;
        solver.plant_step_s = 1e-4;
        let (_, curves) = model::simulate_with_curves(ModelKind::Plant, &c.launcher, &solver).unwrap();
        let mut est = SliderEstimator::new(2e-5, DEFAULT_JERK_DENSITY, 1_000_000);
        let mut rng = 12345u64;
        let mut noise = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e-5 * 3.46 // uniform, σ = 2e-5
        };
        let (mut ev, mut ea, mut n) = (0.0, 0.0, 0.0);
        for (i, s) in curves.samples.iter().enumerate().filter(|(i, _)| i % 10 == 0) {
            let z = ((s.upper_x_m + noise()) / 1e-5).round() * 1e-5;
            est.update((s.t_s * 1e9) as u64, z, ((i / 10) % 16) as u8);
            if s.t_s > 0.02 {
                let e = est.estimate();
                ev += (e.v_mps - s.upper_v_mps).powi(2);
                ea += (e.a_mps2 - s.upper_a_mps2).powi(2);
                n += 1.0;
            }
        }
        let (rv, ra) = ((ev / n).sqrt(), (ea / n).sqrt());
        assert!(rv < 0.03, "velocity RMS error {rv} m/s");
        assert!(ra < 8.0, "acceleration RMS error {ra} m/s²");
    }

    #[test]
    fn bursts_of_late_frames_do_not_disturb_the_velocity() {
        // The emulator's pattern: the sender stalls for up to 8 ms every so often and then
        // delivers its backlog within microseconds; otherwise 50–400 µs of latency.
        let c = config::reference();
        let mut solver = c.solver;
        solver.plant_step_s = 1e-4;
        let (_, curves) = model::simulate_with_curves(ModelKind::Plant, &c.launcher, &solver).unwrap();
        let mut rng = 987654321u64;
        let mut uniform = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let start_ns = 500_000_000u64; // frames flow long before the firing
        let mut est = SliderEstimator::new(2e-5, DEFAULT_JERK_DENSITY, 1_000_000);
        let mut stall_until = 0u64;
        let mut last_arrival = 0u64;
        let mut k = 0usize;
        let (mut ev, mut n, mut peak) = (0.0, 0.0, 0.0f64);
        let mut feed = |due: u64, x: f64, truth: Option<f64>, est: &mut SliderEstimator, u: &mut dyn FnMut() -> f64| {
            if due >= stall_until && u() < 0.03 {
                stall_until = due + (u() * 8e6) as u64;
            }
            let arrival = if due < stall_until {
                stall_until + 2_000
            } else {
                due + 50_000 + (u() * 350_000.0) as u64
            }
            .max(last_arrival + 1_000);
            last_arrival = arrival;
            let z = (x / 1e-5).round() * 1e-5;
            est.update(arrival, z, (k % 16) as u8);
            k += 1;
            if let Some(v) = truth {
                let e = est.estimate();
                ev += (e.v_mps - v).powi(2);
                n += 1.0;
                peak = peak.max(e.v_mps);
            }
        };
        for i in 0..start_ns / 1_000_000 {
            feed(i * 1_000_000, 0.0, None, &mut est, &mut uniform);
        }
        let mut v_true = 0.0f64;
        for (i, s) in curves.samples.iter().enumerate().filter(|(i, _)| i % 10 == 0) {
            let due = start_ns + (i as u64 / 10) * 1_000_000;
            let truth = (s.t_s > 0.02).then_some(s.upper_v_mps);
            v_true = v_true.max(s.upper_v_mps);
            feed(due, s.upper_x_m, truth, &mut est, &mut uniform);
        }
        let rv = (ev / n).sqrt();
        // Measured: 0.053 m/s RMS and the peak 0.03 % low; pulling the clock towards the arrival
        // times by 1/16 (the previous method) gave 1.08 m/s RMS and a peak 7 % high.
        assert!(rv < 0.1, "velocity RMS error {rv} m/s under bursts");
        assert!((peak - v_true).abs() / v_true < 0.005, "peak {peak} vs {v_true} m/s");
    }

    #[test]
    fn counter_gaps_duplicates_out_of_order_and_stale() {
        let mut e = SliderEstimator::new(2e-5, DEFAULT_JERK_DENSITY, 1_000_000);
        assert_eq!(e.update(1_000_000, 0.0, 14), FrameCheck::Ok);
        assert_eq!(e.update(2_000_000, 0.0, 15), FrameCheck::Ok);
        assert_eq!(e.update(3_000_000, 0.0, 0), FrameCheck::Ok, "wrap");
        assert_eq!(e.update(6_000_000, 0.0, 3), FrameCheck::Gap { lost: 2 });
        assert_eq!(e.update(6_500_000, 0.0, 3), FrameCheck::Duplicate);
        assert_eq!(e.update(5_000_000, 0.0, 4), FrameCheck::OutOfOrder);
        assert_eq!((e.lost_frames, e.duplicates, e.out_of_order), (2, 1, 1));
        assert!(!e.stale(8_000_000));
        assert!(e.stale(9_500_000), "silent for more than 3 periods");
    }
}
