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
    raw: fn(&RawConfig) -> &Num,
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
            .finish()
    }
}

impl Param {
    /// The value in a typed config, in the key's own unit (degrees for the launch angle).
    pub fn get(&self, cfg: &BenchConfig) -> f64 {
        (self.get)(cfg)
    }

    /// The range with its unit, as messages say it: `(0, 1000] kg`.
    pub fn allowed(&self) -> String {
        let whole = if self.kind == Kind::Count {
            " (a whole number)"
        } else {
            ""
        };
        let allowed = super::Allowed {
            range: self.range,
            unit: self.unit,
        };
        format!("{allowed}{whole}")
    }

    /// Why `v` is not allowed here, if it is not.
    pub fn refuses(&self, v: f64) -> Option<String> {
        if !self.range.contains(v) || (self.kind == Kind::Count && v.fract() != 0.0) {
            Some(format!("{v} is out of range: allowed is {}", self.allowed()))
        } else {
            None
        }
    }

    pub(super) fn raw<'r>(&self, raw: &'r RawConfig) -> &'r Num {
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
            raw: |r| &r.$($r).+,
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
            raw: |r| &r.$($r).+,
            get: |c| f64::from(c.$($t).+),
            set: |c, v| c.$($t).+ = v as u32,
        }
    };
}

const MASS: Range = Range::open_lo(0.0, 1000.0);
const STIFFNESS: Range = Range::open_lo(0.0, 1.0e10);
const DAMPING: Range = Range::closed(0.0, 1.0e7);
const REL: Range = Range::closed(0.0, 1.0);
const TUBE_ABS: Range = Range::closed(0.0, 1.0e7);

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
        raw: |r| &r.environment.launch_angle_deg,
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
];
