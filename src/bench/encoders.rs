//! The slider encoders: each position through its estimator (dated on the encoder's sample
//! clock), a jump in motion an invalid measurement, the upper slider's estimate handed to the
//! trial; an encoder silent during a trial is flagged stale.

use super::record::{FlagKind, Record, Slider};
use super::Bench;
use crate::protocol::map::Role;

impl Bench {
    /// An encoder frame: the slider's estimate; the upper one drives the trial.
    pub(super) fn on_encoder(&mut self, t: u64, upper: bool, records: &mut Vec<Record>) {
        let role = if upper {
            Role::UpperPosition
        } else {
            Role::LowerPosition
        };
        let b = self.bus.binding(role).expect("the frame carries the role");
        let (x, counter) = (b.si(&self.values), b.counter_value(&self.values));
        let est = if upper { &mut self.upper } else { &mut self.lower };
        let was_moving = !est.at_rest();
        let check = est.update(t, x, counter);
        let e = est.estimate();
        let unresolved = est.clock.unresolved();
        let jump = (est.jumped() && unresolved.is_none()).then_some((est.innovation_m, est.innovation_sigma_m));
        if !self.stream_event(t, role, check, records) {
            return;
        }
        // A jump in motion before the trial has started (its state frame late) counts too: the
        // filter carries it into the trial. One at rest does not (a slider put back by hand).
        // Past the twin's end of the powered phase (the first sample after a silence over the
        // release) the slider brakes, which the filter's constant acceleration does not follow:
        // no launch figure rests on that sample.
        let past_end = self.trial.as_ref().is_some_and(|tr| {
            tr.prediction
                .as_ref()
                .is_some_and(|p| e.x_m - tr.x0_m > p.end_m() + 0.05)
        });
        // Nor the first motion of a trial whose slider was released during a silence: the
        // filter, at rest, could not see it coming; the release is dated back from it.
        let first_motion = !was_moving && self.trial.as_ref().is_some_and(|tr| !tr.release_dated);
        if let (true, true, Some(tr)) = (upper && first_motion, jump.is_some(), self.trial.as_ref()) {
            // Restart the filter as the launch has it: uniform acceleration from the release
            // (the twin's at its start), over the travel from rest.
            let dx = (e.x_m - tr.x0_m).max(0.0);
            let a0 = tr.start_acceleration_mps2(e.a_mps2);
            self.upper.reset_moving(e.x_m, (2.0 * a0 * dx).sqrt(), a0);
        }
        let e = self.upper_or(upper, e);
        if let Some((nu, sigma)) =
            jump.filter(|_| upper && !past_end && !first_motion && (self.trial.is_some() || was_moving))
        {
            // An estimate that jumps: the position is not where any motion could have taken it.
            self.measurement_invalid(
                e.t_ns,
                format!(
                    "upper encoder jumped {:+.1} mm from the estimate's prediction ({:.0} σ of {:.3} mm)",
                    nu * 1e3,
                    nu.abs() / sigma.max(1e-12),
                    sigma * 1e3
                ),
                "upper encoder sample dated wrongly (frames lost or delayed beyond what the counter can date) or an encoder glitch".into(),
                records,
            );
        }
        records.push(Record::Estimate {
            t_ns: t,
            slider: if upper { Slider::Upper } else { Slider::Lower },
            estimate: e,
        });
        if upper {
            self.on_upper(t, e, records);
        }
    }

    /// The upper slider's estimate now if `upper` (after a restart), else `e`.
    fn upper_or(&self, upper: bool, e: super::estimator::Estimate) -> super::estimator::Estimate {
        if upper {
            self.upper.estimate()
        } else {
            e
        }
    }

    /// An encoder silent for three periods during the powered phase: a `sensor_stale` flag, once
    /// per encoder and trial.
    pub(super) fn check_stale_encoders(&mut self, now_ns: u64, records: &mut Vec<Record>) {
        for i in 0..2 {
            let Some(tr) = self.trial.as_mut() else { return };
            let est = if i == 0 { &self.upper } else { &self.lower };
            if tr.powered && est.stale(now_ns) && !tr.stale_reported[i] {
                tr.stale_reported[i] = true;
                let name = if i == 0 { "upper" } else { "lower" };
                let since = now_ns.saturating_sub(est.last_arrival_ns().unwrap_or(now_ns));
                let period_ms = est.clock.period_ns() as f64 * 1e-6;
                let f = tr.warning(
                    FlagKind::SensorStale,
                    now_ns,
                    format!(
                        "{name} encoder silent for {:.1} ms (3 periods: {:.3} ms)",
                        since as f64 * 1e-6,
                        3.0 * period_ms
                    ),
                    format!("{name} encoder dropout (sensor, cable or connector)"),
                );
                self.raise(f, records);
            }
        }
    }
}
