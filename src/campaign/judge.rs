//! The judgement: one trial's summary and lost-frame counters against the plan's criteria, one
//! result per criterion, and the twin-vs-measured agreement over a whole campaign.

use super::plan::{Criteria, PlannedTrial};
use crate::bench::record::LauncherStall;
use crate::bench::{Flag, FlagKind, TrialSummary};

/// The bench notices a silence at its next tick and may take the launcher's resumed frames a
/// little later: a `sensor_stale` flag up to this long after a stall's end is still inside it.
pub const STALL_NOTICE_NS: u64 = 2_000_000;

/// The stall of the virtual launcher (its own report) that explains `flag`, if one does: a
/// `sensor_stale` flag raised while the launcher's loop was not running (or within
/// [`STALL_NOTICE_NS`] after). Only the virtual launcher reports stalls; real hardware never
/// gets this excuse.
pub fn stall_explaining<'a>(flag: &Flag, stalls: &'a [LauncherStall]) -> Option<&'a LauncherStall> {
    if flag.kind != FlagKind::SensorStale {
        return None;
    }
    stalls
        .iter()
        .find(|s| s.from_ns <= flag.t_ns && flag.t_ns <= s.to_ns.saturating_add(STALL_NOTICE_NS))
}

/// Of the encoder gaps `(arrival, frames lost)` after `since_ns`, the frames lost inside the
/// virtual launcher's own stalls (the frame after the gap within [`STALL_NOTICE_NS`] of a
/// stall's end): its loop did not run, so a sensor it emulates without a counter sent nothing.
pub fn lost_in_stalls(gaps: impl Iterator<Item = (u64, u64)>, since_ns: u64, stalls: &[LauncherStall]) -> u64 {
    gaps.filter(|&(t, _)| t >= since_ns)
        .filter(|&(t, _)| {
            stalls
                .iter()
                .any(|s| s.from_ns <= t && t <= s.to_ns.saturating_add(STALL_NOTICE_NS))
        })
        .map(|(_, lost)| lost)
        .sum()
}

/// A sensor fault not held against a trial: the virtual launcher itself reported that it was
/// not running then.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Excused {
    pub flag: &'static str,
    pub t_ns: u64,
    pub stall_from_ns: u64,
    pub stall_ms: f64,
    pub why: String,
}

/// Frames lost during one trial (counter deltas over it).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TrialCounters {
    pub kernel_dropped: u64,
    pub recorder_dropped: u64,
    pub encoder_frames_lost: u64,
    /// Of those, lost inside the virtual launcher's own stalls ([`lost_in_stalls`]): shown, not
    /// counted.
    #[serde(default)]
    pub encoder_frames_lost_in_stalls: u64,
}

/// One criterion of one trial.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CriterionResult {
    pub name: &'static str,
    /// What it measures: two criteria may judge one figure (`launch_velocity_min` and `_max`
    /// both `launch_velocity`), which the ledger keeps as one measurement with both limits.
    pub quantity: &'static str,
    pub measured: f64,
    /// The measured figure's standard uncertainty, where the bench states one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<f64>,
    pub limit: String,
    /// The limit as numbers: the criterion holds for `low ≤ measured ≤ high` (a bound on
    /// |measured| is both, a count's limit of zero is `high = 0`); None for `fired` and
    /// `judgeable`, which are not figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub low: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub high: Option<f64>,
    pub unit: &'static str,
    pub pass: bool,
    pub detail: String,
}

impl CriterionResult {
    fn new(name: &'static str, measured: f64, limit: String, unit: &'static str, pass: bool, detail: String) -> Self {
        CriterionResult {
            name,
            quantity: name,
            measured,
            uncertainty: None,
            limit,
            low: None,
            high: None,
            unit,
            pass,
            detail,
        }
    }

    fn bounds(mut self, low: Option<f64>, high: Option<f64>) -> Self {
        (self.low, self.high) = (low, high);
        self
    }

    fn of(mut self, quantity: &'static str, uncertainty: Option<f64>) -> Self {
        self.quantity = quantity;
        self.uncertainty = uncertainty.filter(|u| u.is_finite());
        self
    }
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
    /// Sensor faults inside the virtual launcher's own reported stalls: shown, not counted.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub excused: Vec<Excused>,
}

/// Judges one trial against the criteria. `not_fired` says why there is no summary.
pub fn judge(
    planned: &PlannedTrial,
    summary: Option<&TrialSummary>,
    counters: TrialCounters,
    criteria: &Criteria,
    not_fired: &str,
) -> TrialResult {
    judge_with_stalls(planned, summary, counters, criteria, not_fired, &[])
}

/// [`judge`], against the virtual launcher: a `sensor_stale` flag inside one of `stalls` (the
/// launcher's own report that it did not run: [`stall_explaining`]) is listed as excused and
/// does not fail `no_sensor_faults`. Frames lost (counter gaps) still count.
pub fn judge_with_stalls(
    planned: &PlannedTrial,
    summary: Option<&TrialSummary>,
    counters: TrialCounters,
    criteria: &Criteria,
    not_fired: &str,
    stalls: &[LauncherStall],
) -> TrialResult {
    let excused: Vec<Excused> = summary
        .map(|t| {
            t.flags
                .iter()
                .filter_map(|f| {
                    let s = stall_explaining(f, stalls)?;
                    let stall_ms = s.duration_ns() as f64 * 1e-6;
                    Some(Excused {
                        flag: f.kind.as_str(),
                        t_ns: f.t_ns,
                        stall_from_ns: s.from_ns,
                        stall_ms,
                        why: format!(
                            "{} {:.3} s after release, inside the virtual launcher's own stall of {stall_ms:.1} ms \
                             (this machine did not run it; its sensors were really silent): not counted",
                            f.kind, f.since_release_s
                        ),
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    let mut r = judge_excusing(planned, summary, counters, criteria, not_fired, &excused);
    r.excused = excused;
    r
}

fn judge_excusing(
    planned: &PlannedTrial,
    summary: Option<&TrialSummary>,
    counters: TrialCounters,
    criteria: &Criteria,
    not_fired: &str,
    excused: &[Excused],
) -> TrialResult {
    let mut out: Vec<CriterionResult> = Vec::new();
    let c = CriterionResult::new;
    match summary {
        None => out.push(c("fired", 0.0, "a trial".into(), "", false, not_fired.to_string())),
        Some(t) => {
            out.push(c(
                "fired",
                1.0,
                "a trial".into(),
                "",
                true,
                format!("trial {} of the bench", t.trial),
            ));
            // A trial whose measurement the sensors could not support is not judgeable: it
            // fails as such, and none of its (absent) figures is compared with a limit.
            if let Some(why) = t.not_judged() {
                out.push(c(
                    "judgeable",
                    0.0,
                    "a valid measurement".into(),
                    "",
                    false,
                    format!("not judged: {why}"),
                ));
                return finish(planned, summary, counters, criteria, out);
            }
            let v = t.launch_velocity_mps;
            let v_u = Some(t.launch_velocity_u_mps);
            if let Some(lo) = criteria.launch_velocity_min_mps {
                out.push(
                    c(
                        "launch_velocity_min",
                        v,
                        format!("≥ {lo}"),
                        "m/s",
                        v >= lo,
                        String::new(),
                    )
                    .bounds(Some(lo), None)
                    .of("launch_velocity", v_u),
                );
            }
            if let Some(hi) = criteria.launch_velocity_max_mps {
                out.push(
                    c(
                        "launch_velocity_max",
                        v,
                        format!("≤ {hi}"),
                        "m/s",
                        v <= hi,
                        String::new(),
                    )
                    .bounds(None, Some(hi))
                    .of("launch_velocity", v_u),
                );
            }
            // |value| ≤ limit: both bounds.
            let mut max = |name, value: f64, u: f64, limit: Option<f64>, unit| {
                if let Some(l) = limit {
                    out.push(
                        c(name, value, format!("≤ {l}"), unit, value.abs() <= l, String::new())
                            .bounds(Some(-l), Some(l))
                            .of(name, Some(u)),
                    );
                }
            };
            max(
                "max_overload",
                t.max_overload_g,
                t.max_overload_u_g,
                criteria.max_overload_g,
                "g",
            );
            max(
                "acceleration_fluctuation",
                t.acceleration_fluctuation_mps2,
                f64::NAN,
                criteria.max_acceleration_fluctuation_mps2,
                "m/s²",
            );
            let twin_err = (v - t.twin_launch_velocity_mps) / t.twin_launch_velocity_mps;
            max(
                "twin_velocity_error",
                twin_err,
                t.launch_velocity_u_mps / t.twin_launch_velocity_mps,
                criteria.max_twin_velocity_error_rel,
                "",
            );
            let (r, ru) = (&t.largest_residuals, &t.largest_residuals_u);
            max(
                "velocity_residual",
                r.velocity_mps,
                ru.velocity_mps,
                criteria.max_velocity_residual_mps,
                "m/s",
            );
            max(
                "acceleration_residual",
                r.acceleration_mps2,
                ru.acceleration_mps2,
                criteria.max_acceleration_residual_mps2,
                "m/s²",
            );
            max(
                "pressure_residual",
                r.pressure_pa,
                ru.pressure_pa,
                criteria.max_pressure_residual_pa,
                "Pa",
            );
            if criteria.no_deviation_flags {
                let dev: Vec<&str> = t
                    .flags
                    .iter()
                    .filter(|f| f.deviation.is_some())
                    .map(|f| f.kind.as_str())
                    .collect();
                out.push(
                    c(
                        "no_deviation_flags",
                        dev.len() as f64,
                        "0".into(),
                        "flags",
                        dev.is_empty(),
                        dev.join(", "),
                    )
                    .bounds(None, Some(0.0)),
                );
            }
            if criteria.no_sensor_faults {
                let is_excused = |f: &Flag| excused.iter().any(|e| e.t_ns == f.t_ns && e.flag == f.kind.as_str());
                let bad: Vec<&str> = t
                    .flags
                    .iter()
                    .filter(|f| f.kind.is_sensor_fault() && !is_excused(f))
                    .map(|f| f.kind.as_str())
                    .collect();
                let lost = counters
                    .encoder_frames_lost
                    .saturating_sub(counters.encoder_frames_lost_in_stalls);
                let n = bad.len() as u64 + lost;
                let mut detail = format!("flags [{}], encoder frames lost {lost}", bad.join(", "));
                if counters.encoder_frames_lost_in_stalls > 0 {
                    detail.push_str(&format!(
                        " (and {} inside the virtual launcher's own stalls, not counted)",
                        counters.encoder_frames_lost_in_stalls.min(counters.encoder_frames_lost)
                    ));
                }
                if !excused.is_empty() {
                    detail.push_str(&format!(
                        "; {} sensor_stale inside the virtual launcher's own stalls, not counted",
                        excused.len()
                    ));
                }
                out.push(c("no_sensor_faults", n as f64, "0".into(), "faults", n == 0, detail).bounds(None, Some(0.0)));
            }
        }
    }
    finish(planned, summary, counters, criteria, out)
}

/// The criteria that do not need the trial's figures, and the result.
fn finish(
    planned: &PlannedTrial,
    summary: Option<&TrialSummary>,
    counters: TrialCounters,
    criteria: &Criteria,
    mut out: Vec<CriterionResult>,
) -> TrialResult {
    if criteria.zero_dropped_frames {
        let n = counters.kernel_dropped + counters.recorder_dropped;
        out.push(
            CriterionResult::new(
                "zero_dropped_frames",
                n as f64,
                "0".into(),
                "frames",
                n == 0,
                format!(
                    "kernel {}, recorder {}",
                    counters.kernel_dropped, counters.recorder_dropped
                ),
            )
            .bounds(None, Some(0.0)),
        );
    }
    let pass = out.iter().all(|c| c.pass);
    TrialResult {
        planned: planned.clone(),
        summary: summary.cloned(),
        counters,
        criteria: out,
        pass,
        excused: Vec::new(),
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
        .filter(|t| t.not_judged().is_none())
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
    use crate::bench::{Residuals, Verdict};

    fn summary(invalid: Option<&str>) -> TrialSummary {
        let nan_if = |x: f64| if invalid.is_some() { f64::NAN } else { x };
        TrialSummary {
            trial: 1,
            release_t_ns: 0,
            verdict: if invalid.is_some() {
                Verdict::Invalid
            } else {
                Verdict::Ok
            },
            flags: Vec::new(),
            invalid: invalid.map(str::to_string),
            inflation_pressure_pa: 531_000.0,
            inflation_pressure_u_pa: 1e3,
            ambient_pressure_pa: 101_325.0,
            uav_mass_kg: 20.0,
            launch_velocity_mps: nan_if(27.0),
            launch_velocity_u_mps: 0.01,
            twin_launch_velocity_mps: 27.0,
            max_overload_g: nan_if(16.0),
            max_overload_u_g: 0.3,
            twin_max_overload_g: 16.0,
            launch_time_s: nan_if(0.22),
            launch_time_u_s: 0.0006,
            twin_launch_time_s: 0.22,
            acceleration_fluctuation_mps2: nan_if(5.0),
            largest_residuals: Residuals::default(),
            largest_residuals_u: Residuals::default(),
            detectors: Vec::new(),
            causes: Vec::new(),
        }
    }

    #[test]
    fn a_trial_not_judged_fails_as_not_judgeable_and_compares_no_absent_figure() {
        let planned = PlannedTrial {
            index: 1,
            uav_mass_kg: 20.0,
            inflation_pressure_pa: 531_000.0,
            label: "nominal".into(),
        };
        let criteria = Criteria {
            launch_velocity_min_mps: Some(26.0),
            launch_velocity_max_mps: Some(28.0),
            max_overload_g: Some(20.0),
            zero_dropped_frames: true,
            ..Default::default()
        };
        let ok = judge(&planned, Some(&summary(None)), TrialCounters::default(), &criteria, "");
        assert!(ok.pass, "{:#?}", ok.criteria);
        let r = judge(
            &planned,
            Some(&summary(Some("upper encoder: sample time not resolved"))),
            TrialCounters::default(),
            &criteria,
            "",
        );
        assert!(!r.pass);
        let names: Vec<&str> = r.criteria.iter().map(|c| c.name).collect();
        assert_eq!(names, ["fired", "judgeable", "zero_dropped_frames"]);
        assert!(r.criteria[1].detail.starts_with("not judged: upper encoder"));
        assert_eq!(twin_agreement(&[ok, r]).trials, 1, "the absent figure is left out");
    }

    #[test]
    fn a_sensor_silence_inside_the_virtual_launchers_own_stall_is_excused_and_shown() {
        let planned = PlannedTrial {
            index: 1,
            uav_mass_kg: 20.0,
            inflation_pressure_pa: 531_000.0,
            label: "nominal".into(),
        };
        let criteria = Criteria {
            no_sensor_faults: true,
            ..Default::default()
        };
        let mut t = summary(None);
        t.flags.push(Flag {
            trial: 1,
            kind: FlagKind::SensorStale,
            severity: crate::bench::monitor::Severity::Warn,
            t_ns: 1_005_000_000,
            since_release_s: 0.005,
            detail: "upper encoder silent for 3.0 ms".into(),
            cause: "upper encoder dropout".into(),
            deviation: None,
            statistic: None,
            threshold: None,
        });
        let stall = LauncherStall {
            from_ns: 1_001_000_000,
            to_ns: 1_004_000_000,
        };
        let nsf = |r: &TrialResult| {
            r.criteria
                .iter()
                .find(|c| c.name == "no_sensor_faults")
                .cloned()
                .unwrap()
        };
        // Real hardware (no stalls reported): the silence fails the trial.
        let hw = judge(&planned, Some(&t), TrialCounters::default(), &criteria, "");
        assert!(!hw.pass && hw.excused.is_empty());
        // Inside the launcher's stall (noticed 1 ms after it ended): shown, not counted.
        let v = judge_with_stalls(&planned, Some(&t), TrialCounters::default(), &criteria, "", &[stall]);
        assert!(v.pass, "{:#?}", v.criteria);
        assert_eq!(v.excused.len(), 1);
        assert!(
            v.excused[0].why.contains("virtual launcher's own stall of 3.0 ms"),
            "{:?}",
            v.excused
        );
        assert!(nsf(&v).detail.contains("not counted"), "{:?}", nsf(&v));
        // A stall that ended long before does not explain it; lost frames are never excused.
        let early = LauncherStall {
            from_ns: 900_000_000,
            to_ns: 1_000_000_000,
        };
        assert!(!judge_with_stalls(&planned, Some(&t), TrialCounters::default(), &criteria, "", &[early]).pass);
        let lost = TrialCounters {
            encoder_frames_lost: 2,
            ..Default::default()
        };
        assert!(!judge_with_stalls(&planned, Some(&t), lost, &criteria, "", &[stall]).pass);
    }

    use crate::bench::{Bench, Record};
    use crate::can::{Frame, TimedFrame};
    use crate::protocol::{ids, LauncherState};

    #[test]
    fn a_trial_the_bus_went_away_in_fails_as_not_judgeable() {
        let cfg = crate::config::reference();
        let mut b = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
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
        // Not judged, and the bus going away is on record as the trial's flag (here the twin had
        // no inflation pressure either, and the first reason is what the criterion quotes).
        assert!(!c.pass && c.detail.starts_with("not judged: "), "{c:?}");
        let flags = &b.trials()[0].flags;
        assert!(
            flags.iter().any(|f| f.kind == crate::bench::FlagKind::BusDown),
            "{flags:?}"
        );
    }
}
