//! Design studies (the paper's Sect. 4): sweeps of the design variables and the optimisation of
//! the launcher, on either model. Pure: configs in, metrics out; the CLI draws and writes.
//!
//! **Variables.** The paper's design variables (Table 3) have short names — `V` (cylinder volume,
//! m³), `S` (piston area, m²), `P0` (inflation pressure, Pa gauge), `alpha` (launch angle, degrees,
//! as the config has it) and `u` (the mass ratio of lower to upper slider at a fixed total slider
//! mass) — and any numeric key of the config's table (`friction.slider_rail`, `uav.mass_kg`, …;
//! [`config::PARAMS`]) can be varied too. A value is set on the typed config through
//! [`BenchConfig::with`], checked against the key's row, so a value a config would refuse is
//! refused here with the same range.
//!
//! **Optimisation** (paper Eqs. 7–9): minimise the maximum acceleration of the UAV subject to the
//! launch velocity staying in [27, 27.2] m/s, the variables within Table 3's ranges. argmin's
//! Nelder–Mead on the variables scaled to [0, 1] by those ranges, with exact (L1) penalties for
//! the velocity window and the box, so the optimum of the penalised cost is feasible once the
//! weight exceeds the constraint's multiplier (about 2 a / v ≈ 13 m/s² per m/s here; we use
//! 1000). Several starts run in parallel; the best feasible one wins.
//!
//! **The wedge** (`wedge = true`): the profile is the real freedom of a wedge launcher. It is
//! designed backwards from a target acceleration along the rail (the calibration's
//! [`calibrate::profile_for`](super::calibrate::profile_for)) and the target's five shape
//! parameters join the search. The physical bound: reaching v over a launch distance d needs a
//! peak of at least v²/(2d). Held fixed while the wedge is free: the launch distance may not
//! exceed the reference's, nor may the piston stroke (the wedge's height at release, which the
//! cylinder's rod length fixes); the pressure and volume stay within Table 3.
//!
//! This module holds the variables and [`configure`]; `sweep` the grid, `optimize` the
//! optimiser. Their items are re-exported here.

mod optimize;
mod sweep;

pub use optimize::{config_text, optimize, Design, OptimizeSpec, Optimum, WedgeBound, WEDGE_KNOT_SPACING_M};
pub use sweep::{sweep, Axis, Sweep, SweepPoint, MAX_SWEEP_POINTS};

use crate::config::{self, BenchConfig, ConfigError};
use crate::model::ModelError;
use std::fmt;

/// A design variable: one of Table 3's, or any numeric config key.
#[derive(Debug, Clone, PartialEq)]
pub enum Variable {
    /// `V`: initial cylinder volume, m³ (`cylinder.volume_m3`).
    Volume,
    /// `S`: piston area, m² (`cylinder.piston_area_m2`).
    PistonArea,
    /// `P0`: inflation pressure, Pa gauge (`cylinder.inflation_pressure_pa`).
    InflationPressure,
    /// `alpha`: launch angle, degrees (`environment.launch_angle_deg`).
    LaunchAngle,
    /// `u`: lower over upper slider mass, their sum held at the config's.
    MassRatio,
    /// Any numeric config key, dotted.
    Key(String),
}

/// The keys `u` sets: the two slider masses, their sum held.
const MASS_RATIO_KEYS: [&str; 2] = ["sliders.upper_mass_kg", "sliders.lower_mass_kg"];

/// What the short names mean (for `--help` and errors).
pub const VARIABLE_HELP: &str = "V (cylinder volume, m³), S (piston area, m²), P0 (inflation pressure, Pa gauge), \
alpha (launch angle, °), u (lower/upper slider mass ratio, total slider mass fixed), or any numeric config key \
such as friction.slider_rail";

#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("{0}")]
    Spec(String),
    #[error("{assignment}: {source}")]
    Config {
        assignment: String,
        #[source]
        source: ConfigError,
    },
    #[error("the {model} model does not launch with the base config: {source}")]
    Base {
        model: &'static str,
        #[source]
        source: ModelError,
    },
    #[error("optimiser failed: {0}")]
    Optimiser(String),
}

impl Variable {
    pub fn parse(name: &str) -> Result<Variable, StudyError> {
        Ok(match name.trim() {
            "V" => Variable::Volume,
            "S" => Variable::PistonArea,
            "P0" => Variable::InflationPressure,
            "alpha" => Variable::LaunchAngle,
            "u" => Variable::MassRatio,
            k if config::param(k).is_some() => Variable::Key(k.to_string()),
            other => {
                let keys: Vec<&str> = config::PARAMS.iter().map(|p| p.key).collect();
                return Err(StudyError::Spec(format!(
                    "unknown design variable `{other}`: use {VARIABLE_HELP}; the config's numeric keys are {}",
                    keys.join(", ")
                )));
            }
        })
    }

    /// The short name (or the key).
    pub fn name(&self) -> &str {
        match self {
            Variable::Volume => "V",
            Variable::PistonArea => "S",
            Variable::InflationPressure => "P0",
            Variable::LaunchAngle => "alpha",
            Variable::MassRatio => "u",
            Variable::Key(k) => k,
        }
    }

    /// A label with the unit, for tables and plot axes.
    pub fn label(&self) -> String {
        match self {
            Variable::Volume => "V [m³]".into(),
            Variable::PistonArea => "S [m²]".into(),
            Variable::InflationPressure => "P0 [Pa]".into(),
            Variable::LaunchAngle => "alpha [°]".into(),
            Variable::MassRatio => "u [-]".into(),
            Variable::Key(k) => match config::param(k) {
                Some(p) if !p.unit.is_empty() => format!("{k} [{}]", p.unit),
                _ => k.clone(),
            },
        }
    }

    /// Table 3's range, in the variable's units (None for other keys).
    pub fn table3_range(&self) -> Option<(f64, f64)> {
        match self {
            Variable::Volume => Some((33.5e-3, 100.6e-3)),
            Variable::PistonArea => Some((3.2e-2, 7.2e-2)),
            Variable::InflationPressure => Some((0.22e6, 0.581e6)),
            Variable::LaunchAngle => Some((20.0, 30.0)),
            Variable::MassRatio => Some((0.3, 0.6)),
            Variable::Key(_) => None,
        }
    }

    fn key(&self) -> Option<&str> {
        match self {
            Variable::Volume => Some("cylinder.volume_m3"),
            Variable::PistonArea => Some("cylinder.piston_area_m2"),
            Variable::InflationPressure => Some("cylinder.inflation_pressure_pa"),
            Variable::LaunchAngle => Some("environment.launch_angle_deg"),
            Variable::MassRatio => None,
            Variable::Key(k) => Some(k),
        }
    }

    /// The variable's value in `cfg`.
    pub fn value(&self, cfg: &BenchConfig) -> Result<f64, StudyError> {
        let l = &cfg.launcher;
        Ok(match self {
            Variable::Volume => l.cylinder.volume_m3,
            Variable::PistonArea => l.cylinder.piston_area_m2,
            Variable::InflationPressure => l.cylinder.inflation_pressure_pa,
            Variable::LaunchAngle => l.launch_angle_rad.to_degrees(),
            Variable::MassRatio => l.lower_slider_mass_kg / l.upper_slider_mass_kg,
            Variable::Key(k) => cfg
                .value(k)
                .ok_or_else(|| StudyError::Spec(format!("{k}: not a numeric key of a bench config")))?,
        })
    }

    /// The config keys and values that set the variable to `value` on `base`.
    fn changes(&self, value: f64, base: &BenchConfig, out: &mut Vec<(&'static str, f64)>) -> Result<(), StudyError> {
        match self.key() {
            Some(_) => out.extend(self.keys()?.into_iter().map(|k| (k, value))),
            None => {
                let l = &base.launcher;
                let total = l.upper_slider_mass_kg + l.lower_slider_mass_kg;
                let [upper, lower] = MASS_RATIO_KEYS;
                out.push((upper, total / (1.0 + value)));
                out.push((lower, total * value / (1.0 + value)));
            }
        }
        Ok(())
    }

    /// The config keys the variable sets.
    pub fn keys(&self) -> Result<Vec<&'static str>, StudyError> {
        match self.key() {
            Some(k) => config::param(k)
                .map(|p| vec![p.key])
                .ok_or_else(|| StudyError::Spec(format!("{k}: not a numeric key of a bench config"))),
            None => Ok(MASS_RATIO_KEYS.to_vec()),
        }
    }
}

impl fmt::Display for Variable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// `base` with the variables set to the given values, validated like any config.
pub fn configure(base: &BenchConfig, assignments: &[(&Variable, f64)]) -> Result<BenchConfig, StudyError> {
    let mut changes = Vec::with_capacity(assignments.len() + 1);
    for (var, value) in assignments {
        if !value.is_finite() {
            return Err(StudyError::Spec(format!("{var}={value}: not a finite number")));
        }
        var.changes(*value, base, &mut changes)?;
    }
    base.with(&changes).map_err(|source| StudyError::Config {
        assignment: assignments
            .iter()
            .map(|(v, x)| format!("{v}={x}"))
            .collect::<Vec<_>>()
            .join(", "),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_ratio_keeps_total_slider_mass() {
        let base = config::reference();
        let cfg = configure(&base, &[(&Variable::MassRatio, 0.4)]).unwrap();
        let l = &cfg.launcher;
        let total = base.launcher.upper_slider_mass_kg + base.launcher.lower_slider_mass_kg;
        assert!((l.upper_slider_mass_kg + l.lower_slider_mass_kg - total).abs() < 1e-12);
        assert!((Variable::MassRatio.value(&cfg).unwrap() - 0.4).abs() < 1e-12);
    }

    #[test]
    fn refused_values_name_the_field() {
        let base = config::reference();
        let e = configure(&base, &[(&Variable::Volume, -1.0)]).unwrap_err().to_string();
        assert!(e.contains("V=-1") && e.contains("cylinder.volume_m3"), "{e}");
        let e = Variable::parse("cylinder.nope").unwrap_err().to_string();
        assert!(e.contains("cylinder.nope") && e.contains("cylinder.volume_m3"), "{e}");
    }

    #[test]
    fn key_values_read_from_the_typed_config() {
        let base = config::reference();
        let v = Variable::Key("friction.pulley_block".into()).value(&base).unwrap();
        assert_eq!(v, 0.05);
        assert!(
            Variable::parse("wedge.x_m").is_err(),
            "an array is not a design variable"
        );
    }
}
