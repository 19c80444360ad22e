//! Fixed-step classical Runge–Kutta (RK4) with event location inside the step.
//!
//! The launch ends when the upper slider reaches its maximum velocity (its acceleration crosses
//! zero from above) or reaches the rail stop, whichever comes first. Both are found inside the
//! step in which they happen: the event function is evaluated on RK4 sub-steps from the start of
//! that step and its root located by the Illinois variant of regula falsi, so the end time and
//! the state there carry the integrator's own accuracy instead of a whole step's overshoot.
//!
//! The loop allocates nothing: states are `nalgebra::SVector`s on the stack, and observers are
//! generic (a caller that wants curves pre-reserves them).

use nalgebra::SVector;

/// One instant of a launch, as the bench sees it: both sliders and the cylinder.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub upper_x_m: f64,
    pub upper_v_mps: f64,
    pub upper_a_mps2: f64,
    pub lower_x_m: f64,
    pub lower_v_mps: f64,
    pub lower_a_mps2: f64,
    /// Cylinder pressure, gauge.
    pub pressure_pa: f64,
}

/// A model the integrator can drive: autonomous ODE plus what to observe of its state.
pub trait Dynamics<const N: usize> {
    fn derivative(&self, y: &SVector<f64, N>) -> SVector<f64, N>;
    /// Observables at state `y` whose derivative is `dy` (time filled in by the caller).
    fn observe(&self, y: &SVector<f64, N>, dy: &SVector<f64, N>) -> Sample;
}

/// Receives every accepted step (and the located end point).
pub trait Observer {
    fn record(&mut self, sample: &Sample);
}

impl Observer for () {
    fn record(&mut self, _: &Sample) {}
}

impl<A: Observer, B: Observer> Observer for (A, B) {
    fn record(&mut self, s: &Sample) {
        self.0.record(s);
        self.1.record(s);
    }
}

impl<T: Observer + ?Sized> Observer for &mut T {
    fn record(&mut self, s: &Sample) {
        (**self).record(s)
    }
}

/// Why the launch ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// The upper slider reached its maximum velocity: the UAV leaves it.
    PeakVelocity,
    /// The upper slider reached the rail stop (release sensor) while still accelerating.
    RailStop,
}

/// What can go wrong integrating a launch.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("no launch: the upper slider's acceleration at release is {acceleration_mps2:.3} m/s² (the gas force does not overcome gravity)")]
    NoLaunch { acceleration_mps2: f64 },
    #[error("no release within {max_time_s} s of simulated time (the upper slider never reached its peak velocity or the rail stop)")]
    NoRelease { max_time_s: f64 },
    #[error("the integration diverged at t = {t_s} s (state is not finite); try a smaller step")]
    Diverged { t_s: f64 },
    #[error("invalid solver settings: {0}")]
    Settings(String),
}

/// The located end of a launch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaunchEnd<const N: usize> {
    pub t_s: f64,
    pub state: SVector<f64, N>,
    pub reason: EndReason,
    pub sample: Sample,
}

/// Where to find the upper slider in a model's state vector.
#[derive(Debug, Clone, Copy)]
pub struct UpperSlider {
    pub x_index: usize,
    pub v_index: usize,
}

#[inline]
pub fn rk4_step<D: Dynamics<N>, const N: usize>(
    d: &D,
    y: &SVector<f64, N>,
    k1: &SVector<f64, N>,
    h: f64,
) -> SVector<f64, N> {
    let k2 = d.derivative(&(y + k1 * (h / 2.0)));
    let k3 = d.derivative(&(y + k2 * (h / 2.0)));
    let k4 = d.derivative(&(y + k3 * h));
    y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// Integrates from `y0` at t = 0 until the launch ends.
pub fn integrate_launch<D: Dynamics<N>, O: Observer, const N: usize>(
    d: &D,
    y0: SVector<f64, N>,
    upper: UpperSlider,
    step_s: f64,
    max_time_s: f64,
    rail_stop_m: f64,
    observer: &mut O,
) -> Result<LaunchEnd<N>, ModelError> {
    if !(step_s > 0.0 && step_s.is_finite() && max_time_s.is_finite() && max_time_s > step_s) {
        return Err(ModelError::Settings(format!(
            "step {step_s} s and max time {max_time_s} s"
        )));
    }
    let mut y = y0;
    let mut dy = d.derivative(&y);
    let a0 = dy[upper.v_index];
    if a0.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return Err(ModelError::NoLaunch { acceleration_mps2: a0 });
    }
    let mut t = 0.0;
    let mut sample = d.observe(&y, &dy);
    sample.t_s = t;
    observer.record(&sample);
    // Event functions: positive before the event, <= 0 at and after it.
    let peak = |y: &SVector<f64, N>, dy: &SVector<f64, N>| {
        if y[upper.v_index] > 0.0 {
            dy[upper.v_index]
        } else {
            1.0
        }
    };
    let stop = |y: &SVector<f64, N>| rail_stop_m - y[upper.x_index];
    let n_max = (max_time_s / step_s).ceil() as usize;
    for i in 1..=n_max {
        let y_next = rk4_step(d, &y, &dy, step_s);
        let dy_next = d.derivative(&y_next);
        let t_next = i as f64 * step_s;
        if !y_next.iter().all(|v| v.is_finite()) {
            return Err(ModelError::Diverged { t_s: t_next });
        }
        let peak_hit = peak(&y_next, &dy_next) <= 0.0;
        let stop_hit = stop(&y_next) <= 0.0;
        if peak_hit || stop_hit {
            // Locate each event that fired and keep the earlier one.
            let locate_peak = || {
                locate(|theta| {
                    let ys = rk4_step(d, &y, &dy, theta * step_s);
                    peak(&ys, &d.derivative(&ys))
                })
            };
            let locate_stop = || locate(|theta| stop(&rk4_step(d, &y, &dy, theta * step_s)));
            let (theta, reason) = match (peak_hit, stop_hit) {
                (true, false) => (locate_peak(), EndReason::PeakVelocity),
                (false, true) => (locate_stop(), EndReason::RailStop),
                _ => {
                    let (tp, ts) = (locate_peak(), locate_stop());
                    if tp <= ts {
                        (tp, EndReason::PeakVelocity)
                    } else {
                        (ts, EndReason::RailStop)
                    }
                }
            };
            let state = rk4_step(d, &y, &dy, theta * step_s);
            let t_end = t + theta * step_s;
            let mut s = d.observe(&state, &d.derivative(&state));
            s.t_s = t_end;
            observer.record(&s);
            return Ok(LaunchEnd {
                t_s: t_end,
                state,
                reason,
                sample: s,
            });
        }
        y = y_next;
        dy = dy_next;
        t = t_next;
        sample = d.observe(&y, &dy);
        sample.t_s = t;
        observer.record(&sample);
    }
    Err(ModelError::NoRelease { max_time_s })
}

/// Root of `g` on (0, 1] given g(0) > 0 >= g(1): Illinois regula falsi, to 1e-10 of a step
/// (the step is at most 10 ms, so the end time is located to 1e-12 s).
fn locate(mut g: impl FnMut(f64) -> f64) -> f64 {
    const TOL: f64 = 1e-10;
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    let (mut g_lo, mut g_hi) = (g(lo), g(hi));
    if g_lo <= 0.0 {
        return 0.0;
    }
    let mut side = 0i8;
    let mut prev = f64::NAN;
    for _ in 0..60 {
        let mut m = (lo * g_hi - hi * g_lo) / (g_hi - g_lo);
        if !(m > lo && m < hi) {
            m = 0.5 * (lo + hi);
        }
        if (m - prev).abs() < TOL || hi - lo < TOL {
            return m;
        }
        prev = m;
        let gm = g(m);
        if gm > 0.0 {
            lo = m;
            g_lo = gm;
            if side == 1 {
                g_hi *= 0.5;
            }
            side = 1;
        } else {
            hi = m;
            g_hi = gm;
            if side == -1 {
                g_lo *= 0.5;
            }
            side = -1;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// Harmonic oscillator started at x = -1 moving right: peak velocity at x = 0, t = π/2.
    struct Osc;
    impl Dynamics<2> for Osc {
        fn derivative(&self, y: &Vector2<f64>) -> Vector2<f64> {
            Vector2::new(y[1], -y[0])
        }
        fn observe(&self, y: &Vector2<f64>, dy: &Vector2<f64>) -> Sample {
            Sample {
                upper_x_m: y[0],
                upper_v_mps: y[1],
                upper_a_mps2: dy[1],
                ..Default::default()
            }
        }
    }

    #[test]
    fn peak_velocity_is_located_inside_the_step() {
        let upper = UpperSlider { x_index: 0, v_index: 1 };
        let end = integrate_launch(&Osc, Vector2::new(-1.0, 0.0), upper, 0.01, 10.0, 100.0, &mut ()).unwrap();
        assert_eq!(end.reason, EndReason::PeakVelocity);
        assert!((end.t_s - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{}", end.t_s);
        assert!((end.state[1] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn rail_stop_is_located_inside_the_step() {
        let upper = UpperSlider { x_index: 0, v_index: 1 };
        let end = integrate_launch(&Osc, Vector2::new(-1.0, 0.0), upper, 0.01, 10.0, -0.5, &mut ()).unwrap();
        assert_eq!(end.reason, EndReason::RailStop);
        // x = -cos t = -0.5 at t = π/3.
        assert!((end.t_s - std::f64::consts::FRAC_PI_3).abs() < 1e-9, "{}", end.t_s);
    }

    #[test]
    fn no_launch_when_not_accelerating() {
        let upper = UpperSlider { x_index: 0, v_index: 1 };
        let r = integrate_launch(&Osc, Vector2::new(1.0, 0.0), upper, 0.01, 10.0, 100.0, &mut ());
        assert!(matches!(r, Err(ModelError::NoLaunch { .. })));
    }
}
