//! Config and plan files: read, then validated by the pure parsers (which name the file, line
//! and field of an error); and a config written where it can be read back.

use crate::campaign::{self, Plan};
use crate::config::{self, BenchConfig, ConfigError, Location, Override};
use std::path::{Component, Path, PathBuf};

/// Reads and validates a bench config file.
pub fn load_config(path: &Path, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: origin.clone(),
        source,
    })?;
    parse_config_at(path, &text, overrides)
}

/// Validates config text as the file at `path` would be read: `[bus] dbc` relative to its
/// directory. The same loader reads a config and checks one about to be written.
pub fn parse_config_at(path: &Path, text: &str, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    let origin = path.display().to_string();
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let loader = move |rel: &str| -> Result<(String, String), String> {
        let p = dir.join(rel);
        let shown = p.display().to_string();
        std::fs::read_to_string(&p)
            .map(|t| (shown.clone(), t))
            .map_err(|e| format!("cannot read the DBC {shown}: {e}"))
    };
    config::parse_with(&origin, text, overrides, Some(&loader))
}

/// Config text read from `from`, to be written at `to`: its `[bus] dbc` (relative to the
/// config file) rewritten to name the same DBC from `to`'s directory, then validated as the
/// file at `to` will be read. Returns the text to write.
pub fn relocate_config(text: &str, from: &Path, to: &Path) -> Result<String, ConfigError> {
    let text = match config::dbc_path(text) {
        Some(rel) if Path::new(&rel).is_relative() => {
            let dbc = parent(from).join(&rel);
            let moved = relative_to(&dbc, &parent(to)).ok_or_else(|| ConfigError::Invalid {
                location: Location::File(to.display().to_string()),
                field: "bus.dbc".into(),
                message: format!(
                    "the DBC {} cannot be named from {}'s directory",
                    dbc.display(),
                    to.display()
                ),
            })?;
            if moved == Path::new(&rel) {
                text.to_string()
            } else {
                config::with_dbc_path(text, &moved.to_string_lossy()).map_err(|e| ConfigError::Invalid {
                    location: Location::File(to.display().to_string()),
                    field: String::new(),
                    message: format!("not TOML: {e}"),
                })?
            }
        }
        _ => text.to_string(),
    };
    parse_config_at(to, &text, &[])?;
    Ok(text)
}

fn parent(p: &Path) -> PathBuf {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// `target` as a path relative to the directory `base` (both made absolute first).
fn relative_to(target: &Path, base: &Path) -> Option<PathBuf> {
    let abs = |p: &Path| -> Option<PathBuf> {
        // The DBC exists (it was read); the output's directory must too.
        p.canonicalize().ok()
    };
    let (t, b) = (abs(target)?, abs(base)?);
    let tc: Vec<Component> = t.components().collect();
    let bc: Vec<Component> = b.components().collect();
    let common = tc.iter().zip(&bc).take_while(|(x, y)| x == y).count();
    if common <= 1 {
        // Nothing shared but the root: the absolute path says more than a climb to it.
        return Some(t);
    }
    let mut out = PathBuf::new();
    for _ in common..bc.len() {
        out.push("..");
    }
    for c in &tc[common..] {
        out.push(c.as_os_str());
    }
    Some(out)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_written_elsewhere_still_finds_its_dbc() {
        let root = std::env::temp_dir().join(format!("lb-relocate-{}", std::process::id()));
        let (a, b) = (root.join("unit"), root.join("out/fitted"));
        std::fs::create_dir_all(&a).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        std::fs::write(a.join("bus.dbc"), crate::protocol::DBC).unwrap();
        let text = config::REFERENCE_TOML.replace("# dbc = \"my-launcher.dbc\"", "dbc = \"bus.dbc\"");
        assert!(text.contains("dbc = \"bus.dbc\""));
        let from = a.join("unit.toml");
        parse_config_at(&from, &text, &[]).unwrap();
        let moved = relocate_config(&text, &from, &b.join("fitted.toml")).unwrap();
        assert_eq!(config::dbc_path(&moved).as_deref(), Some("../../unit/bus.dbc"));
        // Beside the input, nothing changes.
        assert_eq!(relocate_config(&text, &from, &a.join("fitted.toml")).unwrap(), text);
        // Into a directory that does not exist: said, not written.
        let e = relocate_config(&text, &from, &root.join("nowhere/f.toml")).unwrap_err();
        assert_eq!(e.field(), Some("bus.dbc"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
