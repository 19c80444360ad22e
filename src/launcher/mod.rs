//! The virtual launcher: a pure, timestamp-driven emulation of the launcher hardware on the bus.
//!
//! State machine (`LAUNCHER_STATE.State`, see docs/ARCHITECTURE.md):
//! idle → charging (FIRE_COMMAND charge, or automatically with `auto_fire_s`) → armed (pressure
//! at the target) → firing (FIRE_COMMAND fire while valid BENCH_PERMITs arrive, or at
//! `auto_fire_s`) → stopped (the UAV left: upper slider at its peak velocity or the rail stop) →
//! idle after `stopped_hold_s`. FIRE_COMMAND vent/abort returns to idle from charging or armed.
//!
//! While firing it integrates the **plant** in real time (as far as the clock given to
//! [`VirtualLauncher::tick`] says) and sends every sensor frame at the DBC's cycle time
//! (`GenMsgCycleTime`), with rolling counters, the DBC's quantisation and Gaussian sensor noise.
//! Faults ([`Fault`]) act in a window of launcher time (seconds since the launcher started).
//!
//! Nothing here reads a clock or a socket: the shell calls `handle` for every received frame and
//! `tick` every millisecond, and sends what `tick` returns.

use crate::can::codec::MessageLayout;
use crate::can::{Frame, FrameKind};
use crate::model::integrate::{rk4_step, Dynamics};
use crate::model::plant::{Disturbance, PlantState};
use crate::model::{Launcher, Plant, Sample};
use crate::protocol::map::{BusMap, Counter, Role};
use crate::protocol::permit::PermitWatch;
use crate::protocol::{ids, Command, FireCommand, LauncherState};

mod fault;
mod sensors;

pub use fault::{Fault, FaultKind, FAULT_HELP};

/// Standard deviations of the sensor noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    pub pressure_pa: f64,
    pub encoder_m: f64,
    pub accel_mps2: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        SensorNoise {
            pressure_pa: 500.0,
            encoder_m: 2e-5,
            accel_mps2: 0.5,
        }
    }
}

/// How the virtual launcher behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct LauncherOptions {
    /// Time to charge from 0 to the target pressure.
    pub charge_time_s: f64,
    /// Charge at start and fire at this launcher time without a command.
    pub auto_fire_s: Option<f64>,
    pub stopped_hold_s: f64,
    /// How long one valid permit lasts (3 permit periods).
    pub permit_timeout_s: f64,
    pub noise: SensorNoise,
    pub air_temp_c: f64,
    pub seed: u64,
    pub faults: Vec<Fault>,
}

impl Default for LauncherOptions {
    fn default() -> Self {
        LauncherOptions {
            charge_time_s: 0.5,
            auto_fire_s: None,
            stopped_hold_s: 1.0,
            permit_timeout_s: 0.03,
            noise: SensorNoise::default(),
            air_temp_c: 20.0,
            seed: 1,
            faults: Vec::new(),
        }
    }
}

/// The release of one firing, as the plant saw it (ground truth for tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Release {
    pub fire_t_ns: u64,
    pub t_ns: u64,
    pub launch_velocity_mps: f64,
}

/// One periodic message the launcher sends: a mapped message and the roles it carries.
struct Slot {
    layout: MessageLayout,
    roles: Vec<Role>,
    /// The message's rolling counter, if the map gives one (shared by its roles).
    counter: Option<Counter>,
}

/// A message's period where neither the map nor the DBC gives one.
const DEFAULT_PERIOD_NS: u64 = 10_000_000;

struct Firing {
    plant: Plant,
    y: PlantState,
    dy: PlantState,
    t_s: f64,
    start_ns: u64,
}

/// The emulated launcher.
pub struct VirtualLauncher {
    launcher: Launcher,
    opts: LauncherOptions,
    step_s: f64,
    /// The map the launcher speaks (the same the bench reads, in reverse).
    bus: BusMap,
    slots: Vec<Slot>,
    /// The slot of the launcher state message, if it is mapped.
    state_slot: Option<usize>,
    period_ns: Vec<u64>,
    next_due_ns: Vec<u64>,
    counters: Vec<u32>,
    frames_sent: Vec<u64>,
    /// The plant's samples since the previous tick (launcher ns), for the sensors due between.
    trace: Vec<(u64, Sample)>,
    /// Frames owed by this tick (due time, sensor), sent in due order.
    backlog: Vec<(u64, usize, Frame)>,
    extra_due_ns: [u64; 3],
    state: LauncherState,
    state_since_ns: u64,
    /// State and released flag before the last change: what a LAUNCHER_STATE frame due before
    /// it says, when a late tick sends it.
    before: (LauncherState, bool),
    /// When the state before the last change began (a late tick's pressure samples due then).
    before_since_ns: u64,
    /// When the state last changed, until the tick that sends the frame saying so.
    state_change_ns: Option<u64>,
    pressure_pa: f64,
    target_pa: f64,
    firing: Option<Firing>,
    sample: Sample,
    /// The sample of the previous tick, so frames owed from a late tick carry the values of
    /// their own due time, as a sensor that buffered them would send.
    prev_sample: (u64, Sample),
    last_positions: [f64; 2],
    released: bool,
    /// Charge commands taken (numbers the firings for `firing=N` faults).
    charges: u32,
    releases: Vec<Release>,
    permit: PermitWatch,
    rng: u64,
    started: bool,
}

impl VirtualLauncher {
    /// A launcher sending what `bus` maps: each mapped message at its period (the map's, the
    /// DBC's, else 10 ms), with a counter only where mapped.
    pub fn new(launcher: &Launcher, plant_step_s: f64, bus: &BusMap, opts: LauncherOptions) -> Self {
        let mut slots: Vec<Slot> = Vec::new();
        let mut period_ns = Vec::new();
        let mut state_slot = None;
        for role in Role::ALL {
            let Some(b) = bus.binding(role) else { continue };
            let m = &bus.codec().messages()[b.message];
            let i = match slots
                .iter()
                .position(|s| s.layout.id == m.id && s.layout.extended == m.extended)
            {
                Some(i) => i,
                None => {
                    slots.push(Slot {
                        layout: m.clone(),
                        roles: Vec::new(),
                        counter: None,
                    });
                    period_ns.push(b.period_ns.unwrap_or(DEFAULT_PERIOD_NS).max(1));
                    slots.len() - 1
                }
            };
            slots[i].roles.push(role);
            slots[i].counter = slots[i].counter.or(b.counter);
            if role == Role::LauncherState {
                state_slot = Some(i);
            }
        }
        let n = slots.len();
        VirtualLauncher {
            target_pa: launcher.cylinder.inflation_pressure_pa,
            launcher: launcher.clone(),
            step_s: plant_step_s,
            permit: PermitWatch::new((opts.permit_timeout_s * 1e9) as u64),
            rng: opts.seed.max(1),
            opts,
            bus: bus.clone(),
            slots,
            state_slot,
            period_ns,
            next_due_ns: vec![0; n],
            counters: vec![0; n],
            frames_sent: vec![0; n],
            trace: Vec::with_capacity(64),
            backlog: Vec::with_capacity(64),
            extra_due_ns: [0; 3],
            state: LauncherState::Idle,
            state_since_ns: 0,
            before: (LauncherState::Idle, false),
            before_since_ns: 0,
            state_change_ns: None,
            pressure_pa: 0.0,
            firing: None,
            sample: Sample::default(),
            prev_sample: (0, Sample::default()),
            last_positions: [0.0; 2],
            released: false,
            charges: 0,
            releases: Vec::new(),
            started: false,
        }
    }

    pub fn state(&self) -> LauncherState {
        self.state
    }

    pub fn releases(&self) -> &[Release] {
        &self.releases
    }

    /// Frames sent so far per sensor message id.
    pub fn frames_sent(&self) -> Vec<(u32, u64)> {
        self.slots
            .iter()
            .map(|s| s.layout.id)
            .zip(self.frames_sent.iter().copied())
            .collect()
    }

    fn set_state(&mut self, s: LauncherState, t_ns: u64) {
        if s != self.state {
            self.before = (self.state, self.released);
            self.before_since_ns = self.state_since_ns;
            self.state = s;
            self.state_since_ns = t_ns;
            // LAUNCHER_STATE goes out on every change too (see `tick`).
            self.state_change_ns = Some(t_ns);
        }
    }

    /// A frame from the bus.
    pub fn handle(&mut self, t_ns: u64, f: &Frame) {
        if f.kind != FrameKind::Data {
            return;
        }
        match f.id {
            ids::BENCH_PERMIT if !f.extended => {
                self.permit.on_frame(t_ns, f);
            }
            ids::FIRE_COMMAND if !f.extended => {
                let Some(cmd) = FireCommand::from_frame(f) else {
                    return;
                };
                let target = cmd.target_pressure_pa;
                match (cmd.command, self.state) {
                    (Command::Charge, LauncherState::Idle) if target.is_finite() && target > 0.0 => {
                        self.target_pa = target.min(2.0e6);
                        self.charges += 1;
                        let (n, now_s) = (self.charges, t_ns as f64 * 1e-9);
                        for fault in self.opts.faults.iter_mut() {
                            match fault.firing {
                                Some(k) if k == n => (fault.start_s, fault.end_s) = (now_s, f64::INFINITY),
                                Some(k) if k + 1 == n => fault.end_s = now_s,
                                _ => {}
                            }
                        }
                        let payload_kg = cmd.payload_mass_kg;
                        if payload_kg > 0.0 {
                            self.launcher.uav_mass_kg = payload_kg;
                        }
                        self.set_state(LauncherState::Charging, t_ns);
                    }
                    // A bench that sends no permits (the map's `outputs.permit = false`) is not
                    // waited for: the launcher emulated then does not read them.
                    (Command::Fire, LauncherState::Armed)
                        if !self.bus.outputs.permit || self.permit.permitted(t_ns) =>
                    {
                        self.fire(t_ns)
                    }
                    (Command::VentAbort, LauncherState::Charging | LauncherState::Armed) => {
                        self.pressure_pa = 0.0;
                        self.set_state(LauncherState::Idle, t_ns);
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }

    fn fire(&mut self, t_ns: u64) {
        let mut l = self.launcher.clone();
        l.cylinder.inflation_pressure_pa = self.pressure_pa;
        let plant = Plant::new(&l);
        let y = plant.initial_state();
        let dy = plant.derivative(&y);
        // The sensors see the pinned launcher until the first step.
        self.sample = plant.observe(&y, &dy);
        self.firing = Some(Firing {
            plant,
            y,
            dy,
            t_s: 0.0,
            start_ns: t_ns,
        });
        self.set_state(LauncherState::Firing, t_ns);
        self.released = false;
    }

    fn in_window(&self, f: &Fault, t_s: f64) -> bool {
        t_s >= f.start_s && t_s < f.end_s
    }

    fn active(&self, t_s: f64) -> impl Iterator<Item = &FaultKind> {
        self.opts
            .faults
            .iter()
            .filter(move |f| self.in_window(f, t_s))
            .map(|f| &f.kind)
    }

    /// The plant disturbance at launcher time `t_s` (leaks and slips accumulate and stay).
    fn disturbance(&self, t_s: f64) -> Disturbance {
        let mut d = Disturbance::default();
        for f in &self.opts.faults {
            if f.firing.is_some() && !self.in_window(f, t_s) {
                // A firing's fault ends with that firing; the next charge starts afresh.
                continue;
            }
            let elapsed = (t_s.min(f.end_s) - f.start_s).max(0.0);
            match f.kind {
                FaultKind::Leak { rate_per_s } => d.charge_fraction *= (-rate_per_s * elapsed).exp(),
                FaultKind::CableSlip { rate_mps } => d.drive_slip_m += rate_mps * elapsed,
                FaultKind::Friction { extra_n } if self.in_window(f, t_s) => d.extra_friction_n += extra_n,
                FaultKind::Efficiency { factor } if self.in_window(f, t_s) => d.efficiency_factor *= factor,
                _ => {}
            }
        }
        d
    }

    fn gauss(&mut self) -> f64 {
        let mut next = || {
            self.rng ^= self.rng << 13;
            self.rng ^= self.rng >> 7;
            self.rng ^= self.rng << 17;
            ((self.rng >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (u1, u2) = (next(), next());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn advance(&mut self, t_ns: u64) {
        let t_s = t_ns as f64 * 1e-9;
        self.trace.clear();
        if !self.started {
            self.started = true;
            if self.opts.auto_fire_s.is_some() {
                self.set_state(LauncherState::Charging, t_ns);
            }
        }
        let since = (t_ns - self.state_since_ns) as f64 * 1e-9;
        match self.state {
            LauncherState::Charging => {
                self.pressure_pa = self.state_pressure_pa(LauncherState::Charging, self.state_since_ns, t_ns);
                if self.pressure_pa >= self.target_pa {
                    self.set_state(LauncherState::Armed, t_ns);
                }
            }
            LauncherState::Armed => {
                self.pressure_pa = self.state_pressure_pa(LauncherState::Armed, self.state_since_ns, t_ns);
                if self.opts.auto_fire_s.is_some_and(|a| t_s >= a) && self.releases.is_empty() {
                    self.fire(t_ns);
                }
            }
            LauncherState::Firing => self.integrate_firing(t_ns, t_s),
            LauncherState::Stopped | LauncherState::Fault => {
                if since >= self.opts.stopped_hold_s {
                    self.pressure_pa = 0.0;
                    self.firing = None;
                    self.sample = Sample::default();
                    self.set_state(LauncherState::Idle, t_ns);
                    self.released = false;
                }
            }
            LauncherState::Idle => self.pressure_pa = 0.0,
        }
    }

    /// The cylinder's gauge pressure at `t_ns` in `state` (entered at `since_ns`) outside a
    /// firing: vented at rest, the charge's ramp, the armed charge (a leak drains it too); after
    /// a firing what it left. One formula for the tick and for samples a late tick owes.
    pub(super) fn state_pressure_pa(&self, state: LauncherState, since_ns: u64, t_ns: u64) -> f64 {
        match state {
            LauncherState::Idle => 0.0,
            LauncherState::Charging => {
                let rate = self.target_pa / self.opts.charge_time_s.max(1e-3);
                (rate * t_ns.saturating_sub(since_ns) as f64 * 1e-9).min(self.target_pa)
            }
            LauncherState::Armed => {
                let atm = self.launcher.cylinder.atmospheric_pressure_pa;
                (self.target_pa + atm) * self.disturbance(t_ns as f64 * 1e-9).charge_fraction - atm
            }
            LauncherState::Firing | LauncherState::Stopped | LauncherState::Fault => self.pressure_pa,
        }
    }

    /// The pressure outside a firing at `due_ns`, in whichever state the launcher was in then
    /// (the current one or the one before it).
    pub(super) fn pressure_at(&self, due_ns: u64) -> f64 {
        if due_ns >= self.state_since_ns {
            self.state_pressure_pa(self.state, self.state_since_ns, due_ns)
        } else {
            self.state_pressure_pa(self.before.0, self.before_since_ns, due_ns)
        }
    }

    /// Firing: the plant integrated up to `t_ns` (its steps kept for the sensors' due times),
    /// the release when the UAV leaves, dated at the release itself.
    fn integrate_firing(&mut self, t_ns: u64, t_s: f64) {
        let d = self.disturbance(t_s);
        let step = self.step_s;
        let mut ended = None;
        if self.prev_sample.0 != 0 {
            self.trace.push(self.prev_sample);
        } else if let Some(fr) = self.firing.as_ref().filter(|fr| fr.t_s == 0.0) {
            // The firing's first tick: the pinned launcher at the fire command starts the
            // trace, so samples a late tick owes from before its first step carry that, not
            // this tick's (a stall across the fire command would date the motion early).
            self.trace.push((fr.start_ns, self.sample));
        }
        if let Some(fr) = self.firing.as_mut() {
            fr.plant.set_disturbance(d);
            let target = (t_ns - fr.start_ns) as f64 * 1e-9;
            while fr.t_s + step <= target {
                let y = rk4_step(&fr.plant, &fr.y, &fr.dy, step);
                let dy = fr.plant.derivative(&y);
                fr.y = y;
                fr.dy = dy;
                fr.t_s += step;
                self.trace
                    .push((fr.start_ns + (fr.t_s * 1e9) as u64, fr.plant.observe(&y, &dy)));
                if !y.iter().all(|v| v.is_finite()) {
                    ended = Some(f64::NAN);
                    break;
                }
                if (y[5] > 0.0 && dy[5] <= 0.0) || y[4] >= self.launcher.rail_stop_m {
                    ended = Some(y[5]);
                    break;
                }
            }
            // Sensors sample the plant at this instant, not at the last whole step.
            let rest = target - fr.t_s;
            self.sample = if ended.is_none() && rest > 0.0 {
                let y = rk4_step(&fr.plant, &fr.y, &fr.dy, rest);
                fr.plant.observe(&y, &fr.plant.derivative(&y))
            } else {
                fr.plant.observe(&fr.y, &fr.dy)
            };
            if ended.is_none() {
                self.trace.push((t_ns, self.sample));
            }
            self.pressure_pa = self.sample.pressure_pa;
            if let Some(v) = ended {
                self.releases.push(Release {
                    fire_t_ns: fr.start_ns,
                    t_ns: fr.start_ns + (fr.t_s * 1e9) as u64,
                    launch_velocity_mps: v,
                });
            }
        }
        if let Some(v) = ended {
            // Dated at the release itself, not at this tick (which may be late).
            let release_ns = self.releases.last().map_or(t_ns, |r| r.t_ns.min(t_ns));
            self.set_state(
                if v.is_nan() {
                    LauncherState::Fault
                } else {
                    LauncherState::Stopped
                },
                release_ns,
            );
            self.released = true;
            // The sliders hit the buffers: braked, at rest.
            self.sample.upper_v_mps = 0.0;
            self.sample.lower_v_mps = 0.0;
            self.sample.upper_a_mps2 = 0.0;
            self.sample.lower_a_mps2 = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    fn run(opts: LauncherOptions, until_s: f64) -> (VirtualLauncher, Vec<(u64, Frame)>) {
        let c = config::reference();
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &c.bus, opts);
        let mut frames = Vec::new();
        let mut out = Vec::new();
        for ms in 0..=(until_s * 1000.0) as u64 {
            let t = ms * 1_000_000;
            vl.tick(t, &mut out);
            frames.extend(out.drain(..).map(|f| (t, f)));
        }
        (vl, frames)
    }

    #[test]
    fn auto_fire_launches_like_the_plant_and_sends_at_dbc_rates() {
        let opts = LauncherOptions {
            auto_fire_s: Some(0.6),
            ..Default::default()
        };
        let (vl, frames) = run(opts, 2.0);
        let c = config::reference();
        let plant = crate::model::simulate(crate::model::ModelKind::Plant, &c.launcher, &c.solver, &mut ()).unwrap();
        let r = vl.releases()[0];
        assert!(
            (r.launch_velocity_mps - plant.launch_velocity_mps).abs() / plant.launch_velocity_mps < 0.01,
            "{r:?} vs {plant:?}"
        );
        assert!(((r.t_ns - r.fire_t_ns) as f64 * 1e-9 - plant.launch_time_s).abs() < 0.002);
        let count = |id: u32| frames.iter().filter(|(_, f)| f.id == id).count();
        assert!((2000..=2002).contains(&count(0x110)), "{}", count(0x110));
        assert!((20..=21).contains(&count(0x102)), "10 Hz: {}", count(0x102));
        assert!(count(0x100) >= 100, "50 Hz plus changes");
        // Counters consecutive per id.
        for id in [0x101u32, 0x110, 0x111, 0x120] {
            let cs: Vec<u8> = frames
                .iter()
                .filter(|(_, f)| f.id == id)
                .map(|(_, f)| f.data[7] >> 4)
                .collect();
            assert!(cs.windows(2).all(|w| w[1] == (w[0] + 1) % 16), "counter of 0x{id:X}");
        }
        assert_eq!(vl.state(), LauncherState::Idle, "back to idle after the hold");
    }

    #[test]
    fn a_late_tick_sends_what_punctual_ticks_would_have_in_due_order() {
        // Fired at 0.6 s, released at about 0.82 s: one tick every ms, against a loop that does
        // not run from 0.79 s to 0.83 s (over the release) and then sends its backlog at once.
        // Without noise: the late tick draws its noise in another order.
        let opts = || LauncherOptions {
            auto_fire_s: Some(0.6),
            noise: SensorNoise {
                pressure_pa: 0.0,
                encoder_m: 0.0,
                accel_mps2: 0.0,
            },
            ..Default::default()
        };
        let (_, punctual) = run(opts(), 1.0);
        let c = config::reference();
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &c.bus, opts());
        let (mut late, mut out) = (Vec::new(), Vec::new());
        for ms in (0..=1000u64).filter(|ms| !(790..830).contains(ms)) {
            vl.tick(ms * 1_000_000, &mut out);
            late.append(&mut out);
        }
        let punctual: Vec<Frame> = punctual.into_iter().map(|(_, f)| f).collect();
        // The state frame saying the firing is over comes between the encoder samples before
        // and after the release, not before the whole burst.
        assert_same_frames(&late, &punctual, "a stall across the release");
    }

    /// The frames of a launcher charged at 0.1 s, permitted at 0.5 s and fired at 0.6 s by
    /// commands read as they come, ticked every ms except in `stalled` (ms): a loop that does
    /// not run then and sends its backlog at its next tick. No noise (a late tick draws its noise
    /// in another order).
    fn commanded(stalled: std::ops::Range<u64>) -> Vec<Frame> {
        let c = config::reference();
        let opts = LauncherOptions {
            // Armed at 0.3 s, well before the fire command.
            charge_time_s: 0.2,
            noise: SensorNoise {
                pressure_pa: 0.0,
                encoder_m: 0.0,
                accel_mps2: 0.0,
            },
            ..Default::default()
        };
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &c.bus, opts);
        let mut charge = [0u8; 8];
        charge[0] = 1;
        charge[1..5].copy_from_slice(&(450_000f32).to_le_bytes());
        let (mut frames, mut out) = (Vec::new(), Vec::new());
        for ms in 0..=1000u64 {
            let t = ms * 1_000_000;
            match ms {
                100 => vl.handle(t, &Frame::data(ids::FIRE_COMMAND, &charge).unwrap()),
                500 => vl.handle(t, &crate::protocol::permit::permit_frame(true, 1)),
                600 => vl.handle(t, &Frame::data(ids::FIRE_COMMAND, &[2, 0, 0, 0, 0, 0, 0, 0]).unwrap()),
                _ => {}
            }
            if !stalled.contains(&ms) {
                vl.tick(t, &mut out);
                frames.append(&mut out);
            }
        }
        frames
    }

    /// `late` carries the frames of `punctual` in the same order with the same values: the
    /// state frames exactly, the encoder and pressure samples within an encoder count (0.01 mm)
    /// or 1 Pa (the punctual run samples between the plant's steps, the late one from them).
    fn assert_same_frames(late: &[Frame], punctual: &[Frame], what: &str) {
        let codec = crate::protocol::codec().clone();
        let ids = |v: &[Frame]| v.iter().map(|f| f.id).collect::<Vec<_>>();
        assert_eq!(ids(late), ids(punctual), "{what}: the same frames in the same order");
        let first = |f: &Frame| {
            let mut v = [0.0; 8];
            codec.message(f.id).unwrap().decode_into(f.payload(), &mut v).unwrap();
            v[0]
        };
        for (k, (a, b)) in late.iter().zip(punctual).enumerate() {
            if a.id == 0x110 || a.id == 0x101 {
                let (va, vb) = (first(a), first(b));
                let tol = if a.id == 0x110 { 1.5e-5 } else { 1.0 };
                assert!((va - vb).abs() <= tol, "{what}: 0x{:X} #{k}: {va} vs {vb}", a.id);
            } else if a.id == 0x100 {
                assert_eq!(a.data, b.data, "{what}: state frames");
            }
        }
    }

    /// A stall across a command: the samples owed from before it carry what the sensors
    /// measured then (vented before the charge command, the pinned sliders before the fire
    /// command), not what the late tick found.
    #[test]
    fn a_stall_across_a_command_sends_each_sample_as_it_was_then() {
        let punctual = commanded(0..0);
        for (stall, what) in [
            (90..130, "a stall across the charge command"),
            (480..520, "a stall across the permit"),
            (590..640, "a stall across the fire command"),
            (598..603, "a short stall across the fire command"),
        ] {
            assert_same_frames(&commanded(stall), &punctual, what);
        }
    }

    #[test]
    fn fires_on_command_only_with_a_valid_permit() {
        let c = config::reference();
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &c.bus, LauncherOptions::default());
        let mut out = Vec::new();
        let mut cmd = [0u8; 8];
        cmd[0] = 1;
        cmd[1..5].copy_from_slice(&(400_000f32).to_le_bytes());
        vl.tick(0, &mut out);
        vl.handle(0, &Frame::data(ids::FIRE_COMMAND, &cmd).unwrap());
        for ms in 1..700u64 {
            vl.tick(ms * 1_000_000, &mut out);
        }
        assert_eq!(vl.state(), LauncherState::Armed);
        let fire = Frame::data(ids::FIRE_COMMAND, &[2, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        vl.handle(700_000_000, &fire);
        assert_eq!(vl.state(), LauncherState::Armed, "no permit, no fire");
        vl.handle(700_000_000, &crate::protocol::permit::permit_frame(true, 1));
        vl.handle(705_000_000, &fire);
        assert_eq!(vl.state(), LauncherState::Firing);
    }

    #[test]
    fn leak_lowers_the_launch_velocity_and_dropout_silences_the_encoder() {
        let nominal = run(
            LauncherOptions {
                auto_fire_s: Some(0.6),
                ..Default::default()
            },
            1.0,
        )
        .0
        .releases()[0];
        let faults = vec![
            "leak:rate=3,start=0.6".parse().unwrap(),
            "encoder-dropout:which=lower,start=0.65,end=0.7".parse().unwrap(),
        ];
        let (vl, frames) = run(
            LauncherOptions {
                auto_fire_s: Some(0.6),
                faults,
                ..Default::default()
            },
            1.0,
        );
        assert!(vl.releases()[0].launch_velocity_mps < nominal.launch_velocity_mps - 0.5);
        let gap = frames
            .iter()
            .filter(|(t, f)| f.id == 0x111 && (650_000_000..700_000_000).contains(t))
            .count();
        assert_eq!(gap, 0);
    }
}
