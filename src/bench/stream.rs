//! A sensor's frame stream as its sample clock judged it: counter gaps, duplicates and frames out
//! of order put on record, a sample time the counter cannot resolve an event (and, on a sensor
//! the trial's figures rest on, a value uncertainty: an invalid measurement only where it is too
//! large to judge the figures, bench/uncertainty.rs).

use super::clock::{FrameCheck, SampleClock};
use super::monitor::flag_bits;
use super::record::{EventKind, Record};
use super::Bench;
use crate::protocol::map::Role;

/// Encoder gaps kept ([`Bench::encoder_gaps`]).
pub(super) const ENCODER_GAPS_KEPT: usize = 4096;

impl Bench {
    /// Puts a stream problem of the frame of `sensor` on record; false when the frame is
    /// dropped. A sample time its clock could not resolve is an event, and makes the
    /// measurement invalid where the trial's figures rest on the sensor ([`judged_on`]).
    pub(super) fn stream_event(&mut self, t: u64, role: Role, check: FrameCheck, records: &mut Vec<Record>) -> bool {
        let unresolved = self.sample_clock(role).and_then(SampleClock::unresolved);
        let judged_on = judged_on(role);
        let sensor = name(role);
        if let Some(why) = unresolved.filter(|_| !judged_on) {
            records.push(Record::Event {
                t_ns: t,
                kind: EventKind::SampleTimeUnresolved,
                detail: format!("{sensor}: sample time not resolved: {}", why.describe()),
            });
        }
        if let Some(why) = unresolved.filter(|_| judged_on) {
            let lost = match check {
                FrameCheck::Gap { lost } => format!("{lost} frames lost by the count (or whole counter cycles more)"),
                _ => "no frame lost by the count".into(),
            };
            let detail = format!("{sensor}: sample time not resolved: {}; {lost}", why.describe());
            records.push(Record::Event {
                t_ns: t,
                kind: EventKind::SampleTimeUnresolved,
                detail: detail.clone(),
            });
            // What the ambiguity costs: nothing where the signal did not change over it.
            let ambiguity_ns = self.sample_clock(role).map_or(0, SampleClock::ambiguity_ns);
            if let Some(cost) = self.timing_uncertainty(t, role, why, ambiguity_ns) {
                self.measurement_invalid(
                    t,
                    format!("{detail}: {cost}"),
                    format!("{sensor} frames lost or delayed beyond what the rolling counter (or, without one, the timestamps) can date (a sender that stalled and dropped part of its backlog, a bus outage)"),
                    records,
                );
            }
        }
        let (kind, detail) = match check {
            FrameCheck::Ok => return true,
            FrameCheck::Gap { lost } => {
                self.session_bits |= flag_bits::COUNTER_GAP;
                if matches!(role, Role::UpperPosition | Role::LowerPosition) {
                    if self.encoder_gaps.len() >= ENCODER_GAPS_KEPT {
                        self.encoder_gaps.pop_front();
                    }
                    self.encoder_gaps.push_back((t, lost as u64));
                }
                (EventKind::CounterGap, format!("{sensor}: {lost} frames lost"))
            }
            FrameCheck::Duplicate => (EventKind::Duplicate, sensor.to_string()),
            FrameCheck::OutOfOrder => (EventKind::OutOfOrder, sensor.to_string()),
        };
        records.push(Record::Event { t_ns: t, kind, detail });
        check.taken()
    }

    /// The sample clock of a sensor's frames (the launcher state's are not dated).
    fn sample_clock(&self, role: Role) -> Option<&SampleClock> {
        match role {
            Role::UpperPosition => Some(&self.upper.clock),
            Role::LowerPosition => Some(&self.lower.clock),
            Role::Pressure => Some(&self.pressure_clock),
            Role::UavAcceleration => Some(&self.imu_clock),
            Role::AmbientPressure => Some(&self.ambient_clock),
            Role::LauncherState => None,
        }
    }
}

/// Whether a trial's figures rest on the sensor: the upper encoder, the pressure and the IMU do;
/// the lower encoder and the ambient frame do not.
fn judged_on(role: Role) -> bool {
    matches!(role, Role::UpperPosition | Role::Pressure | Role::UavAcceleration)
}

/// The sensor's name in events and flags.
fn name(role: Role) -> &'static str {
    match role {
        Role::UpperPosition => "upper encoder",
        Role::LowerPosition => "lower encoder",
        Role::Pressure => "pressure",
        Role::UavAcceleration => "UAV IMU",
        Role::AmbientPressure => "ambient",
        Role::LauncherState => "launcher state",
    }
}
