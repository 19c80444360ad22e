//! Bench configuration: TOML on disk → raw serde structs (with source spans) → validated,
//! typed settings. Every error names the file, the line and the field, and says what is allowed
//! (the ripgrep pattern: parse raw, validate into typed settings in one place).
//!
//! `--set section.key=VALUE` overrides are applied to the document before it is parsed; an error
//! in an overridden value names the `--set` argument instead of a line.

use crate::bench::monitor::{MonitorSettings, Tube};
use crate::bench::settings::{BenchSettings, ReleaseDetection};
use crate::model::{CableSystem, Friction, GasCylinder, Launcher, Solver, WedgeProfile};
use serde::Deserialize;
use std::fmt;
use std::ops::Range;
use toml::Spanned;

/// A validated bench config.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchConfig {
    pub launcher: Launcher,
    pub solver: Solver,
    pub bench: BenchSettings,
    /// The TOML text the config was built from (after overrides), for recordings and hashes.
    pub text: String,
    /// Where it came from (a path, or a name for built-in configs).
    pub origin: String,
}

/// One `--set KEY=VALUE` override.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    pub key: String,
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, v) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}` is not KEY=VALUE (e.g. cylinder.inflation_pressure_pa=450000)"))?;
        let key = k.trim();
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(format!("`{k}` is not a dotted key like cylinder.volume_m3"));
        }
        Ok(Override {
            key: key.to_string(),
            value: v.trim().to_string(),
        })
    }
}

impl fmt::Display for Override {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}={}", self.key, self.value)
    }
}

/// Where a config error is.
#[derive(Debug, Clone, PartialEq)]
pub enum Location {
    Line { file: String, line: usize },
    Override(String),
    File(String),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line { file, line } => write!(f, "{file}:{line}"),
            Location::Override(s) => write!(f, "--set {s}"),
            Location::File(file) => write!(f, "{file}"),
        }
    }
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

// ---------------------------------------------------------------------------------------------
// Raw layer: exactly the file's shape.

pub(crate) type Num = Spanned<f64>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    uav: RawUav,
    sliders: RawSliders,
    cylinder: RawCylinder,
    environment: RawEnvironment,
    rail: RawRail,
    wedge: RawWedge,
    friction: RawFriction,
    plant: RawPlant,
    twin: RawTwin,
    solver: RawSolver,
    bench: RawBench,
    monitor: RawMonitor,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBench {
    release_detection: Spanned<String>,
    release_motion_threshold_m: Num,
    encoder_noise_m: Num,
    pre_release_window_s: Num,
    acceleration_settle_s: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMonitor {
    velocity_abs_mps: Num,
    velocity_rel: Num,
    acceleration_abs_mps2: Num,
    acceleration_rel: Num,
    pressure_abs_pa: Num,
    pressure_rel: Num,
    mechanical_abs_mps: Num,
    mechanical_rel: Num,
    uav_accel_abs_mps2: Num,
    uav_accel_rel: Num,
    persistence_s: Num,
    abort_factor: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawUav {
    mass_kg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSliders {
    upper_mass_kg: Num,
    lower_mass_kg: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCylinder {
    inflation_pressure_pa: Num,
    volume_m3: Num,
    piston_area_m2: Num,
    efficiency: Num,
    adiabatic_exponent: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnvironment {
    atmospheric_pressure_pa: Num,
    launch_angle_deg: Num,
    gravity_mps2: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRail {
    stop_position_m: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWedge {
    x_m: Spanned<Vec<f64>>,
    slope: Spanned<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFriction {
    slider_rail: Num,
    pulley_block: Num,
    pulley_bearing: Num,
    bearing_radius_ratio: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlant {
    moving_mass_kg: Num,
    drive_stiffness_n_per_m: Num,
    drive_damping_n_s_per_m: Num,
    link_stiffness_n_per_m: Num,
    link_damping_n_s_per_m: Num,
    drive_pulleys: Spanned<i64>,
    link_pulleys: Spanned<i64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTwin {
    friction: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSolver {
    twin_step_s: Num,
    plant_step_s: Num,
    max_time_s: Num,
}

// ---------------------------------------------------------------------------------------------
// Validation.

/// Allowed range of a number, for checks and messages.
#[derive(Clone, Copy)]
pub(crate) struct Allowed {
    lo: f64,
    lo_open: bool,
    hi: f64,
    hi_open: bool,
    unit: &'static str,
}

pub(crate) const fn closed(lo: f64, hi: f64, unit: &'static str) -> Allowed {
    Allowed {
        lo,
        lo_open: false,
        hi,
        hi_open: false,
        unit,
    }
}
pub(crate) const fn open_lo(lo: f64, hi: f64, unit: &'static str) -> Allowed {
    Allowed {
        lo,
        lo_open: true,
        hi,
        hi_open: false,
        unit,
    }
}
const fn open_both(lo: f64, hi: f64, unit: &'static str) -> Allowed {
    Allowed {
        lo,
        lo_open: true,
        hi,
        hi_open: true,
        unit,
    }
}

impl Allowed {
    fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && (if self.lo_open { v > self.lo } else { v >= self.lo })
            && (if self.hi_open { v < self.hi } else { v <= self.hi })
    }
}

impl fmt::Display for Allowed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let l = if self.lo_open { '(' } else { '[' };
        let r = if self.hi_open { ')' } else { ']' };
        write!(f, "{l}{}, {}{r}", self.lo, self.hi)?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

pub(crate) struct Ctx<'a> {
    pub(crate) origin: &'a str,
    pub(crate) text: &'a str,
    pub(crate) overrides: &'a [Override],
}

impl Ctx<'_> {
    fn line_of(&self, span: &Range<usize>) -> usize {
        let end = span.start.min(self.text.len());
        self.text[..end].bytes().filter(|&b| b == b'\n').count() + 1
    }

    fn location(&self, field: &str, span: Option<&Range<usize>>) -> Location {
        let base = field.split('[').next().unwrap_or(field);
        if let Some(o) = self.overrides.iter().find(|o| o.key == base) {
            return Location::Override(o.to_string());
        }
        match span {
            Some(s) => Location::Line {
                file: self.origin.to_string(),
                line: self.line_of(s),
            },
            None => Location::File(self.origin.to_string()),
        }
    }

    pub(crate) fn err(&self, field: &str, span: Option<&Range<usize>>, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            location: self.location(field, span),
            field: field.to_string(),
            message: message.into(),
        }
    }

    pub(crate) fn num(&self, v: &Num, field: &str, allowed: Allowed) -> Result<f64, ConfigError> {
        let x = *v.get_ref();
        if allowed.contains(x) {
            Ok(x)
        } else {
            Err(self.err(
                field,
                Some(&v.span()),
                format!("{x} is out of range: allowed is {allowed}"),
            ))
        }
    }

    pub(crate) fn count(&self, v: &Spanned<i64>, field: &str, max: i64) -> Result<u32, ConfigError> {
        let x = *v.get_ref();
        if (0..=max).contains(&x) {
            Ok(x as u32)
        } else {
            Err(self.err(
                field,
                Some(&v.span()),
                format!("{x} is out of range: allowed is 0..={max}"),
            ))
        }
    }
}

/// Field path (`section.key`) of the key on the error's line, for serde errors.
pub(crate) fn field_at(text: &str, span: &Range<usize>) -> String {
    let start = span.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    let section = text[..line_start]
        .lines()
        .rev()
        .find_map(|l| {
            let t = l.trim();
            t.strip_prefix('[').and_then(|r| r.strip_suffix(']')).map(str::trim)
        })
        .unwrap_or("");
    let t = line.trim();
    if let Some(h) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        return h.trim().to_string();
    }
    let key = t.split('=').next().unwrap_or("").trim();
    match (section.is_empty(), key.is_empty()) {
        (_, true) => section.to_string(),
        (true, false) => key.to_string(),
        (false, false) => format!("{section}.{key}"),
    }
}

fn apply_overrides(origin: &str, text: &str, overrides: &[Override]) -> Result<String, ConfigError> {
    if overrides.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| ConfigError::Invalid {
        location: Location::File(origin.into()),
        field: String::new(),
        message: e.to_string(),
    })?;
    for o in overrides {
        let bad = |message: String| ConfigError::Invalid {
            location: Location::Override(o.to_string()),
            field: o.key.clone(),
            message,
        };
        let value: toml_edit::Value = o
            .value
            .parse()
            .map_err(|e| bad(format!("`{}` is not a TOML value ({e})", o.value).replace('\n', " ")))?;
        let parts: Vec<&str> = o.key.split('.').collect();
        let (last, tables) = parts.split_last().expect("non-empty key");
        let mut item = doc.as_item_mut();
        for t in tables {
            item = match item.get_mut(t) {
                Some(i) if i.is_table_like() => i,
                _ => return Err(bad(format!("no table `{t}` in {origin}"))),
            };
        }
        match item.get_mut(last) {
            Some(slot) if slot.is_value() => {
                let decor = slot.as_value().map(|v| v.decor().clone());
                let mut value = value;
                if let Some(d) = decor {
                    *value.decor_mut() = d;
                }
                *slot = toml_edit::Item::Value(value);
            }
            _ => {
                return Err(bad(format!(
                    "no key `{}` in {origin} (a --set replaces an existing value)",
                    o.key
                )))
            }
        }
    }
    Ok(doc.to_string())
}

/// The built-in reference launcher (the paper's), as shipped in `bench-configs/reference.toml`.
pub const REFERENCE_TOML: &str = include_str!("../../bench-configs/reference.toml");

pub fn reference() -> BenchConfig {
    parse("bench-configs/reference.toml", REFERENCE_TOML, &[]).expect("the built-in reference config is valid")
}

/// Validates config text; `origin` names it in errors.
pub fn parse(origin: &str, text: &str, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    let text = apply_overrides(origin, text, overrides)?;
    let ctx = Ctx {
        origin,
        text: &text,
        overrides,
    };
    let raw: RawConfig = toml::from_str(&text).map_err(|e| {
        let field = e.span().map(|s| field_at(&text, &s)).unwrap_or_default();
        ctx.err(&field, e.span().as_ref(), e.message().trim().to_string())
    })?;
    let launcher = validate(&ctx, &raw)?;
    let s = &raw.solver;
    let solver = Solver {
        twin_step_s: ctx.num(&s.twin_step_s, "solver.twin_step_s", open_lo(0.0, 0.01, "s"))?,
        plant_step_s: ctx.num(&s.plant_step_s, "solver.plant_step_s", open_lo(0.0, 0.01, "s"))?,
        max_time_s: ctx.num(&s.max_time_s, "solver.max_time_s", open_lo(0.0, 60.0, "s"))?,
    };
    let bench = validate_bench(&ctx, &raw.bench, &raw.monitor)?;
    Ok(BenchConfig {
        launcher,
        solver,
        bench,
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
