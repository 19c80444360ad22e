//! Options several commands share.

use anyhow::{Context, Result};
use clap::Args;
use launchbench::bench::{TrialSummary, Verdict};
use launchbench::config::{BenchConfig, ConfigError, Override};
use launchbench::shell::live::RunSummary;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The bench config and its command-line overrides.
#[derive(Args)]
pub struct ConfigArgs {
    /// Bench config (TOML), e.g. bench-configs/reference.toml.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Override a config value, e.g. --set uav.mass_kg=18 (repeatable; the key must exist).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<Override>,
}

impl ConfigArgs {
    pub fn load(&self) -> Result<BenchConfig, ConfigError> {
        launchbench::shell::files::load_config(&self.config, &self.set)
    }
}

/// Whether an existing output may be replaced (`--force`). Without it, launchbench never
/// writes over a file that exists: a recording, report or config is evidence.
#[derive(Args, Clone, Copy, Debug, Default)]
pub struct Force {
    /// Replace output files that exist already (recording, report, config, CSV, plot); without
    /// it an existing one is an error and nothing is written. An input is never overwritten.
    #[arg(long)]
    pub force: bool,
}

impl Force {
    /// Checks an output path before anything is opened or run: never one of `inputs`, and not
    /// an existing file unless --force.
    pub fn check(&self, output: &Path, inputs: &[&Path]) -> Result<()> {
        for input in inputs {
            if same_file(output, input) {
                anyhow::bail!(
                    "{}: that is an input of this command; give the output another name",
                    output.display()
                );
            }
        }
        if output.exists() && !self.force {
            anyhow::bail!(
                "{} exists (an earlier output?); give another name, or --force to replace it",
                output.display()
            );
        }
        Ok(())
    }

    /// The same for the files a report directory gets.
    pub fn check_report_dir(&self, dir: &Path, inputs: &[&Path]) -> Result<()> {
        for name in REPORT_FILES {
            self.check(&dir.join(name), inputs)?;
        }
        Ok(())
    }
}

/// What `accept` and `replay --report` write into a report directory.
pub const REPORT_FILES: [&str; 4] = ["campaign.mcap", "report.json", "report.html", "junit.xml"];

fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

/// `path`, or where it exists already, the first free `stem-N.ext` beside it (said on stderr).
pub fn free_name(path: &Path) -> PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map_or("out".into(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let free = (2..)
        .map(|n| path.with_file_name(format!("{stem}-{n}{ext}")))
        .find(|p| !p.exists())
        .expect("a free name");
    eprintln!("{} exists; writing {} instead", path.display(), free.display());
    free
}

/// The UTC calendar date and time of a Unix time: (year, month, day, hour, minute, second).
pub fn utc(unix_s: u64) -> (i64, i64, i64, u64, u64, u64) {
    let (days, secs) = (unix_s / 86_400, unix_s % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    (y, m, d, secs / 3600, secs / 60 % 60, secs % 60)
}

/// The UTC date of a Unix time, e.g. `2026-12-16`.
pub fn utc_date(unix_s: u64) -> String {
    let (y, m, d, ..) = utc(unix_s);
    format!("{y:04}-{m:02}-{d:02}")
}

/// A file name for a recording started now (UTC), e.g. `launchbench-20261216T154210Z.mcap`.
pub fn start_time_name(unix_s: u64) -> String {
    let (y, m, d, h, mi, s) = utc(unix_s);
    format!("launchbench-{y:04}{m:02}{d:02}T{h:02}{mi:02}{s:02}Z.mcap")
}

/// Refuses an interface the kernel does not have, before any output is opened.
/// What the config's bus map changes about the session, said at start: a launcher that reads
/// no permits cannot be stopped by an abort, and one without a state signal is released by motion.
pub fn say_bus(cfg: &BenchConfig) {
    let bus = &cfg.bus;
    if bus.dbc_origin != launchbench::protocol::DBC_PATH {
        eprintln!(
            "bus: {} ({} messages){}",
            bus.dbc_origin,
            bus.codec().messages().len(),
            if bus.fd { ", CAN FD" } else { "" }
        );
    }
    if !bus.outputs.permit {
        eprintln!(
            "warning: {}: outputs.permit = false: the bench sends no BENCH_PERMIT, so an abort cannot stop this launcher's firing",
            cfg.origin
        );
    }
    if !bus.outputs.status {
        eprintln!("note: outputs.status = false: the bench sends no BENCH_STATUS");
    }
    if bus.binding(launchbench::protocol::map::Role::LauncherState).is_none() {
        eprintln!("note: no [signals.launcher_state]: a release is detected by motion, and a trial ends 3 s after it");
    }
}

pub fn check_interface(iface: &str) -> Result<()> {
    let net = Path::new("/sys/class/net");
    if net.is_dir() && !net.join(iface).exists() {
        anyhow::bail!("{iface}: no such network interface (`ip link show` lists them)");
    }
    Ok(())
}

/// Writes `text` to `path`, naming the file in any error (a full disk included).
pub fn write_file(path: &Path, text: &[u8]) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// A number of seconds from the command line: finite, not negative, at most a day (a NaN, a
/// negative or a huge value is refused here with the option's name, not by a panic later).
pub fn seconds(s: &str) -> Result<f64, String> {
    bounded(s, 0.0, 86_400.0, "s")
}

/// A physical quantity from the command line that must be finite and positive.
pub fn positive(s: &str) -> Result<f64, String> {
    let v = bounded(s, 0.0, f64::MAX, "")?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be above 0"))
    }
}

/// A SCHED_FIFO priority from the command line: an integer 1 to 99 (Linux's range).
pub fn rt_priority(s: &str) -> Result<i32, String> {
    let v: i64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a real-time priority: give an integer 1 to 99"))?;
    if (1..=99).contains(&v) {
        Ok(v as i32)
    } else {
        Err(format!("`{s}`: SCHED_FIFO priorities are 1 to 99"))
    }
}

/// A CPU number from the command line (checked against the allowed CPUs before anything opens).
pub fn cpu_index(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a CPU number (0, 1, …; `nproc` counts them)"))?;
    // CPU_SETSIZE: the most an affinity mask holds.
    const MAX_CPUS: usize = 1024;
    if v >= MAX_CPUS {
        return Err(format!("`{s}`: CPU numbers are below {MAX_CPUS}"));
    }
    Ok(v)
}

/// p50/p99/p99.9/max of one latency, in µs, or that it has none.
pub fn percentiles_line(p: &launchbench::bench::record::Percentiles) -> String {
    if p.count == 0 {
        return "no values".to_string();
    }
    format!(
        "p50 {:.0}  p99 {:.0}  p99.9 {:.0}  max {:.0}  ({} values)",
        p.p50_us, p.p99_us, p.p999_us, p.max_us, p.count
    )
}

/// A finite value that is not negative.
pub fn non_negative(s: &str) -> Result<f64, String> {
    bounded(s, 0.0, f64::MAX, "")
}

fn bounded(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number"))?;
    if !v.is_finite() {
        return Err(format!("`{s}` is not a finite number"));
    }
    if v < lo || v > hi {
        return Err(if hi == f64::MAX {
            format!("`{s}` must be at least {lo}{unit}")
        } else {
            format!("`{s}` must be in [{lo}, {hi}] {unit}")
        });
    }
    Ok(v)
}

/// A note on the virtual launcher's stalls, if it had any: its sensors were really silent then,
/// and a `sensor_stale` flag at those times is this machine's scheduling.
pub fn stalls_note(stalls: &[launchbench::shell::sim::Stall]) -> Option<String> {
    let longest = stalls.iter().max_by_key(|s| s.to_ns - s.from_ns)?;
    Some(format!(
        "virtual launcher: this machine did not run it {} time(s) for {:.0} ms or more (longest {:.1} ms, from {:.3} s); \
         its sensors were silent then, so a sensor_stale flag there is this machine's scheduling, not the bench's",
        stalls.len(),
        launchbench::shell::sim::STALL_NS as f64 * 1e-6,
        (longest.to_ns - longest.from_ns) as f64 * 1e-6,
        longest.from_ns as f64 * 1e-9
    ))
}

/// Runs `session` on `iface` and adds to its summary what the interface itself dropped below
/// any socket meanwhile (sysfs; where the interface has no such counters, nothing).
pub fn counting_interface_drops(
    iface: &str,
    session: impl FnOnce() -> anyhow::Result<launchbench::shell::live::RunSummary>,
) -> anyhow::Result<launchbench::shell::live::RunSummary> {
    let before = launchbench::shell::socketcan::interface_rx_drops(iface);
    let mut summary = session()?;
    if let (Some(before), Some(after)) = (before, launchbench::shell::socketcan::interface_rx_drops(iface)) {
        summary.interface_dropped = after.saturating_sub(before);
    }
    Ok(summary)
}

/// The outages of a session, one line each (empty when there were none).
pub fn outage_lines(outages: &[launchbench::shell::transport::Outage], end_ns: u64) -> Vec<String> {
    outages
        .iter()
        .map(|o| {
            format!(
                "bus away for {:.0} ms{}: {}; {} failed reopen(s){}",
                o.duration_ns(end_ns) as f64 * 1e-6,
                if o.to_ns.is_none() {
                    " (still away at the end)"
                } else {
                    ""
                },
                o.why,
                o.failed_reopens,
                o.last_reopen_error
                    .as_ref()
                    .map_or(String::new(), |e| format!(", the last: {e}"))
            )
        })
        .collect()
}

/// Below this much free space where a recording goes, it is warned about at start: a busy bus
/// records a few MB a minute, and a recording that fills the disk stops early (said, exit 3).
pub const LOW_DISK_BYTES: u64 = 256 << 20;

/// Warns on stderr when the file system of `recording` has less than [`LOW_DISK_BYTES`] free.
pub fn warn_if_disk_nearly_full(recording: &Path) {
    let dir = match recording.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Some(free) = launchbench::shell::socketcan::free_space(dir) {
        if free < LOW_DISK_BYTES {
            eprintln!(
                "warning: only {:.1} MB free at {}: the recording may fill it and stop early (it would say so; exit 3)",
                free as f64 / 1e6,
                dir.display()
            );
        }
    }
}

/// The end of a recording: Ok(None) when it was finished whole, Ok(Some(why)) when it stopped
/// early on a failed write (a full disk; already said on stderr, the verdicts still count:
/// exit 3), an error otherwise.
pub fn finish_recording(
    rec: launchbench::shell::recorder::Recorder,
    stats: launchbench::shell::recorder::SessionStats,
) -> Result<Option<String>> {
    match rec.finish(stats) {
        Ok(_) => Ok(None),
        Err(e @ launchbench::shell::recorder::RecorderError::Incomplete { .. }) => {
            eprintln!("launchbench: {e}");
            Ok(Some(e.to_string()))
        }
        Err(e) => Err(e.into()),
    }
}

/// Exit code 3: the session ran and was judged, but its recording is incomplete.
pub const EXIT_RECORDING_INCOMPLETE: u8 = 3;

/// Whether any trial was flagged (exit code 1).
pub fn flagged(trials: &[TrialSummary]) -> bool {
    trials.iter().any(|t| !t.flags.is_empty() || t.verdict > Verdict::Ok)
}

/// The per-trial table of a run, demo or replay, or its JSON summary (with the live view's
/// account when there was one).
pub fn print_summary(
    s: &RunSummary,
    json: bool,
    path: Option<&PathBuf>,
    live_view: Option<&launchbench::shell::liveview::LiveViewStats>,
) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if json {
        let trials: Vec<serde_json::Value> = s
            .trials
            .iter()
            .map(|t| {
                serde_json::json!({
                    "trial": t.trial,
                    "verdict": t.verdict,
                    "invalid": t.invalid,
                    "flags": t.flags,
                    "launch_velocity_mps": t.launch_velocity_mps,
                    "twin_launch_velocity_mps": t.twin_launch_velocity_mps,
                    "max_overload_g": t.max_overload_g,
                    "twin_max_overload_g": t.twin_max_overload_g,
                    "launch_time_s": t.launch_time_s,
                    "inflation_pressure_pa": t.inflation_pressure_pa,
                    "largest_residuals": t.largest_residuals,
                })
            })
            .collect();
        let v = serde_json::json!({
            "trials": trials,
            "frames_received": s.frames_received,
            "frames_dropped": s.frames_dropped,
            "interface_dropped": s.interface_dropped,
            "recorder_dropped": s.recorder_dropped,
            "counts": s.counts,
            "recording": path.map(|p| p.display().to_string()),
            "outages": s.outages,
            "recording_incomplete": s.recording_incomplete,
            "bus_down_ms": s.counts.bus_down_ns as f64 * 1e-6,
            "frames_not_sent": s.frames_not_sent,
            "live_view": live_view,
            "latency": s.latency,
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "{:<6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>9}  verdict",
        "trial", "v [m/s]", "twin", "n [g]", "twin", "t [s]", "|Δv|max", "|Δa|max", "|Δp|max"
    )?;
    for t in &s.trials {
        let r = &t.largest_residuals;
        if let Some(why) = t.not_judged() {
            // No numbers where the sensors could not support them: the twin's, and why not.
            writeln!(
                out,
                "{:<6} {:>9} {:>9.3} {:>9} {:>9.2} {:>8} {:>8} {:>8} {:>9}  {:?}: not judged: {why}",
                t.trial, "-", t.twin_launch_velocity_mps, "-", t.twin_max_overload_g, "-", "-", "-", "-", t.verdict
            )?;
            for f in &t.flags {
                writeln!(
                    out,
                    "       {:?} {}: {} — likely cause: {}",
                    f.severity, f.kind, f.detail, f.cause
                )?;
            }
            continue;
        }
        writeln!(
            out,
            "{:<6} {:>9.3} {:>9.3} {:>9.2} {:>9.2} {:>8.3} {:>8.3} {:>8.1} {:>9.0}  {:?}",
            t.trial,
            t.launch_velocity_mps,
            t.twin_launch_velocity_mps,
            t.max_overload_g,
            t.twin_max_overload_g,
            t.launch_time_s,
            r.velocity_mps,
            r.acceleration_mps2,
            r.pressure_pa,
            t.verdict
        )?;
        for f in &t.flags {
            writeln!(
                out,
                "       {:?} {}: {} — likely cause: {}",
                f.severity, f.kind, f.detail, f.cause
            )?;
        }
    }
    writeln!(
        out,
        "frames received {}, dropped by the kernel {} (socket) and {} (interface), dropped by the recorder {}",
        s.frames_received, s.frames_dropped, s.interface_dropped, s.recorder_dropped
    )?;
    let c = &s.counts;
    writeln!(
        out,
        "unknown ids {}, wrong lengths {}, error frames {}, lost encoder frames {}, lost pressure frames {}",
        c.unknown_id, c.wrong_length, c.error_frames, c.lost_frames, c.pressure_frames_lost
    )?;
    let end_ns = launchbench::shell::unix_time_ns();
    if !s.outages.is_empty() {
        writeln!(
            out,
            "bus outages {}, {:.0} ms in all; {} frames could not be sent",
            s.outages.len(),
            s.counts.bus_down_ns as f64 * 1e-6,
            s.frames_not_sent
        )?;
        for l in outage_lines(&s.outages, end_ns) {
            writeln!(out, "  {l}")?;
        }
    }
    if let Some(l) = &s.latency {
        writeln!(out, "bench latency, µs:")?;
        for (name, p) in [
            ("frame → processed", &l.frame_to_processed),
            ("tick lateness", &l.tick_lateness),
            ("frame → status sent", &l.frame_to_sent),
        ] {
            writeln!(out, "  {name:<20} {}", percentiles_line(p))?;
        }
    }
    if let Some(p) = path {
        writeln!(out, "recording: {} (launchbench inspect {})", p.display(), p.display())?;
    }
    if let Some(why) = &s.recording_incomplete {
        writeln!(out, "RECORDING INCOMPLETE: {why}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_from_the_command_line_are_refused_not_panicked_on() {
        for bad in ["nan", "NaN", "-1", "inf", "1e300", "", "abc", "-0.5"] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
        assert_eq!(seconds("0"), Ok(0.0));
        assert_eq!(seconds(" 2.5"), Ok(2.5));
        assert!(positive("0").is_err());
        assert!(positive("nan").is_err());
        assert_eq!(positive("18"), Ok(18.0));
        assert!(non_negative("-1e-9").is_err());
        for bad in ["0", "100", "-1", "nan", "50.5", "", "x"] {
            assert!(rt_priority(bad).is_err(), "{bad}");
        }
        assert_eq!(rt_priority("80"), Ok(80));
        assert!(cpu_index("-1").is_err() && cpu_index("nan").is_err() && cpu_index("99999").is_err());
        assert_eq!(cpu_index("1"), Ok(1));
    }

    #[test]
    fn start_time_names_are_utc_dates() {
        assert_eq!(start_time_name(0), "launchbench-19700101T000000Z.mcap");
        assert_eq!(start_time_name(1_797_435_730), "launchbench-20261216T154210Z.mcap");
        assert_eq!(start_time_name(951_782_400), "launchbench-20000229T000000Z.mcap");
        assert_eq!(utc_date(1_797_379_200), "2026-12-16");
    }
}
