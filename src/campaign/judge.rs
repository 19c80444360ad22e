//! The judgement: one trial's summary and lost-frame counters against the plan's criteria, one
//! result per criterion, and the twin-vs-measured agreement over a whole campaign.

use super::plan::{Criteria, PlannedTrial};
use crate::bench::TrialSummary;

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
            // The bus went away during the trial: its figures are not measurements, so the
            // trial fails as not judgeable, whatever the other criteria say.
            if let Some(f) = t.flags.iter().find(|f| f.kind.makes_trial_unjudgeable()) {
                push(
                    "judgeable",
                    0.0,
                    "the bus up throughout".into(),
                    "",
                    false,
                    f.detail.clone(),
                );
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{Bench, Record};
    use crate::can::{Frame, TimedFrame};
    use crate::protocol::{ids, LauncherState};

    #[test]
    fn a_trial_the_bus_went_away_in_fails_as_not_judgeable() {
        let cfg = crate::config::reference();
        let mut b = Bench::new(
            &cfg.launcher,
            &cfg.solver,
            &cfg.bench,
            crate::protocol::codec().clone(),
            None,
        );
        let mut r: Vec<Record> = Vec::new();
        let m = crate::protocol::codec().message(ids::LAUNCHER_STATE).unwrap();
        let data = m.encode(&[LauncherState::Firing as u8 as f64, 0.0, 0.0, 0.0]);
        let f = TimedFrame {
            t_ns: 1_000_000,
            frame: Frame::data(ids::LAUNCHER_STATE, &data).unwrap(),
        };
        b.on_frame(&f, &mut r, &mut Vec::new());
        b.bus_down(20_000_000, "recvmsg: Network is down", &mut r);
        b.tick(3_100_000_000, &mut r, &mut Vec::new());
        let planned = PlannedTrial {
            index: 1,
            uav_mass_kg: 10.0,
            inflation_pressure_pa: 5e5,
            label: "t".into(),
        };
        let res = judge(
            &planned,
            b.trials().first(),
            TrialCounters::default(),
            &Criteria::default(),
            "",
        );
        assert!(!res.pass);
        let c = res
            .criteria
            .iter()
            .find(|c| c.name == "judgeable")
            .expect("judgeable criterion");
        assert!(!c.pass && c.detail.contains("not judgeable"), "{c:?}");
    }
}
