//! What the ledger's questions are asked of its rows: the units seen, first-pass yield by plan,
//! station or day, capability per measured figure against its limits, a figure's control
//! chart, and a unit's drift. Pure: the rows in, the answers out (`shell::ledger` reads the
//! rows, the CLI prints the answers).

use super::rows::{MeasurementRow, ParameterRow, SessionRow, SharedSession, TrialRow};
use super::stats::{self, Attempt, Capability, ControlChart, Trend, YieldRow};
use std::collections::BTreeMap;

/// The sessions that judge a unit's acceptance: campaigns fired (`accept`), not re-judged
/// replays, plain runs or fits.
pub const JUDGING_COMMAND: &str = "accept";

/// One unit as the ledger knows it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct UnitSummary {
    pub serial: String,
    pub part_number: Option<String>,
    pub revision: Option<String>,
    pub sessions: usize,
    pub trials: usize,
    pub trials_passed: usize,
    pub first_ns: i64,
    pub last_ns: i64,
    /// The outcome of its latest campaign, if it had one.
    pub last_campaign_outcome: Option<String>,
}

/// Every unit named by a session, by serial.
pub fn units(sessions: &[SessionRow], trials: &[(SharedSession, TrialRow)]) -> Vec<UnitSummary> {
    let mut by: BTreeMap<&str, UnitSummary> = BTreeMap::new();
    for s in sessions {
        let Some(serial) = s.unit.as_deref() else { continue };
        let u = by.entry(serial).or_insert_with(|| UnitSummary {
            serial: serial.to_string(),
            part_number: None,
            revision: None,
            sessions: 0,
            trials: 0,
            trials_passed: 0,
            first_ns: s.started_ns,
            last_ns: s.started_ns,
            last_campaign_outcome: None,
        });
        u.sessions += 1;
        u.part_number = s.part_number.clone().or(u.part_number.take());
        u.revision = s.revision.clone().or(u.revision.take());
        u.first_ns = u.first_ns.min(s.started_ns);
        if s.started_ns >= u.last_ns {
            u.last_ns = s.started_ns;
        }
        if s.command == JUDGING_COMMAND {
            // Sessions come oldest first: the last one seen is the latest.
            u.last_campaign_outcome = Some(s.outcome.clone());
        }
    }
    for (s, t) in trials {
        if let Some(u) = s.unit.as_deref().and_then(|k| by.get_mut(k)) {
            u.trials += 1;
            u.trials_passed += usize::from(t.pass == Some(true));
        }
    }
    by.into_values().collect()
}

/// What first-pass yield is grouped by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GroupBy {
    /// The plan (its campaign name and the first 8 hex digits of its SHA-256).
    Plan,
    Station,
    /// The UTC day the session started.
    Day,
}

/// The UTC date (YYYY-MM-DD) of a Unix time in ns.
pub fn utc_day(t_ns: i64) -> String {
    let (y, m, d) = crate::calendar::civil_from_days(t_ns.div_euclid(86_400_000_000_000));
    format!("{y:04}-{m:02}-{d:02}")
}

fn group_of(s: &SessionRow, by: GroupBy) -> String {
    match by {
        GroupBy::Plan => format!(
            "{} ({})",
            s.campaign.as_deref().unwrap_or("?"),
            s.plan_sha256.as_deref().map_or("?", |h| &h[..h.len().min(8)])
        ),
        GroupBy::Station => s.station.clone(),
        GroupBy::Day => utc_day(s.started_ns),
    }
}

/// First-pass yield of the units' campaigns (`accept` sessions with a unit, finished: a
/// campaign still running or cut short is no attempt), grouped `by`. A unit's first attempt is
/// its earliest on that plan; grouped by station or day, the station or day of that attempt.
pub fn first_pass_yield(sessions: &[SessionRow], by: GroupBy) -> Vec<YieldRow> {
    let judged: Vec<&SessionRow> = sessions
        .iter()
        .filter(|s| s.command == JUDGING_COMMAND && s.unit.is_some())
        .filter(|s| s.outcome == "pass" || s.outcome == "fail")
        .collect();
    // First attempts are per plan; grouping by station or day keeps each unit's first attempt
    // on its plan and files it under that attempt's station or day.
    let mut first: BTreeMap<(&str, &str), &SessionRow> = BTreeMap::new();
    for s in &judged {
        let k = (s.unit.as_deref().unwrap_or(""), s.plan_sha256.as_deref().unwrap_or(""));
        first.entry(k).or_insert(s);
    }
    let groups: Vec<String> = judged.iter().map(|s| group_of(s, by)).collect();
    let firsts: Vec<String> = judged
        .iter()
        .map(|s| {
            let k = (s.unit.as_deref().unwrap_or(""), s.plan_sha256.as_deref().unwrap_or(""));
            group_of(first[&k], by)
        })
        .collect();
    let keys: Vec<String> = judged
        .iter()
        .map(|s| {
            format!(
                "{}\u{0}{}",
                s.unit.as_deref().unwrap_or(""),
                s.plan_sha256.as_deref().unwrap_or("")
            )
        })
        .collect();
    let attempts: Vec<Attempt> = judged
        .iter()
        .enumerate()
        .map(|(i, s)| Attempt {
            unit: &keys[i],
            // A unit's later attempts count in the group of its first (by plan: the same).
            group: if by == GroupBy::Plan { &groups[i] } else { &firsts[i] },
            order: s.started_ns.max(0) as u64,
            pass: s.outcome == "pass",
        })
        .collect();
    stats::first_pass_yield(&attempts)
}

/// One measured figure's capability over the trials of one plan at one of its conditions.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CapabilityRow {
    pub plan: String,
    /// The planned trial's inputs (its label, e.g. `20 kg at 460 kPa`): a figure such as the
    /// launch velocity depends on them, so trials of different inputs are not one process.
    pub condition: String,
    pub name: String,
    pub unit: String,
    /// Trials that failed the figure's limits.
    pub failed: usize,
    pub capability: Capability,
}

/// Fewer trials than this and a capability index is marked as resting on too few: Bissell's
/// lower 95 % bound of a Cpk of 1.33 then lies more than 0.33 below it (0.33 at n = 25, 0.49
/// at n = 12), so the index cannot tell a capable process (1.33) from a barely capable one (1).
pub const CAPABILITY_MIN_TRIALS: usize = 25;

impl CapabilityRow {
    /// Whether its indices rest on fewer than [`CAPABILITY_MIN_TRIALS`] trials.
    pub fn too_few_trials(&self) -> bool {
        self.capability.n < CAPABILITY_MIN_TRIALS
    }
}

/// Capability of every figure with limits, per plan and planned condition (and per limits, if
/// a plan's changed), over the `accept` sessions' trials in time order; sorted by Cpk, worst
/// first (a figure whose Cpk cannot be computed last). Each measurement's condition is its
/// trial's, by (session, trial). The rows gathered by [`CapabilityGroups`], which a store can
/// also fill as it reads, keeping no row.
pub fn capability(
    measurements: &[(SharedSession, MeasurementRow)],
    trials: &[(SharedSession, TrialRow)],
) -> Vec<CapabilityRow> {
    use std::collections::HashMap;
    let mut g = CapabilityGroups::default();
    let condition: HashMap<(&str, i64), Condition> = trials
        .iter()
        .map(|(s, t)| {
            let c = g.condition(&t.label, t.uav_mass_kg, t.inflation_pressure_pa);
            ((s.key.as_str(), t.idx), c)
        })
        .collect();
    let mut sessions: HashMap<&str, Option<SessionOrder>> = HashMap::new();
    for (s, m) in measurements {
        let Some(session) = *sessions.entry(s.key.as_str()).or_insert_with(|| g.session(s)) else {
            continue;
        };
        let condition = match condition.get(&(s.key.as_str(), m.trial)) {
            Some(&c) => c,
            None => g.condition_named(""),
        };
        g.push(
            session,
            &Figure {
                trial: m.trial,
                condition,
                name: &m.name,
                unit: &m.unit,
                value: m.value,
                low: m.low,
                high: m.high,
                pass: m.pass,
            },
        );
    }
    g.finish()
}

/// [`capability`]'s groups, filled one measurement at a time: each session once
/// ([`CapabilityGroups::session`]), each trial's condition once
/// ([`CapabilityGroups::condition`]), then every measured figure ([`CapabilityGroups::push`]),
/// in any order. Texts are kept once each (interned), so a figure costs no allocation: 100 000
/// trials' measurements read straight from the ledger into their groups.
#[derive(Debug, Default)]
pub struct CapabilityGroups {
    texts: Vec<String>,
    ids: std::collections::HashMap<String, u32>,
    /// (started_ns, key's text, plan's text) of each session given.
    sessions: Vec<(i64, u32, u32)>,
    index: std::collections::HashMap<GroupKey, usize>,
    groups: Vec<Group>,
}

/// A session [`CapabilityGroups`] counts (an `accept` campaign's), as it orders its trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionOrder(u32);

/// A planned condition, as [`CapabilityGroups`] keeps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Condition(u32);

/// One measured figure of one trial, for [`CapabilityGroups::push`].
#[derive(Debug, Clone, Copy)]
pub struct Figure<'a> {
    pub trial: i64,
    pub condition: Condition,
    pub name: &'a str,
    pub unit: &'a str,
    pub value: f64,
    pub low: Option<f64>,
    pub high: Option<f64>,
    pub pass: bool,
}

/// (plan, condition, name, unit, low, high): texts by their ids, limits by their bits.
type GroupKey = (u32, u32, u32, u32, Option<u64>, Option<u64>);

#[derive(Debug)]
struct Group {
    key: GroupKey,
    low: Option<f64>,
    high: Option<f64>,
    failed: usize,
    /// (session, trial, value).
    points: Vec<(SessionOrder, i64, f64)>,
}

impl CapabilityGroups {
    fn intern(&mut self, text: &str) -> u32 {
        if let Some(&id) = self.ids.get(text) {
            return id;
        }
        let id = self.texts.len() as u32;
        self.texts.push(text.to_string());
        self.ids.insert(text.to_string(), id);
        id
    }

    /// A session whose measurements follow; None for one that judges no acceptance (not an
    /// `accept` campaign), whose figures are not counted.
    pub fn session(&mut self, s: &SessionRow) -> Option<SessionOrder> {
        if s.command != JUDGING_COMMAND {
            return None;
        }
        let key = self.intern(&s.key);
        let plan = self.intern(&group_of(s, GroupBy::Plan));
        self.sessions.push((s.started_ns, key, plan));
        Some(SessionOrder(self.sessions.len() as u32 - 1))
    }

    /// A trial's planned condition ([`condition_of`]) from its label and inputs.
    pub fn condition(&mut self, label: &str, uav_mass_kg: f64, inflation_pressure_pa: f64) -> Condition {
        if label.is_empty() {
            self.condition_named(&inputs_condition(uav_mass_kg, inflation_pressure_pa))
        } else {
            self.condition_named(label)
        }
    }

    /// A condition by its text (`""`: a measurement of no trial known).
    pub fn condition_named(&mut self, text: &str) -> Condition {
        Condition(self.intern(text))
    }

    /// One figure of a trial of `session`.
    pub fn push(&mut self, session: SessionOrder, f: &Figure) {
        let plan = self.sessions[session.0 as usize].2;
        let key = (
            plan,
            f.condition.0,
            self.intern(f.name),
            self.intern(f.unit),
            f.low.map(f64::to_bits),
            f.high.map(f64::to_bits),
        );
        let i = match self.index.get(&key) {
            Some(&i) => i,
            None => {
                self.groups.push(Group {
                    key,
                    low: f.low,
                    high: f.high,
                    failed: 0,
                    points: Vec::new(),
                });
                self.index.insert(key, self.groups.len() - 1);
                self.groups.len() - 1
            }
        };
        let g = &mut self.groups[i];
        g.failed += usize::from(!f.pass);
        g.points.push((session, f.trial, f.value));
    }

    /// The capability rows, worst Cpk first (see [`capability`]).
    pub fn finish(self) -> Vec<CapabilityRow> {
        let CapabilityGroups {
            texts,
            sessions,
            mut groups,
            ..
        } = self;
        let text = |id: u32| texts[id as usize].as_str();
        // Groups in the order of their keys' texts, so that rows of equal Cpk and name keep one
        // order whatever order the figures came in.
        groups.sort_by(|a, b| {
            let k = |g: &Group| {
                (
                    text(g.key.0),
                    text(g.key.1),
                    text(g.key.2),
                    text(g.key.3),
                    g.key.4,
                    g.key.5,
                )
            };
            k(a).cmp(&k(b))
        });
        let mut rows: Vec<CapabilityRow> = groups
            .into_iter()
            .filter_map(|mut g| {
                // Time order: the session's start, its key, the trial.
                g.points.sort_by(|a, b| {
                    let (sa, sb) = (sessions[a.0 .0 as usize], sessions[b.0 .0 as usize]);
                    sa.0.cmp(&sb.0)
                        .then_with(|| text(sa.1).cmp(text(sb.1)))
                        .then(a.1.cmp(&b.1))
                });
                let values: Vec<f64> = g.points.iter().map(|p| p.2).collect();
                let cap = stats::capability(&values, g.low, g.high)?;
                Some(CapabilityRow {
                    plan: text(g.key.0).to_string(),
                    condition: text(g.key.1).to_string(),
                    name: text(g.key.2).to_string(),
                    unit: text(g.key.3).to_string(),
                    failed: g.failed,
                    capability: cap,
                })
            })
            .collect();
        rows.sort_by(|a, b| {
            let k = |r: &CapabilityRow| r.capability.cpk.unwrap_or(f64::INFINITY);
            k(a).total_cmp(&k(b)).then_with(|| a.name.cmp(&b.name))
        });
        rows
    }
}

fn inputs_condition(uav_mass_kg: f64, inflation_pressure_pa: f64) -> String {
    format!("{} kg at {:.0} kPa", uav_mass_kg, inflation_pressure_pa * 1e-3)
}

/// A trial's planned condition: its label, or its inputs where it has none.
pub fn condition_of(t: &TrialRow) -> String {
    if t.label.is_empty() {
        inputs_condition(t.uav_mass_kg, t.inflation_pressure_pa)
    } else {
        t.label.clone()
    }
}

/// The figures a control chart can be drawn of: every measurement name, and the trials'
/// own figures ([`trial_figure`]).
pub const TRIAL_FIGURES: [&str; 4] = [
    "launch_velocity_mps",
    "twin_error_rel",
    "max_overload_g",
    "launch_time_s",
];

/// A trial's own figure by name (see [`TRIAL_FIGURES`]); None where it was not judged.
pub fn trial_figure(t: &TrialRow, name: &str) -> Option<f64> {
    match name {
        "launch_velocity_mps" => t.launch_velocity_mps,
        "twin_error_rel" => match (t.launch_velocity_mps, t.twin_launch_velocity_mps) {
            (Some(v), Some(w)) if w != 0.0 => Some((v - w) / w),
            _ => None,
        },
        "max_overload_g" => t.max_overload_g,
        "launch_time_s" => t.launch_time_s,
        _ => None,
    }
}

/// A named figure's values in time order, with the trial each is of.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Series {
    pub name: String,
    pub points: Vec<SeriesPoint>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SeriesPoint {
    pub session: String,
    pub unit: Option<String>,
    pub trial: i64,
    /// Its trial's planned condition ([`condition_of`]; empty for a measurement of no trial
    /// read).
    pub condition: String,
    pub started_ns: i64,
    pub value: f64,
}

/// `name`'s values over the given trials and measurements, in time order: a measurement's
/// name, or a trial figure of [`TRIAL_FIGURES`]. Campaigns (`accept`) only, so a re-judged
/// replay does not count a firing twice. None for a name that is neither.
pub fn series(
    name: &str,
    trials: &[(SharedSession, TrialRow)],
    measurements: &[(SharedSession, MeasurementRow)],
) -> Option<Series> {
    let points: Vec<SeriesPoint> = if TRIAL_FIGURES.contains(&name) {
        trials
            .iter()
            .filter(|(s, _)| s.command == JUDGING_COMMAND)
            .filter_map(|(s, t)| {
                Some(SeriesPoint {
                    session: s.key.clone(),
                    unit: s.unit.clone(),
                    trial: t.idx,
                    condition: condition_of(t),
                    started_ns: s.started_ns,
                    value: trial_figure(t, name)?,
                })
            })
            .collect()
    } else {
        let conditions: std::collections::HashMap<(&str, i64), &TrialRow> =
            trials.iter().map(|(s, t)| ((s.key.as_str(), t.idx), t)).collect();
        let ms: Vec<SeriesPoint> = measurements
            .iter()
            .filter(|(s, m)| s.command == JUDGING_COMMAND && m.name == name)
            .map(|(s, m)| SeriesPoint {
                session: s.key.clone(),
                unit: s.unit.clone(),
                trial: m.trial,
                condition: conditions
                    .get(&(s.key.as_str(), m.trial))
                    .map_or_else(String::new, |t| condition_of(t)),
                started_ns: s.started_ns,
                value: m.value,
            })
            .collect();
        if ms.is_empty() && !measurements.iter().any(|(_, m)| m.name == name) {
            return None;
        }
        ms
    };
    Some(Series {
        name: name.to_string(),
        points,
    })
}

impl Series {
    /// The planned conditions of its points, each once, in order.
    pub fn conditions(&self) -> Vec<&str> {
        let mut c: Vec<&str> = self.points.iter().map(|p| p.condition.as_str()).collect();
        c.sort_unstable();
        c.dedup();
        c
    }

    /// Only its points of one planned condition (a chart of one process: points of different
    /// conditions differ by design).
    pub fn at_condition(mut self, condition: &str) -> Series {
        self.points.retain(|p| p.condition == condition);
        self
    }
}

/// A control chart of a series (its limits from the series itself, phase I).
pub fn control(series: &Series) -> Option<ControlChart> {
    let v: Vec<f64> = series.points.iter().map(|p| p.value).collect();
    stats::individuals(&v)
}

/// One quantity's trend over a unit's life.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DriftRow {
    pub name: String,
    pub unit: String,
    /// Against what the trend runs: `trial` (the unit's judged trials in order) or `session`
    /// (its fits in order).
    pub over: &'static str,
    pub first: f64,
    pub last: f64,
    pub trend: Trend,
}

/// A unit's drift: its twin error (measured − twin launch velocity over the twin's, which
/// takes out the trials' different inputs) trial after trial, and each identified parameter
/// fit after fit, each with the trend test at `alpha`. A quantity with fewer than three values
/// has no row.
pub fn drift(
    serial: &str,
    trials: &[(SharedSession, TrialRow)],
    parameters: &[(SharedSession, ParameterRow)],
    alpha: f64,
) -> Vec<DriftRow> {
    let mut out = Vec::new();
    let mine: Vec<&TrialRow> = trials
        .iter()
        .filter(|(s, t)| s.command == JUDGING_COMMAND && t.unit.as_deref() == Some(serial))
        .map(|(_, t)| t)
        .collect();
    let name = "twin_error_rel";
    let y: Vec<f64> = mine.iter().filter_map(|t| trial_figure(t, name)).collect();
    let x: Vec<f64> = (0..y.len()).map(|i| i as f64).collect();
    if let Some(trend) = stats::trend(&x, &y, alpha) {
        out.push(DriftRow {
            name: name.to_string(),
            unit: String::new(),
            over: "trial",
            first: y[0],
            last: y[y.len() - 1],
            trend,
        });
    }
    let mut by_key: BTreeMap<(&str, &str), Vec<f64>> = BTreeMap::new();
    for (_, p) in parameters.iter().filter(|(_, p)| p.unit.as_deref() == Some(serial)) {
        by_key.entry((&p.key, &p.si_unit)).or_default().push(p.value);
    }
    for ((key, si), y) in by_key {
        let x: Vec<f64> = (0..y.len()).map(|i| i as f64).collect();
        if let Some(trend) = stats::trend(&x, &y, alpha) {
            out.push(DriftRow {
                name: key.to_string(),
                unit: si.to_string(),
                over: "session",
                first: y[0],
                last: y[y.len() - 1],
                trend,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_days_match_the_calendar() {
        assert_eq!(utc_day(0), "1970-01-01");
        // `date -u -d @1797417237`: Wed Dec 16 10:33:57 UTC 2026.
        assert_eq!(utc_day(1_797_417_237 * 1_000_000_000), "2026-12-16");
        assert_eq!(utc_day(951_782_400 * 1_000_000_000), "2000-02-29");
        assert_eq!(utc_day(-86_400 * 1_000_000_000), "1969-12-31");
    }
}
