//! The raw layer: serde structs of exactly the file's shape, every number kept with its source
//! span so that validation (in the parent module) can name the line of a bad value.

use serde::Deserialize;
use toml::Spanned;

pub(crate) type Num = Spanned<f64>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawConfig {
    pub(super) uav: RawUav,
    pub(super) sliders: RawSliders,
    pub(super) cylinder: RawCylinder,
    pub(super) environment: RawEnvironment,
    pub(super) rail: RawRail,
    pub(super) wedge: RawWedge,
    pub(super) friction: RawFriction,
    pub(super) plant: RawPlant,
    pub(super) twin: RawTwin,
    pub(super) solver: RawSolver,
    pub(super) bench: RawBench,
    pub(super) monitor: RawMonitor,
    #[serde(default)]
    pub(super) bus: Option<super::bus::RawBus>,
    #[serde(default)]
    pub(super) signals: Option<super::bus::RawSignals>,
    #[serde(default)]
    pub(super) outputs: Option<super::bus::RawOutputs>,
    #[serde(default)]
    pub(super) noise: Option<Spanned<RawNoise>>,
    #[serde(default)]
    pub(super) detect: Option<Spanned<RawDetect>>,
    #[serde(default)]
    pub(super) unit: Option<RawUnit>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawUnit {
    pub(super) serial: Spanned<String>,
    pub(super) part_number: Option<Spanned<String>>,
    pub(super) revision: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBench {
    pub(super) release_detection: Spanned<String>,
    pub(super) release_motion_threshold_m: Num,
    pub(super) encoder_noise_m: Num,
    pub(super) pre_release_window_s: Num,
    pub(super) acceleration_settle_s: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMonitor {
    pub(super) velocity_abs_mps: Num,
    pub(super) velocity_rel: Num,
    pub(super) acceleration_abs_mps2: Num,
    pub(super) acceleration_rel: Num,
    pub(super) pressure_abs_pa: Num,
    pub(super) pressure_rel: Num,
    pub(super) mechanical_abs_mps: Num,
    pub(super) mechanical_rel: Num,
    pub(super) uav_accel_abs_mps2: Num,
    pub(super) uav_accel_rel: Num,
    pub(super) persistence_s: Num,
    pub(super) abort_factor: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawUav {
    pub(super) mass_kg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSliders {
    pub(super) upper_mass_kg: Num,
    pub(super) lower_mass_kg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCylinder {
    pub(super) inflation_pressure_pa: Num,
    pub(super) volume_m3: Num,
    pub(super) piston_area_m2: Num,
    pub(super) efficiency: Num,
    pub(super) adiabatic_exponent: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawEnvironment {
    pub(super) atmospheric_pressure_pa: Num,
    pub(super) launch_angle_deg: Num,
    pub(super) gravity_mps2: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRail {
    pub(super) stop_position_m: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWedge {
    pub(super) x_m: Spanned<Vec<f64>>,
    pub(super) slope: Spanned<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFriction {
    pub(super) slider_rail: Num,
    pub(super) pulley_block: Num,
    pub(super) pulley_bearing: Num,
    pub(super) bearing_radius_ratio: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPlant {
    pub(super) moving_mass_kg: Num,
    pub(super) drive_stiffness_n_per_m: Num,
    pub(super) drive_damping_n_s_per_m: Num,
    pub(super) link_stiffness_n_per_m: Num,
    pub(super) link_damping_n_s_per_m: Num,
    pub(super) drive_pulleys: Num,
    pub(super) link_pulleys: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTwin {
    pub(super) friction: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSolver {
    pub(super) twin_step_s: Num,
    pub(super) plant_step_s: Num,
    pub(super) max_time_s: Num,
}

/// `[noise]`: the unit's noise model (every key required; the rows in `params.rs` say what).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawNoise {
    pub(super) velocity_bias_mps: Num,
    pub(super) velocity_sigma_mps: Num,
    pub(super) velocity_rho1: Num,
    pub(super) velocity_n_eff: Num,
    pub(super) acceleration_bias_mps2: Num,
    pub(super) acceleration_sigma_mps2: Num,
    pub(super) acceleration_rho1: Num,
    pub(super) acceleration_n_eff: Num,
    pub(super) pressure_bias_pa: Num,
    pub(super) pressure_sigma_pa: Num,
    pub(super) pressure_rho1: Num,
    pub(super) pressure_n_eff: Num,
    pub(super) mechanical_bias_mps: Num,
    pub(super) mechanical_sigma_mps: Num,
    pub(super) mechanical_rho1: Num,
    pub(super) mechanical_n_eff: Num,
    pub(super) uav_accel_bias_mps2: Num,
    pub(super) uav_accel_sigma_mps2: Num,
    pub(super) uav_accel_rho1: Num,
    pub(super) uav_accel_n_eff: Num,
    pub(super) launch_velocity_bias_mps: Num,
    pub(super) launch_velocity_sigma_mps: Num,
    pub(super) launch_velocity_firings: Num,
    pub(super) peak_acceleration_bias_mps2: Num,
    pub(super) peak_acceleration_sigma_mps2: Num,
    pub(super) peak_acceleration_firings: Num,
    /// `[noise.profile]`: each channel's mean residual along the rail (optional).
    #[serde(default)]
    pub(super) profile: Option<Spanned<RawProfile>>,
}

/// `[noise.profile]`: `end_m` and one array of `PROFILE_BINS` mean residuals per channel, in
/// the channel's SI unit (bench/noise.rs says what).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawProfile {
    pub(super) end_m: Num,
    pub(super) velocity_mps: Spanned<Vec<f64>>,
    pub(super) acceleration_mps2: Spanned<Vec<f64>>,
    pub(super) pressure_pa: Spanned<Vec<f64>>,
    pub(super) mechanical_mps: Spanned<Vec<f64>>,
    pub(super) uav_accel_mps2: Spanned<Vec<f64>>,
}

/// `[detect]`: the detectors' thresholds.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDetect {
    pub(super) false_alarm_per_firing: Num,
    pub(super) velocity_cusum_k: Num,
    pub(super) velocity_cusum_h: Num,
    pub(super) acceleration_cusum_k: Num,
    pub(super) acceleration_cusum_h: Num,
    pub(super) pressure_cusum_k: Num,
    pub(super) pressure_cusum_h: Num,
    pub(super) mechanical_cusum_k: Num,
    pub(super) mechanical_cusum_h: Num,
    pub(super) uav_accel_cusum_k: Num,
    pub(super) uav_accel_cusum_h: Num,
    pub(super) end_z: Num,
    /// Absent from tables written before the signature tests: derived then.
    #[serde(default)]
    pub(super) signature_z: Option<Num>,
}
