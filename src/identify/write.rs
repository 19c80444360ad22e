//! The written config: the fitted config's values written into its text by the config's one
//! writer ([`config::write_text`]), layout and comments kept, with a note on top.

use super::{Fit, IdentifyError, WEDGE_SCALE};
use crate::config::{self, Written};

/// Significant digits of a written fitted value: far below its standard error, readable.
const DIGITS: i32 = 6;

/// The fitted config's text with the fitted values (`fit.fitted`, the config the fit ended on)
/// and `note` (lines, without `#`) on top.
pub fn write_config(fit: &Fit, note: &[String]) -> Result<String, IdentifyError> {
    let keys: Vec<&str> = fit
        .params
        .iter()
        .map(|p| p.name.as_str())
        .filter(|&n| n != WEDGE_SCALE)
        .collect();
    let what = Written {
        keys: &keys,
        wedge: fit.params.iter().any(|p| p.name == WEDGE_SCALE),
        digits: DIGITS,
        note,
    };
    Ok(config::write_text(&fit.fitted, &what)?)
}
