//! The virtual launcher's sensors: each periodic message at its cycle time, sampled from the
//! plant at its due time (a late tick sends what it owes, in due order; a message without a
//! counter only its newest sample), with rolling counters where the map has them,
//! the DBC's quantisation, noise, and the faults that act on the frames.

use super::fault::FaultKind;
use super::VirtualLauncher;
use crate::can::error::{class, controller};
use crate::can::Frame;
use crate::model::Sample;
use crate::protocol::map::Role;
use crate::protocol::LauncherState;

impl VirtualLauncher {
    /// Advances to `t_ns` (launcher time, nanoseconds since start) and appends the frames due.
    pub fn tick(&mut self, t_ns: u64, out: &mut Vec<Frame>) {
        self.advance(t_ns);
        let t_s = t_ns as f64 * 1e-9;
        let silent = self.active(t_s).any(|k| matches!(k, FaultKind::Silence));
        let skip_every = self.active(t_s).find_map(|k| {
            if let FaultKind::CounterSkip { every } = k {
                Some(*every)
            } else {
                None
            }
        });
        for i in 0..self.slots.len() {
            // Catch up on missed periods (a late tick sends the frames it owes, so the rate holds
            // on average), but after 100 ms behind give up the backlog instead of flooding.
            if t_ns > self.next_due_ns[i] + 100_000_000 {
                let resumed = t_ns - t_ns % self.period_ns[i];
                // Those samples are lost, as on a real sensor: the counter says so.
                let skipped = (resumed - self.next_due_ns[i]) / self.period_ns[i];
                if let Some(c) = self.slots[i].counter {
                    self.counters[i] = ((self.counters[i] as u64 + skipped) % c.modulus as u64) as u32;
                }
                self.next_due_ns[i] = resumed;
            }
            loop {
                // A state change sends LAUNCHER_STATE at once and restarts its period there,
                // after the periodic frames owed from before it (a late tick owes both).
                if Some(i) == self.state_slot {
                    if let Some(tc) = self.state_change_ns.filter(|&tc| self.next_due_ns[0] >= tc) {
                        self.next_due_ns[0] = tc;
                        self.state_change_ns = None;
                    }
                }
                if self.next_due_ns[i] > t_ns {
                    break;
                }
                let due = self.next_due_ns[i];
                self.next_due_ns[i] += self.period_ns[i];
                if silent {
                    continue;
                }
                // A sensor without a counter sends each sample as it takes it: what a stalled
                // emulator owes it could not have buffered and is lost (a gap the bench finds
                // by time), not sent late in a burst no receiver could date. Half a period late
                // is the most it may be: later, a receiver cannot tell it from the next one.
                let late_ns = t_ns - due;
                if self.slots[i].counter.is_none() && (self.next_due_ns[i] <= t_ns || late_ns > self.period_ns[i] / 2) {
                    continue;
                }
                let sample = self.sample_at(due, t_ns);
                if let Some(mut v) = self.sensor_values(i, t_s, due, &sample) {
                    if let Some(counter) = self.slots[i].counter {
                        let (c, m) = (&mut self.counters[i], counter.modulus);
                        *c = (*c + 1) % m;
                        if skip_every.is_some_and(|n| n > 0 && (self.frames_sent[i] + 1) % n as u64 == 0) {
                            *c = (*c + 1) % m;
                        }
                        v[counter.signal] = *c as f64;
                    }
                    let m = &self.slots[i].layout;
                    // Its identifier and format, classic or CAN FD, its length (up to 64 bytes).
                    let Some(frame) = m.encode_frame(&v) else { continue };
                    self.backlog.push((due, i, frame));
                    self.frames_sent[i] += 1;
                }
            }
        }
        // A late tick owes several frames of each sensor: send them in the order they were due,
        // as sensors on a real bus would, not sensor by sensor (the state frame saying the
        // firing is over would otherwise arrive before the encoder samples of its last stretch).
        self.backlog.sort_unstable_by_key(|&(due, i, _)| (due, i));
        out.extend(self.backlog.drain(..).map(|(_, _, f)| f));
        if !silent {
            self.extra_frames(t_ns, out);
        }
        // Interpolate only within a firing (before it the plant has no sample yet).
        self.prev_sample = if self.state == LauncherState::Firing {
            (t_ns, self.sample)
        } else {
            (0, Sample::default())
        };
    }

    /// The plant's sample at `due_ns`, between the previous tick and this one (`t_ns`), from the
    /// plant's steps in between: a late tick (a stalled loop, up to 100 ms) still sends each
    /// sensor what it would have measured when it was due. Past the release, the braked sample.
    fn sample_at(&self, due_ns: u64, t_ns: u64) -> Sample {
        let s1 = self.sample;
        let i = self.trace.partition_point(|&(t, _)| t < due_ns);
        if i == 0 && due_ns < t_ns {
            // Before the trace's first point (the fire command): the launcher pinned there.
            if let Some(&(_, s0)) = self.trace.first() {
                return s0;
            }
        }
        if due_ns >= t_ns || i == 0 || i >= self.trace.len() {
            return s1;
        }
        let ((t0, s0), (t1, s1)) = (self.trace[i - 1], self.trace[i]);
        let h = (t1 - t0) as f64 * 1e-9;
        let w = (due_ns - t0) as f64 / (t1 - t0).max(1) as f64;
        let lerp = |a: f64, b: f64| a + w * (b - a);
        // Cubic Hermite with the derivatives the plant gives: a straight line between the steps
        // would be off by a·h²/8 in position.
        let hermite = |y0: f64, d0: f64, y1: f64, d1: f64| {
            let (w2, w3) = (w * w, w * w * w);
            (2.0 * w3 - 3.0 * w2 + 1.0) * y0
                + (w3 - 2.0 * w2 + w) * h * d0
                + (-2.0 * w3 + 3.0 * w2) * y1
                + (w3 - w2) * h * d1
        };
        Sample {
            t_s: due_ns as f64 * 1e-9,
            upper_x_m: hermite(s0.upper_x_m, s0.upper_v_mps, s1.upper_x_m, s1.upper_v_mps),
            upper_v_mps: hermite(s0.upper_v_mps, s0.upper_a_mps2, s1.upper_v_mps, s1.upper_a_mps2),
            upper_a_mps2: lerp(s0.upper_a_mps2, s1.upper_a_mps2),
            lower_x_m: hermite(s0.lower_x_m, s0.lower_v_mps, s1.lower_x_m, s1.lower_v_mps),
            lower_v_mps: hermite(s0.lower_v_mps, s0.lower_a_mps2, s1.lower_v_mps, s1.lower_a_mps2),
            lower_a_mps2: lerp(s0.lower_a_mps2, s1.lower_a_mps2),
            pressure_pa: lerp(s0.pressure_pa, s1.pressure_pa),
        }
    }

    /// State and released flag at `due_ns`: a late tick sends frames due before the last change.
    fn state_at(&self, due_ns: u64) -> (LauncherState, bool) {
        if due_ns < self.state_since_ns {
            self.before
        } else {
            (self.state, self.released)
        }
    }

    /// The message's physical values (its counter filled in by the caller; NaN leaves a signal
    /// zero), or None when a fault silences one of its sensors. Signals the map does not name
    /// but the built-in contract has (`SafetyPin`, `UavReleased`, `SensorTemp`, `AirTemp`) are
    /// filled by name where the DBC has them, so the reference launcher's frames stay complete.
    fn sensor_values(&mut self, i: usize, t_s: f64, due_ns: u64, sample: &Sample) -> Option<Vec<f64>> {
        let active: Vec<FaultKind> = self.active(t_s).copied().collect();
        let s = *sample;
        let slot = &self.slots[i];
        let mut v = vec![f64::NAN; slot.layout.signals.len()];
        let (state, released) = self.state_at(due_ns);
        let firing = state == LauncherState::Firing;
        let informational = [
            (
                "SafetyPin",
                (!matches!(state, LauncherState::Firing | LauncherState::Stopped)) as u8 as f64,
            ),
            ("UavReleased", released as u8 as f64),
            ("SensorTemp", self.opts.air_temp_c + 5.0),
            ("AirTemp", self.opts.air_temp_c),
        ];
        for (name, value) in informational {
            if let Some((k, _)) = slot.layout.signal(name) {
                v[k] = value;
            }
        }
        let roles = slot.roles.clone();
        let atmospheric_pa = self.launcher.cylinder.atmospheric_pressure_pa;
        for role in roles {
            let si = match role {
                Role::LauncherState => {
                    // A state the map does not list goes out as the nearest one it does.
                    let listed = |st| self.bus.state_value(st);
                    let value = listed(state).or_else(|| match state {
                        LauncherState::Stopped | LauncherState::Fault => listed(LauncherState::Idle),
                        _ => None,
                    });
                    let b = self.bus.binding(role).expect("slot roles are mapped");
                    v[b.signal] = value.unwrap_or(f64::NAN);
                    continue;
                }
                Role::Pressure => {
                    let bias: f64 = active
                        .iter()
                        .map(|k| {
                            if let FaultKind::PressureBias { bias_pa } = k {
                                *bias_pa
                            } else {
                                0.0
                            }
                        })
                        .sum();
                    let p = if firing {
                        s.pressure_pa
                    } else {
                        self.pressure_at(due_ns)
                    };
                    let p = p + bias + self.opts.noise.pressure_pa * self.gauss();
                    let absolute = self.bus.binding(role).is_some_and(|b| b.absolute);
                    if absolute {
                        p + atmospheric_pa
                    } else {
                        p
                    }
                }
                Role::AmbientPressure => atmospheric_pa,
                Role::UpperPosition | Role::LowerPosition => {
                    let upper = role == Role::UpperPosition;
                    if active
                        .iter()
                        .any(|k| matches!(k, FaultKind::EncoderDropout { upper: u } if *u == upper))
                    {
                        return None;
                    }
                    let slot = if upper { 0 } else { 1 };
                    if !active
                        .iter()
                        .any(|k| matches!(k, FaultKind::EncoderStuck { upper: u } if *u == upper))
                    {
                        let x = if upper { s.upper_x_m } else { s.lower_x_m };
                        self.last_positions[slot] = x + self.opts.noise.encoder_m * self.gauss();
                    }
                    self.last_positions[slot]
                }
                Role::UavAcceleration => {
                    // The IMU rides the UAV: after release it reads nothing along the rail. (At
                    // its due time: a late tick owes samples from before the release too.)
                    let a = if firing { s.upper_a_mps2 } else { 0.0 };
                    a + self.opts.noise.accel_mps2 * self.gauss()
                }
            };
            let b = self.bus.binding(role).expect("slot roles are mapped");
            v[b.signal] = b.physical(si);
        }
        Some(v)
    }

    /// An identifier the bus's DBC does not have (for `unknown_id` faults).
    fn unknown_id(&self) -> u32 {
        (0x3AB..0x7FF)
            .find(|&id| self.bus.codec().message_of(id, false).is_none())
            .unwrap_or(0x7FF)
    }

    fn extra_frames(&mut self, t_ns: u64, out: &mut Vec<Frame>) {
        let t_s = t_ns as f64 * 1e-9;
        let rates: Vec<(usize, f64)> = self
            .active(t_s)
            .filter_map(|k| match k {
                FaultKind::WrongLength { rate_hz } => Some((0, *rate_hz)),
                FaultKind::UnknownId { rate_hz } => Some((1, *rate_hz)),
                FaultKind::ErrorFrames { rate_hz } => Some((2, *rate_hz)),
                _ => None,
            })
            .collect();
        for (slot, rate) in rates {
            let period = (1e9 / rate) as u64;
            if self.extra_due_ns[slot] + 5 * period < t_ns {
                self.extra_due_ns[slot] = t_ns;
            }
            while self.extra_due_ns[slot] <= t_ns {
                self.extra_due_ns[slot] += period.max(1);
                out.push(match slot {
                    0 => {
                        let m = self
                            .bus
                            .message_of(Role::UpperPosition)
                            .expect("a map has the upper encoder");
                        Frame::new_data(m.id, m.extended, m.fd, &[0xDE, 0xAD, 0x00]).expect("3 bytes")
                    }
                    1 => Frame::data(self.unknown_id(), &[0x55; 8]).expect("8 bytes"),
                    _ => Frame::error(class::CONTROLLER, [0, controller::RX_WARNING, 0, 0, 0, 0, 0, 97]),
                });
            }
        }
    }
}
