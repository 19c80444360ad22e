//! `launchbench decode`: a candump log decoded into signals.

use anyhow::{Context, Result};
use clap::Args;
use launchbench::can::candump;
use launchbench::can::{Codec, DecodeError, FrameKind};
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::process::ExitCode;

/// Decode a candump log into signals using a DBC.
///
/// Reads `candump -L` / `candump -l` lines, `(seconds.micros) iface ID#DATA`, and prints each
/// frame's message name and physical signal values. Frames that do not decode (unknown ID, a
/// length the DBC does not allow, error frames, unreadable lines) are counted and reported on
/// stderr at the end, never dropped silently.
///
/// With --json: one object per frame and line, {"t": seconds, "id": number, "name": message,
/// "signals": {name: physical value}}; enum signals give their numeric value.
///
/// Examples:
///   candump -L vcan0 | launchbench decode --dbc dbc/launcher.dbc --json
///   launchbench decode --dbc dbc/launcher.dbc recordings/session.log
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct DecodeArgs {
    /// The DBC file, e.g. dbc/launcher.dbc.
    #[arg(long, value_name = "FILE")]
    dbc: PathBuf,
    /// The candump log; `-` or nothing reads standard input.
    #[arg(value_name = "LOG|-")]
    log: Option<PathBuf>,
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
    let dbc_path = a.dbc.display().to_string();
    let text = std::fs::read_to_string(&a.dbc).with_context(|| format!("reading {dbc_path}"))?;
    let codec = Codec::from_dbc(&dbc_path, &text)?;
    let input: Box<dyn BufRead> = match &a.log {
        None => Box::new(std::io::stdin().lock()),
        Some(p) if p.as_os_str() == "-" => Box::new(std::io::stdin().lock()),
        Some(p) => Box::new(std::io::BufReader::new(
            std::fs::File::open(p).with_context(|| format!("opening {}", p.display()))?,
        )),
    };
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut n = Counts::default();
    let mut values = Vec::new();
    let source = a
        .log
        .as_ref()
        .map_or("standard input".to_string(), |p| p.display().to_string());
    // Lines as bytes: one line that is not text is a bad line, counted, not the end of the run.
    for (i, line) in input.split(b'\n').enumerate() {
        let line = line.with_context(|| format!("reading {source}"))?;
        let problem = |n: &mut Counts, what: String| {
            if n.first_problem.is_none() {
                n.first_problem = Some(format!("{source}: line {}: {what}", i + 1));
            }
        };
        let Ok(line) = std::str::from_utf8(&line) else {
            n.bad_lines += 1;
            problem(&mut n, "not UTF-8 text".to_string());
            continue;
        };
        if line.trim().is_empty() {
            continue;
        }
        let (tf, _iface) = match candump::parse_line(line) {
            Ok(x) => x,
            Err(e) => {
                n.bad_lines += 1;
                problem(&mut n, e);
                continue;
            }
        };
        match tf.frame.kind {
            FrameKind::Error => {
                n.error_frames += 1;
                continue;
            }
            FrameKind::Remote => {
                n.remote += 1;
                continue;
            }
            FrameKind::Data => {}
        }
        let m = match codec.decode_into(tf.frame.id, tf.frame.payload(), &mut values) {
            Ok(m) => m,
            Err(e) => {
                match e {
                    DecodeError::UnknownId(_) => n.unknown_id += 1,
                    DecodeError::WrongLength { .. } => n.wrong_length += 1,
                }
                problem(&mut n, e.to_string());
                continue;
            }
        };
        n.decoded += 1;
        if a.json {
            let signals: serde_json::Map<String, serde_json::Value> = m
                .signals
                .iter()
                .zip(&values)
                .filter(|(_, v)| !v.is_nan())
                .map(|(s, v)| (s.name.clone(), serde_json::json!(v)))
                .collect();
            let obj = serde_json::json!({"t": tf.t_s(), "id": tf.frame.id, "name": m.name, "signals": signals});
            writeln!(out, "{obj}")?;
        } else {
            write!(out, "{:.6} {:<14}", tf.t_s(), m.name)?;
            for (s, v) in m.signals.iter().zip(&values).filter(|(_, v)| !v.is_nan()) {
                write!(out, " {}={}", s.name, v)?;
                if let Some(name) = s.value_name(*v as i64) {
                    write!(out, "({name})")?;
                } else if !s.unit.is_empty() {
                    write!(out, "{}", s.unit)?;
                }
            }
            writeln!(out)?;
        }
    }
    out.flush()?;
    eprintln!(
        "decode: {} frames decoded; {} unknown id, {} wrong length, {} error frames, {} remote frames, {} unreadable lines",
        n.decoded, n.unknown_id, n.wrong_length, n.error_frames, n.remote, n.bad_lines
    );
    if let Some(p) = n.first_problem {
        eprintln!("decode: first problem: {p}");
    }
    Ok(ExitCode::SUCCESS)
}
