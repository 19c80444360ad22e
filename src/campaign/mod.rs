//! Acceptance campaigns: a plan of firings with written criteria, the controller that fires them
//! one after the other, and the judgement of each trial. Pure: the controller sees the bench
//! and a clock, and hands back FIRE_COMMAND frames; the shells (`accept`, `replay`) do the I/O.
//!
//! A plan (`bench-configs/acceptance/*.toml`) names the trials — UAV mass, inflation pressure,
//! repeats — and the criteria every trial must meet. It is validated like the bench config:
//! every error names the file, the line and the field.
//!
//! `plan` holds the plan and its parsing, `judge` the judgement, `controller` the state machine
//! that runs a plan; their items are re-exported here.

mod controller;
mod judge;
mod plan;

pub use controller::{Campaign, Controller, Operator, SessionCounters, Unattended};
pub use judge::{
    judge, judge_with_stalls, lost_in_stalls, stall_explaining, twin_agreement, CriterionResult, Excused,
    TrialCounters, TrialResult, TwinAgreement, STALL_NOTICE_NS,
};
pub use plan::{parse_plan, Criteria, Plan, PlannedTrial, MAX_TRIALS};
