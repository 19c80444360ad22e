//! What is flagged beyond the trial's own checks: the monitor's deviations, with their likely
//! cause (an abort withdraws the permit at once), and a measurement the sensors cannot support.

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
            let cause = self.cause(&d);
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
                    "{} {:.3} {u} vs twin {:.3} {u}: residual {:+.3} {u} outside ±{:.3} {u} at x = {:.3} m, {:.1} ms after release",
                    match d.quantity {
                        Quantity::Mechanical => "velocity (vs pressure-fed twin)",
                        Quantity::UavAccel => "UAV acceleration (vs encoders)",
                        _ => "measured",
                    },
                    d.measured,
                    d.reference,
                    d.residual,
                    d.tube,
                    d.position_m,
                    d.since_release_s * 1e3,
                    u = d.unit
                ),
                cause,
                deviation: Some(d.clone()),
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
