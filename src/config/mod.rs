//! Bench configuration: TOML on disk → raw serde structs (with source spans) → validated,
//! typed settings. Every error names the file, the line and the field, and says what is allowed
//! (the ripgrep pattern: parse raw, validate into typed settings in one place).
//!
//! `--set section.key=VALUE` overrides are applied to the document before it is parsed; an error
//! in an overridden value names the `--set` argument instead of a line.
//!
//! `raw` holds the file's shape, `check` the ranges and error locations, `overrides` the `--set`
//! layer; this module validates raw into typed settings.

mod bus;
mod check;
mod overrides;
mod raw;

pub use bus::DbcLoader;
pub use check::Location;
pub(crate) use check::{closed, error_field, open_lo, Ctx};
pub use overrides::Override;
pub(crate) use raw::Num;

use crate::bench::monitor::{MonitorSettings, Tube};
use crate::bench::settings::{BenchSettings, ReleaseDetection};
use crate::model::{CableSystem, Friction, GasCylinder, Launcher, Solver, WedgeProfile};
use check::open_both;
use overrides::apply_overrides;
use raw::{RawBench, RawConfig, RawMonitor};

/// A validated bench config.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchConfig {
    pub launcher: Launcher,
    pub solver: Solver,
    pub bench: BenchSettings,
    /// The bus: the launcher's DBC and which of its signals the bench reads.
    pub bus: crate::protocol::map::BusMap,
    /// The TOML text the config was built from (after overrides), for recordings and hashes.
    pub text: String,
    /// Where it came from (a path, or a name for built-in configs).
    pub origin: String,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read the bench config: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{location}: {field}: {message}")]
    Invalid {
        location: Location,
        field: String,
        message: String,
    },
}

impl ConfigError {
    /// The field the error is about (dotted path), if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { field, .. } => Some(field),
            ConfigError::Io { .. } => None,
        }
    }
}

/// The built-in reference launcher (the paper's), as shipped in `bench-configs/reference.toml`.
pub const REFERENCE_TOML: &str = include_str!("../../bench-configs/reference.toml");

pub fn reference() -> BenchConfig {
    parse("bench-configs/reference.toml", REFERENCE_TOML, &[]).expect("the built-in reference config is valid")
}

/// Validates config text; `origin` names it in errors.
pub fn parse(origin: &str, text: &str, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    parse_with(origin, text, overrides, None)
}

/// [`parse`], with the shell's reader for a `[bus] dbc` file (`loader`).
pub fn parse_with(
    origin: &str,
    text: &str,
    overrides: &[Override],
    loader: Option<DbcLoader<'_>>,
) -> Result<BenchConfig, ConfigError> {
    let text = apply_overrides(origin, text, overrides)?;
    let ctx = Ctx {
        origin,
        text: &text,
        overrides,
    };
    let raw: RawConfig = toml::from_str(&text).map_err(|e| {
        let field = check::error_field(&text, e.span(), e.message());
        ctx.err(&field, e.span().as_ref(), e.message().trim().to_string())
    })?;
    let launcher = validate(&ctx, &raw)?;
    let s = &raw.solver;
    let solver = Solver {
        twin_step_s: ctx.num(&s.twin_step_s, "solver.twin_step_s", open_lo(0.0, 0.01, "s"))?,
        plant_step_s: ctx.num(&s.plant_step_s, "solver.plant_step_s", open_lo(0.0, 0.01, "s"))?,
        max_time_s: ctx.num(&s.max_time_s, "solver.max_time_s", open_lo(0.0, 60.0, "s"))?,
    };
    let mut bench = validate_bench(&ctx, &raw.bench, &raw.monitor)?;
    let bus = bus::resolve(
        &ctx,
        raw.bus.as_ref(),
        raw.signals.as_ref(),
        raw.outputs.as_ref(),
        loader,
    )?;
    if bus.binding(crate::protocol::map::Role::LauncherState).is_none() {
        // Without a state signal there is no state to release on (the README says so).
        bench.release_detection = ReleaseDetection::Motion;
    }
    Ok(BenchConfig {
        launcher,
        solver,
        bench,
        bus,
        origin: origin.to_string(),
        text,
    })
}

fn validate(ctx: &Ctx<'_>, raw: &RawConfig) -> Result<Launcher, ConfigError> {
    let mass = open_lo(0.0, 1000.0, "kg");
    let c = &raw.cylinder;
    let e = &raw.environment;
    let cylinder = GasCylinder {
        inflation_pressure_pa: ctx.num(
            &c.inflation_pressure_pa,
            "cylinder.inflation_pressure_pa",
            closed(0.0, 2.0e6, "Pa (gauge)"),
        )?,
        atmospheric_pressure_pa: ctx.num(
            &e.atmospheric_pressure_pa,
            "environment.atmospheric_pressure_pa",
            closed(50_000.0, 110_000.0, "Pa"),
        )?,
        volume_m3: ctx.num(&c.volume_m3, "cylinder.volume_m3", open_lo(0.0, 10.0, "m³"))?,
        piston_area_m2: ctx.num(&c.piston_area_m2, "cylinder.piston_area_m2", open_lo(0.0, 1.0, "m²"))?,
        efficiency: ctx.num(&c.efficiency, "cylinder.efficiency", open_lo(0.0, 1.0, ""))?,
        adiabatic_exponent: ctx.num(
            &c.adiabatic_exponent,
            "cylinder.adiabatic_exponent",
            open_lo(1.0, 1.7, ""),
        )?,
    };
    let w = &raw.wedge;
    let wedge = WedgeProfile::new(w.x_m.get_ref(), w.slope.get_ref()).map_err(|err| {
        use crate::model::wedge::ProfileError as P;
        let (field, span) = match &err {
            P::NotIncreasing { index, .. } => (format!("wedge.x_m[{index}]"), w.x_m.span()),
            P::NotFromZero(_) => ("wedge.x_m[0]".to_string(), w.x_m.span()),
            P::BadSlope { index, .. } => (format!("wedge.slope[{index}]"), w.slope.span()),
            P::TooFewKnots(_) => ("wedge.x_m".to_string(), w.x_m.span()),
            P::LengthMismatch { .. } => ("wedge.slope".to_string(), w.slope.span()),
        };
        ctx.err(&field, Some(&span), err.to_string())
    })?;
    let f = &raw.friction;
    let friction = Friction {
        slider_rail: ctx.num(&f.slider_rail, "friction.slider_rail", closed(0.0, 0.5, ""))?,
        pulley_block: ctx.num(&f.pulley_block, "friction.pulley_block", closed(0.0, 0.5, ""))?,
        pulley_bearing: ctx.num(&f.pulley_bearing, "friction.pulley_bearing", closed(0.0, 0.2, ""))?,
        bearing_radius_ratio: ctx.num(
            &f.bearing_radius_ratio,
            "friction.bearing_radius_ratio",
            open_lo(0.0, 1.0, ""),
        )?,
    };
    let p = &raw.plant;
    let stiffness = open_lo(0.0, 1.0e10, "N/m");
    let damping = closed(0.0, 1.0e7, "N·s/m");
    let cable = CableSystem {
        moving_mass_kg: ctx.num(&p.moving_mass_kg, "plant.moving_mass_kg", open_lo(0.0, 100.0, "kg"))?,
        drive_stiffness_n_per_m: ctx.num(&p.drive_stiffness_n_per_m, "plant.drive_stiffness_n_per_m", stiffness)?,
        drive_damping_n_s_per_m: ctx.num(&p.drive_damping_n_s_per_m, "plant.drive_damping_n_s_per_m", damping)?,
        link_stiffness_n_per_m: ctx.num(&p.link_stiffness_n_per_m, "plant.link_stiffness_n_per_m", stiffness)?,
        link_damping_n_s_per_m: ctx.num(&p.link_damping_n_s_per_m, "plant.link_damping_n_s_per_m", damping)?,
        drive_pulleys: ctx.count(&p.drive_pulleys, "plant.drive_pulleys", 20)?,
        link_pulleys: ctx.count(&p.link_pulleys, "plant.link_pulleys", 20)?,
    };
    Ok(Launcher {
        uav_mass_kg: ctx.num(&raw.uav.mass_kg, "uav.mass_kg", mass)?,
        upper_slider_mass_kg: ctx.num(&raw.sliders.upper_mass_kg, "sliders.upper_mass_kg", mass)?,
        lower_slider_mass_kg: ctx.num(&raw.sliders.lower_mass_kg, "sliders.lower_mass_kg", mass)?,
        cylinder,
        launch_angle_rad: ctx
            .num(
                &e.launch_angle_deg,
                "environment.launch_angle_deg",
                open_both(-1.0, 90.0, "°"),
            )?
            .max(0.0)
            .to_radians(),
        gravity_mps2: ctx.num(&e.gravity_mps2, "environment.gravity_mps2", open_lo(0.0, 30.0, "m/s²"))?,
        wedge,
        friction,
        cable,
        rail_stop_m: ctx.num(
            &raw.rail.stop_position_m,
            "rail.stop_position_m",
            open_lo(0.0, 100.0, "m"),
        )?,
        twin_friction: raw.twin.friction,
    })
}

fn validate_bench(ctx: &Ctx<'_>, b: &RawBench, m: &RawMonitor) -> Result<BenchSettings, ConfigError> {
    let release_detection = match b.release_detection.get_ref().as_str() {
        "state" => ReleaseDetection::State,
        "motion" => ReleaseDetection::Motion,
        other => {
            return Err(ctx.err(
                "bench.release_detection",
                Some(&b.release_detection.span()),
                format!(
                    "`{other}`: allowed are \"state\" (LAUNCHER_STATE → firing) and \"motion\" (first encoder motion)"
                ),
            ))
        }
    };
    let rel = closed(0.0, 1.0, "");
    let tube =
        |abs: &Num, abs_field: &str, r: &Num, rel_field: &str, unit: &'static str| -> Result<Tube, ConfigError> {
            Ok(Tube {
                abs: ctx.num(abs, abs_field, closed(0.0, 1.0e7, unit))?,
                rel: ctx.num(r, rel_field, rel)?,
            })
        };
    let monitor = MonitorSettings {
        velocity: tube(
            &m.velocity_abs_mps,
            "monitor.velocity_abs_mps",
            &m.velocity_rel,
            "monitor.velocity_rel",
            "m/s",
        )?,
        acceleration: tube(
            &m.acceleration_abs_mps2,
            "monitor.acceleration_abs_mps2",
            &m.acceleration_rel,
            "monitor.acceleration_rel",
            "m/s²",
        )?,
        pressure: tube(
            &m.pressure_abs_pa,
            "monitor.pressure_abs_pa",
            &m.pressure_rel,
            "monitor.pressure_rel",
            "Pa",
        )?,
        mechanical: tube(
            &m.mechanical_abs_mps,
            "monitor.mechanical_abs_mps",
            &m.mechanical_rel,
            "monitor.mechanical_rel",
            "m/s",
        )?,
        uav_accel: tube(
            &m.uav_accel_abs_mps2,
            "monitor.uav_accel_abs_mps2",
            &m.uav_accel_rel,
            "monitor.uav_accel_rel",
            "m/s²",
        )?,
        persistence_s: ctx.num(&m.persistence_s, "monitor.persistence_s", closed(0.0, 1.0, "s"))?,
        abort_factor: ctx.num(&m.abort_factor, "monitor.abort_factor", closed(1.0, 100.0, ""))?,
    };
    Ok(BenchSettings {
        release_detection,
        release_motion_threshold_m: ctx.num(
            &b.release_motion_threshold_m,
            "bench.release_motion_threshold_m",
            open_lo(0.0, 1.0, "m"),
        )?,
        encoder_noise_m: ctx.num(&b.encoder_noise_m, "bench.encoder_noise_m", open_lo(0.0, 0.01, "m"))?,
        pre_release_window_s: ctx.num(
            &b.pre_release_window_s,
            "bench.pre_release_window_s",
            open_lo(0.0, 10.0, "s"),
        )?,
        acceleration_settle_s: ctx.num(
            &b.acceleration_settle_s,
            "bench.acceleration_settle_s",
            closed(0.0, 1.0, "s"),
        )?,
        trial_timeout_s: crate::bench::settings::DEFAULT_TRIAL_TIMEOUT_S,
        monitor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn replace(key_line: &str, new_line: &str) -> String {
        assert!(REFERENCE_TOML.contains(key_line), "reference lacks {key_line}");
        REFERENCE_TOML.replacen(key_line, new_line, 1)
    }

    fn line_of(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    fn invalid(text: &str) -> (String, String) {
        let e = parse("bench.toml", text, &[]).unwrap_err();
        (e.field().unwrap_or("").to_string(), e.to_string())
    }

    #[test]
    fn the_reference_maps_the_built_in_contract_and_a_config_without_a_map_does_too() {
        use crate::protocol::{ids, map::Role};
        let contract = reference().bus;
        assert_eq!(contract.dbc_origin, crate::protocol::DBC_PATH);
        for (role, id) in [
            (Role::LauncherState, ids::LAUNCHER_STATE),
            (Role::Pressure, ids::CYL_PRESSURE),
            (Role::AmbientPressure, ids::AMBIENT),
            (Role::UpperPosition, ids::UPPER_ENCODER),
            (Role::LowerPosition, ids::LOWER_ENCODER),
            (Role::UavAcceleration, ids::UAV_ACCEL),
        ] {
            assert_eq!(contract.message_of(role).map(|m| m.id), Some(id), "{role:?}");
        }
        let start = REFERENCE_TOML.find("\n[bus]").unwrap();
        let bare = parse("bare.toml", &REFERENCE_TOML[..start], &[]).unwrap();
        assert_eq!(bare.bus, contract);
    }

    #[test]
    fn reference_is_valid() {
        let c = reference();
        assert_eq!(c.launcher.uav_mass_kg, 20.0);
        assert_eq!(c.launcher.cylinder.inflation_pressure_pa, 531_000.0);
    }

    #[test]
    fn negative_mass_names_file_line_field_and_range() {
        let text = replace("mass_kg = 20.0", "mass_kg = -20.0");
        let (field, msg) = invalid(&text);
        assert_eq!(field, "uav.mass_kg");
        let line = line_of(&text, "mass_kg = -20.0");
        assert_eq!(
            msg,
            format!("bench.toml:{line}: uav.mass_kg: -20 is out of range: allowed is (0, 1000] kg")
        );
    }

    #[test]
    fn pressure_out_of_range() {
        let text = replace("inflation_pressure_pa = 531000.0", "inflation_pressure_pa = 5.31e7");
        let (field, msg) = invalid(&text);
        assert_eq!(field, "cylinder.inflation_pressure_pa");
        assert!(
            msg.contains(&format!("bench.toml:{}:", line_of(&text, "5.31e7"))),
            "{msg}"
        );
        assert!(msg.contains("allowed is [0, 2000000] Pa (gauge)"), "{msg}");
    }

    #[test]
    fn non_monotonic_knots() {
        let text = replace("x_m = [0.0, 0.25,", "x_m = [0.0, 0.0,");
        let (field, msg) = invalid(&text);
        assert_eq!(field, "wedge.x_m[1]");
        assert!(msg.contains("must increase strictly"), "{msg}");
        assert!(
            msg.starts_with(&format!("bench.toml:{}:", line_of(&text, "x_m = [0.0, 0.0,"))),
            "{msg}"
        );
    }

    #[test]
    fn unknown_key_is_refused_with_its_line() {
        let text = replace("efficiency = ", "efficency = 0.9\nefficiency = ");
        let (field, msg) = invalid(&text);
        assert_eq!(field, "cylinder.efficency");
        assert!(
            msg.starts_with(&format!("bench.toml:{}:", line_of(&text, "efficency = 0.9"))),
            "{msg}"
        );
        assert!(msg.contains("unknown field `efficency`"), "{msg}");
    }

    #[test]
    fn override_replaces_a_value_and_errors_name_it() {
        let o: Override = "cylinder.inflation_pressure_pa=450000".parse().unwrap();
        let c = parse("bench.toml", REFERENCE_TOML, &[o]).unwrap();
        assert_eq!(c.launcher.cylinder.inflation_pressure_pa, 450_000.0);
        let bad: Override = "uav.mass_kg=-1".parse().unwrap();
        let e = parse("bench.toml", REFERENCE_TOML, &[bad]).unwrap_err().to_string();
        assert_eq!(
            e,
            "--set uav.mass_kg=-1: uav.mass_kg: -1 is out of range: allowed is (0, 1000] kg"
        );
        let missing: Override = "uav.colour=1".parse().unwrap();
        let e = parse("bench.toml", REFERENCE_TOML, &[missing]).unwrap_err().to_string();
        assert!(e.contains("no key `uav.colour`"), "{e}");
        assert!("novalue".parse::<Override>().is_err());
    }

    #[test]
    fn a_missing_table_or_key_is_named_not_the_first_line() {
        let no_uav: String = REFERENCE_TOML
            .lines()
            .filter(|l| !l.starts_with("[uav]") && !l.starts_with("mass_kg"))
            .map(|l| format!("{l}\n"))
            .collect();
        let e = parse("bench.toml", &no_uav, &[]).unwrap_err();
        assert_eq!(e.field(), Some("uav"), "{e}");
        assert!(!e.to_string().contains("The reference launcher"), "{e}");
        let no_mass = REFERENCE_TOML.replace("mass_kg = 20.0\n", "");
        let e = parse("bench.toml", &no_mass, &[]).unwrap_err();
        assert_eq!(e.field(), Some("uav.mass_kg"), "{e}");
    }

    #[test]
    fn a_string_override_needs_no_toml_quotes() {
        let bare: Override = "bench.release_detection=motion".parse().unwrap();
        let c = parse("bench.toml", REFERENCE_TOML, &[bare]).unwrap();
        assert_eq!(c.bench.release_detection, ReleaseDetection::Motion);
        let quoted: Override = "bench.release_detection=\"motion\"".parse().unwrap();
        assert_eq!(parse("bench.toml", REFERENCE_TOML, &[quoted]).unwrap(), c);
        // A number's slot still wants a number.
        let word: Override = "uav.mass_kg=heavy".parse().unwrap();
        let e = parse("bench.toml", REFERENCE_TOML, &[word]).unwrap_err().to_string();
        assert!(e.contains("is not a TOML value"), "{e}");
    }

    #[test]
    fn overrides_keep_line_numbers() {
        let o: Override = "cylinder.volume_m3=0.07".parse().unwrap();
        let text = replace("mass_kg = 20.0", "mass_kg = -1.0");
        let e = parse("bench.toml", &text, &[o]).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("bench.toml:{}:", line_of(&text, "mass_kg = -1.0"))),
            "{e}"
        );
    }
}
