//! The ledger's dashboard (`ledger report`): one self-contained HTML page (inline CSS and SVG,
//! no script, no fetch) of first-pass yield, capability, control charts and each unit's
//! history and drift. Pure string building: [`Dashboard::of`] asks the ledger's rows the same
//! questions the `ledger` subcommands ask (`ledger::analysis`), so the page and the CLI show
//! the same figures; [`Dashboard::html`] only lays them out. Every text from the ledger (a
//! serial, a station, a label) is escaped: a ledger is written by many benches and operators.

use crate::ledger::analysis::{self, CapabilityRow, DriftRow, GroupBy, Series, UnitSummary};
use crate::ledger::stats::{self, ControlChart, Rule, YieldRow};
use crate::ledger::{MeasurementRow, ParameterRow, SessionRow, SharedSession, TrialRow};
use crate::shell::report::esc;
use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

/// What the page is built from: the ledger's rows, as its read methods give them.
#[derive(Debug, Clone, Default)]
pub struct LedgerContents {
    pub sessions: Vec<SessionRow>,
    pub trials: Vec<(SharedSession, TrialRow)>,
    pub measurements: Vec<(SharedSession, MeasurementRow)>,
    pub parameters: Vec<(SharedSession, ParameterRow)>,
}

/// One figure's control chart: `ledger control NAME`'s series and chart, with each point's
/// standard uncertainty where the ledger has one.
#[derive(Debug, Clone)]
pub struct Chart {
    pub series: Series,
    pub chart: ControlChart,
    pub uncertainty: Vec<Option<f64>>,
    /// The figure's unit (m/s, g, …; empty for a ratio).
    pub unit: String,
    /// How many planned conditions its points come from.
    pub conditions: usize,
}

/// One fit's value of a parameter: (UTC day of the fit, value, standard error).
pub type FitValue = (String, f64, f64);

/// One fitted parameter over a unit's fits.
#[derive(Debug, Clone)]
pub struct Fits {
    pub key: String,
    pub si_unit: String,
    pub values: Vec<FitValue>,
}

/// One unit's page section: `ledger history` and `ledger drift` of it.
#[derive(Debug, Clone)]
pub struct UnitHistory {
    pub summary: UnitSummary,
    /// Its trials, oldest first (`ledger history SERIAL`).
    pub trials: Vec<(SharedSession, TrialRow)>,
    /// `ledger drift SERIAL --alpha` of it.
    pub drift: Vec<DriftRow>,
    /// Its twin error trial after trial (the values the drift's trend is over), with each
    /// one's standard uncertainty where the plan judged it.
    pub twin_error: Vec<(f64, Option<f64>)>,
    pub fits: Vec<Fits>,
}

impl UnitHistory {
    pub fn drifting(&self) -> bool {
        self.drift.iter().any(|d| d.trend.drifting)
    }
}

/// Everything the page shows, computed; [`Dashboard::html`] lays it out.
#[derive(Debug, Clone)]
pub struct Dashboard {
    /// The ledger's path, as shown.
    pub source: String,
    /// When the page was made (Unix ns).
    pub generated_ns: i64,
    /// The drift test's false-alarm rate.
    pub alpha: f64,
    pub sessions: usize,
    pub campaigns: usize,
    pub trials: usize,
    /// First-pass yield by plan, by station and by day (`ledger yield --by …`).
    pub yields: Vec<(&'static str, Vec<YieldRow>)>,
    /// `ledger capability`: worst Cpk first.
    pub capability: Vec<CapabilityRow>,
    pub charts: Vec<Chart>,
    pub units: Vec<UnitHistory>,
}

/// Whether a measurement is a count judged against zero (`high = 0`, no low: flags, faults,
/// dropped frames): a control chart of it is a row of zeros, so it is not charted.
fn is_count(m: &MeasurementRow) -> bool {
    m.low.is_none() && m.high == Some(0.0)
}

impl Dashboard {
    /// Asks `c` the questions of the `ledger` subcommands, each by the same function.
    pub fn of(source: &str, c: &LedgerContents, alpha: f64, generated_ns: i64) -> Dashboard {
        let yields = [
            ("plan", GroupBy::Plan),
            ("station", GroupBy::Station),
            ("day", GroupBy::Day),
        ]
        .into_iter()
        .map(|(name, by)| (name, analysis::first_pass_yield(&c.sessions, by)))
        .collect();
        let capability = analysis::capability(&c.measurements, &c.trials);
        // Each measured figure that is not a count, in name order.
        let mut names: Vec<&str> = c
            .measurements
            .iter()
            .filter(|(s, m)| s.command == analysis::JUDGING_COMMAND && !is_count(m))
            .map(|(_, m)| m.name.as_str())
            .collect();
        names.sort_unstable();
        names.dedup();
        let u_of: HashMap<(&str, i64, &str), Option<f64>> = c
            .measurements
            .iter()
            .map(|(s, m)| ((s.key.as_str(), m.trial, m.name.as_str()), m.uncertainty))
            .collect();
        let condition: HashMap<(&str, i64), String> = c
            .trials
            .iter()
            .map(|(s, t)| ((s.key.as_str(), t.idx), analysis::condition_of(t)))
            .collect();
        let charts = names
            .iter()
            .filter_map(|name| {
                let series = analysis::series(name, &c.trials, &c.measurements)?;
                let chart = analysis::control(&series)?;
                let uncertainty = series
                    .points
                    .iter()
                    .map(|p| u_of.get(&(p.session.as_str(), p.trial, *name)).copied().flatten())
                    .collect();
                let mut conds: Vec<&str> = series
                    .points
                    .iter()
                    .filter_map(|p| condition.get(&(p.session.as_str(), p.trial)).map(String::as_str))
                    .collect();
                conds.sort_unstable();
                conds.dedup();
                let unit = c
                    .measurements
                    .iter()
                    .find(|(_, m)| m.name == *name)
                    .map(|(_, m)| m.unit.clone())
                    .unwrap_or_default();
                Some(Chart {
                    conditions: conds.len(),
                    series,
                    chart,
                    uncertainty,
                    unit,
                })
            })
            .collect();
        let units = analysis::units(&c.sessions, &c.trials)
            .into_iter()
            .map(|summary| unit_history(summary, c, &u_of, alpha))
            .collect();
        Dashboard {
            source: source.to_string(),
            generated_ns,
            alpha,
            sessions: c.sessions.len(),
            campaigns: c
                .sessions
                .iter()
                .filter(|s| s.command == analysis::JUDGING_COMMAND)
                .count(),
            trials: c.trials.len(),
            yields,
            capability,
            charts,
            units,
        }
    }
}

/// A unit's rows as the CLI reads them for `history` and `drift` (its sessions' rows: the
/// ledger's `TrialFilter { unit }` and `parameters(Some(unit))`), and the answers.
fn unit_history(
    summary: UnitSummary,
    c: &LedgerContents,
    u_of: &HashMap<(&str, i64, &str), Option<f64>>,
    alpha: f64,
) -> UnitHistory {
    let serial = summary.serial.as_str();
    let trials: Vec<(SharedSession, TrialRow)> = c
        .trials
        .iter()
        .filter(|(s, _)| s.unit.as_deref() == Some(serial))
        .cloned()
        .collect();
    let parameters: Vec<(SharedSession, ParameterRow)> = c
        .parameters
        .iter()
        .filter(|(s, _)| s.unit.as_deref() == Some(serial))
        .cloned()
        .collect();
    let drift = analysis::drift(serial, &trials, &parameters, alpha);
    // The values drift's trend runs over: its own trials' twin error (drift keeps the trials
    // whose row names the unit).
    let own: Vec<(SharedSession, TrialRow)> = trials
        .iter()
        .filter(|(_, t)| t.unit.as_deref() == Some(serial))
        .cloned()
        .collect();
    let twin_error = analysis::series("twin_error_rel", &own, &[])
        .map(|s| {
            s.points
                .iter()
                .map(|p| {
                    let u = u_of
                        .get(&(p.session.as_str(), p.trial, "twin_velocity_error"))
                        .copied()
                        .flatten();
                    (p.value, u)
                })
                .collect()
        })
        .unwrap_or_default();
    // Grouped as drift groups them: by parameter and unit, fit after fit.
    let mut by: BTreeMap<(&str, &str), Vec<FitValue>> = BTreeMap::new();
    for (s, p) in parameters.iter().filter(|(_, p)| p.unit.as_deref() == Some(serial)) {
        by.entry((&p.key, &p.si_unit))
            .or_default()
            .push((analysis::utc_day(s.started_ns), p.value, p.std_error));
    }
    let fits = by
        .into_iter()
        .map(|((key, si), values)| Fits {
            key: key.to_string(),
            si_unit: si.to_string(),
            values,
        })
        .collect();
    UnitHistory {
        summary,
        trials,
        drift,
        twin_error,
        fits,
    }
}

/// A number to `n` significant digits, without exponent for ordinary magnitudes.
fn sig(v: f64, n: usize) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{v:.*e}", n.saturating_sub(1));
    }
    let decimals = (n as i32 - 1 - mag).max(0) as usize;
    format!("{v:.decimals$}")
}

/// A value with its standard uncertainty, the value to the uncertainty's precision.
fn with_u(v: f64, u: Option<f64>) -> String {
    match u.filter(|u| u.is_finite() && *u > 0.0) {
        Some(u) => {
            let decimals = (1 - u.log10().floor() as i32).clamp(0, 9) as usize;
            if v.abs() >= 1e-4 && v.abs() < 1e6 {
                format!("{v:.decimals$} ± {u:.decimals$}")
            } else {
                format!("{} ± {}", sig(v, 3), sig(u, 2))
            }
        }
        None => sig(v, 4),
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "–".to_string(), |v| format!("{v:.2}"))
}

fn lim(x: Option<f64>) -> String {
    x.map_or_else(|| "–".to_string(), |v| format!("{v}"))
}

/// The colour of the i-th unit's points (Okabe–Ito: told apart with any colour vision).
fn colour(i: usize) -> &'static str {
    const C: [&str; 7] = [
        "#0072b2", "#e69f00", "#009e73", "#cc79a7", "#56b4e9", "#d55e00", "#000000",
    ];
    C[i % C.len()]
}

/// Cpk's class: under 1 not capable, under 1.33 marginal.
fn cpk_class(cpk: Option<f64>) -> &'static str {
    match cpk {
        Some(c) if c < 1.0 => "bad",
        Some(c) if c < 1.33 => "warn",
        Some(_) => "good",
        None => "",
    }
}

impl Dashboard {
    /// The self-contained page.
    pub fn html(&self) -> String {
        let mut h = String::new();
        let drifting: Vec<&UnitHistory> = self.units.iter().filter(|u| u.drifting()).collect();
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
             <title>Trial ledger — {} units</title>\n<style>{CSS}</style></head><body>\n",
            self.units.len()
        );
        let _ = writeln!(h, "<h1>Trial ledger</h1>");
        let _ = writeln!(
            h,
            "<p class=\"meta\">{} — {} units, {} sessions ({} campaigns), {} trials. Made {} UTC by \
             <code>launchbench ledger report</code>; each figure is the one the <code>ledger</code> \
             subcommand named beside it prints.</p>",
            esc(&self.source),
            self.units.len(),
            self.sessions,
            self.campaigns,
            self.trials,
            esc(&utc_time(self.generated_ns))
        );
        if drifting.is_empty() {
            let _ = writeln!(
                h,
                "<p class=\"ok-banner\">No unit drifts (least squares and Mann–Kendall both rejecting at α = {}).</p>",
                self.alpha
            );
        } else {
            let _ = write!(h, "<div class=\"alert\"><b>Drifting:</b> ");
            for (i, u) in drifting.iter().enumerate() {
                let _ = write!(
                    h,
                    "{}<a href=\"#{}\">{}</a> ({})",
                    if i > 0 { ", " } else { "" },
                    anchor(&u.summary.serial),
                    esc(&u.summary.serial),
                    esc(&u
                        .drift
                        .iter()
                        .filter(|d| d.trend.drifting)
                        .map(|d| d.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "))
                );
            }
            let _ = writeln!(
                h,
                " — least squares and Mann–Kendall both reject “no trend” at α = {}.</div>",
                self.alpha
            );
        }
        h += "<nav><a href=\"#units\">Units</a> · <a href=\"#yield\">First-pass yield</a> · \
              <a href=\"#capability\">Capability</a> · <a href=\"#control\">Control charts</a> · \
              <a href=\"#history\">Unit histories</a></nav>\n";
        self.units_table(&mut h);
        self.yield_section(&mut h);
        self.capability_section(&mut h);
        self.control_section(&mut h);
        self.history_section(&mut h);
        h += "</body></html>\n";
        h
    }

    fn units_table(&self, h: &mut String) {
        *h += "<h2 id=\"units\">Units <span class=\"cli\">ledger units</span></h2>\n";
        *h += "<table><tr><th>unit</th><th>part</th><th>rev</th><th>sessions</th><th>trials</th>\
               <th>passed</th><th>first</th><th>last</th><th>last campaign</th><th>drift</th></tr>\n";
        for u in &self.units {
            let s = &u.summary;
            let _ = writeln!(
                h,
                "<tr{}><td><a href=\"#{}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
                 <td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                if u.drifting() { " class=\"drifting\"" } else { "" },
                anchor(&s.serial),
                esc(&s.serial),
                esc(s.part_number.as_deref().unwrap_or("")),
                esc(s.revision.as_deref().unwrap_or("")),
                s.sessions,
                s.trials,
                s.trials_passed,
                analysis::utc_day(s.first_ns),
                analysis::utc_day(s.last_ns),
                outcome(s.last_campaign_outcome.as_deref().unwrap_or("")),
                drift_badge(u)
            );
        }
        *h += "</table>\n";
        if self.units.is_empty() {
            *h += "<p>No session of the ledger names a unit.</p>\n";
        }
    }

    fn yield_section(&self, h: &mut String) {
        *h += "<h2 id=\"yield\">First-pass yield</h2>\n<p>Of the units with a finished campaign on a plan, \
               those whose first campaign on it passed; the interval is the exact (Clopper–Pearson) 95 % one.</p>\n";
        for (by, rows) in &self.yields {
            let _ = writeln!(h, "<h3>By {by} <span class=\"cli\">ledger yield --by {by}</span></h3>");
            if rows.is_empty() {
                *h += "<p>No finished campaign of a named unit.</p>\n";
                continue;
            }
            let _ = writeln!(
                h,
                "<table class=\"yield\"><tr><th>{by}</th><th>units</th><th>first pass</th><th>yield</th>\
                 <th>95 % interval</th><th></th><th>attempts</th><th>passed at last</th></tr>"
            );
            for r in rows {
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{}</td><td class=\"num\">{:.1} %</td><td>{:.1}–{:.1} %</td>\
                     <td>{}</td><td>{}</td><td>{}</td></tr>",
                    esc(&r.group),
                    r.units,
                    r.first_pass,
                    100.0 * r.rate,
                    100.0 * r.ci95.0,
                    100.0 * r.ci95.1,
                    yield_bar(r),
                    r.attempts,
                    r.eventually_passed
                );
            }
            *h += "</table>\n";
        }
    }

    fn capability_section(&self, h: &mut String) {
        let _ = writeln!(
            h,
            "<h2 id=\"capability\">Capability <span class=\"cli\">ledger capability</span></h2>\n\
             <p>Per plan, planned condition and figure, worst Cpk first. σ within is MR̄/d₂, σ overall the \
             sample standard deviation; Cpk ≥ is Bissell's lower 95 % bound. Cpk under 1 is red, under 1.33 \
             amber. <span class=\"few\">few</span>: fewer than {} trials, too few for the index to tell a \
             capable process from a marginal one.</p>",
            analysis::CAPABILITY_MIN_TRIALS
        );
        if self.capability.is_empty() {
            *h += "<p>No figure with limits has two or more trials.</p>\n";
            return;
        }
        *h += "<table class=\"cap\"><tr><th>plan</th><th>condition</th><th>figure</th><th>unit</th><th>n</th>\
               <th>failed</th><th>mean</th><th>σ within</th><th>σ overall</th><th>LSL</th><th>USL</th><th>Cp</th>\
               <th>Cpk</th><th>Cpk ≥ (95 %)</th><th>Pp</th><th>Ppk</th></tr>\n";
        for r in &self.capability {
            let c = &r.capability;
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}{}</td><td{}>{}</td><td>{:.5}</td>\
                 <td>{:.3e}</td><td>{:.3e}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"cpk {}\">{}</td>\
                 <td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&r.plan),
                esc(&r.condition),
                esc(&r.name),
                esc(&r.unit),
                c.n,
                if r.too_few_trials() {
                    " <span class=\"few\">few</span>"
                } else {
                    ""
                },
                if r.failed > 0 { " class=\"bad\"" } else { "" },
                r.failed,
                c.mean,
                c.sigma_within,
                c.sigma_overall,
                lim(c.lsl),
                lim(c.usl),
                opt(c.cp),
                cpk_class(c.cpk),
                opt(c.cpk),
                opt(c.cpk_lower95),
                opt(c.pp),
                opt(c.ppk)
            );
        }
        *h += "</table>\n";
    }

    fn control_section(&self, h: &mut String) {
        *h += "<h2 id=\"control\">Control charts</h2>\n<p>Individuals and moving range of each measured figure \
               over every campaign's trials in time order (counts of flags and faults left out). Centre x̄, \
               σ = MR̄/d₂, limits x̄ ± 3σ (dashed), 1σ and 2σ zones dotted; the moving range's limit D₄·MR̄. \
               Whiskers: ± the standard uncertainty. A point that completes a Nelson rule is ringed red and \
               numbered with the rules (MR: the moving range's limit).</p>\n";
        let serials: Vec<&str> = self.units.iter().map(|u| u.summary.serial.as_str()).collect();
        if self.charts.is_empty() {
            *h += "<p>No measured figure has two or more values.</p>\n";
        }
        for c in &self.charts {
            let name = &c.series.name;
            let ch = &c.chart;
            let _ = writeln!(
                h,
                "<section class=\"chart\"><h3>{} <span class=\"cli\">ledger control {}</span></h3>",
                esc(name),
                esc(name)
            );
            let broken = ch.points.iter().filter(|p| !p.violations.is_empty()).count();
            let _ = writeln!(
                h,
                "<p>centre {} {u}, σ {} {u}, limits {} … {} {u}; moving range centre {}, UCL {}. \
                 <b class=\"{}\">{broken} of {} points break a rule.</b>{}</p>",
                sig(ch.center, 5),
                sig(ch.sigma, 3),
                sig(ch.lcl, 5),
                sig(ch.ucl, 5),
                sig(ch.mr_center, 3),
                sig(ch.mr_ucl, 3),
                if broken > 0 { "bad" } else { "good" },
                ch.points.len(),
                if c.conditions > 1 {
                    format!(
                        " Its points come from {} planned conditions, which differ by design: the capability \
                         table keeps them apart.",
                        c.conditions
                    )
                } else {
                    String::new()
                },
                u = esc(&c.unit)
            );
            *h += &legend(&serials);
            *h += &control_svg(c, &serials);
            let rows: Vec<String> = ch
                .points
                .iter()
                .zip(&c.series.points)
                .filter(|(p, _)| !p.violations.is_empty())
                .map(|(p, s)| {
                    format!(
                        "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                        p.index + 1,
                        esc(s.unit.as_deref().unwrap_or("")),
                        analysis::utc_day(s.started_ns),
                        s.trial,
                        with_u(p.value, c.uncertainty.get(p.index).copied().flatten()),
                        p.violations
                            .iter()
                            .map(|r| format!("{} ({})", rule_tag(*r), r.describe()))
                            .collect::<Vec<_>>()
                            .join("<br>")
                    )
                })
                .collect();
            if !rows.is_empty() {
                *h += "<details><summary>The points that break a rule</summary><table><tr><th>#</th><th>unit</th>\
                       <th>day</th><th>trial</th><th>value</th><th>rules</th></tr>\n";
                *h += &rows.join("\n");
                *h += "</table></details>\n";
            }
            *h += "</section>\n";
        }
    }

    fn history_section(&self, h: &mut String) {
        let _ = writeln!(
            h,
            "<h2 id=\"history\">Unit histories</h2>\n<p>Each unit's trials oldest first <span class=\"cli\">ledger \
             history SERIAL</span>, and its drift <span class=\"cli\">ledger drift SERIAL --alpha {}</span>: its \
             twin error ((measured − twin)/twin launch velocity) trial after trial and each identified parameter \
             fit after fit, with the least-squares slope (its {} % interval) and Mann–Kendall's z. A unit drifts \
             when both reject “no trend” at α = {}.</p>",
            self.alpha,
            sig(100.0 * (1.0 - self.alpha), 3),
            self.alpha
        );
        for u in &self.units {
            let s = &u.summary;
            let _ = writeln!(
                h,
                "<section class=\"unit{}\" id=\"{}\"><h3>{} {}</h3>",
                if u.drifting() { " drifting" } else { "" },
                anchor(&s.serial),
                esc(&s.serial),
                drift_badge(u)
            );
            self.drift_table(h, u);
            *h += "<div class=\"plots\">";
            if u.twin_error.len() >= 2 {
                let d = u.drift.iter().find(|d| d.name == "twin_error_rel");
                *h += &trend_svg("twin error (measured − twin)/twin", "", "trial", &u.twin_error, d);
            }
            for f in &u.fits {
                let d = u.drift.iter().find(|d| d.over == "session" && d.name == f.key);
                let pts: Vec<(f64, Option<f64>)> = f.values.iter().map(|(_, v, e)| (*v, Some(*e))).collect();
                if pts.len() >= 2 {
                    *h += &trend_svg(&f.key, &f.si_unit, "fit", &pts, d);
                }
            }
            *h += "</div>\n";
            *h += "<details open><summary>Its trials, oldest first</summary>";
            trials_table(h, &u.trials);
            *h += "</details>\n</section>\n";
        }
    }

    fn drift_table(&self, h: &mut String, u: &UnitHistory) {
        if u.drift.is_empty() {
            *h += "<p>Too few trials or fits for a trend (3 or more).</p>\n";
            return;
        }
        *h += "<table class=\"drift\"><tr><th>quantity</th><th>unit</th><th>over</th><th>n</th><th>first</th>\
               <th>last</th><th>slope per step</th><th>interval</th><th>t</th><th>MK z</th><th>verdict</th></tr>\n";
        for d in &u.drift {
            let t = &d.trend;
            let verdict = if t.drifting {
                "<b class=\"bad\">DRIFTING</b>".to_string()
            } else if !stats::mann_kendall_can_reject(t.n, self.alpha) {
                format!(
                    "no trend shown: {} values are too few to reject at α = {}",
                    t.n, self.alpha
                )
            } else {
                "no trend".to_string()
            };
            let _ = writeln!(
                h,
                "<tr{}><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.3e}</td>\
                 <td>{:.3e} … {:.3e}</td><td>{}</td><td>{:.2}</td><td>{verdict}</td></tr>",
                if t.drifting { " class=\"drifting\"" } else { "" },
                esc(&d.name),
                esc(&d.unit),
                d.over,
                t.n,
                sig(d.first, 5),
                sig(d.last, 5),
                t.slope,
                t.slope_ci.0,
                t.slope_ci.1,
                sig(t.t, 3),
                t.mann_kendall_z
            );
        }
        *h += "</table>\n";
    }
}

fn trials_table(h: &mut String, trials: &[(SharedSession, TrialRow)]) {
    *h += "<table class=\"trials\"><tr><th>day</th><th>station</th><th>command</th><th>campaign</th>\
           <th>outcome</th><th>trial</th><th>condition</th><th>verdict</th><th>pass</th><th>launch velocity [m/s]</th>\
           <th>twin [m/s]</th><th>overload [g]</th><th>launch time [s]</th><th>cause</th></tr>\n";
    for (s, t) in trials {
        let f = |x: Option<f64>, u: Option<f64>| x.map_or_else(String::new, |x| with_u(x, u));
        let pass = match t.pass {
            Some(true) => "<td class=\"good\">pass</td>",
            Some(false) => "<td class=\"bad\">FAIL</td>",
            None => "<td></td>",
        };
        let verdict = t
            .not_judged
            .as_ref()
            .map(|_| "not judged".to_string())
            .or(t.verdict.clone())
            .unwrap_or_else(|| "not fired".into());
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>{pass}\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            analysis::utc_day(s.started_ns),
            esc(&s.station),
            esc(&s.command),
            esc(s.campaign.as_deref().unwrap_or("")),
            outcome(&s.outcome),
            t.idx,
            esc(&analysis::condition_of(t)),
            esc(&verdict),
            f(t.launch_velocity_mps, t.launch_velocity_u_mps),
            f(t.twin_launch_velocity_mps, None),
            f(t.max_overload_g, t.max_overload_u_g),
            f(t.launch_time_s, t.launch_time_u_s),
            esc(t.cause.as_deref().unwrap_or(""))
        );
    }
    *h += "</table>\n";
}

fn outcome(o: &str) -> String {
    let class = match o {
        "pass" => "good",
        "fail" => "bad",
        _ => "",
    };
    format!("<span class=\"{class}\">{}</span>", esc(o))
}

fn drift_badge(u: &UnitHistory) -> &'static str {
    if u.drifting() {
        "<span class=\"badge\">DRIFTING</span>"
    } else if u.drift.is_empty() {
        "<span class=\"quiet\">too few values</span>"
    } else {
        "<span class=\"good\">no drift</span>"
    }
}

/// A fragment identifier for a unit: its serial in hex, so that no serial can break out of
/// the attribute or collide with another's.
fn anchor(serial: &str) -> String {
    let mut a = String::from("unit-");
    for b in serial.bytes() {
        let _ = write!(a, "{b:02x}");
    }
    a
}

fn rule_tag(r: Rule) -> String {
    r.nelson().map_or_else(|| "MR".to_string(), |n| n.to_string())
}

/// The UTC date and time (to the minute) of a Unix time in ns.
fn utc_time(t_ns: i64) -> String {
    let s = t_ns.div_euclid(1_000_000_000).rem_euclid(86_400);
    format!("{} {:02}:{:02}", analysis::utc_day(t_ns), s / 3600, s / 60 % 60)
}

/// A yield's bar: the rate filled, its 95 % interval as a whisker, on 0–100 %.
fn yield_bar(r: &YieldRow) -> String {
    let w = 160.0;
    let x = |p: f64| 2.0 + p.clamp(0.0, 1.0) * w;
    format!(
        "<svg class=\"bar\" width=\"{}\" height=\"14\" viewBox=\"0 0 {} 14\" role=\"img\" aria-label=\"{:.1} %\">\
         <rect x=\"2\" y=\"3\" width=\"{w}\" height=\"8\" fill=\"#eee\"/>\
         <rect x=\"2\" y=\"3\" width=\"{:.1}\" height=\"8\" fill=\"#5a9bd5\"/>\
         <line x1=\"{:.1}\" x2=\"{:.1}\" y1=\"7\" y2=\"7\" stroke=\"#222\"/>\
         <line x1=\"{:.1}\" x2=\"{:.1}\" y1=\"3\" y2=\"11\" stroke=\"#222\"/>\
         <line x1=\"{:.1}\" x2=\"{:.1}\" y1=\"3\" y2=\"11\" stroke=\"#222\"/></svg>",
        w + 4.0,
        w + 4.0,
        100.0 * r.rate,
        x(r.rate) - 2.0,
        x(r.ci95.0),
        x(r.ci95.1),
        x(r.ci95.0),
        x(r.ci95.0),
        x(r.ci95.1),
        x(r.ci95.1)
    )
}

fn legend(serials: &[&str]) -> String {
    let mut l = String::from("<p class=\"legend\">");
    for (i, s) in serials.iter().enumerate() {
        let _ = write!(
            l,
            "<span><svg width=\"10\" height=\"10\"><circle cx=\"5\" cy=\"5\" r=\"4\" fill=\"{}\"/></svg> {}</span> ",
            colour(i),
            esc(s)
        );
    }
    l += "<span><svg width=\"14\" height=\"14\"><circle cx=\"7\" cy=\"7\" r=\"6\" fill=\"none\" stroke=\"#d00\" \
          stroke-width=\"2\"/></svg> breaks a rule</span></p>\n";
    l
}

/// A plot's frame: the value range to the pixel range, and its y ticks.
struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    lo: f64,
    hi: f64,
    n: usize,
}

impl Frame {
    fn new(width: f64, height: f64, n: usize, lo: f64, hi: f64) -> Frame {
        let (lo, hi) = if hi > lo {
            let pad = 0.06 * (hi - lo);
            (lo - pad, hi + pad)
        } else {
            let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.01 };
            (lo - d, hi + d)
        };
        Frame {
            x0: 78.0,
            x1: width - 70.0,
            y0: 10.0,
            y1: height - 24.0,
            lo,
            hi,
            n,
        }
    }

    fn x(&self, i: usize) -> f64 {
        let span = (self.n.max(2) - 1) as f64;
        self.x0 + (self.x1 - self.x0) * i as f64 / span
    }

    fn y(&self, v: f64) -> f64 {
        self.y1 - (self.y1 - self.y0) * (v - self.lo) / (self.hi - self.lo)
    }

    /// The axes, y ticks and x ticks (1-based point numbers).
    fn axes(&self, s: &mut String, xlabel: &str) {
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"#999\"/>",
            self.x0,
            self.y0,
            self.x1 - self.x0,
            self.y1 - self.y0
        );
        for k in 0..=4 {
            let v = self.lo + (self.hi - self.lo) * k as f64 / 4.0;
            let y = self.y(v);
            let _ = write!(
                s,
                "<text x=\"{:.1}\" y=\"{:.1}\" class=\"tick\" text-anchor=\"end\">{}</text>",
                self.x0 - 4.0,
                y + 4.0,
                sig(v, 3)
            );
        }
        let step = (self.n / 12).max(1);
        for i in (0..self.n).step_by(step) {
            let _ = write!(
                s,
                "<text x=\"{:.1}\" y=\"{:.1}\" class=\"tick\" text-anchor=\"middle\">{}</text>",
                self.x(i),
                self.y1 + 14.0,
                i + 1
            );
        }
        // At the top left inside the frame, clear of the ticks.
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" class=\"tick\">{}</text>",
            self.x0 + 5.0,
            self.y0 + 12.0,
            esc(xlabel)
        );
    }

    /// A horizontal line at `v`, labelled at the right.
    fn hline(&self, s: &mut String, v: f64, class: &str, label: &str) {
        let y = self.y(v);
        let _ = write!(
            s,
            "<line x1=\"{:.1}\" x2=\"{:.1}\" y1=\"{y:.1}\" y2=\"{y:.1}\" class=\"{class}\"/>",
            self.x0, self.x1
        );
        if !label.is_empty() {
            let _ = write!(
                s,
                "<text x=\"{:.1}\" y=\"{:.1}\" class=\"lbl\">{}</text>",
                self.x1 + 4.0,
                y + 4.0,
                esc(label)
            );
        }
    }
}

/// The I-MR chart of one figure: individuals above, moving range below.
fn control_svg(c: &Chart, serials: &[&str]) -> String {
    let ch = &c.chart;
    let n = ch.points.len();
    let (width, hi_h, mr_h) = (960.0, 250.0, 150.0);
    let mut lo = ch.lcl;
    let mut hi = ch.ucl;
    for (p, u) in ch.points.iter().zip(&c.uncertainty) {
        let u = u.unwrap_or(0.0);
        lo = lo.min(p.value - u);
        hi = hi.max(p.value + u);
    }
    let f = Frame::new(width, hi_h, n, lo, hi);
    let mut s = format!(
        "<svg class=\"plot\" width=\"{width}\" height=\"{}\" viewBox=\"0 0 {width} {}\" role=\"img\" \
         aria-label=\"control chart of {}\">",
        hi_h + mr_h,
        hi_h + mr_h,
        esc(&c.series.name)
    );
    f.axes(&mut s, "individuals, trial after trial in time order");
    for k in [1.0, 2.0] {
        f.hline(&mut s, ch.center + k * ch.sigma, "zone", &format!("+{k}σ"));
        f.hline(&mut s, ch.center - k * ch.sigma, "zone", &format!("−{k}σ"));
    }
    f.hline(&mut s, ch.center, "centre", &format!("x̄ {}", sig(ch.center, 4)));
    f.hline(&mut s, ch.ucl, "limit", &format!("UCL {}", sig(ch.ucl, 4)));
    f.hline(&mut s, ch.lcl, "limit", &format!("LCL {}", sig(ch.lcl, 4)));
    let line: Vec<String> = ch
        .points
        .iter()
        .map(|p| format!("{:.1},{:.1}", f.x(p.index), f.y(p.value)))
        .collect();
    let _ = write!(s, "<polyline points=\"{}\" class=\"trace\"/>", line.join(" "));
    let colour_of = |unit: Option<&str>| {
        unit.and_then(|u| serials.iter().position(|s| *s == u))
            .map_or("#777", colour)
    };
    for ((p, sp), u) in ch.points.iter().zip(&c.series.points).zip(&c.uncertainty) {
        let (x, y) = (f.x(p.index), f.y(p.value));
        if let Some(u) = u.filter(|u| *u > 0.0) {
            let _ = write!(
                s,
                "<line x1=\"{x:.1}\" x2=\"{x:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" class=\"whisker\"/>",
                f.y(p.value - u),
                f.y(p.value + u)
            );
        }
        let individual: Vec<Rule> = p
            .violations
            .iter()
            .copied()
            .filter(|r| *r != Rule::MovingRange)
            .collect();
        let _ = write!(
            s,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"3.5\" fill=\"{}\"><title>#{} {} trial {}: {}</title></circle>",
            colour_of(sp.unit.as_deref()),
            p.index + 1,
            esc(sp.unit.as_deref().unwrap_or("")),
            sp.trial,
            sig(p.value, 6)
        );
        if !individual.is_empty() {
            let _ = write!(
                s,
                "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"7\" class=\"ring\"/><text x=\"{x:.1}\" y=\"{:.1}\" \
                 class=\"rule\" text-anchor=\"middle\">{}</text>",
                y - 10.0,
                individual.iter().map(|r| rule_tag(*r)).collect::<Vec<_>>().join(",")
            );
        }
    }
    // The moving range, below.
    let mr_hi = ch
        .points
        .iter()
        .filter_map(|p| p.moving_range)
        .fold(ch.mr_ucl, f64::max);
    let g = Frame {
        y0: hi_h + 6.0,
        y1: hi_h + mr_h - 24.0,
        ..Frame::new(width, mr_h, n, 0.0, mr_hi)
    };
    let g = Frame { lo: 0.0, ..g };
    g.axes(&mut s, "moving range");
    g.hline(&mut s, ch.mr_center, "centre", &format!("MR̄ {}", sig(ch.mr_center, 3)));
    g.hline(&mut s, ch.mr_ucl, "limit", &format!("UCL {}", sig(ch.mr_ucl, 3)));
    let line: Vec<String> = ch
        .points
        .iter()
        .filter_map(|p| p.moving_range.map(|m| format!("{:.1},{:.1}", g.x(p.index), g.y(m))))
        .collect();
    let _ = write!(s, "<polyline points=\"{}\" class=\"trace\"/>", line.join(" "));
    for p in &ch.points {
        let Some(m) = p.moving_range else { continue };
        let (x, y) = (g.x(p.index), g.y(m));
        let _ = write!(s, "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"2.5\" fill=\"#444\"/>");
        if p.violations.contains(&Rule::MovingRange) {
            let _ = write!(s, "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"6\" class=\"ring\"/>");
        }
    }
    s += "</svg>\n";
    s
}

/// A quantity over a unit's life with its least-squares line (through the mean point, the
/// slope the trend test found), whiskers ± its standard uncertainty.
fn trend_svg(title: &str, unit: &str, over: &str, pts: &[(f64, Option<f64>)], d: Option<&DriftRow>) -> String {
    let (width, height) = (460.0, 190.0);
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for (v, u) in pts {
        let u = u.unwrap_or(0.0);
        lo = lo.min(v - u);
        hi = hi.max(v + u);
    }
    let f = Frame::new(width, height, pts.len(), lo, hi);
    let drifting = d.is_some_and(|d| d.trend.drifting);
    let mut s = format!(
        "<figure class=\"trend{}\"><figcaption>{}{}{}</figcaption><svg width=\"{width}\" height=\"{height}\" \
         viewBox=\"0 0 {width} {height}\" role=\"img\" aria-label=\"{}\">",
        if drifting { " drifting" } else { "" },
        esc(title),
        if unit.is_empty() {
            String::new()
        } else {
            format!(" [{}]", esc(unit))
        },
        match d {
            Some(d) if d.trend.drifting => format!(
                " — <b class=\"bad\">DRIFTING</b>, slope {:.2e} per {over}",
                d.trend.slope
            ),
            Some(d) => format!(" — no trend (slope {:.2e} per {over})", d.trend.slope),
            None => " — too few values for a trend".to_string(),
        },
        esc(title)
    );
    let f = Frame { x1: width - 12.0, ..f };
    f.axes(&mut s, &format!("{over} after {over}"));
    if let Some(d) = d {
        // The least-squares line passes through the mean point.
        let n = pts.len() as f64;
        let xm = (n - 1.0) / 2.0;
        let ym = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let at = |i: f64| ym + d.trend.slope * (i - xm);
        let _ = write!(
            s,
            "<line x1=\"{:.1}\" x2=\"{:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" class=\"{}\"/>",
            f.x(0),
            f.x(pts.len() - 1),
            f.y(at(0.0)),
            f.y(at(n - 1.0)),
            if drifting { "fit bad" } else { "fit" }
        );
    }
    for (i, (v, u)) in pts.iter().enumerate() {
        let (x, y) = (f.x(i), f.y(*v));
        if let Some(u) = u.filter(|u| *u > 0.0) {
            let _ = write!(
                s,
                "<line x1=\"{x:.1}\" x2=\"{x:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" class=\"whisker\"/>",
                f.y(v - u),
                f.y(v + u)
            );
        }
        let _ = write!(
            s,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"3\" fill=\"#0072b2\"><title>{} {}</title></circle>",
            i + 1,
            with_u(*v, *u)
        );
    }
    s += "</svg></figure>";
    s
}

const CSS: &str = "body{font-family:sans-serif;max-width:1060px;margin:1.5em auto;color:#222;padding:0 1em}\
h1{margin-bottom:.2em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:1.6em}\
.cli{font:normal .6em monospace;color:#666;background:#f3f3f3;padding:1px 5px;border-radius:3px;vertical-align:middle}\
.meta{color:#555}nav{margin:.8em 0}table{border-collapse:collapse;margin:.6em 0;font-size:.88em}\
td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}th{background:#f4f4f4}\
.good{color:#176917}.bad{color:#b00020;font-weight:bold}.warn{color:#a05a00;font-weight:bold}\
td.cpk.bad{background:#fde2e2}td.cpk.warn{background:#fff1d6}td.cpk.good{background:#e8f6e8}\
.few{font-size:.8em;color:#fff;background:#8a6d00;padding:0 4px;border-radius:3px}\
.alert{background:#fde2e2;border:2px solid #b00020;padding:.6em 1em;margin:1em 0;font-size:1.1em}\
.ok-banner{background:#e8f6e8;border:1px solid #176917;padding:.5em 1em}\
.badge{background:#b00020;color:#fff;font-weight:bold;padding:1px 6px;border-radius:3px;font-size:.85em}\
tr.drifting td{background:#fde2e2}.quiet{color:#777}\
section.unit{border-left:4px solid #ccc;padding-left:.8em;margin:1.2em 0}section.unit.drifting{border-left-color:#b00020}\
.plots{display:flex;flex-wrap:wrap;gap:8px}figure{margin:0}figcaption{font-size:.85em}\
figure.drifting svg{background:#fff5f5}.legend span{margin-right:1em;font-size:.85em}\
svg text.tick,svg text.lbl{font:11px sans-serif;fill:#444}svg text.rule{font:bold 10px sans-serif;fill:#d00}\
svg .zone{stroke:#bbb;stroke-dasharray:2 3}svg .centre{stroke:#2a7a2a}svg .limit{stroke:#d00;stroke-dasharray:6 4}\
svg .trace{fill:none;stroke:#999;stroke-width:1}svg .whisker{stroke:#555}svg .ring{fill:none;stroke:#d00;stroke-width:2}\
svg .fit{stroke:#2a7a2a;stroke-width:1.5}svg .fit.bad{stroke:#d00;stroke-width:2}details{margin:.4em 0}\
summary{cursor:pointer;color:#0b5394}";

#[cfg(test)]
mod tests {
    use super::*;

    fn session(key: &str, unit: &str, station: &str, day: i64, outcome: &str) -> SessionRow {
        SessionRow {
            key: key.into(),
            command: "accept".into(),
            campaign: Some("nominal".into()),
            plan_sha256: Some("ab".repeat(32)),
            config: "c.toml".into(),
            config_sha256: "c".into(),
            dbc_sha256: "d".into(),
            software: "test".into(),
            unit: Some(unit.into()),
            part_number: None,
            revision: None,
            station: station.into(),
            operator: None,
            started_ns: day * 86_400_000_000_000,
            outcome: outcome.into(),
            trials_planned: Some(1),
            recording: None,
            recording_sha256: None,
        }
    }

    fn contents(hostile: &str) -> LedgerContents {
        let mut c = LedgerContents::default();
        // Two units, six campaigns each of one trial; the second's twin error falls steadily.
        for (u, unit) in ["SN-1", hostile].into_iter().enumerate() {
            for k in 0..6 {
                let key = format!("{u}-{k}");
                let err = if u == 1 {
                    -0.002 * k as f64
                } else {
                    0.0005 * (k % 2) as f64
                };
                let pass = err.abs() <= 0.008;
                let s = SharedSession::new(session(
                    &key,
                    unit,
                    "<b>bench</b>",
                    20_000 + k,
                    if pass { "pass" } else { "fail" },
                ));
                c.sessions.push((*s).clone());
                let twin = 27.0;
                c.trials.push((
                    s.clone(),
                    TrialRow {
                        session: key.clone(),
                        idx: 1,
                        unit: Some(unit.into()),
                        label: "20 kg at 460 kPa".into(),
                        uav_mass_kg: 20.0,
                        inflation_pressure_pa: 460e3,
                        fired: true,
                        pass: Some(pass),
                        verdict: Some("ok".into()),
                        not_judged: None,
                        release_ns: Some(1),
                        launch_velocity_mps: Some(twin * (1.0 + err)),
                        launch_velocity_u_mps: Some(0.02),
                        twin_launch_velocity_mps: Some(twin),
                        max_overload_g: None,
                        max_overload_u_g: None,
                        launch_time_s: None,
                        launch_time_u_s: None,
                        cause: None,
                    },
                ));
                c.measurements.push((
                    s,
                    MeasurementRow {
                        session: key,
                        trial: 1,
                        name: "twin_velocity_error".into(),
                        value: err,
                        uncertainty: Some(0.02 / twin),
                        unit: String::new(),
                        low: Some(-0.008),
                        high: Some(0.008),
                        pass,
                    },
                ));
            }
        }
        c
    }

    #[test]
    fn the_page_shows_the_clis_figures_and_escapes_the_ledgers_text() {
        let hostile = "<script>alert('x')</script>";
        let c = contents(hostile);
        let d = Dashboard::of("l.sqlite", &c, 0.01, 0);
        let h = d.html();
        // Escaped everywhere: no tag of the ledger's text survives, in text or attributes.
        assert!(!h.contains("<script") && !h.contains("<b>bench"), "{h}");
        assert!(h.contains("&lt;script&gt;alert(&apos;x&apos;)&lt;/script&gt;"));
        assert!(h.contains("&lt;b&gt;bench&lt;/b&gt;"));
        // The figures are the analysis functions' own.
        let y = analysis::first_pass_yield(&c.sessions, GroupBy::Plan);
        assert_eq!(d.yields[0].1, y);
        assert!(h.contains(&format!("{:.1} %", 100.0 * y[0].rate)));
        assert_eq!(d.capability, analysis::capability(&c.measurements, &c.trials));
        assert!(d.capability[0].too_few_trials() && h.contains("class=\"few\">few</span>"));
        // The falling unit drifts and is flagged; the other is not.
        let flagged: Vec<bool> = d.units.iter().map(UnitHistory::drifting).collect();
        let hostile_first = d.units[0].summary.serial == hostile;
        assert_eq!(flagged, if hostile_first { [true, false] } else { [false, true] });
        assert!(h.contains("<b>Drifting:</b> <a href=\"#unit-3c736372"), "{h}");
        assert_eq!(d.charts.len(), 1, "the twin error, the one measured figure");
        assert_eq!(d.charts[0].chart.points.len(), 12);
        for u in &d.units {
            let row = u.drift.iter().find(|r| r.name == "twin_error_rel").unwrap();
            assert_eq!(
                row.trend.n,
                u.twin_error.len(),
                "the plotted values are the tested ones"
            );
        }
    }

    #[test]
    fn numbers_keep_their_uncertainty_s_precision() {
        assert_eq!(with_u(27.123456, Some(0.012)), "27.123 ± 0.012");
        assert_eq!(with_u(27.1, None), "27.10");
        assert_eq!(sig(0.000123456, 3), "0.000123");
        assert_eq!(anchor("<a"), "unit-3c61");
    }
}
