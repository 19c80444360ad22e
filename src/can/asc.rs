//! Vector ASC logs (text), as python-can and Vector's tools write them.
//!
//! A header (`date Wed Dec 13 10:00:00.123 2026`, `base hex  timestamps absolute`,
//! `internal events logged`), an optional `Begin Triggerblock <date>`, then one event a line:
//! classic frames `0.001000 1  123x  Rx   d 8 00 11 22 33 44 55 66 77` (`x`: an extended id;
//! `r` for a remote frame), error frames `0.002000 1  ErrorFrame`, CAN FD frames
//! `0.003000 CANFD 1 Rx 123  [name] 1 0 9 12 00 … <duration> <length> <flags> …`.
//!
//! Times: `timestamps absolute` counts each from the measurement's start, `relative` from the
//! event before it. The start is the last `Begin Triggerblock` date, else the `date` header
//! (python-can writes the file's creation there), read as UTC: ASC names no time zone. With
//! neither, times count from 0. Lines are bounded and never panic; what is not a frame is
//! counted with its line number.

use super::candump::{LineReader, LogLine};
use super::frame::{is_fd_len, Frame, FrameKind, TimedFrame, CLASSIC_MAX_DATA};
use super::log::{self, ChannelFrame, Log, LogKind, Position};
use std::io::{self, BufRead};

/// The longest line read (a CAN FD line of 64 bytes with its trailing fields is under 500).
pub const MAX_LINE: usize = 4096;

/// Reads an ASC log whole, line by line (lines of at most [`MAX_LINE`] bytes).
pub fn read(r: impl BufRead) -> io::Result<Log> {
    let mut a = Asc::new();
    let mut lines = LineReader::new(r, MAX_LINE);
    loop {
        // Numbered before it is read: the reader lends the line.
        let at = Position::Line(lines.number() + 1);
        let Some(line) = lines.next_line()? else { break };
        match line {
            LogLine::TooLong(n) => a
                .log
                .bad
                .push(at, || format!("{n} bytes long: a line is at most {MAX_LINE}")),
            LogLine::Text(t) => match std::str::from_utf8(t) {
                Ok(s) => a.line(s, at),
                Err(_) => a.log.bad.push(at, || "not UTF-8 text".into()),
            },
        }
    }
    Ok(a.finish())
}

/// An ASC log's reading state.
pub struct Asc {
    log: Log,
    hex: bool,
    relative: bool,
    start_ns: Option<u64>,
    /// The last event's time (relative timestamps add up from it).
    last_rel_ns: u64,
    last: Option<u64>,
}

impl Default for Asc {
    fn default() -> Self {
        Self::new()
    }
}

impl Asc {
    pub fn new() -> Asc {
        Asc {
            log: Log::new(LogKind::Asc),
            hex: true,
            relative: false,
            start_ns: None,
            last_rel_ns: 0,
            last: None,
        }
    }

    pub fn finish(mut self) -> Log {
        self.log.anchor = match self.start_ns {
            Some(t) => format!(
                "the log's start date, {} (ASC names no zone: read as UTC)",
                log::utc_text(t)
            ),
            None => "0 (no date in the log): times are since the measurement's start".into(),
        };
        self.log
    }

    /// One line (without its newline).
    pub fn line(&mut self, line: &str, at: Position) {
        let line = line.trim_start_matches('\u{feff}').trim();
        if line.is_empty() || line.starts_with("//") {
            return;
        }
        let mut words = line.split_ascii_whitespace();
        let first = words.next().unwrap_or_default();
        let lower = first.to_ascii_lowercase();
        match lower.as_str() {
            "date" => {
                // A trigger block's date, which python-can gives the first frame's time, wins.
                if self.start_ns.is_none() {
                    match parse_date(words) {
                        Some(t) => self.start_ns = Some(t),
                        None => self.log.bad.push(at, || "a `date` it cannot read".into()),
                    }
                }
                return;
            }
            "base" => {
                self.hex = !words.next().is_some_and(|w| w.eq_ignore_ascii_case("dec"));
                let mut rest = words.skip_while(|w| !w.eq_ignore_ascii_case("timestamps"));
                rest.next();
                self.relative = rest.next().is_some_and(|w| w.eq_ignore_ascii_case("relative"));
                return;
            }
            "begin" => {
                let mut rest = words.skip_while(|w| !w.eq_ignore_ascii_case("triggerblock"));
                rest.next();
                if let Some(t) = parse_date(rest) {
                    self.start_ns = Some(t);
                }
                return;
            }
            "end" | "internal" | "no" => return,
            _ => {}
        }
        let Some(ts) = seconds_ns(first) else {
            self.log.skipped.push(at, || "not an event".into());
            return;
        };
        let rel = if self.relative {
            self.last_rel_ns.saturating_add(ts)
        } else {
            ts
        };
        self.last_rel_ns = rel;
        let rest: Vec<&str> = words.collect();
        match self.event(&rest) {
            Ok(Some((channel, frame))) => {
                let Some(t_ns) = rel.checked_add(self.start_ns.unwrap_or(0)) else {
                    self.log.bad.push(at, || "timestamp out of range".into());
                    return;
                };
                let channel = self.log.channel(channel);
                self.log.check_order(&mut self.last, t_ns, at);
                self.log.frames.push(ChannelFrame {
                    tf: TimedFrame { t_ns, frame },
                    channel,
                });
            }
            Ok(None) => {
                if !(rest.first().is_some_and(|w| w.eq_ignore_ascii_case("start")) && rest.len() == 3) {
                    self.log.skipped.push(at, || "an event that is not a CAN frame".into());
                }
            }
            Err(why) => self.log.bad.push(at, || why),
        }
    }

    fn number(&self, s: &str) -> Option<u32> {
        if s.is_empty() || s.len() > 10 {
            return None;
        }
        u32::from_str_radix(s, if self.hex { 16 } else { 10 }).ok()
    }

    fn ident(&self, s: &str) -> Result<(u32, bool), String> {
        let (digits, extended) = match s.strip_suffix(['x', 'X']) {
            Some(d) => (d, true),
            None => (s, false),
        };
        let id = self
            .number(digits)
            .ok_or_else(|| format!("bad id `{}`", crate::excerpt::excerpt(s)))?;
        let max = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if id > max {
            return Err(format!("id `{}` out of range", crate::excerpt::excerpt(s)));
        }
        Ok((id, extended))
    }

    fn bytes(&self, f: &mut Frame, data: &[&str]) -> Result<(), String> {
        let len = f.len as usize;
        if data.len() < len {
            return Err(format!("{len} data bytes declared, {} given", data.len()));
        }
        for (b, s) in f.data.iter_mut().zip(&data[..len]) {
            *b = self
                .number(s)
                .and_then(|v| u8::try_from(v).ok())
                .ok_or_else(|| format!("bad data byte `{}`", crate::excerpt::excerpt(s)))?;
        }
        Ok(())
    }

    /// The words after a timestamp: a frame and its channel, None for an event that is no frame.
    fn event<'a>(&self, w: &[&'a str]) -> Result<Option<(&'a str, Frame)>, String> {
        let Some(&first) = w.first() else {
            return Ok(None);
        };
        if first.eq_ignore_ascii_case("canfd") {
            return self.fd_event(&w[1..]);
        }
        if !first.bytes().all(|b| b.is_ascii_digit()) || w.len() < 2 {
            return Ok(None);
        }
        let channel = first;
        if w[1].eq_ignore_ascii_case("errorframe") {
            return Ok(Some((channel, Frame::error(0, [0; 8]))));
        }
        // `ID Rx|Tx d|r DLC DATA…`; other events of a channel (statistics, chip states) are none.
        if w.len() < 4 || !(w[2].eq_ignore_ascii_case("rx") || w[2].eq_ignore_ascii_case("tx")) {
            return Ok(None);
        }
        let (id, extended) = self.ident(w[1])?;
        let mut f = Frame {
            id,
            extended,
            ..Default::default()
        };
        let dlc = |s: Option<&&str>| {
            s.and_then(|s| self.number(s))
                .map(|d| (d as usize).min(CLASSIC_MAX_DATA) as u8)
        };
        match w[3] {
            "d" | "D" => {
                f.len = dlc(w.get(4)).ok_or("bad dlc")?;
                self.bytes(&mut f, w.get(5..).unwrap_or_default())?;
            }
            "r" | "R" => {
                f.kind = FrameKind::Remote;
                f.len = dlc(w.get(4)).unwrap_or(0);
            }
            other => {
                return Err(format!(
                    "`{}`: neither d (data) nor r (remote)",
                    crate::excerpt::excerpt(other)
                ))
            }
        }
        Ok(Some((channel, f)))
    }

    /// `CHANNEL Rx|Tx ID [NAME] BRS ESI DLC LEN DATA… [DURATION LENGTH FLAGS …]`.
    fn fd_event<'a>(&self, w: &[&'a str]) -> Result<Option<(&'a str, Frame)>, String> {
        if w.len() < 3 {
            return Err("a CANFD line cut short".into());
        }
        let channel = w[0];
        if !channel.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!("bad channel `{}`", crate::excerpt::excerpt(channel)));
        }
        if w[2].eq_ignore_ascii_case("errorframe") {
            return Ok(Some((channel, Frame::error(0, [0; 8]))));
        }
        let (id, extended) = self.ident(w[2])?;
        // A symbolic name may stand between the id and BRS, as in python-can's reader.
        let mut i = 3;
        if w.get(i).is_some_and(|s| !s.bytes().all(|b| b.is_ascii_digit())) {
            i += 1;
        }
        let field = |k: usize| w.get(i + k).copied().ok_or("a CANFD line cut short");
        let flag = |s: &str| match s {
            "0" => Ok(false),
            "1" => Ok(true),
            _ => Err(format!("bad flag `{}`", crate::excerpt::excerpt(s))),
        };
        let (brs, esi) = (flag(field(0)?)?, flag(field(1)?)?);
        let dlc = u8::from_str_radix(field(2)?, 16).map_err(|_| "bad dlc")?;
        let len: usize = field(3)?.parse().map_err(|_| "bad data length")?;
        let data = w.get(i + 4..).unwrap_or_default();
        // Bit 12 of the flags after the data is EDL: without it the line is a classic frame.
        let fd = data
            .get(len.saturating_add(2))
            .and_then(|s| u32::from_str_radix(s, 16).ok())
            .is_none_or(|fl| fl & 0x1000 != 0);
        let mut f = Frame {
            id,
            extended,
            fd,
            brs: fd && brs,
            esi: fd && esi,
            ..Default::default()
        };
        if len == 0 && dlc != 0 && !fd {
            f.kind = FrameKind::Remote;
            f.len = dlc.min(8);
            return Ok(Some((channel, f)));
        }
        if (fd && !is_fd_len(len)) || (!fd && len > CLASSIC_MAX_DATA) {
            return Err(format!("a frame of {len} data bytes"));
        }
        f.len = len as u8;
        self.bytes(&mut f, data)?;
        Ok(Some((channel, f)))
    }
}

/// Seconds with up to 9 decimals (`0.001000`) as ns, exactly.
fn seconds_ns(s: &str) -> Option<u64> {
    let (sec, frac) = s.split_once('.')?;
    if sec.is_empty() || sec.len() > 10 || frac.is_empty() || frac.len() > 9 {
        return None;
    }
    let digits = |d: &str| {
        d.bytes()
            .try_fold(0u64, |n, c| c.is_ascii_digit().then(|| n * 10 + (c - b'0') as u64))
    };
    Some(digits(sec)? * 1_000_000_000 + digits(frac)? * 10u64.pow(9 - frac.len() as u32))
}

const MONTHS: [(&str, u32); 16] = [
    ("jan", 1),
    ("feb", 2),
    ("mar", 3),
    ("mär", 3),
    ("apr", 4),
    ("may", 5),
    ("mai", 5),
    ("jun", 6),
    ("jul", 7),
    ("aug", 8),
    ("sep", 9),
    ("oct", 10),
    ("okt", 10),
    ("nov", 11),
    ("dec", 12),
    ("dez", 12),
];

/// `[Weekday] Month Day H:M:S[.ms] [am|pm] Year` as unix ns (UTC).
pub fn parse_date<'a>(words: impl Iterator<Item = &'a str>) -> Option<u64> {
    let w: Vec<&str> = words.take(7).collect();
    let month_of = |s: &str| {
        let s = s.to_lowercase();
        MONTHS.iter().find(|(m, _)| s.starts_with(m)).map(|&(_, n)| n)
    };
    let start = (0..2).find(|&i| w.get(i).and_then(|s| month_of(s)).is_some())?;
    let month = month_of(w[start])?;
    let day: u32 = w.get(start + 1)?.parse().ok()?;
    let time = w.get(start + 2)?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, ""));
    let mut hms = hms.split(':').map(|x| x.parse::<u32>().ok());
    let (mut h, mi, s) = (hms.next()??, hms.next()??, hms.next()??);
    let mut k = start + 3;
    match w.get(k).map(|s| s.to_ascii_lowercase()).as_deref() {
        Some("am") => {
            h %= 12;
            k += 1;
        }
        Some("pm") => {
            h = h % 12 + 12;
            k += 1;
        }
        _ => {}
    }
    let year: i64 = w.get(k)?.parse().ok()?;
    let frac_ns = if frac.is_empty() {
        0
    } else if frac.len() <= 9 && frac.bytes().all(|b| b.is_ascii_digit()) {
        frac.parse::<u64>().ok()? * 10u64.pow(9 - frac.len() as u32)
    } else {
        return None;
    };
    log::unix_ns(year, month, day, h, mi, s, frac_ns)
}

/// A whole ASC log of `frames` ([`Writer`]'s layout), its start the earliest frame's
/// millisecond. For tests.
pub fn write(frames: &[(TimedFrame, u16)]) -> String {
    let start = frames.iter().map(|(f, _)| f.t_ns).min().unwrap_or(0);
    let mut w = Writer::new(Vec::new(), start).expect("writing to memory");
    for (tf, ch) in frames {
        w.frame(tf, *ch).expect("writing to memory");
    }
    String::from_utf8(w.finish().expect("writing to memory")).expect("ASC is ASCII")
}

/// An ASC writer, streamed, in python-can's layout: `date` and `Begin Triggerblock` of the
/// start's millisecond, times since then to the microsecond, `x` for extended ids, CANFD lines
/// with their flags. Error frames carry no details in ASC.
pub struct Writer<W: io::Write> {
    out: W,
    start: u64,
}

impl<W: io::Write> Writer<W> {
    /// Writes the header. `start`: the earliest frame's time (a frame before it is dated at the
    /// start).
    pub fn new(mut out: W, start: u64) -> io::Result<Self> {
        let start = start - start % 1_000_000;
        let secs = start / 1_000_000_000;
        let (y, m, d) = crate::calendar::civil_from_days((secs / 86_400) as i64);
        let names = [
            "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
        ];
        let s = secs % 86_400;
        let date = format!(
            "Mon {} {d:02} {:02}:{:02}:{:02}.{:03} {y}",
            names[m as usize - 1],
            s / 3600,
            s / 60 % 60,
            s % 60,
            start % 1_000_000_000 / 1_000_000
        );
        write!(
            out,
            "date {date}\nbase hex  timestamps absolute\ninternal events logged\nBegin Triggerblock {date}\n   0.000000 Start of measurement\n"
        )?;
        Ok(Writer { out, start })
    }

    pub fn frame(&mut self, tf: &TimedFrame, ch: u16) -> io::Result<()> {
        let rel = tf.t_ns.saturating_sub(self.start);
        let t = format!("{}.{:06}", rel / 1_000_000_000, rel % 1_000_000_000 / 1000);
        let f = &tf.frame;
        let id = format!("{:X}{}", f.id, if f.extended { "x" } else { "" });
        let data: Vec<String> = f.payload().iter().map(|b| format!("{b:02X}")).collect();
        let out = &mut self.out;
        match (f.kind, f.fd) {
            (FrameKind::Error, _) => writeln!(out, "{t} {ch}  ErrorFrame"),
            (FrameKind::Remote, _) => writeln!(out, "{t} {ch}  {id:<15} Rx   r {:x}", f.len),
            (_, true) => writeln!(
                out,
                "{t} CANFD {ch:>3} Rx   {id:>8}                                  {} {} {:x} {:>2} {} 0 0 {:>8X} 0 0 0 0 0",
                f.brs as u8,
                f.esi as u8,
                super::frame::fd_dlc(f.len as usize).unwrap_or(0),
                f.len,
                data.join(" "),
                0x1000 | (f.brs as u32) << 13 | (f.esi as u32) << 14
            ),
            _ => writeln!(out, "{t} {ch}  {id:<15} Rx   d {:x} {}", f.len, data.join(" ")),
        }
    }

    /// The trailer; the output.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.write_all(b"End TriggerBlock\n")?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reads_vector_and_python_can_lines() {
        let text = "date Wed Dec 13 10:00:00.250 am 2026\n\
                    base hex  timestamps absolute\n\
                    no internal events logged\n\
                    // version 13.0.0\n\
                    Begin TriggerBlock Wed Dec 13 10:00:00.500 am 2026\n\
                    \x20  0.000000 Start of measurement\n\
                    \x20  0.001000 1  123             Rx   d 8 00 11 22 33 44 55 66 77  Length = 0 BitCount = 0 ID = 291\n\
                    \x20  0.002000 2  18DAF110x       Tx   d 2 AB CD\n\
                    \x20  0.003000 1  ErrorFrame\n\
                    \x20  0.004000 CANFD   1 Rx        7FF                                  1 0 9 12 00 01 02 03 04 05 06 07 08 09 0A 0B        0    0     3000        0        0        0        0        0\n\
                    \x20  0.005000 CANFD   1 Rx        100  SomeName  0 1 2  2 AA BB 0 0 2000 0\n\
                    \x20  0.005500 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\n\
                    \x20  0.006000 1  124             Rx   r 4\n\
                    \x20  0.000500 1  125             Rx   d 1 GG\n\
                    \x20  0.000700 1  125             Rx   d 1 01\n\
                    End TriggerBlock\n";
        let log = read(text.as_bytes()).unwrap();
        let t0 = log::unix_ns(2026, 12, 13, 10, 0, 0, 500_000_000).unwrap();
        assert_eq!(
            log.anchor,
            "the log's start date, 2026-12-13 10:00:00.500 UTC (ASC names no zone: read as UTC)"
        );
        let f: Vec<_> = log
            .frames
            .iter()
            .map(|c| {
                (
                    c.tf.t_ns - t0,
                    c.tf.frame.to_string(),
                    log.channels[c.channel as usize].as_str(),
                )
            })
            .collect();
        assert_eq!(
            f,
            [
                (1_000_000, "123#0011223344556677".into(), "1"),
                (2_000_000, "18DAF110#ABCD".into(), "2"),
                (3_000_000, "20000000#0000000000000000".into(), "1"),
                (4_000_000, "7FF##1000102030405060708090A0B".into(), "1"),
                (5_000_000, "100#AABB".into(), "1"),
                (6_000_000, "124#R".into(), "1"),
                (700_000, "125#01".into(), "1"),
            ]
        );
        assert_eq!(log.bad.count, 1);
        assert_eq!(log.bad.first.unwrap().to_string(), "line 14: bad data byte `GG`");
        assert_eq!(log.skipped.count, 1);
        assert_eq!(log.skipped.first.unwrap().at, Position::Line(12));
        assert_eq!(log.backwards.count, 1);
        assert_eq!(
            log.backwards.first.unwrap().to_string(),
            "line 15: time goes back 5300000 ns"
        );
    }

    #[test]
    fn relative_decimal_and_undated_logs() {
        let text = "base dec timestamps relative\n0.001000 1 291 Rx d 2 10 255\n0.001000 1 292 Rx d 1 1\n";
        let log = read(text.as_bytes()).unwrap();
        assert_eq!(log.frames[0].tf.t_ns, 1_000_000);
        assert_eq!(log.frames[1].tf.t_ns, 2_000_000);
        assert_eq!(log.frames[0].tf.frame.to_string(), "123#0AFF");
        assert!(log.anchor.starts_with("0 (no date"));
        assert_eq!(
            parse_date("Mi Dez 13 14:05:06 2026".split(' ')),
            log::unix_ns(2026, 12, 13, 14, 5, 6, 0)
        );
        assert_eq!(
            parse_date("Wed Dec 13 12:05:06.5 am 2026".split(' ')),
            log::unix_ns(2026, 12, 13, 0, 5, 6, 500_000_000)
        );
    }

    #[test]
    fn a_data_length_at_the_integer_limit_is_a_bad_line() {
        // Found by tests/fuzz.rs: the flags' position after the data overflowed.
        let text = "0.001 CANFD 1 Rx 123 1 0 f 18446744073709551615 00\n";
        let log = read(text.as_bytes()).unwrap();
        assert!(log.frames.is_empty());
        assert_eq!(log.bad.count, 1, "{:?}", log.bad);
    }

    proptest! {
        /// Frames written and read back: the same frames, times (to the µs) and channels.
        #[test]
        fn round_trips(t0 in 1_600_000_000_000_000u64..1_900_000_000_000_000, fs in proptest::collection::vec((crate::can::frame::any_frame(false), 0u64..10_000_000, 1u16..4), 0..100)) {
            let mut t = t0 * 1000;
            let fs: Vec<(TimedFrame, u16)> = fs.into_iter().map(|(frame, dt, ch)| { t += dt * 1000; (TimedFrame { t_ns: t, frame }, ch) }).collect();
            let log = read(write(&fs).as_bytes()).unwrap();
            prop_assert_eq!(&log.bad, &Default::default());
            prop_assert_eq!(log.skipped.count, 0);
            let back: Vec<(TimedFrame, u16)> = log.frames.iter().map(|f| (f.tf, log.channels[f.channel as usize].parse().unwrap())).collect();
            prop_assert_eq!(back, fs);
        }

        #[test]
        fn arbitrary_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..600)) {
            let _ = read(&b[..]).unwrap();
        }

        /// Lines shaped like events, with any fields: a frame or a counted problem, never a panic.
        #[test]
        fn event_like_lines_never_panic(ts in "[0-9]{1,4}\\.[0-9]{1,10}", kind in "(CANFD [0-9]{1,2}|[0-9]{1,2})", rest in "[ 0-9A-Fa-fxXRrdDTx]{0,80}") {
            let text = format!("date Mon Jan 1 00:00:00 2026\n{ts} {kind} {rest}\n");
            let log = read(text.as_bytes()).unwrap();
            prop_assert!(log.frames.len() + log.bad.count + log.skipped.count == 1);
        }
    }
}
