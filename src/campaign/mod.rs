//! Acceptance campaigns: a plan of firings with written criteria, the controller that fires them
//! one after the other, and the judgement of each trial. Pure: the controller sees the bench
//! and a clock, and hands back FIRE_COMMAND frames; the shells (`accept`, `replay`) do the I/O.
//!
//! A plan (`bench-configs/acceptance/*.toml`) names the trials — UAV mass, inflation pressure,
//! repeats — and the criteria every trial must meet. It is validated like the bench config:
//! every error names the file, the line and the field.

use crate::bench::{Bench, Record, TrialSummary};
use crate::can::Frame;
use crate::config::{closed, field_at, open_lo, ConfigError, Ctx, Num};
use crate::protocol::{FireCommand, LauncherState};
use serde::Deserialize;
use toml::Spanned;

/// A validated campaign plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub name: String,
    /// The virtual launcher's charge time (a real launcher charges as it does).
    pub charge_time_s: f64,
    /// Pause between trials, once the launcher is idle again.
    pub pause_s: f64,
    /// Every firing, repeats expanded, in order.
    pub trials: Vec<PlannedTrial>,
    pub criteria: Criteria,
    pub text: String,
    pub origin: String,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlannedTrial {
    /// 1-based, over the whole campaign.
    pub index: usize,
    pub uav_mass_kg: f64,
    pub inflation_pressure_pa: f64,
    pub label: String,
}

/// What every trial must meet; `None` is not checked.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Criteria {
    pub launch_velocity_min_mps: Option<f64>,
    pub launch_velocity_max_mps: Option<f64>,
    pub max_overload_g: Option<f64>,
    pub max_acceleration_fluctuation_mps2: Option<f64>,
    /// |measured − twin| / twin launch velocity (the paper's Fig. 8 error).
    pub max_twin_velocity_error_rel: Option<f64>,
    pub max_velocity_residual_mps: Option<f64>,
    pub max_acceleration_residual_mps2: Option<f64>,
    pub max_pressure_residual_pa: Option<f64>,
    pub no_deviation_flags: bool,
    pub no_sensor_faults: bool,
    pub zero_dropped_frames: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlan {
    campaign: RawCampaign,
    trial: Vec<RawTrial>,
    criteria: RawCriteria,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: String,
    charge_time_s: Option<Num>,
    pause_s: Option<Num>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrial {
    uav_mass_kg: Num,
    inflation_pressure_pa: Num,
    repeats: Option<Spanned<i64>>,
    label: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCriteria {
    launch_velocity_min_mps: Option<Num>,
    launch_velocity_max_mps: Option<Num>,
    max_overload_g: Option<Num>,
    max_acceleration_fluctuation_mps2: Option<Num>,
    max_twin_velocity_error_rel: Option<Num>,
    max_velocity_residual_mps: Option<Num>,
    max_acceleration_residual_mps2: Option<Num>,
    max_pressure_residual_pa: Option<Num>,
    #[serde(default)]
    no_deviation_flags: bool,
    #[serde(default)]
    no_sensor_faults: bool,
    #[serde(default)]
    zero_dropped_frames: bool,
}

/// Most firings one plan may hold.
pub const MAX_TRIALS: usize = 10_000;

/// Validates plan text; `origin` names it in errors.
pub fn parse_plan(origin: &str, text: &str) -> Result<Plan, ConfigError> {
    let ctx = Ctx {
        origin,
        text,
        overrides: &[],
    };
    let raw: RawPlan = toml::from_str(text).map_err(|e| {
        let field = e.span().map(|s| field_at(text, &s)).unwrap_or_default();
        ctx.err(&field, e.span().as_ref(), e.message().trim().to_string())
    })?;
    let c = &raw.campaign;
    let opt = |v: &Option<Num>, field: &str, allowed, default: f64| match v {
        Some(n) => ctx.num(n, field, allowed),
        None => Ok(default),
    };
    let charge_time_s = opt(
        &c.charge_time_s,
        "campaign.charge_time_s",
        open_lo(0.0, 600.0, "s"),
        0.5,
    )?;
    let pause_s = opt(&c.pause_s, "campaign.pause_s", closed(0.0, 3600.0, "s"), 0.2)?;
    if raw.trial.is_empty() {
        return Err(ctx.err("trial", None, "the plan has no [[trial]]"));
    }
    let mut trials = Vec::new();
    for (i, t) in raw.trial.iter().enumerate() {
        let f = |k: &str| format!("trial[{i}].{k}");
        let uav_mass_kg = ctx.num(&t.uav_mass_kg, &f("uav_mass_kg"), closed(0.5, 655.0, "kg"))?;
        let inflation_pressure_pa = ctx.num(
            &t.inflation_pressure_pa,
            &f("inflation_pressure_pa"),
            open_lo(0.0, 2.0e6, "Pa (gauge)"),
        )?;
        let repeats = match &t.repeats {
            Some(r) => ctx.count(r, &f("repeats"), 1000)?,
            None => 1,
        };
        if repeats == 0 {
            let span = t.repeats.as_ref().map(|r| r.span());
            return Err(ctx.err(&f("repeats"), span.as_ref(), "0 repeats: allowed is 1..=1000"));
        }
        for _ in 0..repeats {
            trials.push(PlannedTrial {
                index: trials.len() + 1,
                uav_mass_kg,
                inflation_pressure_pa,
                label: t
                    .label
                    .clone()
                    .unwrap_or_else(|| format!("{uav_mass_kg} kg at {:.0} kPa", inflation_pressure_pa / 1000.0)),
            });
        }
        if trials.len() > MAX_TRIALS {
            return Err(ctx.err(&f("repeats"), None, format!("more than {MAX_TRIALS} firings")));
        }
    }
    let k = &raw.criteria;
    let crit = |v: &Option<Num>, name: &str, allowed| -> Result<Option<f64>, ConfigError> {
        v.as_ref()
            .map(|n| ctx.num(n, &format!("criteria.{name}"), allowed))
            .transpose()
    };
    let criteria = Criteria {
        launch_velocity_min_mps: crit(
            &k.launch_velocity_min_mps,
            "launch_velocity_min_mps",
            closed(0.0, 500.0, "m/s"),
        )?,
        launch_velocity_max_mps: crit(
            &k.launch_velocity_max_mps,
            "launch_velocity_max_mps",
            closed(0.0, 500.0, "m/s"),
        )?,
        max_overload_g: crit(&k.max_overload_g, "max_overload_g", open_lo(0.0, 1000.0, "g"))?,
        max_acceleration_fluctuation_mps2: crit(
            &k.max_acceleration_fluctuation_mps2,
            "max_acceleration_fluctuation_mps2",
            open_lo(0.0, 10_000.0, "m/s²"),
        )?,
        max_twin_velocity_error_rel: crit(
            &k.max_twin_velocity_error_rel,
            "max_twin_velocity_error_rel",
            open_lo(0.0, 1.0, ""),
        )?,
        max_velocity_residual_mps: crit(
            &k.max_velocity_residual_mps,
            "max_velocity_residual_mps",
            open_lo(0.0, 500.0, "m/s"),
        )?,
        max_acceleration_residual_mps2: crit(
            &k.max_acceleration_residual_mps2,
            "max_acceleration_residual_mps2",
            open_lo(0.0, 10_000.0, "m/s²"),
        )?,
        max_pressure_residual_pa: crit(
            &k.max_pressure_residual_pa,
            "max_pressure_residual_pa",
            open_lo(0.0, 2.0e6, "Pa"),
        )?,
        no_deviation_flags: k.no_deviation_flags,
        no_sensor_faults: k.no_sensor_faults,
        zero_dropped_frames: k.zero_dropped_frames,
    };
    if let (Some(lo), Some(hi)) = (criteria.launch_velocity_min_mps, criteria.launch_velocity_max_mps) {
        if lo > hi {
            let span = k.launch_velocity_max_mps.as_ref().map(|n| n.span());
            return Err(ctx.err(
                "criteria.launch_velocity_max_mps",
                span.as_ref(),
                format!("{hi} is below launch_velocity_min_mps {lo}"),
            ));
        }
    }
    Ok(Plan {
        name: c.name.clone(),
        charge_time_s,
        pause_s,
        trials,
        criteria,
        text: text.to_string(),
        origin: origin.to_string(),
    })
}

// ---------------------------------------------------------------------------------------------
// Judgement.

/// Frames lost during one trial (counter deltas over it).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TrialCounters {
    pub kernel_dropped: u64,
    pub recorder_dropped: u64,
    pub encoder_frames_lost: u64,
}

/// One criterion of one trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CriterionResult {
    pub name: &'static str,
    pub measured: f64,
    pub limit: String,
    pub unit: &'static str,
    pub pass: bool,
    pub detail: String,
}

/// One trial as judged.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrialResult {
    pub planned: PlannedTrial,
    /// None when the launcher did not fire (then `fired` fails).
    pub summary: Option<TrialSummary>,
    pub counters: TrialCounters,
    pub criteria: Vec<CriterionResult>,
    pub pass: bool,
}

/// Judges one trial against the criteria. `not_fired` says why there is no summary.
pub fn judge(
    planned: &PlannedTrial,
    summary: Option<&TrialSummary>,
    counters: TrialCounters,
    criteria: &Criteria,
    not_fired: &str,
) -> TrialResult {
    let mut out = Vec::new();
    let mut push = |name, measured: f64, limit: String, unit, pass: bool, detail: String| {
        out.push(CriterionResult {
            name,
            measured,
            limit,
            unit,
            pass,
            detail,
        })
    };
    match summary {
        None => push("fired", 0.0, "a trial".into(), "", false, not_fired.to_string()),
        Some(t) => {
            push(
                "fired",
                1.0,
                "a trial".into(),
                "",
                true,
                format!("trial {} of the bench", t.trial),
            );
            let v = t.launch_velocity_mps;
            if let Some(lo) = criteria.launch_velocity_min_mps {
                push(
                    "launch_velocity_min",
                    v,
                    format!("≥ {lo}"),
                    "m/s",
                    v >= lo,
                    String::new(),
                );
            }
            if let Some(hi) = criteria.launch_velocity_max_mps {
                push(
                    "launch_velocity_max",
                    v,
                    format!("≤ {hi}"),
                    "m/s",
                    v <= hi,
                    String::new(),
                );
            }
            let max =
                |name, value: f64, limit: Option<f64>, unit, push: &mut dyn FnMut(_, f64, String, _, bool, String)| {
                    if let Some(l) = limit {
                        push(name, value, format!("≤ {l}"), unit, value.abs() <= l, String::new());
                    }
                };
            max(
                "max_overload",
                t.max_overload_g,
                criteria.max_overload_g,
                "g",
                &mut push,
            );
            max(
                "acceleration_fluctuation",
                t.acceleration_fluctuation_mps2,
                criteria.max_acceleration_fluctuation_mps2,
                "m/s²",
                &mut push,
            );
            let twin_err = (v - t.twin_launch_velocity_mps) / t.twin_launch_velocity_mps;
            max(
                "twin_velocity_error",
                twin_err,
                criteria.max_twin_velocity_error_rel,
                "",
                &mut push,
            );
            let r = &t.largest_residuals;
            max(
                "velocity_residual",
                r.velocity_mps,
                criteria.max_velocity_residual_mps,
                "m/s",
                &mut push,
            );
            max(
                "acceleration_residual",
                r.acceleration_mps2,
                criteria.max_acceleration_residual_mps2,
                "m/s²",
                &mut push,
            );
            max(
                "pressure_residual",
                r.pressure_pa,
                criteria.max_pressure_residual_pa,
                "Pa",
                &mut push,
            );
            if criteria.no_deviation_flags {
                let dev: Vec<&str> = t
                    .flags
                    .iter()
                    .filter(|f| f.deviation.is_some())
                    .map(|f| f.kind.as_str())
                    .collect();
                push(
                    "no_deviation_flags",
                    dev.len() as f64,
                    "0".into(),
                    "flags",
                    dev.is_empty(),
                    dev.join(", "),
                );
            }
            if criteria.no_sensor_faults {
                let bad: Vec<&str> = t
                    .flags
                    .iter()
                    .filter(|f| f.kind.is_sensor_fault())
                    .map(|f| f.kind.as_str())
                    .collect();
                let n = bad.len() as u64 + counters.encoder_frames_lost;
                push(
                    "no_sensor_faults",
                    n as f64,
                    "0".into(),
                    "faults",
                    n == 0,
                    format!(
                        "flags [{}], encoder frames lost {}",
                        bad.join(", "),
                        counters.encoder_frames_lost
                    ),
                );
            }
        }
    }
    if criteria.zero_dropped_frames {
        let n = counters.kernel_dropped + counters.recorder_dropped;
        push(
            "zero_dropped_frames",
            n as f64,
            "0".into(),
            "frames",
            n == 0,
            format!(
                "kernel {}, recorder {}",
                counters.kernel_dropped, counters.recorder_dropped
            ),
        );
    }
    let pass = out.iter().all(|c| c.pass);
    TrialResult {
        planned: planned.clone(),
        summary: summary.cloned(),
        counters,
        criteria: out,
        pass,
    }
}

/// Twin-vs-measured launch velocity over the fired trials (the paper's Fig. 8 summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TwinAgreement {
    pub trials: usize,
    pub mean_abs_error_rel: f64,
    pub max_abs_error_rel: f64,
}

pub fn twin_agreement(results: &[TrialResult]) -> TwinAgreement {
    let errs: Vec<f64> = results
        .iter()
        .filter_map(|r| r.summary.as_ref())
        .map(|t| ((t.launch_velocity_mps - t.twin_launch_velocity_mps) / t.twin_launch_velocity_mps).abs())
        .filter(|e| e.is_finite())
        .collect();
    if errs.is_empty() {
        return TwinAgreement::default();
    }
    TwinAgreement {
        trials: errs.len(),
        mean_abs_error_rel: errs.iter().sum::<f64>() / errs.len() as f64,
        max_abs_error_rel: errs.iter().copied().fold(0.0, f64::max),
    }
}

// ---------------------------------------------------------------------------------------------
// The campaign controller.

/// Session counters the shell sees (kernel drops, recorder drops), sampled at each tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SessionCounters {
    pub kernel_dropped: u64,
    pub recorder_dropped: u64,
}

/// Drives a session beside the bus (a campaign), live or in lock step: called after every
/// bench tick.
pub trait Controller {
    /// Frames pushed to `send` go on the bus (and into the recording); false stops the loop.
    fn on_tick(
        &mut self,
        now_ns: u64,
        bench: &mut Bench,
        session: SessionCounters,
        records: &mut Vec<Record>,
        send: &mut Vec<Frame>,
    ) -> bool;
}

/// The operator's say before each firing (real hardware); the virtual launcher needs none.
pub trait Operator {
    /// Asks once for `trial`; `poll` is then called until it answers.
    fn ask(&mut self, trial: &PlannedTrial);
    /// Some(true) to fire, Some(false) to stop the campaign, None while waiting.
    fn poll(&mut self) -> Option<bool>;
}

/// Fires at once (virtual launcher, or `--yes`).
pub struct Unattended;

impl Operator for Unattended {
    fn ask(&mut self, _: &PlannedTrial) {}
    fn poll(&mut self) -> Option<bool> {
        Some(true)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Confirm { asked: bool },
    Charging,
    Armed,
    Firing { trials_before: usize },
    Settling,
    Pause { until_ns: u64 },
    Done,
}

/// How long a step may take before the trial is given up.
const ARM_TIMEOUT_S: f64 = 10.0;
const FIRE_TIMEOUT_S: f64 = 6.0;
const IDLE_TIMEOUT_S: f64 = 10.0;
/// The bench listens this long before the first charge.
const SETTLE_BEFORE_FIRST_S: f64 = 1.0;

/// Runs a plan: for each trial, set the UAV mass, charge (FIRE_COMMAND with the pressure and
/// payload), fire when armed, wait for the bench's trial summary, judge it, wait for idle.
pub struct Campaign {
    pub plan: Plan,
    operator: Box<dyn Operator>,
    pub results: Vec<TrialResult>,
    next: usize,
    phase: Phase,
    phase_since_ns: u64,
    at_start: (SessionCounters, u64),
    stopped: Option<String>,
}

impl Campaign {
    /// A campaign of `plan`, each firing confirmed by `operator`.
    pub fn new(plan: Plan, operator: Box<dyn Operator>) -> Self {
        Campaign {
            plan,
            operator,
            results: Vec::new(),
            next: 0,
            phase: Phase::Confirm { asked: false },
            phase_since_ns: 0,
            at_start: (SessionCounters::default(), 0),
            stopped: None,
        }
    }

    pub fn done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// Why the campaign stopped early (the operator declined), if it did.
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    fn enter(&mut self, phase: Phase, now_ns: u64) {
        self.phase = phase;
        self.phase_since_ns = now_ns;
    }

    fn waited(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.phase_since_ns) as f64 * 1e-9
    }

    fn finish_trial(&mut self, bench: &Bench, session: SessionCounters, summary: Option<&TrialSummary>, why: &str) {
        let planned = &self.plan.trials[self.next];
        let (s0, lost0) = self.at_start;
        let counters = TrialCounters {
            kernel_dropped: session.kernel_dropped - s0.kernel_dropped,
            recorder_dropped: session.recorder_dropped - s0.recorder_dropped,
            encoder_frames_lost: bench.counts().lost_frames - lost0,
        };
        let r = judge(planned, summary, counters, &self.plan.criteria, why);
        self.results.push(r);
    }
}

/// FIRE_COMMAND frames go into `send`, the UAV mass change into `records` (through the bench);
/// false when the campaign is over.
impl Controller for Campaign {
    fn on_tick(
        &mut self,
        now_ns: u64,
        bench: &mut Bench,
        session: SessionCounters,
        records: &mut Vec<Record>,
        send: &mut Vec<Frame>,
    ) -> bool {
        if self.phase_since_ns == 0 {
            self.phase_since_ns = now_ns;
        }
        let state = bench.live().launcher_state;
        match self.phase {
            Phase::Done => return false,
            Phase::Confirm { asked } => {
                if self.next >= self.plan.trials.len() {
                    self.enter(Phase::Done, now_ns);
                    return false;
                }
                if self.next == 0 && self.waited(now_ns) < SETTLE_BEFORE_FIRST_S {
                    // Let the bench see the sensors for a while first (sample clocks, ambient).
                    return true;
                }
                let t = self.plan.trials[self.next].clone();
                if !asked {
                    self.operator.ask(&t);
                    self.phase = Phase::Confirm { asked: true };
                }
                match self.operator.poll() {
                    None => {}
                    Some(false) => {
                        self.stopped = Some(format!("the operator stopped the campaign before trial {}", t.index));
                        self.enter(Phase::Done, now_ns);
                        return false;
                    }
                    Some(true) => {
                        self.at_start = (session, bench.counts().lost_frames);
                        bench.set_uav_mass(now_ns, t.uav_mass_kg, records);
                        send.push(FireCommand::charge(t.inflation_pressure_pa, t.uav_mass_kg).to_frame());
                        self.enter(Phase::Charging, now_ns);
                    }
                }
            }
            Phase::Charging => {
                if state == Some(LauncherState::Armed) {
                    self.enter(Phase::Armed, now_ns);
                } else if self.waited(now_ns) > ARM_TIMEOUT_S + self.plan.charge_time_s {
                    send.push(FireCommand::vent_abort().to_frame());
                    self.finish_trial(bench, session, None, "the launcher did not arm (charge timed out)");
                    self.enter(Phase::Settling, now_ns);
                }
            }
            Phase::Armed => {
                // A few permit periods of margin after arming.
                if self.waited(now_ns) >= 0.04 {
                    let trials_before = bench.trials().len();
                    send.push(FireCommand::fire().to_frame());
                    self.enter(Phase::Firing { trials_before }, now_ns);
                }
            }
            Phase::Firing { trials_before } => {
                if bench.trials().len() > trials_before && !bench.in_trial() {
                    let summary = bench.trials().last().cloned();
                    self.finish_trial(bench, session, summary.as_ref(), "");
                    self.enter(Phase::Settling, now_ns);
                } else if self.waited(now_ns) > FIRE_TIMEOUT_S {
                    send.push(FireCommand::vent_abort().to_frame());
                    let why = if state == Some(LauncherState::Armed) {
                        "the launcher did not fire (no permit?)"
                    } else {
                        "the bench saw no trial"
                    };
                    self.finish_trial(bench, session, None, why);
                    self.enter(Phase::Settling, now_ns);
                }
            }
            Phase::Settling => {
                if state == Some(LauncherState::Idle) || self.waited(now_ns) > IDLE_TIMEOUT_S {
                    let until_ns = now_ns + (self.plan.pause_s * 1e9) as u64;
                    self.enter(Phase::Pause { until_ns }, now_ns);
                }
            }
            Phase::Pause { until_ns } => {
                if now_ns >= until_ns {
                    self.next += 1;
                    self.enter(Phase::Confirm { asked: false }, now_ns);
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"
[campaign]
name = "test"
charge_time_s = 0.2

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 531000.0
repeats = 2

[[trial]]
uav_mass_kg = 18.0
inflation_pressure_pa = 450000.0

[criteria]
launch_velocity_min_mps = 26.0
launch_velocity_max_mps = 28.0
no_sensor_faults = true
"#;

    #[test]
    fn plan_expands_repeats_in_order() {
        let p = parse_plan("plan.toml", PLAN).unwrap();
        assert_eq!(p.trials.len(), 3);
        assert_eq!(p.trials[2].index, 3);
        assert_eq!(p.trials[2].uav_mass_kg, 18.0);
        assert_eq!(p.charge_time_s, 0.2);
        assert_eq!(p.criteria.launch_velocity_max_mps, Some(28.0));
        assert!(p.criteria.no_sensor_faults && !p.criteria.zero_dropped_frames);
    }

    #[test]
    fn plan_errors_name_file_line_and_field() {
        let bad = PLAN.replace("uav_mass_kg = 18.0", "uav_mass_kg = -1.0");
        let e = parse_plan("plan.toml", &bad).unwrap_err().to_string();
        assert!(
            e.starts_with("plan.toml:12: trial[1].uav_mass_kg: -1 is out of range"),
            "{e}"
        );
        let bad = PLAN.replace("no_sensor_faults", "no_sensor_fault");
        let e = parse_plan("plan.toml", &bad).unwrap_err().to_string();
        assert!(
            e.starts_with("plan.toml:18: criteria.no_sensor_fault") && e.contains("unknown field"),
            "{e}"
        );
        let bad = PLAN.replace("launch_velocity_max_mps = 28.0", "launch_velocity_max_mps = 25.0");
        let e = parse_plan("plan.toml", &bad).unwrap_err().to_string();
        assert!(
            e.contains("criteria.launch_velocity_max_mps") && e.contains("below"),
            "{e}"
        );
        let bad = PLAN.replace("repeats = 2", "repeats = 0");
        assert!(parse_plan("plan.toml", &bad)
            .unwrap_err()
            .to_string()
            .contains("trial[0].repeats"));
    }
}
