//! AMBIENT: the ambient pressure for the next release's twin, dated and checked like the other
//! periodic sensors.

use super::record::Record;
use super::Bench;
use crate::protocol::map::Role;

impl Bench {
    /// AMBIENT: its pressure and temperature for the next release, dated and checked like the
    /// other periodic sensors.
    pub(super) fn on_ambient(&mut self, t: u64, records: &mut Vec<Record>) {
        let b = self
            .bus
            .binding(Role::AmbientPressure)
            .expect("the frame carries the role");
        let (pa, counter) = (b.si(&self.values), b.counter_value(&self.values));
        let (check, _) = self.ambient_clock.take(t, counter, self.upper.at_rest());
        // Its value only feeds the next release's twin, and changes slowly: an unresolved time
        // there is an event (the ambient is not judged on).
        if self.stream_event(t, Role::AmbientPressure, check, records) {
            self.ambient_pa = pa;
            // An absolute cylinder pressure can now be read as gauge at rest.
            self.prerelease.ambient_measured = true;
        }
    }
}
