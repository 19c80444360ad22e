//! Launcher and bench in lock step, on simulated time (pure): no clock, no thread, no socket.
//! The fault tests, the acceptance tests and the benchmarks run whole sessions on it.

use crate::bench::{Bench, Record};
use crate::campaign::{Controller, SessionCounters};
use crate::can::{Frame, TimedFrame};
use crate::config::BenchConfig;
use crate::launcher::{LauncherOptions, VirtualLauncher};

/// See [`Lockstep::bus`].
pub type BusFilter = Box<dyn FnMut(u64, &mut Vec<Frame>)>;

/// See [`Lockstep::keep`].
pub type RecordFilter = Box<dyn FnMut(&Record) -> bool>;
/// See [`Lockstep::delivery`]: when a frame put on the bus at a tick is stamped by the bench's
/// interface (never before the tick).
pub type Delivery = Box<dyn FnMut(u64, &Frame) -> u64>;

/// A USB CAN adapter's timing: it collects the frames it hears and hands them to the host in
/// one batch per USB frame (`batch_ns`, 1 ms at full speed) on its own crystal (`ppm` off the
/// bus's, starting at `phase_ns`); the host stamps a batch on arrival, so every frame in it has
/// the same timestamp, up to a batch late. Now and then (`hold`, a probability) the host takes
/// a batch one USB frame late, with the next one.
#[derive(Debug, Clone)]
pub struct UsbAdapter {
    pub batch_ns: u64,
    pub phase_ns: u64,
    pub ppm: f64,
    pub hold: f64,
    rng: u64,
    /// The last stamp given (a held batch is not stamped before it).
    last_ns: u64,
}

impl UsbAdapter {
    pub fn new(seed: u64) -> Self {
        UsbAdapter {
            batch_ns: 1_000_000,
            phase_ns: 370_000,
            ppm: 150.0,
            hold: 0.05,
            rng: seed.max(1),
            last_ns: 0,
        }
    }

    /// The stamp of a frame put on the bus at `t_ns`.
    pub fn arrival(&mut self, t_ns: u64) -> u64 {
        let batch = self.batch_ns as f64 * (1.0 + self.ppm * 1e-6);
        let k = ((t_ns as f64 - self.phase_ns as f64) / batch).ceil().max(0.0);
        let mut at = (self.phase_ns as f64 + k * batch) as u64;
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        if ((self.rng >> 11) as f64 / (1u64 << 53) as f64) < self.hold {
            at += batch as u64;
        }
        self.last_ns = self.last_ns.max(at).max(t_ns);
        self.last_ns
    }

    /// As a [`Delivery`] for [`Lockstep::delivery`].
    pub fn delivery(mut self) -> Delivery {
        Box::new(move |t, _| self.arrival(t))
    }
}

/// The emulated machine's bursts: stretches of `min_ms..=max_ms` (2–60 ms in the VM) in which
/// the virtual launcher's loop does not run, `n` of them at random in `[from_ns, to_ns)`,
/// apart, for [`Lockstep::launcher_stalls`]. Their lengths are skewed short as the VM's are
/// (most of a few ms, now and then a long one): `min + (max − min)·u³`.
pub fn emulator_bursts(seed: u64, n: usize, from_ns: u64, to_ns: u64, min_ms: u64, max_ms: u64) -> Vec<(u64, u64)> {
    let mut rng = seed.max(1);
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut stalls: Vec<(u64, u64)> = Vec::new();
    let span_ms = (to_ns.saturating_sub(from_ns) / 1_000_000).max(1);
    for _ in 0..n * 20 {
        if stalls.len() >= n {
            break;
        }
        let from = from_ns + (next() % span_ms) * 1_000_000;
        let u = (next() >> 11) as f64 / (1u64 << 53) as f64;
        let len = (min_ms as f64 + (max_ms.saturating_sub(min_ms)) as f64 * u * u * u).round() as u64 * 1_000_000;
        let to = from + len;
        // Apart by at least 5 ms: one stall, not two run together.
        if stalls.iter().all(|&(a, b)| to + 5_000_000 < a || b + 5_000_000 < from) {
            stalls.push((from, to));
        }
    }
    stalls.sort_unstable();
    stalls
}

/// A session in lock step, without a clock: the virtual launcher and the bench exchange frames
/// every millisecond of simulated time. Deterministic; the fault tests and benchmarks use it.
pub struct Lockstep {
    pub launcher: VirtualLauncher,
    pub bench: Bench,
    pub records: Vec<Record>,
    /// Frames the launcher put on the bus.
    pub launcher_frames: u64,
    /// Stretches `[from, to)` of simulated time in which the launcher's loop does not run (a
    /// sender descheduled by its machine): it owes those frames at its next tick, stamped then,
    /// and reads what the bench sent it only then. The bench runs on.
    pub launcher_stalls: Vec<(u64, u64)>,
    /// What the bus does to the launcher's frames on their way to the bench, every millisecond
    /// (the time, that tick's frames): a test may drop, duplicate, hold back or reorder them.
    pub bus: Option<BusFilter>,
    /// Which records to keep, asked of each at the end of its millisecond (None: all). A caller
    /// that needs only a few (a Monte-Carlo run: the flags and the trial) keeps the rest out of
    /// memory; the filter may also read what it drops.
    pub keep: Option<RecordFilter>,
    /// When each frame reaches the bench (its stamp), e.g. a [`UsbAdapter`]; None: at the tick
    /// it was sent. Frames are handed over in the order of their stamps.
    pub delivery: Option<Delivery>,
    in_flight: Vec<TimedFrame>,
    t_ns: u64,
    pending: Vec<Frame>,
    out: Vec<Frame>,
    launcher_inbox: Vec<Frame>,
}

impl Lockstep {
    pub fn new(cfg: &BenchConfig, opts: LauncherOptions) -> Self {
        Self::with_plant(cfg, cfg, opts)
    }

    /// The bench judges with `cfg`'s twin while the virtual launcher's plant is `plant`'s
    /// launcher: a unit that is not exactly its twin (other efficiency, friction, masses). The
    /// bus and the solver are `cfg`'s.
    pub fn with_plant(cfg: &BenchConfig, plant: &BenchConfig, opts: LauncherOptions) -> Self {
        Lockstep {
            launcher: VirtualLauncher::new(&plant.launcher, cfg.solver.plant_step_s, &cfg.bus, opts),
            bench: Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None),
            records: Vec::new(),
            launcher_frames: 0,
            launcher_stalls: Vec::new(),
            bus: None,
            keep: None,
            delivery: None,
            in_flight: Vec::new(),
            t_ns: 0,
            pending: Vec::new(),
            out: Vec::new(),
            launcher_inbox: Vec::new(),
        }
    }

    pub fn t_ns(&self) -> u64 {
        self.t_ns
    }

    /// An operator's frame (e.g. a FIRE_COMMAND) to the launcher now.
    pub fn command(&mut self, f: Frame) {
        self.launcher.handle(self.t_ns, &f);
    }

    /// Runs until `until_ns` of simulated time.
    pub fn run_until(&mut self, until_ns: u64) {
        self.run(until_ns, None);
    }

    /// Runs `controller` (a campaign) until it stops or `until_ns`; true if it stopped by itself.
    pub fn run_controlled(&mut self, controller: &mut dyn Controller, until_ns: u64) -> bool {
        self.run(until_ns, Some(controller))
    }

    fn run(&mut self, until_ns: u64, mut controller: Option<&mut dyn Controller>) -> bool {
        while self.t_ns < until_ns {
            self.t_ns += 1_000_000;
            let t = self.t_ns;
            let stalled = self.launcher_stalls.iter().any(|&(from, to)| from <= t && t < to);
            if !stalled {
                for f in self.launcher_inbox.drain(..) {
                    self.launcher.handle(t, &f);
                }
                self.launcher.tick(t, &mut self.out);
            }
            self.launcher_frames += self.out.len() as u64;
            if let Some(bus) = self.bus.as_mut() {
                bus(t, &mut self.out);
            }
            match self.delivery.as_mut() {
                None => {
                    for f in self.out.drain(..) {
                        self.bench
                            .on_frame(&TimedFrame { t_ns: t, frame: f }, &mut self.records, &mut self.pending);
                    }
                }
                Some(d) => {
                    for f in self.out.drain(..) {
                        let at = d(t, &f).max(t);
                        self.in_flight.push(TimedFrame { t_ns: at, frame: f });
                    }
                    // Stable: frames stamped alike keep the order they were sent in.
                    self.in_flight.sort_by_key(|tf| tf.t_ns);
                    let due = self.in_flight.partition_point(|tf| tf.t_ns <= t);
                    for tf in self.in_flight.drain(..due) {
                        self.bench.on_frame(&tf, &mut self.records, &mut self.pending);
                    }
                }
            }
            self.bench.tick(t, &mut self.records, &mut self.pending);
            let go_on = match controller.as_deref_mut() {
                Some(c) => c.on_tick(
                    t,
                    &mut self.bench,
                    SessionCounters::default(),
                    &mut self.records,
                    &mut self.pending,
                ),
                None => true,
            };
            for f in self.pending.drain(..) {
                if stalled {
                    self.launcher_inbox.push(f);
                } else {
                    self.launcher.handle(t, &f);
                }
                self.records.push(Record::Sent(TimedFrame { t_ns: t, frame: f }));
            }
            if let Some(keep) = self.keep.as_mut() {
                self.records.retain(|r| keep(r));
            }
            if !go_on {
                return true;
            }
        }
        false
    }
}
