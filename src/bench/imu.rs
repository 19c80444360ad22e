//! UAV_ACCEL: the UAV's IMU against the upper slider's estimated acceleration while the UAV is
//! on the rail.

use super::monitor::{Comparison, Quantity};
use super::record::Record;
use super::Bench;
use crate::protocol::map::Role;

impl Bench {
    /// UAV_ACCEL: the IMU against the upper slider's estimated acceleration, at the IMU's sample
    /// time (its own counter and clock, like the encoders), and only while the UAV is on the
    /// rail: in the powered phase, short of the twin's release position, and against an
    /// encoder estimate of about the same instant. (Dated by arrival, a burst compared the IMU of
    /// a UAV already gone with the encoders' acceleration from before.)
    pub(super) fn on_uav_accel(&mut self, t: u64, records: &mut Vec<Record>) {
        let b = self
            .bus
            .binding(Role::UavAcceleration)
            .expect("the frame carries the role");
        let (a_imu, counter) = (b.si(&self.values), b.counter_value(&self.values));
        let (check, sample) = self.imu_clock.take(t, counter, self.upper.at_rest());
        if !self.stream_event(t, Role::UavAcceleration, check, records) {
            return;
        }
        let ts = sample.unwrap_or(t);
        let same_instant_ns = 2 * self.imu_clock.period_ns().max(self.upper.clock.period_ns());
        let settle = self.settings.acceleration_settle_s;
        let mut detect = None;
        if let Some(tr) = self.trial.as_mut() {
            let e = self.upper.estimate();
            let x = e.x_m - tr.x0_m;
            let on_rail = tr.powered && tr.prediction.as_ref().is_none_or(|p| x <= p.end_m());
            let since = ts.saturating_sub(tr.release_ns) as f64 * 1e-9;
            if on_rail && ts.abs_diff(e.t_ns) <= same_instant_ns && since > settle {
                tr.last.uav_accel_mps2 = a_imu - e.a_mps2;
                self.monitor.check(
                    Quantity::UavAccel,
                    Comparison {
                        t_ns: ts,
                        release_ns: tr.release_ns,
                        measured: a_imu,
                        reference: e.a_mps2,
                        position_m: x,
                    },
                    &mut self.deviations,
                );
                detect = Some((x, a_imu - e.a_mps2));
            }
        }
        if let Some((x, r)) = detect {
            self.detect_sample(Quantity::UavAccel, ts, x, r, records);
        }
    }
}
