//! The one place a CAN log file is told and read: its kind sniffed from its first bytes
//! ([`crate::can::log::sniff`], never its name), then read by its reader through the input
//! layer's bounds ([`input::CANDUMP`], [`input::ASC`], [`input::BLF`], [`input::MF4`]). `replay`, `identify`
//! (through [`super::reader`]), `survey` and `decode` read logs here.

use crate::can::log::{self, ChannelFrame, Log, LogKind, Position, Problem, Tally};
use crate::can::{asc, blf, candump, mdf4};
use crate::shell::input;
use std::io::BufRead;
use std::path::Path;

/// Why a log could not be read: said with its path, never quoting the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct LogReadError {
    pub path: String,
    pub message: String,
}

/// What a file that is none of the kinds is told: nothing of it quoted.
pub const NOT_A_LOG: &str = "neither an MCAP recording nor a candump log, a Vector ASC or BLF log or an MDF4 log (not a candump log: it does not start with a `(seconds.micros) iface ID#DATA` line; not ASC: no `date` or `base` header; not BLF: no `LOGG`; not MDF: no `MDF     `)";

/// The kind of the file at `path` by its first bytes; None for none that launchbench reads.
pub fn kind_of(path: &Path) -> std::io::Result<Option<LogKind>> {
    Ok(log::sniff(&input::head(path, log::SNIFF_BYTES)?))
}

/// The kind of a buffered stream by what it has buffered (standard input), not consuming it.
pub fn kind_of_stream(r: &mut dyn BufRead) -> std::io::Result<Option<LogKind>> {
    Ok(log::sniff(r.fill_buf()?))
}

/// Reads the candump, ASC, BLF or MF4 log at `path` (MCAP is [`super::reader`]'s); with `channel`,
/// only that channel's frames (an error naming those there if it has none of that name).
pub fn read(path: &Path, channel: Option<&str>) -> Result<Log, LogReadError> {
    let err = |message: String| LogReadError {
        path: path.display().to_string(),
        message,
    };
    let kind = kind_of(path).map_err(|e| err(format!("cannot read it: {e}")))?;
    let cannot = |kind: &input::Kind, e: std::io::Error| err(format!("cannot read the {}: {e}", kind.name));
    let mut log = match kind {
        Some(LogKind::Blf) => {
            let buf = input::read_bytes(path, &input::BLF).map_err(|e| cannot(&input::BLF, e))?;
            blf::read(&buf).ok_or_else(|| err(NOT_A_LOG.into()))?
        }
        Some(LogKind::Mf4) => {
            let buf = input::read_bytes(path, &input::MF4).map_err(|e| cannot(&input::MF4, e))?;
            mdf4::read(&buf).ok_or_else(|| err(NOT_A_LOG.into()))?
        }
        Some(LogKind::Asc) => {
            let r = input::reader(Some(path), &input::ASC).map_err(|e| cannot(&input::ASC, e))?;
            asc::read(r).map_err(|e| cannot(&input::ASC, e))?
        }
        Some(LogKind::Candump) => {
            let r = input::reader(Some(path), &input::CANDUMP).map_err(|e| cannot(&input::CANDUMP, e))?;
            from_candump(r).map_err(|e| cannot(&input::CANDUMP, e))?
        }
        Some(LogKind::Mcap) => return Err(err("an MCAP recording, not a CAN log".into())),
        None => return Err(err(NOT_A_LOG.into())),
    };
    if let Some(ch) = channel {
        if !log.keep_channel(ch) {
            return Err(err(format!(
                "no channel {} in this {} log; it has {}",
                crate::excerpt::excerpt(ch),
                log.kind.name(),
                channels_text(&log)
            )));
        }
    }
    Ok(log)
}

/// The candump, ASC or BLF log at `path` in figures (`inspect` of a log).
pub fn inspect(path: &Path) -> Result<log::LogSummary, LogReadError> {
    Ok(read(path, None)?.summary())
}

/// A candump log as a [`Log`]: its interfaces as channels.
pub fn from_candump(r: impl BufRead) -> std::io::Result<Log> {
    let (frames, bad) = candump::read_log(r)?;
    let mut log = Log::new(LogKind::Candump);
    log.anchor = "the log's own (unix) times".into();
    let mut last = None;
    for (i, (tf, iface)) in frames.into_iter().enumerate() {
        let channel = log.channel(&iface);
        // candump gives no line per frame here: the frame's number stands for its place.
        log.check_order(&mut last, tf.t_ns, Position::Line(i + 1));
        log.frames.push(ChannelFrame { tf, channel });
    }
    log.bad = Tally {
        count: bad.count,
        first: bad.first.map(|e| Problem {
            at: Position::Line(e.line),
            message: e.message,
        }),
    };
    Ok(log)
}

fn channels_text(log: &Log) -> String {
    if log.channels.is_empty() {
        return "no frames".into();
    }
    let names: Vec<String> = log
        .channels
        .iter()
        .map(|c| crate::excerpt::excerpt(c).to_string())
        .collect();
    format!(
        "channel{} {}",
        if names.len() == 1 { "" } else { "s" },
        names.join(", ")
    )
}

/// What reading a log found beside its frames, a line each: the channels (where several, and
/// none chosen), what the times count from, and each sort of problem with its first.
pub fn notes(log: &Log, chosen: Option<&str>) -> Vec<String> {
    let mut out = Vec::new();
    let kind = log.kind.name();
    if log.channels.len() > 1 && chosen.is_none() {
        out.push(format!(
            "{kind} log of {}: all read (--channel NAME reads one)",
            channels_text(log)
        ));
    }
    if log.kind != LogKind::Candump {
        out.push(format!("{kind} times count from {}", log.anchor));
    }
    out.extend(problem_lines(&log.problems()));
    out
}

/// Each sort of problem of a log, a line each: its count, what it is, and the first.
pub fn problem_lines(problems: &[log::ProblemCount]) -> Vec<String> {
    problems
        .iter()
        .map(|p| {
            format!(
                "{} {}; the first: {}",
                p.count,
                p.what,
                crate::excerpt::escape(&p.first)
            )
        })
        .collect()
}
