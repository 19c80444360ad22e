//! The free parameters: which config keys may be fitted, their bounds, and a config with values
//! set for them.
//!
//! **Parameters.** Any numeric key the config's table ([`config::PARAMS`]) declares a launcher
//! unknown (`--free`), with the bounds that row allows, set on the typed config through
//! [`BenchConfig::with`] (so every value the solver tries is checked as a user's would be); and
//! [`WEDGE_SCALE`], a factor on every wedge slope.

use super::IdentifyError;
use crate::config::{self, BenchConfig, ConfigError};
use crate::model::WedgeProfile;

/// The pseudo-key of the wedge correction: every slope of `[wedge] slope` times this factor.
pub const WEDGE_SCALE: &str = "wedge.slope_scale";
/// Bounds of the wedge correction: a wedge more than a factor of two off its drawing is not a
/// correction but another wedge.
pub const WEDGE_SCALE_BOUNDS: (f64, f64) = (0.5, 2.0);
/// The keys fitted when `--free` is not given.
pub const DEFAULT_FREE: [&str; 2] = ["cylinder.efficiency", "friction.slider_rail"];

/// A parameter to fit: its name, the config's value, and the bounds the config allows.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FreeParam {
    pub name: String,
    pub initial: f64,
    pub lower: f64,
    pub upper: f64,
    /// The range as the config's table says it, e.g. `(0, 1]`.
    pub allowed: String,
}

fn bad_key(key: &str, message: impl Into<String>) -> IdentifyError {
    IdentifyError::BadKey {
        key: key.to_string(),
        message: message.into(),
    }
}

/// The free parameters named by `keys`, with the config's values and the table's bounds.
pub fn free_params(cfg: &BenchConfig, keys: &[String]) -> Result<Vec<FreeParam>, IdentifyError> {
    let mut out: Vec<FreeParam> = Vec::new();
    for key in keys {
        let key = key.trim();
        if out.iter().any(|p| p.name == key) {
            return Err(bad_key(key, "named twice"));
        }
        if key == WEDGE_SCALE {
            out.push(FreeParam {
                name: key.to_string(),
                initial: 1.0,
                lower: WEDGE_SCALE_BOUNDS.0,
                upper: WEDGE_SCALE_BOUNDS.1,
                allowed: format!("[{}, {}]", WEDGE_SCALE_BOUNDS.0, WEDGE_SCALE_BOUNDS.1),
            });
            continue;
        }
        let p = config::param(key).ok_or_else(|| {
            bad_key(
                key,
                format!(
                    "no such numeric key in a bench config (the launcher's are {}, and {WEDGE_SCALE})",
                    fittable().join(", ")
                ),
            )
        })?;
        if let Some(why) = p.kind.not_fitted_because() {
            return Err(bad_key(key, why));
        }
        let (lower, upper) = p.range.search_bounds();
        out.push(FreeParam {
            name: key.to_string(),
            initial: p.get(cfg),
            lower,
            upper,
            allowed: p.range.to_string(),
        });
    }
    if out.is_empty() {
        return Err(bad_key("", "no parameter to fit"));
    }
    Ok(out)
}

/// The keys `identify` may fit (besides [`WEDGE_SCALE`]).
pub fn fittable() -> Vec<&'static str> {
    config::PARAMS
        .iter()
        .filter(|p| p.kind.not_fitted_because().is_none())
        .map(|p| p.key)
        .collect()
}

/// The config with the parameters set to `values`, each checked against its row.
pub fn config_with(cfg: &BenchConfig, params: &[FreeParam], values: &[f64]) -> Result<BenchConfig, ConfigError> {
    let mut changes: Vec<(&str, f64)> = Vec::with_capacity(params.len());
    let mut scale = None;
    for (p, &v) in params.iter().zip(values) {
        if p.name == WEDGE_SCALE {
            scale = Some(v);
        } else {
            changes.push((&p.name, v));
        }
    }
    let mut c = cfg.with(&changes)?;
    if let Some(k) = scale {
        let bad = |message: String| cfg.change_error(WEDGE_SCALE, k, message);
        if !(WEDGE_SCALE_BOUNDS.0..=WEDGE_SCALE_BOUNDS.1).contains(&k) {
            return Err(bad(format!(
                "{k} is out of range: allowed is [{}, {}]",
                WEDGE_SCALE_BOUNDS.0, WEDGE_SCALE_BOUNDS.1
            )));
        }
        let w = &cfg.launcher.wedge;
        let slopes: Vec<f64> = w.slopes().iter().map(|s| s * k).collect();
        c.launcher.wedge = WedgeProfile::new(w.knots_m(), &slopes).map_err(|e| bad(e.to_string()))?;
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_come_from_the_config_table() {
        let cfg = config::reference();
        let p = free_params(
            &cfg,
            &[
                "cylinder.efficiency".into(),
                "friction.slider_rail".into(),
                WEDGE_SCALE.into(),
            ],
        )
        .unwrap();
        assert_eq!(p[0].initial, cfg.launcher.cylinder.efficiency);
        // (0, 1]: open below, closed above.
        assert!(p[0].lower > 0.0 && p[0].lower < 1e-6, "{:?}", p[0]);
        assert_eq!(p[0].upper, 1.0);
        assert_eq!(p[0].allowed, "(0, 1]");
        assert_eq!((p[1].lower, p[1].upper), (0.0, 0.5));
        assert_eq!(p[1].initial, cfg.launcher.friction.slider_rail);
        assert_eq!((p[2].lower, p[2].upper, p[2].initial), (0.5, 2.0, 1.0));
    }
    #[test]
    fn keys_that_are_not_launcher_unknowns_are_refused_by_name() {
        let cfg = config::reference();
        for (key, why) in [
            ("uav.mass_kg", "own measurement"),
            ("monitor.velocity_rel", "setting of the bench"),
            ("plant.drive_pulleys", "integer"),
            ("cylinder.colour", "no such numeric key"),
            ("solver.twin_step_s", "setting of the bench"),
        ] {
            let e = free_params(&cfg, &[key.into()]).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains(why), "{key}: {e}");
        }
    }
    #[test]
    fn config_with_sets_values_through_validation() {
        let cfg = config::reference();
        let p = free_params(&cfg, &["cylinder.efficiency".into(), WEDGE_SCALE.into()]).unwrap();
        let c = config_with(&cfg, &p, &[0.8, 1.1]).unwrap();
        assert_eq!(c.launcher.cylinder.efficiency, 0.8);
        let (a, b) = (cfg.launcher.wedge.slopes(), c.launcher.wedge.slopes());
        assert!(a.iter().zip(b).all(|(x, y)| (y - 1.1 * x).abs() < 1e-12));
        assert!(
            config_with(&cfg, &p, &[1.5, 1.0]).is_err(),
            "efficiency above 1 is refused"
        );
    }
}
