//! `--set section.key=VALUE` overrides, applied to the TOML document before it is parsed (with
//! toml_edit, so comments and line numbers stay put); an error names the `--set` argument.

use super::{ConfigError, Location};
use std::fmt;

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

pub(super) fn apply_overrides(origin: &str, text: &str, overrides: &[Override]) -> Result<String, ConfigError> {
    if overrides.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| {
        let ctx = super::Ctx {
            origin,
            text,
            overrides: &[],
        };
        super::check::syntax_error(&ctx, "bench config", e.span(), e.message())
    })?;
    for o in overrides {
        let bad = |message: String| ConfigError::Invalid {
            location: Location::Override(o.to_string()),
            field: o.key.clone(),
            message,
        };
        let parsed: Result<toml_edit::Value, _> = o.value.parse();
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
                // Where the config holds a string, a bare word is that string: a shell user
                // should not need TOML's quotes (--set bench.release_detection=motion).
                let mut value = match parsed {
                    Ok(v) => v,
                    Err(_) if slot.as_value().is_some_and(|v| v.is_str()) => toml_edit::Value::from(o.value.as_str()),
                    Err(e) => {
                        return Err(bad(
                            format!("`{}` is not a TOML value ({e})", o.value).replace('\n', " ")
                        ))
                    }
                };
                let decor = slot.as_value().map(|v| v.decor().clone());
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
