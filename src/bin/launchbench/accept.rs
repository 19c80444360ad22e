//! `launchbench accept`: an acceptance campaign, recorded, judged and reported.

use crate::common::{counting_interface_drops, stalls_note, ConfigArgs};
use anyhow::{bail, Context, Result};
use clap::Args;
use launchbench::bench::Bench;
use launchbench::campaign::{self, Campaign, Operator, PlannedTrial, TrialResult, Unattended};
use launchbench::config::BenchConfig;
use launchbench::launcher::Fault;
use launchbench::shell::demo;
use launchbench::shell::live::{self, Limits, RunSummary};
use launchbench::shell::recorder::{sha256_hex, Recorder, RecordingInfo, SessionStats};
use launchbench::shell::report::{self, CampaignReport, Traceability};
use launchbench::shell::socketcan::SocketCan;
use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::mpsc;
use std::time::Duration;

/// Run an acceptance campaign: fire every trial of a plan, judge it, and hand over the evidence.
///
/// For each trial of the plan (UAV mass, inflation pressure, repeats) the bench sets the UAV
/// mass, charges the launcher through FIRE_COMMAND (with the payload mass), fires when it is
/// armed, records the firing and judges the bench's trial against the plan's criteria. With
/// real hardware the operator confirms each firing at a prompt (type `fire`, or `stop`); --yes
/// fires unattended. `--iface virtual` runs the campaign against the built-in virtual launcher
/// on an in-process bus, in real time (its charge time is the plan's). Its thread runs under
/// SCHED_FIFO where permitted, its 1 ms loop paced with a short spin; stderr says how it was
/// scheduled and how often it still stalled (its loop did not run for 2 ms or more). Each stall
/// is recorded (/launcher/stall); a sensor_stale flag inside one is this machine's, not the
/// launcher's: listed as excused in the reports and not counted by no_sensor_faults. Real
/// hardware never gets this excuse.
///
/// DIR receives campaign.mcap (the recording, with config, DBC and plan attached),
/// report.json (every trial, every criterion, measured value, limit, pass/fail), report.html
/// (self-contained: plots of measured vs twin with the tolerance tubes and flags) and junit.xml
/// (one test case per trial × criterion). Every report names the software version and git
/// commit, the SHA-256 of config, plan, DBC and recording, the interface, kernel and drop counters.
///
/// A trial during which the bus went away (interface down or gone, bus-off) fails as not
/// judgeable; the campaign goes on once the bus is back (see run --help).
///
/// Exit code: 0 when every criterion of every trial holds, 1 when one fails, 2 on error, 3 when
/// the campaign ran but its recording is incomplete (a full disk: said; the report is written
/// from what it holds, if there is room for it).
///
/// Examples:
///   launchbench accept --iface virtual --config bench-configs/reference.toml --plan bench-configs/acceptance/nominal.toml --report reports/nominal
///   launchbench accept --iface vcan0 --config bench-configs/reference.toml --plan bench-configs/acceptance/fig8-validation.toml --report reports/fig8 --yes
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct AcceptArgs {
    /// CAN interface (e.g. can0, vcan0), or `virtual` for the built-in virtual launcher.
    #[arg(long)]
    iface: String,
    #[command(flatten)]
    cfg: ConfigArgs,
    /// The campaign plan (TOML), e.g. bench-configs/acceptance/nominal.toml.
    #[arg(long, value_name = "PLAN")]
    plan: PathBuf,
    /// Directory for the recording and the reports.
    #[arg(long, value_name = "DIR")]
    report: PathBuf,
    /// Fire without asking (unattended runs, CI).
    #[arg(long)]
    yes: bool,
    /// With --iface virtual: a fault of the virtual launcher (repeatable; see sim-launcher
    /// --help), e.g. friction:n=400,firing=2.
    #[arg(long, value_name = "SPEC")]
    fault: Vec<Fault>,
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    out: crate::common::Force,
}

/// Asks at the terminal, on a thread of its own, so the bench keeps running meanwhile.
struct Prompt {
    ask: mpsc::Sender<String>,
    answer: mpsc::Receiver<bool>,
}

impl Prompt {
    fn new() -> Self {
        let (ask, questions) = mpsc::channel::<String>();
        let (tell, answer) = mpsc::channel();
        std::thread::spawn(move || {
            let stdin = std::io::stdin();
            for q in questions {
                eprint!("{q}");
                let mut line = String::new();
                let fire = stdin.lock().read_line(&mut line).is_ok_and(|n| n > 0) && line.trim() == "fire";
                if tell.send(fire).is_err() {
                    break;
                }
            }
        });
        Prompt { ask, answer }
    }
}

impl Operator for Prompt {
    fn ask(&mut self, t: &PlannedTrial) {
        let _ = self.ask.send(format!(
            "trial {}: mount {} kg, charge to {:.0} Pa gauge. Clear the launch area, then type `fire` (anything else stops): ",
            t.index, t.uav_mass_kg, t.inflation_pressure_pa
        ));
    }
    fn poll(&mut self) -> Option<bool> {
        self.answer.try_recv().ok()
    }
}

pub fn accept(a: AcceptArgs) -> Result<ExitCode> {
    let cfg = a.cfg.load()?;
    crate::common::say_bus(&cfg);
    let plan = launchbench::shell::files::load_plan(&a.plan)?;
    let virtual_launcher = a.iface == "virtual";
    if !a.fault.is_empty() && !virtual_launcher {
        bail!("--fault is for the virtual launcher (--iface virtual); a real launcher has its own faults");
    }
    let operator: Box<dyn Operator> = if virtual_launcher || a.yes {
        Box::new(Unattended)
    } else if std::io::stdin().is_terminal() {
        Box::new(Prompt::new())
    } else {
        bail!("stdin is not a terminal: give --yes to fire unattended");
    };
    if !virtual_launcher {
        crate::common::check_interface(&a.iface)?;
    }
    // An earlier campaign's recording and reports are evidence: checked before anything opens.
    a.out.check_report_dir(&a.report, &[&a.cfg.config, &a.plan])?;
    let recording = a.report.join("campaign.mcap");
    let info = RecordingInfo {
        config_name: cfg.origin.clone(),
        config_text: cfg.text.clone(),
        dbc_text: cfg.bus.dbc_text.clone(),
        interface: a.iface.clone(),
        notes: format!("acceptance campaign: {}", plan.name),
        attachments: vec![("plan.toml".into(), plan.text.clone())],
    };
    let rec = Recorder::create(
        &recording,
        info,
        cfg.bus.recording_codec(),
        1 << 18,
        Duration::from_millis(100),
    )?;
    crate::common::warn_if_disk_nearly_full(&recording);
    let mut campaign = Campaign::new(plan, operator);
    let mut stalls = Vec::new();
    let summary = if virtual_launcher {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?;
        let faults = a.fault.clone();
        let (summary, launcher) = rt.block_on(demo::campaign_on_virtual_launcher(
            &cfg,
            &mut campaign,
            faults,
            Some(&rec),
        ))?;
        eprintln!("{}", launcher.pacing_line());
        stalls = launcher.stalls;
        summary
    } else {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        counting_interface_drops(&a.iface, || {
            rt.block_on(async {
                let mut sock = SocketCan::open_even_if_down(&a.iface, cfg.bus.fd)?;
                sock.force_receive_buffer(4 << 20)?;
                let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
                live::run_bench(
                    &mut sock,
                    &mut bench,
                    Some(&rec),
                    &launchbench::shell::unix_time_ns,
                    Limits::default(),
                    async {
                        let _ = tokio::signal::ctrl_c().await;
                    },
                    |_| {},
                    Some(&mut campaign),
                    None,
                    None,
                )
                .await
                .context("campaign")
            })
        })?
    };
    let incomplete = crate::common::finish_recording(
        rec,
        SessionStats {
            frames_received: summary.frames_received,
            frames_dropped: summary.frames_dropped,
            ..Default::default()
        },
    )?;
    let stopped = campaign
        .stopped()
        .map(str::to_string)
        .or_else(|| (!campaign.done()).then(|| "interrupted (Ctrl-C) before the plan was finished".to_string()));
    let rec_bytes = std::fs::read(&recording).with_context(|| format!("reading {}", recording.display()))?;
    let trace = traceability(
        &cfg,
        &campaign.plan,
        &recording,
        &rec_bytes,
        &a.iface,
        &summary,
        "accept",
    )?;
    let mut report = build_report(
        &cfg,
        campaign.plan,
        campaign.results,
        trace,
        &recording,
        &rec_bytes,
        stopped,
    )?;
    report.launcher_stalls = stalls;
    let files = report.write(&a.report)?;
    print_report(&report, a.json, &files)?;
    if let Some(note) = stalls_note(&report.launcher_stalls) {
        eprintln!("{note}");
    }
    if let Some(why) = &incomplete {
        eprintln!("the campaign's recording is incomplete: {why}");
    }
    Ok(if incomplete.is_some() {
        ExitCode::from(crate::common::EXIT_RECORDING_INCOMPLETE)
    } else if report.pass() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// The traceability block of a report.
pub fn traceability(
    cfg: &BenchConfig,
    plan: &campaign::Plan,
    recording: &Path,
    rec_bytes: &[u8],
    iface: &str,
    s: &RunSummary,
    source: &str,
) -> Result<Traceability> {
    Ok(Traceability {
        software: format!("launchbench {}", env!("CARGO_PKG_VERSION")),
        git_commit: report::GIT_COMMIT.to_string(),
        config: cfg.origin.clone(),
        config_sha256: sha256_hex(cfg.text.as_bytes()),
        plan: plan.origin.clone(),
        plan_sha256: sha256_hex(plan.text.as_bytes()),
        dbc_sha256: sha256_hex(cfg.bus.dbc_text.as_bytes()),
        recording: recording.display().to_string(),
        recording_sha256: sha256_hex(rec_bytes),
        interface: iface.to_string(),
        kernel: report::kernel(),
        frames_received: s.frames_received,
        frames_dropped: s.frames_dropped,
        interface_dropped: s.interface_dropped,
        recorder_dropped: s.recorder_dropped,
        generated_at: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        source: source.to_string(),
    })
}

/// Judged trials + their curves from the recording → the report.
pub fn build_report(
    cfg: &BenchConfig,
    plan: campaign::Plan,
    results: Vec<TrialResult>,
    trace: Traceability,
    recording: &Path,
    rec_bytes: &[u8],
    stopped: Option<String>,
) -> Result<CampaignReport> {
    let releases: Vec<(u32, u64, f64)> = results
        .iter()
        .filter_map(|r| r.summary.as_ref())
        .map(|t| (t.trial, t.release_t_ns, t.launch_time_s))
        .collect();
    let mut curves = report::curves_from_recording(recording, rec_bytes, &releases)?.into_iter();
    let curves = results
        .iter()
        .map(|r| {
            if r.summary.is_some() {
                curves.next().unwrap_or_default()
            } else {
                Default::default()
            }
        })
        .collect();
    Ok(CampaignReport {
        plan,
        results,
        trace,
        monitor: cfg.bench.monitor.clone(),
        curves,
        stopped,
        launcher_stalls: Vec::new(),
    })
}

pub fn print_report(r: &CampaignReport, json: bool, files: &[PathBuf]) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(&r.to_json())?)?;
        return Ok(());
    }
    writeln!(out, "{}", r.plan.name)?;
    writeln!(
        out,
        "{:<6} {:<24} {:>9} {:>9} {:>8} {:>8}  result",
        "trial", "set", "v [m/s]", "twin", "n [g]", "t [s]"
    )?;
    for t in &r.results {
        let s = t.summary.as_ref();
        let f = |x: Option<f64>, p: usize| x.map_or("-".to_string(), |v| format!("{v:.p$}"));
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
            "{:<6} {:<24} {:>9} {:>9} {:>8} {:>8}  {}",
            t.planned.index,
            t.planned.label,
            f(judged.map(|x| x.launch_velocity_mps), 3),
            f(s.map(|x| x.twin_launch_velocity_mps), 3),
            f(judged.map(|x| x.max_overload_g), 2),
            f(judged.map(|x| x.launch_time_s), 3),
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
