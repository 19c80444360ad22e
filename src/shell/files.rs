//! Config and plan files: read, then validated by the pure parsers (which name the file, line
//! and field of an error); a config written where it can be read back; and where outputs go:
//! a recording's name, a free name beside one that exists, whether the disk has room.

use crate::campaign::{self, Plan};
use crate::config::{self, BenchConfig, ConfigError, Location, Override};
use crate::shell::input;
use std::path::{Component, Path, PathBuf};

/// Reads and validates a bench config file.
pub fn load_config(path: &Path, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    let text = read_text(path, &input::CONFIG)?;
    parse_config_at(path, &text, overrides)
}

/// A TOML file of `kind` through the input layer; an error names the file and the kind.
fn read_text(path: &Path, kind: &input::Kind) -> Result<String, ConfigError> {
    input::read_text(path, kind).map_err(|source| ConfigError::Io {
        path: path.display().to_string(),
        what: kind.name,
        source,
    })
}

/// Validates config text as the file at `path` would be read: `[bus] dbc` relative to its
/// directory. The same loader reads a config and checks one about to be written.
pub fn parse_config_at(path: &Path, text: &str, overrides: &[Override]) -> Result<BenchConfig, ConfigError> {
    let origin = path.display().to_string();
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let loader = move |rel: &str| -> Result<(String, String), String> {
        let p = dir.join(rel);
        let shown = p.display().to_string();
        input::read_text(&p, &input::DBC)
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
    let text = read_text(path, &input::PLAN)?;
    campaign::parse_plan(&path.display().to_string(), &text)
}

/// `path`, or where it exists already, the first free `stem-N.ext` beside it (an earlier output
/// is evidence, never overwritten).
pub fn free_name(path: &Path) -> PathBuf {
    // A name is taken by anything there, a dangling link too (it is not written through).
    let taken = |p: &Path| std::fs::symlink_metadata(p).is_ok();
    if !taken(path) {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map_or("out".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    (2u64..)
        .map(|n| path.with_file_name(format!("{stem}-{n}{ext}")))
        .find(|p| !taken(p))
        .unwrap_or_else(|| path.to_path_buf())
}

/// The UTC calendar date and time of a Unix time: (year, month, day, hour, minute, second).
pub fn utc(unix_s: u64) -> (i64, i64, i64, u64, u64, u64) {
    let (days, secs) = (unix_s / 86_400, unix_s % 86_400);
    let (y, m, d) = crate::calendar::civil_from_days(days as i64);
    (y, i64::from(m), i64::from(d), secs / 3600, secs / 60 % 60, secs % 60)
}

/// The UTC date of a Unix time, e.g. `2026-12-16`.
pub fn utc_date(unix_s: u64) -> String {
    let (y, m, d, ..) = utc(unix_s);
    format!("{y:04}-{m:02}-{d:02}")
}

/// A file name for a recording started at `unix_s` (UTC), e.g.
/// `launchbench-20261216T154210Z.mcap`.
pub fn start_time_name(unix_s: u64) -> String {
    let (y, m, d, h, mi, s) = utc(unix_s);
    format!("launchbench-{y:04}{m:02}{d:02}T{h:02}{mi:02}{s:02}Z.mcap")
}

/// Below this much free space where a recording goes, it is warned about at start: a busy bus
/// records a few MB a minute, and a recording that fills the disk stops early.
pub const LOW_DISK_BYTES: u64 = 256 << 20;

/// Where `output` goes and how many bytes are free there, if that is less than
/// [`LOW_DISK_BYTES`] (None: enough, or it cannot be told).
pub fn low_free_space(output: &Path) -> Option<(PathBuf, u64)> {
    let dir = match output.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let free = crate::shell::socketcan::free_space(dir)?;
    (free < LOW_DISK_BYTES).then(|| (dir.to_path_buf(), free))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_time_names_are_utc_dates() {
        assert_eq!(start_time_name(0), "launchbench-19700101T000000Z.mcap");
        assert_eq!(start_time_name(1_797_435_730), "launchbench-20261216T154210Z.mcap");
        assert_eq!(start_time_name(951_782_400), "launchbench-20000229T000000Z.mcap");
        assert_eq!(utc_date(1_797_379_200), "2026-12-16");
    }

    #[test]
    fn a_name_that_exists_gets_the_next_free_number() {
        let dir = std::env::temp_dir().join(format!("files-free-name-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let demo = dir.join("demo.mcap");
        let _ = std::fs::remove_file(&demo);
        assert_eq!(free_name(&demo), demo, "a new name is itself");
        std::fs::write(&demo, b"x").unwrap();
        std::fs::write(dir.join("demo-2.mcap"), b"x").unwrap();
        assert_eq!(free_name(&demo), dir.join("demo-3.mcap"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
