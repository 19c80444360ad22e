//! The live loop (a shell): frames from a source into the bench core, its status and permit
//! frames back onto the bus, its records into the recorder. Also the demo: the virtual launcher,
//! an operator and the bench on one in-process bus.

use crate::bench::{Bench, BenchCounts, Record, TrialSummary};
use crate::campaign::{Campaign, Operator, SessionCounters};
use crate::can::{Frame, TimedFrame};
use crate::config::BenchConfig;
use crate::launcher::{Fault, LauncherOptions, VirtualLauncher};
use crate::protocol::{FireCommand, LauncherState};
use crate::shell::liveview::LiveView;
use crate::shell::memory::MemoryBus;
use crate::shell::recorder::{Recorder, SessionStats};
use crate::shell::sim;
use crate::shell::transport::{FrameSink, FrameSource, TransportError};
use std::future::Future;
use std::time::{Duration, Instant};

/// When the live loop stops by itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct Limits {
    pub duration: Option<Duration>,
    pub trials: Option<usize>,
}

/// What a run did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RunSummary {
    pub trials: Vec<TrialSummary>,
    pub frames_received: u64,
    pub frames_dropped: u64,
    pub recorder_dropped: u64,
    /// Frames the interface dropped below the socket during the run (its own counters; 0 where
    /// it has none, as on the in-process bus). Set by the shell that knows the interface.
    pub interface_dropped: u64,
    pub counts: BenchCounts,
}

/// Drives a live loop besides the bus (a campaign): called after every bench tick.
pub trait Controller {
    /// Frames pushed to `send` go on the bus (and into the recording); false stops the loop.
    fn on_tick(
        &mut self,
        now_ns: u64,
        bench: &mut Bench,
        session: SessionCounters,
        records: &mut Vec<Record>,
        send: &mut Vec<Frame>,
    ) -> bool;
}

/// A campaign and its operator, as a [`Controller`].
pub struct CampaignControl<'a> {
    pub campaign: &'a mut Campaign,
    pub operator: &'a mut dyn Operator,
}

impl Controller for CampaignControl<'_> {
    fn on_tick(
        &mut self,
        now_ns: u64,
        bench: &mut Bench,
        session: SessionCounters,
        records: &mut Vec<Record>,
        send: &mut Vec<Frame>,
    ) -> bool {
        self.campaign.step(now_ns, bench, session, self.operator, records, send)
    }
}

enum Ev {
    Frame(Option<TimedFrame>),
    Tick,
    Stop,
}

/// Runs the bench on `sock` until `stop`, the limits, or the source ends.
#[allow(clippy::too_many_arguments)]
pub async fn run_bench<S: FrameSource + FrameSink>(
    sock: &mut S,
    bench: &mut Bench,
    recorder: Option<&Recorder>,
    clock: &(dyn Fn() -> u64 + Sync),
    limits: Limits,
    stop: impl Future<Output = ()>,
    mut on_live: impl FnMut(&Bench),
    mut controller: Option<&mut dyn Controller>,
    view: Option<&LiveView>,
) -> Result<RunSummary, TransportError> {
    let started = Instant::now();
    let mut records: Vec<Record> = Vec::with_capacity(256);
    let mut send: Vec<Frame> = Vec::with_capacity(8);
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_stats = Instant::now();
    let mut last_live = Instant::now();
    let mut break_after = false;
    tokio::pin!(stop);
    loop {
        let ev = tokio::select! {
            r = sock.recv() => Ev::Frame(r?),
            _ = tick.tick() => Ev::Tick,
            _ = &mut stop => Ev::Stop,
        };
        // Why the session ends here, if it does: the source closed, or a stop or a limit.
        let mut end = None;
        match ev {
            Ev::Frame(None) => end = Some(false),
            Ev::Stop => end = Some(true),
            Ev::Frame(Some(f)) => {
                bench.on_frame(&f, &mut records, &mut send);
                // Take what else is queued before waiting again.
                take_queued(sock, bench, 256, &mut records, &mut send)?;
            }
            Ev::Tick => {
                // Frames already queued came before this tick: take them first, or a bench that
                // was itself descheduled would judge the sensors silent on stale knowledge.
                take_queued(sock, bench, 4096, &mut records, &mut send)?;
                let now = clock();
                bench.tick(now, &mut records, &mut send);
                if let Some(c) = controller.as_deref_mut() {
                    let session = SessionCounters {
                        kernel_dropped: sock.stats().dropped,
                        recorder_dropped: recorder.map_or(0, |r| r.dropped()),
                    };
                    if !c.on_tick(now, bench, session, &mut records, &mut send) {
                        break_after = true;
                    }
                }
                if bench.trials().len() >= limits.trials.unwrap_or(usize::MAX) && !bench.in_trial() {
                    end = Some(true);
                }
                if limits.duration.is_some_and(|d| started.elapsed() >= d) {
                    end = Some(true);
                }
            }
        }
        if end == Some(true) {
            // What the kernel had received before the stop belongs to the session, though the
            // bench was behind: take it (a stop during a flood otherwise leaves frames unread).
            take_until(sock, bench, clock(), &mut records, &mut send)?;
        }
        for f in send.drain(..) {
            sock.send(&f).await?;
            records.push(Record::Sent(TimedFrame {
                t_ns: clock(),
                frame: f,
            }));
        }
        if let Some(v) = view {
            records.iter().for_each(|rec| v.push(rec));
        }
        match recorder {
            Some(r) => records.drain(..).for_each(|rec| r.push(rec)),
            None => records.clear(),
        }
        if last_live.elapsed() >= Duration::from_millis(100) {
            last_live = Instant::now();
            on_live(bench);
        }
        if break_after || end.is_some() {
            break;
        }
        if let Some(r) = recorder {
            if last_stats.elapsed() >= Duration::from_secs(1) {
                last_stats = Instant::now();
                let s = sock.stats();
                r.stats(SessionStats {
                    frames_received: s.received,
                    frames_dropped: s.dropped,
                    ..Default::default()
                });
            }
        }
    }
    let s = sock.stats();
    Ok(RunSummary {
        trials: bench.trials().to_vec(),
        frames_received: s.received,
        frames_dropped: s.dropped,
        recorder_dropped: recorder.map_or(0, |r| r.dropped()),
        interface_dropped: 0,
        counts: bench.counts(),
    })
}

/// The demo's plan: firings, and the fault of the second one.
#[derive(Debug, Clone)]
pub struct DemoPlan {
    pub firings: usize,
    /// Fault active from the second firing on (launcher time), e.g. a leak.
    pub fault: Option<String>,
    /// Earliest launcher time of the second firing.
    pub second_fire_s: f64,
}

impl Default for DemoPlan {
    fn default() -> Self {
        DemoPlan {
            firings: 2,
            fault: Some("leak:rate=1.5,start=3.0".into()),
            second_fire_s: 3.0,
        }
    }
}

/// The whole pipeline in one process: virtual launcher (plant), operator, bench (twin).
pub async fn demo(
    cfg: &BenchConfig,
    recorder: Option<&Recorder>,
    view: Option<&LiveView>,
    plan: DemoPlan,
) -> Result<(RunSummary, VirtualOutcome), TransportError> {
    let bus = MemoryBus::new();
    let clock_bus = bus.clone();
    let clock = move || clock_bus.now_ns();
    let codec = crate::protocol::codec().clone();
    let mut faults: Vec<Fault> = Vec::new();
    if let Some(f) = &plan.fault {
        faults.push(f.parse().map_err(|e: String| TransportError::Io {
            iface: "demo".into(),
            context: "fault",
            source: std::io::Error::other(e),
        })?);
    }
    let opts = LauncherOptions {
        faults,
        ..LauncherOptions::default()
    };
    let launcher = VirtualOnBus::spawn(&bus, cfg, opts);
    // The operator: charge, fire when armed, again after the launcher is back to idle.
    let mut op = bus.socket(4096);
    let target = cfg.launcher.cylinder.inflation_pressure_pa;
    let firings = plan.firings;
    let second_fire_s = plan.second_fire_s;
    let operator = tokio::spawn(async move {
        let start = Instant::now();
        let mut fired = 0usize;
        let mut last_state = None;
        op.send(&FireCommand::charge(target, 0.0).to_frame()).await?;
        let mut charged = true;
        while fired < firings {
            let Some(f) = op.recv().await? else { break };
            let Some(state) = LauncherState::from_frame(&f.frame).map(Some) else {
                continue;
            };
            if state == last_state {
                continue;
            }
            last_state = state;
            match state {
                Some(LauncherState::Armed) => {
                    // Permits arrive every 10 ms; give the launcher a few.
                    tokio::time::sleep(Duration::from_millis(40)).await;
                    op.send(&FireCommand::fire().to_frame()).await?;
                    fired += 1;
                    charged = false;
                }
                Some(LauncherState::Idle) if fired > 0 && !charged && fired < firings => {
                    let wait = second_fire_s - start.elapsed().as_secs_f64() - 0.6;
                    if wait > 0.0 {
                        tokio::time::sleep(Duration::from_secs_f64(wait)).await;
                    }
                    op.send(&FireCommand::charge(target, 0.0).to_frame()).await?;
                    charged = true;
                }
                _ => {}
            }
        }
        Ok::<usize, TransportError>(fired)
    });
    let mut bench_sock = bus.socket(1 << 16);
    let mut bench = Bench::new(cfg.clone(), codec, None);
    let limits = Limits {
        trials: Some(plan.firings),
        duration: Some(Duration::from_secs(30)),
    };
    let summary = run_bench(
        &mut bench_sock,
        &mut bench,
        recorder,
        &clock,
        limits,
        std::future::pending(),
        |_| {},
        None,
        view,
    )
    .await?;
    // The operator may still wait for a state frame that will not come.
    operator.abort();
    let _ = operator.await;
    let launcher = launcher.stop().await?;
    Ok((summary, launcher))
}

/// Feeds the bench up to `max` frames already queued on `sock`, without waiting.
fn take_queued<S: FrameSource>(
    sock: &mut S,
    bench: &mut Bench,
    max: usize,
    records: &mut Vec<Record>,
    send: &mut Vec<Frame>,
) -> Result<(), TransportError> {
    for _ in 0..max {
        match sock.try_recv()? {
            Some(f) => bench.on_frame(&f, records, send),
            None => break,
        }
    }
    Ok(())
}

/// Takes the frames queued with kernel timestamps up to `until_ns` (and the first one after),
/// for at most 2 s: on a live bus the queue never empties.
fn take_until<S: FrameSource>(
    sock: &mut S,
    bench: &mut Bench,
    until_ns: u64,
    records: &mut Vec<Record>,
    send: &mut Vec<Frame>,
) -> Result<(), TransportError> {
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut n = 0u64;
    while let Some(f) = sock.try_recv()? {
        bench.on_frame(&f, records, send);
        n += 1;
        if f.t_ns > until_ns || (n % 1024 == 0 && Instant::now() >= deadline) {
            break;
        }
    }
    Ok(())
}

/// The virtual launcher in real time on an in-process bus, on a thread of its own (as separate
/// hardware would be): sharing the bench's runtime, it would wait whenever the bench's worker
/// is busy, and its frames would come late and in bursts.
pub struct VirtualOnBus {
    done: tokio::sync::watch::Sender<bool>,
    thread: std::thread::JoinHandle<VirtualOutcome>,
}

/// What the virtual launcher did: its releases (ground truth), and where this machine did not
/// run it for a while (its sensors were silent then: a `sensor_stale` flag there is the
/// machine's, not the bench's), on the bus's clock like the bench's records.
#[derive(Debug, Clone, Default)]
pub struct VirtualOutcome {
    pub releases: Vec<crate::launcher::Release>,
    pub stalls: Vec<sim::Stall>,
}

impl VirtualOutcome {
    /// Whether `flag` is this machine's doing rather than the launcher's: a sensor silence
    /// that began inside one of the stretches where the launcher's loop did not run (or within
    /// the 2 ms before it noticed).
    pub fn explains(&self, flag: &crate::bench::Flag) -> bool {
        flag.kind == "sensor_stale"
            && self
                .stalls
                .iter()
                .any(|s| s.from_ns <= flag.t_ns && flag.t_ns <= s.to_ns + sim::STALL_NS)
    }
}

impl VirtualOnBus {
    pub fn spawn(bus: &MemoryBus, cfg: &BenchConfig, opts: LauncherOptions) -> Self {
        let codec = crate::protocol::codec().clone();
        let mut sock = bus.socket(4096);
        let clock = bus.clone();
        let mut vl = VirtualLauncher::new(&cfg.launcher, cfg.solver.plant_step_s, &codec, opts);
        let (done, mut rx) = tokio::sync::watch::channel(false);
        let thread = std::thread::Builder::new()
            .name("virtual-launcher".into())
            .spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .expect("a runtime for the virtual launcher");
                // The launcher's own clock starts here; the bus's started earlier.
                let started_ns = clock.now_ns();
                let run = rt.block_on(async {
                    let stop = async move {
                        let _ = rx.wait_for(|d| *d).await;
                    };
                    sim::drive(&mut vl, &mut sock, None, stop).await.unwrap_or_default()
                });
                VirtualOutcome {
                    releases: vl.releases().to_vec(),
                    stalls: run
                        .stalls
                        .iter()
                        .map(|s| sim::Stall {
                            from_ns: s.from_ns + started_ns,
                            to_ns: s.to_ns + started_ns,
                        })
                        .collect(),
                }
            })
            .expect("spawning the virtual launcher thread");
        VirtualOnBus { done, thread }
    }

    /// Stops it; returns what it did.
    pub async fn stop(self) -> Result<VirtualOutcome, TransportError> {
        let _ = self.done.send(true);
        let thread = self.thread;
        tokio::task::spawn_blocking(move || thread.join())
            .await
            .ok()
            .and_then(Result::ok)
            .ok_or_else(|| TransportError::Io {
                iface: "memory".into(),
                context: "virtual launcher thread",
                source: std::io::Error::other("the virtual launcher thread panicked"),
            })
    }
}

/// A campaign on the in-process bus against the virtual launcher, in real time.
pub async fn campaign_on_virtual_launcher(
    cfg: &BenchConfig,
    campaign: &mut Campaign,
    faults: Vec<Fault>,
    recorder: Option<&Recorder>,
) -> Result<(RunSummary, VirtualOutcome), TransportError> {
    let bus = MemoryBus::new();
    let clock_bus = bus.clone();
    let clock = move || clock_bus.now_ns();
    let opts = LauncherOptions {
        faults,
        charge_time_s: campaign.plan.charge_time_s,
        ..LauncherOptions::default()
    };
    let launcher = VirtualOnBus::spawn(&bus, cfg, opts);
    let mut sock = bus.socket(1 << 16);
    let mut bench = Bench::new(cfg.clone(), crate::protocol::codec().clone(), None);
    let mut ctl = CampaignControl {
        campaign,
        operator: &mut crate::campaign::Unattended,
    };
    let summary = run_bench(
        &mut sock,
        &mut bench,
        recorder,
        &clock,
        Limits::default(),
        std::future::pending(),
        |_| {},
        Some(&mut ctl),
        None,
    )
    .await?;
    let launcher = launcher.stop().await?;
    Ok((summary, launcher))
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
    t_ns: u64,
    pending: Vec<Frame>,
    out: Vec<Frame>,
    launcher_inbox: Vec<Frame>,
}

impl Lockstep {
    pub fn new(cfg: &BenchConfig, opts: LauncherOptions) -> Self {
        let codec = crate::protocol::codec().clone();
        Lockstep {
            launcher: VirtualLauncher::new(&cfg.launcher, cfg.solver.plant_step_s, &codec, opts),
            bench: Bench::new(cfg.clone(), codec, None),
            records: Vec::new(),
            launcher_frames: 0,
            launcher_stalls: Vec::new(),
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
            if !go_on {
                return true;
            }
        }
        false
    }
}
