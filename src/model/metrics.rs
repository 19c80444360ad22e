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
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    max_a: f64,
    min_a_before_max: f64,
    min_a: f64,
    x0: Option<f64>,
    _gravity: f64,
}

impl MetricsAccumulator {
    pub fn new(gravity_mps2: f64) -> Self {
        MetricsAccumulator {
            max_a: f64::NEG_INFINITY,
            min_a_before_max: f64::INFINITY,
            min_a: f64::INFINITY,
            x0: None,
            _gravity: gravity_mps2,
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
}

impl Observer for MetricsAccumulator {
    #[inline]
    fn record(&mut self, s: &Sample) {
        if self.x0.is_none() {
            self.x0 = Some(s.upper_x_m);
        }
        let a = s.upper_a_mps2;
        self.min_a = self.min_a.min(a);
        if a > self.max_a {
            self.max_a = a;
            self.min_a_before_max = self.min_a;
        }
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
