//! Options several commands share.

use anyhow::Result;
use clap::Args;
use launchbench::bench::record::LatencyReport;
use launchbench::bench::{BenchCounts, Flag, Residuals, Verdict};
use launchbench::config::{BenchConfig, ConfigError, Override};
use launchbench::shell::live::RunSummary;
use launchbench::shell::liveview::{self, LiveView, LiveViewStats};
use launchbench::shell::output::{self, Outputs};
use launchbench::shell::recorder::{Recorder, RecordingInfo};
use launchbench::shell::report::CampaignReport;
use launchbench::shell::transport::Outage;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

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
    /// Checks an output path before anything is opened or run (`shell::output::check`): never
    /// one of `inputs`, no link, not an existing file unless --force, its directory usable.
    pub fn check(&self, output: &Path, inputs: &[&Path]) -> Result<()> {
        Ok(output::check(output, self.force, inputs)?)
    }

    /// The outputs of one command, checked together (also: no path given twice); written with
    /// [`Outputs::write`] and put in place all at once by [`Outputs::commit`].
    pub fn outputs(&self, paths: &[&Path], inputs: &[&Path]) -> Result<Outputs> {
        let mut o = Outputs::new(self.force);
        for p in paths {
            o.claim(p, inputs)?;
        }
        Ok(o)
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

/// `path`, or where it exists already, the first free `stem-N.ext` beside it (said on stderr).
pub fn free_name(path: &Path) -> PathBuf {
    let free = launchbench::shell::files::free_name(path);
    if free != path {
        eprintln!("{} exists; writing {} instead", path.display(), free.display());
    }
    free
}

pub use launchbench::shell::files::utc_date;

/// What the config's bus map changes about the session, said at start: a launcher that reads
/// no permits cannot be stopped by an abort, and one without a state signal is released by motion.
pub fn say_bus(cfg: &BenchConfig) {
    let bus = &cfg.bus;
    if bus.dbc_origin != launchbench::protocol::DBC_PATH {
        eprintln!(
            "bus: {} ({} messages){}",
            launchbench::excerpt::escape(&bus.dbc_origin),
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

/// Refuses an interface the kernel does not have, before any output is opened.
pub fn check_interface(iface: &str) -> Result<()> {
    let net = Path::new("/sys/class/net");
    if net.is_dir() && !net.join(iface).exists() {
        anyhow::bail!("{iface}: no such network interface (`ip link show` lists them)");
    }
    Ok(())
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

/// The sends that saw a silent bus (not in "frame → status sent"), if there were any.
pub fn silence_line(l: &LatencyReport) -> Option<String> {
    (l.sent_while_silent > 0).then(|| {
        format!(
            "bus silent: {} status/permit frames sent with no frame new since the one before (a silent bus, or sensors slower than the status; not counted as latency), the longest silence {:.0} ms",
            l.sent_while_silent,
            l.longest_silence_us / 1e3
        )
    })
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

/// The outages of a session, one line each (empty when there were none).
pub fn outage_lines(outages: &[Outage], end_ns: u64) -> Vec<String> {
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

/// Creates the recording for `path` for a session on `cfg`'s bus (under a temporary name until
/// `Recorder::publish` once the session has started; `replace`: --force), and warns on stderr
/// where its disk has little room left (a recording that fills it stops early: said, exit 3).
pub fn create_recorder(
    path: &Path,
    info: RecordingInfo,
    cfg: &BenchConfig,
    flush: Duration,
    replace: bool,
) -> Result<Recorder> {
    let rec = Recorder::create_output(
        path,
        info,
        cfg.bus.recording_codec(),
        launchbench::shell::session::RECORDER_QUEUE,
        flush,
        replace,
    )?;
    if let Some((dir, free)) = launchbench::shell::files::low_free_space(path) {
        eprintln!(
            "warning: only {:.1} MB free at {}: the recording may fill it and stop early (it would say so; exit 3)",
            free as f64 / 1e6,
            dir.display()
        );
    }
    Ok(rec)
}

/// What a recording of a session on `cfg` says about itself.
pub fn recording_info(cfg: &BenchConfig, iface: &str) -> RecordingInfo {
    RecordingInfo {
        config_name: cfg.origin.clone(),
        config_text: cfg.text.clone(),
        dbc_text: cfg.bus.dbc_text.clone(),
        interface: iface.to_string(),
        notes: String::new(),
        attachments: Vec::new(),
        metadata: Vec::new(),
    }
}

/// Finishes a session's recording; one cut short (a full disk) is said on stderr and set in
/// the summary (exit 3), the verdicts still count.
pub fn finish_recording(rec: Recorder, summary: &mut RunSummary) -> Result<()> {
    launchbench::shell::session::finish_recording(rec, summary)?;
    if let Some(why) = &summary.recording_incomplete {
        eprintln!("launchbench: {why}");
    }
    Ok(())
}

/// Exit code 3: the session ran and was judged, but its recording is incomplete.
pub const EXIT_RECORDING_INCOMPLETE: u8 = 3;

/// Starts the live view if asked for, and says where and to whom. An address that is not
/// loopback serves the network: only with `public` (`--live-public`), and said at start.
pub fn start_view(addr: Option<std::net::SocketAddr>, public: bool, cfg: &BenchConfig) -> Result<Option<LiveView>> {
    let Some(addr) = addr else {
        if public {
            anyhow::bail!("--live-public: give --live ADDR too (the address to serve on)");
        }
        return Ok(None);
    };
    if liveview::is_public(&addr) && !public {
        anyhow::bail!(
            "--live {addr}: not a loopback address, so anyone who can reach this machine could watch; \
             give --live-public to serve it there, or --live 127.0.0.1:PORT to keep it on this machine"
        );
    }
    let capacity = liveview::Capacity {
        queue: launchbench::shell::session::RECORDER_QUEUE,
        ..Default::default()
    };
    let v = LiveView::start(addr, cfg.bus.recording_codec(), capacity)?;
    eprintln!(
        "live view: ws://{} (Foxglove: Open connection → Foxglove WebSocket; layout bench-configs/foxglove-layout.json); at most {} viewers",
        v.addr(),
        capacity.max_viewers
    );
    if liveview::is_public(&addr) {
        eprintln!(
            "live view: serving {} beyond this machine, without authentication or encryption: whoever reaches it sees every frame on the bus decoded, the bench's estimates, residuals, flags, verdicts and trials",
            if addr.ip().is_unspecified() {
                "on every interface,".to_string()
            } else {
                format!("on {},", addr.ip())
            }
        );
    }
    Ok(Some(v))
}

/// Stops the live view (viewers get a moment to catch up) and gives its account on stderr.
pub fn finish_view(view: Option<LiveView>) -> Option<LiveViewStats> {
    let v = view?;
    let s = v.finish();
    eprintln!(
        "live view: {} messages, {} records dropped by its queue; {} viewer(s){}",
        s.messages,
        s.queue_dropped,
        s.viewers.len(),
        if s.viewers.is_empty() { "" } else { ":" }
    );
    for v in &s.viewers {
        eprintln!(
            "  {}: {} messages on its subscriptions, {} sent, {} lost{}",
            v.addr,
            v.offered,
            v.sent,
            v.lost,
            if v.lost > 0 {
                " (it read too slowly; the recording has them all)"
            } else {
                ""
            }
        );
    }
    Some(s)
}

/// Prints `value` as pretty JSON on stdout. Through a `Value`: its keys come out sorted at
/// every level, as launchbench's JSON output always had them.
pub fn print_json(value: &impl Serialize) -> Result<()> {
    let v = serde_json::to_value(value)?;
    writeln!(std::io::stdout().lock(), "{}", serde_json::to_string_pretty(&v)?)?;
    Ok(())
}

/// One trial of a run's JSON summary.
#[derive(Serialize)]
struct TrialJson<'a> {
    trial: u32,
    verdict: Verdict,
    invalid: &'a Option<String>,
    flags: &'a [Flag],
    launch_velocity_mps: f64,
    launch_velocity_u_mps: f64,
    twin_launch_velocity_mps: f64,
    max_overload_g: f64,
    max_overload_u_g: f64,
    twin_max_overload_g: f64,
    launch_time_s: f64,
    launch_time_u_s: f64,
    inflation_pressure_pa: f64,
    inflation_pressure_u_pa: f64,
    largest_residuals: Residuals,
    largest_residuals_u: Residuals,
}

/// A run's, demo's or replay's JSON summary.
#[derive(Serialize)]
struct SummaryJson<'a> {
    trials: Vec<TrialJson<'a>>,
    frames_received: u64,
    frames_dropped: u64,
    interface_dropped: u64,
    recorder_dropped: u64,
    counts: &'a BenchCounts,
    recording: Option<String>,
    outages: &'a [Outage],
    recording_incomplete: &'a Option<String>,
    bus_down_ms: f64,
    frames_not_sent: u64,
    live_view: Option<&'a LiveViewStats>,
    latency: &'a Option<LatencyReport>,
}

/// The per-trial table of a run, demo or replay, or its JSON summary (with the live view's
/// account when there was one).
pub fn print_summary(
    s: &RunSummary,
    json: bool,
    path: Option<&PathBuf>,
    live_view: Option<&LiveViewStats>,
) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if json {
        let trials = s
            .trials
            .iter()
            .map(|t| TrialJson {
                trial: t.trial,
                verdict: t.verdict,
                invalid: &t.invalid,
                flags: &t.flags,
                launch_velocity_mps: t.launch_velocity_mps,
                launch_velocity_u_mps: t.launch_velocity_u_mps,
                twin_launch_velocity_mps: t.twin_launch_velocity_mps,
                max_overload_g: t.max_overload_g,
                max_overload_u_g: t.max_overload_u_g,
                twin_max_overload_g: t.twin_max_overload_g,
                launch_time_s: t.launch_time_s,
                launch_time_u_s: t.launch_time_u_s,
                inflation_pressure_pa: t.inflation_pressure_pa,
                inflation_pressure_u_pa: t.inflation_pressure_u_pa,
                largest_residuals: t.largest_residuals,
                largest_residuals_u: t.largest_residuals_u,
            })
            .collect();
        drop(out);
        return print_json(&SummaryJson {
            trials,
            frames_received: s.frames_received,
            frames_dropped: s.frames_dropped,
            interface_dropped: s.interface_dropped,
            recorder_dropped: s.recorder_dropped,
            counts: &s.counts,
            recording: path.map(|p| p.display().to_string()),
            outages: &s.outages,
            recording_incomplete: &s.recording_incomplete,
            bus_down_ms: s.counts.bus_down_ns as f64 * 1e-6,
            frames_not_sent: s.frames_not_sent,
            live_view,
            latency: &s.latency,
        });
    }
    writeln!(
        out,
        "{:<6} {:>16} {:>9} {:>12} {:>9} {:>17} {:>16} {:>12} {:>15}  verdict",
        "trial", "v [m/s]", "twin", "n [g]", "twin", "t [s]", "|Δv|max", "|Δa|max", "|Δp|max [kPa]"
    )?;
    // Each figure to its uncertainty (the table's units in its header).
    let m = |v: f64, u: f64, unit: &str| launchbench::bench::Measured::new(v, u, unit).to_string();
    for t in &s.trials {
        let r = &t.largest_residuals;
        let ru = &t.largest_residuals_u;
        if let Some(why) = t.not_judged() {
            // No numbers where the sensors could not support them: the twin's, and why not.
            writeln!(
                out,
                "{:<6} {:>16} {:>9.3} {:>12} {:>9.2} {:>17} {:>16} {:>12} {:>15}  {:?}: not judged: {why}",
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
            "{:<6} {:>16} {:>9.3} {:>12} {:>9.2} {:>17} {:>16} {:>12} {:>15}  {:?}",
            t.trial,
            m(t.launch_velocity_mps, t.launch_velocity_u_mps, ""),
            t.twin_launch_velocity_mps,
            m(t.max_overload_g, t.max_overload_u_g, ""),
            t.twin_max_overload_g,
            m(t.launch_time_s, t.launch_time_u_s, ""),
            m(r.velocity_mps, ru.velocity_mps, ""),
            m(r.acceleration_mps2, ru.acceleration_mps2, ""),
            // In kPa, like every printed pressure (the unit in the header).
            m(r.pressure_pa * 1e-3, ru.pressure_pa * 1e-3, ""),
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
        if let Some(line) = silence_line(l) {
            writeln!(out, "  {line}")?;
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

/// A campaign report as a table (or its JSON), and the files written.
pub fn print_report(r: &CampaignReport, json: bool, files: &[PathBuf]) -> Result<()> {
    if json {
        return print_json(&r.to_json());
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", r.plan.name)?;
    writeln!(
        out,
        "{:<6} {:<24} {:>16} {:>9} {:>12} {:>17}  result",
        "trial", "set", "v [m/s]", "twin", "n [g]", "t [s]"
    )?;
    for t in &r.results {
        let s = t.summary.as_ref();
        let f = |x: Option<f64>, p: usize| x.map_or("-".to_string(), |v| format!("{v:.p$}"));
        // A measured figure to its uncertainty (the unit in the header).
        let m = |x: Option<(f64, f64)>| {
            x.map_or("-".to_string(), |(v, u)| {
                launchbench::bench::Measured::new(v, u, "").to_string()
            })
        };
        let failed: Vec<String> = t
            .criteria
            .iter()
            .filter(|c| !c.pass)
            .map(|c| match c.name {
                "judgeable" => c.detail.clone(),
                _ => format!("{} ({} {}, limit {})", c.name, c.measured, c.unit, c.limit),
            })
            .collect();
        // Absent figures of a trial not judged: a dash here, the reason in the result column.
        let judged = s.filter(|x| x.not_judged().is_none());
        writeln!(
            out,
            "{:<6} {:<24} {:>16} {:>9} {:>12} {:>17}  {}",
            t.planned.index,
            t.planned.label,
            m(judged.map(|x| (x.launch_velocity_mps, x.launch_velocity_u_mps))),
            f(s.map(|x| x.twin_launch_velocity_mps), 3),
            m(judged.map(|x| (x.max_overload_g, x.max_overload_u_g))),
            m(judged.map(|x| (x.launch_time_s, x.launch_time_u_s))),
            if t.pass {
                "pass".to_string()
            } else {
                format!("FAIL: {}", failed.join("; "))
            }
        )?;
    }
    let excused: Vec<String> = r
        .results
        .iter()
        .filter(|t| !t.excused.is_empty())
        .map(|t| format!("trial {} ({})", t.planned.index, t.excused.len()))
        .collect();
    if !excused.is_empty() {
        writeln!(
            out,
            "sensor silences inside the virtual launcher's own stalls, shown in the report and not counted: {}",
            excused.join(", ")
        )?;
    }
    let a = r.agreement();
    writeln!(
        out,
        "twin vs measured launch velocity: mean {:.3} %, max {:.3} % over {} trials",
        a.mean_abs_error_rel * 100.0,
        a.max_abs_error_rel * 100.0,
        a.trials
    )?;
    // What the bench could have caught and how often it is wrong (or how to say so): a
    // verdict without its detection power is half a verdict.
    writeln!(out, "{}", r.trace.power)?;
    if let Some(s) = &r.stopped {
        writeln!(out, "stopped: {s}")?;
    }
    if r.trace.interface_dropped > 0 {
        writeln!(
            out,
            "the interface {} dropped {} frames below the socket during the campaign (its sysfs counters): the evidence is incomplete",
            r.trace.interface, r.trace.interface_dropped
        )?;
    }
    writeln!(
        out,
        "campaign {}: {} of {} trials passed",
        if r.pass() { "PASS" } else { "FAIL" },
        r.results.iter().filter(|t| t.pass).count(),
        r.plan.trials.len()
    )?;
    for f in files {
        writeln!(out, "wrote {}", f.display())?;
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
}

/// Who tests which unit where, and the ledger the session's trials go to.
#[derive(Args, Clone)]
pub struct LedgerArgs {
    /// The unit under test's serial number: in the recording's metadata, the reports and the
    /// ledger. Default: the config's `[unit] serial`, if it has one (then --unit must agree).
    #[arg(long, value_name = "SERIAL")]
    pub unit: Option<String>,
    /// This bench's name (default: the host name).
    #[arg(long, value_name = "NAME")]
    pub station: Option<String>,
    /// Who ran the session.
    #[arg(long, value_name = "NAME")]
    pub operator: Option<String>,
    #[command(flatten)]
    pub file: LedgerFile,
}

/// The ledger a command writes to.
#[derive(Args, Clone)]
pub struct LedgerFile {
    /// The ledger the session's trials are written to, one transaction each: an SQLite file
    /// (made if missing), or a PostgreSQL database a lab's benches share
    /// (postgres://USER[:PASSWORD]@HOST[:PORT]/DB; no TLS: a lab's own network). Default:
    /// ledger.sqlite in the working directory. See `launchbench ledger --help`.
    #[arg(long, value_name = "FILE|URL", env = "LAUNCHBENCH_LEDGER")]
    pub ledger: Option<PathBuf>,
    /// Write nothing to a ledger (said at start; over --ledger and LAUNCHBENCH_LEDGER).
    #[arg(long)]
    pub no_ledger: bool,
}

impl LedgerArgs {
    pub fn writer(&self) -> Option<launchbench::shell::ledger::writer::LedgerWriter> {
        self.file.writer_with(None)
    }

    /// The writer with the session's row already written (before the session starts).
    pub fn writer_with(
        &self,
        first: launchbench::ledger::SessionRow,
    ) -> Option<launchbench::shell::ledger::writer::LedgerWriter> {
        self.file.writer_with(Some(&first))
    }

    pub fn identity(&self, cfg: &BenchConfig) -> Result<launchbench::ledger::Identity> {
        let host = launchbench::shell::ledger::host_name();
        launchbench::ledger::Identity::resolve(
            cfg.unit.as_ref(),
            self.unit.as_deref(),
            self.station.as_deref(),
            &host,
            self.operator.as_deref(),
        )
        .map_err(anyhow::Error::msg)
    }
}

impl LedgerFile {
    /// The ledger's writer, or None (with --no-ledger, or a ledger that cannot be opened: the
    /// session goes on, its recording is the evidence; said either way).
    pub fn writer(&self) -> Option<launchbench::shell::ledger::writer::LedgerWriter> {
        self.writer_with(None)
    }

    pub fn writer_with(
        &self,
        first: Option<&launchbench::ledger::SessionRow>,
    ) -> Option<launchbench::shell::ledger::writer::LedgerWriter> {
        if self.no_ledger {
            eprintln!("ledger: none (--no-ledger): this session's trials are in its recording only");
            return None;
        }
        let path = self
            .ledger
            .clone()
            .unwrap_or_else(|| PathBuf::from(launchbench::shell::ledger::DEFAULT_LEDGER));
        match launchbench::shell::ledger::writer::LedgerWriter::start_with(&path, first) {
            Ok(w) => {
                eprintln!("ledger: {}", w.path());
                Some(w)
            }
            Err(e) => {
                eprintln!(
                    "ledger: {e}; this session's rows will be missing (its recording holds them: `launchbench ledger rebuild` restores them)"
                );
                None
            }
        }
    }
}

/// The recording metadata of a session: its identity, command, start and ledger key.
pub fn session_metadata(
    id: &launchbench::ledger::Identity,
    command: &str,
    started_ns: u64,
    key: &str,
) -> Vec<(&'static str, String)> {
    let mut m = id.metadata();
    m.push(("command", command.to_string()));
    m.push(("started_ns", started_ns.to_string()));
    m.push(("session", key.to_string()));
    m
}

/// Says what the ledger's writer could not write, and how to restore it.
pub fn ledger_problems(problems: &[String], recording: &Path) {
    for p in problems {
        eprintln!("ledger: {p}");
    }
    if !problems.is_empty() {
        eprintln!(
            "ledger: the recording holds every trial: `launchbench ledger rebuild {}` restores the missing rows",
            recording.display()
        );
    }
}

/// A new session's ledger row (outcome `running`), for a session judged with `cfg`.
pub fn session_row(
    key: &str,
    command: &str,
    identity: &launchbench::ledger::Identity,
    plan: Option<&launchbench::campaign::Plan>,
    cfg: &BenchConfig,
    started_ns: u64,
) -> launchbench::ledger::SessionRow {
    use launchbench::shell::recorder::sha256_hex;
    launchbench::ledger::SessionStart {
        key,
        command,
        identity,
        plan,
        config: &cfg.origin,
        config_sha256: &sha256_hex(cfg.text.as_bytes()),
        dbc_sha256: &sha256_hex(cfg.bus.dbc_text.as_bytes()),
        software: &format!("launchbench {}", env!("CARGO_PKG_VERSION")),
        started_ns: started_ns as i64,
    }
    .row()
}
