//! What the bench sends: BENCH_STATUS and BENCH_PERMIT every status period (not while the bus
//! is away, and only what the map's `[outputs]` say the launcher reads), the permit withdrawn at
//! once on an abort, and given back for the next firing.

use super::outage::OutageInhibit;
use super::record::{EventKind, Record, Residuals};
use super::Bench;
use crate::can::Frame;
use crate::protocol::permit::permit_frame;
use crate::protocol::status::STATUS_PERIOD_NS;
use crate::protocol::{BenchStatus, Verdict};

impl Bench {
    /// BENCH_STATUS and BENCH_PERMIT, when the next are due at `now_ns`.
    pub(super) fn send_status(&mut self, now_ns: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        // Nothing can be sent while the bus is away (the shell would drop it): no status then.
        if now_ns < self.next_status_ns || self.bus_down_since.is_some() {
            return;
        }
        self.next_status_ns = if self.next_status_ns == 0 || now_ns - self.next_status_ns > STATUS_PERIOD_NS {
            now_ns + STATUS_PERIOD_NS
        } else {
            self.next_status_ns + STATUS_PERIOD_NS
        };
        let bits =
            self.session_bits | self.prerelease.bits | self.end_bits | self.trial.as_ref().map_or(0, |t| t.flag_bits());
        let r = self.trial.as_ref().map_or(Residuals::default(), |t| t.last);
        self.status_counter = (self.status_counter + 1) % 16;
        let status = BenchStatus {
            verdict: self.verdict,
            flags: bits,
            velocity_residual_mps: r.velocity_mps,
            acceleration_residual_mps2: r.acceleration_mps2,
            counter: self.status_counter,
        };
        // What the launcher does not read is not sent (the map's [outputs]).
        if self.bus.outputs.status {
            send.push(status.to_frame());
        }
        self.permit_counter = (self.permit_counter + 1) % 16;
        if self.bus.outputs.permit {
            send.push(permit_frame(self.permit, self.permit_counter));
        }
        records.push(Record::Status {
            t_ns: now_ns,
            verdict: self.verdict,
            flags: bits,
            permit: self.permit,
        });
        if let Some(tr) = self.trial.as_ref().filter(|t| t.det.is_some()) {
            records.push(Record::Detectors {
                t_ns: now_ns,
                trial: tr.id,
                readings: self.detector_readings(),
            });
        }
    }

    /// Withdraws the permit at once (an abort), not at the next status period: a permit frame
    /// that says inhibit now, and the event (`why`).
    pub(super) fn withdraw_permit(&mut self, t_ns: u64, why: String, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        if !self.permit {
            return;
        }
        self.permit = false;
        self.permit_counter = (self.permit_counter + 1) % 16;
        send.push(permit_frame(false, self.permit_counter));
        records.push(Record::Event {
            t_ns,
            kind: EventKind::PermitWithdrawn,
            detail: why,
        });
    }

    /// A new session state for the next firing: the permit comes back once the trial is over.
    /// Not while an outage inhibits it (see [`Bench::bus_down`]), nor while the launcher stays
    /// armed after a leak was seen (bench/prerelease.rs).
    pub fn rearm(&mut self) {
        if self.trial.is_none() && self.outage_inhibit == OutageInhibit::None && !self.prerelease.holds_permit {
            self.permit = true;
            self.verdict = Verdict::Idle;
        }
    }
}
