//! The free parameters: which config keys may be fitted, their bounds (read from the config's
//! own validation), and a config with values set for them.
//!
//! **Parameters.** Any numeric launcher key of the config (`--free`), set through the config's
//! own `--set` path (so every value the solver tries is validated as a user's would be), with
//! the bounds that validation allows; and [`WEDGE_SCALE`], a factor on every wedge slope.

use super::IdentifyError;
use crate::config::{self, BenchConfig, ConfigError, Override};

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
    /// The range as the validation says it, e.g. `(0, 1]`.
    pub allowed: String,
}

/// Keys that are the trial's own inputs, or the bench's settings, not the launcher's unknowns.
fn refused(key: &str) -> Option<&'static str> {
    match key {
        "cylinder.inflation_pressure_pa" | "environment.atmospheric_pressure_pa" | "uav.mass_kg" => {
            Some("each trial sets it from its own measurement")
        }
        k if ["bench.", "monitor.", "solver."].iter().any(|p| k.starts_with(p)) => {
            Some("a setting of the bench, not of the launcher's twin")
        }
        _ => None,
    }
}

fn bad_key(key: &str, message: impl Into<String>) -> IdentifyError {
    IdentifyError::BadKey {
        key: key.to_string(),
        message: message.into(),
    }
}

/// Reads `allowed is [lo, hi]` (or with open ends) from a validation message.
fn allowed_range(message: &str) -> Option<(f64, bool, f64, bool)> {
    let rest = &message[message.find("allowed is ")? + "allowed is ".len()..];
    let lo_open = match rest.chars().next()? {
        '(' => true,
        '[' => false,
        _ => return None,
    };
    let close = rest.find([')', ']'])?;
    let hi_open = rest[close..].starts_with(')');
    let (lo, hi) = rest[1..close].split_once(',')?;
    Some((lo.trim().parse().ok()?, lo_open, hi.trim().parse().ok()?, hi_open))
}

/// Formats a value for a `--set` (always a TOML float).
fn toml_float(v: f64) -> String {
    let s = format!("{v:?}");
    if s.contains(['.', 'e', 'E']) || s.contains("inf") {
        s
    } else {
        format!("{s}.0")
    }
}

/// The free parameters named by `keys`, with the config's values and its validation's bounds
/// (found by asking the validation about values far outside any range).
pub fn free_params(cfg: &BenchConfig, keys: &[String]) -> Result<Vec<FreeParam>, IdentifyError> {
    let doc: toml_edit::DocumentMut = cfg
        .text
        .parse()
        .map_err(|e: toml_edit::TomlError| bad_key("", format!("the config is not TOML: {e}")))?;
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
        if let Some(why) = refused(key) {
            return Err(bad_key(key, why));
        }
        let mut item = doc.as_item();
        for part in key.split('.') {
            item = item
                .get(part)
                .ok_or_else(|| bad_key(key, format!("no such key in {}", cfg.origin)))?;
        }
        let initial = match item.as_value() {
            Some(toml_edit::Value::Float(f)) => *f.value(),
            Some(toml_edit::Value::Integer(_)) => {
                return Err(bad_key(key, "an integer (a count), not a continuous parameter"))
            }
            _ => return Err(bad_key(key, "not a number")),
        };
        let probe = |v: f64| -> Result<Option<(f64, bool, f64, bool)>, IdentifyError> {
            let o = Override {
                key: key.to_string(),
                value: toml_float(v),
            };
            match config::parse(&cfg.origin, &cfg.text, &[o]) {
                Ok(_) => Ok(None),
                Err(e) => allowed_range(&e.to_string())
                    .map(Some)
                    .ok_or_else(|| bad_key(key, format!("cannot read its bounds from the validation: {e}"))),
            }
        };
        let below = probe(-1e300)?;
        let above = probe(1e300)?;
        let range = below.or(above);
        let Some((lo, lo_open, hi, hi_open)) = range else {
            return Err(bad_key(
                key,
                "the config's validation sets no bounds on it: not a launcher parameter to fit",
            ));
        };
        // Inside an open end by a hair, so the value the solver tries is allowed.
        let width = (hi - lo).abs().max(1e-12);
        out.push(FreeParam {
            name: key.to_string(),
            initial,
            lower: if lo_open { lo + 1e-9 * width } else { lo },
            upper: if hi_open { hi - 1e-9 * width } else { hi },
            allowed: format!(
                "{}{lo}, {hi}{}",
                if lo_open { '(' } else { '[' },
                if hi_open { ')' } else { ']' }
            ),
        });
    }
    if out.is_empty() {
        return Err(bad_key("", "no parameter to fit"));
    }
    Ok(out)
}

/// The config with the parameters set to `values`, through the config's own validation.
pub fn config_with(cfg: &BenchConfig, params: &[FreeParam], values: &[f64]) -> Result<BenchConfig, ConfigError> {
    let overrides: Vec<Override> = params
        .iter()
        .zip(values)
        .map(|(p, &v)| {
            if p.name == WEDGE_SCALE {
                let slopes: Vec<String> = cfg.launcher.wedge.slopes().iter().map(|s| toml_float(s * v)).collect();
                Override {
                    key: "wedge.slope".into(),
                    value: format!("[{}]", slopes.join(", ")),
                }
            } else {
                Override {
                    key: p.name.clone(),
                    value: toml_float(v),
                }
            }
        })
        .collect();
    let mut c = config::parse(&cfg.origin, &cfg.text, &overrides)?;
    // The text stays the caller's (the overrides are the solver's, not the user's).
    c.text.clone_from(&cfg.text);
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_come_from_the_config_validation() {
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
            ("cylinder.colour", "no such key"),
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
    #[test]
    fn allowed_ranges_parse() {
        assert_eq!(
            allowed_range("x: -1 is out of range: allowed is (0, 1000] kg"),
            Some((0.0, true, 1000.0, false))
        );
        assert_eq!(allowed_range("no range here"), None);
    }
}
