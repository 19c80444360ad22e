//! Config and plan files: read, then validated by the pure parsers (which name the file, line
//! and field of an error).

use crate::campaign::{self, Plan};
use crate::config::{self, BenchConfig, ConfigError, Override};
use std::path::Path;

/// Reads and validates a bench config file.
pub fn load_config(path: &Path, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: origin.clone(),
        source,
    })?;
    // `[bus] dbc` is relative to the config file.
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let loader = move |rel: &str| -> Result<(String, String), String> {
        let p = dir.join(rel);
        let shown = p.display().to_string();
        std::fs::read_to_string(&p)
            .map(|t| (shown.clone(), t))
            .map_err(|e| format!("cannot read the DBC {shown}: {e}"))
    };
    config::parse_with(&origin, &text, overrides, Some(&loader))
}

/// Reads and validates a plan file.
pub fn load_plan(path: &Path) -> Result<Plan, ConfigError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: origin.clone(),
        source,
    })?;
    campaign::parse_plan(&origin, &text)
}
