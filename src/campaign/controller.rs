//! The campaign controller: a state machine called after every bench tick that asks the
//! operator, charges, fires when armed, waits for the bench's trial summary, judges it and waits
//! for idle. It hands back FIRE_COMMAND frames; the shells put them on the bus.

use super::judge::{judge_with_stalls, lost_in_stalls, TrialCounters, TrialResult};
use super::plan::{Plan, PlannedTrial};
use crate::bench::record::LauncherStall;
use crate::bench::{Bench, Record, TrialSummary};
use crate::can::Frame;
use crate::protocol::{FireCommand, LauncherState};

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

    /// The virtual launcher reported a stall of its own loop (bench clock). Only the shell that
    /// runs the virtual launcher calls this; real hardware never does.
    fn launcher_stall(&mut self, _stall: LauncherStall) {}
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
    /// When the trial under way was started (its charge commanded).
    at_start_ns: u64,
    /// When the charge command was last sent (resent while the launcher still says idle).
    charge_sent_ns: u64,
    /// The virtual launcher's reported stalls (the latest [`MAX_STALLS`]).
    stalls: Vec<LauncherStall>,
}

/// A charge not taken (the launcher still idle) is sent again after this long.
const RECHARGE_NS: u64 = 500_000_000;

/// Stalls kept for judging (a trial looks only at its own stretch; older ones are let go).
const MAX_STALLS: usize = 10_000;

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
            charge_sent_ns: 0,
            at_start_ns: 0,
            stalls: Vec::new(),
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
            encoder_frames_lost_in_stalls: lost_in_stalls(bench.encoder_gaps(), self.at_start_ns, &self.stalls),
        };
        let r = judge_with_stalls(planned, summary, counters, &self.plan.criteria, why, &self.stalls);
        self.results.push(r);
    }
}

/// FIRE_COMMAND frames go into `send`, the UAV mass change into `records` (through the bench);
/// false when the campaign is over.
impl Controller for Campaign {
    fn launcher_stall(&mut self, stall: LauncherStall) {
        if self.stalls.len() >= MAX_STALLS {
            self.stalls.drain(..MAX_STALLS / 2);
        }
        self.stalls.push(stall);
    }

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
                        self.at_start_ns = now_ns;
                        bench.set_uav_mass(now_ns, t.uav_mass_kg, records);
                        send.push(FireCommand::charge(t.inflation_pressure_pa, t.uav_mass_kg).to_frame());
                        self.charge_sent_ns = now_ns;
                        self.enter(Phase::Charging, now_ns);
                    }
                }
            }
            Phase::Charging => {
                if state == Some(LauncherState::Armed) {
                    self.enter(Phase::Armed, now_ns);
                } else if state == Some(LauncherState::Idle) && now_ns.saturating_sub(self.charge_sent_ns) > RECHARGE_NS
                {
                    // Not taken: a launcher whose map says idle for the state after a firing
                    // (no `stopped` value) may still be finishing it; a command may be lost.
                    let t = &self.plan.trials[self.next];
                    send.push(FireCommand::charge(t.inflation_pressure_pa, t.uav_mass_kg).to_frame());
                    self.charge_sent_ns = now_ns;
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
