//! Launch metrics (the paper's Sect. 3 figures and Table 5) and the curves behind them.
//!
//! - launch velocity: the upper slider's (= the UAV's) velocity at release;
//! - maximum acceleration of the UAV along the rail and the maximum overload, that acceleration
//!   in units of standard gravity (g = 9.80665 m/s²), as the paper reports it;
//! - launch distance and launch time: the upper slider's travel and the time from release of the
//!   safety pin to the UAV's release;
//! - acceleration fluctuation (Table 5): how far the acceleration climbs to its peak, i.e. the
//!   peak minus the lowest acceleration before it. The fall after the peak is the end of the
//!   launch, not a fluctuation. (With the paper's Table 5, 181.2 − 117.5 = 63.7 m/s² is the
//!   lowest value before the peak: the acceleration just after release.)

use super::integrate::{EndReason, Observer, Sample};

pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LaunchMetrics {
    pub launch_velocity_mps: f64,
    pub max_overload_g: f64,
    pub max_acceleration_mps2: f64,
    pub launch_distance_m: f64,
    pub launch_time_s: f64,
    pub acceleration_fluctuation_mps2: f64,
    /// Gauge cylinder pressure at release.
    pub release_pressure_pa: f64,
    pub end_reason: EndReason,
}

/// Running maxima, allocation-free: an [`Observer`].
///
/// The peak acceleration is refined by the vertex of the parabola through the three samples
/// around each local maximum, so it does not depend on where the steps happen to fall.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    max_a: f64,
    min_a_before_max: f64,
    min_a: f64,
    x0: Option<f64>,
    /// The two previous samples (t, a).
    prev: [(f64, f64); 2],
    seen: usize,
}

impl MetricsAccumulator {
    pub fn new() -> Self {
        MetricsAccumulator {
            max_a: f64::NEG_INFINITY,
            min_a_before_max: f64::INFINITY,
            min_a: f64::INFINITY,
            x0: None,
            prev: [(0.0, 0.0); 2],
            seen: 0,
        }
    }

    pub fn finish(&self, end: &Sample, reason: EndReason) -> LaunchMetrics {
        LaunchMetrics {
            launch_velocity_mps: end.upper_v_mps,
            max_overload_g: self.max_a / STANDARD_GRAVITY_MPS2,
            max_acceleration_mps2: self.max_a,
            launch_distance_m: end.upper_x_m - self.x0.unwrap_or(0.0),
            launch_time_s: end.t_s,
            acceleration_fluctuation_mps2: self.max_a - self.min_a_before_max,
            release_pressure_pa: end.pressure_pa,
            end_reason: reason,
        }
    }

    fn candidate_max(&mut self, a: f64) {
        if a > self.max_a {
            self.max_a = a;
            self.min_a_before_max = self.min_a;
        }
    }
}

impl Default for MetricsAccumulator {
    fn default() -> Self {
        Self::new()
    }
}

/// Value at the vertex of the parabola through three points (None if they are not a cap).
fn parabola_peak((t0, a0): (f64, f64), (t1, a1): (f64, f64), (t2, a2): (f64, f64)) -> Option<f64> {
    let (h0, h1) = (t1 - t0, t2 - t1);
    if !(h0 > 0.0 && h1 > 0.0) {
        return None;
    }
    let (d0, d1) = ((a1 - a0) / h0, (a2 - a1) / h1);
    let curv = (d1 - d0) / (h0 + h1); // half the second derivative
    if curv >= 0.0 {
        return None;
    }
    // a(t) = a1 + b (t − t1) + curv (t − t1)², b from the two secants.
    let b = (d0 * h1 + d1 * h0) / (h0 + h1);
    let dt = -b / (2.0 * curv);
    (dt.abs() <= h0.max(h1)).then_some(a1 + b * dt + curv * dt * dt)
}

impl Observer for MetricsAccumulator {
    #[inline]
    fn record(&mut self, s: &Sample) {
        if self.x0.is_none() {
            self.x0 = Some(s.upper_x_m);
        }
        let a = s.upper_a_mps2;
        let cur = (s.t_s, a);
        if self.seen >= 2 && self.prev[1].1 >= self.prev[0].1 && self.prev[1].1 >= a {
            if let Some(peak) = parabola_peak(self.prev[0], self.prev[1], cur) {
                self.candidate_max(peak);
            }
        }
        self.min_a = self.min_a.min(a);
        self.candidate_max(a);
        self.prev = [self.prev[1], cur];
        self.seen += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_between_samples_is_refined() {
        // a(t) = 100 − (t − 0.37)², sampled every 0.1: the samples miss the peak.
        let mut acc = MetricsAccumulator::new();
        for i in 0..8 {
            let t = i as f64 * 0.1;
            acc.record(&Sample {
                t_s: t,
                upper_a_mps2: 100.0 - (t - 0.37).powi(2) * 1000.0,
                ..Default::default()
            });
        }
        let end = Sample {
            t_s: 0.7,
            ..Default::default()
        };
        let m = acc.finish(&end, EndReason::PeakVelocity);
        assert!(
            (m.max_acceleration_mps2 - 100.0).abs() < 1e-9,
            "{}",
            m.max_acceleration_mps2
        );
    }

    #[test]
    fn fluctuation_is_peak_minus_lowest_before_it() {
        let mut acc = MetricsAccumulator::new();
        for (i, a) in [60.0, 50.0, 80.0, 120.0, 90.0, 10.0].into_iter().enumerate() {
            acc.record(&Sample {
                t_s: i as f64,
                upper_a_mps2: a,
                ..Default::default()
            });
        }
        let m = acc.finish(&Sample::default(), EndReason::PeakVelocity);
        assert!(m.max_acceleration_mps2 >= 120.0);
        assert!((m.acceleration_fluctuation_mps2 - (m.max_acceleration_mps2 - 50.0)).abs() < 1e-12);
    }
}

/// The curves x(t), v(t), a(t) of both sliders and P(t) of the cylinder.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Curves {
    pub samples: Vec<Sample>,
}

impl Curves {
    pub fn with_capacity(n: usize) -> Self {
        Curves {
            samples: Vec::with_capacity(n),
        }
    }
}

impl Observer for Curves {
    fn record(&mut self, s: &Sample) {
        self.samples.push(*s);
    }
}
