//! Every numeric key of a bench config, declared once: its unit, its allowed range, what it is,
//! and how it is read from the file and read from and set on the typed config.
//!
//! Validation iterates [`PARAMS`]; [`BenchConfig::with`] changes a typed config through it;
//! `identify` takes its bounds and its refusals from a row's [`Kind`], `sweep`/`optimize` their
//! variable names. Nothing learns a range from an error message.
//!
//! **Adding a numeric key** is one row here, its field in `raw.rs` (the file's shape, with its
//! span) and in the typed struct it sets. The wedge table (`[wedge] x_m`, `slope`), strings,
//! booleans and the bus map's tables are not numbers of this kind: the wedge is validated by
//! `model::wedge`, the map against its DBC (`protocol::map`).

use super::raw::{Num, RawConfig};
use super::BenchConfig;
use std::fmt;

/// What a key is, which decides who may change it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// A property of the launcher that a unit's firings may reveal: `identify` may fit it.
    Launcher,
    /// A count of the launcher's construction (pulleys): a whole number, never fitted.
    Count,
    /// Set by each trial from its own measurement (the UAV's mass, the charged and the ambient
    /// pressure): not a launcher unknown.
    TrialInput,
    /// A setting of the solver, the bench or its monitor: not of the launcher's twin.
    Setting,
}

impl Kind {
    /// Why `identify` does not fit a key of this kind (None: it may).
    pub fn not_fitted_because(self) -> Option<&'static str> {
        match self {
            Kind::Launcher => None,
            Kind::Count => Some("an integer (a count), not a continuous parameter"),
            Kind::TrialInput => Some("each trial sets it from its own measurement"),
            Kind::Setting => Some("a setting of the bench, not of the launcher's twin"),
        }
    }
}

/// An allowed range of a number, with open or closed ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub lo: f64,
    pub lo_open: bool,
    pub hi: f64,
    pub hi_open: bool,
}

impl Range {
    pub const fn closed(lo: f64, hi: f64) -> Range {
        Range {
            lo,
            lo_open: false,
            hi,
            hi_open: false,
        }
    }
    pub const fn open_lo(lo: f64, hi: f64) -> Range {
        Range {
            lo,
            lo_open: true,
            hi,
            hi_open: false,
        }
    }
    pub const fn open_both(lo: f64, hi: f64) -> Range {
        Range {
            lo,
            lo_open: true,
            hi,
            hi_open: true,
        }
    }

    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && (if self.lo_open { v > self.lo } else { v >= self.lo })
            && (if self.hi_open { v < self.hi } else { v <= self.hi })
    }

    /// The closed interval a solver may search: inside an open end by a hair of the width, so
    /// every value it tries is allowed.
    pub fn search_bounds(&self) -> (f64, f64) {
        let width = (self.hi - self.lo).abs().max(1e-12);
        (
            if self.lo_open { self.lo + 1e-9 * width } else { self.lo },
            if self.hi_open { self.hi - 1e-9 * width } else { self.hi },
        )
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let l = if self.lo_open { '(' } else { '[' };
        let r = if self.hi_open { ')' } else { ']' };
        write!(f, "{l}{}, {}{r}", self.lo, self.hi)
    }
}

/// One numeric config key.
pub struct Param {
    /// Dotted key, as in the file and in `--set`.
    pub key: &'static str,
    /// SI unit ("" for a ratio or a count).
    pub unit: &'static str,
    pub range: Range,
    pub kind: Kind,
    /// What it is, in a few words.
    pub meaning: &'static str,
    /// The optional table the key lives in (`noise`, `detect`); None: a table every config has.
    pub table: Option<&'static str>,
    /// A whole number (a count, a number of firings).
    pub whole: bool,
    raw: fn(&RawConfig) -> Option<&Num>,
    get: fn(&BenchConfig) -> f64,
    set: fn(&mut BenchConfig, f64),
}

impl fmt::Debug for Param {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Param")
            .field("key", &self.key)
            .field("unit", &self.unit)
            .field("range", &self.range)
            .field("kind", &self.kind)
            .field("table", &self.table)
            .finish()
    }
}

impl Param {
    /// The value in a typed config, in the key's own unit (degrees for the launch angle); NaN
    /// for a key of an optional table the config does not have.
    pub fn get(&self, cfg: &BenchConfig) -> f64 {
        (self.get)(cfg)
    }

    /// The range with its unit, as messages say it: `(0, 1000] kg`.
    pub fn allowed(&self) -> String {
        let whole = if self.whole { " (a whole number)" } else { "" };
        let allowed = super::Allowed {
            range: self.range,
            unit: self.unit,
        };
        format!("{allowed}{whole}")
    }

    /// Whether `cfg` has the key (a key of an optional table only when it has that table).
    pub fn present(&self, cfg: &BenchConfig) -> bool {
        match self.table {
            None => true,
            Some("noise") => cfg.bench.noise.is_some(),
            Some(_) => cfg.bench.detect.is_some(),
        }
    }

    /// Why `v` is not allowed here, if it is not.
    pub fn refuses(&self, v: f64) -> Option<String> {
        if !self.range.contains(v) || (self.whole && v.fract() != 0.0) {
            Some(format!("{v} is out of range: allowed is {}", self.allowed()))
        } else {
            None
        }
    }

    /// The file's value (None: the key's optional table is absent).
    pub(super) fn raw<'r>(&self, raw: &'r RawConfig) -> Option<&'r Num> {
        (self.raw)(raw)
    }

    /// Sets an allowed value (the caller has checked it with [`Param::refuses`]).
    pub(super) fn set(&self, cfg: &mut BenchConfig, v: f64) {
        (self.set)(cfg, v)
    }
}

/// The row of `key`, if it is a numeric config key.
pub fn param(key: &str) -> Option<&'static Param> {
    PARAMS.iter().find(|p| p.key == key)
}

/// A row whose file value and typed field have the same path and unit.
macro_rules! row {
    ($key:literal, $unit:literal, $range:expr, $kind:ident, $meaning:literal,
     raw: $($r:ident).+, typed: $($t:ident).+) => {
        Param {
            key: $key,
            unit: $unit,
            range: $range,
            kind: Kind::$kind,
            meaning: $meaning,
            table: None,
            whole: false,
            raw: |r| Some(&r.$($r).+),
            get: |c| c.$($t).+,
            set: |c, v| c.$($t).+ = v,
        }
    };
    // A count: a whole number held as u32 (its range has been checked before it is set).
    ($key:literal, count, $range:expr, $meaning:literal, raw: $($r:ident).+, typed: $($t:ident).+) => {
        Param {
            key: $key,
            unit: "",
            range: $range,
            kind: Kind::Count,
            meaning: $meaning,
            table: None,
            whole: true,
            raw: |r| Some(&r.$($r).+),
            get: |c| f64::from(c.$($t).+),
            set: |c, v| c.$($t).+ = v as u32,
        }
    };
}

/// A row of the optional `[noise]` table: the file's `noise.<raw>`, the typed
/// `bench.noise.<typed>` (NaN when the config has no noise model; set only on one that has).
macro_rules! noise_row {
    ($key:literal, $unit:literal, $range:expr, $meaning:literal, raw: $r:ident, typed: $($t:ident).+) => {
        Param {
            key: $key,
            unit: $unit,
            range: $range,
            kind: Kind::Setting,
            meaning: $meaning,
            table: Some("noise"),
            whole: false,
            raw: |r| r.noise.as_ref().map(|n| &n.get_ref().$r),
            get: |c| c.bench.noise.as_ref().map_or(f64::NAN, |n| n.$($t).+),
            set: |c, v| {
                if let Some(n) = c.bench.noise.as_mut() {
                    n.$($t).+ = v;
                }
            },
        }
    };
    ($key:literal, firings, $meaning:literal, raw: $r:ident, typed: $($t:ident).+) => {
        Param {
            key: $key,
            unit: "",
            range: FIRINGS,
            kind: Kind::Setting,
            meaning: $meaning,
            table: Some("noise"),
            whole: true,
            raw: |r| r.noise.as_ref().map(|n| &n.get_ref().$r),
            get: |c| c.bench.noise.as_ref().map_or(f64::NAN, |n| f64::from(n.$($t).+)),
            set: |c, v| {
                if let Some(n) = c.bench.noise.as_mut() {
                    n.$($t).+ = v as u32;
                }
            },
        }
    };
}

/// A row of the optional `[detect]` table (the typed `bench.detect.<field>`).
macro_rules! detect_row {
    ($key:literal, $unit:literal, $range:expr, $meaning:literal, raw: $r:ident, typed: $($t:ident).+) => {
        Param {
            key: $key,
            unit: $unit,
            range: $range,
            kind: Kind::Setting,
            meaning: $meaning,
            table: Some("detect"),
            whole: false,
            raw: |r| r.detect.as_ref().map(|d| &d.get_ref().$r),
            get: |c| c.bench.detect.as_ref().map_or(f64::NAN, |d| d.$($t).+),
            set: |c, v| {
                if let Some(d) = c.bench.detect.as_mut() {
                    d.$($t).+ = v;
                }
            },
        }
    };
}

const MASS: Range = Range::open_lo(0.0, 1000.0);
const CUSUM_K: Range = Range::closed(0.0, 100.0);
const CUSUM_H: Range = Range::open_lo(0.0, 1.0e6);
const STIFFNESS: Range = Range::open_lo(0.0, 1.0e10);
const DAMPING: Range = Range::closed(0.0, 1.0e7);
const REL: Range = Range::closed(0.0, 1.0);
const TUBE_ABS: Range = Range::closed(0.0, 1.0e7);
// The noise model: a bias of either sign, a σ of 0 (a channel not compared) upwards, an
// autocorrelation inside (−1, 1), and at least zero effective samples.
const BIAS: Range = Range::closed(-1.0e9, 1.0e9);
const SIGMA: Range = Range::closed(0.0, 1.0e9);
const RHO: Range = Range::open_both(-1.0, 1.0);
const N_EFF: Range = Range::closed(0.0, 1.0e9);
const FIRINGS: Range = Range::closed(0.0, 1.0e6);

/// Every numeric key of a bench config, in the file's order.
pub static PARAMS: &[Param] = &[
    row!("uav.mass_kg", "kg", MASS, TrialInput, "the UAV's mass",
         raw: uav.mass_kg, typed: launcher.uav_mass_kg),
    row!("sliders.upper_mass_kg", "kg", MASS, Launcher, "upper slider (UAV carriage) mass",
         raw: sliders.upper_mass_kg, typed: launcher.upper_slider_mass_kg),
    row!("sliders.lower_mass_kg", "kg", MASS, Launcher, "lower slider mass",
         raw: sliders.lower_mass_kg, typed: launcher.lower_slider_mass_kg),
    row!("cylinder.inflation_pressure_pa", "Pa (gauge)", Range::closed(0.0, 2.0e6), TrialInput,
         "charged cylinder pressure P1",
         raw: cylinder.inflation_pressure_pa, typed: launcher.cylinder.inflation_pressure_pa),
    row!("cylinder.volume_m3", "m³", Range::open_lo(0.0, 10.0), Launcher, "initial cylinder volume V1",
         raw: cylinder.volume_m3, typed: launcher.cylinder.volume_m3),
    row!("cylinder.piston_area_m2", "m²", Range::open_lo(0.0, 1.0), Launcher, "piston area S",
         raw: cylinder.piston_area_m2, typed: launcher.cylinder.piston_area_m2),
    row!("cylinder.efficiency", "", Range::open_lo(0.0, 1.0), Launcher, "piston efficiency μ",
         raw: cylinder.efficiency, typed: launcher.cylinder.efficiency),
    row!("cylinder.adiabatic_exponent", "", Range::open_lo(1.0, 1.7), Launcher, "adiabatic exponent γ",
         raw: cylinder.adiabatic_exponent, typed: launcher.cylinder.adiabatic_exponent),
    row!("environment.atmospheric_pressure_pa", "Pa", Range::closed(50_000.0, 110_000.0), TrialInput,
         "atmospheric pressure",
         raw: environment.atmospheric_pressure_pa, typed: launcher.cylinder.atmospheric_pressure_pa),
    // The twin holds radians, and a rail tilted below the horizontal as level (angles down to
    // -1° are accepted as a level rail measured with an inclinometer's error).
    Param {
        key: "environment.launch_angle_deg",
        unit: "°",
        range: Range::open_both(-1.0, 90.0),
        kind: Kind::Launcher,
        meaning: "launch angle α (rail above the horizontal)",
        table: None,
        whole: false,
        raw: |r| Some(&r.environment.launch_angle_deg),
        get: |c| c.launcher.launch_angle_rad.to_degrees(),
        set: |c, v| c.launcher.launch_angle_rad = v.max(0.0).to_radians(),
    },
    row!("environment.gravity_mps2", "m/s²", Range::open_lo(0.0, 30.0), Launcher, "gravitational acceleration",
         raw: environment.gravity_mps2, typed: launcher.gravity_mps2),
    row!("rail.stop_position_m", "m", Range::open_lo(0.0, 100.0), Launcher, "release sensor / stop along the rail",
         raw: rail.stop_position_m, typed: launcher.rail_stop_m),
    row!("friction.slider_rail", "", Range::closed(0.0, 0.5), Launcher, "slider–rail friction factor",
         raw: friction.slider_rail, typed: launcher.friction.slider_rail),
    row!("friction.pulley_block", "", Range::closed(0.0, 0.5), Launcher, "moving pulley block friction factor",
         raw: friction.pulley_block, typed: launcher.friction.pulley_block),
    row!("friction.pulley_bearing", "", Range::closed(0.0, 0.2), Launcher, "pulley bearing friction factor",
         raw: friction.pulley_bearing, typed: launcher.friction.pulley_bearing),
    row!("friction.bearing_radius_ratio", "", Range::open_lo(0.0, 1.0), Launcher, "axle radius / pulley radius",
         raw: friction.bearing_radius_ratio, typed: launcher.friction.bearing_radius_ratio),
    row!("plant.moving_mass_kg", "kg", Range::open_lo(0.0, 100.0), Launcher, "piston rod, pulley block and cable",
         raw: plant.moving_mass_kg, typed: launcher.cable.moving_mass_kg),
    row!("plant.drive_stiffness_n_per_m", "N/m", STIFFNESS, Launcher, "piston-side cable stiffness",
         raw: plant.drive_stiffness_n_per_m, typed: launcher.cable.drive_stiffness_n_per_m),
    row!("plant.drive_damping_n_s_per_m", "N·s/m", DAMPING, Launcher, "piston-side cable damping",
         raw: plant.drive_damping_n_s_per_m, typed: launcher.cable.drive_damping_n_s_per_m),
    row!("plant.link_stiffness_n_per_m", "N/m", STIFFNESS, Launcher, "slider-link cable stiffness",
         raw: plant.link_stiffness_n_per_m, typed: launcher.cable.link_stiffness_n_per_m),
    row!("plant.link_damping_n_s_per_m", "N·s/m", DAMPING, Launcher, "slider-link cable damping",
         raw: plant.link_damping_n_s_per_m, typed: launcher.cable.link_damping_n_s_per_m),
    row!("plant.drive_pulleys", count, Range::closed(0.0, 20.0), "pulleys on the piston side",
         raw: plant.drive_pulleys, typed: launcher.cable.drive_pulleys),
    row!("plant.link_pulleys", count, Range::closed(0.0, 20.0), "pulleys on the slider link",
         raw: plant.link_pulleys, typed: launcher.cable.link_pulleys),
    row!("solver.twin_step_s", "s", Range::open_lo(0.0, 0.01), Setting, "twin integration step",
         raw: solver.twin_step_s, typed: solver.twin_step_s),
    row!("solver.plant_step_s", "s", Range::open_lo(0.0, 0.01), Setting, "plant integration step",
         raw: solver.plant_step_s, typed: solver.plant_step_s),
    row!("solver.max_time_s", "s", Range::open_lo(0.0, 60.0), Setting, "longest simulated launch",
         raw: solver.max_time_s, typed: solver.max_time_s),
    row!("bench.release_motion_threshold_m", "m", Range::open_lo(0.0, 1.0), Setting,
         "motion that marks a release (motion detection)",
         raw: bench.release_motion_threshold_m, typed: bench.release_motion_threshold_m),
    row!("bench.encoder_noise_m", "m", Range::open_lo(0.0, 0.01), Setting, "encoder noise σ the estimator assumes",
         raw: bench.encoder_noise_m, typed: bench.encoder_noise_m),
    row!("bench.pre_release_window_s", "s", Range::open_lo(0.0, 10.0), Setting,
         "window before release whose mean pressure is the inflation pressure",
         raw: bench.pre_release_window_s, typed: bench.pre_release_window_s),
    row!("bench.acceleration_settle_s", "s", Range::closed(0.0, 1.0), Setting,
         "time after release before acceleration is compared",
         raw: bench.acceleration_settle_s, typed: bench.acceleration_settle_s),
    row!("monitor.velocity_abs_mps", "m/s", TUBE_ABS, Setting, "velocity tube, absolute part",
         raw: monitor.velocity_abs_mps, typed: bench.monitor.velocity.abs),
    row!("monitor.velocity_rel", "", REL, Setting, "velocity tube, relative part",
         raw: monitor.velocity_rel, typed: bench.monitor.velocity.rel),
    row!("monitor.acceleration_abs_mps2", "m/s²", TUBE_ABS, Setting, "acceleration tube, absolute part",
         raw: monitor.acceleration_abs_mps2, typed: bench.monitor.acceleration.abs),
    row!("monitor.acceleration_rel", "", REL, Setting, "acceleration tube, relative part",
         raw: monitor.acceleration_rel, typed: bench.monitor.acceleration.rel),
    row!("monitor.pressure_abs_pa", "Pa", TUBE_ABS, Setting, "pressure tube, absolute part",
         raw: monitor.pressure_abs_pa, typed: bench.monitor.pressure.abs),
    row!("monitor.pressure_rel", "", REL, Setting, "pressure tube, relative part",
         raw: monitor.pressure_rel, typed: bench.monitor.pressure.rel),
    row!("monitor.mechanical_abs_mps", "m/s", TUBE_ABS, Setting, "upper–lower slider tube, absolute part",
         raw: monitor.mechanical_abs_mps, typed: bench.monitor.mechanical.abs),
    row!("monitor.mechanical_rel", "", REL, Setting, "upper–lower slider tube, relative part",
         raw: monitor.mechanical_rel, typed: bench.monitor.mechanical.rel),
    row!("monitor.uav_accel_abs_mps2", "m/s²", TUBE_ABS, Setting, "UAV IMU tube, absolute part",
         raw: monitor.uav_accel_abs_mps2, typed: bench.monitor.uav_accel.abs),
    row!("monitor.uav_accel_rel", "", REL, Setting, "UAV IMU tube, relative part",
         raw: monitor.uav_accel_rel, typed: bench.monitor.uav_accel.rel),
    row!("monitor.persistence_s", "s", Range::closed(0.0, 1.0), Setting,
         "how long a residual stays outside its tube before a flag",
         raw: monitor.persistence_s, typed: bench.monitor.persistence_s),
    row!("monitor.abort_factor", "", Range::closed(1.0, 100.0), Setting, "tube factor for an abort",
         raw: monitor.abort_factor, typed: bench.monitor.abort_factor),
    // The optional tables: the unit's noise model and the detectors' thresholds derived from it.
    noise_row!("noise.velocity_bias_mps", "m/s", BIAS, "velocity residual: mean on nominal firings",
               raw: velocity_bias_mps, typed: velocity.bias),
    noise_row!("noise.velocity_sigma_mps", "m/s", SIGMA, "velocity residual: σ about its bias",
               raw: velocity_sigma_mps, typed: velocity.sigma),
    noise_row!("noise.velocity_rho1", "", RHO, "velocity residual: lag-1 autocorrelation",
               raw: velocity_rho1, typed: velocity.rho1),
    noise_row!("noise.velocity_n_eff", "", N_EFF, "velocity residual: effective independent samples per firing",
               raw: velocity_n_eff, typed: velocity.n_eff),
    noise_row!("noise.acceleration_bias_mps2", "m/s²", BIAS, "acceleration residual: mean on nominal firings",
               raw: acceleration_bias_mps2, typed: acceleration.bias),
    noise_row!("noise.acceleration_sigma_mps2", "m/s²", SIGMA, "acceleration residual: σ about its bias",
               raw: acceleration_sigma_mps2, typed: acceleration.sigma),
    noise_row!("noise.acceleration_rho1", "", RHO, "acceleration residual: lag-1 autocorrelation",
               raw: acceleration_rho1, typed: acceleration.rho1),
    noise_row!("noise.acceleration_n_eff", "", N_EFF, "acceleration residual: effective independent samples per firing",
               raw: acceleration_n_eff, typed: acceleration.n_eff),
    noise_row!("noise.pressure_bias_pa", "Pa", BIAS, "pressure residual: mean on nominal firings",
               raw: pressure_bias_pa, typed: pressure.bias),
    noise_row!("noise.pressure_sigma_pa", "Pa", SIGMA, "pressure residual: σ about its bias",
               raw: pressure_sigma_pa, typed: pressure.sigma),
    noise_row!("noise.pressure_rho1", "", RHO, "pressure residual: lag-1 autocorrelation",
               raw: pressure_rho1, typed: pressure.rho1),
    noise_row!("noise.pressure_n_eff", "", N_EFF, "pressure residual: effective independent samples per firing",
               raw: pressure_n_eff, typed: pressure.n_eff),
    noise_row!("noise.mechanical_bias_mps", "m/s", BIAS, "mechanical (pressure-fed twin) velocity residual: mean on nominal firings",
               raw: mechanical_bias_mps, typed: mechanical.bias),
    noise_row!("noise.mechanical_sigma_mps", "m/s", SIGMA, "mechanical (pressure-fed twin) velocity residual: σ about its bias",
               raw: mechanical_sigma_mps, typed: mechanical.sigma),
    noise_row!("noise.mechanical_rho1", "", RHO, "mechanical (pressure-fed twin) velocity residual: lag-1 autocorrelation",
               raw: mechanical_rho1, typed: mechanical.rho1),
    noise_row!("noise.mechanical_n_eff", "", N_EFF, "mechanical (pressure-fed twin) velocity residual: effective independent samples per firing",
               raw: mechanical_n_eff, typed: mechanical.n_eff),
    noise_row!("noise.uav_accel_bias_mps2", "m/s²", BIAS, "UAV accelerometer residual: mean on nominal firings",
               raw: uav_accel_bias_mps2, typed: uav_accel.bias),
    noise_row!("noise.uav_accel_sigma_mps2", "m/s²", SIGMA, "UAV accelerometer residual: σ about its bias",
               raw: uav_accel_sigma_mps2, typed: uav_accel.sigma),
    noise_row!("noise.uav_accel_rho1", "", RHO, "UAV accelerometer residual: lag-1 autocorrelation",
               raw: uav_accel_rho1, typed: uav_accel.rho1),
    noise_row!("noise.uav_accel_n_eff", "", N_EFF, "UAV accelerometer residual: effective independent samples per firing",
               raw: uav_accel_n_eff, typed: uav_accel.n_eff),
    noise_row!("noise.launch_velocity_bias_mps", "m/s", BIAS, "launch velocity, measured − twin: mean over the firings",
               raw: launch_velocity_bias_mps, typed: launch_velocity.bias),
    noise_row!("noise.launch_velocity_sigma_mps", "m/s", SIGMA, "launch velocity, measured − twin: σ (bounded, see docs/noise-model.md)",
               raw: launch_velocity_sigma_mps, typed: launch_velocity.sigma),
    noise_row!("noise.launch_velocity_firings", firings, "launch velocity: firings its bias and σ come from",
               raw: launch_velocity_firings, typed: launch_velocity.firings),
    noise_row!("noise.peak_acceleration_bias_mps2", "m/s²", BIAS, "peak acceleration, measured − twin: mean over the firings",
               raw: peak_acceleration_bias_mps2, typed: peak_acceleration.bias),
    noise_row!("noise.peak_acceleration_sigma_mps2", "m/s²", SIGMA, "peak acceleration, measured − twin: σ (bounded, see docs/noise-model.md)",
               raw: peak_acceleration_sigma_mps2, typed: peak_acceleration.sigma),
    noise_row!("noise.peak_acceleration_firings", firings, "peak acceleration: firings its bias and σ come from",
               raw: peak_acceleration_firings, typed: peak_acceleration.firings),
    detect_row!(
        "detect.false_alarm_per_firing",
        "",
        Range::open_both(0.0, 0.5),
        "false flags per nominal firing the thresholds are for",
        raw: false_alarm_per_firing, typed: false_alarm_per_firing
    ),
    detect_row!("detect.velocity_cusum_k", "", CUSUM_K, "velocity CUSUM: reference value k (σ of an effective sample)",
                raw: velocity_cusum_k, typed: cusum_velocity.k),
    detect_row!("detect.velocity_cusum_h", "", CUSUM_H, "velocity CUSUM: decision threshold h (same units)",
                raw: velocity_cusum_h, typed: cusum_velocity.h),
    detect_row!("detect.acceleration_cusum_k", "", CUSUM_K, "acceleration CUSUM: reference value k (σ of an effective sample)",
                raw: acceleration_cusum_k, typed: cusum_acceleration.k),
    detect_row!("detect.acceleration_cusum_h", "", CUSUM_H, "acceleration CUSUM: decision threshold h (same units)",
                raw: acceleration_cusum_h, typed: cusum_acceleration.h),
    detect_row!("detect.pressure_cusum_k", "", CUSUM_K, "pressure CUSUM: reference value k (σ of an effective sample)",
                raw: pressure_cusum_k, typed: cusum_pressure.k),
    detect_row!("detect.pressure_cusum_h", "", CUSUM_H, "pressure CUSUM: decision threshold h (same units)",
                raw: pressure_cusum_h, typed: cusum_pressure.h),
    detect_row!("detect.mechanical_cusum_k", "", CUSUM_K, "mechanical CUSUM: reference value k (σ of an effective sample)",
                raw: mechanical_cusum_k, typed: cusum_mechanical.k),
    detect_row!("detect.mechanical_cusum_h", "", CUSUM_H, "mechanical CUSUM: decision threshold h (same units)",
                raw: mechanical_cusum_h, typed: cusum_mechanical.h),
    detect_row!("detect.uav_accel_cusum_k", "", CUSUM_K, "UAV accelerometer CUSUM: reference value k (σ of an effective sample)",
                raw: uav_accel_cusum_k, typed: cusum_uav_accel.k),
    detect_row!("detect.uav_accel_cusum_h", "", CUSUM_H, "UAV accelerometer CUSUM: decision threshold h (same units)",
                raw: uav_accel_cusum_h, typed: cusum_uav_accel.h),
    // Derived from few firings it is large (three firings, P = 1e-4: 327): no upper bound
    // short of what a figure's z could never reach.
    detect_row!(
        "detect.end_z",
        "",
        Range::open_lo(0.0, 1e6),
        "end-of-firing tests: |z| above this flags a figure",
        raw: end_z, typed: end_z
    ),
    Param {
        key: "detect.signature_z",
        unit: "",
        range: Range::open_lo(0.0, 100.0),
        kind: Kind::Setting,
        meaning: "signature tests: a fault's fitted amplitude beyond this many standard errors flags it",
        table: Some("detect"),
        whole: false,
        raw: |r| r.detect.as_ref().and_then(|d| d.get_ref().signature_z.as_ref()),
        get: |c| c.bench.detect.as_ref().map_or(f64::NAN, |d| d.signature_z),
        set: |c, v| {
            if let Some(d) = c.bench.detect.as_mut() {
                d.signature_z = v;
            }
        },
    },
];
