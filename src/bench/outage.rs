//! Bus outages and errors: error frames are counted (bus-off and error-passive on record); the
//! shell says when the bus went away and when it came back (it sees the socket
//! errors and reopens); the core puts that on record, flags a trial it interrupted as not
//! judgeable and keeps the permit withdrawn until the launcher has been seen arming again.
//! Both calls are inputs like the ticks (recorded as [`Record::Bus`]), so a replay repeats them.

use super::monitor::flag_bits;
use super::record::{EventKind, FlagKind, Record};
use super::Bench;
use crate::can::error::classify;
use crate::can::TimedFrame;
use crate::protocol::LauncherState;

/// Where the permit stands after an outage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum OutageInhibit {
    /// No outage holds it back.
    None,
    /// Withdrawn: waiting for the launcher to be seen charging with the bus up.
    UntilCharging,
    /// Seen charging since: the permit returns when it arms.
    UntilArmed,
}

impl Bench {
    /// An error frame: counted, and bus-off or error-passive put on record.
    pub(super) fn on_error_frame(&mut self, tf: &TimedFrame, records: &mut Vec<Record>) {
        let t = tf.t_ns;
        self.counts.error_frames += 1;
        let e = classify(&tf.frame);
        self.counts.bus_off += e.bus_off as u64;
        self.counts.error_passive += e.error_passive as u64;
        self.session_bits |= flag_bits::BUS_ERROR;
        if e.bus_off || e.error_passive {
            records.push(Record::Event {
                t_ns: t,
                kind: if e.bus_off {
                    EventKind::BusOff
                } else {
                    EventKind::ErrorPassive
                },
                detail: format!("{:?}", e.classes),
            });
        }
    }

    /// The bus went away at `t_ns` (`why`: what the shell saw, e.g. `recvmsg: Network is down`
    /// or `bus-off`). The permit is withdrawn until the next arming seen whole with the bus up;
    /// a trial under way is flagged `bus_down` (not judgeable). A second call during the same
    /// outage does nothing.
    pub fn bus_down(&mut self, t_ns: u64, why: &str, records: &mut Vec<Record>) {
        if self.bus_down_since.is_some() {
            return;
        }
        self.record_mass_once(t_ns, records);
        self.newest_ns = self.newest_ns.max(t_ns);
        records.push(Record::Bus {
            t_ns,
            up: false,
            detail: why.to_string(),
        });
        self.bus_down_since = Some(t_ns);
        self.counts.bus_outages += 1;
        self.session_bits |= flag_bits::BUS_ERROR;
        records.push(Record::Event {
            t_ns,
            kind: EventKind::BusDown,
            detail: why.to_string(),
        });
        self.outage_inhibit = OutageInhibit::UntilCharging;
        if self.permit {
            self.permit = false;
            records.push(Record::Event {
                t_ns,
                kind: EventKind::PermitWithdrawn,
                detail: "bus down: until the launcher is seen arming again".into(),
            });
        }
        if let Some(tr) = self.trial.as_ref() {
            // Not judged, like any stretch the sensors could not support: its figures absent.
            let since = t_ns.saturating_sub(tr.release_ns) as f64 * 1e-9;
            let f = tr.warning(
                FlagKind::BusDown,
                t_ns,
                format!(
                    "the bus went away {:.1} ms after release ({why}): the sensors were not heard, the trial is not judgeable",
                    since * 1e3
                ),
                "CAN interface down, unplugged or deleted, or the controller bus-off".into(),
            );
            self.raise(f, records);
        }
    }

    /// The bus is back at `t_ns` (`detail`: how, e.g. `reopened after 7 attempts`). The permit
    /// stays withdrawn until the launcher arms again; nothing happens if the bus was not down.
    pub fn bus_up(&mut self, t_ns: u64, detail: &str, records: &mut Vec<Record>) {
        let Some(since) = self.bus_down_since.take() else {
            return;
        };
        self.newest_ns = self.newest_ns.max(t_ns);
        records.push(Record::Bus {
            t_ns,
            up: true,
            detail: detail.to_string(),
        });
        let down_ns = t_ns.saturating_sub(since);
        self.counts.bus_down_ns += down_ns;
        records.push(Record::Event {
            t_ns,
            kind: EventKind::BusUp,
            detail: format!("after {:.1} ms: {detail}", down_ns as f64 * 1e-6),
        });
    }

    /// Whether the bus is down now (between [`Bench::bus_down`] and [`Bench::bus_up`]).
    pub fn bus_is_down(&self) -> bool {
        self.bus_down_since.is_some()
    }

    /// A change of LAUNCHER_STATE: the permit withheld since an outage returns at an arming
    /// whose charging was seen too, with the bus up.
    pub(super) fn outage_inhibit_on_state(&mut self, state: Option<LauncherState>) {
        if self.bus_down_since.is_some() {
            return;
        }
        match (self.outage_inhibit, state) {
            (OutageInhibit::UntilCharging, Some(LauncherState::Charging)) => {
                self.outage_inhibit = OutageInhibit::UntilArmed;
            }
            (OutageInhibit::UntilArmed, Some(LauncherState::Armed)) => {
                self.outage_inhibit = OutageInhibit::None;
                self.rearm();
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{Frame, TimedFrame};
    use crate::protocol::{ids, Verdict};

    fn bench() -> Bench {
        let cfg = crate::config::reference();
        Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None)
    }

    fn state(b: &mut Bench, t_ns: u64, s: LauncherState, records: &mut Vec<Record>) {
        let m = crate::protocol::codec().message(ids::LAUNCHER_STATE).unwrap();
        let data = m.encode(&[s as u8 as f64, 0.0, 0.0, 0.0]);
        let f = TimedFrame {
            t_ns,
            frame: Frame::data(ids::LAUNCHER_STATE, &data).unwrap(),
        };
        b.on_frame(&f, records, &mut Vec::new());
    }

    #[test]
    fn an_outage_is_recorded_counted_and_holds_the_permit_until_the_next_arming() {
        let mut b = bench();
        let mut r = Vec::new();
        let mut send = Vec::new();
        b.tick(1_000_000, &mut r, &mut send);
        assert!(b.permit() && !send.is_empty());
        b.bus_down(2_000_000, "recvmsg: Network is down", &mut r);
        b.bus_down(2_500_000, "again", &mut r);
        assert!(b.bus_is_down() && !b.permit());
        send.clear();
        b.tick(30_000_000, &mut r, &mut send);
        assert!(send.is_empty(), "nothing is sent while the bus is down");
        b.bus_up(52_000_000, "reopened", &mut r);
        let c = b.counts();
        assert_eq!((c.bus_outages, c.bus_down_ns), (1, 50_000_000));
        let inputs: Vec<_> = r.iter().filter(|x| matches!(x, Record::Bus { .. })).collect();
        assert_eq!(inputs.len(), 2, "down once, up once: {inputs:?}");
        // Armed without a charge seen since: still no permit; tick's re-arming does not either.
        state(&mut b, 53_000_000, LauncherState::Armed, &mut r);
        b.tick(54_000_000, &mut r, &mut send);
        assert!(!b.permit());
        state(&mut b, 60_000_000, LauncherState::Idle, &mut r);
        state(&mut b, 61_000_000, LauncherState::Charging, &mut r);
        assert!(!b.permit());
        state(&mut b, 70_000_000, LauncherState::Armed, &mut r);
        assert!(b.permit(), "a whole arming seen with the bus up brings the permit back");
        let kinds: Vec<EventKind> = r
            .iter()
            .filter_map(|x| match x {
                Record::Event { kind, .. } => Some(*kind),
                _ => None,
            })
            .filter(|k| matches!(k, EventKind::BusDown | EventKind::BusUp | EventKind::PermitWithdrawn))
            .collect();
        assert_eq!(
            kinds,
            [EventKind::BusDown, EventKind::PermitWithdrawn, EventKind::BusUp]
        );
    }

    #[test]
    fn a_trial_during_an_outage_is_flagged_not_judgeable() {
        let mut b = bench();
        let mut r = Vec::new();
        b.tick(1_000_000, &mut r, &mut Vec::new());
        state(&mut b, 2_000_000, LauncherState::Firing, &mut r);
        assert!(b.in_trial());
        b.bus_down(50_000_000, "bus-off", &mut r);
        b.tick(3_100_000_000, &mut r, &mut Vec::new());
        let t = &b.trials()[0];
        assert!(t.flags.iter().any(|f| f.kind == FlagKind::BusDown), "{:?}", t.flags);
        assert!(t.not_judged().is_some(), "not judgeable: {t:?}");
        assert!(t.verdict >= Verdict::Warn);
    }
}
