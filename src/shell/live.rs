//! The live loop (a shell): frames from a source into the bench core, its status and permit
//! frames back onto the bus, its records into the recorder and the live view, a controller (a
//! campaign) beside it.

use crate::bench::{Bench, BenchCounts, Record, TrialSummary};
use crate::campaign::{Controller, SessionCounters};
use crate::can::{Frame, TimedFrame};
use crate::shell::liveview::LiveView;
use crate::shell::recorder::{Recorder, SessionStats};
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
