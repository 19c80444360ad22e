//! What is flagged beyond the trial's own checks: the monitor's deviations, with their likely
//! cause (an abort withdraws the permit at once), and a measurement the sensors cannot support.

use super::detect::{end_z as end_z_of, Cause, Detector, DetectorReading, Phase, RankedCause};
use super::isolation::{rank, signature_z, Evidence, Signatures};
use super::monitor::{Deviation, Quantity, Severity};
use super::record::{Flag, FlagKind, Record, Residuals};
use super::Bench;
use crate::can::Frame;

/// An invalid measurement this long before a release invalidates the trial (its rest position
/// and inflation pressure come from the stretch before it).
pub(super) const PENDING_INVALID_NS: u64 = 200_000_000;

impl Bench {
    pub(super) fn cause(&self, d: &Deviation) -> String {
        let outside = |q: Quantity| self.deviations_active(q);
        // What the pre-release checks saw before this trial's release names the cause.
        let seen = |k: FlagKind| {
            self.trial
                .as_ref()
                .is_some_and(|t| t.flags().iter().any(|f| f.kind == k))
        };
        let bias = self.prerelease.bias_pa.filter(|_| seen(FlagKind::PressureBiasAtRest));
        match d.quantity {
            Quantity::Pressure if d.residual < 0.0 && seen(FlagKind::LeakArmed) => {
                "air side: a leak (the charged pressure was seen decaying while armed)".into()
            }
            // A biased sensor reads off the twin in the bias's direction, and gives both twins a
            // biased pressure, so the motion falls short of them the other way.
            Quantity::Pressure | Quantity::Velocity | Quantity::Acceleration | Quantity::Mechanical
                if bias.is_some_and(|b| (d.residual * b > 0.0) == (d.quantity == Quantity::Pressure)) =>
            {
                let b = bias.unwrap_or_default();
                if d.quantity == Quantity::Pressure {
                    format!("pressure sensor bias (it read {b:+.0} Pa at rest before the charge)")
                } else {
                    format!("follows the pressure sensor's bias seen at rest ({b:+.0} Pa): the twins were given a biased pressure")
                }
            }
            Quantity::Pressure if d.residual < 0.0 => {
                "air side: cylinder pressure below the twin's at this position (leak, valve or low charge; or the drive cable slipping, so the piston travels further than the wedge says)".into()
            }
            Quantity::Pressure => "air side: cylinder pressure above the twin's (sensor bias or restricted expansion)".into(),
            Quantity::Mechanical if d.residual < 0.0 => "mechanical: slower than the pressure-fed twin (friction, cable slip or binding)".into(),
            Quantity::Mechanical => "mechanical: faster than the pressure-fed twin (lighter payload or less friction than modelled)".into(),
            Quantity::UavAccel => "UAV accelerometer disagrees with the encoders (IMU fault, loose mounting or encoder fault)".into(),
            _ if outside(Quantity::Pressure) => "follows the pressure deviation (air side)".into(),
            _ if outside(Quantity::Mechanical) => "mechanical: the motion differs given the measured pressure".into(),
            _ => "motion differs from the twin while the pressure and the pressure-fed twin agree (sensor or model)".into(),
        }
    }

    pub(super) fn deviations_active(&self, q: Quantity) -> bool {
        let r = self.trial.as_ref().map_or(Residuals::default(), |t| t.last);
        let value = match q {
            Quantity::Pressure => r.pressure_pa,
            Quantity::Mechanical => r.mechanical_mps,
            _ => 0.0,
        };
        self.trial.as_ref().is_some_and(|t| {
            t.flags()
                .iter()
                .any(|f| f.deviation.as_ref().is_some_and(|d| d.quantity == q))
        }) || value.abs() > self.settings.monitor.tube(q).abs
    }

    pub(super) fn raise_deviations(&mut self, t: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        if self.deviations.is_empty() {
            return;
        }
        let devs = std::mem::take(&mut self.deviations);
        for d in devs {
            // With the detectors, the faults' signatures name the cause, not which tube tripped.
            let cause = if self.trial.as_ref().is_some_and(|t| t.det.is_some() && !t.is_invalid()) {
                cause_text(&self.rank_causes())
            } else {
                self.cause(&d)
            };
            let Some(tr) = self.trial.as_ref() else { continue };
            if tr.is_invalid() {
                // Figures from a stretch the sensors cannot support are not evidence of a
                // deviation either: no flag, no abort on them.
                continue;
            }
            let f = Flag {
                trial: tr.id,
                kind: d.quantity.into(),
                severity: d.severity,
                t_ns: d.t_ns,
                since_release_s: d.since_release_s,
                detail: format!(
                    "{} {} vs twin {}: residual {} outside ±{} at x = {:.3} m, {:.1} ms after release",
                    match d.quantity {
                        Quantity::Mechanical => "velocity (vs pressure-fed twin)",
                        Quantity::UavAccel => "UAV acceleration (vs encoders)",
                        _ => "measured",
                    },
                    d.quantity.show(d.measured, false),
                    d.quantity.show(d.reference, false),
                    d.quantity.show(d.residual, true),
                    d.quantity.show(d.tube, false),
                    d.position_m,
                    d.since_release_s * 1e3,
                ),
                cause,
                deviation: Some(d.clone()),
                statistic: self.settings.noise.map(|_| d.residual.abs()),
                threshold: self.settings.noise.map(|_| d.tube),
            };
            self.raise(f, records);
            if d.severity == Severity::Abort {
                self.withdraw_permit(t, format!("abort: {:?}", d.quantity), records, send);
            }
        }
    }

    /// The sensors cannot support the trial's measurement (`detail`: what was seen): a
    /// `measurement_invalid` flag, once per trial, and the trial's figures absent at its end.
    /// Only while the figures are being taken (the powered phase); outside a trial, it is kept
    /// for a release that follows within [`PENDING_INVALID_NS`].
    pub(super) fn measurement_invalid(&mut self, t: u64, detail: String, cause: String, records: &mut Vec<Record>) {
        let Some(tr) = self.trial.as_ref() else {
            self.pending_invalid = Some((t, detail, cause));
            return;
        };
        if !tr.powered || tr.is_invalid() {
            return;
        }
        // The bus carries warn; the trial's own verdict becomes `Invalid` at its end.
        let f = tr.warning(FlagKind::MeasurementInvalid, t, detail, cause);
        self.raise(f, records);
    }
}

/// A residual channel's name in a flag's words.
fn channel_name(q: Quantity) -> &'static str {
    match q {
        Quantity::Velocity => "velocity",
        Quantity::Acceleration => "acceleration",
        Quantity::Pressure => "pressure",
        Quantity::Mechanical => "velocity vs the pressure-fed twin",
        Quantity::UavAccel => "UAV acceleration vs the encoders",
    }
}

impl Bench {
    /// One residual sample of `q` for its CUSUM (with a noise model): a `drift` flag at its
    /// first crossing, on a trial whose measurement is valid.
    pub(super) fn detect_sample(&mut self, q: Quantity, ts: u64, x_m: f64, r: f64, records: &mut Vec<Record>) {
        let Some(tr) = self.trial.as_mut() else { return };
        let invalid = tr.is_invalid();
        let Some(det) = tr.det.as_mut() else { return };
        let r = det.corrected(q, x_m, r);
        if !det.cusum[q as usize].push(r) || invalid {
            return;
        }
        let c = det.cusum[q as usize];
        let n = det.noise.channel(q);
        let k = det.settings.cusum(q).k;
        let ranked = self.rank_causes();
        let Some(tr) = self.trial.as_ref() else { return };
        let detail = format!(
            "{} residual drifts {} the twin's: CUSUM {:.2} > h = {:.2} (k = {k:.2}, on means of {} samples of (r − {})/{}), after {} blocks, {:.1} ms after release",
            channel_name(q),
            if c.direction() > 0.0 { "above" } else { "below" },
            c.peak,
            c.threshold(),
            c.block(),
            q.show(n.bias, true),
            q.show(n.sigma, false),
            c.steps,
            ts.saturating_sub(tr.release_ns) as f64 * 1e-6
        );
        let mut f = tr.warning(FlagKind::Drift, ts, detail, cause_text(&ranked));
        f.statistic = Some(c.peak);
        f.threshold = Some(c.threshold());
        self.raise(f, records);
    }

    /// The causes ranked by their signatures' fit to the trial's residuals so far (the
    /// signatures computed at the first need), with what the trial's other flags say.
    pub(super) fn rank_causes(&mut self) -> Vec<RankedCause> {
        let solver = self.solver;
        let Some(tr) = self.trial.as_mut() else {
            return Vec::new();
        };
        let has = |k: FlagKind| tr.flags().iter().any(|f| f.kind == k);
        let ev = Evidence {
            leak_armed: has(FlagKind::LeakArmed),
            bias_at_rest: has(FlagKind::PressureBiasAtRest),
            encoder_flagged: has(FlagKind::SensorStuck),
            uav_accel_flagged: has(FlagKind::UavAccel)
                || tr
                    .det
                    .as_ref()
                    .is_some_and(|d| d.cusum[Quantity::UavAccel as usize].alarmed),
        };
        let launcher = &tr.inflation_launcher;
        let prediction = tr.prediction.as_ref();
        let Some(det) = tr.det.as_mut() else { return Vec::new() };
        if det.signatures.is_none() {
            det.signatures = Some(prediction.and_then(|p| Signatures::new(launcher, &solver, p)));
        }
        rank(
            det.signatures.as_ref().and_then(|s| s.as_ref()),
            &det.noise,
            &det.motion,
            &det.pressure,
            ev,
        )
    }

    /// Each fault's signature test on the launch's residuals (the signatures computed at the
    /// first need); empty where the twin could give none.
    fn signature_tests(&mut self) -> Vec<(Cause, f64)> {
        let solver = self.solver;
        let Some(tr) = self.trial.as_mut() else {
            return Vec::new();
        };
        let launcher = &tr.inflation_launcher;
        let prediction = tr.prediction.as_ref();
        let Some(det) = tr.det.as_mut() else { return Vec::new() };
        if det.signatures.is_none() {
            det.signatures = Some(prediction.and_then(|p| Signatures::new(launcher, &solver, p)));
        }
        match det.signatures.as_ref().and_then(|s| s.as_ref()) {
            Some(sig) => signature_z(sig, &det.noise, &det.motion, &det.pressure),
            None => Vec::new(),
        }
    }

    /// The end-of-firing tests (with a noise model, on a valid trial): the launch velocity and
    /// the peak acceleration against the twin's. Returns every detector's reading for the
    /// trial's summary, and the causes ranked where anything was flagged.
    pub(super) fn end_tests(&mut self, t: u64, records: &mut Vec<Record>) -> (Vec<DetectorReading>, Vec<RankedCause>) {
        let Some(tr) = self.trial.as_ref() else {
            return (Vec::new(), Vec::new());
        };
        let Some(det) = tr.det.as_ref() else {
            return (Vec::new(), Vec::new());
        };
        if tr.is_invalid() {
            // No figure is judged, so no deviation competes: what was flagged is the sensors'
            // stream (an encoder silent, stuck, or dated beyond what its physics allows).
            let stream = tr.flags().iter().any(|f| {
                matches!(
                    f.kind,
                    FlagKind::SensorStale | FlagKind::SensorStuck | FlagKind::MeasurementInvalid
                )
            });
            let causes = if stream {
                vec![RankedCause {
                    cause: super::detect::Cause::EncoderFault,
                    score: 1.0,
                }]
            } else {
                Vec::new()
            };
            return (Vec::new(), causes);
        }
        let end_z = det.settings.end_z;
        let mut readings: Vec<DetectorReading> = Quantity::ALL
            .iter()
            .map(|&q| DetectorReading {
                detector: Detector::Tube,
                channel: Some(q),
                cause: None,
                phase: Phase::Launch,
                statistic: self.monitor.peak_ratio(q),
                threshold: 1.0,
            })
            .collect();
        readings.extend(det.cusum_readings());
        let mut due = Vec::new();
        if let Some(m) = tr.prediction.as_ref().map(|p| p.metrics) {
            for (detector, kind, name, unit, measured, twin, noise) in [
                (
                    Detector::EndLaunchVelocity,
                    FlagKind::EndLaunchVelocity,
                    "launch velocity",
                    "m/s",
                    tr.peak_v,
                    m.launch_velocity_mps,
                    det.noise.launch_velocity,
                ),
                (
                    Detector::EndPeakAcceleration,
                    FlagKind::EndPeakAcceleration,
                    "peak acceleration",
                    "m/s²",
                    tr.peak_a,
                    m.max_acceleration_mps2,
                    det.noise.peak_acceleration,
                ),
            ] {
                let Some(z) = end_z_of(measured, twin, noise) else {
                    continue;
                };
                readings.push(DetectorReading {
                    detector,
                    channel: None,
                    cause: None,
                    phase: Phase::End,
                    statistic: z.abs(),
                    threshold: end_z,
                });
                if z.abs() > end_z {
                    due.push((kind, z, format!(
                        "{name} {measured:.3} {unit} vs twin {twin:.3} {unit}: z = ({measured:.3} − {twin:.3} − {:+.3})/{:.4} = {z:+.2}, beyond ±{end_z:.2} (σ from {} nominal firings)",
                        noise.bias, noise.sigma, noise.firings
                    )));
                }
            }
        }
        for (detector, peak) in [
            (Detector::LeakArmed, self.prerelease.leak_peak),
            (Detector::PressureBias, self.prerelease.bias_peak),
        ] {
            if let Some(p) = peak {
                readings.push(DetectorReading {
                    detector,
                    channel: None,
                    cause: None,
                    phase: Phase::BeforeRelease,
                    statistic: p,
                    threshold: 1.0,
                });
            }
        }
        let signature_z = det.settings.signature_z;
        let mut due_signature = Vec::new();
        for (cause, z) in self.signature_tests() {
            // A fault has a direction (a friction that speeds the launch is none); a bias
            // has either sign.
            let beyond = if cause == Cause::PressureBias { z.abs() } else { z };
            readings.push(DetectorReading {
                detector: Detector::Signature,
                channel: None,
                cause: Some(cause),
                phase: Phase::End,
                statistic: beyond,
                threshold: signature_z,
            });
            if beyond > signature_z {
                due_signature.push((cause, z));
            }
        }
        let flagged_end = !due.is_empty() || !due_signature.is_empty();
        let ranked = match self.trial.as_ref() {
            Some(tr) if flagged_end || tr.flags().iter().any(|f| f.kind.is_deviation()) => self.rank_causes(),
            _ => Vec::new(),
        };
        for (kind, z, detail) in due {
            let Some(tr) = self.trial.as_ref() else { break };
            let mut f = tr.warning(kind, t, detail, cause_text(&ranked));
            f.statistic = Some(z.abs());
            f.threshold = Some(end_z);
            self.raise(f, records);
        }
        // The fault whose signature fits best speaks for the rest (their signatures overlap:
        // a launch short of the twin fits both efficiency and friction).
        let best = due_signature
            .iter()
            .copied()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        if let (Some((cause, z)), Some(tr)) = (best, self.trial.as_ref()) {
            let others: Vec<String> = due_signature
                .iter()
                .filter(|(c, _)| *c != cause)
                .map(|(c, z)| format!("{} z = {z:+.1}", c.name()))
                .collect();
            let detail = format!(
                "the launch's residuals carry the signature of {}: fitted amplitude {z:+.1} of its standard error, beyond {signature_z:.2}{}",
                cause.describe(),
                if others.is_empty() {
                    String::new()
                } else {
                    format!(" (also beyond: {})", others.join(", "))
                }
            );
            let mut f = tr.warning(FlagKind::Signature, t, detail, cause_text(&ranked));
            f.statistic = Some(z.abs());
            f.threshold = Some(signature_z);
            self.raise(f, records);
        }
        (readings, ranked)
    }
}

/// A flag's cause: the best-fitting fault, and the runner-up's score for comparison.
fn cause_text(ranked: &[RankedCause]) -> String {
    match ranked {
        [] => "no cause could be fitted".into(),
        [top] => format!("{} (signature fit {:.2})", top.cause.describe(), top.score),
        [top, next, ..] => format!(
            "{} (signature fit {:.2}; next {:?} {:.2})",
            top.cause.describe(),
            top.score,
            next.cause,
            next.score
        ),
    }
}
