//! A recording replayed, as `replay` reports it: the run summary its outcome amounts to, the
//! bus outages as recorded, whether it must come out byte for byte, and its trials judged
//! against a campaign plan.

use crate::campaign::{self, Plan, TrialResult};
use crate::config::{BenchConfig, Override};
use crate::replay::{Input, Outcome, Session};
use crate::shell::live::RunSummary;
use crate::shell::sim::Stall;
use crate::shell::transport::Outage;

/// Whether a replay must reproduce the recording byte for byte: with the recording's own
/// config (not re-judged), from an MCAP recording with its clock, whole, and with nothing
/// dropped by its recorder. Otherwise a difference is expected and only shown.
pub fn exact_expected(session: &Session, rejudged: bool) -> bool {
    !rejudged
        && session.format == "mcap"
        && !session.synthetic_clock
        && session.truncated.is_none()
        && session.recorder_dropped == 0
}

/// The recorded UAV mass inputs (a campaign sets one per trial) replaced by `cfg`'s where
/// `overrides` set `uav.mass_kg` explicitly; how many were replaced.
pub fn replace_uav_mass(session: &mut Session, overrides: &[Override], cfg: &BenchConfig) -> usize {
    if overrides.iter().any(|o| o.key == "uav.mass_kg") {
        crate::replay::set_uav_mass(session, cfg.launcher.uav_mass_kg)
    } else {
        0
    }
}

/// What a replay amounts to as a run: its trials and counters, the recorder's drops and the
/// outages as recorded. The bench's latency is the live loop's, not the core's: a replay has none.
pub fn summary(session: &Session, outcome: &Outcome) -> RunSummary {
    RunSummary {
        trials: outcome.trials.clone(),
        frames_received: outcome.frames,
        frames_dropped: 0,
        recorder_dropped: session.recorder_dropped,
        interface_dropped: 0,
        counts: outcome.counts,
        outages: recorded_outages(&session.inputs),
        frames_not_sent: 0,
        recording_incomplete: None,
        latency: None,
    }
}

/// The bus outages the live shell told the core of, as recorded (`/bench/bus`): each from a
/// `down` to the next `up` (None: still away at the end). The reopen attempts are not recorded.
pub fn recorded_outages(inputs: &[Input]) -> Vec<Outage> {
    let mut out: Vec<Outage> = Vec::new();
    for i in inputs {
        if let Input::Bus { t_ns, up, detail } = i {
            match (up, out.last_mut()) {
                (true, Some(o)) if o.to_ns.is_none() => o.to_ns = Some(*t_ns),
                (false, _) => out.push(Outage {
                    from_ns: *t_ns,
                    to_ns: None,
                    why: detail.clone(),
                    failed_reopens: 0,
                    last_reopen_error: None,
                }),
                _ => {}
            }
        }
    }
    out
}

/// The replayed trials judged against `plan`'s criteria, matched to its trials in order, a
/// sensor silence inside the virtual launcher's recorded `stalls` excused as it was live; and,
/// where the recording holds fewer trials than the plan, that it stopped short.
pub fn judge(plan: &Plan, outcome: &Outcome, stalls: &[Stall]) -> (Vec<TrialResult>, Option<String>) {
    let results: Vec<TrialResult> = plan
        .trials
        .iter()
        .enumerate()
        .filter_map(|(i, planned)| {
            let t = outcome.trials.get(i)?;
            let counters = campaign::TrialCounters {
                kernel_dropped: 0,
                recorder_dropped: 0,
                encoder_frames_lost: outcome.lost_frames_per_trial.get(i).copied().unwrap_or(0),
                encoder_frames_lost_in_stalls: outcome
                    .encoder_gaps_per_trial
                    .get(i)
                    .map_or(0, |g| campaign::lost_in_stalls(g.iter().copied(), 0, stalls)),
            };
            Some(campaign::judge_with_stalls(
                planned,
                Some(t),
                counters,
                &plan.criteria,
                "",
                stalls,
            ))
        })
        .collect();
    let stopped = (results.len() < plan.trials.len()).then(|| {
        format!(
            "the recording holds {} of the plan's {} trials",
            results.len(),
            plan.trials.len()
        )
    });
    (results, stopped)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{Residuals, TrialSummary, Verdict};

    fn bus(t_ns: u64, up: bool, detail: &str) -> Input {
        Input::Bus {
            t_ns,
            up,
            detail: detail.into(),
        }
    }

    #[test]
    fn recorded_outages_run_from_each_down_to_the_next_up() {
        let inputs = [
            Input::Tick(5),
            bus(10, false, "vcan0: Network is down"),
            Input::Tick(15),
            bus(20, true, "reopened after 3 attempt(s)"),
            // An up without a down before it is not an outage.
            bus(25, true, "again"),
            bus(30, false, "bus-off (error frame)"),
        ];
        let o = recorded_outages(&inputs);
        assert_eq!(o.len(), 2, "{o:?}");
        assert_eq!(
            (o[0].from_ns, o[0].to_ns, o[0].why.as_str()),
            (10, Some(20), "vcan0: Network is down")
        );
        assert_eq!((o[1].from_ns, o[1].to_ns), (30, None), "still away at the end");
        assert!(recorded_outages(&[Input::Tick(1)]).is_empty());
    }

    fn trial(n: u32, v: f64) -> TrialSummary {
        TrialSummary {
            trial: n,
            release_t_ns: u64::from(n) * 1_000_000_000,
            verdict: Verdict::Ok,
            flags: Vec::new(),
            invalid: None,
            inflation_pressure_pa: 531e3,
            inflation_pressure_u_pa: 1e3,
            ambient_pressure_pa: 101_325.0,
            uav_mass_kg: 20.0,
            launch_velocity_mps: v,
            launch_velocity_u_mps: 0.01,
            twin_launch_velocity_mps: 27.0,
            max_overload_g: 18.5,
            max_overload_u_g: 0.3,
            twin_max_overload_g: 18.2,
            launch_time_s: 0.217,
            launch_time_u_s: 0.0006,
            twin_launch_time_s: 0.217,
            acceleration_fluctuation_mps2: 0.0,
            largest_residuals: Residuals::default(),
            largest_residuals_u: Residuals::default(),
            detectors: Vec::new(),
            causes: Vec::new(),
        }
    }

    #[test]
    fn replayed_trials_are_judged_in_the_plans_order_and_a_short_recording_says_so() {
        let plan = campaign::parse_plan(
            "nominal.toml",
            include_str!("../../bench-configs/acceptance/nominal.toml"),
        )
        .unwrap();
        assert_eq!(plan.trials.len(), 3);
        let outcome = Outcome {
            trials: vec![trial(1, 27.05), trial(2, 20.0)],
            lost_frames_per_trial: vec![0, 4],
            ..Default::default()
        };
        let (results, stopped) = judge(&plan, &outcome, &[]);
        assert_eq!(results.len(), 2);
        assert_eq!(results[0].planned.index, 1);
        assert!(results[0].pass, "{:?}", results[0].criteria);
        assert!(!results[1].pass, "7 m/s slower than the twin, frames lost");
        assert_eq!(results[1].counters.encoder_frames_lost, 4);
        assert_eq!(stopped.as_deref(), Some("the recording holds 2 of the plan's 3 trials"));
        let whole = Outcome {
            trials: vec![trial(1, 27.05), trial(2, 27.0), trial(3, 27.1), trial(4, 27.0)],
            ..Default::default()
        };
        let (results, stopped) = judge(&plan, &whole, &[]);
        assert_eq!(
            (results.len(), stopped),
            (3, None),
            "trials beyond the plan are not judged"
        );
    }
}
