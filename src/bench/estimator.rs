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
//! The filter runs at each frame's *sample* time, not its arrival: [`SampleClock`] reconstructs
//! it from the rolling counter, and checks the frame stream (gaps, duplicates, out-of-order,
//! silence).

pub use super::clock::FrameCheck;
use super::clock::SampleClock;
use nalgebra::{Matrix3, RowVector3, Vector3};

/// Jerk spectral density that fits a wedge launcher's encoders (see the module doc).
pub const DEFAULT_JERK_DENSITY: f64 = 2e4;

/// An encoder position this far from the filter's prediction is a jump the sensors cannot
/// support (a sample dated whole periods off, a glitch), not motion: more than
/// [`JUMP_SIGMAS`] of the innovation's own standard deviation and more than [`JUMP_MIN_M`].
/// On good data the largest innovations are where the acceleration steps (release: 160 m/s²
/// in one period is 0.08 mm); one period of dating error at 27 m/s is 27 mm.
pub const JUMP_SIGMAS: f64 = 40.0;
pub const JUMP_MIN_M: f64 = 0.003;

/// Below this speed a slider counts as at rest.
pub const AT_REST_MPS: f64 = 0.05;

/// One estimate.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Estimate {
    pub t_ns: u64,
    pub x_m: f64,
    pub v_mps: f64,
    pub a_mps2: f64,
}

#[derive(Debug, Clone)]
pub struct SliderEstimator {
    x: Vector3<f64>,
    p: Matrix3<f64>,
    q: f64,
    r: f64,
    pub clock: SampleClock,
    last_position: Option<f64>,
    pub repeated_positions: u32,
    /// The last correction's innovation (measured − predicted position) and its standard
    /// deviation as the filter expected it.
    pub innovation_m: f64,
    pub innovation_sigma_m: f64,
    /// The last correction's gain `[x, v, a]` per metre of innovation: how far a position
    /// off by δ moves each estimate (δ × gain).
    pub gain: [f64; 3],
    /// The velocity before the last update (a sample found misdated a frame late was taken at
    /// about that rate).
    pub v_before_mps: f64,
}

impl SliderEstimator {
    /// An estimator of a sensor with the built-in contract's 4-bit counter at `period_ns`.
    pub fn new(noise_m: f64, jerk_density: f64, period_ns: u64) -> Self {
        Self::with_clock(noise_m, jerk_density, SampleClock::new(period_ns))
    }

    /// An estimator dating its samples on `clock` (a launcher's own period and counter).
    pub fn with_clock(noise_m: f64, jerk_density: f64, clock: SampleClock) -> Self {
        let quant = 1e-5_f64 * 1e-5 / 12.0;
        SliderEstimator {
            x: Vector3::zeros(),
            p: Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-2, 1e2)),
            q: jerk_density,
            r: noise_m * noise_m + quant,
            clock,
            last_position: None,
            repeated_positions: 0,
            innovation_m: 0.0,
            innovation_sigma_m: 0.0,
            gain: [0.0; 3],
            v_before_mps: 0.0,
        }
    }

    /// Restarts the filter moving: at `x_m` with `v_mps` and `a_mps2` (a slider released during
    /// a silence, its first sample far from the rest the filter held), each as uncertain as a
    /// fresh start.
    pub fn reset_moving(&mut self, x_m: f64, v_mps: f64, a_mps2: f64) {
        self.x = Vector3::new(x_m, v_mps, a_mps2);
        self.p = Matrix3::from_diagonal(&Vector3::new(
            self.r,
            1e-2 + (0.1 * v_mps).powi(2),
            1e2 + (0.3 * a_mps2).powi(2),
        ));
    }

    /// Restarts the filter at rest at `x_m` (a new trial).
    pub fn reset_at(&mut self, x_m: f64) {
        self.x = Vector3::new(x_m, 0.0, 0.0);
        self.p = Matrix3::from_diagonal(&Vector3::new(self.r, 1e-4, 1e2));
    }

    pub fn estimate(&self) -> Estimate {
        Estimate {
            t_ns: self.clock.last_t_ns().unwrap_or(0),
            x_m: self.x[0],
            v_mps: self.x[1],
            a_mps2: self.x[2],
        }
    }

    /// The filter's own standard deviations of `[x, v, a]` (its covariance's diagonal).
    pub fn sigma(&self) -> [f64; 3] {
        [0, 1, 2].map(|i| self.p[(i, i)].max(0.0).sqrt())
    }

    /// The slider is (practically) at rest: its sample times do not matter for the estimates.
    pub fn at_rest(&self) -> bool {
        self.x[1].abs() < AT_REST_MPS
    }

    /// True when no frame came for three periods by `now_ns`.
    pub fn stale(&self, now_ns: u64) -> bool {
        self.clock.stale(now_ns)
    }

    /// The last position jumped from the prediction far beyond the noise
    /// ([`JUMP_SIGMAS`], [`JUMP_MIN_M`]).
    pub fn jumped(&self) -> bool {
        self.innovation_m.abs() > JUMP_MIN_M.max(JUMP_SIGMAS * self.innovation_sigma_m)
    }

    /// Kernel timestamp of the last frame taken.
    pub fn last_arrival_ns(&self) -> Option<u64> {
        self.clock.last_arrival_ns()
    }

    /// One encoder frame that arrived at `t_ns`: checks the stream, then updates the filter at
    /// the frame's sample time (unless the frame is dropped).
    pub fn update(&mut self, t_ns: u64, position_m: f64, counter: Option<u32>) -> FrameCheck {
        let previous = self.clock.last_t_ns();
        self.v_before_mps = self.x[1];
        self.innovation_m = 0.0;
        // Where the time alone cannot tell which period a sample is from, its position can.
        let (x, t0) = (self.x, previous.unwrap_or(0));
        let misfit = |t: u64| {
            let dt = t.saturating_sub(t0) as f64 * 1e-9;
            (x[0] + x[1] * dt + 0.5 * x[2] * dt * dt - position_m).abs()
        };
        // Dated at `t`, would the sample be a jump ([`SliderEstimator::jumped`])?
        let (p, r) = (self.p, self.r);
        let jumps = |t: u64| {
            let dt = t.saturating_sub(t0) as f64 * 1e-9;
            let f = Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
            let q = self.q * dt.powi(5) / 20.0;
            let sigma = ((f * p * f.transpose())[(0, 0)] + q + r).max(0.0).sqrt();
            misfit(t) > JUMP_MIN_M.max(JUMP_SIGMAS * sigma)
        };
        let (check, sample) = self.clock.take_judged(t_ns, counter, self.at_rest(), &misfit, &jumps);
        let Some(t) = sample else { return check };
        if self.last_position == Some(position_m) {
            self.repeated_positions += 1;
        } else {
            self.repeated_positions = 0;
        }
        self.last_position = Some(position_m);
        match previous {
            None => self.reset_at(position_m),
            Some(t0) => {
                self.predict(t.saturating_sub(t0) as f64 * 1e-9);
                self.correct(position_m);
            }
        }
        check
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
        self.innovation_m = innovation;
        self.innovation_sigma_m = s.sqrt();
        self.gain = [k[0], k[1], k[2]];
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
            est.update((s.t_s * 1e9) as u64, z, Some(((i / 10) % 16) as u32));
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
            est.update(arrival, z, Some((k % 16) as u32));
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
    fn a_backlog_of_17_to_40_periods_with_its_head_lost_is_said_never_an_impossible_velocity() {
        // Aliasing by a stalled sender: it stalls mid-stroke, then delivers its backlog in one
        // burst without its first `lost` frames. Dated by the counter alone, 16 frames more
        // lost than counted put 27 m/s × 16 ms of travel into one period (hundreds of m/s).
        let c = config::reference();
        let mut solver = c.solver;
        solver.plant_step_s = 1e-4;
        let (_, curves) = model::simulate_with_curves(ModelKind::Plant, &c.launcher, &solver).unwrap();
        let samples: Vec<_> = curves.samples.iter().step_by(10).collect();
        let v_true = samples.iter().map(|s| s.upper_v_mps).fold(0.0, f64::max);
        for backlog in 17..=40usize {
            for lost in [1, 5, 10, 15, 16, 17, 20, 32].into_iter().filter(|&l| l < backlog) {
                let mut est = SliderEstimator::new(2e-5, DEFAULT_JERK_DENSITY, 1_000_000);
                let (stall_from, stall_to) = (80, 80 + backlog);
                let (mut peak, mut said) = (0.0f64, false);
                for (i, s) in samples.iter().enumerate() {
                    if (stall_from..stall_from + lost).contains(&i) {
                        continue;
                    }
                    let arrival = if (stall_from..stall_to).contains(&i) {
                        stall_to as u64 * 1_000_000 + i as u64 * 1_000
                    } else {
                        i as u64 * 1_000_000 + 100_000
                    };
                    est.update(arrival, (s.upper_x_m / 1e-5).round() * 1e-5, Some((i % 16) as u32));
                    said |= est.clock.unresolved().is_some() || est.jumped();
                    peak = peak.max(est.estimate().v_mps);
                }
                // Exactly 16 lost: the counter sees consecutive frames; only the jump tells.
                assert!(
                    said || lost != 16,
                    "backlog {backlog}: 16 lost, peak {peak} m/s, not said"
                );
                assert!(
                    said || (peak - v_true).abs() / v_true < 0.01,
                    "backlog {backlog}, {lost} lost: peak {peak} m/s vs {v_true} m/s, nothing said"
                );
            }
        }
    }

    /// An encoder without a counter at 500 Hz on a slider accelerating at 150 m/s², its frames
    /// late by up to 1.4 periods at random (a stalling sender, in order) and one in ten lost: the time
    /// alone would misdate some by a whole period; the position tells which period each is from,
    /// so the estimate neither jumps nor drifts.
    #[test]
    fn without_a_counter_the_position_tells_a_late_frame_from_a_lost_one() {
        use super::super::clock::SampleClock;
        let p = 2_000_000u64;
        let mut est = SliderEstimator::with_clock(2e-5, DEFAULT_JERK_DENSITY, SampleClock::with_counter(Some(p), None));
        const LATE_TENTHS: u64 = 14;
        let (a, mut seed, mut arrived) = (150.0, 11u64, 0u64);
        let mut jumps = 0;
        for k in 0..100u64 {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            if k > 5 && (seed >> 40) % 10 == 0 {
                continue; // lost
            }
            let late = (seed >> 33) % (p * LATE_TENTHS / 10);
            let t = 1_000_000_000 + k * p;
            let ts = (t - 1_000_000_000) as f64 * 1e-9;
            let x = if k < 5 {
                0.0
            } else {
                0.5 * a * (ts - 0.01) * (ts - 0.01)
            };
            // A sender sends in order: a frame behind a late one is at least as late.
            arrived = arrived.max(t + late) + 1_000;
            est.update(arrived, (x / 1e-5f64).round() * 1e-5, None);
            jumps += est.jumped() as u32;
        }
        let e = est.estimate();
        let v_true = a * ((e.t_ns - 1_000_000_000) as f64 * 1e-9 - 0.01);
        assert_eq!(jumps, 0);
        assert!((e.v_mps - v_true).abs() / v_true < 0.01, "v {} vs {v_true}", e.v_mps);
    }
}
