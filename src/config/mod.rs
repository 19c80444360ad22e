//! Bench configuration: TOML on disk → raw serde structs (with source spans) → validated,
//! typed settings. Every error names the file, the line and the field, and says what is allowed
//! (the ripgrep pattern: parse raw, validate into typed settings in one place).
//!
//! `--set section.key=VALUE` overrides are applied to the document before it is parsed; an error
//! in an overridden value names the `--set` argument instead of a line.
//!
//! `raw` holds the file's shape, `params` the table of every numeric key, `check` the error
//! locations, `overrides` the `--set` layer, `write` the one config writer; this module validates
//! raw into typed settings through the table.

mod bus;
mod check;
mod overrides;
pub mod params;
mod raw;
pub mod unit;
mod write;

pub use bus::DbcLoader;
pub use check::Location;
pub(crate) use check::{toml_error, Allowed, Ctx};
pub use overrides::Override;
pub(crate) use raw::Num;

use crate::bench::detect::{DetectorSettings, DEFAULT_FALSE_ALARM_PER_FIRING};
use crate::bench::monitor::{MonitorSettings, Tube};
use crate::bench::noise::{ChannelNoise, FigureNoise, NoiseModel, ResidualProfile, PROFILE_BINS};
use crate::bench::settings::{BenchSettings, ReleaseDetection};
use crate::model::{CableSystem, Friction, GasCylinder, Launcher, Solver, WedgeProfile};
use overrides::apply_overrides;
pub use params::{param, Kind, Param, Range, PARAMS};
use raw::{RawBench, RawConfig};
pub use unit::Unit;
pub use write::{dbc_path, round, with_dbc_path, write_text, write_text_and_tables, TableNotes, Written};

/// A validated bench config.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchConfig {
    pub launcher: Launcher,
    pub solver: Solver,
    pub bench: BenchSettings,
    /// The bus: the launcher's DBC and which of its signals the bench reads.
    pub bus: crate::protocol::map::BusMap,
    /// The TOML text the config was built from (after overrides), for recordings and hashes;
    /// [`BenchConfig::with`] keeps it as it is, and [`write_text`] writes typed values into it.
    pub text: String,
    /// Where it came from (a path, or a name for built-in configs).
    pub origin: String,
    /// The unit under test, when the config is one unit's (`[unit]`).
    pub unit: Option<Unit>,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A file that could not be read as the `what` it should be (a bench config, a plan).
    #[error("{path}: cannot read the {what}: {source}")]
    Io {
        path: String,
        what: &'static str,
        source: std::io::Error,
    },
    #[error("{location}: {}{message}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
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

/// `[unit]`: each text an identity ([`unit::identity_refused`]), named by its line.
fn unit(ctx: &Ctx, raw: Option<&raw::RawUnit>) -> Result<Option<Unit>, ConfigError> {
    let Some(raw) = raw else { return Ok(None) };
    let text = |field: &str, v: &toml::Spanned<String>| -> Result<String, ConfigError> {
        match unit::identity_refused(v.get_ref()) {
            Some(why) => Err(ctx.err(field, Some(&v.span()), format!("a unit's {} {why}", &field[5..]))),
            None => Ok(v.get_ref().clone()),
        }
    };
    Ok(Some(Unit {
        serial: text("unit.serial", &raw.serial)?,
        part_number: raw
            .part_number
            .as_ref()
            .map(|v| text("unit.part_number", v))
            .transpose()?,
        revision: raw.revision.as_ref().map(|v| text("unit.revision", v)).transpose()?,
    }))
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
    let raw: RawConfig = toml::from_str(&text).map_err(|e| check::toml_error(&ctx, "bench config", &e))?;
    let mut cfg = BenchConfig {
        launcher: Launcher {
            wedge: wedge(&ctx, &raw)?,
            twin_friction: raw.twin.friction,
            ..blank_launcher()
        },
        solver: Solver {
            twin_step_s: f64::NAN,
            plant_step_s: f64::NAN,
            max_time_s: f64::NAN,
        },
        bench: blank_bench(release_detection(&ctx, &raw.bench)?),
        bus: bus::resolve(
            &ctx,
            raw.bus.as_ref(),
            raw.signals.as_ref(),
            raw.outputs.as_ref(),
            loader,
        )?,
        origin: origin.to_string(),
        text: String::new(),
        unit: unit(&ctx, raw.unit.as_ref())?,
    };
    // The optional tables: present in the typed config when the file has them (their numbers
    // set below like every other); a `[detect]` alone is refused, as its thresholds are in units
    // of the noise model's σ.
    if let (Some(d), None) = (&raw.detect, &raw.noise) {
        return Err(ctx.err(
            "detect",
            Some(&d.span()),
            "a [detect] table needs the [noise] table it was derived from: the detectors normalise each residual \
             by the unit's noise (write both with `identify --write`, or remove [detect])",
        ));
    }
    if raw.noise.is_some() {
        cfg.bench.noise = Some(blank_noise());
    }
    // Every number through its row of the table: checked, then set on the typed config. The
    // `[detect]` rows last, over the thresholds derived from the noise model just read: a noise
    // model without `[detect]` keeps those of the default false-alarm rate (or the file's rate,
    // for any setting the table does not write).
    let set = |cfg: &mut BenchConfig, p: &Param| -> Result<(), ConfigError> {
        if let Some(v) = p.raw(&raw) {
            let x = *v.get_ref();
            if let Some(message) = p.refuses(x) {
                return Err(ctx.err(p.key, Some(&v.span()), message));
            }
            p.set(cfg, x);
        }
        Ok(())
    };
    for p in PARAMS.iter().filter(|p| p.table != Some("detect")) {
        set(&mut cfg, p)?;
    }
    if let (Some(noise), Some(p)) = (
        cfg.bench.noise.as_mut(),
        raw.noise.as_ref().and_then(|n| n.get_ref().profile.as_ref()),
    ) {
        noise.profile = Some(profile(&ctx, p.get_ref())?);
    }
    if let Some(noise) = &cfg.bench.noise {
        let rate = raw
            .detect
            .as_ref()
            .map(|d| *d.get_ref().false_alarm_per_firing.get_ref())
            .filter(|p| *p > 0.0 && *p < 0.5)
            .unwrap_or(DEFAULT_FALSE_ALARM_PER_FIRING);
        cfg.bench.detect = Some(DetectorSettings::derive(noise, rate));
    }
    for p in PARAMS.iter().filter(|p| p.table == Some("detect")) {
        set(&mut cfg, p)?;
    }
    if cfg.bus.binding(crate::protocol::map::Role::LauncherState).is_none() {
        // Without a state signal there is no state to release on (the README says so).
        cfg.bench.release_detection = ReleaseDetection::Motion;
    }
    cfg.text = text;
    Ok(cfg)
}

impl BenchConfig {
    /// A copy with `changes` (numeric keys of [`PARAMS`], in their own units) made, each
    /// checked against its row; the bus map, the wedge and the source text are kept. An error
    /// names the key and the value, and says what is allowed.
    pub fn with(&self, changes: &[(&str, f64)]) -> Result<BenchConfig, ConfigError> {
        let mut c = self.clone();
        for &(key, value) in changes {
            let bad = |message: String| self.change_error(key, value, message);
            let p = param(key).ok_or_else(|| bad("not a numeric key of a bench config".into()))?;
            if !p.present(&c) {
                let table = p.table.unwrap_or_default();
                return Err(bad(format!(
                    "the config has no [{table}] table to change (`identify --write` writes one)"
                )));
            }
            if let Some(message) = p.refuses(value) {
                return Err(bad(message));
            }
            p.set(&mut c, value);
        }
        Ok(c)
    }

    /// The error of a change `key=value` made by a program to this config.
    pub fn change_error(&self, key: &str, value: f64, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            location: Location::Changed {
                origin: self.origin.clone(),
                change: format!("{key}={value}"),
            },
            field: key.to_string(),
            message: message.into(),
        }
    }

    /// The value of a numeric key, in its own unit.
    pub fn value(&self, key: &str) -> Option<f64> {
        param(key).map(|p| p.get(self))
    }
}

/// The typed launcher before the table sets its numbers (NaN, so a field no row sets shows).
fn blank_launcher() -> Launcher {
    let nan = f64::NAN;
    Launcher {
        uav_mass_kg: nan,
        upper_slider_mass_kg: nan,
        lower_slider_mass_kg: nan,
        cylinder: GasCylinder {
            inflation_pressure_pa: nan,
            atmospheric_pressure_pa: nan,
            volume_m3: nan,
            piston_area_m2: nan,
            efficiency: nan,
            adiabatic_exponent: nan,
        },
        launch_angle_rad: nan,
        gravity_mps2: nan,
        wedge: WedgeProfile::new(&[0.0, 1.0], &[0.0, 0.0]).expect("a flat wedge is a wedge"),
        friction: Friction {
            slider_rail: nan,
            pulley_block: nan,
            pulley_bearing: nan,
            bearing_radius_ratio: nan,
        },
        cable: CableSystem {
            moving_mass_kg: nan,
            drive_stiffness_n_per_m: nan,
            drive_damping_n_s_per_m: nan,
            link_stiffness_n_per_m: nan,
            link_damping_n_s_per_m: nan,
            drive_pulleys: 0,
            link_pulleys: 0,
        },
        rail_stop_m: nan,
        twin_friction: false,
    }
}

fn blank_bench(release_detection: ReleaseDetection) -> BenchSettings {
    let nan = f64::NAN;
    let tube = Tube { abs: nan, rel: nan };
    BenchSettings {
        release_detection,
        release_motion_threshold_m: nan,
        encoder_noise_m: nan,
        pre_release_window_s: nan,
        acceleration_settle_s: nan,
        trial_timeout_s: crate::bench::settings::DEFAULT_TRIAL_TIMEOUT_S,
        monitor: MonitorSettings {
            velocity: tube,
            acceleration: tube,
            pressure: tube,
            mechanical: tube,
            uav_accel: tube,
            persistence_s: nan,
            abort_factor: nan,
        },
        pre_release: Default::default(),
        noise: None,
        detect: None,
    }
}

/// A noise model before the table sets its numbers (NaN, like [`blank_launcher`]).
fn blank_noise() -> NoiseModel {
    let nan = f64::NAN;
    let channel = ChannelNoise {
        bias: nan,
        sigma: nan,
        rho1: nan,
        n_eff: nan,
    };
    let figure = FigureNoise {
        bias: nan,
        sigma: nan,
        firings: 0,
    };
    NoiseModel {
        velocity: channel,
        acceleration: channel,
        pressure: channel,
        mechanical: channel,
        uav_accel: channel,
        launch_velocity: figure,
        peak_acceleration: figure,
        profile: None,
    }
}

/// `[noise.profile]` checked: `end_m` positive, every array `PROFILE_BINS` finite numbers.
fn profile(ctx: &Ctx<'_>, p: &raw::RawProfile) -> Result<ResidualProfile, ConfigError> {
    let end_m = *p.end_m.get_ref();
    if !(end_m.is_finite() && end_m > 0.0) {
        return Err(ctx.err(
            "noise.profile.end_m",
            Some(&p.end_m.span()),
            format!("{end_m} m: the profile's travel must be a positive length"),
        ));
    }
    let mut mean = [[0.0; PROFILE_BINS]; 5];
    let arrays = [
        ("velocity_mps", &p.velocity_mps),
        ("acceleration_mps2", &p.acceleration_mps2),
        ("pressure_pa", &p.pressure_pa),
        ("mechanical_mps", &p.mechanical_mps),
        ("uav_accel_mps2", &p.uav_accel_mps2),
    ];
    for (k, (name, a)) in arrays.into_iter().enumerate() {
        let field = format!("noise.profile.{name}");
        let v = a.get_ref();
        if v.len() != PROFILE_BINS {
            return Err(ctx.err(
                &field,
                Some(&a.span()),
                format!("{} values: a profile has {PROFILE_BINS} bins", v.len()),
            ));
        }
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(ctx.err(&format!("{field}[{i}]"), Some(&a.span()), "not a finite number"));
        }
        mean[k].copy_from_slice(v);
    }
    Ok(ResidualProfile { end_m, mean })
}

fn wedge(ctx: &Ctx<'_>, raw: &RawConfig) -> Result<WedgeProfile, ConfigError> {
    let w = &raw.wedge;
    WedgeProfile::new(w.x_m.get_ref(), w.slope.get_ref()).map_err(|err| {
        use crate::model::wedge::ProfileError as P;
        let (field, span) = match &err {
            P::NotIncreasing { index, .. } => (format!("wedge.x_m[{index}]"), w.x_m.span()),
            P::NotFromZero(_) => ("wedge.x_m[0]".to_string(), w.x_m.span()),
            P::BadSlope { index, .. } => (format!("wedge.slope[{index}]"), w.slope.span()),
            P::TooFewKnots(_) => ("wedge.x_m".to_string(), w.x_m.span()),
            P::LengthMismatch { .. } => ("wedge.slope".to_string(), w.slope.span()),
        };
        ctx.err(&field, Some(&span), err.to_string())
    })
}

fn release_detection(ctx: &Ctx<'_>, b: &RawBench) -> Result<ReleaseDetection, ConfigError> {
    match b.release_detection.get_ref().as_str() {
        "state" => Ok(ReleaseDetection::State),
        "motion" => Ok(ReleaseDetection::Motion),
        other => Err(ctx.err(
            "bench.release_detection",
            Some(&b.release_detection.span()),
            format!("`{other}`: allowed are \"state\" (LAUNCHER_STATE → firing) and \"motion\" (first encoder motion)"),
        )),
    }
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
