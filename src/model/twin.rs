//! The digital twin: the one-degree-of-freedom Lagrange model of the paper's Sect. 2.1, with
//! gravity (which the paper's Eq. 6 leaves out) and, optionally, friction.
//!
//! # Derivation
//!
//! Generalised coordinate `x`: the upper slider's travel along the rail. Launcher frame: `x`
//! along the rail, `y` across it; gravity has components `(−g sin α, −g cos α)` at launch angle
//! `α`. The lower slider rides the wedge at `r = (x, f(x))` (the cable keeps it level with the
//! upper slider in `x`), and the piston moves with it across the rail: `Δ = f(x)`.
//! Masses: `m1` = UAV + upper slider, `m2` = lower slider; pulleys and cable are massless here.
//!
//! Kinetic and potential energy (Eq. 3 and the gravity part of Eq. 5):
//!
//! ```text
//! T = ½ (m1 + m2 (1 + f'²)) ẋ²
//! V = (m1 + m2) g x sin α + m2 g f(x) cos α
//! ```
//!
//! The gas does virtual work `F(Δ) δΔ = F(f) f' δx`, so its generalised force is `Q = F f'`
//! (F the effective force of Eq. 1, μ included). With `M(x) = m1 + m2 (1 + f'²)`:
//!
//! ```text
//! d/dt ∂T/∂ẋ = M ẍ + 2 m2 f' f'' ẋ²,     ∂T/∂x = m2 f' f'' ẋ²
//! M ẍ + m2 f' f'' ẋ² = F f' − (m1 + m2) g sin α − m2 g f' cos α            (*)
//! ```
//!
//! which is the paper's Eq. 6 plus the two gravity terms.
//!
//! ## Friction (on by default; `twin.friction = false` gives exactly (*))
//!
//! The paper's twin ignores friction; a twin that is compared live against hardware should not,
//! so the listed friction factors enter as follows (Newton's equations per body, the constraint
//! forces solved explicitly):
//! - the rail carries the upper slider: Coulomb friction `μr m1 g cos α`;
//! - the wedge carries the lower slider with normal force `N` (from the normal projection of the
//!   lower slider's equation): `N √(1+f'²) = m2 f'' ẋ² − f' (L + m2 g sin α) − P + m2 g cos α`,
//!   friction `μr |N|` along the track;
//! - the cable pulleys pass tension with efficiency `η = (1 − 2 μb ρ)^n` per run (bearing
//!   friction torque `μb · 2T · r_axle` on a 180° wrap, `ρ = r_axle / r_pulley`): the drive
//!   `P = η_drive F` on the lower slider, the link tension `L` reaches the upper slider as `η_link L`.
//!
//! Eliminating `L` (upper slider) and `N` (tangential projection of the lower slider) gives
//!
//! ```text
//! (m2 (1+f'²) + m1/η_link) ẍ = f' (P − m2 g cos α) − m2 g sin α − m2 f' f'' ẋ²
//!                             − (m1 g sin α + Fr_u)/η_link − μr |N| √(1+f'²)
//! ```
//!
//! `N` depends on `L` and so on `ẍ`; since μr = 0.005 it is evaluated with the `ẍ` of the
//! same equation without wedge friction (an O(μr²) approximation). Coulomb's sign uses a smooth
//! `v / √(v² + ε²)` (ε = 1 mm/s) so the right-hand side stays smooth for the integrator.
//!
//! The state carries the energy dissipated so far, so the energy balance
//! `W_gas = T + V + E_friction` can be checked.

use super::gas::GasCylinder;
use super::integrate::{integrate_launch, Dynamics, LaunchEnd, ModelError, Observer, Sample, UpperSlider};
use super::wedge::WedgeProfile;
use super::Launcher;
use nalgebra::Vector3;

/// Smooth Coulomb sign (regularisation velocity 1 mm/s).
#[inline]
pub(crate) fn coulomb_sign(v: f64) -> f64 {
    const EPS: f64 = 1e-3;
    v / (v * v + EPS * EPS).sqrt()
}

/// The twin's parameters, ready for the right-hand side.
#[derive(Debug, Clone)]
pub struct Twin {
    m1_kg: f64,
    m2_kg: f64,
    gas: GasCylinder,
    wedge: WedgeProfile,
    g_sin: f64,
    g_cos: f64,
    rail_friction: f64,
    eta_drive: f64,
    eta_link: f64,
}

/// State: `[x_m, v_mps, dissipated_j]`.
pub type TwinState = Vector3<f64>;

impl Twin {
    pub fn new(l: &Launcher) -> Self {
        let (rail_friction, eta_drive, eta_link) = if l.twin_friction {
            (l.friction.slider_rail, l.drive_efficiency(), l.link_efficiency())
        } else {
            (0.0, 1.0, 1.0)
        };
        Twin {
            m1_kg: l.uav_mass_kg + l.upper_slider_mass_kg,
            m2_kg: l.lower_slider_mass_kg,
            gas: l.cylinder,
            wedge: l.wedge.clone(),
            g_sin: l.gravity_mps2 * l.launch_angle_rad.sin(),
            g_cos: l.gravity_mps2 * l.launch_angle_rad.cos(),
            rail_friction,
            eta_drive,
            eta_link,
        }
    }

    /// Where the upper slider sits in the state vector.
    pub const UPPER: UpperSlider = UpperSlider { x_index: 0, v_index: 1 };

    /// Integrates one launch from the initial state to its located end.
    pub fn launch(
        &self,
        step_s: f64,
        max_time_s: f64,
        rail_stop_m: f64,
        observer: &mut impl Observer,
    ) -> Result<LaunchEnd<3>, ModelError> {
        integrate_launch(
            self,
            self.initial_state(),
            Self::UPPER,
            step_s,
            max_time_s,
            rail_stop_m,
            observer,
        )
    }

    pub fn initial_state(&self) -> TwinState {
        TwinState::zeros()
    }

    /// Kinetic plus potential energy at state `y` (zero at the start).
    pub fn mechanical_energy_j(&self, y: &TwinState) -> f64 {
        let p = self.wedge.at(y[0]);
        let m = self.m1_kg + self.m2_kg * (1.0 + p.slope * p.slope);
        0.5 * m * y[1] * y[1] + (self.m1_kg + self.m2_kg) * self.g_sin * y[0] + self.m2_kg * self.g_cos * p.f_m
    }

    /// Work the gas has done at state `y`.
    pub fn gas_work_j(&self, y: &TwinState) -> f64 {
        self.gas.work_j(self.wedge.at(y[0]).f_m)
    }
}

impl Twin {
    /// The right-hand side with the cylinder's gauge pressure given (measured) instead of the
    /// adiabatic law: the pressure-fed twin.
    #[inline]
    pub fn derivative_with_pressure(&self, y: &TwinState, gauge_pressure_pa: f64) -> TwinState {
        let force = self.gas.efficiency * gauge_pressure_pa * self.gas.piston_area_m2;
        self.derivative_with_force(y, self.wedge.at(y[0]), force)
    }

    /// Cylinder gauge pressure the adiabatic twin predicts at position `x_m`.
    pub fn pressure_at(&self, x_m: f64) -> f64 {
        self.gas.gauge_pressure_pa(self.wedge.at(x_m).f_m)
    }

    #[inline]
    fn derivative_with_force(&self, y: &TwinState, p: super::wedge::ProfilePoint, force: f64) -> TwinState {
        let v = y[1];
        let (m1, m2) = (self.m1_kg, self.m2_kg);
        let (s, c) = (p.slope, p.curvature_per_m);
        let drive = self.eta_drive * force;
        let sgn = coulomb_sign(v);
        let fr_upper = self.rail_friction * m1 * self.g_cos * sgn;
        // Reciprocals first: they do not depend on the gas force, so they overlap with it.
        let inv_den = 1.0 / (m2 * (1.0 + s * s) + m1 / self.eta_link);
        let root = (1.0 + s * s).sqrt();
        let inv_root = 1.0 / root;
        let num0 = s * (drive - m2 * self.g_cos)
            - m2 * self.g_sin
            - m2 * s * c * v * v
            - (m1 * self.g_sin + fr_upper) / self.eta_link;
        let (a, fr_lower, link) = if self.rail_friction > 0.0 {
            let a0 = num0 * inv_den;
            let link0 = (m1 * a0 + m1 * self.g_sin + fr_upper) / self.eta_link;
            let normal = (m2 * c * v * v - s * (link0 + m2 * self.g_sin) - drive + m2 * self.g_cos) * inv_root;
            let fr_lower = self.rail_friction * normal.abs() * sgn;
            let a = (num0 - fr_lower * root) * inv_den;
            (a, fr_lower, (m1 * a + m1 * self.g_sin + fr_upper) / self.eta_link)
        } else {
            let a = num0 * inv_den;
            (a, 0.0, m1 * (a + self.g_sin))
        };
        let loss_w = (fr_upper + fr_lower * root) * v
            + (1.0 - self.eta_link) * link * v
            + (1.0 - self.eta_drive) * force * s * v;
        TwinState::new(v, a, loss_w)
    }
}

impl Dynamics<3> for Twin {
    #[inline]
    fn derivative(&self, y: &TwinState) -> TwinState {
        let p = self.wedge.at(y[0]);
        self.derivative_with_force(y, p, self.gas.force_n(p.f_m))
    }

    fn observe(&self, y: &TwinState, dy: &TwinState) -> Sample {
        let p = self.wedge.at(y[0]);
        Sample {
            t_s: 0.0,
            upper_x_m: y[0],
            upper_v_mps: y[1],
            upper_a_mps2: dy[1],
            lower_x_m: y[0],
            lower_v_mps: y[1],
            lower_a_mps2: dy[1],
            pressure_pa: self.gas.gauge_pressure_pa(p.f_m),
        }
    }
}
