//! Reading a recording back for `inspect`: its channels, span, trials, verdicts, counters and
//! outages, also of a file cut short by a crash (up to its last whole chunk); what is not an
//! MCAP recording is refused.

use super::input;
use super::recorder::{RecorderError, SessionStats};
use crate::bench::record::{LatencyReport, LauncherStall, Percentiles};
use crate::protocol::ids;
use std::collections::BTreeMap;
use std::path::Path;

/// What `inspect` reports of a recording.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Inspection {
    pub channels: BTreeMap<String, u64>,
    pub messages: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub trials: Vec<serde_json::Value>,
    pub session: Option<SessionStats>,
    pub metadata: BTreeMap<String, String>,
    /// Set when the file ends early (a crash): where reading stopped and why.
    pub truncated: Option<String>,
    /// Set for a whole MCAP file that launchbench did not write: which of its channels are
    /// missing, and what wrote it.
    pub not_launchbench: Option<String>,
    /// From a sensor frame's kernel timestamp to the first BENCH_STATUS sent after the core took
    /// it (records are in the order the core saw them), over the session.
    pub status_latency: Option<LatencySummary>,
    /// Where the bus went away and came back (`/bench/bus`), on the recording's clock.
    pub bus_outages: Vec<crate::shell::transport::Outage>,
    /// The bench's own latencies (`/bench/latency`): the whole session's, or where the file
    /// was cut short before it, the last second recorded.
    pub bench_latency: Option<LatencyReport>,
    /// The virtual launcher's own reported stalls (`/launcher/stall`).
    pub launcher_stalls: Vec<LauncherStall>,
}

/// The channels every whole launchbench recording has: the core's inputs and the counters.
pub const LAUNCHBENCH_CHANNELS: [&str; 3] = ["/can/raw", "/bench/clock", "/session"];

/// Why a whole MCAP file (footer read, nothing cut) is not a launchbench recording, if it is
/// not: it lacks the clock and the counters every one has. `library` is what its header says
/// wrote it. A file cut short is never called foreign: it may have stopped before them.
pub fn not_launchbench<'a>(channels: impl IntoIterator<Item = &'a str>, library: &str) -> Option<String> {
    let channels: Vec<&str> = channels.into_iter().collect();
    let missing: Vec<&str> = LAUNCHBENCH_CHANNELS
        .iter()
        .copied()
        .filter(|c| !channels.contains(c))
        .collect();
    if !(missing.contains(&"/bench/clock") && missing.contains(&"/session")) {
        return None;
    }
    let shown: Vec<String> = channels.iter().take(8).map(|c| crate::excerpt::excerpt(c)).collect();
    Some(format!(
        "not a launchbench recording: a whole MCAP file without the {} channel(s) launchbench records (written by {}; its channels: {}{})",
        missing.join(", "),
        if library.is_empty() {
            "a program that does not say".to_string()
        } else {
            crate::excerpt::excerpt(library)
        },
        if shown.is_empty() { "none".to_string() } else { shown.join(", ") },
        if channels.len() > shown.len() { ", …" } else { "" }
    ))
}

/// A `/bench/latency` message read back.
fn latency_from_json(v: &serde_json::Value) -> Option<LatencyReport> {
    let pct = |p: &serde_json::Value| Percentiles {
        count: p["count"].as_u64().unwrap_or(0),
        p50_us: p["p50_us"].as_f64().unwrap_or(f64::NAN),
        p99_us: p["p99_us"].as_f64().unwrap_or(f64::NAN),
        p999_us: p["p999_us"].as_f64().unwrap_or(f64::NAN),
        max_us: p["max_us"].as_f64().unwrap_or(f64::NAN),
    };
    Some(LatencyReport {
        t_ns: v["t_ns"].as_u64()?,
        whole_session: v["whole_session"].as_bool()?,
        window_ns: v["window_ns"].as_u64().unwrap_or(0),
        frame_to_processed: pct(&v["frame_to_processed"]),
        tick_lateness: pct(&v["tick_lateness"]),
        frame_to_sent: pct(&v["frame_to_sent"]),
        // Recordings from before these were counted have neither.
        sent_while_silent: v["sent_while_silent"].as_u64().unwrap_or(0),
        longest_silence_us: v["longest_silence_us"].as_f64().unwrap_or(0.0),
    })
}

/// Percentiles of a latency, in milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct LatencySummary {
    pub count: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl LatencySummary {
    pub fn of(mut ns: Vec<u64>) -> Option<Self> {
        if ns.is_empty() {
            return None;
        }
        ns.sort_unstable();
        let q = |f: f64| ns[((ns.len() - 1) as f64 * f).round() as usize] as f64 * 1e-6;
        Some(LatencySummary {
            count: ns.len(),
            p50_ms: q(0.5),
            p99_ms: q(0.99),
            max_ms: q(1.0),
        })
    }
}

/// Reads a recording, finished or cut short.
pub fn inspect(path: &Path) -> Result<Inspection, RecorderError> {
    let p = path.display().to_string();
    let io = |source| RecorderError::Io {
        path: p.clone(),
        source,
    };
    // A file that does not start with MCAP's magic (or has no message at all) is not a
    // recording, however it is named: say so, rather than list an empty one (or read a huge
    // file whole to find that out).
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let head = input::head(path, MAGIC.len()).map_err(io)?;
    let buf = if head.starts_with(MAGIC) {
        input::read_bytes(path, &input::RECORDING).map_err(io)?
    } else {
        head
    };
    inspect_bytes(&p, &buf)
}

/// [`inspect`] of a recording's bytes; `p` names it in errors.
pub fn inspect_bytes(p: &str, buf: &[u8]) -> Result<Inspection, RecorderError> {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let p = p.to_string();
    if !buf.starts_with(MAGIC) {
        let why = if buf.is_empty() {
            "the file is empty".to_string()
        } else if buf.len() < MAGIC.len() && MAGIC.starts_with(buf) {
            format!("only {} bytes of its header", buf.len())
        } else {
            "its first bytes are not MCAP's magic".to_string()
        };
        return Err(RecorderError::NotARecording { path: p, why });
    }
    let mut out = Inspection::default();
    let (mut pending, mut latencies): (Vec<u64>, Vec<u64>) = (Vec::new(), Vec::new());
    let walked = super::mcap_in::messages(buf, |m| {
        out.messages += 1;
        *out.channels.entry(m.topic.to_string()).or_insert(0) += 1;
        if m.topic != "/session" {
            out.start_ns = Some(out.start_ns.map_or(m.log_time, |s: u64| s.min(m.log_time)));
            out.end_ns = Some(out.end_ns.map_or(m.log_time, |s: u64| s.max(m.log_time)));
        }
        match m.topic {
            "/can/raw" | "/can/sent" => {
                let id = serde_json::from_slice::<serde_json::Value>(m.data)
                    .ok()
                    .and_then(|v| v["id"].as_u64());
                match (m.topic, id) {
                    ("/can/raw", Some(id)) if ids::CLOCKED_SENSORS.iter().any(|&s| s as u64 == id) => {
                        pending.push(m.log_time)
                    }
                    ("/can/sent", Some(id)) if id == ids::BENCH_STATUS as u64 => {
                        latencies.extend(pending.drain(..).map(|t| m.log_time.saturating_sub(t)));
                    }
                    _ => {}
                }
            }
            "/trials" => out
                .trials
                .push(serde_json::from_slice(m.data).unwrap_or(serde_json::Value::Null)),
            "/session" => out.session = serde_json::from_slice(m.data).ok(),
            "/bench/latency" => {
                let v: serde_json::Value = serde_json::from_slice(m.data).unwrap_or_default();
                if let Some(l) = latency_from_json(&v) {
                    // The whole session's, once there; until then the latest second's.
                    if l.whole_session || !out.bench_latency.is_some_and(|b| b.whole_session) {
                        out.bench_latency = Some(l);
                    }
                }
            }
            "/launcher/stall" => {
                let v: serde_json::Value = serde_json::from_slice(m.data).unwrap_or_default();
                if let (Some(from), Some(d)) = (v["start_ns"].as_u64(), v["duration_ns"].as_u64()) {
                    out.launcher_stalls.push(LauncherStall {
                        from_ns: from,
                        to_ns: from.saturating_add(d),
                    });
                }
            }
            "/bench/bus" => {
                let v: serde_json::Value = serde_json::from_slice(m.data).unwrap_or_default();
                let t = v["t_ns"].as_u64().unwrap_or(m.log_time);
                match (v["up"].as_bool(), out.bus_outages.last_mut()) {
                    (Some(true), Some(o)) if o.to_ns.is_none() => o.to_ns = Some(t),
                    (Some(false), _) => out.bus_outages.push(crate::shell::transport::Outage {
                        from_ns: t,
                        to_ns: None,
                        why: v["detail"].as_str().unwrap_or_default().to_string(),
                        failed_reopens: 0,
                        last_reopen_error: None,
                    }),
                    _ => {}
                }
            }
            _ => {}
        }
    });
    if let Err(e) = walked {
        out.truncated = Some(format!("reading stopped: {e}"));
    }
    let mut library = String::new();
    // Metadata records, scanned linearly (works on a cut file too), up to the first damaged one.
    for rec in super::mcap_in::Records::new(buf, true).map_while(Result::ok) {
        match rec {
            mcap::records::Record::Metadata(md) => out.metadata.extend(md.metadata),
            mcap::records::Record::Header(h) => library = h.library,
            _ => {}
        }
    }
    out.status_latency = LatencySummary::of(latencies);
    if out.truncated.is_none() && !buf.ends_with(mcap::MAGIC) {
        out.truncated = Some("no footer: the file was not finished (crash or still being written)".into());
    }
    if out.truncated.is_none() {
        out.not_launchbench = not_launchbench(out.channels.keys().map(String::as_str), &library);
    }
    Ok(out)
}
