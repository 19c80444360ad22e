//! A trial, from release to the UAV's departure: its release (by state or by motion, dated
//! from the first motion), the twin it is compared with, the upper slider against that twin,
//! and its summary at the end.

use super::estimator::Estimate;
use super::flags::PENDING_INVALID_NS;
use super::monitor::{self, Comparison, Quantity, Severity};
use super::record::{EventKind, Flag, FlagKind, Record, Residuals, TrialSummary};
use super::settings::ReleaseDetection;
use super::twin::{launcher_at_release, Prediction, PressureFedTwin};
use super::uncertainty::TimingUncertainty;
use super::Bench;
use crate::model::STANDARD_GRAVITY_MPS2;
use crate::protocol::Verdict;

pub(super) struct Trial {
    pub(super) id: u32,
    pub(super) release_ns: u64,
    pub(super) x0_m: f64,
    pub(super) prediction: Option<Prediction>,
    pub(super) fed: PressureFedTwin,
    pub(super) inflation_pa: f64,
    pub(super) ambient_pa: f64,
    pub(super) mass_kg: f64,
    pub(super) peak_v: f64,
    pub(super) peak_v_t_ns: u64,
    pub(super) peak_a: f64,
    pub(super) min_a_before_peak: f64,
    pub(super) min_a: f64,
    /// Raised only through [`Trial::raise`] (with the bench: [`Bench::raise`]), so that the
    /// flags, the status bits, the verdict and the invalid reason agree.
    flags: Vec<Flag>,
    verdict: Verdict,
    flag_bits: u16,
    pub(super) stale_reported: [bool; 2],
    pub(super) stuck_reported: bool,
    pub(super) last: Residuals,
    pub(super) powered: bool,
    /// Whether the release time has been checked against the first motion.
    pub(super) release_dated: bool,
    pub(super) inflation_launcher: crate::model::Launcher,
    /// Why the measurement is invalid (the first reason), if it is.
    invalid: Option<String>,
    /// Upper encoder samples taken since the release.
    pub(super) upper_samples: u32,
    /// What the launcher's physics allows the upper slider ([`physics_bounds`]).
    pub(super) bounds: PhysicsBounds,
    /// The detectors beyond the tubes, with a noise model (bench/detect.rs).
    pub(super) det: Option<Box<super::detect::TrialDetectors>>,
    /// What ambiguous sample times cost the estimates (bench/uncertainty.rs).
    pub(super) timing: TimingUncertainty,
    /// The filter's own standard deviations of the velocity and acceleration at their peaks.
    pub(super) peak_v_sigma: f64,
    /// Whether the peak velocity so far is a settled estimate's, and the smallest σ_v of the
    /// launch (see `compare_upper`).
    pub(super) peak_v_settled: bool,
    pub(super) min_sigma_v: f64,
    /// Where (x from the start) the peak velocity was taken, and the highest unsettled estimate
    /// since (above the peak, the peak may lie in a silence: see `end_trial`).
    pub(super) peak_v_x_m: f64,
    pub(super) unsettled_after_peak_mps: f64,
    pub(super) peak_a_sigma: f64,
    /// The pressure sensor's noise seen before the release (the samples' standard deviation)
    /// and the inflation pressure's standard uncertainty.
    pub(super) pressure_sigma_pa: f64,
    pub(super) inflation_u_pa: f64,
}

impl Trial {
    /// A warning on this trial at `t_ns`, with no deviation behind it.
    pub(super) fn warning(&self, kind: FlagKind, t_ns: u64, detail: String, cause: String) -> Flag {
        Flag {
            trial: self.id,
            kind,
            severity: Severity::Warn,
            t_ns,
            since_release_s: t_ns.saturating_sub(self.release_ns) as f64 * 1e-9,
            detail,
            cause,
            deviation: None,
            statistic: None,
            threshold: None,
        }
    }

    /// Raises `f` on this trial: its bit in the status flags, its severity in the verdict, its
    /// detail as the reason the figures are absent where it invalidates them. Returns the
    /// verdict it gives (the bench's takes it too: [`Bench::raise`]).
    fn raise(&mut self, f: Flag) -> Verdict {
        self.flag_bits |= f.kind.bit();
        let v = f.severity.verdict();
        self.verdict = self.verdict.max(v);
        if f.kind.invalidates() {
            self.invalid.get_or_insert_with(|| f.detail.clone());
        }
        self.flags.push(f);
        v
    }

    /// Raises a flag raised before the release (recorded then, [`Bench::raise`]) on this trial.
    pub(super) fn raise_pre_release(&mut self, f: Flag) -> Verdict {
        self.raise(f)
    }

    /// The acceleration the launch starts with: the twin's at its start (else `estimated`), at
    /// least 1 m/s² (what dates a release from its first motion, and restarts a filter there).
    pub(super) fn start_acceleration_mps2(&self, estimated: f64) -> f64 {
        self.prediction
            .as_ref()
            .and_then(|p| p.at(0.0))
            .map_or(estimated, |p| p.a_mps2)
            .max(1.0)
    }

    /// The status flag bits its flags have set.
    pub(super) fn flag_bits(&self) -> u16 {
        self.flag_bits
    }

    pub(super) fn flags(&self) -> &[Flag] {
        &self.flags
    }

    /// Whether its figures are not judged (a flag said the sensors could not support them).
    pub(super) fn is_invalid(&self) -> bool {
        self.invalid.is_some()
    }
}

/// A launch-velocity estimate is settled when its filter's last innovation is within this many
/// of its own σ. On good data |z| passes 5 only at the release's acceleration step (up to 7 on
/// the reference launcher, at under 1 m/s, far below the launch's peak); after a coast it
/// reaches 13.
const SETTLED_INNOVATION_SIGMAS: f64 = 5.0;

/// Two standard uncertainties combined (root sum of squares); a NaN sensor part (not known)
/// leaves the other.
fn rss(a: f64, b: f64) -> f64 {
    match (a.is_finite(), b.is_finite()) {
        (true, true) => a.hypot(b),
        (true, false) => a,
        (false, true) => b,
        _ => f64::NAN,
    }
}

/// The most the upper slider can do on a launcher with these parameters; an estimate beyond
/// them is not a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PhysicsBounds {
    pub(super) v_mps: f64,
    /// Infinite where the twin could not be run.
    pub(super) a_mps2: f64,
}

/// Margin on the energy bound for the estimator's overshoot and noise (0.01 m/s RMS).
const VELOCITY_BOUND_MARGIN: f64 = 1.1;
/// The plant's cable oscillation around the twin's acceleration (the paper's fluctuation,
/// within ±50 % of the peak), with room: twice the twin's peak.
const ACCELERATION_BOUND_FACTOR: f64 = 2.0;

/// Bounds from the launcher's physics, at the larger of the measured and the configured
/// inflation pressure.
///
/// **Velocity: an energy bound.** The gas can give no more than its adiabatic work with a
/// perfect piston (μ = 1) expanded until its gauge pressure is zero, where its force ends:
/// `(V1/(V1+SΔ*))^γ = Pa/p0`, `W* = p0 V1/(γ−1) (1 − (Pa/p0)^((γ−1)/γ)) − Pa S Δ*`. All of it
/// into the upper slider alone — no UAV (the lightest payload there is), no lower slider, piston
/// or cable, no friction, gravity only where the rail points down — gives `v ≤ √(2 W*/m_upper)`:
/// 106 m/s on the reference launcher (which reaches 27 m/s with its 20 kg UAV). The 438 m/s
/// of an aliased clock are far beyond.
///
/// **Acceleration: from the twin.** The same gas force through the wedge and pulleys gives the
/// twin's peak acceleration for the declared mass `m_uav + m_upper`; a lighter payload than
/// declared scales it by the mass ratio, and the plant's cable oscillation stays within
/// [`ACCELERATION_BOUND_FACTOR`] of it: `a ≤ 2 a_twin (m_uav + m_upper)/m_upper`.
pub(super) fn physics_bounds(
    base: &crate::model::Launcher,
    inflation_pa: f64,
    uav_mass_kg: f64,
    twin_peak_a_mps2: Option<f64>,
) -> PhysicsBounds {
    let c = &base.cylinder;
    let ideal = crate::model::GasCylinder {
        inflation_pressure_pa: inflation_pa.max(c.inflation_pressure_pa).max(0.0),
        efficiency: 1.0,
        ..*c
    };
    let p0 = ideal.inflation_pressure_pa + ideal.atmospheric_pressure_pa;
    let pa = ideal.atmospheric_pressure_pa.max(1.0);
    let full_expansion_m = c.volume_m3 * ((p0 / pa).powf(1.0 / c.adiabatic_exponent) - 1.0) / c.piston_area_m2;
    let downhill_j =
        base.upper_slider_mass_kg * base.gravity_mps2 * (-base.launch_angle_rad.sin()).max(0.0) * base.rail_stop_m;
    let work_j = ideal.work_j(full_expansion_m.max(0.0)).max(0.0) + downhill_j;
    let m = base.upper_slider_mass_kg.max(1e-3);
    let a = twin_peak_a_mps2
        .filter(|a| a.is_finite() && *a > 0.0)
        .map_or(f64::INFINITY, |a| {
            ACCELERATION_BOUND_FACTOR * a * (uav_mass_kg.max(0.0) + m) / m
        });
    PhysicsBounds {
        v_mps: VELOCITY_BOUND_MARGIN * (2.0 * work_j / m).sqrt(),
        a_mps2: a,
    }
}

impl Bench {
    /// Raises `f` on the trial under way and records it; the trial's verdict and the bench's
    /// (what BENCH_STATUS carries) both take its severity. Every flag is raised here. Without a
    /// trial (a pre-release check), it is recorded, its bit and severity go to BENCH_STATUS at
    /// once, and it is kept for the trial that follows ([`Bench::prerelease_to_trial`]).
    pub(super) fn raise(&mut self, f: Flag, records: &mut Vec<Record>) {
        records.push(Record::Flag(Box::new(f.clone())));
        let Some(tr) = self.trial.as_mut() else {
            self.verdict = self.verdict.max(f.severity.verdict());
            self.prerelease.bits |= f.kind.bit();
            self.prerelease.pending.push(f);
            return;
        };
        let v = tr.raise(f);
        self.verdict = self.verdict.max(v);
    }

    /// One upper-slider estimate: `t` is when its frame arrived (the records' time), `e.t_ns`
    /// when its sample was taken, on which the trial is judged (a backlog delivered in a burst
    /// arrives at once, but its samples keep their spacing).
    pub(super) fn on_upper(&mut self, t: u64, e: Estimate, records: &mut Vec<Record>) {
        if self.trial.is_none() {
            self.watch_for_release(e, records);
        }
        self.date_release(t, e, records);
        self.compare_upper(t, e, records);
    }

    /// Before a trial: where the slider rests, and the motion that starts a trial (release by
    /// motion) or that a late LAUNCHER_STATE frame will have to be dated back to.
    fn watch_for_release(&mut self, e: Estimate, records: &mut Vec<Record>) {
        let ts = e.t_ns;
        // Motion release: the first position past the threshold from where the slider rested,
        // once it has rested again since the last trial (not the braking after it).
        if self.settings.release_detection == ReleaseDetection::Motion
            && self.rested_since_trial
            && self
                .rest_x_m
                .is_some_and(|x0| e.x_m - x0 > self.settings.release_motion_threshold_m)
        {
            self.start_trial(ts, records);
        } else if self.upper.at_rest() {
            self.rest_x_m = Some(e.x_m);
            self.motion_since = None;
            self.rested_since_trial = true;
        } else if self.motion_since.is_none()
            && self
                .rest_x_m
                .is_some_and(|x0| e.x_m - x0 > self.settings.release_motion_threshold_m)
        {
            // Moving before the state says so (a late LAUNCHER_STATE frame): remember
            // when, and how fast it was accelerating, to date the release.
            self.motion_since = Some((ts, e.a_mps2));
        }
    }

    /// The first motion of a trial dates its release on the sensor's own clock.
    fn date_release(&mut self, t: u64, e: Estimate, records: &mut Vec<Record>) {
        let ts = e.t_ns;
        let Some(tr) = self.trial.as_mut() else { return };
        let x = e.x_m - tr.x0_m;
        if !tr.release_dated && x > self.settings.release_motion_threshold_m {
            // The first motion dates the release on the sensor's own clock: the state frame
            // may have come late (the launcher stalled after firing and then sent its backlog).
            tr.release_dated = true;
            let a0 = tr.start_acceleration_mps2(e.a_mps2);
            let from_motion = ts.saturating_sub(((2.0 * x / a0).sqrt() * 1e9) as u64);
            if from_motion + 1_000_000 < tr.release_ns {
                let shift_ms = (tr.release_ns - from_motion) as f64 * 1e-6;
                tr.release_ns = from_motion;
                tr.fed = PressureFedTwin::new(&tr.inflation_launcher, from_motion, tr.inflation_pa);
                for &(tp, p) in self.pressure.iter().filter(|&&(tp, _)| tp > from_motion) {
                    tr.fed.on_pressure(tp, p);
                }
                tr.peak_v_t_ns = tr.peak_v_t_ns.max(from_motion);
                records.push(Record::Event {
                    t_ns: t,
                    kind: EventKind::ReleaseDated,
                    detail: format!("release dated {shift_ms:.1} ms earlier, from the first motion"),
                });
            }
        }
    }

    /// The upper slider against the twin at its measured position: launch figures, residuals,
    /// the monitor's checks, a stuck encoder, and the twin, tube and residual records.
    fn compare_upper(&mut self, t: u64, e: Estimate, records: &mut Vec<Record>) {
        let ts = e.t_ns;
        let settle = self.settings.acceleration_settle_s;
        let Some(tr) = self.trial.as_mut() else { return };
        tr.upper_samples += 1;
        let x = e.x_m - tr.x0_m;
        // The powered phase ends where the twin releases the UAV, or when the slider clearly
        // slows (it has hit the buffers); the launch figures are taken inside it.
        let end = tr.prediction.as_ref().map_or(0.0, |p| p.end_m());
        if tr.powered && (x > end + 0.05 || (x > 0.9 * end && tr.peak_v > 2.0 && e.v_mps < 0.8 * tr.peak_v)) {
            tr.powered = false;
        }
        if !tr.powered {
            return;
        }
        let since_s = ts.saturating_sub(tr.release_ns) as f64 * 1e-9;
        let b = tr.bounds;
        let beyond = if e.v_mps.abs() > b.v_mps {
            Some(format!(
                "upper slider at {:.1} m/s, beyond the {:.1} m/s the gas can give it (energy bound)",
                e.v_mps, b.v_mps
            ))
        } else if since_s > settle && e.a_mps2.abs() > b.a_mps2 {
            Some(format!(
                "upper slider at {:.0} m/s², beyond the {:.0} m/s² the launcher can give it (twin's peak × mass ratio × 2)",
                e.a_mps2, b.a_mps2
            ))
        } else {
            None
        };
        if let Some(detail) = beyond {
            self.measurement_invalid(
                ts,
                format!("{detail} at x = {x:.3} m"),
                "an estimate the launcher's physics does not allow: samples dated wrongly (frames lost or delayed beyond what the counter can date) or an encoder fault".into(),
                records,
            );
        }
        let Some(tr) = self.trial.as_mut() else { return };
        let sigma = self.upper.sigma();
        // The launch velocity is taken from settled estimates only. The first corrections after
        // a coast (a stalled sender's silence, its backlog) carry what the filter's motion model
        // missed over the coast, which its jerk density does not bound: one such estimate
        // overshot the plant by 3.2 m/s with σ_v 0.24 m/s (13 σ; Kestrel in lock step on the
        // emulator's bursts). Settled: σ_v within twice the launch's smallest so far, and the
        // last innovation within `SETTLED_INNOVATION_SIGMAS` of its own σ. An unsettled estimate
        // stands in only while the launch has no settled one.
        tr.min_sigma_v = tr.min_sigma_v.min(sigma[1]);
        let innovation_z = self.upper.innovation_m.abs() / self.upper.innovation_sigma_m.max(f64::MIN_POSITIVE);
        let settled = sigma[1] <= 2.0 * tr.min_sigma_v && innovation_z <= SETTLED_INNOVATION_SIGMAS;
        if !settled && tr.peak_v_settled {
            tr.unsettled_after_peak_mps = tr.unsettled_after_peak_mps.max(e.v_mps);
        }
        if (settled || !tr.peak_v_settled) && e.v_mps > tr.peak_v || (settled && !tr.peak_v_settled) {
            tr.peak_v_settled = settled;
            tr.peak_v_x_m = x;
            tr.unsettled_after_peak_mps = f64::NEG_INFINITY;
            tr.peak_v = e.v_mps;
            tr.peak_v_t_ns = ts;
            tr.peak_v_sigma = sigma[1];
        }
        if ts.saturating_sub(tr.release_ns) as f64 * 1e-9 > settle {
            tr.min_a = tr.min_a.min(e.a_mps2);
            if e.a_mps2 > tr.peak_a {
                tr.peak_a = e.a_mps2;
                tr.min_a_before_peak = tr.min_a;
                tr.peak_a_sigma = sigma[2];
            }
        }
        let Some(pred) = tr.prediction.as_ref().and_then(|p| p.at(x)) else {
            return;
        };
        let fed = tr.fed.velocity_at_position(x);
        let fed_v = fed.unwrap_or(f64::NAN);
        let since = ts.saturating_sub(tr.release_ns) as f64 * 1e-9;
        let release_ns = tr.release_ns;
        let at = |measured, reference| Comparison {
            t_ns: ts,
            release_ns,
            measured,
            reference,
            position_m: x,
        };
        tr.last.velocity_mps = e.v_mps - pred.v_mps;
        if fed.is_some() {
            tr.last.mechanical_mps = e.v_mps - fed_v;
        }
        self.monitor
            .check(Quantity::Velocity, at(e.v_mps, pred.v_mps), &mut self.deviations);
        if fed.is_some() {
            self.monitor
                .check(Quantity::Mechanical, at(e.v_mps, fed_v), &mut self.deviations);
        }
        if since > settle {
            tr.last.acceleration_mps2 = e.a_mps2 - pred.a_mps2;
            self.monitor
                .check(Quantity::Acceleration, at(e.a_mps2, pred.a_mps2), &mut self.deviations);
        }
        let detecting = tr.det.as_mut().map(|det| {
            det.push_motion(super::isolation::MotionSample {
                x_m: x,
                velocity: e.v_mps - pred.v_mps,
                acceleration: if since > settle {
                    e.a_mps2 - pred.a_mps2
                } else {
                    f64::NAN
                },
                mechanical: e.v_mps - fed_v,
            })
        });
        if detecting.is_some() {
            self.detect_sample(Quantity::Velocity, ts, x, e.v_mps - pred.v_mps, records);
            if fed.is_some() {
                self.detect_sample(Quantity::Mechanical, ts, x, e.v_mps - fed_v, records);
            }
            if since > settle {
                self.detect_sample(Quantity::Acceleration, ts, x, e.a_mps2 - pred.a_mps2, records);
            }
        }
        let Some(tr) = self.trial.as_mut() else { return };
        // A stuck encoder: the same count again and again while the twin says it moves fast.
        if self.upper.repeated_positions >= 5 && pred.v_mps > 1.0 && !tr.stuck_reported {
            tr.stuck_reported = true;
            let f = tr.warning(
                FlagKind::SensorStuck,
                ts,
                format!(
                    "upper encoder repeated {:.5} m for {} frames at a predicted {:.1} m/s",
                    e.x_m, self.upper.repeated_positions, pred.v_mps
                ),
                "upper encoder stuck (repeats its value)".into(),
            );
            self.raise(f, records);
        }
        let Some(tr) = self.trial.as_ref() else { return };
        records.push(Record::Twin {
            t_ns: t,
            x_m: x,
            v_mps: pred.v_mps,
            a_mps2: pred.a_mps2,
            pressure_pa: pred.pressure_pa,
            pressure_fed_v_mps: fed_v,
        });
        let m = &self.settings.monitor;
        let edges = |reference: f64, tube: monitor::Tube| {
            let w = tube.width(reference);
            [reference - w, reference + w]
        };
        records.push(Record::Tube {
            t_ns: t,
            v_mps: edges(pred.v_mps, m.velocity),
            a_mps2: edges(pred.a_mps2, m.acceleration),
            pressure_pa: edges(pred.pressure_pa, m.pressure),
        });
        records.push(Record::Residuals {
            t_ns: t,
            residuals: tr.last,
        });
    }

    pub(super) fn start_trial(&mut self, t_seen: u64, records: &mut Vec<Record>) {
        if self.trial.is_some() {
            return;
        }
        // If the slider already moved when the release was seen, the release was earlier:
        // when it crossed the motion threshold, less the time that travel took from rest.
        let moving = self.motion_since.take();
        let t = match moving {
            Some((tm, a)) if tm <= t_seen => {
                let travel_s = if a > 1.0 {
                    (2.0 * self.settings.release_motion_threshold_m / a).sqrt()
                } else {
                    0.0
                };
                tm.saturating_sub((travel_s * 1e9) as u64)
            }
            _ => t_seen,
        };
        let window = (self.settings.pre_release_window_s * 1e9) as u64;
        // The window ends at the newest sample dated before the release, not at the frame that
        // said so: a state frame that came late in a backlog would otherwise leave only the
        // window's first part, and the twin's charge as noisy as that part. It starts no earlier
        // than the launcher said it was armed: a firing armed for less than the window would
        // otherwise average the charge's ramp into the twin's charge (biased low, by 0.4 kPa
        // for 10 ms of ramp in 50).
        let end = self
            .pressure
            .iter()
            .rev()
            .map(|&(tp, _)| tp)
            .find(|&tp| tp <= t)
            .unwrap_or(t);
        let armed_ns = self.prerelease.armed_since_ns.unwrap_or(0);
        let before: Vec<f64> = self
            .pressure
            .iter()
            .filter(|&&(tp, _)| tp <= end && end - tp <= window && tp >= armed_ns)
            .map(|&(_, p)| p)
            .collect();
        let inflation = if before.is_empty() {
            self.pressure.back().map_or(0.0, |x| x.1)
        } else {
            before.iter().sum::<f64>() / before.len() as f64
        };
        // The sensor's noise from the same samples (a charged cylinder holds its pressure).
        let pressure_sigma_pa = if before.len() >= 2 {
            let n = before.len() as f64;
            (before.iter().map(|p| (p - inflation).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            f64::NAN
        };
        let timing = self.take_pending_timing(t_seen.max(t)).unwrap_or_default();
        let inflation_u_pa =
            (pressure_sigma_pa.powi(2) / before.len().max(1) as f64 + timing.pressure_pa.powi(2)).sqrt();
        let launcher = launcher_at_release(&self.launcher, inflation, self.ambient_pa, self.uav_mass_kg);
        let mut twin_failed = None;
        let prediction = match Prediction::new(&launcher, &self.solver) {
            Ok(p) if p.metrics.launch_velocity_mps.is_finite() => Some(p),
            Ok(p) => {
                twin_failed = Some(format!(
                    "the twin gave a launch velocity of {} m/s (inflation {inflation:.0} Pa, ambient {:.0} Pa)",
                    p.metrics.launch_velocity_mps, self.ambient_pa
                ));
                None
            }
            Err(e) => {
                records.push(Record::Event {
                    t_ns: t,
                    kind: EventKind::TwinFailed,
                    detail: e.to_string(),
                });
                twin_failed = Some(format!("the twin could not be run: {e}"));
                None
            }
        };
        let bounds = physics_bounds(
            &self.launcher,
            inflation,
            self.uav_mass_kg,
            prediction.as_ref().map(|p| p.metrics.max_acceleration_mps2),
        );
        let x0 = self.rest_x_m.unwrap_or(self.upper.estimate().x_m);
        if moving.is_none() {
            // At rest: start the filters afresh there. (Moving, they are tracking: leave them.)
            self.upper.reset_at(self.upper.estimate().x_m);
            let x0_lower = self.lower.estimate().x_m;
            self.lower.reset_at(x0_lower);
        }
        self.monitor.reset();
        self.end_bits = 0;
        let id = self.next_trial;
        self.next_trial += 1;
        records.push(Record::Event {
            t_ns: t,
            kind: EventKind::Release,
            detail: format!(
                "trial {id}: inflation {:.0} Pa, ambient {:.0} Pa, UAV {:.2} kg, twin predicts {:.3} m/s",
                inflation,
                self.ambient_pa,
                self.uav_mass_kg,
                prediction.as_ref().map_or(f64::NAN, |p| p.metrics.launch_velocity_mps)
            ),
        });
        self.verdict = Verdict::Ok;
        self.trial = Some(Trial {
            id,
            release_ns: t,
            x0_m: x0,
            fed: PressureFedTwin::new(&launcher, t, inflation),
            prediction,
            inflation_pa: inflation,
            ambient_pa: self.ambient_pa,
            mass_kg: self.uav_mass_kg,
            peak_v: 0.0,
            peak_v_t_ns: t,
            peak_a: 0.0,
            min_a_before_peak: f64::INFINITY,
            min_a: f64::INFINITY,
            flags: Vec::new(),
            verdict: Verdict::Ok,
            flag_bits: 0,
            stale_reported: [false; 2],
            stuck_reported: false,
            last: Residuals::default(),
            powered: true,
            release_dated: false,
            inflation_launcher: launcher.clone(),
            invalid: None,
            upper_samples: 0,
            bounds,
            det: match (self.settings.noise, self.settings.detect) {
                (Some(noise), Some(d)) => Some(Box::new(super::detect::TrialDetectors::new(d, noise))),
                _ => None,
            },
            timing,
            peak_v_sigma: f64::NAN,
            peak_v_settled: false,
            min_sigma_v: f64::INFINITY,
            peak_v_x_m: 0.0,
            unsettled_after_peak_mps: f64::NEG_INFINITY,
            peak_a_sigma: f64::NAN,
            pressure_sigma_pa,
            inflation_u_pa,
        });
        self.prerelease_to_trial(t, records);
        // What made the stretch before the release invalid, or a twin with nothing to compare.
        if let Some((tp, detail, cause)) = self.pending_invalid.take() {
            if tp + PENDING_INVALID_NS >= t_seen.max(t) {
                self.measurement_invalid(t, format!("before the release: {detail}"), cause, records);
            }
        }
        if let Some(detail) = twin_failed {
            self.measurement_invalid(
                t,
                detail,
                "no twin to judge the trial against (the inflation or ambient pressure measured at release)".into(),
                records,
            );
        }
    }

    /// A trial whose launcher never reports the stop ends `trial_timeout_s` after its release
    /// ([`super::settings::BenchSettings`]).
    pub(super) fn end_overdue_trial(&mut self, now_ns: u64, records: &mut Vec<Record>) {
        let timeout_ns = (self.settings.trial_timeout_s * 1e9) as u64;
        if self
            .trial
            .as_ref()
            .is_some_and(|tr| now_ns.saturating_sub(tr.release_ns) > timeout_ns)
        {
            self.end_trial(now_ns, records);
        }
    }

    pub(super) fn end_trial(&mut self, t: u64, records: &mut Vec<Record>) {
        // A trial that ends while the upper encoder is silent, its powered phase not seen to
        // end, has figures from before the silence only (a stalled sender that gave up its
        // backlog sends the state frame of the end before the encoders' next samples). Unless
        // what is missing is the very end: the twin gains less than 0.5 % of its launch
        // velocity over the stretch not measured.
        let missed = self
            .trial
            .as_ref()
            .filter(|tr| tr.powered && self.upper.stale(t))
            .map(|tr| {
                let x = self.upper.estimate().x_m - tr.x0_m;
                let gain_mps = tr.prediction.as_ref().map_or(f64::INFINITY, |p| {
                    p.at(x).map_or(0.0, |at| p.metrics.launch_velocity_mps - at.v_mps)
                });
                let v = tr
                    .prediction
                    .as_ref()
                    .map_or(f64::NAN, |p| p.metrics.launch_velocity_mps);
                (x, gain_mps, v)
            });
        if let Some((x, gain_mps, v)) = missed.filter(|&(_, gain, v)| gain > 0.005 * v || gain.is_nan() || v.is_nan()) {
            let silent_ms = t.saturating_sub(self.upper.last_arrival_ns().unwrap_or(t)) as f64 * 1e-6;
            self.measurement_invalid(
                t,
                format!("the trial ended with the upper encoder silent for {silent_ms:.1} ms, its last sample at x = {x:.3} m, where the twin has {gain_mps:.2} m/s of its {v:.2} m/s still to gain: the end of the launch was not measured"),
                "upper encoder frames lost or not sent (a stalled sender, a bus outage)".into(),
                records,
            );
        }
        // The settled peak short of the twin's end, with a recovering filter's estimates above
        // it after: the peak fell in a silence of the encoder and was not measured (its
        // estimate would be the last before the silence, or the overshoot after it).
        let unmeasured_peak =
            self.trial.as_ref().and_then(|tr| {
                let p = tr.prediction.as_ref()?;
                let gain_mps = p.metrics.launch_velocity_mps - p.at(tr.peak_v_x_m)?.v_mps;
                (tr.unsettled_after_peak_mps > tr.peak_v && gain_mps > 0.005 * p.metrics.launch_velocity_mps)
                    .then_some((tr.peak_v_x_m, tr.peak_v, gain_mps, p.metrics.launch_velocity_mps))
            });
        if let Some((x, v_mps, gain_mps, twin_mps)) = unmeasured_peak {
            self.measurement_invalid(
                t,
                format!("the last settled velocity estimate, {v_mps:.2} m/s, is at x = {x:.3} m, where the twin has {gain_mps:.2} m/s of its {twin_mps:.2} m/s still to gain, and the estimates after it came from a filter recovering from a silence of the upper encoder: the launch's peak was not measured"),
                "upper encoder frames lost or delayed across the end of the launch (a stalled sender's backlog, a bus outage)".into(),
                records,
            );
        }
        if self.trial.as_ref().is_some_and(|tr| tr.upper_samples == 0) {
            // Nothing measured is not a launch at 0 m/s (timestamps going back drop every
            // sensor frame; the state frames still start and end the trial).
            self.measurement_invalid(
                t,
                "no upper encoder sample was taken during the trial".into(),
                "upper encoder frames missing, or all dropped as out of order or duplicated (timestamps going back)"
                    .into(),
                records,
            );
        }
        let (readings, causes) = self.end_tests(t, records);
        let Some(tr) = self.trial.take() else { return };
        self.end_bits = tr.flag_bits() & super::monitor::flag_bits::END_FIGURE;
        self.rested_since_trial = false;
        let pred = tr.prediction.as_ref().map(|p| p.metrics);
        let mut summary = TrialSummary {
            trial: tr.id,
            release_t_ns: tr.release_ns,
            verdict: tr.verdict,
            flags: tr.flags,
            invalid: None,
            inflation_pressure_pa: tr.inflation_pa,
            inflation_pressure_u_pa: tr.inflation_u_pa,
            ambient_pressure_pa: tr.ambient_pa,
            uav_mass_kg: tr.mass_kg,
            launch_velocity_mps: tr.peak_v,
            launch_velocity_u_mps: rss(tr.peak_v_sigma, tr.timing.velocity_mps),
            twin_launch_velocity_mps: pred.map_or(f64::NAN, |m| m.launch_velocity_mps),
            max_overload_g: tr.peak_a / STANDARD_GRAVITY_MPS2,
            max_overload_u_g: rss(tr.peak_a_sigma, tr.timing.acceleration_mps2) / STANDARD_GRAVITY_MPS2,
            twin_max_overload_g: pred.map_or(f64::NAN, |m| m.max_overload_g),
            launch_time_s: tr.peak_v_t_ns.saturating_sub(tr.release_ns) as f64 * 1e-9,
            // The peak's sample time is on the sensor's grid: its period's quantisation.
            launch_time_u_s: rss(
                self.upper.clock.period_ns() as f64 * 1e-9 / 12f64.sqrt(),
                tr.timing.time_s,
            ),
            twin_launch_time_s: pred.map_or(f64::NAN, |m| m.launch_time_s),
            acceleration_fluctuation_mps2: if tr.min_a_before_peak.is_finite() {
                tr.peak_a - tr.min_a_before_peak
            } else {
                f64::NAN
            },
            largest_residuals: Residuals {
                velocity_mps: self.monitor.peak(Quantity::Velocity),
                acceleration_mps2: self.monitor.peak(Quantity::Acceleration),
                pressure_pa: self.monitor.peak(Quantity::Pressure),
                mechanical_mps: self.monitor.peak(Quantity::Mechanical),
                uav_accel_mps2: self.monitor.peak(Quantity::UavAccel),
            },
            detectors: readings,
            causes,
            largest_residuals_u: Residuals {
                velocity_mps: rss(tr.peak_v_sigma, tr.timing.velocity_mps),
                acceleration_mps2: rss(tr.peak_a_sigma, tr.timing.acceleration_mps2),
                pressure_pa: rss(tr.pressure_sigma_pa, tr.timing.pressure_pa),
                mechanical_mps: rss(tr.peak_v_sigma, tr.timing.velocity_mps),
                uav_accel_mps2: rss(tr.peak_a_sigma, tr.timing.uav_accel_mps2),
            },
        };
        if let Some(why) = tr.invalid {
            // Absent, not numbers: what the sensors could not support is not reported.
            summary.verdict = Verdict::Invalid;
            summary.invalid = Some(why);
            summary.launch_velocity_mps = f64::NAN;
            summary.max_overload_g = f64::NAN;
            summary.launch_time_s = f64::NAN;
            summary.acceleration_fluctuation_mps2 = f64::NAN;
            summary.largest_residuals = Residuals {
                velocity_mps: f64::NAN,
                acceleration_mps2: f64::NAN,
                pressure_pa: f64::NAN,
                mechanical_mps: f64::NAN,
                uav_accel_mps2: f64::NAN,
            };
            summary.launch_velocity_u_mps = f64::NAN;
            summary.max_overload_u_g = f64::NAN;
            summary.launch_time_u_s = f64::NAN;
            summary.largest_residuals_u = summary.largest_residuals;
        }
        records.push(Record::Event {
            t_ns: t,
            kind: EventKind::TrialEnd,
            detail: format!("trial {}: {:?}", summary.trial, summary.verdict),
        });
        records.push(Record::Trial(Box::new(summary.clone())));
        self.trials.push(summary);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::monitor::flag_bits;
    use crate::config;

    #[test]
    fn the_physics_bounds_leave_the_launch_room_and_not_an_aliased_clock() {
        let c = config::reference();
        let l = &c.launcher;
        let twin = crate::bench::twin::Prediction::new(l, &c.solver).unwrap().metrics;
        let b = physics_bounds(
            l,
            l.cylinder.inflation_pressure_pa,
            l.uav_mass_kg,
            Some(twin.max_acceleration_mps2),
        );
        eprintln!(
            "bounds {b:?}, twin {} m/s, {} m/s²",
            twin.launch_velocity_mps, twin.max_acceleration_mps2
        );
        assert!(b.v_mps > 2.0 * twin.launch_velocity_mps && b.v_mps < 200.0, "{b:?}");
        assert!(
            b.a_mps2 > 2.0 * twin.max_acceleration_mps2 && b.a_mps2 < 5_000.0,
            "{b:?}"
        );
        // A lower measured inflation pressure does not lower the bound below the configured one.
        assert_eq!(physics_bounds(l, 0.0, l.uav_mass_kg, None).v_mps, b.v_mps);
    }
    /// A stuck upper encoder is a warning on the bus as well as on the trial: the status sent
    /// after the flag carries it. (Stuck early, at a few m/s, before it looks like a jump; the
    /// velocity tubes wide enough that it is the only flag for a while.)
    #[test]
    fn a_stuck_encoder_warns_on_the_bus_too() {
        let mut cfg = config::reference();
        cfg.bench.monitor.velocity.abs = 100.0;
        cfg.bench.monitor.mechanical.abs = 100.0;
        let opts = crate::launcher::LauncherOptions {
            auto_fire_s: Some(0.6),
            faults: vec!["encoder-stuck:which=upper,start=0.61,end=0.625".parse().unwrap()],
            ..Default::default()
        };
        let mut s = crate::lockstep::Lockstep::new(&cfg, opts);
        s.run_until(2_500_000_000);
        let at = s
            .records
            .iter()
            .position(|r| matches!(r, Record::Flag(f) if f.kind == FlagKind::SensorStuck))
            .expect("a sensor_stuck flag");
        let flags: Vec<_> = s.records[..at]
            .iter()
            .filter(|r| matches!(r, Record::Flag(_)))
            .collect();
        assert!(flags.is_empty(), "the stuck flag is the trial's first: {flags:?}");
        let status = s.records[at..]
            .iter()
            .find_map(|r| match r {
                Record::Status { verdict, flags, .. } => Some((*verdict, *flags)),
                _ => None,
            })
            .expect("a status after the flag");
        assert_eq!(status.0, Verdict::Warn, "{status:?}");
        assert_ne!(status.1 & flag_bits::SENSOR_STUCK, 0);
        assert!(s.bench.trials()[0].verdict >= Verdict::Warn);
    }
    /// A trial whose launcher never says it stopped ends at the settings' timeout, not before.
    #[test]
    fn a_trial_never_stopped_ends_at_the_timeout() {
        let mut cfg = config::reference();
        cfg.bench.trial_timeout_s = 1.0;
        let mut b = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
        let m = crate::protocol::codec()
            .message(crate::protocol::ids::LAUNCHER_STATE)
            .unwrap();
        let data = m.encode(&[crate::protocol::LauncherState::Firing as u8 as f64, 0.0, 0.0, 0.0]);
        let firing = crate::can::TimedFrame {
            t_ns: 2_000_000,
            frame: crate::can::Frame::data(crate::protocol::ids::LAUNCHER_STATE, &data).unwrap(),
        };
        let (mut r, mut send) = (Vec::new(), Vec::new());
        b.on_frame(&firing, &mut r, &mut send);
        assert!(b.in_trial());
        b.tick(1_002_000_000, &mut r, &mut send);
        assert!(b.in_trial(), "not before the timeout");
        b.tick(1_003_000_000, &mut r, &mut send);
        assert!(!b.in_trial(), "ended after the timeout");
        assert_eq!(b.trials().len(), 1);
    }
}
