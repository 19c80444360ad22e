//! CAN logs of other tools, as the core reads them: which kind a log is (by its content, never
//! its name), the frames read from one with the bus (channel) each came on, and what could not
//! be read, counted with its position. The readers are [`super::candump`], [`super::asc`],
//! [`super::blf`] and [`super::mdf4`]; MCAP recordings are the shell's (`shell::reader`).

use super::frame::{FrameKind, TimedFrame};
use std::fmt;

/// What a log is, told by its first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LogKind {
    /// `candump -l` / `-L` text.
    Candump,
    /// Vector ASC text.
    Asc,
    /// Vector BLF (binary logging format).
    Blf,
    /// An MCAP recording (launchbench's own).
    Mcap,
    /// ASAM MDF 4 bus logging (`.mf4`).
    Mf4,
}

impl LogKind {
    pub fn name(self) -> &'static str {
        match self {
            LogKind::Candump => "candump",
            LogKind::Asc => "asc",
            LogKind::Blf => "blf",
            LogKind::Mcap => "mcap",
            LogKind::Mf4 => "mf4",
        }
    }
}

/// MCAP's magic (its first 8 bytes), kept here so that the core needs no MCAP library to tell one.
pub const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// How many bytes of a file [`sniff`] wants to see.
pub const SNIFF_BYTES: usize = 512;

/// The kind of a log from its first bytes ([`SNIFF_BYTES`] suffice), or None for none of them.
/// BLF, MCAP and MDF by their magic; the text kinds by their first line that is not blank: a candump
/// line starts with `(`, an ASC file with its `date` or `base` header (or a `//` comment).
pub fn sniff(head: &[u8]) -> Option<LogKind> {
    if head.starts_with(super::blf::MAGIC) {
        return Some(LogKind::Blf);
    }
    if head.starts_with(MCAP_MAGIC) {
        return Some(LogKind::Mcap);
    }
    if head.starts_with(super::mdf4::MAGIC) {
        return Some(LogKind::Mf4);
    }
    let text = head.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(head);
    let start = text.iter().position(|b| !b.is_ascii_whitespace())?;
    let line = &text[start..];
    if line[0] == b'(' {
        return Some(LogKind::Candump);
    }
    let word: Vec<u8> = line
        .iter()
        .take_while(|b| !b.is_ascii_whitespace())
        .map(u8::to_ascii_lowercase)
        .collect();
    match &word[..] {
        b"date" | b"base" => Some(LogKind::Asc),
        w if w.starts_with(b"//") => Some(LogKind::Asc),
        _ => None,
    }
}

/// Where in a log something was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Position {
    /// A text log's line, from 1.
    Line(usize),
    /// A byte offset in a binary log.
    Byte(u64),
    /// A byte offset in the inflated data of a BLF container, which starts at `container` in
    /// the file (objects may run on from one container into the next).
    Inflated { container: u64, offset: u64 },
}

impl fmt::Display for Position {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Position::Line(n) => write!(f, "line {n}"),
            Position::Byte(b) => write!(f, "byte {b}"),
            Position::Inflated { container, offset } => {
                write!(f, "byte {offset} inflated of the container at byte {container}")
            }
        }
    }
}

/// One thing of a log that was not a frame, or not in order.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{at}: {message}")]
pub struct Problem {
    pub at: Position,
    pub message: String,
}

/// Problems of one sort: how many, and the first (memory does not grow with a log of them).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tally {
    pub count: usize,
    pub first: Option<Problem>,
}

impl Tally {
    pub fn push(&mut self, at: Position, message: impl FnOnce() -> String) {
        self.count += 1;
        if self.first.is_none() {
            self.first = Some(Problem { at, message: message() });
        }
    }
}

/// A frame and the channel (bus) it was logged on: an index into [`Log::channels`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelFrame {
    pub tf: TimedFrame,
    pub channel: u16,
}

/// A log read: its frames in file order, its channels, and what was not read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Log {
    pub kind: LogKind,
    pub frames: Vec<ChannelFrame>,
    /// The channels' names as the log gives them (BLF, ASC: the channel number, from 1;
    /// candump: the interface), in order of first appearance.
    pub channels: Vec<String>,
    /// Lines or objects that should have been frames and were not (a bad field, a truncated
    /// or corrupt container).
    pub bad: Tally,
    /// Objects or events of a kind that carries no CAN frame (a BLF marker, an ASC statistic),
    /// skipped.
    pub skipped: Tally,
    /// Frames older than the one before them in the file (kept, in file order).
    pub backwards: Tally,
    /// What the times are counted from, in words (the file's start time, or none).
    pub anchor: String,
}

impl Log {
    pub fn new(kind: LogKind) -> Log {
        Log {
            kind,
            frames: Vec::new(),
            channels: Vec::new(),
            bad: Tally::default(),
            skipped: Tally::default(),
            backwards: Tally::default(),
            anchor: String::new(),
        }
    }

    /// The index of the channel named `name`, added if new (few channels: a scan is quickest).
    pub fn channel(&mut self, name: &str) -> u16 {
        if let Some(i) = self.channels.iter().position(|c| c == name) {
            return i as u16;
        }
        self.channels.push(name.to_string());
        (self.channels.len() - 1).min(u16::MAX as usize) as u16
    }

    /// Keeps the frames of the channel named `name` only; false if the log has no such channel.
    pub fn keep_channel(&mut self, name: &str) -> bool {
        let Some(i) = self.channels.iter().position(|c| c == name) else {
            return false;
        };
        self.frames.retain(|f| f.channel as usize == i);
        true
    }

    /// Counts a frame whose time is before the last one's.
    pub(crate) fn check_order(&mut self, last: &mut Option<u64>, t_ns: u64, at: Position) {
        if let Some(l) = *last {
            if t_ns < l {
                self.backwards.push(at, || format!("time goes back {} ns", l - t_ns));
            }
        }
        *last = Some(t_ns);
    }

    /// What the log holds, for `inspect`: its frames by channel and kind, the span of their
    /// times, how many identifiers, and what could not be read (per-identifier rates and
    /// candidate signals are `survey`'s).
    pub fn summary(&self) -> LogSummary {
        let mut channels: Vec<ChannelCount> = self
            .channels
            .iter()
            .map(|name| ChannelCount {
                name: name.clone(),
                frames: 0,
            })
            .collect();
        let mut s = LogSummary {
            kind: self.kind,
            anchor: self.anchor.clone(),
            frames: self.frames.len() as u64,
            ..LogSummary::default()
        };
        let mut ids = std::collections::HashSet::new();
        for cf in &self.frames {
            if let Some(c) = channels.get_mut(cf.channel as usize) {
                c.frames += 1;
            }
            let f = &cf.tf.frame;
            match f.kind {
                FrameKind::Error => s.error_frames += 1,
                FrameKind::Remote => s.remote_frames += 1,
                FrameKind::Data if f.fd => s.fd_frames += 1,
                FrameKind::Data => s.classic_frames += 1,
            }
            if f.kind != FrameKind::Error {
                ids.insert((f.id, f.extended));
                s.extended_frames += u64::from(f.extended);
            }
            s.start_ns = Some(s.start_ns.map_or(cf.tf.t_ns, |t: u64| t.min(cf.tf.t_ns)));
            s.end_ns = Some(s.end_ns.map_or(cf.tf.t_ns, |t: u64| t.max(cf.tf.t_ns)));
        }
        s.identifiers = ids.len() as u64;
        s.channels = channels;
        s.problems = self.problems();
        s
    }

    /// Each sort of problem met, with its count and the first.
    pub fn problems(&self) -> Vec<ProblemCount> {
        let mut out = Vec::new();
        for (tally, what) in [
            (&self.bad, "unreadable (not frames)"),
            (&self.skipped, "skipped (events or objects that carry no CAN frame)"),
            (&self.backwards, "frames whose time goes back"),
        ] {
            if let Some(first) = &tally.first {
                out.push(ProblemCount {
                    what,
                    count: tally.count as u64,
                    first: first.to_string(),
                });
            }
        }
        out
    }
}

/// A log in figures ([`Log::summary`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LogSummary {
    pub kind: LogKind,
    /// What the times count from, in words.
    pub anchor: String,
    pub frames: u64,
    pub channels: Vec<ChannelCount>,
    /// The earliest and latest frame's time (ns; unix where the log says its date).
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub classic_frames: u64,
    pub fd_frames: u64,
    pub remote_frames: u64,
    pub error_frames: u64,
    /// Of the data and remote frames, those with 29-bit identifiers.
    pub extended_frames: u64,
    /// Distinct identifiers (11- and 29-bit apart) of the data and remote frames.
    pub identifiers: u64,
    /// Each sort of problem met (unreadable, skipped, going back in time): its count, what it
    /// is in words, and the first.
    pub problems: Vec<ProblemCount>,
}

impl Default for LogSummary {
    fn default() -> Self {
        LogSummary {
            kind: LogKind::Candump,
            anchor: String::new(),
            frames: 0,
            channels: Vec::new(),
            start_ns: None,
            end_ns: None,
            classic_frames: 0,
            fd_frames: 0,
            remote_frames: 0,
            error_frames: 0,
            extended_frames: 0,
            identifiers: 0,
            problems: Vec::new(),
        }
    }
}

/// One channel's frames.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ChannelCount {
    pub name: String,
    pub frames: u64,
}

/// One sort of problem in a log: how many, and the first (its position and what was wrong).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ProblemCount {
    pub what: &'static str,
    pub count: u64,
    pub first: String,
}

/// Unix nanoseconds of a civil time (UTC), None out of range (before 1970, a bad field).
pub fn unix_ns(y: i64, mo: u32, d: u32, h: u32, mi: u32, s: u32, ns: u64) -> Option<u64> {
    if !(1970..=2500).contains(&y) || !(1..=12).contains(&mo) || !(1..=31).contains(&d) || h > 23 || mi > 59 || s > 60 {
        return None;
    }
    let days = u64::try_from(crate::calendar::days_from_civil(y, mo, d)).ok()?;
    let secs = days * 86_400 + h as u64 * 3600 + mi as u64 * 60 + s as u64;
    secs.checked_mul(1_000_000_000)?.checked_add(ns)
}

/// A time as the readers say it in [`Log::anchor`]: `2026-12-13 10:00:00.000 UTC`.
pub fn utc_text(t_ns: u64) -> String {
    let secs = t_ns / 1_000_000_000;
    let (y, m, d) = crate::calendar::civil_from_days((secs / 86_400) as i64);
    let s = secs % 86_400;
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}.{:03} UTC",
        s / 3600,
        s / 60 % 60,
        s % 60,
        t_ns % 1_000_000_000 / 1_000_000
    )
}

/// A log's frames with their channels' numbers (as BLF, ASC and MF4 name them), for the
/// writers' round trips.
#[cfg(test)]
pub(crate) fn numbered_frames(log: &Log) -> Vec<(super::frame::TimedFrame, u16)> {
    log.frames
        .iter()
        .map(|f| (f.tf, log.channels[f.channel as usize].parse().unwrap()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn sniffs_by_content() {
        assert_eq!(sniff(b"LOGG\x90\0\0\0"), Some(LogKind::Blf));
        assert_eq!(sniff(MCAP_MAGIC), Some(LogKind::Mcap));
        assert_eq!(sniff(b"MDF     4.10    "), Some(LogKind::Mf4));
        assert_eq!(sniff(b"MDF 4.10"), None);
        assert_eq!(sniff(b"\n (1.0) can0 1#"), Some(LogKind::Candump));
        assert_eq!(
            sniff(b"date Wed Dec 13 10:00:00.000 2026\nbase hex"),
            Some(LogKind::Asc)
        );
        assert_eq!(sniff(b"\xEF\xBB\xBFDATE Mon"), Some(LogKind::Asc));
        assert_eq!(sniff(b"base hex  timestamps absolute"), Some(LogKind::Asc));
        assert_eq!(sniff(b"VERSION \"\""), None);
        assert_eq!(sniff(b"dated"), None);
        assert_eq!(sniff(b""), None);
    }

    #[test]
    fn a_summary_counts_frames_by_channel_and_kind_and_keeps_the_first_problem() {
        use crate::can::frame::Frame;
        let mut log = Log::new(LogKind::Asc);
        let (a, b) = (log.channel("1"), log.channel("2"));
        let at = |t_ns, frame| TimedFrame { t_ns, frame };
        let data = |id, extended, fd| Frame {
            id,
            extended,
            fd,
            len: 8,
            ..Frame::default()
        };
        for (t, frame, channel) in [
            (30, data(0x100, false, false), a),
            (10, data(0x100, false, false), a),
            (20, data(0x100, true, true), b),
            (
                40,
                Frame {
                    kind: FrameKind::Remote,
                    ..data(0x7FF, false, false)
                },
                b,
            ),
            (50, Frame::error(4, [0; 8]), a),
        ] {
            log.frames.push(ChannelFrame {
                tf: at(t, frame),
                channel,
            });
        }
        log.bad.push(Position::Line(7), || "no data".into());
        log.bad.push(Position::Line(9), || "no id".into());
        let s = log.summary();
        assert_eq!((s.frames, s.start_ns, s.end_ns), (5, Some(10), Some(50)));
        assert_eq!(
            s.channels
                .iter()
                .map(|c| (c.name.as_str(), c.frames))
                .collect::<Vec<_>>(),
            [("1", 3), ("2", 2)]
        );
        assert_eq!(
            (s.classic_frames, s.fd_frames, s.remote_frames, s.error_frames),
            (2, 1, 1, 1)
        );
        // 0x100 standard, 0x100 extended and 0x7FF: three identifiers, one of them 29-bit.
        assert_eq!((s.identifiers, s.extended_frames), (3, 1));
        assert_eq!(s.problems.len(), 1);
        assert_eq!(s.problems[0].count, 2);
        assert_eq!(s.problems[0].first, "line 7: no data");
        assert_eq!(Log::new(LogKind::Blf).summary().start_ns, None);
    }

    #[test]
    fn civil_dates() {
        assert_eq!(unix_ns(1970, 1, 1, 0, 0, 0, 0), Some(0));
        assert_eq!(unix_ns(2023, 11, 14, 22, 13, 20, 0), Some(1_700_000_000_000_000_000));
        assert_eq!(utc_text(1_700_000_000_123_000_000), "2023-11-14 22:13:20.123 UTC");
        assert_eq!(unix_ns(1969, 12, 31, 0, 0, 0, 0), None);
    }

    proptest! {
        #[test]
        fn sniff_never_panics(b in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = sniff(&b);
        }
    }
}
