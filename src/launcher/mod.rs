//! The virtual launcher: a pure, timestamp-driven emulation of the launcher hardware on the bus.
//!
//! State machine (DESIGN.md §3, `LAUNCHER_STATE.State`):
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

use crate::can::codec::{Codec, MessageLayout};
use crate::can::error::{class, controller};
use crate::can::{Frame, FrameKind};
use crate::model::integrate::{rk4_step, Dynamics};
use crate::model::plant::{Disturbance, PlantState};
use crate::model::{Launcher, Plant, Sample};
use crate::protocol::permit::PermitWatch;
use crate::protocol::{ids, Command, FireCommand, LauncherState};
use std::fmt;
use std::str::FromStr;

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

/// A fault of the virtual launcher, active in `[start_s, end_s)` of launcher time, or (with
/// `firing`) from the N-th charge command to the next one only.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    pub start_s: f64,
    pub end_s: f64,
    /// Only during the N-th firing (1-based, counted by charge commands): for campaigns.
    pub firing: Option<u32>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Cylinder leak: the charge decays by `rate_per_s` (fraction per second).
    Leak { rate_per_s: f64 },
    /// Extra Coulomb friction on the upper slider.
    Friction { extra_n: f64 },
    /// Piston efficiency multiplied by `factor`.
    Efficiency { factor: f64 },
    /// Drive cable slipping through its clamp at `rate_mps`.
    CableSlip { rate_mps: f64 },
    /// The encoder sends nothing.
    EncoderDropout { upper: bool },
    /// The encoder repeats its last value.
    EncoderStuck { upper: bool },
    /// The pressure sensor reads `bias_pa` high.
    PressureBias { bias_pa: f64 },
    /// Every `every`-th sensor frame skips a counter value.
    CounterSkip { every: u32 },
    /// Frames of UPPER_ENCODER's id with 3 data bytes, at `rate_hz`.
    WrongLength { rate_hz: f64 },
    /// Frames of an id no DBC defines (0x3AB), at `rate_hz`.
    UnknownId { rate_hz: f64 },
    /// Controller error frames (RX warning), at `rate_hz`.
    ErrorFrames { rate_hz: f64 },
    /// Nothing at all is sent.
    Silence,
}

/// The `--fault` syntax, for `--help`.
pub const FAULT_HELP: &str = "\
Faults (--fault KIND[:key=value,...]); every fault takes start=S and end=S (launcher seconds, default 0 and forever),
or firing=N: only from the N-th charge command to the next (a campaign's N-th trial).
  leak:rate=0.5            cylinder leak, charge fraction lost per second
  friction:n=300           extra friction on the upper slider, N
  efficiency:factor=0.8    piston efficiency multiplied by factor
  cable-slip:rate=0.2      drive cable slips through its clamp, m/s
  encoder-dropout:which=upper|lower   the encoder goes silent
  encoder-stuck:which=upper|lower     the encoder repeats its last value
  pressure-bias:pa=20000   the pressure sensor reads high by pa
  counter-skip:every=50    every N-th sensor frame skips a counter value
  wrong-length:rate=100    frames of 0x110 with 3 bytes, per second
  unknown-id:rate=100      frames of id 0x3AB, per second
  error-frames:rate=10     controller error frames, per second
  silence                  nothing is sent";

impl FromStr for Fault {
    type Err = String;
    fn from_str(spec: &str) -> Result<Self, String> {
        let (kind, args) = spec.split_once(':').unwrap_or((spec, ""));
        let mut params = std::collections::BTreeMap::new();
        for kv in args.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("fault `{spec}`: `{kv}` is not key=value"))?;
            params.insert(k.trim().to_string(), v.trim().to_string());
        }
        let firing = match params.remove("firing") {
            None => None,
            Some(v) => Some(
                v.parse::<u32>()
                    .ok()
                    .filter(|&n| n >= 1)
                    .ok_or_else(|| format!("fault `{spec}`: firing={v} is not a firing number (1, 2, …)"))?,
            ),
        };
        let mut take_num = |key: &str, default: Option<f64>| -> Result<f64, String> {
            match params.remove(key) {
                Some(v) => v
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("fault `{spec}`: {key}={v} is not a number")),
                None => default.ok_or_else(|| format!("fault `{spec}`: needs {key}=...")),
            }
        };
        let start_s = take_num("start", Some(if firing.is_some() { f64::INFINITY } else { 0.0 }))?;
        let end_s = take_num("end", Some(f64::INFINITY))?;
        let positive = |x: f64, what: &str| {
            if x > 0.0 {
                Ok(x)
            } else {
                Err(format!("fault `{spec}`: {what} must be > 0"))
            }
        };
        let kind = match kind {
            "leak" => FaultKind::Leak {
                rate_per_s: positive(take_num("rate", None)?, "rate")?,
            },
            "friction" => FaultKind::Friction {
                extra_n: positive(take_num("n", None)?, "n")?,
            },
            "efficiency" => {
                let f = take_num("factor", None)?;
                if !(0.0..=1.0).contains(&f) {
                    return Err(format!("fault `{spec}`: factor must be in [0, 1]"));
                }
                FaultKind::Efficiency { factor: f }
            }
            "cable-slip" => FaultKind::CableSlip {
                rate_mps: positive(take_num("rate", None)?, "rate")?,
            },
            "encoder-dropout" | "encoder-stuck" => {
                let upper = match params.remove("which").as_deref() {
                    Some("upper") | None => true,
                    Some("lower") => false,
                    Some(w) => return Err(format!("fault `{spec}`: which={w}: upper or lower")),
                };
                if kind == "encoder-dropout" {
                    FaultKind::EncoderDropout { upper }
                } else {
                    FaultKind::EncoderStuck { upper }
                }
            }
            "pressure-bias" => FaultKind::PressureBias {
                bias_pa: take_num("pa", None)?,
            },
            "counter-skip" => FaultKind::CounterSkip {
                every: positive(take_num("every", None)?, "every")?.round() as u32,
            },
            "wrong-length" => FaultKind::WrongLength {
                rate_hz: positive(take_num("rate", None)?, "rate")?,
            },
            "unknown-id" => FaultKind::UnknownId {
                rate_hz: positive(take_num("rate", None)?, "rate")?,
            },
            "error-frames" => FaultKind::ErrorFrames {
                rate_hz: positive(take_num("rate", None)?, "rate")?,
            },
            "silence" => FaultKind::Silence,
            other => return Err(format!("unknown fault `{other}`; kinds:\n{FAULT_HELP}")),
        };
        if let Some(k) = params.keys().next() {
            return Err(format!("fault `{spec}`: unknown parameter `{k}`"));
        }
        if firing.is_some() && (start_s.is_finite() || end_s.is_finite()) {
            return Err(format!("fault `{spec}`: firing=N and start/end exclude each other"));
        }
        if firing.is_none() && end_s <= start_s {
            return Err(format!("fault `{spec}`: end must be after start"));
        }
        Ok(Fault {
            kind,
            start_s,
            end_s,
            firing,
        })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.firing {
            Some(n) => write!(f, "{:?} in firing {n}", self.kind),
            None => write!(f, "{:?} in [{}, {}) s", self.kind, self.start_s, self.end_s),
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

/// Sensor messages in a fixed order.
const SENSORS: [u32; 6] = ids::LAUNCHER_PERIODIC;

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
    layouts: Vec<MessageLayout>,
    period_ns: Vec<u64>,
    next_due_ns: Vec<u64>,
    counters: Vec<u8>,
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
    pub fn new(launcher: &Launcher, plant_step_s: f64, codec: &Codec, opts: LauncherOptions) -> Self {
        let layouts: Vec<MessageLayout> = SENSORS
            .iter()
            .map(|id| codec.message(*id).expect("launcher DBC message").clone())
            .collect();
        let period_ns: Vec<u64> = layouts
            .iter()
            .map(|m| m.cycle_time_ms.unwrap_or(10).max(1) as u64 * 1_000_000)
            .collect();
        let n = layouts.len();
        VirtualLauncher {
            target_pa: launcher.cylinder.inflation_pressure_pa,
            launcher: launcher.clone(),
            step_s: plant_step_s,
            permit: PermitWatch::new((opts.permit_timeout_s * 1e9) as u64),
            rng: opts.seed.max(1),
            opts,
            layouts,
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
        SENSORS.iter().copied().zip(self.frames_sent.iter().copied()).collect()
    }

    fn set_state(&mut self, s: LauncherState, t_ns: u64) {
        if s != self.state {
            self.before = (self.state, self.released);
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
            ids::BENCH_PERMIT => {
                self.permit.on_frame(t_ns, f);
            }
            ids::FIRE_COMMAND => {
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
                    (Command::Fire, LauncherState::Armed) if self.permit.permitted(t_ns) => self.fire(t_ns),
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
                let rate = self.target_pa / self.opts.charge_time_s.max(1e-3);
                self.pressure_pa = (rate * since).min(self.target_pa);
                if self.pressure_pa >= self.target_pa {
                    self.set_state(LauncherState::Armed, t_ns);
                }
            }
            LauncherState::Armed => {
                // A leak drains the armed cylinder too.
                self.pressure_pa = (self.target_pa + self.launcher.cylinder.atmospheric_pressure_pa)
                    * self.disturbance(t_s).charge_fraction
                    - self.launcher.cylinder.atmospheric_pressure_pa;
                if self.opts.auto_fire_s.is_some_and(|a| t_s >= a) && self.releases.is_empty() {
                    self.fire(t_ns);
                }
            }
            LauncherState::Firing => {
                let d = self.disturbance(t_s);
                let step = self.step_s;
                let mut ended = None;
                if self.prev_sample.0 != 0 {
                    self.trace.push(self.prev_sample);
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
        for i in 0..SENSORS.len() {
            // Catch up on missed periods (a late tick sends the frames it owes, so the rate holds
            // on average), but after 100 ms behind give up the backlog instead of flooding.
            if t_ns > self.next_due_ns[i] + 100_000_000 {
                let resumed = t_ns - t_ns % self.period_ns[i];
                // Those samples are lost, as on a real sensor: the counter says so.
                let skipped = (resumed - self.next_due_ns[i]) / self.period_ns[i];
                self.counters[i] = ((self.counters[i] as u64 + skipped) % 16) as u8;
                self.next_due_ns[i] = resumed;
            }
            loop {
                // A state change sends LAUNCHER_STATE at once and restarts its period there,
                // after the periodic frames owed from before it (a late tick owes both).
                if i == 0 {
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
                let sample = self.sample_at(due, t_ns);
                if let Some(values) = self.sensor_values(i, t_s, due, &sample) {
                    let c = &mut self.counters[i];
                    *c = (*c + 1) % 16;
                    if skip_every.is_some_and(|n| n > 0 && (self.frames_sent[i] + 1) % n as u64 == 0) {
                        *c = (*c + 1) % 16;
                    }
                    let mut v = values;
                    *v.last_mut().expect("counter is the last signal") = self.counters[i] as f64;
                    let m = &self.layouts[i];
                    let data = m.encode(&v);
                    let frame = Frame::data(m.id, &data[..m.len as usize]).expect("classic frame");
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

    /// Physical values (counter last, filled in by the caller), or None when the sensor is silent.
    fn sensor_values(&mut self, i: usize, t_s: f64, due_ns: u64, sample: &Sample) -> Option<Vec<f64>> {
        let id = SENSORS[i];
        let active: Vec<FaultKind> = self.active(t_s).copied().collect();
        let s = *sample;
        Some(match id {
            ids::LAUNCHER_STATE => {
                let (state, released) = self.state_at(due_ns);
                vec![
                    state as u8 as f64,
                    (!matches!(state, LauncherState::Firing | LauncherState::Stopped)) as u8 as f64,
                    released as u8 as f64,
                    0.0,
                ]
            }
            ids::CYL_PRESSURE => {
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
                let p = if self.state_at(due_ns).0 == LauncherState::Firing {
                    s.pressure_pa
                } else {
                    self.pressure_pa
                };
                let p = p + bias + self.opts.noise.pressure_pa * self.gauss();
                vec![p, self.opts.air_temp_c + 5.0, 0.0]
            }
            ids::AMBIENT => vec![
                self.launcher.cylinder.atmospheric_pressure_pa,
                self.opts.air_temp_c,
                0.0,
            ],
            ids::UPPER_ENCODER | ids::LOWER_ENCODER => {
                let upper = id == ids::UPPER_ENCODER;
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
                vec![self.last_positions[slot], 0.0]
            }
            ids::UAV_ACCEL => {
                // The IMU rides the UAV: after release it reads nothing along the rail.
                let a = if self.state == LauncherState::Firing {
                    s.upper_a_mps2
                } else {
                    0.0
                };
                vec![a + self.opts.noise.accel_mps2 * self.gauss(), 0.0]
            }
            _ => unreachable!("SENSORS lists the ids"),
        })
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
                    0 => Frame::data(ids::UPPER_ENCODER, &[0xDE, 0xAD, 0x00]).expect("3 bytes"),
                    1 => Frame::data(0x3AB, &[0x55; 8]).expect("8 bytes"),
                    _ => Frame {
                        id: class::CONTROLLER,
                        extended: false,
                        kind: FrameKind::Error,
                        len: 8,
                        data: [0, controller::RX_WARNING, 0, 0, 0, 0, 0, 97],
                    },
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config;

    fn run(opts: LauncherOptions, until_s: f64) -> (VirtualLauncher, Vec<(u64, Frame)>) {
        let c = config::reference();
        let codec = crate::protocol::codec().clone();
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &codec, opts);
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
        let codec = crate::protocol::codec().clone();
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &codec, opts());
        let (mut late, mut out) = (Vec::new(), Vec::new());
        for ms in (0..=1000u64).filter(|ms| !(790..830).contains(ms)) {
            vl.tick(ms * 1_000_000, &mut out);
            late.append(&mut out);
        }
        let punctual: Vec<Frame> = punctual.into_iter().map(|(_, f)| f).collect();
        // The same frames, in the same order: the state frame saying the firing is over comes
        // between the encoder samples before and after the release, not before the whole burst.
        let ids = |v: &[Frame]| v.iter().map(|f| f.id).collect::<Vec<_>>();
        assert_eq!(ids(&late), ids(&punctual), "the same frames in the same order");
        let first = |f: &Frame| {
            let mut v = [0.0; 8];
            codec.message(f.id).unwrap().decode_into(f.payload(), &mut v).unwrap();
            v[0]
        };
        for (k, (a, b)) in late.iter().zip(&punctual).enumerate() {
            if a.id == 0x110 || a.id == 0x101 {
                let (va, vb) = (first(a), first(b));
                // Sampled from the plant's steps: within an encoder count (0.01 mm) or 1 Pa
                // (the punctual run samples between steps, the late one from them).
                let tol = if a.id == 0x110 { 1.5e-5 } else { 1.0 };
                assert!((va - vb).abs() <= tol, "0x{:X} #{k}: {va} vs {vb}", a.id);
            } else if a.id == 0x100 {
                assert_eq!(a.data, b.data, "state frames");
            }
        }
    }

    #[test]
    fn fires_on_command_only_with_a_valid_permit() {
        let c = config::reference();
        let codec = crate::protocol::codec().clone();
        let mut vl = VirtualLauncher::new(&c.launcher, c.solver.plant_step_s, &codec, LauncherOptions::default());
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
    fn fault_specs_parse_and_refuse_nonsense() {
        let f: Fault = "leak:rate=0.5,start=0.7,end=1.2".parse().unwrap();
        assert_eq!(
            f,
            Fault {
                kind: FaultKind::Leak { rate_per_s: 0.5 },
                start_s: 0.7,
                end_s: 1.2,
                firing: None,
            }
        );
        let f: Fault = "friction:n=400,firing=2".parse().unwrap();
        assert_eq!(f.firing, Some(2));
        assert!("friction:n=400,firing=2,start=1".parse::<Fault>().is_err());
        assert!("friction:n=400,firing=0".parse::<Fault>().is_err());
        assert!("encoder-stuck:which=lower".parse::<Fault>().is_ok());
        assert!("silence".parse::<Fault>().is_ok());
        for bad in [
            "leak",
            "leak:rate=-1",
            "nope",
            "leak:rate=1,colour=red",
            "friction:n=10,start=2,end=1",
            "encoder-dropout:which=middle",
        ] {
            assert!(bad.parse::<Fault>().is_err(), "{bad}");
        }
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
