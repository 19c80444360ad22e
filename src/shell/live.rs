//! The live loop (a shell): frames from a source into the bench core, its status and permit
//! frames back onto the bus, its records into the recorder and the live view, a controller (a
//! campaign) beside it.

use crate::bench::record::{LatencyReport, LauncherStall};
use crate::bench::{Bench, BenchCounts, Record, TrialSummary, Verdict};
use crate::campaign::{Controller, SessionCounters};
use crate::can::error::class as error_class;
use crate::can::{Frame, FrameKind, TimedFrame};
use crate::protocol::ids;
use crate::shell::latency::Meter;
use crate::shell::liveview::LiveView;
use crate::shell::recorder::{Recorder, SessionStats};
use crate::shell::rt::PeriodicTimer;
use crate::shell::transport::{Backoff, FrameSink, FrameSource, Outage, TransportError};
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
    /// Where the bus went away, and how it came back.
    pub outages: Vec<Outage>,
    /// Frames the bench meant to send but could not: the bus was away, or its send queue
    /// stayed full (SinkStats::failed).
    pub frames_not_sent: u64,
    /// Set by the shell that finished the recording when it stopped early (a full disk): why,
    /// and how much was kept.
    pub recording_incomplete: Option<String>,
    /// The bench's own latencies over the whole session (also the last `/bench/latency`).
    pub latency: Option<LatencyReport>,
}

impl RunSummary {
    /// Whether any trial was flagged.
    pub fn flagged(&self) -> bool {
        self.trials.iter().any(flagged)
    }
}

/// Whether a trial was flagged: a flag raised, or a verdict worse than ok.
pub fn flagged(t: &TrialSummary) -> bool {
    !t.flags.is_empty() || t.verdict > Verdict::Ok
}

enum Ev {
    Frame(Result<Option<TimedFrame>, TransportError>),
    /// A tick, and how late it came.
    Tick(Duration),
    Stop,
    /// Time to try reopening the bus.
    Reopen,
}

/// The loop's 1 ms clock: a timerfd (the kernel's high-resolution timer, through epoll) where
/// there is one, else tokio's interval, whose timer rounds each deadline up to its 1 ms wheel
/// (ticks then run about a millisecond late). Missed ticks are skipped either way.
enum Ticker {
    Fd(tokio::io::unix::AsyncFd<PeriodicTimer>, Duration),
    Tokio(tokio::time::Interval),
}

impl Ticker {
    fn new(period: Duration) -> Self {
        // `AsyncFd::new` is deprecated in this tokio for a replacement it does not ship yet
        // (as in shell/socketcan.rs).
        #[allow(deprecated)]
        let fd = PeriodicTimer::new(period).and_then(tokio::io::unix::AsyncFd::new);
        match fd {
            Ok(fd) => Ticker::Fd(fd, period),
            Err(_) => {
                let mut i = tokio::time::interval(period);
                i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                Ticker::Tokio(i)
            }
        }
    }

    /// The next tick: how long after its due time it came (cancel-safe). Where ticks were
    /// missed, it stands for the earliest of them, and its lateness counts from that one.
    async fn tick(&mut self) -> Duration {
        match self {
            Ticker::Tokio(i) => {
                let due = i.tick().await;
                tokio::time::Instant::now().saturating_duration_since(due)
            }
            Ticker::Fd(fd, period) => loop {
                let Ok(mut ready) = fd.readable().await else {
                    return Duration::ZERO;
                };
                match ready.try_io(|t| t.get_ref().take()) {
                    Ok(Ok((n, late))) => return late + *period * n.saturating_sub(1).min(u32::MAX as u64) as u32,
                    // A timer that cannot be read still ticks (not expected of a timerfd).
                    Ok(Err(_)) => return Duration::ZERO,
                    Err(_would_block) => continue,
                }
            },
        }
    }
}

/// Whether the bus is there, and if not, since when and what was tried.
enum Bus {
    Up,
    /// The socket failed (ENETDOWN, ENODEV, ENXIO): reopened with backoff.
    Gone {
        next_try: tokio::time::Instant,
        backoff: Backoff,
    },
    /// The controller went bus-off (an error frame says so): the socket still works; the bus is
    /// back with the next frame that is not an error, or a `restarted` error frame.
    Off,
}

/// The outage bookkeeping of a loop: what the core is told, and the summary's account.
struct Watch {
    bus: Bus,
    outages: Vec<Outage>,
    not_sent: u64,
}

impl Watch {
    fn new() -> Self {
        Watch {
            bus: Bus::Up,
            outages: Vec::new(),
            not_sent: 0,
        }
    }

    /// One frame into the core, and bus-off / back from it watched for.
    fn frame(&mut self, bench: &mut Bench, f: &TimedFrame, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        let error = f.frame.kind == FrameKind::Error;
        // Back before the frame that says so is taken: it belongs to the bus that is up.
        if matches!(self.bus, Bus::Off) && (!error || f.frame.id & error_class::RESTARTED != 0) {
            self.bus = Bus::Up;
            let how = if error {
                "the controller restarted (error frame)"
            } else {
                "frames again after bus-off"
            };
            self.up(bench, f.t_ns, how.into(), records);
        }
        bench.on_frame(f, records, send);
        if matches!(self.bus, Bus::Up) && error && f.frame.id & error_class::BUS_OFF != 0 {
            self.bus = Bus::Off;
            self.down(bench, f.t_ns, "bus-off (error frame)".into(), records);
        }
    }

    fn down(&mut self, bench: &mut Bench, t_ns: u64, why: String, records: &mut Vec<Record>) {
        bench.bus_down(t_ns, &why, records);
        self.outages.push(Outage {
            from_ns: t_ns,
            to_ns: None,
            why,
            failed_reopens: 0,
            last_reopen_error: None,
        });
    }

    fn up(&mut self, bench: &mut Bench, t_ns: u64, how: String, records: &mut Vec<Record>) {
        bench.bus_up(t_ns, &how, records);
        if let Some(o) = self.outages.last_mut() {
            o.to_ns = Some(t_ns);
        }
    }

    /// The socket said the bus went away: what it still holds is taken, the core told, and
    /// the first reopen due in 10 ms.
    fn gone<S: FrameSource>(
        &mut self,
        sock: &mut S,
        bench: &mut Bench,
        t_ns: u64,
        e: TransportError,
        records: &mut Vec<Record>,
        send: &mut Vec<Frame>,
    ) {
        // Frames queued before the error are still in the old socket (the kernel reports the
        // error first): they belong to the session.
        for _ in 0..65_536 {
            match sock.try_recv() {
                Ok(Some(f)) => bench.on_frame(&f, records, send),
                _ => break,
            }
        }
        if matches!(self.bus, Bus::Off) {
            // Already down for the core; now the socket is gone too.
            if let Some(o) = self.outages.last_mut() {
                o.why.push_str(&format!("; then {e}"));
            }
        } else {
            self.down(bench, t_ns, e.to_string(), records);
        }
        let mut backoff = Backoff::new();
        self.bus = Bus::Gone {
            next_try: tokio::time::Instant::now() + backoff.next_delay(),
            backoff,
        };
    }

    /// A reopen attempt (when one is due).
    fn reopen<S: FrameSource>(&mut self, sock: &mut S, bench: &mut Bench, t_ns: u64, records: &mut Vec<Record>) {
        let Bus::Gone { backoff, .. } = &mut self.bus else {
            return;
        };
        match sock.reopen() {
            Ok(()) => {
                let n = self.outages.last().map_or(0, |o| o.failed_reopens);
                self.bus = Bus::Up;
                self.up(bench, t_ns, format!("reopened after {} attempt(s)", n + 1), records);
            }
            Err(e) => {
                let next_try = tokio::time::Instant::now() + backoff.next_delay();
                let backoff = *backoff;
                self.bus = Bus::Gone { next_try, backoff };
                if let Some(o) = self.outages.last_mut() {
                    o.failed_reopens += 1;
                    o.last_reopen_error = Some(e.to_string());
                }
            }
        }
    }
}

/// What the live loop runs with besides its source and its bench: its clock, when it stops
/// by itself, and who else gets its records and its ticks.
pub struct LoopOptions<'a> {
    /// The clock frames are stamped with (Unix time on SocketCAN, the bus's clock in process).
    pub clock: &'a (dyn Fn() -> u64 + Sync),
    pub limits: Limits,
    pub recorder: Option<&'a Recorder>,
    pub view: Option<&'a LiveView>,
    /// Run after each tick (a campaign); the loop ends when it says so.
    pub controller: Option<&'a mut dyn Controller>,
    /// The virtual launcher's reports of its own stalls (in-process runs only).
    pub launcher_stalls: Option<&'a std::sync::mpsc::Receiver<LauncherStall>>,
}

impl<'a> LoopOptions<'a> {
    /// On `clock`, without limits, recorder, live view, controller or stall reports.
    pub fn new(clock: &'a (dyn Fn() -> u64 + Sync)) -> Self {
        LoopOptions {
            clock,
            limits: Limits::default(),
            recorder: None,
            view: None,
            controller: None,
            launcher_stalls: None,
        }
    }
}

/// Runs the bench on `sock` until `stop`, the limits, or the source ends; `on_live` sees the
/// bench every 100 ms (a status line).
///
/// When the bus goes away (the socket fails with ENETDOWN, ENODEV or ENXIO, or an error frame
/// says bus-off) the session goes on: the core is told ([`Bench::bus_down`]: the outage is
/// recorded, the permit withdrawn, a trial under way flagged not judgeable), ticks and the
/// controller carry on, what it would send is dropped and counted, and the socket is reopened
/// with [`Backoff`] until the bus is back ([`Bench::bus_up`]). Other errors end the run.
///
/// The loop measures itself ([`Meter`]): kernel timestamp → frame taken by the core, tick
/// lateness, freshest frame → BENCH_STATUS/BENCH_PERMIT sent; each second's percentiles go to
/// `/bench/latency`, the whole session's at the end and into the summary.
///
/// The virtual launcher's stall reports ([`LoopOptions::launcher_stalls`]) are taken before
/// each tick: recorded (`/launcher/stall`) and told to the controller, which does not hold a
/// sensor silence inside one against a trial.
pub async fn run_bench<S: FrameSource + FrameSink>(
    sock: &mut S,
    bench: &mut Bench,
    opts: LoopOptions<'_>,
    stop: impl Future<Output = ()>,
    mut on_live: impl FnMut(&Bench),
) -> Result<RunSummary, TransportError> {
    let LoopOptions {
        clock,
        limits,
        recorder,
        view,
        mut controller,
        launcher_stalls,
    } = opts;
    let started = Instant::now();
    let mut core = Core {
        bench,
        watch: Watch::new(),
        meter: Meter::default(),
        clock,
        records: Vec::with_capacity(256),
        send: Vec::with_capacity(8),
    };
    let mut tick = Ticker::new(Duration::from_millis(1));
    let mut last_stats = Instant::now();
    let mut last_live = Instant::now();
    let mut break_after = false;
    tokio::pin!(stop);
    loop {
        let ev = match &core.watch.bus {
            Bus::Gone { next_try, .. } => {
                let next_try = *next_try;
                tokio::select! {
                    _ = tokio::time::sleep_until(next_try) => Ev::Reopen,
                    d = tick.tick() => Ev::Tick(d),
                    _ = &mut stop => Ev::Stop,
                }
            }
            _ => tokio::select! {
                r = sock.recv() => Ev::Frame(r),
                d = tick.tick() => Ev::Tick(d),
                _ = &mut stop => Ev::Stop,
            },
        };
        // Why the session ends here, if it does: the source closed, or a stop or a limit.
        let mut end = None;
        // A socket error that says the bus went away (any other ends the run).
        let mut failed: Option<TransportError> = None;
        match ev {
            Ev::Frame(Err(e)) => failed = Some(e),
            Ev::Frame(Ok(None)) => end = Some(false),
            Ev::Stop => end = Some(true),
            Ev::Reopen => core.reopen(sock),
            Ev::Frame(Ok(Some(f))) => {
                core.take(&f);
                // Take what else is queued before waiting again.
                failed = core.take_queued(sock, 256).err();
            }
            Ev::Tick(late) => {
                // The virtual launcher's stalls come before the frames it sent after them.
                if let Some(rx) = launcher_stalls {
                    for s in rx.try_iter() {
                        core.records.push(Record::LauncherStall(s));
                        if let Some(c) = controller.as_deref_mut() {
                            c.launcher_stall(s);
                        }
                    }
                }
                // Frames already queued came before this tick: take them first, or a bench that
                // was itself descheduled would judge the sensors silent on stale knowledge.
                if !matches!(core.watch.bus, Bus::Gone { .. }) {
                    failed = core.take_queued(sock, 4096).err();
                }
                let now = clock();
                core.meter.tick_late(late.as_nanos() as u64, now);
                core.bench.tick(now, &mut core.records, &mut core.send);
                if let Some(c) = controller.as_deref_mut() {
                    let session = SessionCounters {
                        kernel_dropped: sock.stats().dropped,
                        recorder_dropped: recorder.map_or(0, |r| r.dropped()),
                    };
                    if !c.on_tick(now, core.bench, session, &mut core.records, &mut core.send) {
                        break_after = true;
                    }
                }
                if core.bench.trials().len() >= limits.trials.unwrap_or(usize::MAX) && !core.bench.in_trial() {
                    end = Some(true);
                }
                if limits.duration.is_some_and(|d| started.elapsed() >= d) {
                    end = Some(true);
                }
                if let Some(r) = core.meter.due(now) {
                    core.records.push(Record::Latency(Box::new(r)));
                }
            }
        }
        if end == Some(true) && failed.is_none() && !matches!(core.watch.bus, Bus::Gone { .. }) {
            // What the kernel had received before the stop belongs to the session, though the
            // bench was behind: take it (a stop during a flood otherwise leaves frames unread).
            failed = core.take_until(sock).err();
        }
        for f in core.send.drain(..) {
            if failed.is_some() || matches!(core.watch.bus, Bus::Gone { .. }) {
                core.watch.not_sent += 1;
                continue;
            }
            match sock.send(&f).await {
                Ok(()) => {
                    let t_ns = clock();
                    if f.id == ids::BENCH_STATUS || f.id == ids::BENCH_PERMIT {
                        core.meter.status_sent(f.id == ids::BENCH_PERMIT, t_ns);
                    }
                    core.records.push(Record::Sent(TimedFrame { t_ns, frame: f }));
                }
                // Bus-off on hardware fills the transmit queue: counted, not the end.
                Err(TransportError::SendBufferFull { .. }) => core.watch.not_sent += 1,
                Err(e) => {
                    core.watch.not_sent += 1;
                    failed = Some(e);
                }
            }
        }
        if let Some(e) = failed {
            if !e.is_bus_gone() {
                return Err(e);
            }
            core.gone(sock, e);
            // Whatever the core answered to the last frames cannot go out now.
            core.watch.not_sent += core.send.drain(..).count() as u64;
        }
        if let Some(v) = view {
            core.records.iter().for_each(|rec| v.push(rec));
        }
        match recorder {
            Some(r) => core.records.drain(..).for_each(|rec| r.push(rec)),
            None => core.records.clear(),
        }
        if last_live.elapsed() >= Duration::from_millis(100) {
            last_live = Instant::now();
            on_live(core.bench);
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
    let latency = core.meter.total(clock());
    let last = Record::Latency(Box::new(latency));
    if let Some(v) = view {
        v.push(&last);
    }
    if let Some(r) = recorder {
        r.push(last);
    }
    let s = sock.stats();
    Ok(RunSummary {
        trials: core.bench.trials().to_vec(),
        frames_received: s.received,
        frames_dropped: s.dropped,
        recorder_dropped: recorder.map_or(0, |r| r.dropped()),
        interface_dropped: 0,
        counts: core.bench.counts(),
        outages: core.watch.outages,
        frames_not_sent: core.watch.not_sent,
        recording_incomplete: None,
        latency: Some(latency),
    })
}

/// The loop's side of the core: the bench, what it is told of the bus, the loop's own
/// measurement, and what the core produced since the loop last handed it on.
struct Core<'a> {
    bench: &'a mut Bench,
    watch: Watch,
    meter: Meter,
    clock: &'a (dyn Fn() -> u64 + Sync),
    records: Vec<Record>,
    send: Vec<Frame>,
}

impl Core<'_> {
    /// One frame into the core, and how long it took to get there.
    fn take(&mut self, f: &TimedFrame) {
        self.watch.frame(self.bench, f, &mut self.records, &mut self.send);
        self.meter.frame_processed(f.t_ns, (self.clock)());
    }

    /// Feeds the bench up to `max` frames already queued on `sock`, without waiting.
    fn take_queued<S: FrameSource>(&mut self, sock: &mut S, max: usize) -> Result<(), TransportError> {
        for _ in 0..max {
            match sock.try_recv()? {
                Some(f) => self.take(&f),
                None => break,
            }
        }
        Ok(())
    }

    /// Takes the frames queued with kernel timestamps up to now (and the first one after), for
    /// at most 2 s: on a live bus the queue never empties.
    fn take_until<S: FrameSource>(&mut self, sock: &mut S) -> Result<(), TransportError> {
        let until_ns = (self.clock)();
        let deadline = Instant::now() + Duration::from_secs(2);
        let mut n = 0u64;
        while let Some(f) = sock.try_recv()? {
            self.take(&f);
            n += 1;
            if f.t_ns > until_ns || (n % 1024 == 0 && Instant::now() >= deadline) {
                break;
            }
        }
        Ok(())
    }

    fn reopen<S: FrameSource>(&mut self, sock: &mut S) {
        let now = (self.clock)();
        self.watch.reopen(sock, self.bench, now, &mut self.records);
    }

    fn gone<S: FrameSource>(&mut self, sock: &mut S, e: TransportError) {
        let now = (self.clock)();
        self.watch
            .gone(sock, self.bench, now, e, &mut self.records, &mut self.send);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{ids, LauncherState};
    use crate::replay::{self, Input, Session};
    use crate::shell::memory::{MemoryBus, MemorySocket};
    use crate::shell::recorder::RecordingInfo;

    fn bench() -> Bench {
        let cfg = crate::config::reference();
        Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None)
    }

    fn state_frame() -> Frame {
        let m = crate::protocol::codec().message(ids::LAUNCHER_STATE).unwrap();
        Frame::data(
            ids::LAUNCHER_STATE,
            &m.encode(&[LauncherState::Idle as u8 as f64, 0.0, 0.0, 0.0]),
        )
        .unwrap()
    }

    /// `run_bench` on `sock` for `ms`, recorded; the summary and the recording read back.
    async fn recorded_run(bus: &MemoryBus, sock: &mut MemorySocket, ms: u64, tag: &str) -> (RunSummary, Session) {
        let path = std::env::temp_dir().join(format!("live-{tag}-{}.mcap", std::process::id()));
        let cfg = crate::config::reference();
        let info = RecordingInfo {
            config_text: cfg.text.clone(),
            ..Default::default()
        };
        let rec = Recorder::create(
            &path,
            info,
            crate::protocol::codec().clone(),
            1 << 16,
            Duration::from_millis(100),
        )
        .unwrap();
        let clock_bus = bus.clone();
        let clock = move || clock_bus.now_ns();
        let limits = Limits {
            duration: Some(Duration::from_millis(ms)),
            trials: None,
        };
        let mut b = bench();
        let opts = LoopOptions {
            limits,
            recorder: Some(&rec),
            ..LoopOptions::new(&clock)
        };
        let s = run_bench(sock, &mut b, opts, std::future::pending(), |_| {})
            .await
            .expect("an outage does not end the run");
        rec.finish(Default::default()).unwrap();
        let session = crate::shell::reader::read(&path).unwrap();
        // The recorded outage replays exactly, like every other input.
        let again = replay::replay(&session, cfg);
        for c in replay::compare(&session, &again) {
            assert!(c.identical, "{c:?}");
        }
        assert_eq!(again.counts.bus_outages, s.counts.bus_outages);
        let _ = std::fs::remove_file(&path);
        (s, session)
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_bus_going_away_is_an_outage_reopened_with_backoff_not_the_end() {
        let bus = MemoryBus::new();
        let mut launcher = bus.socket(1024);
        let mut sock = bus.socket(4096);
        let link = bus.clone();
        // A sender every ms; the link down from 150 to 350 ms.
        let sender = tokio::spawn(async move {
            let start = Instant::now();
            while start.elapsed() < Duration::from_millis(700) {
                let at = start.elapsed().as_millis() as u64;
                link.set_link(!(150..350).contains(&at));
                // Its own errors while down are the link's, not the test's.
                if launcher.send(&state_frame()).await.is_err() || launcher.try_recv().is_err() {
                    let _ = launcher.reopen();
                }
                while let Ok(Some(_)) = launcher.try_recv() {}
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        });
        let (s, session) = recorded_run(&bus, &mut sock, 600, "outage").await;
        sender.abort();
        assert_eq!(s.outages.len(), 1, "{:?}", s.outages);
        let o = &s.outages[0];
        let to = o.to_ns.expect("the bus came back");
        let ms = (to - o.from_ns) as f64 * 1e-6;
        // Down for 200 ms; retries after 10, 20, 40, 80, 160 ms: back within 160 ms of its return.
        assert!((150.0..420.0).contains(&ms), "outage {ms} ms: {o:?}");
        assert!(o.failed_reopens >= 3, "{o:?}");
        assert!(o.why.contains("Network is down"), "{o:?}");
        assert_eq!((s.counts.bus_outages, s.counts.bus_down_ns), (1, to - o.from_ns));
        let bus_inputs: Vec<bool> = session
            .inputs
            .iter()
            .filter_map(|i| match i {
                Input::Bus { up, .. } => Some(*up),
                _ => None,
            })
            .collect();
        assert_eq!(bus_inputs, [false, true], "the core was told down, then up; recorded");
        let events: Vec<String> = session.recorded["/events"]
            .iter()
            .map(|e| String::from_utf8_lossy(e).into_owned())
            .collect();
        assert!(events.iter().any(|e| e.contains("bus_down")), "{events:?}");
        assert!(events.iter().any(|e| e.contains("bus_up")), "{events:?}");
        let after = session
            .inputs
            .iter()
            .filter(|i| matches!(i, Input::Frame(f) if f.t_ns > to))
            .count();
        assert!(after > 50, "{after} frames after the return");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_bus_off_error_frame_is_an_outage_until_frames_come_again() {
        let bus = MemoryBus::new();
        let mut other = bus.socket(1024);
        let mut sock = bus.socket(4096);
        let task = tokio::spawn(async move {
            let bus_off = Frame::error(error_class::BUS_OFF, [0; 8]);
            tokio::time::sleep(Duration::from_millis(50)).await;
            other.send(&bus_off).await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
            other.send(&state_frame()).await.unwrap();
        });
        let (s, _) = recorded_run(&bus, &mut sock, 300, "busoff").await;
        task.await.unwrap();
        assert_eq!(s.outages.len(), 1, "{:?}", s.outages);
        assert!(s.outages[0].why.contains("bus-off") && s.outages[0].to_ns.is_some());
        assert_eq!(s.outages[0].failed_reopens, 0, "bus-off needs no reopen");
    }
}
