//! The one input layer: every file a command reads is opened here. Only regular files are read
//! (`/dev/null` reads as empty, and `-` is standard input where a command takes it); each kind of
//! input has a size bound, and text logs a line-length bound, declared once in [`KINDS`], so a
//! path to `/dev/zero`, a FIFO, `/proc/self/environ` or a huge file is refused before it costs
//! memory or reaches an error message.
//!
//! Errors are `io::Error`s that say what was wrong with the file (never what it holds); the
//! caller names the path and the kind, as it does for a file that cannot be opened.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};
use std::path::Path;

/// A kind of input and its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kind {
    /// What a file of this kind is, as errors name it ("DBC", "bench config").
    pub name: &'static str,
    /// The largest file read whole; `None`: streamed, memory independent of the size.
    pub max_bytes: Option<u64>,
    /// The longest line of a text log read line by line (a longer one is a bad line, skipped
    /// without being held in memory).
    pub max_line: Option<usize>,
}

const MIB: u64 = 1 << 20;

/// A bench config (TOML, its signal map included): a few kB in practice.
pub const CONFIG: Kind = Kind {
    name: "bench config",
    max_bytes: Some(4 * MIB),
    max_line: None,
};
/// A DBC: a whole vehicle's is a few MB.
pub const DBC: Kind = Kind {
    name: "DBC",
    max_bytes: Some(16 * MIB),
    max_line: None,
};
/// An acceptance plan (TOML).
pub const PLAN: Kind = Kind {
    name: "campaign plan",
    max_bytes: Some(4 * MIB),
    max_line: None,
};
/// A `power.json` of `launchbench power --report`.
pub const POWER: Kind = Kind {
    name: "power report",
    max_bytes: Some(64 * MIB),
    max_line: None,
};
/// An MCAP recording: read whole (memory the file's size), so bounded.
pub const RECORDING: Kind = Kind {
    name: "MCAP recording",
    max_bytes: Some(4096 * MIB),
    max_line: None,
};
/// A candump log: streamed line by line (its line bound is the parser's).
pub const CANDUMP: Kind = Kind {
    name: "candump log",
    max_bytes: None,
    max_line: Some(crate::can::candump::MAX_LINE),
};

/// A Vector ASC log: streamed line by line (its line bound is the parser's).
pub const ASC: Kind = Kind {
    name: "Vector ASC log",
    max_bytes: None,
    max_line: Some(crate::can::asc::MAX_LINE),
};
/// A Vector BLF log: read whole (compressed, about a tenth of its frames' memory), so bounded;
/// each container is bounded again before it is inflated (`can::blf::MAX_INFLATED`).
pub const BLF: Kind = Kind {
    name: "Vector BLF log",
    max_bytes: Some(1024 * MIB),
    max_line: None,
};

/// An ASAM MDF 4 log (`.mf4`): read whole (uncompressed, about 30 bytes a frame), so bounded;
/// each DZ block is bounded again before it is inflated (`can::mdf4::MAX_INFLATED`).
pub const MF4: Kind = Kind {
    name: "MDF4 log",
    max_bytes: Some(4096 * MIB),
    max_line: None,
};

/// Every kind, for the README's table and its test.
pub const KINDS: [Kind; 9] = [CONFIG, DBC, PLAN, POWER, RECORDING, CANDUMP, ASC, BLF, MF4];

fn refused(why: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, why)
}

/// What `path` is, if it is not a file this layer reads.
fn not_a_file(path: &Path) -> io::Result<Option<String>> {
    use std::os::unix::fs::FileTypeExt;
    let meta = std::fs::metadata(path)?;
    let t = meta.file_type();
    let what = if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_char_device() || t.is_block_device() {
        // The one device read: as an empty file, as `cmd < /dev/null` would.
        if path.canonicalize().is_ok_and(|p| p == Path::new("/dev/null")) {
            return Ok(None);
        }
        "a device"
    } else if path
        .canonicalize()
        .is_ok_and(|p| p.starts_with("/proc") || p.starts_with("/sys"))
    {
        // Their sizes say 0 and their contents are the system's, not a user's input.
        "a kernel file (/proc, /sys)"
    } else {
        return Ok(None);
    };
    Ok(Some(format!("not a regular file but {what}")))
}

fn open_file(path: &Path) -> io::Result<File> {
    if let Some(why) = not_a_file(path)? {
        return Err(refused(why));
    }
    File::open(path)
}

/// Opens `path` as a file of `kind`: refused unless a regular file within the kind's size.
pub fn open(path: &Path, kind: &Kind) -> io::Result<File> {
    let file = open_file(path)?;
    let len = file.metadata()?.len();
    if let Some(max) = kind.max_bytes.filter(|&m| len > m) {
        return Err(refused(too_big(kind, max, Some(len))));
    }
    Ok(file)
}

fn too_big(kind: &Kind, max: u64, len: Option<u64>) -> String {
    let size = len.map_or("it grew while read to".to_string(), |l| format!("{l} bytes,"));
    format!("{size} more than {max} bytes (the {} bound)", kind.name)
}

/// The whole of a file of `kind` (one with a size bound).
pub fn read_bytes(path: &Path, kind: &Kind) -> io::Result<Vec<u8>> {
    let file = open(path, kind)?;
    let max = kind.max_bytes.unwrap_or(u64::MAX);
    let mut out = Vec::with_capacity(file.metadata().map_or(0, |m| m.len().min(max)) as usize);
    // One byte past the bound tells a file that grew while it was read.
    file.take(max.saturating_add(1)).read_to_end(&mut out)?;
    if out.len() as u64 > max {
        return Err(refused(too_big(kind, max, None)));
    }
    Ok(out)
}

/// The first `n` bytes of a regular file (fewer if it is shorter), to tell what it is before it
/// is read as one kind or another.
pub fn head(path: &Path, n: usize) -> io::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(n);
    open_file(path)?.take(n as u64).read_to_end(&mut out)?;
    Ok(out)
}

/// The whole of a text file of `kind`; not UTF-8 is "not a {kind}", quoting none of it.
pub fn read_text(path: &Path, kind: &Kind) -> io::Result<String> {
    String::from_utf8(read_bytes(path, kind)?).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "not a {}: not UTF-8 text (byte {})",
                kind.name,
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// A streamed input of `kind`: the file at `path`, or standard input for `-` (or no path).
pub fn reader(path: Option<&Path>, kind: &Kind) -> io::Result<Box<dyn BufRead>> {
    match path {
        None => Ok(Box::new(io::stdin().lock())),
        Some(p) if p.as_os_str() == "-" => Ok(Box::new(io::stdin().lock())),
        Some(p) => Ok(Box::new(BufReader::with_capacity(1 << 16, open(p, kind)?))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("lb-input-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn only_regular_files_are_read() {
        let dir = scratch("kinds");
        for (p, says) in [
            (dir.as_path(), "a directory"),
            (Path::new("/dev/zero"), "a device"),
            (Path::new("/proc/self/environ"), "a kernel file"),
        ] {
            let e = read_text(p, &DBC).unwrap_err().to_string();
            assert!(
                e.starts_with("not a regular file but ") && e.contains(says),
                "{p:?}: {e}"
            );
        }
        assert_eq!(read_text(Path::new("/dev/null"), &DBC).unwrap(), "");
        let f = dir.join("ok.dbc");
        std::fs::write(&f, "VERSION \"\"").unwrap();
        assert_eq!(read_text(&f, &DBC).unwrap(), "VERSION \"\"");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_above_its_kinds_bound_is_refused_unread() {
        let dir = scratch("big");
        let f = dir.join("big.toml");
        let file = File::create(&f).unwrap();
        file.set_len(CONFIG.max_bytes.unwrap() + 1).unwrap();
        let e = read_text(&f, &CONFIG).unwrap_err().to_string();
        assert_eq!(e, "4194305 bytes, more than 4194304 bytes (the bench config bound)");
        let bin = dir.join("bin.dbc");
        std::fs::write(&bin, b"BO_ \xff\xfe").unwrap();
        let e = read_text(&bin, &DBC).unwrap_err().to_string();
        assert_eq!(e, "not a DBC: not UTF-8 text (byte 4)");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
