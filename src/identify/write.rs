//! The written config: the fitted config's values written into its text by the config's one
//! writer ([`config::write_text`]), layout and comments kept, with a note on top.

use super::{config_with, Fit, IdentifyError, WEDGE_SCALE};
use crate::config::{self, BenchConfig, Written};

/// Significant digits of a written fitted value: far below its standard error, readable.
const DIGITS: i32 = 6;

/// The text of `cfg` with the values of `fit` and `note` (lines, without `#`) on top.
pub fn write_config(cfg: &BenchConfig, fit: &Fit, note: &[String]) -> Result<String, IdentifyError> {
    let params: Vec<super::FreeParam> = fit
        .params
        .iter()
        .map(|p| super::FreeParam {
            name: p.name.clone(),
            initial: p.initial,
            lower: p.lower,
            upper: p.upper,
            allowed: p.allowed.clone(),
        })
        .collect();
    let values: Vec<f64> = fit.params.iter().map(|p| p.value).collect();
    let fitted = config_with(cfg, &params, &values)?;
    let keys: Vec<&str> = params
        .iter()
        .map(|p| p.name.as_str())
        .filter(|&n| n != WEDGE_SCALE)
        .collect();
    let what = Written {
        keys: &keys,
        wedge: params.iter().any(|p| p.name == WEDGE_SCALE),
        digits: DIGITS,
        note,
    };
    Ok(config::write_text(&fitted, &what)?)
}
