//! `export`: a recording (MCAP) or a CAN log of any kind written as another format, told by the
//! output's extension: ASAM MDF 4 (`.mf4`), Vector BLF (`.blf`), Vector ASC (`.asc`) or candump
//! (`.log`). An MCAP recording gives its raw frames, received (`/can/raw`) and sent
//! (`/can/sent`, direction Tx in MDF); a log its frames and channels. With a codec (a DBC or a
//! config's), an MDF export also gets one signal channel per decoded signal, with its unit, and
//! from a recording the twin's predictions (`/twin`) and residuals (`/residuals`) as channels.
//!
//! Written through [`super::output`]: whole or absent, never over an existing file without
//! `--force`, never over the input. MDF is streamed into its file (memory: the input and one
//! data block per channel group); BLF, ASC and candump are built in memory, then written.

use super::output::{OutputError, Outputs};
use crate::can::log::{Log, LogKind};
use crate::can::mdf4::{self, SignalId};
use crate::can::{asc, blf, candump, Codec, FrameKind, TimedFrame};
use crate::shell::{input, logs};
use std::io::{Seek, Write};
use std::path::Path;

/// An export's format, told by the output's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Mf4,
    Blf,
    Asc,
    Candump,
}

/// The extensions, as errors and `--help` list them.
pub const FORMATS: &str = ".mf4 (ASAM MDF 4.1 bus logging), .blf (Vector BLF), .asc (Vector ASC), .log (candump -l)";

impl Format {
    /// The format of `path` by its extension (any case); None for another.
    pub fn of(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "mf4" => Format::Mf4,
            "blf" => Format::Blf,
            "asc" => Format::Asc,
            "log" => Format::Candump,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Format::Mf4 => "mf4",
            Format::Blf => "blf",
            Format::Asc => "asc",
            Format::Candump => "candump",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{path}: the output's format is told by its extension, and `{ext}` is none of {FORMATS}")]
    Format { path: String, ext: String },
    #[error("{path}: signal channels (--dbc, --config) go into an .mf4 export only; a {format} file carries frames")]
    SignalsNeedMf4 { path: String, format: &'static str },
    #[error("{path}: {message}")]
    Read { path: String, message: String },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("{path}: writing the export: {source}")]
    Write { path: String, source: std::io::Error },
}

/// What to export.
pub struct ExportOptions<'a> {
    pub input: &'a Path,
    pub to: &'a Path,
    /// Decode signals with this codec into the MDF export.
    pub codec: Option<&'a Codec>,
    /// Of a log of several buses, only this channel.
    pub channel: Option<&'a str>,
    /// Replace an existing output.
    pub force: bool,
}

/// What an export wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ExportSummary {
    pub input: String,
    pub input_format: &'static str,
    pub output: String,
    pub format: Format,
    pub frames: u64,
    /// Of them, sent by the bench (an MCAP recording's `/can/sent`).
    pub frames_sent: u64,
    /// Signal channels written (decoded signals, the twin's predictions and residuals).
    pub signal_channels: usize,
    pub signal_samples: u64,
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    pub span_s: f64,
    /// Input messages or lines that could not be read (counted, said in `notes`).
    pub unreadable: u64,
    pub notes: Vec<String>,
}

/// One thing of the input, in its order.
enum Item<'a> {
    Frame {
        tf: TimedFrame,
        channel: u16,
        tx: bool,
    },
    /// A recorded series' sample: `/twin` or `/residuals`, its fields.
    Series {
        topic: &'static str,
        t_ns: u64,
        json: &'a [u8],
    },
}

/// The input, read.
enum Source {
    Mcap(Vec<u8>),
    Log(Box<Log>),
}

fn read_source(o: &ExportOptions<'_>) -> Result<(Source, LogKind), ExportError> {
    let shown = o.input.display().to_string();
    let err = |message: String| ExportError::Read {
        path: shown.clone(),
        message,
    };
    let kind = logs::kind_of(o.input)
        .map_err(|e| err(format!("cannot read it: {e}")))?
        .ok_or_else(|| err(logs::NOT_A_LOG.into()))?;
    if kind == LogKind::Mcap {
        if o.channel.is_some() {
            return Err(err(
                "--channel picks a bus of a CAN log; an MCAP recording has one".into()
            ));
        }
        let buf = input::read_bytes(o.input, &input::RECORDING)
            .map_err(|e| err(format!("cannot read the {}: {e}", input::RECORDING.name)))?;
        return Ok((Source::Mcap(buf), kind));
    }
    let log = logs::read(o.input, o.channel).map_err(|e| err(e.message))?;
    Ok((Source::Log(Box::new(log)), kind))
}

/// A `/can/raw` or `/can/sent` message's frame, fields borrowed (the hot path: no JSON tree).
#[derive(serde::Deserialize)]
struct RawJson<'a> {
    t_ns: u64,
    id: u32,
    kind: &'a str,
    len: u8,
    data: &'a str,
    extended: bool,
    #[serde(default)]
    fd: bool,
    #[serde(default)]
    brs: bool,
    #[serde(default)]
    esi: bool,
}

fn frame_of(m: &RawJson<'_>) -> Option<TimedFrame> {
    use crate::can::frame::{is_fd_len, CLASSIC_MAX_DATA, MAX_DATA};
    let kind = match m.kind {
        "data" => FrameKind::Data,
        "remote" => FrameKind::Remote,
        "error" => FrameKind::Error,
        _ => return None,
    };
    let max = if m.fd { MAX_DATA } else { CLASSIC_MAX_DATA };
    if m.len as usize > max || (m.fd && !is_fd_len(m.len as usize)) {
        return None;
    }
    let hex = m.data.as_bytes();
    if hex.len() % 2 != 0 || hex.len() / 2 > m.len as usize {
        return None;
    }
    let mut data = [0u8; MAX_DATA];
    let nib = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    for (i, b) in data.iter_mut().enumerate().take(hex.len() / 2) {
        *b = nib(hex[2 * i])? << 4 | nib(hex[2 * i + 1])?;
    }
    Some(TimedFrame {
        t_ns: m.t_ns,
        frame: crate::can::Frame {
            id: m.id,
            extended: m.extended,
            kind,
            len: m.len,
            fd: m.fd,
            brs: m.fd && m.brs,
            esi: m.fd && m.esi,
            data,
        },
    })
}

/// Every item of the input to `each`, in its order; the count of unreadable messages and notes.
fn visit(
    source: &Source,
    mut each: impl FnMut(Item<'_>) -> std::io::Result<()>,
) -> std::io::Result<(u64, Vec<String>)> {
    let mut notes = Vec::new();
    match source {
        Source::Log(log) => {
            for f in &log.frames {
                // BLF, ASC and MDF name channels by number; candump by interface: its place.
                let channel = log.channels[f.channel as usize].parse::<u16>().unwrap_or(f.channel + 1);
                each(Item::Frame {
                    tf: f.tf,
                    channel,
                    tx: false,
                })?;
            }
            notes.extend(logs::notes(log, None));
            Ok((log.bad.count as u64, notes))
        }
        Source::Mcap(buf) => {
            let mut bad = 0u64;
            let mut first_bad: Option<String> = None;
            let mut failed: Option<std::io::Error> = None;
            let mut order = Reorder::default();
            let walked = super::mcap_in::messages(buf, |m| {
                if failed.is_some() {
                    return;
                }
                let item = match m.topic {
                    "/can/raw" | "/can/sent" => {
                        match serde_json::from_slice::<RawJson<'_>>(m.data)
                            .ok()
                            .as_ref()
                            .and_then(frame_of)
                        {
                            Some(tf) => {
                                let tx = m.topic == "/can/sent";
                                if let Err(e) =
                                    order.push(tf, tx, &mut |tf, tx| each(Item::Frame { tf, channel: 1, tx }))
                                {
                                    failed = Some(e);
                                }
                                return;
                            }
                            None => {
                                bad += 1;
                                first_bad.get_or_insert_with(|| {
                                    format!("{} message {} is not a frame", m.topic, m.sequence)
                                });
                                return;
                            }
                        }
                    }
                    "/twin" => Item::Series {
                        topic: "/twin",
                        t_ns: m.log_time,
                        json: m.data,
                    },
                    "/residuals" => Item::Series {
                        topic: "/residuals",
                        t_ns: m.log_time,
                        json: m.data,
                    },
                    _ => return,
                };
                if let Err(e) = each(item) {
                    failed = Some(e);
                }
            });
            if failed.is_none() {
                if let Err(e) = order.finish(&mut |tf, tx| each(Item::Frame { tf, channel: 1, tx })) {
                    failed = Some(e);
                }
            }
            if let Some(e) = failed {
                return Err(e);
            }
            if let Err(e) = walked {
                notes.push(format!("the recording is cut short: read up to where it stops ({e})"));
            }
            if let Some(b) = first_bad {
                notes.push(format!("{bad} messages unreadable; the first: {b}"));
            }
            if order.late > 0 {
                notes.push(format!(
                    "{} frames recorded more than {} s after later ones, written where they were recorded",
                    order.late,
                    REORDER_WINDOW_NS as f64 * 1e-9
                ));
            }
            Ok((bad, notes))
        }
    }
}

/// How far back in time a recording's frames may come and still be put in time order.
const REORDER_WINDOW_NS: u64 = 1_000_000_000;

/// A recording's frames in time order. The recorder writes a frame when the bench handles it,
/// so its received and sent frames interleave a little out of time order (a sent status 0.9 ms
/// before the last received frame written; 19 µs in a demo), while a bus log's readers (and
/// asammdf) expect time to go forward. Frames are held until one 1 s later has come, so memory
/// stays bounded; one later than that is written where it was (and counted).
#[derive(Default)]
struct Reorder {
    held: std::collections::VecDeque<(TimedFrame, bool)>,
    newest_ns: u64,
    released_ns: u64,
    late: u64,
}

impl Reorder {
    fn push(
        &mut self,
        tf: TimedFrame,
        tx: bool,
        out: &mut impl FnMut(TimedFrame, bool) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        if tf.t_ns < self.released_ns {
            self.late += 1;
            return out(tf, tx);
        }
        // Nearly sorted: the place is found from the back in a step or two.
        let at = self
            .held
            .iter()
            .rposition(|(h, _)| h.t_ns <= tf.t_ns)
            .map_or(0, |i| i + 1);
        self.held.insert(at, (tf, tx));
        self.newest_ns = self.newest_ns.max(tf.t_ns);
        while let Some(&(front, _)) = self.held.front() {
            if front.t_ns.saturating_add(REORDER_WINDOW_NS) > self.newest_ns {
                break;
            }
            let (f, tx) = self.held.pop_front().expect("just seen");
            self.released_ns = f.t_ns;
            out(f, tx)?;
        }
        Ok(())
    }

    fn finish(&mut self, out: &mut impl FnMut(TimedFrame, bool) -> std::io::Result<()>) -> std::io::Result<()> {
        while let Some((f, tx)) = self.held.pop_front() {
            out(f, tx)?;
        }
        Ok(())
    }
}

/// A field name's unit by its suffix (`_mps2` → m/s^2), as the recording names them.
fn unit_of(field: &str) -> &'static str {
    let suffix = field.rsplit('_').next().unwrap_or("");
    match suffix {
        "m" => "m",
        "mps" => "m/s",
        "mps2" => "m/s^2",
        "pa" => "Pa",
        "kg" => "kg",
        _ => "",
    }
}

/// Counts and times over what was written.
#[derive(Default)]
struct Tally {
    frames: u64,
    sent: u64,
    samples: u64,
    first: Option<u64>,
    last: Option<u64>,
}

impl Tally {
    fn frame(&mut self, tf: &TimedFrame, tx: bool) {
        self.frames += 1;
        self.sent += tx as u64;
        self.first = Some(self.first.map_or(tf.t_ns, |f| f.min(tf.t_ns)));
        self.last = Some(self.last.map_or(tf.t_ns, |l| l.max(tf.t_ns)));
    }
}

/// The MDF export's state: the writer, started at the first item's time, and its channels.
struct Mf4Sink<'c, W: Write + Seek> {
    out: Option<W>,
    w: Option<mdf4::Writer<W>>,
    codec: Option<&'c Codec>,
    /// Per message (the codec's index), per signal: its channel once it had a value.
    decoded: Vec<Vec<Option<SignalId>>>,
    /// `/twin` and `/residuals` fields: (topic, field) → channel.
    series: Vec<(&'static str, String, SignalId)>,
    values: Vec<f64>,
    channels: usize,
}

impl<'c, W: Write + Seek> Mf4Sink<'c, W> {
    fn writer(&mut self, t_ns: u64) -> std::io::Result<&mut mdf4::Writer<W>> {
        if self.w.is_none() {
            let out = self.out.take().expect("the output, once");
            self.w = Some(mdf4::Writer::new(out, t_ns)?);
        }
        Ok(self.w.as_mut().expect("just made"))
    }

    fn item(&mut self, item: Item<'_>, tally: &mut Tally) -> std::io::Result<()> {
        match item {
            Item::Frame { tf, channel, tx } => {
                self.writer(tf.t_ns)?.frame(&tf, channel, tx)?;
                tally.frame(&tf, tx);
                // Decoded signals of received data frames only (as `decode` does them).
                if let (Some(codec), false, FrameKind::Data) = (self.codec, tx, tf.frame.kind) {
                    let Ok(mi) = codec.decode_indexed(&tf.frame, &mut self.values) else {
                        return Ok(());
                    };
                    let m = &codec.messages()[mi];
                    if self.decoded.len() <= mi {
                        self.decoded.resize(mi + 1, Vec::new());
                    }
                    if self.decoded[mi].len() < m.signals.len() {
                        self.decoded[mi].resize(m.signals.len(), None);
                    }
                    for (si, s) in m.signals.iter().enumerate() {
                        let v = self.values[si];
                        // A multiplexed signal not in this frame: no sample.
                        if v.is_nan() {
                            continue;
                        }
                        let id = match self.decoded[mi][si] {
                            Some(id) => id,
                            None => {
                                let w = self.w.as_mut().expect("made by the frame");
                                let comment = format!(
                                    "signal {} of message {} (0x{:X}), decoded by the DBC",
                                    s.name, m.name, m.id
                                );
                                let id = w.add_signal(&format!("{}.{}", m.name, s.name), &s.unit, &comment);
                                self.decoded[mi][si] = Some(id);
                                self.channels += 1;
                                id
                            }
                        };
                        self.w.as_mut().expect("made by the frame").signal(id, tf.t_ns, v)?;
                        tally.samples += 1;
                    }
                }
            }
            Item::Series { topic, t_ns, json } => {
                let Ok(serde_json::Value::Object(fields)) = serde_json::from_slice(json) else {
                    return Ok(());
                };
                self.writer(t_ns)?;
                let prefix = if topic == "/twin" { "twin" } else { "residual" };
                for (k, v) in fields {
                    let Some(x) = v.as_f64() else { continue };
                    let id = match self.series.iter().find(|(t, f, _)| *t == topic && *f == k) {
                        Some(s) => s.2,
                        None => {
                            let comment = if topic == "/twin" {
                                "the digital twin's prediction at the measured position (/twin)"
                            } else {
                                "measured minus the twin's prediction (/residuals)"
                            };
                            let w = self.w.as_mut().expect("made above");
                            let id = w.add_signal(&format!("{prefix}.{k}"), unit_of(&k), comment);
                            self.series.push((topic, k.clone(), id));
                            self.channels += 1;
                            id
                        }
                    };
                    self.w.as_mut().expect("made above").signal(id, t_ns, x)?;
                    tally.samples += 1;
                }
            }
        }
        Ok(())
    }

    fn finish(mut self) -> std::io::Result<()> {
        // An input without frames or samples: an empty file starting at 0.
        self.writer(0)?;
        self.w.take().expect("made").finish()?;
        Ok(())
    }
}

/// Exports `o.input` to `o.to`, in the format of its extension.
pub fn export(o: &ExportOptions<'_>) -> Result<ExportSummary, ExportError> {
    let to = o.to.display().to_string();
    let format = Format::of(o.to).ok_or_else(|| ExportError::Format {
        path: crate::excerpt::escape(&to),
        ext: o.to.extension().map_or("(none)".into(), |e| {
            format!(".{}", crate::excerpt::excerpt(&e.to_string_lossy()))
        }),
    })?;
    if o.codec.is_some() && format != Format::Mf4 {
        return Err(ExportError::SignalsNeedMf4 {
            path: crate::excerpt::escape(&to),
            format: format.name(),
        });
    }
    let mut outputs = Outputs::new(o.force);
    outputs.claim(o.to, &[o.input])?;
    let (source, kind) = read_source(o)?;
    let write_err = |source: std::io::Error| ExportError::Write {
        path: crate::excerpt::escape(&to),
        source,
    };
    let mut tally = Tally::default();
    let (unreadable, notes, channels) = match format {
        Format::Mf4 => outputs.write_streamed(o.to, |file| {
            let mut sink = Mf4Sink {
                out: Some(file),
                w: None,
                codec: o.codec,
                decoded: Vec::new(),
                series: Vec::new(),
                values: Vec::new(),
                channels: 0,
            };
            let (bad, notes) = visit(&source, |item| sink.item(item, &mut tally)).map_err(write_err)?;
            let channels = sink.channels;
            sink.finish().map_err(write_err)?;
            Ok::<_, ExportError>((bad, notes, channels))
        })?,
        _ => {
            // BLF and ASC times count from a start in their header: the earliest frame's. A
            // log in memory tells it at once; a recording takes a first pass.
            let start_ns = match (&source, format) {
                (_, Format::Candump) => 0,
                (Source::Log(log), _) => log.frames.iter().map(|f| f.tf.t_ns).min().unwrap_or(0),
                (Source::Mcap(buf), _) => {
                    // The recorder logs each frame at its own time (log_time = t_ns): the
                    // summary's earliest message is at or before every frame. A recording cut
                    // short has no summary: the messages' headers, walked once without parsing
                    // a frame (8 s for an hour, up to where it stops).
                    let stats = mcap::Summary::read(buf).ok().flatten().and_then(|s| s.stats);
                    if let Some(st) = stats.filter(|st| st.message_count > 0) {
                        st.message_start_time
                    } else {
                        let mut min = u64::MAX;
                        let _ = super::mcap_in::messages(buf, |m| {
                            if matches!(m.topic, "/can/raw" | "/can/sent") {
                                min = min.min(m.log_time);
                            }
                        });
                        if min == u64::MAX {
                            0
                        } else {
                            min
                        }
                    }
                }
            };
            outputs.write_streamed(o.to, |file| {
                let mut sink = FrameSink::new(format, file, start_ns, &source).map_err(write_err)?;
                let (bad, notes) = visit(&source, |item| {
                    if let Item::Frame { tf, channel, tx } = item {
                        tally.frame(&tf, tx);
                        sink.frame(&tf, channel)?;
                    }
                    Ok(())
                })
                .map_err(write_err)?;
                sink.finish().map_err(write_err)?;
                Ok::<_, ExportError>((bad, notes, 0))
            })?
        }
    };
    outputs.commit()?;
    let span_s = match (tally.first, tally.last) {
        (Some(f), Some(l)) => (l - f) as f64 * 1e-9,
        _ => 0.0,
    };
    Ok(ExportSummary {
        input: o.input.display().to_string(),
        input_format: kind.name(),
        output: to,
        format,
        frames: tally.frames,
        frames_sent: tally.sent,
        signal_channels: channels,
        signal_samples: tally.samples,
        first_ns: tally.first,
        last_ns: tally.last,
        span_s,
        unreadable,
        notes,
    })
}

/// A BLF, ASC or candump export's writer, streamed.
enum FrameSink<'a, W: Write> {
    Blf(blf::Writer<W>),
    Asc(asc::Writer<W>),
    /// With the candump log's own interface names, if the input was one.
    Candump(candump::LogWriter<W>, &'a [String]),
}

impl<'a, W: Write> FrameSink<'a, W> {
    fn new(format: Format, out: W, start_ns: u64, source: &'a Source) -> std::io::Result<Self> {
        Ok(match format {
            Format::Blf => FrameSink::Blf(blf::Writer::new(out, start_ns, 128 << 10, true)?),
            Format::Asc => FrameSink::Asc(asc::Writer::new(out, start_ns)?),
            _ => {
                let names: &[String] = match source {
                    Source::Log(log) if log.kind == LogKind::Candump => &log.channels,
                    _ => &[],
                };
                FrameSink::Candump(candump::LogWriter::new(out, "can0"), names)
            }
        })
    }

    fn frame(&mut self, tf: &TimedFrame, ch: u16) -> std::io::Result<()> {
        match self {
            FrameSink::Blf(w) => w.frame(tf, ch),
            FrameSink::Asc(w) => w.frame(tf, ch),
            FrameSink::Candump(w, names) => match names.get((ch as usize).wrapping_sub(1)) {
                Some(n) => w.write_on(tf, n),
                None => w.write_on(tf, &format!("can{}", ch.saturating_sub(1))),
            },
        }
    }

    fn finish(self) -> std::io::Result<()> {
        match self {
            FrameSink::Blf(w) => w.finish().map(drop),
            FrameSink::Asc(w) => w.finish().map(drop),
            FrameSink::Candump(w, _) => {
                let mut out = w.into_inner();
                out.flush()
            }
        }
    }
}

/// The summary line: frames, channels, time span.
pub fn summary_line(s: &ExportSummary) -> String {
    let sent = if s.frames_sent > 0 {
        format!(" ({} sent by the bench)", s.frames_sent)
    } else {
        String::new()
    };
    let signals = if s.signal_channels > 0 {
        format!(", {} signal channels ({} samples)", s.signal_channels, s.signal_samples)
    } else {
        String::new()
    };
    let span = match s.first_ns {
        Some(f) => format!(", {:.3} s from {}", s.span_s, crate::can::log::utc_text(f)),
        None => String::new(),
    };
    format!(
        "export: {} {} → {} ({}): {} frames{sent}{signals}{span}",
        s.input_format,
        s.input,
        s.output,
        s.format.name(),
        s.frames
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recordings_frames_come_out_in_time_order_within_the_window_and_a_later_one_is_counted() {
        let f = |t_ns: u64| TimedFrame {
            t_ns,
            frame: crate::can::Frame::data(0x100, &[1]).unwrap(),
        };
        let ms = 1_000_000;
        let mut order = Reorder::default();
        let mut out = Vec::new();
        let mut sink = |tf: TimedFrame, tx: bool| {
            out.push((tf.t_ns, tx));
            Ok(())
        };
        // As the recorder writes them: a sent frame after received ones of later times.
        for (t, tx) in [
            (0, false),
            (2 * ms, false),
            (ms, true),
            (3 * ms, false),
            (1_500 * ms, false),
        ] {
            order.push(f(t), tx, &mut sink).unwrap();
        }
        // 1.5 s released everything up to 0.5 s (the frames to 3 ms): one of 0.2 s is still
        // in order (and released at once), one of 2.5 ms is too late and written where it came.
        order.push(f(200 * ms), true, &mut sink).unwrap();
        order.push(f(2_500_000), true, &mut sink).unwrap();
        order.finish(&mut sink).unwrap();
        assert_eq!(
            out,
            [
                (0, false),
                (ms, true),
                (2 * ms, false),
                (3 * ms, false),
                (200 * ms, true),
                (2_500_000, true),
                (1_500 * ms, false)
            ]
        );
        assert_eq!(order.late, 1);
    }

    #[test]
    fn formats_by_extension() {
        assert_eq!(Format::of(Path::new("a.MF4")), Some(Format::Mf4));
        assert_eq!(Format::of(Path::new("dir/a.blf")), Some(Format::Blf));
        assert_eq!(Format::of(Path::new("a.asc")), Some(Format::Asc));
        assert_eq!(Format::of(Path::new("a.log")), Some(Format::Candump));
        assert_eq!(Format::of(Path::new("a.mdf")), None);
        assert_eq!(Format::of(Path::new("a")), None);
        assert_eq!(unit_of("acceleration_mps2"), "m/s^2");
        assert_eq!(unit_of("pressure_pa"), "Pa");
        assert_eq!(unit_of("v_mps"), "m/s");
    }

    #[test]
    fn raw_messages_read_as_the_recorder_writes_them() {
        let mut fd = crate::can::Frame::new_data(0x18DA_F110, true, true, &[0xC3; 48]).unwrap();
        fd.brs = true;
        for frame in [
            fd,
            crate::can::Frame::data(0x101, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            crate::can::Frame::error(0x40, [0, 0, 0, 0, 0, 0, 9, 9]),
        ] {
            let tf = TimedFrame { t_ns: 42, frame };
            let (_, _, v) = crate::topics::message(&crate::bench::Record::Raw(tf));
            let bytes = serde_json::to_vec(&v).unwrap();
            let m: RawJson<'_> = serde_json::from_slice(&bytes).unwrap();
            assert_eq!(frame_of(&m), Some(tf), "{v}");
        }
    }
}
