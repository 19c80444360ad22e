//! LAUNCHER_STATE: a change of the launcher's state starts or ends a trial, and tells an outage's
//! inhibit when the launcher has been seen arming again.

use super::record::{EventKind, Record};
use super::settings::ReleaseDetection;
use super::Bench;
use crate::protocol::LauncherState;

impl Bench {
    /// LAUNCHER_STATE: a change starts or ends a trial.
    pub(super) fn on_state(&mut self, t: u64, records: &mut Vec<Record>) {
        let state = self.bus.state_of(&self.values);
        let previous = self.launcher_state;
        self.launcher_state = state;
        if state != previous {
            self.outage_inhibit_on_state(state);
            self.prerelease_on_state(previous, state);
            match state {
                Some(LauncherState::Armed) => self.prerelease.armed_since_ns = Some(t),
                Some(LauncherState::Firing) => {}
                _ => self.prerelease.armed_since_ns = None,
            }
            records.push(Record::Event {
                t_ns: t,
                kind: EventKind::State,
                detail: format!("{previous:?} → {state:?}"),
            });
            match state {
                Some(LauncherState::Firing) if self.settings.release_detection == ReleaseDetection::State => {
                    self.start_trial(t, records)
                }
                Some(LauncherState::Stopped | LauncherState::Idle | LauncherState::Fault) => self.end_trial(t, records),
                _ => {}
            }
        }
    }
}
