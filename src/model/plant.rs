//! The plant: a multi-body model of the launcher in the spirit of the paper's MSC ADAMS model
//! (Sect. 2.2). This is what the virtual launcher runs, so the twin has something honest to
//! disagree with.
//!
//! # Bodies and coordinates
//!
//! - the piston with its rod, the moving pulley block and the cable (lumped mass `m_p`),
//!   displacement `Δ` across the rail (the direction of `f`);
//! - the lower slider `m2` on the wedge at `(x_l, f(x_l))`, one coordinate `x_l`;
//! - the upper slider with the UAV `m1` on the rail at `x_u`.
//!
//! Unlike the twin, `x_l` and `x_u` are separate (the paper's Fig. 6: the sliders' velocities are
//! not synchronous) and `Δ` is not tied to `f(x_l)`: two cable runs, each a tension-only spring
//! with damping, connect them:
//!
//! ```text
//! drive cable:  e_p = Δ − f(x_l),   T_p = max(0, k_p e_p + c_p ė_p)   (piston → lower slider)
//! link cable:   e_l = x_l − x_u,    T_l = max(0, k_l e_l + c_l ė_l)   (lower → upper slider)
//! ```
//!
//! # Equations of motion
//!
//! ```text
//! m_p Δ̈ = F(Δ − Δ0) − T_p − m_p g cos α − μ_block m_p g sin α sgn(Δ̇)
//! m2 (1+f'²) ẍ_l + m2 f' f'' ẋ_l² = η_p T_p f' − T_l − m2 g (sin α + f' cos α) − μr |N| √(1+f'²) sgn(ẋ_l)
//! m1 ẍ_u = η_l T_l − m1 g sin α − μr m1 g cos α sgn(ẋ_u)
//! ```
//!
//! with the wedge normal force `N √(1+f'²) = m2 f'' ẋ_l² − f' (T_l + m2 g sin α) − η_p T_p + m2 g cos α`
//! and the pulley efficiencies `η = (1 − 2 μb ρ)^n` for the `n` pulleys of each run (see the
//! twin's module doc). The moving block's friction `μ_block` acts on the block's guide with the
//! block's weight across it as normal force.
//!
//! # Initial state: the preloaded, pinned launcher
//!
//! Before release the safety pin holds the upper slider and the charged cylinder preloads both
//! cable runs (the paper's Sect. 1): everything is at rest in equilibrium,
//! `T_p0 = F0 − m_p g cos α`, `T_l0 = η_p T_p0 f'(x_l0) − m2 g (sin α + f'(x_l0) cos α)`,
//! `x_l0 = T_l0 / k_l`, `Δ0 = f(x_l0) + T_p0 / k_p`, and the cylinder holds `P1` there. Pulling
//! the pin releases the upper slider with the link's full preload on it.
//!
//! State: `[Δ, Δ̇, x_l, ẋ_l, x_u, ẋ_u, dissipated_j]`.

use super::gas::GasCylinder;
use super::integrate::{integrate_launch, Dynamics, LaunchEnd, ModelError, Observer, Sample, UpperSlider};
use super::twin::coulomb_sign;
use super::wedge::WedgeProfile;
use super::Launcher;
use nalgebra::SVector;

pub type PlantState = SVector<f64, 7>;

#[derive(Debug, Clone)]
pub struct Plant {
    m1_kg: f64,
    m2_kg: f64,
    mp_kg: f64,
    gas: GasCylinder,
    wedge: WedgeProfile,
    g_sin: f64,
    g_cos: f64,
    rail_friction: f64,
    block_friction: f64,
    eta_drive: f64,
    eta_link: f64,
    k_drive: f64,
    c_drive: f64,
    k_link: f64,
    c_link: f64,
    /// Piston position at which the cylinder holds P1 (the pinned equilibrium).
    delta0_m: f64,
    x_lower0_m: f64,
    /// The cylinder as built; `gas` is it with the disturbance applied.
    gas_nominal: GasCylinder,
    disturbance: Disturbance,
}

/// Faults the virtual launcher injects into the plant (all neutral by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Fraction of the charged gas still in the cylinder (a leak lowers it below 1).
    pub charge_fraction: f64,
    /// Factor on the piston efficiency μ.
    pub efficiency_factor: f64,
    /// Extra Coulomb friction on the upper slider.
    pub extra_friction_n: f64,
    /// Drive cable slipped through its clamp by this length (less tension for the same stroke).
    pub drive_slip_m: f64,
}

impl Default for Disturbance {
    fn default() -> Self {
        Disturbance {
            charge_fraction: 1.0,
            efficiency_factor: 1.0,
            extra_friction_n: 0.0,
            drive_slip_m: 0.0,
        }
    }
}

impl Plant {
    pub fn new(l: &Launcher) -> Self {
        let cable = &l.cable;
        let mut p = Plant {
            m1_kg: l.uav_mass_kg + l.upper_slider_mass_kg,
            m2_kg: l.lower_slider_mass_kg,
            mp_kg: cable.moving_mass_kg,
            gas: l.cylinder,
            wedge: l.wedge.clone(),
            g_sin: l.gravity_mps2 * l.launch_angle_rad.sin(),
            g_cos: l.gravity_mps2 * l.launch_angle_rad.cos(),
            rail_friction: l.friction.slider_rail,
            block_friction: l.friction.pulley_block,
            eta_drive: l.drive_efficiency(),
            eta_link: l.link_efficiency(),
            k_drive: cable.drive_stiffness_n_per_m,
            c_drive: cable.drive_damping_n_s_per_m,
            k_link: cable.link_stiffness_n_per_m,
            c_link: cable.link_damping_n_s_per_m,
            delta0_m: 0.0,
            x_lower0_m: 0.0,
            gas_nominal: l.cylinder,
            disturbance: Disturbance::default(),
        };
        let (t_drive, _t_link, x_l0) = p.preload();
        p.x_lower0_m = x_l0;
        p.delta0_m = p.wedge.at(x_l0).f_m + t_drive / p.k_drive;
        p
    }

    /// Cable tensions and lower-slider position of the pinned equilibrium (tensions clamp at 0).
    fn preload(&self) -> (f64, f64, f64) {
        let t_drive = (self.gas.force_n(0.0) - self.mp_kg * self.g_cos).max(0.0);
        let mut x_l = 0.0;
        let mut t_link = 0.0;
        for _ in 0..50 {
            let s = self.wedge.at(x_l).slope;
            t_link = (self.eta_drive * t_drive * s - self.m2_kg * (self.g_sin + s * self.g_cos)).max(0.0);
            x_l = t_link / self.k_link;
        }
        (t_drive, t_link, x_l)
    }

    /// Where the upper slider sits in the state vector.
    pub const UPPER: UpperSlider = UpperSlider { x_index: 4, v_index: 5 };

    /// Integrates one launch from the initial state to its located end.
    pub fn launch(
        &self,
        step_s: f64,
        max_time_s: f64,
        rail_stop_m: f64,
        observer: &mut impl Observer,
    ) -> Result<LaunchEnd<7>, ModelError> {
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

    pub fn initial_state(&self) -> PlantState {
        let mut y = PlantState::zeros();
        y[0] = self.delta0_m;
        y[2] = self.x_lower0_m;
        y
    }

    #[inline]
    fn tensions(&self, y: &PlantState, slope: f64, f_m: f64) -> (f64, f64) {
        let e_p = y[0] - f_m - self.disturbance.drive_slip_m;
        let de_p = y[1] - slope * y[3];
        let e_l = y[2] - y[4];
        let de_l = y[3] - y[5];
        (
            (self.k_drive * e_p + self.c_drive * de_p).max(0.0),
            (self.k_link * e_l + self.c_link * de_l).max(0.0),
        )
    }

    /// Kinetic + potential + elastic energy relative to the initial state.
    pub fn mechanical_energy_j(&self, y: &PlantState) -> f64 {
        let energy = |y: &PlantState| {
            let p = self.wedge.at(y[2]);
            let e_p = (y[0] - p.f_m).max(0.0);
            let e_l = (y[2] - y[4]).max(0.0);
            0.5 * self.mp_kg * y[1] * y[1]
                + 0.5 * self.m2_kg * (1.0 + p.slope * p.slope) * y[3] * y[3]
                + 0.5 * self.m1_kg * y[5] * y[5]
                + self.mp_kg * self.g_cos * y[0]
                + self.m2_kg * (self.g_sin * y[2] + self.g_cos * p.f_m)
                + self.m1_kg * self.g_sin * y[4]
                + 0.5 * self.k_drive * e_p * e_p
                + 0.5 * self.k_link * e_l * e_l
        };
        energy(y) - energy(&self.initial_state())
    }

    /// Applies (or, with the default, clears) a disturbance from now on.
    pub fn set_disturbance(&mut self, d: Disturbance) {
        let n = &self.gas_nominal;
        let absolute = (n.inflation_pressure_pa + n.atmospheric_pressure_pa) * d.charge_fraction;
        self.gas.inflation_pressure_pa = absolute - n.atmospheric_pressure_pa;
        self.gas.efficiency = n.efficiency * d.efficiency_factor;
        self.disturbance = d;
    }

    pub fn disturbance(&self) -> Disturbance {
        self.disturbance
    }

    /// Gauge cylinder pressure at state `y`.
    pub fn pressure_pa(&self, y: &PlantState) -> f64 {
        self.gas.gauge_pressure_pa(y[0] - self.delta0_m)
    }

    pub fn gas_work_j(&self, y: &PlantState) -> f64 {
        self.gas.work_j(y[0] - self.delta0_m)
    }
}

impl Dynamics<7> for Plant {
    #[inline]
    fn derivative(&self, y: &PlantState) -> PlantState {
        let (m1, m2, mp) = (self.m1_kg, self.m2_kg, self.mp_kg);
        let p = self.wedge.at(y[2]);
        let (s, c) = (p.slope, p.curvature_per_m);
        let (t_p, t_l) = self.tensions(y, s, p.f_m);
        let force = self.gas.force_n(y[0] - self.delta0_m);
        let (v_p, v_l, v_u) = (y[1], y[3], y[5]);

        let fr_block = self.block_friction * mp * self.g_sin * coulomb_sign(v_p);
        let a_p = (force - t_p - mp * self.g_cos - fr_block) / mp;

        let drive = self.eta_drive * t_p;
        let root = (1.0 + s * s).sqrt();
        let normal = (m2 * c * v_l * v_l - s * (t_l + m2 * self.g_sin) - drive + m2 * self.g_cos) / root;
        let fr_lower = self.rail_friction * normal.abs() * coulomb_sign(v_l);
        let a_l = (drive * s - t_l - m2 * (self.g_sin + s * self.g_cos) - fr_lower * root - m2 * s * c * v_l * v_l)
            / (m2 * (1.0 + s * s));

        let fr_upper = (self.rail_friction * m1 * self.g_cos + self.disturbance.extra_friction_n) * coulomb_sign(v_u);
        let a_u = (self.eta_link * t_l - m1 * self.g_sin - fr_upper) / m1;

        // Dissipation: friction, pulley bearings, and the cable dampers (tension minus its
        // elastic part, times the stretch rate).
        let e_p = (y[0] - p.f_m - self.disturbance.drive_slip_m).max(0.0);
        let e_l = (y[2] - y[4]).max(0.0);
        let de_p = v_p - s * v_l;
        let de_l = v_l - v_u;
        let loss_w = fr_block * v_p
            + fr_lower * root * v_l
            + fr_upper * v_u
            + (1.0 - self.eta_drive) * t_p * s * v_l
            + (1.0 - self.eta_link) * t_l * v_u
            + (t_p - self.k_drive * e_p) * de_p
            + (t_l - self.k_link * e_l) * de_l;
        PlantState::from_column_slice(&[v_p, a_p, v_l, a_l, v_u, a_u, loss_w])
    }

    fn observe(&self, y: &PlantState, dy: &PlantState) -> Sample {
        Sample {
            t_s: 0.0,
            upper_x_m: y[4],
            upper_v_mps: y[5],
            upper_a_mps2: dy[5],
            lower_x_m: y[2],
            lower_v_mps: y[3],
            lower_a_mps2: dy[3],
            pressure_pa: self.pressure_pa(y),
        }
    }
}
