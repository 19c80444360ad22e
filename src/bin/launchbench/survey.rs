//! `launchbench survey`: a launcher's bus surveyed, for onboarding it.

use anyhow::{Context, Result};
use clap::Args;
use launchbench::can::{Codec, TimedFrame};
use launchbench::shell::input;
use launchbench::shell::transport::FrameSource;
use launchbench::survey::{MappedSignal, Survey};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Survey a launcher's bus before writing its bench config.
///
/// Per identifier: frames, rate, median period and timing jitter (p99 − p50), data lengths,
/// whether it came as CAN FD, which DBC message it is, and whether its rolling counter (a signal named like a counter)
/// steps by one. Then, for each signal the bench needs, the candidate that fits — a pressure
/// that moved (charge the cylinder while surveying), positions that moved (fire), a state with
/// named values — and a `[signals]` skeleton of the bench config to start from (--skeleton).
/// With --config, each signal its map names: on the bus, at its period, plausible; exit 1 if
/// any is not.
///
/// Examples:
///   launchbench survey recordings/first-firing.log --dbc my-launcher.dbc
///   launchbench survey --iface can0 --dbc my-launcher.dbc --duration 30 --skeleton
///   launchbench survey kestrel-firing.log --config bench-configs/kestrel/kestrel.toml
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct SurveyArgs {
    /// A CAN log to survey: candump (`candump -L`), Vector ASC or BLF, told by its content.
    #[arg(value_name = "LOG", required_unless_present = "iface", conflicts_with = "iface")]
    log: Option<PathBuf>,
    /// Of a log holding several buses, the one to survey (BLF, ASC: its number, from 1;
    /// candump: the interface). Default: all, and it says which are there.
    #[arg(long, value_name = "N", conflicts_with = "iface")]
    channel: Option<String>,
    /// Or a CAN interface to listen on.
    #[arg(long)]
    iface: Option<String>,
    /// Listen this long on --iface (Ctrl-C stops early).
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0, value_parser = crate::common::seconds)]
    duration: f64,
    /// The launcher's DBC (default: the built-in contract, dbc/launcher.dbc).
    #[arg(long, value_name = "FILE", conflicts_with = "config")]
    dbc: Option<PathBuf>,
    /// A bench config whose map to check: its DBC, and whether each signal it maps is on the
    /// bus, at its period, and plausible (charge and fire while surveying).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print the `[signals]` skeleton after the survey.
    #[arg(long)]
    skeleton: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn survey(a: SurveyArgs) -> Result<ExitCode> {
    let cfg = match &a.config {
        Some(p) => Some(launchbench::shell::files::load_config(p, &[])?),
        None => None,
    };
    let codec = match &a.dbc {
        _ if cfg.is_some() => cfg.as_ref().map(|c| c.bus.codec().clone()).expect("a config"),
        Some(p) => {
            let text =
                input::read_text(p, &input::DBC).with_context(|| format!("{}: cannot read the DBC", p.display()))?;
            Codec::from_dbc(&p.display().to_string(), &text)?
        }
        None => launchbench::protocol::codec().clone(),
    };
    let (frames, bad_lines) = match (&a.log, &a.iface) {
        (Some(p), _) => {
            let log = launchbench::shell::logs::read(p, a.channel.as_deref())?;
            for note in launchbench::shell::logs::notes(&log, a.channel.as_deref()) {
                eprintln!("survey: {}: {note}", p.display());
            }
            (log.frames.into_iter().map(|f| f.tf).collect(), log.bad.count)
        }
        (None, Some(iface)) => (listen(iface, Duration::from_secs_f64(a.duration))?, 0),
        (None, None) => unreachable!("clap requires LOG or --iface"),
    };
    let s = launchbench::survey::survey(&frames, &codec);
    let mapped = cfg
        .as_ref()
        .map(|c| launchbench::survey::check_map(&frames, &c.bus, c.launcher.cylinder.atmospheric_pressure_pa));
    if a.json {
        crate::common::print_json(&SurveyJson {
            survey: &s,
            unreadable_lines: bad_lines,
            mapped: mapped.as_deref(),
            skeleton: a.skeleton.then(|| s.skeleton()),
        })?;
        let unfit = mapped.is_some_and(|m| m.iter().any(|r| !r.plausible));
        return Ok(if unfit { ExitCode::from(1) } else { ExitCode::SUCCESS });
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "{} frames over {:.2} s; {} error frames, {} remote frames",
        s.frames, s.span_s, s.error_frames, s.remote_frames
    )?;
    writeln!(
        out,
        "{:<10} {:>8} {:>9} {:>9} {:>9} {:>6} {:>3}  {:<18} counter",
        "id", "frames", "rate Hz", "period ms", "jitter ms", "dlc", "fd", "message"
    )?;
    for i in &s.ids {
        let id = if i.extended {
            format!("{:08X}x", i.id)
        } else {
            format!("{:03X}", i.id)
        };
        let dlc: Vec<String> = i.lengths.iter().map(u8::to_string).collect();
        writeln!(
            out,
            "{id:<10} {:>8} {:>9.1} {:>9.3} {:>9.3} {:>6} {:>3}  {:<18} {}",
            i.frames,
            i.rate_hz,
            i.period_ms,
            i.jitter_ms,
            dlc.join(","),
            if i.fd { "FD" } else { "-" },
            i.message.as_deref().unwrap_or("(not in the DBC)"),
            i.counter_steps_ok
                .map_or("-".to_string(), |r| format!("{:.1} % steps of +1", r * 100.0))
        )?;
        if i.wrong_length > 0 {
            writeln!(
                out,
                "           {} frames of a length the DBC does not allow",
                i.wrong_length
            )?;
        }
    }
    writeln!(out, "\nsignals for the bench:")?;
    for r in &s.roles {
        match &r.candidate {
            Some((m, sig)) => writeln!(out, "  {:<17} {m}.{sig}: {}", r.role, r.why)?,
            None => writeln!(out, "  {:<17} none: {}", r.role, r.why)?,
        }
    }
    if let (Some(m), Some(c)) = (&mapped, &cfg) {
        writeln!(out, "\nsignals mapped by {}:", c.origin)?;
        for r in m {
            let range = match (r.min_si, r.max_si) {
                (Some(lo), Some(hi)) => format!(" [{lo:.4} … {hi:.4}] SI"),
                _ => String::new(),
            };
            let ok = if r.plausible { "ok" } else { "CHECK" };
            writeln!(
                out,
                "  {:<17} {}.{}: {} frames{range}: {ok}: {}",
                r.role, r.message, r.signal, r.frames, r.why
            )?;
        }
    }
    if a.skeleton {
        writeln!(out, "\n{}", s.skeleton())?;
    }
    // A map that does not fit the bus is the survey's finding: said by the exit code too.
    if mapped.is_some_and(|m| m.iter().any(|r| !r.plausible)) {
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// `survey --json`: the survey, and what this command adds to it.
#[derive(Serialize)]
struct SurveyJson<'a> {
    #[serde(flatten)]
    survey: &'a Survey,
    unreadable_lines: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    mapped: Option<&'a [MappedSignal]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    skeleton: Option<String>,
}

/// Frames from `iface` for `duration` or until Ctrl-C.
fn listen(iface: &str, duration: Duration) -> Result<Vec<TimedFrame>> {
    crate::common::check_interface(iface)?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        // With CAN FD frames enabled: a survey sees FD frames as well as classic ones (a classic
        // interface simply has none).
        let mut sock = launchbench::shell::socketcan::SocketCan::open_with(iface, true)?;
        eprintln!(
            "survey: listening on {iface} for {:.0} s; Ctrl-C stops early",
            duration.as_secs_f64()
        );
        let mut frames = Vec::new();
        let deadline = tokio::time::sleep(duration);
        tokio::pin!(deadline);
        loop {
            tokio::select! {
                _ = &mut deadline => break,
                _ = tokio::signal::ctrl_c() => break,
                f = sock.recv() => match f? {
                    Some(f) => frames.push(f),
                    None => break,
                },
            }
        }
        let dropped = sock.stats().dropped;
        if dropped > 0 {
            eprintln!("survey: the kernel dropped {dropped} frames (the rates above are short by that)");
        }
        Ok(frames)
    })
}
