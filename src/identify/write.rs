//! The written config: the input config's text with the fitted values set, its layout and
//! comments kept, and a note on top.

use super::{IdentifyError, WEDGE_SCALE};

/// Rounds to `digits` significant digits, so the written file stays readable.
fn round(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// The config text with the fitted values, its layout and comments kept, and `note` (lines,
/// without `#`) put on top as a comment.
pub fn write_config(text: &str, fitted: &[(String, f64)], note: &[String]) -> Result<String, IdentifyError> {
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e: toml_edit::TomlError| IdentifyError::Write(e.to_string()))?;
    for (name, value) in fitted {
        let (path, v): (&str, toml_edit::Value) = if name == WEDGE_SCALE {
            let slopes = doc
                .get("wedge")
                .and_then(|w| w.get("slope"))
                .and_then(|s| s.as_array())
                .ok_or_else(|| IdentifyError::Write("no [wedge] slope array".into()))?;
            let mut a = toml_edit::Array::new();
            for s in slopes.iter() {
                let s = s
                    .as_float()
                    .ok_or_else(|| IdentifyError::Write("a wedge slope is not a number".into()))?;
                a.push(round(s * value, 9));
            }
            ("wedge.slope", a.into())
        } else {
            (name.as_str(), round(*value, 6).into())
        };
        let mut item = doc.as_item_mut();
        for part in path.split('.') {
            item = item
                .get_mut(part)
                .ok_or_else(|| IdentifyError::Write(format!("no key {path} in the config")))?;
        }
        let mut v = v;
        if let Some(old) = item.as_value() {
            *v.decor_mut() = old.decor().clone();
        }
        *item = toml_edit::Item::Value(v);
    }
    let mut out = String::new();
    for line in note {
        out.push_str("# ");
        out.push_str(line);
        out.push('\n');
    }
    out.push_str(&doc.to_string());
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    #[test]
    fn written_config_keeps_comments_and_parses_to_the_fitted_values() {
        let cfg = config::reference();
        let text = write_config(
            &cfg.text,
            &[("cylinder.efficiency".into(), 0.8234567891), (WEDGE_SCALE.into(), 1.5)],
            &["fitted by a test".into()],
        )
        .unwrap();
        assert!(text.starts_with("# fitted by a test\n"));
        assert!(text.contains("# piston efficiency μ (seals, leakage)"), "comment kept");
        let c = config::parse("written", &text, &[]).unwrap();
        assert_eq!(c.launcher.cylinder.efficiency, 0.823457);
        let (a, b) = (cfg.launcher.wedge.slopes(), c.launcher.wedge.slopes());
        assert!(a.iter().zip(b).all(|(x, y)| (y - 1.5 * x).abs() < 1e-8 * x.max(1e-3)));
    }
}
