//! A power run's outcomes gathered into its report: per fault and magnitude the probability of
//! detection with its 95 % interval, when it was detected, how often the cause was named
//! right; the minimum detectable magnitudes; the nominal firings' false flags with their upper
//! bound; an ROC per detector. Everything twice where it matters: with whatever detectors the
//! config has, and with today's hand-set tubes alone, from the same firings.

use super::firing::Outcome;
use super::scenario::{Timeline, Variation};
use super::stats::{self, Detectable, RocPoint};
use super::{FaultFamily, Point, PowerPlan};
use crate::bench::detect::{Cause, Phase};

/// The P_D a magnitude must reach to count as detectable.
pub const DETECTABLE_P_D: f64 = 0.95;

/// Points an ROC keeps (spread evenly over the recorded values).
const ROC_POINTS: usize = 60;

/// A count of firings, as a rate per 1 000 with its one-sided 95 % Clopper–Pearson upper bound.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Rate {
    pub count: u64,
    pub firings: u64,
    pub per_1000: f64,
    pub upper95_per_1000: f64,
}

impl Rate {
    pub fn new(count: u64, firings: u64) -> Self {
        Rate {
            count,
            firings,
            per_1000: if firings == 0 {
                f64::NAN
            } else {
                1000.0 * count as f64 / firings as f64
            },
            upper95_per_1000: 1000.0 * stats::clopper_pearson_upper(count, firings, 0.05),
        }
    }
}

/// The nominal firings.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NominalReport {
    pub firings: u64,
    pub fired: u64,
    /// Trials whose figures were judged.
    pub judged: u64,
    /// Firings with any deviation flag (the false flags of the config as it judges).
    pub false_flags: Rate,
    /// Firings with a tube flag (today's hand-set tubes alone).
    pub tube_false_flags: Rate,
    pub aborts: u64,
    /// Firings with a flag about the sensors' stream (stale, stuck, not judged), reported apart:
    /// they say the measurement could not be had, not that the launcher deviated.
    pub sensor_flags: Rate,
    /// Firings whose only stream flags lie in the virtual launcher's own stalls (excused, as a
    /// live campaign excuses them), counted apart from `sensor_flags`.
    pub excused_sensor_flags: Rate,
    /// The nominal firings flagged (the first [`MAX_LISTED`]), each with its first deviation
    /// flag: the firing's index reproduces it (`--seed` and the index seed the scenario).
    pub flagged: Vec<FlaggedFiring>,
    /// The measured launch velocity against the twin's (measured/twin − 1), over judged trials.
    pub launch_velocity_error_mean: f64,
    pub launch_velocity_error_sd: f64,
}

/// How many flagged nominal firings the report lists.
pub const MAX_LISTED: usize = 20;

/// A nominal firing that raised a deviation flag.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FlaggedFiring {
    pub index: u64,
    pub flag: String,
}

/// One magnitude of one fault.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PointReport {
    pub magnitude: f64,
    /// The launch velocity it costs the config's own plant, as a fraction (0.005: 0.5 %).
    pub velocity_deficit: f64,
    pub firings: u64,
    pub fired: u64,
    /// Trials whose figures the bench did not judge (the sensors could not support them): no
    /// deviation flag is raised on them, so a fault there goes undetected by the deviations.
    pub not_judged: u64,
    /// Firings with a flag about the sensors' stream.
    pub sensor_flags: u64,
    pub detected: u64,
    pub p_d: f64,
    pub p_d_low95: f64,
    pub p_d_high95: f64,
    pub detected_tubes: u64,
    pub p_d_tubes: f64,
    pub p_d_tubes_low95: f64,
    pub p_d_tubes_high95: f64,
    /// Of the detected: when the first flag came.
    pub before_release: u64,
    pub during_launch: u64,
    pub at_end: u64,
    /// Of the detected: the cause named was this fault's.
    pub correct_cause: u64,
    pub correct_cause_rate: f64,
}

/// One detector's ROC for one fault at its reference magnitude.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RocCurve {
    pub detector: String,
    pub magnitude: f64,
    pub auc: f64,
    /// At the threshold as configured (ratio 1).
    pub at_threshold: RocPoint,
    pub points: Vec<RocPoint>,
}

/// A minimum detectable magnitude and the launch-velocity deficit it amounts to.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Minimum {
    #[serde(flatten)]
    pub at: Detectable,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity_deficit: Option<f64>,
}

/// One fault family over its grid.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FamilyReport {
    pub fault: FaultFamily,
    pub unit: &'static str,
    pub cause: Cause,
    pub points: Vec<PointReport>,
    /// At P_D ≥ 0.95, with the config's detectors and with the tubes alone.
    pub minimum_detectable: Minimum,
    pub minimum_detectable_tubes: Minimum,
    pub roc: Vec<RocCurve>,
}

/// The run's timing (filled in by the shell that ran it).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Timing {
    pub firings: u64,
    pub threads: usize,
    pub elapsed_s: f64,
    pub firings_per_minute: f64,
}

/// A power run's report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PowerReport {
    pub config: String,
    /// SHA-256 of the config's text: `accept --power` refuses a report of another config.
    pub config_sha256: String,
    /// What judges: the tubes only, or detectors derived for a false-alarm rate.
    pub detectors: String,
    pub seed: u64,
    pub nominal_firings: u32,
    pub firings_per_point: u32,
    pub variation: Variation,
    pub timeline: Timeline,
    pub nominal: NominalReport,
    pub faults: Vec<FamilyReport>,
    pub timing: Timing,
}

/// What a firing of `family` counts as detected: a deviation flag; for an encoder's fault, a
/// flag about its stream too (that is how it shows).
fn detected(family: Option<FaultFamily>, o: &Outcome, tubes: bool) -> bool {
    let encoder = matches!(family, Some(FaultFamily::EncoderStuck | FaultFamily::EncoderDropout));
    (if tubes { o.detected_tubes } else { o.detected }) || (encoder && o.sensor_flag)
}

fn reading(o: &Outcome, name: &str) -> f64 {
    o.readings.iter().find(|(n, _)| n == name).map_or(0.0, |r| r.1)
}

fn linear(points: &[(f64, f64)], x: f64) -> Option<f64> {
    points
        .windows(2)
        .find(|w| (w[0].0 - x) * (w[1].0 - x) <= 0.0 && w[0].0 != w[1].0)
        .map(|w| w[0].1 + (x - w[0].0) / (w[1].0 - w[0].0) * (w[1].1 - w[0].1))
        .or_else(|| points.iter().find(|p| p.0 == x).map(|p| p.1))
}

/// The report of `plan`'s run: `outcomes[i]` is the outcome of `plan.jobs()[i]`, `deficits[p]`
/// the velocity deficit of point `p` (`plan.points()`).
pub fn aggregate(
    plan: &PowerPlan,
    outcomes: &[Outcome],
    deficits: &[f64],
    config: &str,
    config_sha256: &str,
    detectors: &str,
) -> PowerReport {
    let points: Vec<Point> = plan.points();
    let jobs = plan.jobs();
    let mut by_point: Vec<Vec<&Outcome>> = vec![Vec::new(); points.len()];
    for ((p, _), o) in jobs.iter().zip(outcomes) {
        by_point[*p].push(o);
    }
    let nominal = &by_point[0];
    let count = |v: &[&Outcome], f: &dyn Fn(&Outcome) -> bool| v.iter().filter(|o| f(o)).count() as u64;
    let n = nominal.len() as u64;
    let errors: Vec<f64> = nominal
        .iter()
        .filter(|o| o.judged)
        .map(|o| o.launch_velocity_mps / o.twin_launch_velocity_mps - 1.0)
        .filter(|e| e.is_finite())
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
    let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (errors.len().max(2) - 1) as f64).sqrt();
    let nominal_report = NominalReport {
        firings: n,
        fired: count(nominal, &|o| o.fired),
        judged: count(nominal, &|o| o.judged),
        false_flags: Rate::new(count(nominal, &|o| o.detected), n),
        tube_false_flags: Rate::new(count(nominal, &|o| o.detected_tubes), n),
        aborts: count(nominal, &|o| o.abort),
        sensor_flags: Rate::new(count(nominal, &|o| o.sensor_flag), n),
        excused_sensor_flags: Rate::new(count(nominal, &|o| o.excused_sensor_flag && !o.sensor_flag), n),
        flagged: nominal
            .iter()
            .filter(|o| o.detected)
            .take(MAX_LISTED)
            .map(|o| FlaggedFiring {
                index: o.index,
                flag: o.first_deviation.clone().unwrap_or_default(),
            })
            .collect(),
        launch_velocity_error_mean: mean,
        launch_velocity_error_sd: sd,
    };
    let detector_names: Vec<String> = nominal
        .first()
        .map(|o| o.readings.iter().map(|r| r.0.clone()).collect())
        .unwrap_or_default();
    let mut faults = Vec::new();
    for (family, _) in &plan.faults {
        let family = *family;
        let mut rows = Vec::new();
        let mut reference: Option<(f64, &Vec<&Outcome>)> = None;
        for (p, point) in points.iter().enumerate() {
            if point.family != Some(family) {
                continue;
            }
            let v = &by_point[p];
            let k = v.len() as u64;
            let d = count(v, &|o| detected(Some(family), o, false));
            let dt = count(v, &|o| detected(Some(family), o, true));
            let (lo, hi) = stats::interval95(d, k);
            let (tlo, thi) = stats::interval95(dt, k);
            let phase = |ph: Phase| {
                count(v, &|o| {
                    detected(Some(family), o, false) && o.phase.unwrap_or(Phase::Launch) == ph
                })
            };
            let right = count(v, &|o| {
                detected(Some(family), o, false) && o.cause == Some(family.cause())
            });
            rows.push(PointReport {
                magnitude: point.magnitude,
                velocity_deficit: deficits[p],
                firings: k,
                fired: count(v, &|o| o.fired),
                not_judged: count(v, &|o| o.trial && !o.judged),
                sensor_flags: count(v, &|o| o.sensor_flag),
                detected: d,
                p_d: d as f64 / k.max(1) as f64,
                p_d_low95: lo,
                p_d_high95: hi,
                detected_tubes: dt,
                p_d_tubes: dt as f64 / k.max(1) as f64,
                p_d_tubes_low95: tlo,
                p_d_tubes_high95: thi,
                before_release: phase(Phase::BeforeRelease),
                during_launch: phase(Phase::Launch),
                at_end: phase(Phase::End),
                correct_cause: right,
                correct_cause_rate: if d == 0 { f64::NAN } else { right as f64 / d as f64 },
            });
            let target = family.reference_magnitude();
            let closer = reference.is_none_or(|(m, _)| {
                (family.size(point.magnitude) - family.size(target)).abs()
                    < (family.size(m) - family.size(target)).abs()
            });
            if family.size(point.magnitude) > 0.0 && closer {
                reference = Some((point.magnitude, v));
            }
        }
        let minimum = |tubes: bool| {
            let curve: Vec<(f64, f64, f64)> = rows
                .iter()
                .map(|r| {
                    (
                        family.size(r.magnitude),
                        r.magnitude,
                        if tubes { r.p_d_tubes } else { r.p_d },
                    )
                })
                .collect();
            let at = stats::minimum_detectable(&curve, DETECTABLE_P_D);
            let deficit_curve: Vec<(f64, f64)> = rows.iter().map(|r| (r.magnitude, r.velocity_deficit)).collect();
            Minimum {
                at,
                velocity_deficit: at.magnitude().and_then(|m| linear(&deficit_curve, m)),
            }
        };
        let roc = match reference {
            Some((m, faulty)) => detector_names
                .iter()
                .map(|name| {
                    let nom: Vec<f64> = nominal.iter().map(|o| reading(o, name)).collect();
                    let fau: Vec<f64> = faulty.iter().map(|o| reading(o, name)).collect();
                    let points = stats::roc(&nom, &fau, ROC_POINTS);
                    let at_threshold = points
                        .iter()
                        .copied()
                        .find(|p| p.threshold_ratio == 1.0)
                        .unwrap_or(RocPoint {
                            threshold_ratio: 1.0,
                            p_fa: f64::NAN,
                            p_d: f64::NAN,
                        });
                    RocCurve {
                        detector: name.clone(),
                        magnitude: m,
                        auc: stats::auc(&points),
                        at_threshold,
                        points,
                    }
                })
                .collect(),
            None => Vec::new(),
        };
        faults.push(FamilyReport {
            fault: family,
            unit: family.unit(),
            cause: family.cause(),
            minimum_detectable: minimum(false),
            minimum_detectable_tubes: minimum(true),
            points: rows,
            roc,
        });
    }
    PowerReport {
        config: config.into(),
        config_sha256: config_sha256.into(),
        detectors: detectors.into(),
        seed: plan.seed,
        nominal_firings: plan.nominal_firings,
        firings_per_point: plan.firings_per_point,
        variation: plan.variation.clone(),
        timeline: plan.timeline,
        nominal: nominal_report,
        faults,
        timing: Timing::default(),
    }
}
