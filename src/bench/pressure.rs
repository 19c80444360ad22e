//! CYL_PRESSURE: the cylinder pressure, dated on its sample clock, kept for the release's
//! inflation pressure, fed to the pressure-fed twin and compared with the twin's.

use super::monitor::{Comparison, Quantity};
use super::record::Record;
use super::Bench;
use crate::protocol::map::Role;

impl Bench {
    /// CYL_PRESSURE: kept for the release, fed to the pressure-fed twin, compared with the twin.
    pub(super) fn on_pressure(&mut self, t: u64, records: &mut Vec<Record>) {
        let b = self.bus.binding(Role::Pressure).expect("a map has a pressure");
        let (p, counter) = (b.si(&self.values), b.counter_value(&self.values));
        // The bench works in gauge pressure.
        let p = if b.absolute { p - self.ambient_pa } else { p };
        // Dated like the encoders, on its sample clock: a backlog delivered in a burst must
        // drive the pressure-fed twin through the stall with its own samples.
        let (check, sample) = self.pressure_clock.take(t, counter, self.upper.at_rest());
        if !self.stream_event(t, Role::Pressure, check, records) {
            return;
        }
        let ts = sample.unwrap_or(t);
        self.prerelease_on_pressure(ts, p, records);
        self.pressure.push_back((ts, p));
        let keep_ns = (self.settings.pre_release_window_s * 1e9) as u64 * 4;
        while self
            .pressure
            .front()
            .is_some_and(|&(t0, _)| ts.saturating_sub(t0) > keep_ns)
        {
            self.pressure.pop_front();
        }
        // Compared where the slider was at the sample's time: with the upper encoder's last
        // estimate from about the same instant, as the IMU is. In a silence of the encoder (a
        // stalled sender) its last x is stale while the pressure goes on falling: compared there,
        // a nominal launch showed -45 kPa, 185 ms after the release (Kestrel in lock step on the
        // emulator's bursts).
        let same_instant_ns = 2 * self.pressure_clock.period_ns().max(self.upper.clock.period_ns());
        let mut detect = None;
        if let Some(tr) = self.trial.as_mut() {
            tr.fed.on_pressure(ts, p);
            let e = self.upper.estimate();
            let x = e.x_m - tr.x0_m;
            if tr.powered && ts.abs_diff(e.t_ns) <= same_instant_ns {
                if let Some(pred) = tr.prediction.as_ref().and_then(|pr| pr.at(x)) {
                    tr.last.pressure_pa = p - pred.pressure_pa;
                    if let Some(det) = tr.det.as_mut() {
                        det.push_pressure(super::isolation::PressureSample {
                            x_m: x,
                            pressure: p - pred.pressure_pa,
                        });
                    }
                    self.monitor.check(
                        Quantity::Pressure,
                        Comparison {
                            t_ns: ts,
                            release_ns: tr.release_ns,
                            measured: p,
                            reference: pred.pressure_pa,
                            position_m: x,
                        },
                        &mut self.deviations,
                    );
                    detect = Some((x, p - pred.pressure_pa));
                }
            }
        }
        if let Some((x, r)) = detect {
            self.detect_sample(Quantity::Pressure, ts, x, r, records);
        }
    }
}
