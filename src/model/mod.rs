//! The launch dynamics core: pure functions of the launcher's parameters, no I/O, no clock.
//!
//! - [`gas`]: the cylinder force (paper Eq. 1);
//! - [`wedge`]: the wedge profile f(x) with continuous f' and f'';
//! - [`twin`]: the one-degree-of-freedom Lagrange model (the digital twin);
//! - [`plant`]: the multi-body model with cable compliance and friction (the virtual hardware);
//! - [`integrate`]: RK4 with event location of the end of launch;
//! - [`metrics`]: launch velocity, overload, distance, time, fluctuation, and the curves.

pub mod gas;
pub mod integrate;
pub mod metrics;
pub mod plant;
pub mod twin;
pub mod wedge;

pub use gas::GasCylinder;
pub use integrate::{EndReason, ModelError, Observer, Sample};
pub use metrics::{Curves, LaunchMetrics, STANDARD_GRAVITY_MPS2};
pub use plant::Plant;
pub use twin::Twin;
pub use wedge::WedgeProfile;

use metrics::MetricsAccumulator;

/// Friction factors of the paper's Sect. 2.2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Slider on rail or wedge (Coulomb), 0.005 in the paper.
    pub slider_rail: f64,
    /// Moving pulley block on its guide (Coulomb), 0.05 in the paper.
    pub pulley_block: f64,
    /// Pulley bearing (Coulomb, at the axle), 0.002 in the paper.
    pub pulley_bearing: f64,
    /// Axle radius over pulley radius: turns bearing friction into a tension loss.
    pub bearing_radius_ratio: f64,
}

/// The cable and pulley system as the plant sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CableSystem {
    /// Piston rod, moving pulley block and cable, lumped.
    pub moving_mass_kg: f64,
    pub drive_stiffness_n_per_m: f64,
    pub drive_damping_n_s_per_m: f64,
    pub link_stiffness_n_per_m: f64,
    pub link_damping_n_s_per_m: f64,
    /// Pulleys on the drive run (the paper's five moving pulleys).
    pub drive_pulleys: u32,
    /// Pulleys on the link run (the paper's two fixed pulleys).
    pub link_pulleys: u32,
}

/// Everything physical about one launcher and its payload, in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Launcher {
    pub uav_mass_kg: f64,
    pub upper_slider_mass_kg: f64,
    pub lower_slider_mass_kg: f64,
    pub cylinder: GasCylinder,
    pub launch_angle_rad: f64,
    pub gravity_mps2: f64,
    pub wedge: WedgeProfile,
    pub friction: Friction,
    pub cable: CableSystem,
    /// Position of the rail stop (release sensor) along the rail, from the start.
    pub rail_stop_m: f64,
    /// Whether the twin models friction (the paper's twin does not).
    pub twin_friction: bool,
}

impl Launcher {
    fn pulley_efficiency(&self, pulleys: u32) -> f64 {
        (1.0 - 2.0 * self.friction.pulley_bearing * self.friction.bearing_radius_ratio).powi(pulleys as i32)
    }
    /// Tension efficiency of the drive run (piston → lower slider).
    pub fn drive_efficiency(&self) -> f64 {
        self.pulley_efficiency(self.cable.drive_pulleys)
    }
    /// Tension efficiency of the link run (lower → upper slider).
    pub fn link_efficiency(&self) -> f64 {
        self.pulley_efficiency(self.cable.link_pulleys)
    }
}

/// Integration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solver {
    pub twin_step_s: f64,
    pub plant_step_s: f64,
    pub max_time_s: f64,
}

/// Which model to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    Twin,
    Plant,
}

impl ModelKind {
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Twin => "twin",
            ModelKind::Plant => "plant",
        }
    }
}

/// Simulates one launch of `kind` and returns its metrics; every step is also given to `observer`.
pub fn simulate(
    kind: ModelKind,
    launcher: &Launcher,
    solver: &Solver,
    observer: &mut impl Observer,
) -> Result<LaunchMetrics, ModelError> {
    let mut acc = MetricsAccumulator::new();
    let observers = &mut (&mut acc, observer);
    let end = match kind {
        ModelKind::Twin => {
            let e =
                Twin::new(launcher).launch(solver.twin_step_s, solver.max_time_s, launcher.rail_stop_m, observers)?;
            (e.sample, e.reason)
        }
        ModelKind::Plant => {
            let e =
                Plant::new(launcher).launch(solver.plant_step_s, solver.max_time_s, launcher.rail_stop_m, observers)?;
            (e.sample, e.reason)
        }
    };
    Ok(acc.finish(&end.0, end.1))
}

/// Simulates and keeps the curves.
pub fn simulate_with_curves(
    kind: ModelKind,
    launcher: &Launcher,
    solver: &Solver,
) -> Result<(LaunchMetrics, Curves), ModelError> {
    let step = match kind {
        ModelKind::Twin => solver.twin_step_s,
        ModelKind::Plant => solver.plant_step_s,
    };
    let mut curves = Curves::with_capacity((solver.max_time_s / step).min(1e7) as usize + 2);
    let m = simulate(kind, launcher, solver, &mut curves)?;
    Ok((m, curves))
}
