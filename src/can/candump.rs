//! candump log files (`candump -l` / `candump -L`): `(1700000000.123456) vcan0 123#DEADBEEF`.
//!
//! One frame per line: the receive time in seconds with microseconds, the interface, and the
//! frame in candump's compact form (`ID#DATA`, `ID#R` for remote frames; IDs of 8 hex digits are
//! extended, with bit 29 set they are error frames). CAN FD lines (`ID##FDATA`) are not classic
//! CAN: they are reported as errors like any other unreadable line, never a panic.

use super::frame::{Frame, FrameKind, TimedFrame};
use std::io::{self, BufRead, Write};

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
        .ok_or_else(|| format!("`{ts}` is not a (seconds.micros) timestamp"))?;
    let (sec, frac) = ts.split_once('.').unwrap_or((ts, "0"));
    let sec = digits(sec).ok_or_else(|| format!("bad timestamp seconds `{sec}`"))?;
    if frac.is_empty() || frac.len() > 9 {
        return Err(format!("bad timestamp fraction `{frac}`"));
    }
    let frac_ns =
        digits(frac).ok_or_else(|| format!("bad timestamp fraction `{frac}`"))? * 10u64.pow(9 - frac.len() as u32);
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

/// Parses candump's compact frame form.
pub fn parse_frame(body: &str) -> Result<Frame, String> {
    let (id_hex, data) = body.split_once('#').ok_or_else(|| format!("`{body}` is not ID#DATA"))?;
    if data.starts_with('#') {
        return Err("CAN FD frame (ID##...): classic CAN only".into());
    }
    if id_hex.is_empty() || id_hex.len() > 8 {
        return Err(format!("bad id `{id_hex}`"));
    }
    let raw = u32::from_str_radix(id_hex, 16).map_err(|_| format!("bad id `{id_hex}`"))?;
    let extended = id_hex.len() > 3;
    let error = extended && raw & 0x2000_0000 != 0;
    let id = if extended { raw & 0x1FFF_FFFF } else { raw };
    if !extended && id > 0x7FF {
        return Err(format!("standard id `{id_hex}` above 0x7FF"));
    }
    if let Some(rest) = data.strip_prefix('R') {
        let len = if rest.is_empty() {
            0
        } else {
            rest.parse::<u8>().map_err(|_| format!("bad remote length `{rest}`"))?
        };
        return Ok(Frame {
            id,
            extended,
            kind: FrameKind::Remote,
            len: len.min(8),
            data: [0; 8],
        });
    }
    // Hex digits, optionally separated by dots (`candump -a`), without allocating: decode runs
    // this for every line of logs of millions.
    let bad = || format!("bad data `{data}` (up to 8 bytes of hex)");
    let mut bytes = [0u8; 8];
    let mut nibbles = 0usize;
    for c in data.bytes().filter(|&c| c != b'.') {
        let v = (c as char).to_digit(16).ok_or_else(bad)? as u8;
        if nibbles == 16 {
            return Err(bad());
        }
        bytes[nibbles / 2] |= if nibbles % 2 == 0 { v << 4 } else { v };
        nibbles += 1;
    }
    if nibbles % 2 != 0 {
        return Err(bad());
    }
    let hex_len = nibbles;
    let kind = if error { FrameKind::Error } else { FrameKind::Data };
    let id = if error { id & !0x2000_0000 } else { id };
    Ok(Frame {
        id,
        extended: extended && !error,
        kind,
        len: (hex_len / 2) as u8,
        data: bytes,
    })
}

/// Frames of a log with the interface each was logged on.
pub type LoggedFrames = Vec<(TimedFrame, String)>;

/// Reads a whole log: good frames, and the errors of the lines that were not.
pub fn read_log(r: impl BufRead) -> io::Result<(LoggedFrames, Vec<LogError>)> {
    let mut frames = Vec::new();
    let mut errors = Vec::new();
    for (i, line) in r.split(b'\n').enumerate() {
        let line = line?;
        // A line that is not text is a bad line like any other, not the end of the log.
        let Ok(line) = std::str::from_utf8(&line) else {
            errors.push(LogError {
                line: i + 1,
                message: "not UTF-8 text".into(),
            });
            continue;
        };
        if line.trim().is_empty() {
            continue;
        }
        match parse_line(line) {
            Ok((f, iface)) => frames.push((f, iface.to_string())),
            Err(message) => errors.push(LogError { line: i + 1, message }),
        }
    }
    Ok((frames, errors))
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
        writeln!(
            self.out,
            "({}.{:06}) {} {}",
            f.t_ns / 1_000_000_000,
            (f.t_ns % 1_000_000_000) / 1000,
            self.iface,
            f.frame
        )
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_candump_lines() {
        let (f, iface) = parse_line("(1700000000.123456) vcan0 110#10270000000000A0").unwrap();
        assert_eq!(iface, "vcan0");
        assert_eq!(f.t_ns, 1_700_000_000_123_456_000);
        assert_eq!(f.frame.id, 0x110);
        assert_eq!(f.frame.payload(), &[0x10, 0x27, 0, 0, 0, 0, 0, 0xA0]);
        let (e, _) = parse_line("(1.000001) can0 20000004#0004000000000000").unwrap();
        assert_eq!(e.frame.kind, FrameKind::Error);
        assert_eq!(e.frame.id, 4);
        let (x, _) = parse_line("(1.5) can0 1ABCDEF0#").unwrap();
        assert!(x.frame.extended && x.frame.len == 0);
        let (r, _) = parse_line("(2.0) can0 123#R").unwrap();
        assert_eq!(r.frame.kind, FrameKind::Remote);
    }

    #[test]
    fn bad_lines_are_errors() {
        for bad in [
            "",
            "1.0 vcan0 123#00",
            "(1.0) vcan0",
            "(1.0) vcan0 800#00",
            "(1.0) vcan0 123#0",
            "(1.0) vcan0 123##1AA",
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

    proptest::proptest! {
        /// Any classic data frame, written as a log line and read back, is the same frame at
        /// the same microsecond; a line of random bytes is an error or a frame, never a panic.
        #[test]
        fn any_frame_round_trips(id in 0u32..0x2000_0000, ext in proptest::bool::ANY, len in 0usize..=8,
                                 data in proptest::array::uniform8(0u8..), us in 0u64..4_000_000_000_000_000) {
            let id = if ext { id } else { id & 0x7FF };
            let mut f = Frame::data(id, &data[..len]).unwrap();
            f.extended = ext || id > 0x7FF;
            let tf = TimedFrame { t_ns: us * 1000, frame: f };
            let mut buf = Vec::new();
            LogWriter::new(&mut buf, "can0").write(&tf).unwrap();
            let (back, _) = parse_line(std::str::from_utf8(&buf).unwrap().trim_end()).unwrap();
            proptest::prop_assert_eq!(back, tf);
        }

        #[test]
        fn random_lines_never_panic(line in "\\PC{0,60}") {
            let _ = parse_line(&line);
        }
    }
}
