//! The one config writer: a config's source text with values of its typed config written in,
//! its layout and comments kept (toml_edit), and a note on top. `identify --write`,
//! `calibrate --write` and `optimize --write` all write through it; the shell validates the
//! written file with the same loader that reads it.

use super::{param, BenchConfig, ConfigError, Kind, Location};

/// What to write from the typed config into its text.
#[derive(Debug, Clone, Default)]
pub struct Written<'a> {
    /// Numeric keys of the table whose values are written.
    pub keys: &'a [&'a str],
    /// Whether the wedge table (`[wedge] x_m`, `slope`) is written too.
    pub wedge: bool,
    /// Significant digits of the written numbers (wedge knots: at most 6, slopes at most 9), so
    /// the file stays readable; 17 writes every f64 exactly.
    pub digits: i32,
    /// Comment lines (without `#`) put on top.
    pub note: &'a [String],
}

/// Rounds to `digits` significant digits.
pub fn round(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() || digits >= 17 {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    let r = (v * scale).round() / scale;
    if r.is_finite() {
        r
    } else {
        v
    }
}

fn error(cfg: &BenchConfig, field: &str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        location: Location::File(cfg.origin.clone()),
        field: field.to_string(),
        message: message.into(),
    }
}

/// `cfg.text` with the values of `what` written from `cfg`.
pub fn write_text(cfg: &BenchConfig, what: &Written<'_>) -> Result<String, ConfigError> {
    let mut doc: toml_edit::DocumentMut = cfg
        .text
        .parse()
        .map_err(|e: toml_edit::TomlError| error(cfg, "", format!("not TOML: {e}")))?;
    let mut values: Vec<(&str, toml_edit::Value)> = Vec::new();
    for &key in what.keys {
        let p = param(key).ok_or_else(|| error(cfg, key, "not a numeric key of a bench config"))?;
        let v = p.get(cfg);
        let value = if p.kind == Kind::Count {
            toml_edit::Value::from(v as i64)
        } else {
            toml_edit::Value::from(round(v, what.digits))
        };
        values.push((p.key, value));
    }
    if what.wedge {
        let array = |vals: &[f64], digits: i32| {
            let mut a = toml_edit::Array::new();
            for &v in vals {
                a.push(round(v, digits));
            }
            toml_edit::Value::Array(a)
        };
        let w = &cfg.launcher.wedge;
        values.push(("wedge.x_m", array(w.knots_m(), what.digits.min(6))));
        values.push(("wedge.slope", array(w.slopes(), what.digits.min(9))));
    }
    for (path, mut v) in values {
        let mut item = doc.as_item_mut();
        for part in path.split('.') {
            item = item
                .get_mut(part)
                .ok_or_else(|| error(cfg, path, "no such key in the config's text"))?;
        }
        if let Some(old) = item.as_value() {
            *v.decor_mut() = old.decor().clone();
        }
        *item = toml_edit::Item::Value(v);
    }
    let mut out = String::new();
    for line in what.note {
        // A note line is one comment line, whatever it holds.
        for l in line.lines() {
            out.push_str("# ");
            out.push_str(l);
            out.push('\n');
        }
    }
    out.push_str(&doc.to_string());
    Ok(out)
}

/// `text` with `[bus] dbc` set to `path` (a written config in another directory must still find
/// its DBC; the path is relative to the written file). Text without `[bus] dbc` is returned as is.
pub fn with_dbc_path(text: &str, path: &str) -> Result<String, toml_edit::TomlError> {
    let mut doc: toml_edit::DocumentMut = text.parse()?;
    if let Some(slot) = doc.get_mut("bus").and_then(|b| b.get_mut("dbc")) {
        if slot.is_value() {
            let mut v = toml_edit::Value::from(path);
            if let Some(old) = slot.as_value() {
                *v.decor_mut() = old.decor().clone();
            }
            *slot = toml_edit::Item::Value(v);
        }
    }
    Ok(doc.to_string())
}

/// The `[bus] dbc` path as the text writes it, if any.
pub fn dbc_path(text: &str) -> Option<String> {
    let doc: toml_edit::DocumentMut = text.parse().ok()?;
    doc.get("bus")?.get("dbc")?.as_str().map(str::to_string)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{self, PARAMS};
    use proptest::prelude::*;

    #[test]
    fn written_text_keeps_comments_and_parses_to_the_values() {
        let base = config::reference();
        let cfg = base.with(&[("cylinder.efficiency", 0.8234567891)]).unwrap();
        let note = ["fitted by a test".to_string()];
        let text = write_text(
            &cfg,
            &Written {
                keys: &["cylinder.efficiency"],
                digits: 6,
                note: &note,
                ..Written::default()
            },
        )
        .unwrap();
        assert!(text.starts_with("# fitted by a test\n"));
        assert!(text.contains("# piston efficiency μ (seals, leakage)"), "comment kept");
        let c = config::parse("written", &text, &[]).unwrap();
        assert_eq!(c.launcher.cylinder.efficiency, 0.823457);
        assert_eq!(c.launcher.friction, base.launcher.friction, "nothing else changed");
    }

    #[test]
    fn the_wedge_is_written_when_asked() {
        let mut cfg = config::reference();
        let w = cfg.launcher.wedge.clone();
        let slopes: Vec<f64> = w.slopes().iter().map(|s| 1.5 * s).collect();
        cfg.launcher.wedge = crate::model::WedgeProfile::new(w.knots_m(), &slopes).unwrap();
        let unchanged = write_text(
            &cfg,
            &Written {
                digits: 9,
                ..Written::default()
            },
        )
        .unwrap();
        assert_eq!(config::parse("w", &unchanged, &[]).unwrap().launcher.wedge, w);
        let text = write_text(
            &cfg,
            &Written {
                wedge: true,
                digits: 9,
                ..Written::default()
            },
        )
        .unwrap();
        let back = config::parse("w", &text, &[]).unwrap().launcher.wedge;
        assert!(back
            .slopes()
            .iter()
            .zip(&slopes)
            .all(|(a, b)| (a - b).abs() < 1e-8 * b.max(1e-3)));
        assert_eq!(back.knots_m(), w.knots_m());
    }

    #[test]
    fn a_dbc_path_is_replaced_in_place() {
        let text = "[bus]\ndbc = \"a.dbc\"   # the launcher's\nfd = false\n";
        let t = with_dbc_path(text, "../kestrel/a.dbc").unwrap();
        assert_eq!(dbc_path(&t).as_deref(), Some("../kestrel/a.dbc"));
        assert!(t.contains("# the launcher's"), "{t}");
        assert_eq!(
            with_dbc_path("[uav]\nmass_kg = 1.0\n", "x").unwrap(),
            "[uav]\nmass_kg = 1.0\n"
        );
    }

    proptest! {
        /// Every key of the table: a value anywhere in its range goes through `with` to the
        /// typed config and back, and through the writer to a file that parses to it.
        #[test]
        fn every_key_round_trips_through_with_and_the_writer(index in 0..PARAMS.len(), u in 0.0..=1.0f64) {
            let p = &PARAMS[index];
            let (lo, hi) = p.range.search_bounds();
            // Keep clear of a range's huge ends, which no launcher has (1e10 N/m).
            let hi = hi.min(lo.abs().max(1.0) * 1e6);
            let mut v = lo + u * (hi - lo);
            if p.kind == Kind::Count {
                v = v.round();
            }
            let base = config::reference();
            let changed = base.with(&[(p.key, v)]).unwrap();
            // The twin reads a rail below the horizontal as level.
            let expect = if p.key == "environment.launch_angle_deg" { v.max(0.0) } else { v };
            let tol = 1e-12 * expect.abs().max(1e-300);
            prop_assert!((p.get(&changed) - expect).abs() <= tol, "{}: {} vs {}", p.key, p.get(&changed), expect);
            let text = write_text(&changed, &Written { keys: &[p.key], digits: 17, ..Written::default() }).unwrap();
            let back = config::parse("written", &text, &[]).unwrap();
            prop_assert!((p.get(&back) - expect).abs() <= tol, "{}: written {} vs {}", p.key, p.get(&back), expect);
            // Only that key changed.
            for q in PARAMS.iter().filter(|q| q.key != p.key) {
                prop_assert_eq!(q.get(&back), q.get(&base), "{} changed writing {}", q.key, p.key);
            }
        }

        #[test]
        fn a_value_outside_its_range_is_refused_by_with(index in 0..PARAMS.len(), far in 1.0e3..1.0e12f64) {
            let p = &PARAMS[index];
            let base = config::reference();
            for v in [p.range.hi + far.max(p.range.hi.abs()), p.range.lo - far, f64::NAN, f64::INFINITY] {
                let e = base.with(&[(p.key, v)]).unwrap_err();
                prop_assert_eq!(e.field(), Some(p.key));
                prop_assert!(e.to_string().contains("allowed is"), "{}", e);
            }
        }
    }

    #[test]
    fn no_typed_number_is_left_unset_by_the_table() {
        // The parser starts from NaN: a field that no row sets would show here.
        let shown = format!("{:?}", config::reference());
        assert!(!shown.contains("NaN"), "{shown}");
    }
}
