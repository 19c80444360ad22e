//! What the ledger keeps, as rows: one per session (a campaign, a run, a re-judged replay, a
//! fit), one per trial, one per measured figure of a trial (name, value, uncertainty, unit,
//! limits, outcome, as OpenHTF's and TestStand's records keep them), one per flag and one per
//! fitted parameter. Built from what the bench and the campaign judged, never from text; the
//! same rows come from a live campaign and from its recording replayed (`ledger rebuild`), so a
//! row holds nothing a recording does not.

use crate::bench::TrialSummary;
use crate::campaign::{Plan, TrialResult};
use crate::config::Unit;
use std::collections::BTreeMap;

/// Who tested what, where: the unit under test, the station (a bench's name; default the host
/// name) and the operator. Recorded in every recording's metadata under [`IDENTITY_KEYS`].
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Identity {
    pub unit: Option<Unit>,
    pub station: String,
    pub operator: Option<String>,
}

/// The recording metadata keys of an identity, and of the session (command, start): declared
/// once, written by the recorder and read back by `ledger rebuild`.
pub const IDENTITY_KEYS: [&str; 8] = [
    "unit",
    "part_number",
    "revision",
    "station",
    "operator",
    "command",
    "started_ns",
    "session",
];

impl Identity {
    /// As recording metadata: (key, value) for each value present (see [`IDENTITY_KEYS`]).
    pub fn metadata(&self) -> Vec<(&'static str, String)> {
        let mut m = Vec::new();
        if let Some(u) = &self.unit {
            m.push(("unit", u.serial.clone()));
            if let Some(p) = &u.part_number {
                m.push(("part_number", p.clone()));
            }
            if let Some(r) = &u.revision {
                m.push(("revision", r.clone()));
            }
        }
        m.push(("station", self.station.clone()));
        if let Some(o) = &self.operator {
            m.push(("operator", o.clone()));
        }
        m
    }

    /// Read back from a recording's metadata (absent keys: none; a recording made before
    /// identities has no unit and an empty station).
    pub fn from_metadata(meta: &BTreeMap<String, String>) -> Identity {
        let get = |k: &str| meta.get(k).filter(|v| !v.is_empty()).cloned();
        Identity {
            unit: get("unit").map(|serial| Unit {
                serial,
                part_number: get("part_number"),
                revision: get("revision"),
            }),
            station: get("station").unwrap_or_default(),
            operator: get("operator"),
        }
    }

    /// The identity of a session: the unit from `--unit` or the config's `[unit]` (the same
    /// serial if both: a config fitted to one unit judges no other), the station from
    /// `--station` or `default_station` (the host name), the operator from `--operator`. Each
    /// text an identity (`config::unit::identity_refused`); the error names the option.
    pub fn resolve(
        config_unit: Option<&Unit>,
        unit: Option<&str>,
        station: Option<&str>,
        default_station: &str,
        operator: Option<&str>,
    ) -> Result<Identity, String> {
        let check = |what: &str, v: &str| match crate::config::unit::identity_refused(v) {
            Some(why) => Err(format!("{what}: the name {why}")),
            None => Ok(v.to_string()),
        };
        let unit = match (config_unit, unit) {
            (Some(c), Some(u)) if c.serial != u => {
                return Err(format!(
                    "--unit {}: the config is unit {}'s ([unit] serial); give that unit's config, or leave --unit out",
                    crate::excerpt::escape(u),
                    crate::excerpt::escape(&c.serial)
                ))
            }
            (Some(c), _) => Some(c.clone()),
            (None, Some(u)) => Some(Unit {
                serial: check("--unit", u)?,
                part_number: None,
                revision: None,
            }),
            (None, None) => None,
        };
        let station = match station {
            Some(s) => check("--station", s)?,
            // A host name that is no identity (empty, odd characters) is not worth an error.
            None => crate::config::unit::identity_refused(default_station)
                .map_or_else(|| default_station.to_string(), |_| "unknown".to_string()),
        };
        Ok(Identity {
            unit,
            station,
            operator: operator.map(|o| check("--operator", o)).transpose()?,
        })
    }

    pub fn serial(&self) -> Option<&str> {
        self.unit.as_ref().map(|u| u.serial.as_str())
    }
}

/// A session: one command's work on one recording (or, for `identify`, on several).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SessionRow {
    /// [`session_key`]: the same session gives the same key, live or rebuilt.
    pub key: String,
    /// `accept`, `run`, `replay` (a recording re-judged) or `identify`.
    pub command: String,
    /// The plan's campaign name, for a campaign.
    pub campaign: Option<String>,
    pub plan_sha256: Option<String>,
    pub config: String,
    pub config_sha256: String,
    pub dbc_sha256: String,
    pub software: String,
    pub unit: Option<String>,
    pub part_number: Option<String>,
    pub revision: Option<String>,
    pub station: String,
    pub operator: Option<String>,
    /// Unix time, ns, when the session started (its recording's start).
    pub started_ns: i64,
    /// `pass`, `fail`, `incomplete` (stopped or interrupted before the plan's end), or
    /// `recorded` (a run without a plan: nothing to pass).
    pub outcome: String,
    pub trials_planned: Option<i64>,
    pub recording: Option<String>,
    pub recording_sha256: Option<String>,
}

/// A session shared by the rows read with it (one per trial or measurement: not copied).
pub type SharedSession = std::sync::Arc<SessionRow>;

/// One trial (a firing, or a planned firing that did not happen).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrialRow {
    pub session: String,
    /// 1-based, the plan's trial index (a run's: the bench's trial number).
    pub idx: i64,
    pub unit: Option<String>,
    pub label: String,
    pub uav_mass_kg: f64,
    pub inflation_pressure_pa: f64,
    pub fired: bool,
    /// Against the plan's criteria; None without a plan.
    pub pass: Option<bool>,
    /// The bench's verdict (`ok`, `warn`, `abort`, `invalid`), None when not fired.
    pub verdict: Option<String>,
    pub not_judged: Option<String>,
    /// Bench clock of the release, ns.
    pub release_ns: Option<i64>,
    pub launch_velocity_mps: Option<f64>,
    pub launch_velocity_u_mps: Option<f64>,
    pub twin_launch_velocity_mps: Option<f64>,
    pub max_overload_g: Option<f64>,
    pub max_overload_u_g: Option<f64>,
    pub launch_time_s: Option<f64>,
    pub launch_time_u_s: Option<f64>,
    /// The likely cause of what was flagged (the isolation's best), if anything was.
    pub cause: Option<String>,
}

/// One measured figure of one trial against its limits.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MeasurementRow {
    pub session: String,
    pub trial: i64,
    pub name: String,
    pub value: f64,
    pub uncertainty: Option<f64>,
    pub unit: String,
    pub low: Option<f64>,
    pub high: Option<f64>,
    pub pass: bool,
}

/// One flag the bench raised in a trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FlagRow {
    pub session: String,
    pub trial: i64,
    /// Its order within the trial.
    pub seq: i64,
    pub kind: String,
    pub t_ns: i64,
    pub since_release_s: f64,
    pub cause: String,
    pub statistic: Option<f64>,
    pub threshold: Option<f64>,
    pub detail: String,
}

/// One parameter a fit identified for a unit.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ParameterRow {
    pub session: String,
    pub unit: Option<String>,
    pub key: String,
    pub value: f64,
    pub std_error: f64,
    pub si_unit: String,
}

/// A session's rows, as one writes them.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LedgerRows {
    pub trials: Vec<TrialRow>,
    pub measurements: Vec<MeasurementRow>,
    pub flags: Vec<FlagRow>,
    pub parameters: Vec<ParameterRow>,
}

/// What a session is when it starts (its outcome comes at its end).
pub struct SessionStart<'a> {
    pub key: &'a str,
    pub command: &'a str,
    pub identity: &'a Identity,
    pub plan: Option<&'a Plan>,
    pub config: &'a str,
    pub config_sha256: &'a str,
    pub dbc_sha256: &'a str,
    pub software: &'a str,
    pub started_ns: i64,
}

impl SessionStart<'_> {
    /// The session's row, outcome `running` until its end is written.
    pub fn row(&self) -> SessionRow {
        use sha2::{Digest, Sha256};
        let unit = self.identity.unit.as_ref();
        SessionRow {
            key: self.key.to_string(),
            command: self.command.to_string(),
            campaign: self.plan.map(|p| p.name.clone()),
            plan_sha256: self.plan.map(|p| format!("{:x}", Sha256::digest(p.text.as_bytes()))),
            config: self.config.to_string(),
            config_sha256: self.config_sha256.to_string(),
            dbc_sha256: self.dbc_sha256.to_string(),
            software: self.software.to_string(),
            unit: unit.map(|u| u.serial.clone()),
            part_number: unit.and_then(|u| u.part_number.clone()),
            revision: unit.and_then(|u| u.revision.clone()),
            station: self.identity.station.clone(),
            operator: self.identity.operator.clone(),
            started_ns: self.started_ns,
            outcome: "running".into(),
            trials_planned: self.plan.map(|p| p.trials.len() as i64),
            recording: None,
            recording_sha256: None,
        }
    }
}

/// The session key: SHA-256 (hex) over the command and the hashes of what the session judged
/// (recordings, config, plan), so a rebuilt session replaces itself instead of doubling.
pub fn session_key(command: &str, parts: &[&str]) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(command.as_bytes());
    for p in parts {
        h.update([0u8]);
        h.update(p.as_bytes());
    }
    format!("{:x}", h.finalize())
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The trial row and flags of a fired trial, without a judgement.
fn fired_rows(session: &str, unit: Option<&str>, idx: i64, t: &TrialSummary) -> (TrialRow, Vec<FlagRow>) {
    let not_judged = t.not_judged().map(str::to_string);
    let judged = |x: f64| if not_judged.is_some() { None } else { finite(x) };
    let trial = TrialRow {
        session: session.to_string(),
        idx,
        unit: unit.map(str::to_string),
        label: String::new(),
        uav_mass_kg: t.uav_mass_kg,
        inflation_pressure_pa: t.inflation_pressure_pa,
        fired: true,
        pass: None,
        verdict: Some(verdict_name(t.verdict).to_string()),
        not_judged: not_judged.clone(),
        release_ns: Some(t.release_t_ns as i64),
        launch_velocity_mps: judged(t.launch_velocity_mps),
        launch_velocity_u_mps: judged(t.launch_velocity_u_mps),
        twin_launch_velocity_mps: finite(t.twin_launch_velocity_mps),
        max_overload_g: judged(t.max_overload_g),
        max_overload_u_g: judged(t.max_overload_u_g),
        launch_time_s: judged(t.launch_time_s),
        launch_time_u_s: judged(t.launch_time_u_s),
        cause: t.causes.first().map(|c| c.cause.name().to_string()),
    };
    let flags = t
        .flags
        .iter()
        .enumerate()
        .map(|(i, f)| FlagRow {
            session: session.to_string(),
            trial: idx,
            seq: i as i64,
            kind: f.kind.as_str().to_string(),
            t_ns: f.t_ns as i64,
            since_release_s: f.since_release_s,
            cause: f.cause.clone(),
            statistic: f.statistic.and_then(finite),
            threshold: f.threshold.and_then(finite),
            detail: f.detail.clone(),
        })
        .collect();
    (trial, flags)
}

/// The rows of one trial of a session without a plan (`run`): figures and flags, no pass.
pub fn run_rows(session: &str, unit: Option<&str>, t: &TrialSummary) -> LedgerRows {
    let (trial, flags) = fired_rows(session, unit, i64::from(t.trial), t);
    LedgerRows {
        trials: vec![trial],
        flags,
        ..LedgerRows::default()
    }
}

/// The rows of one judged trial of session `session` (a campaign's), unit `unit`.
pub fn campaign_rows(session: &str, unit: Option<&str>, r: &TrialResult) -> LedgerRows {
    let idx = r.planned.index as i64;
    let (mut trial, flags) = match &r.summary {
        Some(t) => fired_rows(session, unit, idx, t),
        None => (
            TrialRow {
                session: session.to_string(),
                idx,
                unit: unit.map(str::to_string),
                label: String::new(),
                uav_mass_kg: r.planned.uav_mass_kg,
                inflation_pressure_pa: r.planned.inflation_pressure_pa,
                fired: false,
                pass: None,
                verdict: None,
                not_judged: None,
                release_ns: None,
                launch_velocity_mps: None,
                launch_velocity_u_mps: None,
                twin_launch_velocity_mps: None,
                max_overload_g: None,
                max_overload_u_g: None,
                launch_time_s: None,
                launch_time_u_s: None,
                cause: None,
            },
            Vec::new(),
        ),
    };
    // The plan's inputs, as planned (the summary's are as measured).
    trial.label = r.planned.label.clone();
    trial.uav_mass_kg = r.planned.uav_mass_kg;
    trial.inflation_pressure_pa = r.planned.inflation_pressure_pa;
    trial.pass = Some(r.pass);
    // A figure judged by two criteria (a minimum and a maximum) is one measurement with both
    // limits, passing when both hold; `fired` and `judgeable` are not figures.
    let mut measurements: Vec<MeasurementRow> = Vec::new();
    for c in r.criteria.iter().filter(|c| c.low.is_some() || c.high.is_some()) {
        if let Some(m) = measurements.iter_mut().find(|m| m.name == c.quantity) {
            m.low = m.low.or(c.low);
            m.high = m.high.or(c.high);
            m.pass &= c.pass;
            continue;
        }
        measurements.push(MeasurementRow {
            session: session.to_string(),
            trial: idx,
            name: c.quantity.to_string(),
            value: c.measured,
            uncertainty: c.uncertainty,
            unit: c.unit.to_string(),
            low: c.low,
            high: c.high,
            pass: c.pass,
        });
    }
    LedgerRows {
        trials: vec![trial],
        measurements,
        flags,
        parameters: Vec::new(),
    }
}

/// The rows of a fit's identified parameters (`identify`): value, standard error, SI unit.
pub fn fit_rows(session: &str, unit: Option<&str>, params: &[crate::identify::FittedParam]) -> LedgerRows {
    LedgerRows {
        parameters: params
            .iter()
            .map(|p| ParameterRow {
                session: session.to_string(),
                unit: unit.map(str::to_string),
                key: p.name.clone(),
                value: p.value,
                std_error: p.standard_error,
                si_unit: crate::config::param(&p.name).map_or("", |r| r.unit).to_string(),
            })
            .collect(),
        ..LedgerRows::default()
    }
}

/// The unit several recordings share (a fit's inputs), if they all name the same one; an
/// error names the two that differ.
pub fn shared_unit(recordings: &[Identity]) -> Result<Option<Unit>, String> {
    let mut units = recordings.iter().filter_map(|i| i.unit.as_ref());
    let Some(first) = units.next() else { return Ok(None) };
    match units.find(|u| u.serial != first.serial) {
        Some(other) => Err(format!(
            "the recordings are of two units, {} and {}: a fit is one unit's (give --unit to name it anyway)",
            crate::excerpt::escape(&first.serial),
            crate::excerpt::escape(&other.serial)
        )),
        None => Ok(Some(first.clone())),
    }
}

/// A verdict's name, as recordings and reports spell it.
pub fn verdict_name(v: crate::bench::Verdict) -> &'static str {
    use crate::bench::Verdict as V;
    match v {
        V::Idle => "idle",
        V::Ok => "ok",
        V::Warn => "warn",
        V::Abort => "abort",
        V::Invalid => "invalid",
    }
}

/// A campaign's outcome from its results: `pass` when every planned trial was judged and
/// passed and nothing stopped it, `incomplete` when it stopped early, else `fail`.
pub fn campaign_outcome(plan: &Plan, results: &[TrialResult], stopped: bool) -> &'static str {
    if stopped || results.len() < plan.trials.len() {
        "incomplete"
    } else if results.iter().all(|r| r.pass) {
        "pass"
    } else {
        "fail"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_round_trips_through_metadata() {
        let id = Identity {
            unit: Some(Unit {
                serial: "SN-0042".into(),
                part_number: Some("WL-3".into()),
                revision: None,
            }),
            station: "bench-2".into(),
            operator: Some("A. Chen".into()),
        };
        let meta: BTreeMap<String, String> = id.metadata().into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        assert!(meta.keys().all(|k| IDENTITY_KEYS.contains(&k.as_str())));
        assert_eq!(Identity::from_metadata(&meta), id);
        assert_eq!(Identity::from_metadata(&BTreeMap::new()), Identity::default());
    }

    #[test]
    fn identity_takes_the_configs_unit_and_refuses_another() {
        let sn = Unit {
            serial: "SN-1".into(),
            part_number: Some("P".into()),
            revision: None,
        };
        let id = Identity::resolve(Some(&sn), Some("SN-1"), None, "host-a", Some("op")).unwrap();
        assert_eq!((id.unit.as_ref(), id.station.as_str()), (Some(&sn), "host-a"));
        assert!(Identity::resolve(Some(&sn), Some("SN-2"), None, "h", None)
            .unwrap_err()
            .contains("unit SN-1's"));
        let id = Identity::resolve(None, Some("SN-9"), Some("bench-2"), "h", None).unwrap();
        assert_eq!((id.serial(), id.station.as_str()), (Some("SN-9"), "bench-2"));
        assert!(Identity::resolve(None, Some(""), None, "h", None)
            .unwrap_err()
            .starts_with("--unit"));
        assert!(Identity::resolve(None, None, Some("a\u{7}"), "h", None).is_err());
        assert_eq!(
            Identity::resolve(None, None, None, "", None).unwrap().station,
            "unknown"
        );
    }

    #[test]
    fn session_keys_differ_by_command_and_by_each_part() {
        let k = session_key("accept", &["a", "b"]);
        assert_eq!(k, session_key("accept", &["a", "b"]));
        assert_ne!(k, session_key("replay", &["a", "b"]));
        assert_ne!(k, session_key("accept", &["ab", ""]));
        assert_eq!(k.len(), 64);
    }
}
