//! `launchbench decode`: a candump log decoded into signals.

use anyhow::{Context, Result};
use clap::Args;
use launchbench::can::candump;
use launchbench::can::log::LogKind;
use launchbench::can::text::FrameText;
use launchbench::can::{Codec, DecodeError, FrameKind, TimedFrame};
use launchbench::shell::input;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Decode a CAN log into signals using a DBC.
///
/// Reads `candump -L` / `candump -l` lines, `(seconds.micros) iface ID#DATA` (CAN FD:
/// `ID##FDATA`, up to 64 bytes), or a Vector ASC or BLF log or an MDF4 (.mf4) bus log (told by its content, not its
/// name; --channel picks one bus), and prints each frame's message name and physical signal
/// values. A standard and an extended ID of the same number are different messages. Frames that do not decode (unknown ID, a
/// length the DBC does not allow, error frames, unreadable lines) are counted and reported on
/// stderr at the end, never dropped silently.
///
/// Values are printed to their signal's resolution (a 0.01 kg field gives 20.00), and in text
/// by their value-table name (State=armed).
///
/// With --json: one object per frame and line, {"t": seconds, "id": number, "name": message,
/// "signals": {name: physical value}}; enum signals give their numeric value. A CAN FD frame's
/// object also has "fd": true, "brs" and "esi" (its bit rate switch and error state flags).
///
/// Examples:
///   candump -L vcan0 | launchbench decode --dbc dbc/launcher.dbc --json
///   launchbench decode --dbc dbc/launcher.dbc recordings/session.log
///   launchbench decode --config bench-configs/kestrel/kestrel.toml kestrel.log
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct DecodeArgs {
    /// The DBC file, e.g. dbc/launcher.dbc.
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "config",
        conflicts_with = "config"
    )]
    dbc: Option<PathBuf>,
    /// Or a bench config: its bus's DBC (`[bus] dbc`), and the bench's own messages.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The CAN log: candump, Vector ASC or BLF, told by its content; `-` or nothing reads
    /// standard input.
    #[arg(value_name = "LOG|-")]
    log: Option<PathBuf>,
    /// Of a BLF or ASC log holding several buses, the one to decode (its number, from 1).
    /// Default: all, and it says which are there.
    #[arg(long, value_name = "N")]
    channel: Option<String>,
    /// One JSON object per frame.
    #[arg(long)]
    json: bool,
}

#[derive(Default)]
struct Counts {
    decoded: u64,
    unknown_id: u64,
    wrong_length: u64,
    error_frames: u64,
    remote: u64,
    bad_lines: u64,
    first_problem: Option<String>,
}

pub fn decode(a: DecodeArgs) -> Result<ExitCode> {
    let codec = match (&a.dbc, &a.config) {
        (Some(dbc), _) => {
            let dbc_path = dbc.display().to_string();
            let text =
                input::read_text(dbc, &input::DBC).with_context(|| format!("{dbc_path}: cannot read the DBC"))?;
            Codec::from_dbc(&dbc_path, &text)?
        }
        (None, Some(cfg)) => launchbench::shell::files::load_config(cfg, &[])?.bus.recording_codec(),
        (None, None) => unreachable!("clap requires --dbc or --config"),
    };
    let source = a
        .log
        .as_ref()
        .map_or("standard input".to_string(), |p| p.display().to_string());
    let kind = input::CANDUMP;
    let cannot = || format!("{source}: cannot read the log");
    let mut log = input::reader(a.log.as_deref(), &kind).with_context(cannot)?;
    // Told by its content: a candump log (or what is none of the kinds, read as one: each line
    // a bad line, counted) streamed line by line; ASC and BLF read whole.
    let sniffed = launchbench::shell::logs::kind_of_stream(&mut *log).with_context(cannot)?;
    let mut out = std::io::stdout().lock();
    let text = FrameText::new(&codec);
    // Lines are formatted into this buffer and written 64 kB at a time.
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 17);
    let mut n = Counts::default();
    let mut values = Vec::new();
    let mut one = |n: &mut Counts, buf: &mut Vec<u8>, tf: TimedFrame, at: &dyn std::fmt::Display| -> Result<()> {
        match tf.frame.kind {
            FrameKind::Error => {
                n.error_frames += 1;
                return Ok(());
            }
            FrameKind::Remote => {
                n.remote += 1;
                return Ok(());
            }
            FrameKind::Data => {}
        }
        let m = match codec.decode_frame(&tf.frame, &mut values) {
            Ok(m) => m,
            Err(e) => {
                match e {
                    DecodeError::UnknownId(_) => n.unknown_id += 1,
                    DecodeError::WrongLength { .. } => n.wrong_length += 1,
                }
                if n.first_problem.is_none() {
                    n.first_problem = Some(format!("{source}: {at}: {e}"));
                }
                return Ok(());
            }
        };
        n.decoded += 1;
        if a.json {
            text.json_frame(buf, tf.t_ns, &tf.frame, m, &values);
        } else {
            text.text(buf, tf.t_ns, m, &values);
        }
        if buf.len() >= 1 << 16 {
            write_text(&mut out, buf, a.json)?;
            buf.clear();
        }
        Ok(())
    };
    match sniffed {
        Some(k @ (LogKind::Asc | LogKind::Blf | LogKind::Mf4)) => {
            let mut frames = match (k, a.log.as_deref()) {
                (_, Some(p)) if p.as_os_str() != "-" => launchbench::shell::logs::read(p, a.channel.as_deref())?,
                (LogKind::Asc, _) => launchbench::can::asc::read(log).with_context(cannot)?,
                _ => {
                    let kind = if k == LogKind::Blf { input::BLF } else { input::MF4 };
                    let max = kind.max_bytes.unwrap_or(u64::MAX);
                    let mut bytes = Vec::new();
                    std::io::Read::read_to_end(&mut std::io::Read::take(log, max), &mut bytes).with_context(cannot)?;
                    if k == LogKind::Blf {
                        launchbench::can::blf::read(&bytes).context("a BLF log")?
                    } else {
                        launchbench::can::mdf4::read(&bytes).context("an MDF4 log")?
                    }
                }
            };
            if let Some(ch) = &a.channel {
                anyhow::ensure!(
                    frames.keep_channel(ch),
                    "{source}: no channel {} in this log",
                    launchbench::excerpt::excerpt(ch)
                );
            }
            for note in launchbench::shell::logs::notes(&frames, a.channel.as_deref()) {
                eprintln!("decode: {source}: {note}");
            }
            n.bad_lines = frames.bad.count as u64;
            if let Some(p) = &frames.bad.first {
                n.first_problem = Some(format!("{source}: {p}"));
            }
            for f in std::mem::take(&mut frames.frames) {
                let at = format!("the frame at {:.6} s", f.tf.t_s());
                one(&mut n, &mut buf, f.tf, &at)?;
            }
        }
        Some(LogKind::Mcap) => {
            anyhow::bail!("{source}: an MCAP recording: decode reads CAN logs (candump, ASC, BLF, MF4)")
        }
        _ => {
            anyhow::ensure!(a.channel.is_none(), "{source}: --channel picks a bus of a BLF or ASC log; of a candump log, give the interface's lines (grep)");
            let max_line = kind.max_line.unwrap_or(usize::MAX);
            // Lines bounded in length: one that is not text, or too long, is a bad line, counted, not
            // the end of the run.
            let mut lines = candump::LineReader::new(log, max_line);
            loop {
                let line_no = lines.number() + 1;
                let Some(line) = lines.next_line().with_context(|| format!("reading {source}"))? else {
                    break;
                };
                let (tf, _iface) = match candump::read_line(line, max_line) {
                    Ok(Some(x)) => x,
                    Ok(None) => continue,
                    Err(e) => {
                        n.bad_lines += 1;
                        if n.first_problem.is_none() {
                            n.first_problem = Some(format!("{source}: line {line_no}: {e}"));
                        }
                        continue;
                    }
                };
                one(&mut n, &mut buf, tf, &format_args!("line {line_no}"))?;
            }
        }
    }
    write_text(&mut out, &buf, a.json)?;
    out.flush()?;
    eprintln!(
        "decode: {} frames decoded; {} unknown id, {} wrong length, {} error frames, {} remote frames, {} unreadable lines",
        n.decoded, n.unknown_id, n.wrong_length, n.error_frames, n.remote, n.bad_lines
    );
    if let Some(p) = n.first_problem {
        eprintln!("decode: first problem: {}", launchbench::excerpt::escape(&p));
    }
    Ok(ExitCode::SUCCESS)
}

/// Decoded lines onto the terminal: a DBC's names and units are foreign text, so any control
/// character in them is escaped (the JSON is escaped by its encoder already).
fn write_text(out: &mut impl Write, buf: &[u8], json: bool) -> std::io::Result<()> {
    let control =
        |w: &[u8]| (w[0] < 0x20 && w[0] != b'\n') || w[0] == 0x7f || (w[0] == 0xc2 && (0x80..0xa0).contains(&w[1]));
    if json || !buf.windows(2).any(control) && !buf.last().is_some_and(|&b| b < 0x20 && b != b'\n') {
        return out.write_all(buf);
    }
    for line in String::from_utf8_lossy(buf).split_inclusive('\n') {
        let (text, end) = line.strip_suffix('\n').map_or((line, ""), |t| (t, "\n"));
        write!(out, "{}{end}", launchbench::excerpt::escape(text))?;
    }
    Ok(())
}
