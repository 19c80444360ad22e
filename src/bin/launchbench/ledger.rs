//! `launchbench ledger`: the trial ledger read (units, history, trials, yield, capability,
//! control charts, drift) and rebuilt from recordings.

use crate::common::print_json;
use anyhow::{bail, Result};
use clap::{Args, Subcommand, ValueEnum};
use launchbench::ledger::analysis::{self, GroupBy};
use launchbench::ledger::{SessionRow, SharedSession, TrialRow};
use launchbench::shell::ledger::{parquet, rebuild, Ledger, TrialFilter, DEFAULT_LEDGER};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// The trial ledger: every trial of every unit, across campaigns, benches and months.
///
/// `accept` writes each judged trial to the ledger as it is judged (one transaction per trial:
/// a crash loses at most the trial in progress), with the unit (`--unit` or the config's
/// `[unit] serial`), the station (`--station`, default the host name) and the operator. A row
/// holds the session (command, plan and config with their SHA-256, software, start, outcome,
/// the recording and its SHA-256), the trial (inputs, verdict, every figure with its standard
/// uncertainty), each measured figure against its limits, each flag with its statistic and
/// threshold, and a fit's identified parameters. The recordings are the evidence and the
/// ledger their index: `rebuild` replays them and writes the same rows.
///
/// The ledger is an SQLite file (WAL; two benches may write one file at once, each waiting up
/// to 30 s for the other's transaction), or a PostgreSQL database a lab's benches share:
/// `--ledger postgres://USER[:PASSWORD]@HOST[:PORT]/DB` (or postgresql://; libpq's URL and its
/// parameters, e.g. ?connect_timeout=5; neither PGPASSWORD nor ~/.pgpass is read). No TLS: for
/// a lab's own network. The password is never printed. Its schema is versioned: an older one
/// is migrated, a newer one refused.
///
/// Examples:
///   launchbench accept --iface virtual --config unit.toml --plan nominal.toml --report r/1 --unit SN-0042
///   launchbench ledger units
///   launchbench ledger history SN-0042
///   launchbench ledger yield --by station
///   launchbench ledger capability --csv
///   launchbench ledger control launch_velocity --condition "20 kg at 460 kPa"
///   launchbench ledger drift SN-0042
///   launchbench ledger rebuild reports/ --ledger rebuilt.sqlite
///   launchbench ledger report reports/ledger
///   launchbench ledger units --ledger postgres://bench@ledger.lab/launchbench
///   launchbench ledger export --parquet lake/ --unit SN-0042
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct LedgerArgs {
    /// The ledger: a file (default: ledger.sqlite in the working directory), or a PostgreSQL
    /// database, postgres://USER[:PASSWORD]@HOST[:PORT]/DB (no TLS).
    #[arg(long, value_name = "FILE|URL", env = "LAUNCHBENCH_LEDGER", global = true)]
    ledger: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long, global = true, conflicts_with = "csv")]
    json: bool,
    /// Print the table as CSV (RFC 4180).
    #[arg(long, global = true)]
    csv: bool,
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// Every unit the ledger names: sessions, trials, first and last seen, its latest campaign's outcome.
    Units,
    /// Every trial of one unit, oldest first.
    History {
        /// The unit's serial.
        serial: String,
    },
    /// Trials, oldest first, filtered.
    Trials {
        #[command(flatten)]
        filter: FilterArgs,
    },
    /// First-pass yield: of the units that ran a plan's campaign, those whose first campaign
    /// on it passed, with a 95 % Clopper–Pearson interval.
    Yield {
        #[arg(long, value_enum, default_value = "plan")]
        by: By,
    },
    /// Process capability of every figure with limits, per plan and planned condition: n, mean, σ within (moving
    /// range) and overall, Cp/Cpk and Pp/Ppk, Cpk's lower 95 % bound (Bissell); worst Cpk first.
    Capability,
    /// An individuals and moving-range chart of one figure over the campaigns' trials, with
    /// the Nelson rules (the Western Electric rules among them) that each point breaks.
    Control {
        /// A measured figure (e.g. launch_velocity, twin_velocity_error) or a trial figure
        /// (launch_velocity_mps, twin_error_rel, max_overload_g, launch_time_s).
        name: String,
        #[arg(long, value_name = "SERIAL")]
        unit: Option<String>,
        /// Only the trials of this planned condition, as `ledger capability` names them (the
        /// trial's label, e.g. "20 kg at 460 kPa"): one process per chart. Without it, a figure
        /// measured at several conditions mixes them, and the command says so.
        #[arg(long, value_name = "CONDITION")]
        condition: Option<String>,
    },
    /// A unit's drift over its life: its twin error trial after trial, and each identified
    /// parameter fit after fit, with a trend test (least squares and
    /// Mann–Kendall both rejecting at --alpha).
    Drift {
        serial: String,
        #[arg(long, default_value_t = 0.01)]
        alpha: f64,
    },
    /// Rebuilds the ledger's rows from recordings (files, or directories searched for *.mcap):
    /// each replayed with its attached config and judged against its attached plan. A session
    /// already in the ledger is replaced by its rebuilt rows.
    Rebuild {
        #[arg(required = true)]
        paths: Vec<PathBuf>,
    },
    /// Writes DIR/index.html: the ledger's dashboard, one self-contained page.
    ///
    /// Inline CSS and SVG, no script, nothing fetched: to open in any browser or attach to a
    /// review.
    ///
    /// It shows what the subcommands print, computed by the same functions: the units; first-pass
    /// yield by plan, station and day with its 95 % interval; the capability table, worst Cpk
    /// first, with n and the limits, a Cpk of fewer than 25 trials marked `few`; an individuals
    /// and moving-range chart of each measured figure (counts of flags and faults aside), its
    /// limits and zones drawn, each point that breaks a Nelson rule ringed and numbered, the
    /// uncertainties as whiskers; and each unit's history, its trials oldest first and its drift
    /// (twin error trial after trial, each identified parameter fit after fit, with the trend
    /// test's verdict), a drifting unit flagged at the top of the page and in red.
    ///
    /// An existing DIR/index.html is replaced only with --force. Exits 0 when written, whatever
    /// the ledger shows (`ledger drift` exits 1 for a drifting unit).
    ///
    /// Example: launchbench ledger report reports/ledger --ledger fleet.sqlite
    Report {
        /// The directory the page goes into (made if missing).
        dir: PathBuf,
        /// The drift test's false-alarm rate, as `ledger drift --alpha`.
        #[arg(long, default_value_t = 0.01)]
        alpha: f64,
        /// Replace an existing DIR/index.html.
        #[arg(long)]
        force: bool,
    },
    /// Exports the ledger as Parquet for DuckDB, Spark or pandas: a directory per table
    /// (sessions, trials, measurements, flags, parameters), partitioned Hive style by the UTC
    /// day of each session's start (trials/date=2026-12-23/part-0.parquet). Every row carries
    /// its session's identity (session, command, campaign, plan_sha256, unit, part_number,
    /// revision, station, operator, session_started_ns, session_outcome): no join needed.
    /// Times are Int64 ns (Unix for starts, the bench clock for releases and flags), figures
    /// Float64 in the unit their name ends in, each `_u_` column its standard uncertainty;
    /// a measurement's physical unit is `value_unit`. Written whole or not at all (into a
    /// directory beside DIR, then renamed); a table with no rows has no directory. Columns:
    /// docs/ledger.md.
    ///
    /// Example:
    ///   launchbench ledger export --parquet lake/ --since 2026-12-01
    ///   duckdb -c "SELECT unit, date, count(*) AS trials, avg(launch_velocity_mps) AS v
    ///              FROM read_parquet('lake/trials/*/*.parquet', hive_partitioning = true)
    ///              WHERE fired GROUP BY ALL ORDER BY ALL"
    #[command(verbatim_doc_comment)]
    Export {
        /// The directory to write (new, empty, or with --force an earlier export).
        #[arg(long, value_name = "DIR", required = true)]
        parquet: PathBuf,
        /// Replace an earlier export in DIR (a directory holding anything else is refused).
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        filter: FilterArgs,
    },
}

/// The sessions `ledger trials` and `ledger export` read: one set of options, one filter.
#[derive(Args)]
struct FilterArgs {
    /// Sessions of this unit (its serial).
    #[arg(long, value_name = "SERIAL")]
    unit: Option<String>,
    /// Sessions started on or after this UTC day (YYYY-MM-DD).
    #[arg(long, value_name = "DAY")]
    since: Option<String>,
    /// Sessions of this campaign (the plan's name).
    #[arg(long, value_name = "NAME")]
    campaign: Option<String>,
    /// Sessions of this plan (its SHA-256, or a prefix of 8 or more hex digits).
    #[arg(long, value_name = "SHA256")]
    plan: Option<String>,
}

impl FilterArgs {
    /// The filter these options say (`--since` a UTC day, `--plan` a prefix found in `l`).
    fn filter(self, l: &Ledger) -> Result<TrialFilter> {
        let since_ns = self.since.as_deref().map(day_start_ns).transpose()?;
        let plan_sha256 = self.plan.map(|p| full_plan_hash(l, &p)).transpose()?;
        Ok(TrialFilter {
            unit: self.unit,
            since_ns,
            campaign: self.campaign,
            plan_sha256,
            ..TrialFilter::default()
        })
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum By {
    Plan,
    Station,
    Day,
}

pub fn ledger(a: LedgerArgs) -> Result<ExitCode> {
    let path = a.ledger.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_LEDGER));
    let fmt = Format::of(&a);
    match a.what {
        What::Rebuild { paths } => return rebuild_cmd(&path, &paths, fmt),
        What::Report { dir, alpha, force } => return report_cmd(&path, &dir, alpha, force, fmt),
        What::Drift { alpha, .. } if !(alpha > 0.0 && alpha < 0.5) => {
            bail!("--alpha {alpha}: a test's false-alarm rate, between 0 and 0.5")
        }
        _ => {}
    }
    let l = Ledger::open_existing(&path)?;
    match a.what {
        What::Units => {
            let units = analysis::units(&l.sessions(None)?, &l.trials(&TrialFilter::default())?);
            if fmt == Format::Json {
                return json(&units);
            }
            table(
                fmt,
                &[
                    "unit",
                    "part",
                    "rev",
                    "sessions",
                    "trials",
                    "passed",
                    "first",
                    "last",
                    "last campaign",
                ],
                units
                    .iter()
                    .map(|u| {
                        vec![
                            u.serial.clone(),
                            u.part_number.clone().unwrap_or_default(),
                            u.revision.clone().unwrap_or_default(),
                            u.sessions.to_string(),
                            u.trials.to_string(),
                            u.trials_passed.to_string(),
                            analysis::utc_day(u.first_ns),
                            analysis::utc_day(u.last_ns),
                            u.last_campaign_outcome.clone().unwrap_or_default(),
                        ]
                    })
                    .collect(),
            )
        }
        What::History { serial } => {
            let f = TrialFilter {
                unit: Some(serial.clone()),
                ..TrialFilter::default()
            };
            let trials = l.trials(&f)?;
            if trials.is_empty() && l.sessions(Some(&serial))?.is_empty() {
                bail!(
                    "{}: no unit {} in the ledger (see `ledger units`)",
                    l.path(),
                    esc(&serial)
                );
            }
            trials_out(fmt, &trials)
        }
        What::Trials { filter } => trials_out(fmt, &l.trials(&filter.filter(&l)?)?),
        What::Yield { by } => {
            let by = match by {
                By::Plan => GroupBy::Plan,
                By::Station => GroupBy::Station,
                By::Day => GroupBy::Day,
            };
            let rows = analysis::first_pass_yield(&l.sessions(None)?, by);
            if fmt == Format::Json {
                return json(&rows);
            }
            table(
                fmt,
                &[
                    "group",
                    "units",
                    "first pass",
                    "yield",
                    "95 % interval",
                    "attempts",
                    "passed at last",
                ],
                rows.iter()
                    .map(|r| {
                        vec![
                            r.group.clone(),
                            r.units.to_string(),
                            r.first_pass.to_string(),
                            format!("{:.1} %", 100.0 * r.rate),
                            format!("{:.1}–{:.1} %", 100.0 * r.ci95.0, 100.0 * r.ci95.1),
                            r.attempts.to_string(),
                            r.eventually_passed.to_string(),
                        ]
                    })
                    .collect(),
            )
        }
        What::Capability => {
            let rows = l.capability(&TrialFilter::default())?;
            if fmt == Format::Json {
                return json(&rows);
            }
            let o = |x: Option<f64>| x.map_or_else(|| "–".to_string(), |v| format!("{v:.2}"));
            let lim = |x: Option<f64>| x.map_or_else(|| "–".to_string(), |v| format!("{v}"));
            table(
                fmt,
                &[
                    "plan",
                    "condition",
                    "figure",
                    "unit",
                    "n",
                    "failed",
                    "mean",
                    "σ within",
                    "σ overall",
                    "LSL",
                    "USL",
                    "Cp",
                    "Cpk",
                    "Cpk ≥ (95 %)",
                    "Pp",
                    "Ppk",
                ],
                rows.iter()
                    .map(|r| {
                        let c = &r.capability;
                        vec![
                            r.plan.clone(),
                            r.condition.clone(),
                            r.name.clone(),
                            r.unit.clone(),
                            c.n.to_string(),
                            r.failed.to_string(),
                            format!("{:.5}", c.mean),
                            format!("{:.3e}", c.sigma_within),
                            format!("{:.3e}", c.sigma_overall),
                            lim(c.lsl),
                            lim(c.usl),
                            o(c.cp),
                            o(c.cpk),
                            o(c.cpk_lower95),
                            o(c.pp),
                            o(c.ppk),
                        ]
                    })
                    .collect(),
            )?;
            let few = rows.iter().filter(|r| r.too_few_trials()).count();
            if fmt == Format::Table && few > 0 {
                println!(
                    "{few} of {} rows rest on fewer than {} trials: too few for Cpk to tell a capable process from a marginal one (see Cpk ≥)",
                    rows.len(),
                    analysis::CAPABILITY_MIN_TRIALS
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        What::Control { name, unit, condition } => {
            let f = TrialFilter {
                unit,
                ..TrialFilter::default()
            };
            let Some(mut series) = analysis::series(&name, &l.trials(&f)?, &l.measurements(&f)?) else {
                bail!(
                    "{}: no figure {} in the ledger: a measured figure (see `ledger capability`) or one of {}",
                    l.path(),
                    esc(&name),
                    analysis::TRIAL_FIGURES.join(", ")
                );
            };
            let conditions: Vec<String> = series.conditions().into_iter().map(str::to_string).collect();
            match &condition {
                Some(c) if !conditions.contains(c) => bail!(
                    "{}: {} has no trials at condition {}; its conditions: {}",
                    l.path(),
                    esc(&name),
                    esc(c),
                    conditions
                        .iter()
                        .map(|c| format!("\"{}\"", esc(c)))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                Some(c) => series = series.at_condition(c),
                None => {}
            }
            let Some(chart) = analysis::control(&series) else {
                bail!(
                    "{}: {} has {} values: a chart needs 2 or more",
                    l.path(),
                    esc(&name),
                    series.points.len()
                );
            };
            if fmt == Format::Json {
                #[derive(serde::Serialize)]
                struct J<'a> {
                    series: &'a analysis::Series,
                    chart: &'a launchbench::ledger::stats::ControlChart,
                }
                return json(&J {
                    series: &series,
                    chart: &chart,
                });
            }
            if fmt == Format::Table {
                println!(
                    "{name}: centre {:.6}, σ {:.3e} (MR̄/d₂), limits {:.6} … {:.6}; moving range centre {:.3e}, UCL {:.3e}",
                    chart.center, chart.sigma, chart.lcl, chart.ucl, chart.mr_center, chart.mr_ucl
                );
            }
            let rows = chart
                .points
                .iter()
                .zip(&series.points)
                .map(|(p, s)| {
                    vec![
                        (p.index + 1).to_string(),
                        s.unit.clone().unwrap_or_default(),
                        analysis::utc_day(s.started_ns),
                        s.trial.to_string(),
                        format!("{:.6}", p.value),
                        p.moving_range.map_or_else(String::new, |m| format!("{m:.3e}")),
                        p.violations.iter().map(|r| r.name()).collect::<Vec<_>>().join(" "),
                    ]
                })
                .collect();
            table(
                fmt,
                &["#", "unit", "day", "trial", "value", "moving range", "rules broken"],
                rows,
            )?;
            if fmt == Format::Table {
                let broken = chart.points.iter().filter(|p| !p.violations.is_empty()).count();
                println!("{broken} of {} points break a rule", chart.points.len());
                if condition.is_none() && conditions.len() > 1 {
                    println!(
                        "its points come from {} planned conditions, which differ by design: --condition charts one ({})",
                        conditions.len(),
                        conditions.iter().map(|c| format!("\"{}\"", esc(c))).collect::<Vec<_>>().join(", ")
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        What::Drift { serial, alpha } => {
            let f = TrialFilter {
                unit: Some(serial.clone()),
                ..TrialFilter::default()
            };
            let rows = analysis::drift(&serial, &l.trials(&f)?, &l.parameters(Some(&serial))?, alpha);
            // The slope's interval is the test's own, 1 − α.
            let interval = format!("{} % interval", 100.0 * (1.0 - alpha));
            if fmt == Format::Json {
                json(&rows)?;
            } else {
                table(
                    fmt,
                    &[
                        "quantity",
                        "unit",
                        "over",
                        "n",
                        "first",
                        "last",
                        "slope per step",
                        &interval,
                        "MK z",
                        "drifting",
                    ],
                    rows.iter()
                        .map(|r| {
                            let t = &r.trend;
                            vec![
                                r.name.clone(),
                                r.unit.clone(),
                                r.over.to_string(),
                                t.n.to_string(),
                                format!("{:.6}", r.first),
                                format!("{:.6}", r.last),
                                format!("{:.3e}", t.slope),
                                format!("{:.3e} … {:.3e}", t.slope_ci.0, t.slope_ci.1),
                                format!("{:.2}", t.mann_kendall_z),
                                if t.drifting { "DRIFTING" } else { "no" }.to_string(),
                            ]
                        })
                        .collect(),
                )?;
                if rows.is_empty() {
                    println!(
                        "{}: too few trials or fits of {} for a trend (3 or more)",
                        l.path(),
                        esc(&serial)
                    );
                }
                let short = rows
                    .iter()
                    .filter(|r| !launchbench::ledger::stats::mann_kendall_can_reject(r.trend.n, alpha));
                for r in short {
                    println!(
                        "{}: {} values are too few for the trend test to reject at α = {alpha}, whatever they are",
                        r.name, r.trend.n
                    );
                }
            }
            // Exit 1 when the unit drifts, as a failed check does.
            Ok(if rows.iter().any(|r| r.trend.drifting) {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            })
        }
        What::Rebuild { .. } | What::Report { .. } => unreachable!("handled above"),
        What::Export { parquet, force, filter } => export_cmd(&l, &filter.filter(&l)?, &parquet, force, fmt),
    }
}

fn export_cmd(l: &Ledger, f: &TrialFilter, dir: &std::path::Path, force: bool, fmt: Format) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    let done = parquet::export(l, f, dir, force)?;
    if fmt == Format::Json {
        return json(&done);
    }
    let shown = esc(&done.dir.display().to_string());
    table(
        fmt,
        &["table", "rows", "days", "first day", "last day"],
        done.tables
            .iter()
            .map(|t| {
                vec![
                    format!("{shown}/{}", t.table),
                    t.rows.to_string(),
                    t.partitions.len().to_string(),
                    t.partitions.first().map_or(String::new(), |p| p.0.clone()),
                    t.partitions.last().map_or(String::new(), |p| p.0.clone()),
                ]
            })
            .collect(),
    )?;
    if fmt == Format::Table {
        println!(
            "{shown}: Parquet (schema version {}) written in {:.2} s; read with DuckDB as read_parquet('{shown}/trials/*/*.parquet', hive_partitioning = true)",
            parquet::EXPORT_SCHEMA_VERSION,
            started.elapsed().as_secs_f64()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn rebuild_cmd(path: &std::path::Path, paths: &[PathBuf], fmt: Format) -> Result<ExitCode> {
    let recordings = rebuild::recordings(paths)?;
    if recordings.is_empty() {
        bail!("no recordings (*.mcap) under the paths given");
    }
    let mut l = Ledger::open(path)?;
    let (mut sessions, mut trials, mut failed) = (0, 0, 0);
    for r in &recordings {
        match rebuild::from_recording(r) {
            Ok(b) => {
                l.begin_session(&b.session)?;
                l.add_all(&b.trials)?;
                sessions += 1;
                trials += b.trials.len();
                if fmt == Format::Table {
                    println!(
                        "{}: {} session, unit {}, {} trials, {}",
                        r.display(),
                        b.session.command,
                        b.session.unit.as_deref().map_or("(none)".to_string(), esc),
                        b.trials.len(),
                        b.session.outcome
                    );
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("ledger rebuild: {}", esc(&e.to_string()));
            }
        }
    }
    if fmt == Format::Json {
        #[derive(serde::Serialize)]
        struct J {
            sessions: usize,
            trials: usize,
            failed: usize,
        }
        print_json(&J {
            sessions,
            trials,
            failed,
        })?;
    } else {
        println!(
            "{}: {sessions} sessions, {trials} trials rebuilt from {} recordings{}",
            l.path(),
            recordings.len(),
            if failed > 0 {
                format!(" ({failed} could not be read)")
            } else {
                String::new()
            }
        );
    }
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `ledger report`: the dashboard of the whole ledger, written whole or not at all.
fn report_cmd(path: &std::path::Path, dir: &std::path::Path, alpha: f64, force: bool, fmt: Format) -> Result<ExitCode> {
    use launchbench::shell::ledger::dashboard::{Dashboard, LedgerContents};
    if !(alpha > 0.0 && alpha < 0.5) {
        bail!("--alpha {alpha}: a test's false-alarm rate, between 0 and 0.5");
    }
    if fmt == Format::Csv {
        bail!("ledger report writes a page: --csv has no table to print (--json says what was written)");
    }
    let index = dir.join("index.html");
    // Refused before the ledger is read: an existing page is evidence too.
    launchbench::shell::output::check(&index, force, &[path])?;
    let l = Ledger::open_existing(path)?;
    let all = TrialFilter::default();
    let contents = LedgerContents {
        sessions: l.sessions(None)?,
        trials: l.trials(&all)?,
        measurements: l.measurements(&all)?,
        parameters: l.parameters(None)?,
    };
    let now = launchbench::shell::unix_time_ns() as i64;
    let d = Dashboard::of(l.path(), &contents, alpha, now);
    let written = launchbench::shell::output::write_whole(&index, d.html().as_bytes(), force)?;
    let drifting: Vec<&str> = d
        .units
        .iter()
        .filter(|u| u.drifting())
        .map(|u| u.summary.serial.as_str())
        .collect();
    if fmt == Format::Json {
        #[derive(serde::Serialize)]
        struct J<'a> {
            index: String,
            units: usize,
            trials: usize,
            drifting: &'a [&'a str],
        }
        return json(&J {
            index: written.display().to_string(),
            units: d.units.len(),
            trials: d.trials,
            drifting: &drifting,
        });
    }
    println!(
        "{}: {} units, {} trials{}",
        esc(&written.display().to_string()),
        d.units.len(),
        d.trials,
        if drifting.is_empty() {
            String::new()
        } else {
            format!(
                "; drifting: {}",
                drifting.iter().map(|s| esc(s)).collect::<Vec<_>>().join(", ")
            )
        }
    );
    Ok(ExitCode::SUCCESS)
}

fn trials_out(fmt: Format, trials: &[(SharedSession, TrialRow)]) -> Result<ExitCode> {
    if fmt == Format::Json {
        #[derive(serde::Serialize)]
        struct J<'a> {
            session: &'a SessionRow,
            trial: &'a TrialRow,
        }
        return json(
            &trials
                .iter()
                .map(|(s, t)| J { session: s, trial: t })
                .collect::<Vec<_>>(),
        );
    }
    let f = |x: Option<f64>, u: Option<f64>, d: usize| match (x, u) {
        (Some(x), Some(u)) => format!("{x:.d$} ± {u:.d$}"),
        (Some(x), None) => format!("{x:.d$}"),
        _ => String::new(),
    };
    table(
        fmt,
        &[
            "day",
            "unit",
            "station",
            "command",
            "campaign",
            "trial",
            "mass kg",
            "pressure kPa",
            "verdict",
            "pass",
            "launch velocity m/s",
            "twin m/s",
            "overload g",
            "cause",
            "recording",
        ],
        trials
            .iter()
            .map(|(s, t)| {
                vec![
                    analysis::utc_day(s.started_ns),
                    s.unit.clone().unwrap_or_default(),
                    s.station.clone(),
                    s.command.clone(),
                    s.campaign.clone().unwrap_or_default(),
                    t.idx.to_string(),
                    format!("{}", t.uav_mass_kg),
                    format!("{:.1}", t.inflation_pressure_pa * 1e-3),
                    t.not_judged
                        .as_ref()
                        .map(|_| "not judged".to_string())
                        .or(t.verdict.clone())
                        .unwrap_or_else(|| "not fired".into()),
                    t.pass
                        .map_or(String::new(), |p| if p { "pass" } else { "FAIL" }.to_string()),
                    f(t.launch_velocity_mps, t.launch_velocity_u_mps, 2),
                    f(t.twin_launch_velocity_mps, None, 2),
                    f(t.max_overload_g, t.max_overload_u_g, 2),
                    t.cause.clone().unwrap_or_default(),
                    s.recording.clone().unwrap_or_default(),
                ]
            })
            .collect(),
    )
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Format {
    Table,
    Json,
    Csv,
}

impl Format {
    fn of(a: &LedgerArgs) -> Self {
        if a.json {
            Format::Json
        } else if a.csv {
            Format::Csv
        } else {
            Format::Table
        }
    }
}

fn json(v: &impl serde::Serialize) -> Result<ExitCode> {
    print_json(v)?;
    Ok(ExitCode::SUCCESS)
}

fn esc(s: &str) -> String {
    launchbench::excerpt::escape(s)
}

/// A table (columns padded) or CSV; text from the ledger escaped for the terminal.
fn table(fmt: Format, head: &[&str], rows: Vec<Vec<String>>) -> Result<ExitCode> {
    let mut out = std::io::stdout().lock();
    if fmt == Format::Csv {
        let field = |s: &str| {
            if s.contains([',', '"', '\n', '\r']) {
                format!("\"{}\"", s.replace('"', "\"\""))
            } else {
                s.to_string()
            }
        };
        writeln!(out, "{}", head.iter().map(|h| field(h)).collect::<Vec<_>>().join(","))?;
        for r in &rows {
            writeln!(out, "{}", r.iter().map(|c| field(c)).collect::<Vec<_>>().join(","))?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    let rows: Vec<Vec<String>> = rows.into_iter().map(|r| r.iter().map(|c| esc(c)).collect()).collect();
    let mut w: Vec<usize> = head.iter().map(|h| h.chars().count()).collect();
    for r in &rows {
        for (i, c) in r.iter().enumerate() {
            w[i] = w[i].max(c.chars().count());
        }
    }
    let line = |cells: Vec<&str>| {
        cells
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{c}{}", " ".repeat(w[i] - c.chars().count())))
            .collect::<Vec<_>>()
            .join("  ")
            .trim_end()
            .to_string()
    };
    writeln!(out, "{}", line(head.to_vec()))?;
    for r in &rows {
        writeln!(out, "{}", line(r.iter().map(String::as_str).collect()))?;
    }
    if rows.is_empty() {
        writeln!(out, "(none)")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The start of a UTC day given as YYYY-MM-DD, in Unix ns.
fn day_start_ns(day: &str) -> Result<i64> {
    let bad = || anyhow::anyhow!("--since {}: a UTC day, YYYY-MM-DD", esc(day));
    let p: Vec<&str> = day.split('-').collect();
    let [y, m, d] = p.as_slice() else { return Err(bad()) };
    let (y, m, d): (i64, i64, i64) = (
        y.parse().map_err(|_| bad())?,
        m.parse().map_err(|_| bad())?,
        d.parse().map_err(|_| bad())?,
    );
    if !(1970..=9999).contains(&y) || !(1..=12).contains(&m) || !(1..=31).contains(&d) {
        return Err(bad());
    }
    // Days from civil (Hinnant), the inverse of analysis::utc_day; checked against it.
    let y2 = if m <= 2 { y - 1 } else { y };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let ns = (era * 146_097 + doe - 719_468) * 86_400_000_000_000;
    if analysis::utc_day(ns) != format!("{y:04}-{m:02}-{d:02}") {
        return Err(bad());
    }
    Ok(ns)
}

/// A plan's full SHA-256 from itself or a prefix of 8 or more hex digits, among the ledger's.
fn full_plan_hash(l: &Ledger, p: &str) -> Result<String> {
    if p.len() < 8 || !p.chars().all(|c| c.is_ascii_hexdigit()) {
        bail!(
            "--plan {}: a plan's SHA-256, or 8 or more of its first hex digits",
            esc(p)
        );
    }
    let p = p.to_ascii_lowercase();
    let mut found: Vec<String> = l
        .sessions(None)?
        .into_iter()
        .filter_map(|s| s.plan_sha256)
        .filter(|h| h.starts_with(&p))
        .collect();
    found.sort();
    found.dedup();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => bail!("--plan {p}: no plan of the ledger has that SHA-256"),
        n => bail!("--plan {p}: {n} plans of the ledger begin so: give more digits"),
    }
}
