//! The twin during a trial: started at release with the measured inflation pressure, ambient
//! pressure and UAV mass, and compared with the measurement.
//!
//! **Alignment.** The adiabatic twin's prediction is compared at the measured **position** of
//! the upper slider, not at the time since release: its velocity, acceleration and pressure are
//! functions of how far the slider has travelled, so an error of a few milliseconds in the
//! detected release time (the state frame's timestamp, or the first motion past a threshold)
//! does not turn into a residual. The prediction is computed once, at release (a full twin
//! launch costs about 0.1 ms), sampled finely in position, and interpolated.
//!
//! The **pressure-fed twin** takes the measured cylinder pressure as its input instead of the
//! adiabatic law and is integrated in step with the pressure frames (time since release). Its
//! velocity against the measured one separates mechanical faults (friction, cable: the motion
//! differs even given the real pressure) from air-side ones (leak, valve: the pressure differs
//! from the adiabatic prediction, and the motion follows it).

use crate::model::twin::TwinState;
use crate::model::{self, Launcher, ModelError, ModelKind, Solver, Twin};

/// The adiabatic twin's prediction along the rail.
#[derive(Debug, Clone)]
pub struct Prediction {
    x: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    p: Vec<f64>,
    pub metrics: model::LaunchMetrics,
}

/// Prediction at one position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predicted {
    pub v_mps: f64,
    pub a_mps2: f64,
    pub pressure_pa: f64,
}

/// The launcher as the bench sees it at release.
pub fn launcher_at_release(
    base: &Launcher,
    inflation_pressure_pa: f64,
    atmospheric_pa: f64,
    uav_mass_kg: f64,
) -> Launcher {
    let mut l = base.clone();
    l.cylinder.inflation_pressure_pa = inflation_pressure_pa.max(0.0);
    l.cylinder.atmospheric_pressure_pa = atmospheric_pa;
    l.uav_mass_kg = uav_mass_kg;
    l
}

impl Prediction {
    pub fn new(launcher: &Launcher, solver: &Solver) -> Result<Self, ModelError> {
        // A fine step gives a smooth table to interpolate.
        let fine = Solver {
            twin_step_s: solver.twin_step_s.min(2e-4),
            ..*solver
        };
        let (metrics, curves) = model::simulate_with_curves(ModelKind::Twin, launcher, &fine)?;
        let n = curves.samples.len();
        let (mut x, mut v, mut a, mut p) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for s in &curves.samples {
            // Keep x strictly increasing for the lookup (the first samples may not move).
            if x.last().is_some_and(|&l| s.upper_x_m <= l) {
                continue;
            }
            x.push(s.upper_x_m);
            v.push(s.upper_v_mps);
            a.push(s.upper_a_mps2);
            p.push(s.pressure_pa);
        }
        Ok(Prediction { x, v, a, p, metrics })
    }

    /// Where the twin releases the UAV.
    pub fn end_m(&self) -> f64 {
        *self.x.last().unwrap_or(&0.0)
    }

    /// The prediction at `x_m` along the rail (None past the twin's release point).
    pub fn at(&self, x_m: f64) -> Option<Predicted> {
        if self.x.is_empty() || x_m > self.end_m() {
            return None;
        }
        if x_m <= self.x[0] {
            return Some(Predicted {
                v_mps: self.v[0],
                a_mps2: self.a[0],
                pressure_pa: self.p[0],
            });
        }
        let i = self.x.partition_point(|&k| k <= x_m).min(self.x.len() - 1);
        let (x0, x1) = (self.x[i - 1], self.x[i]);
        let w = (x_m - x0) / (x1 - x0);
        let lerp = |s: &[f64]| s[i - 1] + w * (s[i] - s[i - 1]);
        Some(Predicted {
            v_mps: lerp(&self.v),
            a_mps2: lerp(&self.a),
            pressure_pa: lerp(&self.p),
        })
    }
}

/// The twin driven by the measured pressure, integrated in time since release and compared,
/// like the other twin, at the measured position (so a late release detection, a few frames,
/// does not show as a motion residual).
#[derive(Debug, Clone)]
pub struct PressureFedTwin {
    twin: Twin,
    y: TwinState,
    dy: TwinState,
    t_ns: u64,
    pressure_pa: f64,
    done: bool,
    /// (x, v) after every step, x increasing.
    path: Vec<(f64, f64)>,
}

impl PressureFedTwin {
    pub fn new(launcher: &Launcher, release_ns: u64, pressure_pa: f64) -> Self {
        let twin = Twin::new(launcher);
        let y = twin.initial_state();
        let dy = twin.derivative_with_pressure(&y, pressure_pa);
        PressureFedTwin {
            twin,
            y,
            dy,
            t_ns: release_ns,
            pressure_pa,
            done: false,
            path: {
                let mut p = Vec::with_capacity(2048);
                p.push((0.0, 0.0));
                p
            },
        }
    }

    /// Advances to `t_ns`, the pressure going linearly from the last sample to this one (a
    /// sample-and-hold would lag the falling pressure by half a period, and across a gap in the
    /// frames would hold the pressure from before it).
    pub fn on_pressure(&mut self, t_ns: u64, pressure_pa: f64) {
        let (t0, p0) = (self.t_ns, self.pressure_pa);
        let span = t_ns.saturating_sub(t0).max(1) as f64;
        let at = |t: u64| p0 + (pressure_pa - p0) * (t.saturating_sub(t0) as f64 / span);
        self.advance(t_ns, at);
        self.pressure_pa = pressure_pa;
    }

    fn advance(&mut self, t_ns: u64, pressure_at: impl Fn(u64) -> f64) {
        const MAX_STEP_NS: u64 = 500_000;
        while !self.done && self.t_ns < t_ns {
            let step_ns = (t_ns - self.t_ns).min(MAX_STEP_NS);
            let h = step_ns as f64 * 1e-9;
            let (p_mid, p_end) = (pressure_at(self.t_ns + step_ns / 2), pressure_at(self.t_ns + step_ns));
            let f = |y: &TwinState, p: f64| self.twin.derivative_with_pressure(y, p);
            let k1 = self.dy;
            let k2 = f(&(self.y + k1 * (h / 2.0)), p_mid);
            let k3 = f(&(self.y + k2 * (h / 2.0)), p_mid);
            let k4 = f(&(self.y + k3 * h), p_end);
            let y = self.y + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            let dy = f(&y, p_end);
            // The twin's launch ends at its peak velocity: hold it there.
            if y[1] > 0.0 && dy[1] <= 0.0 {
                self.done = true;
            }
            self.y = y;
            self.dy = dy;
            self.t_ns += step_ns;
            if self.path.last().is_none_or(|&(x, _)| y[0] > x) {
                self.path.push((y[0], y[1]));
            }
        }
    }

    /// Velocity where the twin's slider is at `x_m`; None past where the measured pressure has
    /// taken it so far (no pressure frames yet for that stretch), unless it has finished.
    pub fn velocity_at_position(&self, x_m: f64) -> Option<f64> {
        let i = self.path.partition_point(|&(x, _)| x < x_m);
        match (i.checked_sub(1).map(|j| self.path[j]), self.path.get(i)) {
            (Some((x0, v0)), Some(&(x1, v1))) if x1 > x0 => Some(v0 + (v1 - v0) * (x_m - x0) / (x1 - x0)),
            (None, Some(&(_, v))) => Some(v),
            _ if self.done => Some(self.y[1]),
            _ => None,
        }
    }

    pub fn finished(&self) -> bool {
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    #[test]
    fn prediction_by_position_matches_the_twin_launch() {
        let c = config::reference();
        let p = Prediction::new(&c.launcher, &c.solver).unwrap();
        assert!((p.end_m() - p.metrics.launch_distance_m).abs() < 1e-3);
        let at_end = p.at(p.end_m() - 1e-6).unwrap();
        assert!((at_end.v_mps - p.metrics.launch_velocity_mps).abs() < 0.01);
        assert!(p.at(p.end_m() + 0.1).is_none());
    }

    #[test]
    fn pressure_fed_twin_with_the_adiabatic_pressure_reproduces_the_twin() {
        let c = config::reference();
        let twin = Twin::new(&c.launcher);
        let pred = Prediction::new(&c.launcher, &c.solver).unwrap();
        let mut fed = PressureFedTwin::new(&c.launcher, 0, c.launcher.cylinder.inflation_pressure_pa);
        // Feed it the pressure the adiabatic twin has at its own position, every millisecond.
        for ms in 1..400u64 {
            let x = fed.y[0];
            fed.on_pressure(ms * 1_000_000, twin.pressure_at(x));
        }
        assert!(fed.finished());
        let v = fed
            .velocity_at_position(f64::INFINITY)
            .expect("finished: its release velocity");
        assert!(
            (v - pred.metrics.launch_velocity_mps).abs() / v < 0.005,
            "{v} vs {}",
            pred.metrics.launch_velocity_mps
        );
    }
}
