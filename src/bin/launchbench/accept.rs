//! `launchbench accept`: an acceptance campaign, recorded, judged and reported.

use crate::common::{print_report, stalls_note, ConfigArgs};
use anyhow::{bail, Context, Result};
use clap::Args;
use launchbench::campaign::{Campaign, Operator, PlannedTrial, Unattended};
use launchbench::launcher::{Fault, LauncherOptions};
use launchbench::shell::memory::MemoryBus;
use launchbench::shell::recorder::RecordingInfo;
use launchbench::shell::report::CampaignReport;
use launchbench::shell::session::{BusChoice, Session, SessionOptions};
use std::io::{BufRead, IsTerminal};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::mpsc;
use std::time::Duration;

/// Run an acceptance campaign: fire a plan's trials, judge them, write the reports.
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
    /// The config's detection power (`power --report DIR` wrote DIR/power.json), stated in the
    /// report's header; refused if it was computed for another config.
    #[arg(long, value_name = "FILE")]
    power: Option<PathBuf>,
    #[command(flatten)]
    ledger: crate::common::LedgerArgs,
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
    let power = a
        .power
        .as_deref()
        .map(|p| launchbench::shell::power::power_statement(p, &cfg))
        .transpose()?;
    let identity = a.ledger.identity(&cfg)?;
    let started_ns = launchbench::shell::unix_time_ns();
    let key = launchbench::shell::ledger::new_session_key("accept", &identity.station, started_ns);
    let recording = a.report.join("campaign.mcap");
    let info = RecordingInfo {
        notes: format!("acceptance campaign: {}", plan.name),
        attachments: vec![("plan.toml".into(), plan.text.clone())],
        metadata: crate::common::session_metadata(&identity, "accept", started_ns, &key),
        ..crate::common::recording_info(&cfg, &a.iface)
    };
    let rec = crate::common::create_recorder(&recording, info, &cfg, Duration::from_millis(100), a.out.force)?;
    let ledger = a.ledger.writer_with(crate::common::session_row(
        &key,
        "accept",
        &identity,
        Some(&plan),
        &cfg,
        started_ns,
    ));
    let mut campaign = Campaign::new(plan, operator);
    let bus = if virtual_launcher {
        BusChoice::Virtual {
            bus: MemoryBus::new(),
            launcher: LauncherOptions {
                faults: a.fault.clone(),
                charge_time_s: campaign.plan.charge_time_s,
                ..LauncherOptions::default()
            },
        }
    } else {
        BusChoice::Socket { iface: a.iface.clone() }
    };
    // Against the virtual launcher the campaign ends the session; live, Ctrl-C may too.
    let rt = if virtual_launcher {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?
    } else {
        tokio::runtime::Builder::new_current_thread().enable_all().build()?
    };
    let mut ledgered = launchbench::shell::ledger::writer::LedgeredCampaign::new(
        &mut campaign,
        ledger.as_ref(),
        &key,
        identity.serial(),
    );
    let outcome = rt
        .block_on(async {
            let session = Session::open(SessionOptions {
                recorder: Some(&rec),
                controller: Some(&mut ledgered),
                ..SessionOptions::new(&cfg, bus)
            })?;
            // The bus is open: the recording goes in place (a failed start leaves none).
            rec.publish()?;
            let outcome = if virtual_launcher {
                session.run(std::future::pending(), |_| {}).await
            } else {
                session
                    .run(
                        async {
                            let _ = tokio::signal::ctrl_c().await;
                        },
                        |_| {},
                    )
                    .await
            };
            anyhow::Ok(outcome?)
        })
        .context("campaign")?;
    let mut summary = outcome.summary;
    let stalls = match &outcome.launcher {
        Some(launcher) => {
            eprintln!("{}", launcher.pacing_line());
            launcher.stalls.clone()
        }
        None => Vec::new(),
    };
    drop(ledgered);
    crate::common::finish_recording(rec, &mut summary)?;
    let stopped = campaign.stopped().is_some() || !campaign.done();
    let outcome_name = launchbench::ledger::campaign_outcome(&campaign.plan, &campaign.results, stopped);
    let mut report = CampaignReport::of_campaign(&cfg, campaign, &summary, &recording, &a.iface, stalls)?;
    if let Some(line) = power {
        report.trace.power = line;
    }
    report.trace.identify(&identity);
    if let Some(w) = ledger {
        w.finish_session(
            &key,
            outcome_name,
            Some((
                launchbench::shell::ledger::rebuild::recording_path(&recording),
                report.trace.recording_sha256.clone(),
            )),
        );
        crate::common::ledger_problems(&w.close(), &a.report);
    }
    let files = report.write(&a.report, a.out.force)?;
    print_report(&report, a.json, &files)?;
    if let Some(note) = stalls_note(&report.launcher_stalls) {
        eprintln!("{note}");
    }
    if let Some(why) = &summary.recording_incomplete {
        eprintln!("the campaign's recording is incomplete: {why}");
    }
    Ok(if summary.recording_incomplete.is_some() {
        ExitCode::from(crate::common::EXIT_RECORDING_INCOMPLETE)
    } else if report.pass() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
