//! `launchbench replay`: the bench core run again on a recording's inputs.

use crate::common::{print_json, print_report, print_summary};
use anyhow::Result;
use clap::Args;
use launchbench::bench::{BenchCounts, TrialSummary};
use launchbench::campaign;
use launchbench::config::Override;
use launchbench::replay::{self, ClockAnomalies, Comparison};
use launchbench::shell::report::CampaignReport;
use launchbench::shell::{reader, replayed};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Run the bench core again on a recording, byte for byte, or re-judge it.
///
/// The same frames, timestamps, clock ticks and UAV mass as recorded.
///
/// With the config attached to the recording (the default) the replay reproduces the live run:
/// its verdicts and its twin, residual, flag, status and estimate channels, compared message by
/// message, byte for byte; a difference is an error (exit 2), unless the recording is cut short
/// or its recorder dropped records, which the output says. With --config (and --set) it
/// re-judges old trials with other tolerances or another launcher. It also reads candump logs
/// (`candump -l`) and Vector ASC and BLF logs (told by their content, not their name), whose
/// clock it synthesises at 1 kHz; --channel picks one bus of a log that holds several.
///
/// Exit code: 0 when no deviation was flagged, 1 when one was, 2 on error. With --report, as
/// `accept`: 0 when every criterion of every trial holds, 1 when one fails (a sensor silence
/// inside the virtual launcher's own recorded stalls, /launcher/stall, is excused as it was live).
///
/// Examples:
///   launchbench replay recordings/demo.mcap
///   launchbench replay recordings/demo.mcap --config bench-configs/reference.toml --set monitor.velocity_abs_mps=0.2 --json
///   launchbench replay candump-2026-12-13.log --config bench-configs/reference.toml
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct ReplayArgs {
    /// An MCAP recording of launchbench, or a CAN log: candump, Vector ASC or BLF.
    file: PathBuf,
    /// Of a log holding several buses, the one to replay (BLF, ASC: its number, from 1;
    /// candump: the interface). Default: all, and the output says which are there.
    #[arg(long, value_name = "N")]
    channel: Option<String>,
    /// Judge with this bench config instead of the one attached to the recording.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override a config value (of --config, or of the attached one).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<Override>,
    /// Print JSON: the trials, the channel comparisons, counters and speed.
    #[arg(long)]
    json: bool,
    /// Judge the replayed trials and write report.json, report.html and junit.xml here.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// The campaign plan whose criteria judge the trials (default: the plan attached to a
    /// campaign recording); trials are matched to the plan in order.
    #[arg(long, value_name = "PLAN")]
    plan: Option<PathBuf>,
    #[command(flatten)]
    out: crate::common::Force,
    /// With --report: the ledger the re-judged trials go to (a session `replay`, the unit and
    /// station the recording names).
    #[command(flatten)]
    ledger: crate::common::LedgerFile,
}

pub fn replay(a: ReplayArgs) -> Result<ExitCode> {
    let mut session = reader::read_channel(&a.file, a.channel.as_deref())?;
    for note in &session.notes {
        eprintln!("replay: {note}");
    }
    // A plan given is checked before the replay runs, not after.
    let plan_given = a
        .plan
        .as_deref()
        .map(launchbench::shell::files::load_plan)
        .transpose()?;
    if let Some(dir) = &a.report {
        let inputs: Vec<&std::path::Path> = [Some(a.file.as_path()), a.config.as_deref(), a.plan.as_deref()]
            .into_iter()
            .flatten()
            .collect();
        a.out.check_report_dir(dir, &inputs)?;
    }
    anyhow::ensure!(
        a.report.is_none() || plan_given.is_some() || session.plan_text.is_some(),
        "--report needs criteria: give --plan (the recording has no plan attached)"
    );
    let other = match (&a.config, a.set.is_empty()) {
        (Some(p), _) => Some(launchbench::shell::files::load_config(p, &a.set)?),
        (None, false) => {
            anyhow::ensure!(
                session.config_text.is_some(),
                "--set without --config needs a recording with a bench config attached"
            );
            Some(replay::attached_config(&session, &a.set)?)
        }
        (None, true) => None,
    };
    let rejudge = other.is_some();
    let cfg = replay::session_config(&session, other)?;
    // The recorded UAV mass is an input of the session (a campaign sets it per trial); an
    // explicit --set uav.mass_kg replaces it, and says so.
    let masses_replaced = replayed::replace_uav_mass(&mut session, &a.set, &cfg);
    let used_cfg = cfg.clone();
    let started = std::time::Instant::now();
    let outcome = replay::replay(&session, cfg);
    let elapsed_s = started.elapsed().as_secs_f64().max(1e-9);
    let comparisons = replay::compare(&session, &outcome);
    let exact_expected = replayed::exact_expected(&session, rejudge);
    let identical = comparisons.iter().all(|c| c.identical);
    let span_s = (outcome.span_ns.1 - outcome.span_ns.0) as f64 * 1e-9;
    let summary = replayed::summary(&session, &outcome);
    let mut out = std::io::stdout().lock();
    if a.json {
        drop(out);
        print_json(&ReplayJson {
            source: &session.source,
            format: session.format,
            rejudged: rejudge,
            identical,
            comparisons: &comparisons,
            trials: &summary.trials,
            frames: outcome.frames,
            counts: &outcome.counts,
            recorder_dropped: session.recorder_dropped,
            truncated: &session.truncated,
            synthetic_clock: session.synthetic_clock,
            unreadable_lines: session.unreadable_lines,
            notes: &session.notes,
            clock_anomalies: &session.clock,
            uav_mass_inputs_replaced: masses_replaced,
            span_s,
            elapsed_s,
            frames_per_s: outcome.frames as f64 / elapsed_s,
        })?;
    } else {
        writeln!(
            out,
            "replayed {} ({}): {} frames, {:.2} s of bus time in {:.3} s ({:.0}× real time, {:.2} M frames/s)",
            session.source,
            session.format,
            outcome.frames,
            span_s,
            elapsed_s,
            span_s / elapsed_s,
            outcome.frames as f64 / elapsed_s * 1e-6
        )?;
        if let Some(t) = &session.truncated {
            writeln!(
                out,
                "the recording is cut short ({}): replayed up to there",
                launchbench::excerpt::escape(t)
            )?;
        }
        if session.recorder_dropped > 0 {
            writeln!(
                out,
                "the recorder dropped {} records: the inputs are incomplete",
                session.recorder_dropped
            )?;
        }
        if session.unreadable_lines > 0 {
            writeln!(
                out,
                "{} lines or objects of the log were not frames",
                session.unreadable_lines
            )?;
        }
        if session.clock.backward_frames > 0 {
            writeln!(
                out,
                "{} frames were more than 1 s older than the newest frame before them and were left out (another time base: the bench's clock only runs forward)",
                session.clock.backward_frames
            )?;
        }
        if session.clock.forward_jumps > 0 {
            writeln!(
                out,
                "the log's time jumps forward {} time(s) by more than {} s; the clock was not ticked through those gaps",
                session.clock.forward_jumps,
                replay::MAX_TICKED_GAP_NS / 1_000_000_000
            )?;
        }
        if masses_replaced > 0 {
            writeln!(
                out,
                "--set uav.mass_kg: the recording's {masses_replaced} UAV mass input(s) replaced by {} kg",
                used_cfg.launcher.uav_mass_kg
            )?;
        }
        if session.format == "mcap" {
            for c in &comparisons {
                writeln!(
                    out,
                    "  {:<18} recorded {:>7}  replayed {:>7}  {}",
                    c.topic,
                    c.recorded,
                    c.replayed,
                    match c.first_difference {
                        None => "identical".to_string(),
                        Some(i) => format!("differs from message {i}"),
                    }
                )?;
            }
        }
        drop(out);
        print_summary(&summary, false, None, None)?;
    }
    let mut report_pass = None;
    if let Some(dir) = &a.report {
        let plan = match (plan_given, &session.plan_text) {
            (Some(p), _) => p,
            (None, Some(text)) => campaign::parse_plan(&format!("{} (attached plan.toml)", session.source), text)?,
            (None, None) => anyhow::bail!("--report needs criteria: give --plan (the recording has no plan attached)"),
        };
        let report = CampaignReport::of_replay(&used_cfg, plan, &session, &outcome, &summary, &a.file)?;
        report_pass = Some(report.pass());
        let files = report.write(dir, a.out.force)?;
        if let Some(w) = a.ledger.writer() {
            let identity = launchbench::ledger::Identity::from_metadata(&session.metadata);
            w.report("replay", &identity, &report, &used_cfg.origin, &a.file);
            crate::common::ledger_problems(&w.close(), &a.file);
        }
        if !a.json {
            print_report(&report, false, &files)?;
        }
    }
    if exact_expected && !identical {
        anyhow::bail!("the replay with the recording's own config differs from the recording (see above): the core is not deterministic");
    }
    if let Some(pass) = report_pass {
        return Ok(if pass { ExitCode::SUCCESS } else { ExitCode::from(1) });
    }
    Ok(if summary.flagged() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `replay --json`.
#[derive(Serialize)]
struct ReplayJson<'a> {
    source: &'a str,
    format: &'a str,
    rejudged: bool,
    identical: bool,
    comparisons: &'a [Comparison],
    trials: &'a [TrialSummary],
    frames: u64,
    counts: &'a BenchCounts,
    recorder_dropped: u64,
    truncated: &'a Option<String>,
    synthetic_clock: bool,
    unreadable_lines: usize,
    notes: &'a [String],
    clock_anomalies: &'a ClockAnomalies,
    uav_mass_inputs_replaced: usize,
    span_s: f64,
    elapsed_s: f64,
    frames_per_s: f64,
}
