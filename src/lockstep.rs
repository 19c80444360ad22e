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
            for f in self.out.drain(..) {
                self.bench
                    .on_frame(&TimedFrame { t_ns: t, frame: f }, &mut self.records, &mut self.pending);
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
