//! `launchbench run`, `launchbench demo` and `launchbench inspect`.

use crate::common::{
    finish_recording, finish_view, print_summary, recording_info, stalls_note, start_view, ConfigArgs,
};
use anyhow::{Context, Result};
use clap::Args;
use launchbench::bench::Bench;
use launchbench::config;
use launchbench::shell::demo::{self, DemoPlan};
use launchbench::shell::live::Limits;
use launchbench::shell::liveview;
use launchbench::shell::session::{BusChoice, Session, SessionOptions};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Run the bench live on a CAN interface, judging and recording each firing.
///
/// The twin in parallel, deviation flags, status and permit frames, and a recording of
/// everything.
///
/// Each firing is a trial: at release (LAUNCHER_STATE → firing, or first encoder motion, as the
/// config's [bench] says) the twin starts with the inflation pressure measured just before,
/// the ambient pressure from AMBIENT and the UAV mass; it is compared with the measurement at
/// the measured position along the rail. A pressure-fed twin separates air-side faults from
/// mechanical ones. Flags follow the [monitor] tolerance tubes; an abort withdraws BENCH_PERMIT.
///
/// Everything is recorded by default, into recordings/ under the start time (UTC); --record DIR
/// or --record-file FILE choose where, --no-record records nothing (said at start). An existing
/// file is never overwritten (--force replaces a --record-file). On a terminal a status line
/// shows state, pressure, velocity, residuals and verdict; otherwise state changes and trials
/// are printed as lines on stderr.
///
/// "reading IFACE" on stderr says the socket is bound: nothing on the bus from then on is missed.
/// Stops on Ctrl-C/SIGTERM, after --duration, or after --trials trials, first taking the frames
/// the kernel had already received; the recording is then finished cleanly.
/// When the bus goes away (interface down, deleted, adapter unplugged; bus-off) the bench keeps
/// running: the outage is recorded and counted in the summary, the permit is withdrawn until the
/// launcher is seen charging and arming again, a trial it interrupts is not judgeable, and the
/// socket is reopened (every 10 ms at first, then up to every second) until the bus is back.
///
/// When the disk fills, the recording stops at once, said on stderr; the file reads back up to
/// its last whole chunk (at most --flush-ms before), what could not be written is counted, and
/// the bench goes on judging. Less than 256 MB free where the recording goes is warned about at
/// start.
///
/// Real time: --rt [PRIO] runs the loop thread under SCHED_FIFO at PRIO (1-99, default 50),
/// locks the process's memory (mlockall) and, with --cpu N, pins the loop to CPU N (isolate it
/// with isolcpus= or a cpuset for the best figures). Where that is not permitted (EPERM: no
/// root, CAP_SYS_NICE or rtprio limit; a locked-memory limit) the bench refuses to start with a
/// one-line error naming what to allow; nothing is opened or recorded before.
///
/// The bench measures itself, always: kernel timestamp of a frame → the core has taken it;
/// lateness of each 1 ms tick; freshest frame's kernel timestamp → BENCH_STATUS/BENCH_PERMIT
/// sent. Their p50/p99/p99.9/max are in the summary, on /bench/latency in the recording (each
/// second's, and the whole session's at the end) and in `inspect`.
///
/// Exit code: 0 when no deviation was flagged, 1 when one was, 2 on error (also: --rt not
/// permitted), 3 when the session ran and was judged but its recording is incomplete (a full
/// disk; the verdicts are printed).
///
/// Examples:
///   launchbench run --iface vcan0 --config bench-configs/reference.toml --trials 1
///   launchbench run --iface can0 --config bench-configs/reference.toml --rt 80 --cpu 1
///   launchbench run --iface can0 --config bench-configs/reference.toml --record-file trial.mcap --uav-mass 18 --json
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct RunArgs {
    /// CAN interface, e.g. can0 or vcan0.
    #[arg(long)]
    iface: String,
    #[command(flatten)]
    cfg: ConfigArgs,
    /// Record into a new file named by the start time in this directory (default: recordings/).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["record_file", "no_record"])]
    record: Option<PathBuf>,
    /// Record into this file (an existing one only with --force).
    #[arg(long, value_name = "FILE", conflicts_with = "no_record")]
    record_file: Option<PathBuf>,
    /// Record nothing (said at start: the firing will leave no evidence).
    #[arg(long)]
    no_record: bool,
    #[command(flatten)]
    out: crate::common::Force,
    /// Stop after this many trials.
    #[arg(long, value_name = "N")]
    trials: Option<usize>,
    /// Stop after this many seconds.
    #[arg(long, value_name = "SECONDS", value_parser = crate::common::seconds)]
    duration: Option<f64>,
    /// UAV mass for the twin (default: the config's uav.mass_kg).
    #[arg(long, value_name = "KG", value_parser = crate::common::positive)]
    uav_mass: Option<f64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Recorder flush interval (a crash loses at most this much).
    #[arg(long, value_name = "MS", default_value_t = 100)]
    flush_ms: u64,
    /// Serve the channels live to Foxglove (WebSocket) on ADDR, by default 127.0.0.1:8765
    /// (loopback; any other needs --live-public). At most 8 viewers at once. In Foxglove: Open connection → Foxglove
    /// WebSocket → ws://ADDR; bench-configs/foxglove-layout.json has the plots. A viewer that
    /// reads too slowly loses messages (counted per viewer, told so in Foxglove, listed at the
    /// end); the bench and the recording lose nothing.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = liveview::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// Let --live serve an address that is not loopback (e.g. 0.0.0.0:8765: every interface),
    /// unauthenticated and unencrypted; said at start. At most 8 viewers at once.
    #[arg(long)]
    live_public: bool,
    /// Real time: the loop thread under SCHED_FIFO at PRIO (1-99; 50 if not given), memory
    /// locked (mlockall). Needs root, CAP_SYS_NICE or an rtprio limit; refused with a clear
    /// error otherwise. Give it as --rt=PRIO, or as --rt PRIO before another option.
    #[arg(long, value_name = "PRIO", num_args = 0..=1,
          default_missing_value = "50", value_parser = crate::common::rt_priority)]
    rt: Option<i32>,
    /// Pin the loop thread to this CPU (one of the process's allowed CPUs; with or without --rt).
    #[arg(long, value_name = "N", value_parser = crate::common::cpu_index)]
    cpu: Option<usize>,
    /// The unit, station and operator, and the ledger each trial goes to as it ends.
    #[command(flatten)]
    ledger: crate::common::LedgerArgs,
}

/// The status as plain lines on stderr (not a terminal): a line per state change and trial.
#[derive(Default)]
struct PlainStatus {
    state: Option<launchbench::protocol::LauncherState>,
    trials: usize,
    bus_down: bool,
}

impl PlainStatus {
    fn update(&mut self, b: &Bench) {
        let live = b.live();
        if b.bus_is_down() != self.bus_down {
            self.bus_down = b.bus_is_down();
            eprintln!(
                "status: {}",
                if self.bus_down {
                    "the bus went away; reopening (permit withdrawn until the launcher arms again)"
                } else {
                    "the bus is back"
                }
            );
        }
        if live.launcher_state != self.state {
            self.state = live.launcher_state;
            eprintln!(
                "status: launcher {}, pressure {:.0} Pa, verdict {:?}, {} frames",
                live.launcher_state.map_or("unknown".to_string(), |s| format!("{s:?}")),
                live.pressure_pa,
                b.verdict(),
                b.counts().frames
            );
        }
        for t in &b.trials()[self.trials..] {
            let v = match t.not_judged() {
                Some(why) => format!("launch velocity not judged: {why}"),
                None => format!("launch velocity {}", t.show_launch_velocity()),
            };
            // With a noise model: the detector that came nearest its threshold, and the cause.
            let nearest = t
                .detectors
                .iter()
                .max_by(|a, b| (a.statistic / a.threshold).total_cmp(&(b.statistic / b.threshold)))
                .map_or(String::new(), |d| {
                    format!(
                        ", nearest detector {:?}{} at {:.2} of its threshold",
                        d.detector,
                        d.channel.map_or(String::new(), |q| format!(" ({})", q.name())),
                        d.statistic / d.threshold
                    )
                });
            let cause = t
                .causes
                .first()
                .map_or(String::new(), |c| format!(", likely {:?}", c.cause));
            eprintln!(
                "trial {}: {:?}, {v} (twin {:.3}), {} flag(s){nearest}{cause}",
                t.trial,
                t.verdict,
                t.twin_launch_velocity_mps,
                t.flags.len()
            );
        }
        self.trials = b.trials().len();
    }
}

fn live_line(b: &Bench) {
    let launchbench::bench::LiveStatus {
        launcher_state: state,
        pressure_pa: p,
        upper: e,
        residuals: r,
        detector,
    } = b.live();
    let mut out = std::io::stdout();
    let _ = write!(
        out,
        "\r{:<10} p {:>8.0} Pa  v {:>6.2} m/s  a {:>7.1} m/s²  res v {:>+6.2} a {:>+6.1} p {:>+7.0}  {:?}   ",
        state.map_or("-".to_string(), |s| format!("{s:?}")),
        p,
        e.v_mps,
        e.a_mps2,
        r.velocity_mps,
        r.acceleration_mps2,
        r.pressure_pa,
        b.verdict()
    );
    // With a noise model: the detector nearest its threshold in the trial under way.
    if let Some(d) = detector {
        let _ = write!(
            out,
            " {}{} {:.2}/{:.2} ",
            serde_json::to_value(d.detector).map_or_else(|_| "?".into(), |v| v.as_str().unwrap_or("?").to_string()),
            d.channel.map_or(String::new(), |q| format!(":{}", q.name())),
            d.statistic,
            d.threshold
        );
    }
    if b.bus_is_down() {
        let _ = write!(out, " BUS DOWN ");
    }
    let _ = out.flush();
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let cfg = a.cfg.load()?;
    crate::common::say_bus(&cfg);
    if let Some(m) = a.uav_mass {
        // The bound of uav.mass_kg in the config's table of keys.
        let row = config::param("uav.mass_kg").context("uav.mass_kg: not a config key")?;
        anyhow::ensure!(row.refuses(m).is_none(), "--uav-mass {m}: allowed is {}", row.allowed());
    }
    // Outputs open only once the inputs and the interface have been checked.
    crate::common::check_interface(&a.iface)?;
    // And once real time is known to be permitted (tried on a throwaway thread).
    if let Some(prio) = a.rt {
        launchbench::shell::rt::probe_fifo(prio).context("--rt")?;
        launchbench::shell::rt::check_memory_lock().context("--rt")?;
    }
    if let Some(cpu) = a.cpu {
        launchbench::shell::rt::check_cpu(cpu).context("--cpu")?;
    }
    let path = match (&a.record, &a.record_file, a.no_record) {
        (_, _, true) => {
            eprintln!("not recording (--no-record): this session leaves no recording");
            None
        }
        (_, Some(f), false) => {
            a.out.check(f, &[&a.cfg.config])?;
            Some(f.clone())
        }
        (dir, None, false) => {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)?
                .as_secs();
            let dir = dir.clone().unwrap_or_else(|| PathBuf::from("recordings"));
            let p = crate::common::free_name(&dir.join(launchbench::shell::files::start_time_name(now)));
            // Its directory, checked now: a recording that cannot go there is said before the bus opens.
            crate::common::Force::default().check(&p, &[&a.cfg.config])?;
            Some(p)
        }
    };
    let identity = a.ledger.identity(&cfg)?;
    let started_ns = launchbench::shell::unix_time_ns();
    let key = launchbench::shell::ledger::new_session_key("run", &identity.station, started_ns);
    let rec = match &path {
        Some(p) => Some(crate::common::create_recorder(
            p,
            launchbench::shell::recorder::RecordingInfo {
                metadata: crate::common::session_metadata(&identity, "run", started_ns, &key),
                ..recording_info(&cfg, &a.iface)
            },
            &cfg,
            Duration::from_millis(a.flush_ms.max(1)),
            a.out.force,
        )?),
        None => None,
    };
    let view = start_view(a.live, a.live_public, &cfg)?;
    // The session's row written now, before the bus opens (see `LedgerWriter::start_with`).
    let ledger = a.ledger.writer_with(crate::common::session_row(
        &key, "run", &identity, None, &cfg, started_ns,
    ));
    let mut ledgered = 0usize;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    // The recorder and the live view have their threads (normal priority, any CPU): from here
    // on this thread is the loop's.
    if let Some(prio) = a.rt {
        launchbench::shell::rt::lock_memory().context("--rt")?;
        launchbench::shell::rt::set_fifo(prio).context("--rt")?;
    }
    if let Some(cpu) = a.cpu {
        launchbench::shell::rt::pin_to_cpu(cpu).context("--cpu")?;
    }
    if a.rt.is_some() || a.cpu.is_some() {
        eprintln!(
            "real time: the loop {}{}",
            a.rt.map_or("at normal priority".to_string(), |p| format!(
                "under SCHED_FIFO priority {p}, memory locked"
            )),
            a.cpu.map_or(String::new(), |c| format!(", on CPU {c}"))
        );
    }
    let tty = std::io::stdout().is_terminal() && !a.json;
    let mut plain = PlainStatus::default();
    let opts = SessionOptions {
        uav_mass_kg: a.uav_mass,
        limits: Limits {
            duration: a.duration.map(Duration::from_secs_f64),
            trials: a.trials,
        },
        recorder: rec.as_ref(),
        view: view.as_ref(),
        ..SessionOptions::new(&cfg, BusChoice::Socket { iface: a.iface.clone() })
    };
    let outcome = rt.block_on(async {
        let session = Session::open(opts)?;
        // The socket is bound: the recording goes in place (a failed start leaves none).
        if let Some(r) = &rec {
            r.publish()?;
        }
        // From here on nothing on the bus is missed: said, so that whoever starts the traffic
        // (an operator, a script) knows when.
        eprintln!(
            "reading {}{}; Ctrl-C to stop",
            a.iface,
            path.as_ref()
                .map_or(String::new(), |p| format!(", recording to {}", p.display()))
        );
        let stop = async {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {},
                _ = term.recv() => {},
            }
        };
        let on_live = |b: &Bench| {
            // Each trial to the ledger as it ends (its writer is a thread: this only sends).
            if let Some(w) = &ledger {
                for t in &b.trials()[ledgered.min(b.trials().len())..] {
                    w.rows(
                        format!("trial {}", t.trial),
                        launchbench::ledger::run_rows(&key, identity.serial(), t),
                    );
                }
                ledgered = b.trials().len();
            }
            if tty {
                live_line(b)
            } else {
                plain.update(b)
            }
        };
        session.run(stop, on_live).await.context("live bench")
    })?;
    let mut summary = outcome.summary;
    if tty {
        println!();
    }
    if let Some(r) = rec {
        finish_recording(r, &mut summary)?;
    }
    if let Some(w) = ledger {
        let recording = path.as_ref().and_then(|p| {
            let bytes = launchbench::shell::input::read_bytes(p, &launchbench::shell::input::RECORDING).ok()?;
            Some((
                launchbench::shell::ledger::rebuild::recording_path(p),
                launchbench::shell::recorder::sha256_hex(&bytes),
            ))
        });
        w.finish_session(&key, "recorded", recording);
        crate::common::ledger_problems(
            &w.close(),
            path.as_deref().unwrap_or(std::path::Path::new("(no recording)")),
        );
    }
    let live_view = finish_view(view);
    print_summary(&summary, a.json, path.as_ref(), live_view.as_ref())?;
    Ok(if summary.recording_incomplete.is_some() {
        ExitCode::from(crate::common::EXIT_RECORDING_INCOMPLETE)
    } else if summary.flagged() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Run the whole pipeline in one process: a nominal firing and a faulty one.
///
/// The virtual launcher (plant) and the bench (twin) on the in-process bus: one nominal firing
/// and one with an injected fault, recorded.
///
/// Exit code 0 when the nominal firing passes and the faulty one is flagged, 1 otherwise, 3 when
/// the recording is incomplete (a full disk: said, the summary printed). A
/// sensor silence where this machine did not run the virtual launcher (it says so) is not held
/// against the nominal firing. The virtual launcher's thread runs under SCHED_FIFO where
/// permitted (said, with its stalls per minute); the summary ends with the bench's own
/// latencies, also on /bench/latency in the recording.
///
/// Examples:
///   launchbench demo
///   launchbench demo --fault friction:n=400,start=3 --json
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct DemoArgs {
    /// Bench config (default: the built-in reference launcher).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Where to record (default recordings/demo.mcap, or where that exists the next free
    /// recordings/demo-N.mcap; a file given here must be new, or --force).
    #[arg(long, value_name = "FILE")]
    record_file: Option<PathBuf>,
    #[command(flatten)]
    out: crate::common::Force,
    /// The fault of the second firing (virtual launcher syntax, see sim-launcher --help); times
    /// in launcher seconds, the second firing comes at about 3 s.
    #[arg(long, value_name = "SPEC", default_value = "leak:rate=1.5,start=3.0")]
    fault: String,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Serve the channels live to Foxglove on ADDR (default 127.0.0.1:8765); the demo then
    /// waits --live-wait seconds before firing, so a viewer can connect.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = liveview::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// Let --live serve an address that is not loopback (unauthenticated; said at start).
    #[arg(long)]
    live_public: bool,
    /// With --live: seconds to wait for a viewer before the first firing.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0, value_parser = crate::common::seconds)]
    live_wait: f64,
}

pub fn demo(a: DemoArgs) -> Result<ExitCode> {
    let cfg = match &a.config {
        Some(p) => launchbench::shell::files::load_config(p, &[])?,
        None => config::reference(),
    };
    // Everything that can be refused is refused before the recording is opened.
    a.fault
        .parse::<launchbench::launcher::Fault>()
        .map_err(|e| anyhow::anyhow!("--fault {}: {e}", a.fault))?;
    let record_file = match &a.record_file {
        Some(f) => {
            a.out
                .check(f, &a.config.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
            f.clone()
        }
        None => {
            let p = crate::common::free_name(std::path::Path::new("recordings/demo.mcap"));
            crate::common::Force::default().check(&p, &[])?;
            p
        }
    };
    let view = start_view(a.live, a.live_public, &cfg)?;
    let rec = crate::common::create_recorder(
        &record_file,
        recording_info(&cfg, "memory (demo)"),
        &cfg,
        Duration::from_millis(100),
        a.out.force,
    )?;
    rec.publish()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    if !a.json {
        println!(
            "demo: virtual launcher (plant) and bench (twin) on the in-process bus; second firing with fault {}",
            a.fault
        );
    }
    let plan = DemoPlan {
        fault: Some(a.fault.clone()),
        ..DemoPlan::default()
    };
    if view.is_some() {
        std::thread::sleep(Duration::from_secs_f64(a.live_wait.clamp(0.0, 600.0)));
    }
    let (mut summary, launcher) = rt.block_on(demo::demo(&cfg, Some(&rec), view.as_ref(), plan))?;
    let live_view = finish_view(view);
    finish_recording(rec, &mut summary)?;
    print_summary(&summary, a.json, Some(&record_file), live_view.as_ref())?;
    if !a.json {
        for r in &launcher.releases {
            println!(
                "virtual launcher (ground truth): released after {:.4} s at {:.3} m/s",
                (r.t_ns - r.fire_t_ns) as f64 * 1e-9,
                r.launch_velocity_mps
            );
        }
    }
    eprintln!("{}", launcher.pacing_line());
    if let Some(note) = stalls_note(&launcher.stalls) {
        eprintln!("{note}");
    }
    if summary.recording_incomplete.is_some() {
        return Ok(ExitCode::from(crate::common::EXIT_RECORDING_INCOMPLETE));
    }
    let verdict = demo::judge_demo(&summary.trials, &launcher);
    if verdict.nominal_excused {
        eprintln!("demo: the nominal firing's only flags are sensor silences inside those stalls; taken as passed");
    }
    Ok(if verdict.pass {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Summarise a recording, also one cut short by a crash, or a CAN log.
///
/// A recording: channels, message counts, time span, trials with their verdicts, drop
/// counters; a file cut short by a crash is read up to where its data ends. A CAN log
/// (candump, Vector ASC or BLF, told by its content): its frames by channel and kind (classic,
/// FD, remote, error), the span of their times, how many identifiers, and what could not be
/// read, each sort counted with its first position (`survey` gives each identifier's rate).
///
/// Examples:
///   launchbench inspect recordings/demo.mcap --json
///   launchbench inspect firing.blf
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct InspectArgs {
    /// The MCAP recording or CAN log.
    file: PathBuf,
    /// JSON output.
    #[arg(long)]
    json: bool,
}

pub fn inspect(a: InspectArgs) -> Result<ExitCode> {
    use launchbench::can::log::LogKind;
    let kind = launchbench::shell::logs::kind_of(&a.file).with_context(|| {
        format!(
            "{}: cannot read it",
            launchbench::excerpt::escape(&a.file.display().to_string())
        )
    })?;
    if kind.is_some_and(|k| k != LogKind::Mcap) {
        return inspect_log(&a);
    }
    let i = launchbench::shell::inspect::inspect(&a.file)?;
    let mut out = std::io::stdout().lock();
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&i)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    // A recording's names and metadata are foreign text: escaped, and a long value (not a
    // digest or a path) cut to an excerpt.
    let esc = launchbench::excerpt::escape;
    writeln!(out, "{}", esc(&a.file.display().to_string()))?;
    for (k, v) in &i.metadata {
        let v = if v.chars().count() > 256 {
            launchbench::excerpt::excerpt(v)
        } else {
            esc(v)
        };
        writeln!(out, "  {}: {v}", launchbench::excerpt::excerpt(k))?;
    }
    if let (Some(s), Some(e)) = (i.start_ns, i.end_ns) {
        writeln!(out, "  span: {:.3} s ({} messages)", (e - s) as f64 * 1e-9, i.messages)?;
    }
    for (topic, n) in &i.channels {
        writeln!(out, "  {:<24} {n}", esc(topic))?;
    }
    for t in &i.trials {
        let v = match t["invalid"].as_str() {
            Some(why) => format!("v not judged: {why}"),
            None => format!("v {:.3} m/s", t["launch_velocity_mps"].as_f64().unwrap_or(f64::NAN)),
        };
        writeln!(
            out,
            "  trial {}: {} — {v} (twin {:.3}), {} flags",
            t["trial"],
            t["verdict"],
            t["twin_launch_velocity_mps"].as_f64().unwrap_or(f64::NAN),
            t["flags"].as_array().map_or(0, |f| f.len())
        )?;
    }
    match &i.session {
        Some(s) => writeln!(
            out,
            "  frames received {}, dropped by the kernel {}, dropped by the recorder {}",
            s.frames_received, s.frames_dropped, s.recorder_dropped
        )?,
        None if i.not_launchbench.is_some() => {}
        None => writeln!(out, "  no session counters (the file was cut short)")?,
    }
    if let Some(l) = &i.bench_latency {
        writeln!(
            out,
            "  bench latency ({}, /bench/latency), µs:",
            if l.whole_session {
                format!("whole session, {:.1} s", l.window_ns as f64 * 1e-9)
            } else {
                "last second recorded (the file has no whole-session figures)".to_string()
            }
        )?;
        for (name, p) in [
            ("frame → processed", &l.frame_to_processed),
            ("tick lateness", &l.tick_lateness),
            ("frame → status sent", &l.frame_to_sent),
        ] {
            writeln!(out, "    {name:<20} {}", crate::common::percentiles_line(p))?;
        }
        if let Some(line) = crate::common::silence_line(l) {
            writeln!(out, "    {line}")?;
        }
    }
    if !i.launcher_stalls.is_empty() {
        let longest = i.launcher_stalls.iter().map(|s| s.duration_ns()).max().unwrap_or(0);
        writeln!(
            out,
            "  virtual launcher stalls (/launcher/stall): {}, longest {:.1} ms",
            i.launcher_stalls.len(),
            longest as f64 * 1e-6
        )?;
    }
    if let Some(l) = &i.status_latency {
        writeln!(
            out,
            "  sensor frame → BENCH_STATUS: median {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} frames)",
            l.p50_ms, l.p99_ms, l.max_ms, l.count
        )?;
    }
    for o in &i.bus_outages {
        match o.to_ns {
            Some(to) => writeln!(
                out,
                "  bus away for {:.1} ms from {:.3} s: {}",
                (to - o.from_ns) as f64 * 1e-6,
                o.from_ns.saturating_sub(i.start_ns.unwrap_or(o.from_ns)) as f64 * 1e-9,
                esc(&o.why)
            )?,
            None => writeln!(out, "  bus away to the end of the recording: {}", esc(&o.why))?,
        }
    }
    if let Some(t) = &i.truncated {
        writeln!(out, "  truncated: {}", launchbench::excerpt::escape(t))?;
    }
    if let Some(why) = &i.not_launchbench {
        writeln!(out, "  {why}")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// `inspect` of a CAN log: its summary, as text or JSON.
fn inspect_log(a: &InspectArgs) -> Result<ExitCode> {
    let s = launchbench::shell::logs::inspect(&a.file)?;
    let mut out = std::io::stdout().lock();
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&s)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    let esc = launchbench::excerpt::escape;
    writeln!(out, "{} ({} log)", esc(&a.file.display().to_string()), s.kind.name())?;
    writeln!(out, "  times count from {}", esc(&s.anchor))?;
    match (s.start_ns, s.end_ns) {
        (Some(start), Some(end)) => writeln!(
            out,
            "  {} frames over {:.3} s, from {}",
            s.frames,
            (end - start) as f64 * 1e-9,
            launchbench::can::log::utc_text(start)
        )?,
        _ => writeln!(out, "  no frames")?,
    }
    writeln!(
        out,
        "  classic {}, CAN FD {}, remote {}, error {}; {} identifiers ({} frames with 29-bit ones)",
        s.classic_frames, s.fd_frames, s.remote_frames, s.error_frames, s.identifiers, s.extended_frames
    )?;
    for c in &s.channels {
        writeln!(
            out,
            "  channel {:<12} {} frames",
            launchbench::excerpt::excerpt(&c.name),
            c.frames
        )?;
    }
    for line in launchbench::shell::logs::problem_lines(&s.problems) {
        writeln!(out, "  {line}")?;
    }
    Ok(ExitCode::SUCCESS)
}
