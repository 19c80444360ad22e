//! candump log files (`candump -l` / `candump -L`): `(1700000000.123456) vcan0 123#DEADBEEF`.
//!
//! One frame per line: the receive time in seconds with microseconds, the interface, and the
//! frame in candump's compact form (`ID#DATA`, `ID#R` for remote frames; IDs of 8 hex digits are
//! extended, with bit 29 set they are error frames). CAN FD frames are `ID##FDATA`: `##`, one
//! hex nibble of flags (1 = bit rate switch, 2 = error state indicator), then up to 64 bytes in
//! a length FD allows. Unreadable lines are errors with their line number, never a panic.

use super::frame::{is_fd_len, Frame, FrameKind, TimedFrame, CLASSIC_MAX_DATA, MAX_DATA};
use crate::excerpt::excerpt as ex;
use std::io::{self, BufRead, Write};

/// The longest line read as a log line (a CAN FD line with 64 bytes dotted is under 260): a
/// longer one is a bad line, skipped without being held in memory.
pub const MAX_LINE: usize = 4096;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct LogError {
    pub line: usize,
    pub message: String,
}

/// Parses one log line into (frame with time, interface).
pub fn parse_line(line: &str) -> Result<(TimedFrame, &str), String> {
    let mut parts = line.split_ascii_whitespace();
    let ts = parts.next().ok_or("empty line")?;
    let ts = ts
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| format!("`{}` is not a (seconds.micros) timestamp", ex(ts)))?;
    let (sec, frac) = ts.split_once('.').unwrap_or((ts, "0"));
    let sec = digits(sec).ok_or_else(|| format!("bad timestamp seconds `{}`", ex(sec)))?;
    if frac.is_empty() || frac.len() > 9 {
        return Err(format!("bad timestamp fraction `{}`", ex(frac)));
    }
    let frac_ns = digits(frac).ok_or_else(|| format!("bad timestamp fraction `{}`", ex(frac)))?
        * 10u64.pow(9 - frac.len() as u32);
    let iface = parts.next().ok_or("missing interface")?;
    let body = parts.next().ok_or("missing frame")?;
    let frame = parse_frame(body)?;
    let t_ns = sec
        .checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(frac_ns))
        .ok_or("timestamp out of range")?;
    Ok((TimedFrame { t_ns, frame }, iface))
}

/// A decimal number of ASCII digits only (no sign, no space), without overflow.
fn digits(s: &str) -> Option<u64> {
    if s.is_empty() || s.len() > 19 {
        return None;
    }
    s.bytes()
        .try_fold(0u64, |n, c| c.is_ascii_digit().then(|| n * 10 + (c - b'0') as u64))
}

/// Parses candump's compact frame form: `ID#DATA`, `ID#R`, CAN FD `ID##FDATA` (`F` one hex
/// nibble of flags: bit 0 BRS, bit 1 ESI; bit 2, FDF, as newer kernels report it, is implied).
pub fn parse_frame(body: &str) -> Result<Frame, String> {
    let (id_hex, data) = body
        .split_once('#')
        .ok_or_else(|| format!("`{}` is not ID#DATA", ex(body)))?;
    if id_hex.is_empty() || id_hex.len() > 8 {
        return Err(format!("bad id `{}`", ex(id_hex)));
    }
    let raw = u32::from_str_radix(id_hex, 16).map_err(|_| format!("bad id `{}`", ex(id_hex)))?;
    let extended = id_hex.len() > 3;
    let error = extended && raw & 0x2000_0000 != 0;
    let id = if extended { raw & 0x1FFF_FFFF } else { raw };
    if !extended && id > 0x7FF {
        return Err(format!("standard id `{id_hex}` above 0x7FF"));
    }
    let (fd, flags, data) = match data.strip_prefix('#') {
        Some(rest) => {
            let mut c = rest.chars();
            let flags = c
                .next()
                .and_then(|f| f.to_digit(16))
                .ok_or_else(|| format!("CAN FD frame `{}`: no flags nibble after `##`", ex(body)))?;
            if error {
                return Err(format!("`{}`: an error frame is not a CAN FD frame", ex(body)));
            }
            (true, flags as u8, c.as_str())
        }
        None => (false, 0, data),
    };
    if !fd {
        if let Some(rest) = data.strip_prefix('R') {
            let len = if rest.is_empty() {
                0
            } else {
                rest.parse::<u8>()
                    .map_err(|_| format!("bad remote length `{}`", ex(rest)))?
            };
            return Ok(Frame {
                id,
                extended,
                kind: FrameKind::Remote,
                len: len.min(8),
                ..Default::default()
            });
        }
    }
    // Hex digits, optionally separated by dots (`candump -a`), without allocating: decode runs
    // this for every line of logs of millions.
    let max = if fd { MAX_DATA } else { CLASSIC_MAX_DATA };
    let bad = || format!("bad data `{}` (up to {max} bytes of hex)", ex(data));
    // Written into the frame in place: a frame is 76 bytes, and this runs per line.
    let mut f = Frame {
        id: if error { id & !0x2000_0000 } else { id },
        extended: extended && !error,
        kind: if error { FrameKind::Error } else { FrameKind::Data },
        fd,
        brs: flags & 0x1 != 0,
        esi: flags & 0x2 != 0,
        ..Default::default()
    };
    let mut nibbles = 0usize;
    for c in data.bytes().filter(|&c| c != b'.') {
        let v = (c as char).to_digit(16).ok_or_else(bad)? as u8;
        if nibbles == 2 * max {
            return Err(bad());
        }
        f.data[nibbles / 2] |= if nibbles % 2 == 0 { v << 4 } else { v };
        nibbles += 1;
    }
    if nibbles % 2 != 0 {
        return Err(bad());
    }
    let len = nibbles / 2;
    if fd && !is_fd_len(len) {
        return Err(format!(
            "CAN FD frame of {len} bytes: FD allows 0-8, 12, 16, 20, 24, 32, 48, 64"
        ));
    }
    f.len = len as u8;
    Ok(f)
}

/// Frames of a log with the interface each was logged on.
pub type LoggedFrames = Vec<(TimedFrame, String)>;

/// The lines of a log that were not frames: how many, and the first (memory does not grow
/// with a log of bad lines).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BadLines {
    pub count: usize,
    pub first: Option<LogError>,
}

impl BadLines {
    pub fn push(&mut self, e: LogError) {
        self.count += 1;
        self.first.get_or_insert(e);
    }
    pub fn len(&self) -> usize {
        self.count
    }
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }
    pub fn first(&self) -> Option<&LogError> {
        self.first.as_ref()
    }
}

/// One line of a log as [`LineReader`] gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLine<'a> {
    /// The line's bytes, without its newline.
    Text(&'a [u8]),
    /// A line longer than the bound, of this many bytes, skipped.
    TooLong(u64),
}

/// Lines of at most `max` bytes: a longer one is given as its length, its bytes never held,
/// so a log of one 1 GB line costs no more memory than one of short ones.
pub struct LineReader<R> {
    r: R,
    max: usize,
    buf: Vec<u8>,
    number: usize,
}

impl<R: BufRead> LineReader<R> {
    pub fn new(r: R, max: usize) -> Self {
        LineReader {
            r,
            max,
            buf: Vec::with_capacity(256),
            number: 0,
        }
    }

    /// The number (from 1) of the line last given.
    pub fn number(&self) -> usize {
        self.number
    }

    pub fn next_line(&mut self) -> io::Result<Option<LogLine<'_>>> {
        self.buf.clear();
        let (mut len, mut too_long, mut any) = (0u64, false, false);
        loop {
            let avail = match self.r.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if avail.is_empty() {
                if !any {
                    return Ok(None);
                }
                break;
            }
            any = true;
            let (chunk, used, done) = match avail.iter().position(|&b| b == b'\n') {
                Some(i) => (&avail[..i], i + 1, true),
                None => (avail, avail.len(), false),
            };
            len += chunk.len() as u64;
            if !too_long {
                if self.buf.len() + chunk.len() > self.max {
                    too_long = true;
                    self.buf.clear();
                } else {
                    self.buf.extend_from_slice(chunk);
                }
            }
            self.r.consume(used);
            if done {
                break;
            }
        }
        self.number += 1;
        Ok(Some(if too_long {
            LogLine::TooLong(len)
        } else {
            LogLine::Text(&self.buf)
        }))
    }
}

/// Why a line of a log is not a frame, or None for one that is (or is blank): the frame.
pub fn read_line(line: LogLine<'_>, max: usize) -> Result<Option<(TimedFrame, &str)>, String> {
    let bytes = match line {
        LogLine::TooLong(n) => return Err(format!("{n} bytes long: a log line is at most {max}")),
        LogLine::Text(b) => b,
    };
    // A line that is not text is a bad line like any other, not the end of the log.
    let line = std::str::from_utf8(bytes).map_err(|_| "not UTF-8 text".to_string())?;
    if line.trim().is_empty() {
        return Ok(None);
    }
    parse_line(line).map(Some)
}

/// Whether a log's first line that is not blank starts like a candump line (`(` of its
/// timestamp): a file that does not is not a candump log, and none of it is quoted.
pub fn starts_like_log(head: &[u8]) -> bool {
    head.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'(')
}

/// Reads a whole log: good frames, and the lines that were not ([`MAX_LINE`] bytes at most).
pub fn read_log(r: impl BufRead) -> io::Result<(LoggedFrames, BadLines)> {
    read_log_inner(r, false).map(|l| l.unwrap_or_default())
}

/// [`read_log`] of what should be a log file: None if its first line that is not blank does
/// not start like a candump line ([`starts_like_log`]; nothing more of it is read).
pub fn read_log_checked(r: impl BufRead) -> io::Result<Option<(LoggedFrames, BadLines)>> {
    read_log_inner(r, true)
}

fn read_log_inner(r: impl BufRead, checked: bool) -> io::Result<Option<(LoggedFrames, BadLines)>> {
    let mut frames = Vec::new();
    let mut errors = BadLines::default();
    let mut lines = LineReader::new(r, MAX_LINE);
    let mut first = checked;
    loop {
        let n = lines.number + 1;
        let Some(line) = lines.next_line()? else { break };
        if first {
            match line {
                LogLine::Text(t) if t.iter().all(u8::is_ascii_whitespace) => {}
                LogLine::Text(t) if starts_like_log(t) => first = false,
                _ => return Ok(None),
            }
        }
        match read_line(line, MAX_LINE) {
            Ok(Some((f, iface))) => frames.push((f, iface.to_string())),
            Ok(None) => {}
            Err(message) => errors.push(LogError { line: n, message }),
        }
    }
    Ok(Some((frames, errors)))
}

/// One `candump -l` line: `(seconds.micros) iface frame` (the time to the microsecond, cut).
fn write_line(out: &mut impl Write, f: &TimedFrame, iface: &str) -> io::Result<()> {
    writeln!(
        out,
        "({}.{:06}) {} {}",
        f.t_ns / 1_000_000_000,
        (f.t_ns % 1_000_000_000) / 1000,
        iface,
        f.frame
    )
}

/// A candump log sink.
pub struct LogWriter<W: Write> {
    out: W,
    iface: String,
}

impl<W: Write> LogWriter<W> {
    pub fn new(out: W, iface: &str) -> Self {
        LogWriter {
            out,
            iface: iface.to_string(),
        }
    }

    pub fn write(&mut self, f: &TimedFrame) -> io::Result<()> {
        write_line(&mut self.out, f, &self.iface)
    }

    /// A frame of another interface than the writer's (a log of several buses).
    pub fn write_on(&mut self, f: &TimedFrame, iface: &str) -> io::Result<()> {
        write_line(&mut self.out, f, iface)
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The sink, written into.
    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_candump_lines() {
        let (f, iface) = parse_line("(1700000000.123456) vcan0 110#10270000000000A0").unwrap();
        assert_eq!(iface, "vcan0");
        assert_eq!(f.t_ns, 1_700_000_000_123_456_000);
        assert_eq!(f.frame.id, 0x110);
        assert!(!f.frame.fd);
        assert_eq!(f.frame.payload(), &[0x10, 0x27, 0, 0, 0, 0, 0, 0xA0]);
        let (e, _) = parse_line("(1.000001) can0 20000004#0004000000000000").unwrap();
        assert_eq!(e.frame.kind, FrameKind::Error);
        assert_eq!(e.frame.id, 4);
        let (x, _) = parse_line("(1.5) can0 1ABCDEF0#").unwrap();
        assert!(x.frame.extended && x.frame.len == 0);
        let (r, _) = parse_line("(2.0) can0 123#R").unwrap();
        assert_eq!(r.frame.kind, FrameKind::Remote);
    }

    /// Lines as `candump -L` writes them for CAN FD frames (can-utils' `sprint_canframe`),
    /// read and written back unchanged.
    #[test]
    fn golden_fd_lines() {
        let cases: [(&str, u32, bool, bool, bool, usize); 6] = [
            ("(1700000000.000001) can0 123##1DEADBEEF", 0x123, false, true, false, 4),
            ("(1700000000.000002) can0 123##0", 0x123, false, false, false, 0),
            (
                "(1700000000.000003) can0 18DAF110##3000102030405060708090A0B",
                0x18DA_F110,
                true,
                true,
                true,
                12,
            ),
            (
                "(1700000000.000004) can0 7FF##2AABBCCDDEEFF0011",
                0x7FF,
                false,
                false,
                true,
                8,
            ),
            ("(1700000000.000005) can0 00000100##1", 0x100, true, true, false, 0),
            ("(1700000000.000006) can0 101##1", 0x101, false, true, false, 0),
        ];
        for (line, id, ext, brs, esi, len) in cases {
            let (f, iface) = parse_line(line).unwrap();
            assert_eq!(iface, "can0");
            let f0 = f.frame;
            assert!(f0.fd && f0.kind == FrameKind::Data, "{line}");
            assert_eq!(
                (f0.id, f0.extended, f0.brs, f0.esi, f0.len as usize),
                (id, ext, brs, esi, len),
                "{line}"
            );
            let mut out = Vec::new();
            LogWriter::new(&mut out, "can0").write(&f).unwrap();
            assert_eq!(String::from_utf8(out).unwrap().trim_end(), line);
        }
        // 64 bytes, dotted as `candump -a` separates them; FDF (4) in the flags, as newer
        // kernels report it, is implied and not kept.
        let data: String = (0..64).map(|b| format!("{b:02X}")).collect();
        let (f, _) = parse_line(&format!("(5.000000) can1 1FFFFFFF##5{data}")).unwrap();
        assert_eq!(f.frame.payload(), (0..64).collect::<Vec<u8>>());
        assert!(f.frame.brs && !f.frame.esi && f.frame.extended);
        assert_eq!(f.frame.to_string(), format!("1FFFFFFF##1{data}"));
        let (d, _) = parse_line("(5.0) can1 123##1DE.AD.BE.EF").unwrap();
        assert_eq!(d.frame.payload(), [0xDE, 0xAD, 0xBE, 0xEF]);
    }

    #[test]
    fn bad_lines_are_errors() {
        let long = format!("(1.0) vcan0 123##0{}", "00".repeat(65));
        let nine = format!("(1.0) vcan0 123##0{}", "00".repeat(9));
        for bad in [
            "",
            "1.0 vcan0 123#00",
            "(1.0) vcan0",
            "(1.0) vcan0 800#00",
            "(1.0) vcan0 123#0",
            "(1.0) vcan0 123#001122334455667788",
            "(1.0) vcan0 123##",
            "(1.0) vcan0 123##G00",
            "(1.0) vcan0 123##1A",
            "(1.0) vcan0 123##R",
            "(1.0) vcan0 20000004##0000",
            "(1.0) vcan0 800##0",
            &nine,
            &long,
            "(x) a 1#",
        ] {
            assert!(parse_line(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn writer_and_reader_round_trip() {
        let frames = [
            TimedFrame {
                t_ns: 1_700_000_000_000_001_000,
                frame: Frame::data(0x101, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            },
            TimedFrame {
                t_ns: 1_700_000_000_500_000_000,
                frame: Frame::data(0x1234567, &[0xAB]).unwrap(),
            },
            TimedFrame {
                t_ns: 1_700_000_000_600_000_000,
                frame: Frame::new_data(0x1234567, true, true, &[0xCD; 48]).unwrap(),
            },
        ];
        let mut buf = Vec::new();
        let mut w = LogWriter::new(&mut buf, "vcan0");
        for f in &frames {
            w.write(f).unwrap();
        }
        let (back, errors) = read_log(&buf[..]).unwrap();
        assert!(errors.is_empty());
        assert_eq!(back.iter().map(|(f, _)| *f).collect::<Vec<_>>(), frames);
    }

    #[test]
    fn a_long_line_is_skipped_unheld_and_bad_lines_are_counted_not_kept() {
        let mut log = b"(1.0) can0 123#00\n".to_vec();
        log.extend(std::iter::repeat_n(0u8, 3 * MAX_LINE));
        log.extend_from_slice(b"\n\nx\ny\n(2.0) can0 124#01");
        let mut r = LineReader::new(&log[..], MAX_LINE);
        assert!(matches!(r.next_line().unwrap(), Some(LogLine::Text(_))));
        assert_eq!(r.next_line().unwrap(), Some(LogLine::TooLong(3 * MAX_LINE as u64)));
        assert_eq!(r.number(), 2);
        let (frames, bad) = read_log(&log[..]).unwrap();
        assert_eq!(frames.len(), 2);
        assert_eq!(bad.len(), 3);
        let first = bad.first().unwrap();
        assert_eq!(first.line, 2);
        assert_eq!(
            first.message,
            format!("{} bytes long: a log line is at most {MAX_LINE}", 3 * MAX_LINE)
        );
        // What a bad line quotes is escaped and short.
        let e = parse_line(&format!("(1.0) can0 1\u{1b}[2J{}#00", "A".repeat(500))).unwrap_err();
        assert!(!e.contains('\u{1b}') && e.len() < 200, "{e}");
        assert!(starts_like_log(b"\n  (1.0) can0 1#"));
        assert!(!starts_like_log(b"VERSION") && !starts_like_log(b""));
    }

    /// The FD lengths, for the strategies.
    use crate::can::frame::FD_LENS;

    fn any_frame() -> impl Strategy<Value = Frame> {
        (
            0u32..0x2000_0000,
            any::<bool>(),
            any::<bool>(),
            0usize..16,
            proptest::collection::vec(any::<u8>(), 64),
            any::<bool>(),
            any::<bool>(),
        )
            .prop_map(|(id, ext, fd, len_i, data, brs, esi)| {
                let id = if ext { id } else { id & 0x7FF };
                let len = if fd { FD_LENS[len_i] } else { len_i.min(8) };
                let mut f = Frame::new_data(id, ext, fd, &data[..len]).expect("valid by construction");
                f.brs = fd && brs;
                f.esi = fd && esi;
                f
            })
    }

    proptest! {
        /// Any data frame — classic or FD, standard or extended, with any flags — written as a
        /// log line and read back, is the same frame at the same microsecond.
        #[test]
        fn any_frame_round_trips(f in any_frame(), us in 0u64..4_000_000_000_000_000) {
            let tf = TimedFrame { t_ns: us * 1000, frame: f };
            let mut buf = Vec::new();
            LogWriter::new(&mut buf, "can0").write(&tf).unwrap();
            let (back, _) = parse_line(std::str::from_utf8(&buf).unwrap().trim_end()).unwrap();
            prop_assert_eq!(back, tf);
        }

        /// A frame's compact form alone round-trips through `parse_frame`.
        #[test]
        fn compact_form_round_trips(f in any_frame()) {
            prop_assert_eq!(parse_frame(&f.to_string()).unwrap(), f);
        }

        #[test]
        fn random_lines_never_panic(line in "\\PC{0,60}") {
            let _ = parse_line(&line);
        }

        /// Lines that look like FD frames, with any id, flags and hex of any length: a frame of
        /// a valid FD length, or an error; never a panic.
        #[test]
        fn fd_like_lines_never_panic(id in "[0-9A-F]{1,9}", flags in "[0-9A-Za-z]?", hex in "[0-9A-F.]{0,140}") {
            let line = format!("(1.0) can0 {id}##{flags}{hex}");
            if let Ok((f, _)) = parse_line(&line) {
                prop_assert!(f.frame.fd && is_fd_len(f.frame.len as usize));
            }
        }
    }
}
