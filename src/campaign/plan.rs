//! The campaign plan: the trials (UAV mass, inflation pressure, repeats expanded in order) and
//! the criteria every trial must meet, parsed from TOML and validated like the bench config, so
//! every error names the file, the line and the field.

use crate::config::{ConfigError, Ctx, Num, Range};
use serde::Deserialize;
use toml::Spanned;

/// A validated campaign plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub name: String,
    /// The virtual launcher's charge time (a real launcher charges as it does).
    pub charge_time_s: f64,
    /// Pause between trials, once the launcher is idle again.
    pub pause_s: f64,
    /// Every firing, repeats expanded, in order.
    pub trials: Vec<PlannedTrial>,
    pub criteria: Criteria,
    pub text: String,
    pub origin: String,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlannedTrial {
    /// 1-based, over the whole campaign.
    pub index: usize,
    pub uav_mass_kg: f64,
    pub inflation_pressure_pa: f64,
    pub label: String,
}

/// What every trial must meet; `None` is not checked.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Criteria {
    pub launch_velocity_min_mps: Option<f64>,
    pub launch_velocity_max_mps: Option<f64>,
    pub max_overload_g: Option<f64>,
    pub max_acceleration_fluctuation_mps2: Option<f64>,
    /// |measured − twin| / twin launch velocity (the paper's Fig. 8 error).
    pub max_twin_velocity_error_rel: Option<f64>,
    pub max_velocity_residual_mps: Option<f64>,
    pub max_acceleration_residual_mps2: Option<f64>,
    pub max_pressure_residual_pa: Option<f64>,
    pub no_deviation_flags: bool,
    pub no_sensor_faults: bool,
    pub zero_dropped_frames: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlan {
    campaign: RawCampaign,
    trial: Vec<RawTrial>,
    criteria: RawCriteria,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: String,
    charge_time_s: Option<Num>,
    pause_s: Option<Num>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrial {
    uav_mass_kg: Num,
    inflation_pressure_pa: Num,
    repeats: Option<Spanned<i64>>,
    label: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCriteria {
    launch_velocity_min_mps: Option<Num>,
    launch_velocity_max_mps: Option<Num>,
    max_overload_g: Option<Num>,
    max_acceleration_fluctuation_mps2: Option<Num>,
    max_twin_velocity_error_rel: Option<Num>,
    max_velocity_residual_mps: Option<Num>,
    max_acceleration_residual_mps2: Option<Num>,
    max_pressure_residual_pa: Option<Num>,
    #[serde(default)]
    no_deviation_flags: bool,
    #[serde(default)]
    no_sensor_faults: bool,
    #[serde(default)]
    zero_dropped_frames: bool,
}

/// A numeric key of a plan: its unit and allowed range, declared once.
#[derive(Debug)]
pub struct PlanKey {
    /// Dotted key; a trial's keys are named `trial[i].…` in errors.
    pub key: &'static str,
    pub unit: &'static str,
    pub range: Range,
}

impl PlanKey {
    const fn new(key: &'static str, unit: &'static str, range: Range) -> PlanKey {
        PlanKey { key, unit, range }
    }
    fn allowed(&self) -> crate::config::Allowed {
        crate::config::Allowed {
            range: self.range,
            unit: self.unit,
        }
    }
}

pub const CHARGE_TIME: PlanKey = PlanKey::new("campaign.charge_time_s", "s", Range::open_lo(0.0, 600.0));
pub const PAUSE: PlanKey = PlanKey::new("campaign.pause_s", "s", Range::closed(0.0, 3600.0));
/// FIRE_COMMAND carries the mass in 0.01 kg in 16 bits (655.35 kg); below 0.5 kg no UAV.
pub const TRIAL_UAV_MASS: PlanKey = PlanKey::new("uav_mass_kg", "kg", Range::closed(0.5, 655.0));
pub const TRIAL_INFLATION: PlanKey = PlanKey::new("inflation_pressure_pa", "Pa (gauge)", Range::open_lo(0.0, 2.0e6));

/// A numeric criterion: its key, limits, where the file has it and where the plan keeps it.
pub struct Criterion {
    pub key: PlanKey,
    raw: fn(&RawCriteria) -> &Option<Num>,
    slot: fn(&mut Criteria) -> &mut Option<f64>,
}

macro_rules! criterion {
    ($field:ident, $unit:literal, $range:expr) => {
        Criterion {
            key: PlanKey::new(concat!("criteria.", stringify!($field)), $unit, $range),
            raw: |r| &r.$field,
            slot: |c| &mut c.$field,
        }
    };
}

/// Every numeric criterion of a plan.
pub static CRITERIA: &[Criterion] = &[
    criterion!(launch_velocity_min_mps, "m/s", Range::closed(0.0, 500.0)),
    criterion!(launch_velocity_max_mps, "m/s", Range::closed(0.0, 500.0)),
    criterion!(max_overload_g, "g", Range::open_lo(0.0, 1000.0)),
    criterion!(max_acceleration_fluctuation_mps2, "m/s²", Range::open_lo(0.0, 10_000.0)),
    criterion!(max_twin_velocity_error_rel, "", Range::open_lo(0.0, 1.0)),
    criterion!(max_velocity_residual_mps, "m/s", Range::open_lo(0.0, 500.0)),
    criterion!(max_acceleration_residual_mps2, "m/s²", Range::open_lo(0.0, 10_000.0)),
    criterion!(max_pressure_residual_pa, "Pa", Range::open_lo(0.0, 2.0e6)),
];

/// Most firings one plan may hold.
pub const MAX_TRIALS: usize = 10_000;

/// Validates plan text; `origin` names it in errors.
pub fn parse_plan(origin: &str, text: &str) -> Result<Plan, ConfigError> {
    let ctx = Ctx {
        origin,
        text,
        overrides: &[],
    };
    let raw: RawPlan = toml::from_str(text).map_err(|e| crate::config::toml_error(&ctx, "campaign plan", &e))?;
    let c = &raw.campaign;
    let opt = |v: &Option<Num>, key: &PlanKey, default: f64| match v {
        Some(n) => ctx.num(n, key.key, key.allowed()),
        None => Ok(default),
    };
    let charge_time_s = opt(&c.charge_time_s, &CHARGE_TIME, 0.5)?;
    let pause_s = opt(&c.pause_s, &PAUSE, 0.2)?;
    if raw.trial.is_empty() {
        return Err(ctx.err("trial", None, "the plan has no [[trial]]"));
    }
    let mut trials = Vec::new();
    for (i, t) in raw.trial.iter().enumerate() {
        let f = |k: &str| format!("trial[{i}].{k}");
        let uav_mass_kg = ctx.num(&t.uav_mass_kg, &f(TRIAL_UAV_MASS.key), TRIAL_UAV_MASS.allowed())?;
        let inflation_pressure_pa = ctx.num(
            &t.inflation_pressure_pa,
            &f(TRIAL_INFLATION.key),
            TRIAL_INFLATION.allowed(),
        )?;
        let repeats = match &t.repeats {
            Some(r) => ctx.count(r, &f("repeats"), 1000)?,
            None => 1,
        };
        if repeats == 0 {
            let span = t.repeats.as_ref().map(|r| r.span());
            return Err(ctx.err(&f("repeats"), span.as_ref(), "0 repeats: allowed is 1..=1000"));
        }
        for _ in 0..repeats {
            trials.push(PlannedTrial {
                index: trials.len() + 1,
                uav_mass_kg,
                inflation_pressure_pa,
                label: t
                    .label
                    .clone()
                    .unwrap_or_else(|| format!("{uav_mass_kg} kg at {:.0} kPa", inflation_pressure_pa / 1000.0)),
            });
        }
        if trials.len() > MAX_TRIALS {
            return Err(ctx.err(&f("repeats"), None, format!("more than {MAX_TRIALS} firings")));
        }
    }
    let k = &raw.criteria;
    let mut criteria = Criteria {
        no_deviation_flags: k.no_deviation_flags,
        no_sensor_faults: k.no_sensor_faults,
        zero_dropped_frames: k.zero_dropped_frames,
        ..Criteria::default()
    };
    for c in CRITERIA {
        if let Some(n) = (c.raw)(k) {
            *(c.slot)(&mut criteria) = Some(ctx.num(n, c.key.key, c.key.allowed())?);
        }
    }
    if criteria == Criteria::default() {
        // A plan that names no criterion would pass every trial, whatever the launcher did.
        return Err(ctx.err(
            "criteria",
            None,
            "no criterion is given, so every trial would pass: name at least one (e.g. launch_velocity_min_mps, no_deviation_flags)",
        ));
    }
    if let (Some(lo), Some(hi)) = (criteria.launch_velocity_min_mps, criteria.launch_velocity_max_mps) {
        if lo > hi {
            let span = k.launch_velocity_max_mps.as_ref().map(|n| n.span());
            return Err(ctx.err(
                "criteria.launch_velocity_max_mps",
                span.as_ref(),
                format!("{hi} is below launch_velocity_min_mps {lo}"),
            ));
        }
    }
    Ok(Plan {
        name: c.name.clone(),
        charge_time_s,
        pause_s,
        trials,
        criteria,
        text: text.to_string(),
        origin: origin.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"
[campaign]
name = "test"
charge_time_s = 0.2

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 531000.0
repeats = 2

[[trial]]
uav_mass_kg = 18.0
inflation_pressure_pa = 450000.0

[criteria]
launch_velocity_min_mps = 26.0
launch_velocity_max_mps = 28.0
no_sensor_faults = true
"#;

    #[test]
    fn plan_expands_repeats_in_order() {
        let p = parse_plan("plan.toml", PLAN).unwrap();
        assert_eq!(p.trials.len(), 3);
        assert_eq!(p.trials[2].index, 3);
        assert_eq!(p.trials[2].uav_mass_kg, 18.0);
        assert_eq!(p.charge_time_s, 0.2);
        assert_eq!(p.criteria.launch_velocity_max_mps, Some(28.0));
        assert!(p.criteria.no_sensor_faults && !p.criteria.zero_dropped_frames);
    }

    #[test]
    fn a_plan_without_criteria_is_refused() {
        let text = "[campaign]\nname = \"x\"\n\n[[trial]]\nuav_mass_kg = 20.0\ninflation_pressure_pa = 531000.0\n\n[criteria]\n";
        let e = parse_plan("plan.toml", text).unwrap_err().to_string();
        assert!(e.contains("criteria") && e.contains("every trial would pass"), "{e}");
    }

    #[test]
    fn plan_errors_name_file_line_and_field() {
        let bad = PLAN.replace("uav_mass_kg = 18.0", "uav_mass_kg = -1.0");
        let e = parse_plan("plan.toml", &bad).unwrap_err().to_string();
        assert!(
            e.starts_with("plan.toml:12: trial[1].uav_mass_kg: -1 is out of range"),
            "{e}"
        );
        let bad = PLAN.replace("no_sensor_faults", "no_sensor_fault");
        let e = parse_plan("plan.toml", &bad).unwrap_err().to_string();
        assert!(
            e.starts_with("plan.toml:18: criteria.no_sensor_fault") && e.contains("unknown field"),
            "{e}"
        );
        let bad = PLAN.replace("launch_velocity_max_mps = 28.0", "launch_velocity_max_mps = 25.0");
        let e = parse_plan("plan.toml", &bad).unwrap_err().to_string();
        assert!(
            e.contains("criteria.launch_velocity_max_mps") && e.contains("below"),
            "{e}"
        );
        let bad = PLAN.replace("repeats = 2", "repeats = 0");
        assert!(parse_plan("plan.toml", &bad)
            .unwrap_err()
            .to_string()
            .contains("trial[0].repeats"));
    }
}
