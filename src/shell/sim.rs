//! The real-time driver of the virtual launcher: a 1 ms loop that feeds it the frames read from
//! the bus, ticks it with the elapsed time, and sends what it emits. The only place that reads
//! a clock for the virtual launcher.

use crate::launcher::VirtualLauncher;
use crate::shell::transport::{Backoff, FrameSink, FrameSource, Outage, TransportError};
use futures_util::FutureExt;
use std::time::{Duration, Instant};

/// What a run of the virtual launcher did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LauncherRun {
    pub frames_sent: u64,
    pub frames_received: u64,
    pub send_errors: u64,
    pub late_ticks: u64,
    /// Where it sent nothing of what it owed for [`STALL_NS`] or more: its 1 ms loop did not run
    /// (this machine's scheduling), a send blocked, or the send queue refused its frames. The
    /// sensors really were silent then. The first [`MAX_STALLS`] are kept; a growing one is
    /// reported again, longer.
    pub stalls: Vec<Stall>,
    /// Where the bus went away (launcher time, ns since its start) and how it came back; it
    /// kept running meanwhile (its plant does not wait for a cable).
    pub outages: Vec<Outage>,
    /// Frames it emitted while the bus was away (lost: nobody could hear them).
    pub frames_lost_in_outages: u64,
    /// How long it ran (ns), the end of an outage still on then.
    pub ran_ns: u64,
}

/// A stretch of launcher time (ns since its start, or on the bench's clock once shifted by
/// [`DriveOptions::stall_offset_ns`]) in which the launcher sent nothing.
pub type Stall = crate::bench::record::LauncherStall;

/// How the 1 ms loop waits for its next due time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub enum Pacing {
    /// tokio's interval (its timer has 1 ms granularity and wakes through the runtime).
    #[default]
    Interval,
    /// Sleep (nanosleep, a high-resolution timer) until `spin` before the due time, then yield
    /// the CPU in a loop until it: the tick runs within microseconds of its time rather than
    /// whenever the timer wheel and the scheduler get round to it. Costs about `spin` of CPU
    /// per millisecond.
    Spin { spin: Duration },
}

/// The spin before each due time of [`Pacing::Spin`] by default: longer than a sleeping
/// thread's usual wake-up delay (timer slack 50 µs) with margin.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(200);

/// How [`drive`] runs.
#[derive(Debug, Clone, Default)]
pub struct DriveOptions {
    pub pacing: Pacing,
    /// Where each stall goes as soon as it is noticed (before the frames after it are sent),
    /// shifted by `stall_offset_ns` onto the listener's clock.
    pub stalls: Option<std::sync::mpsc::Sender<Stall>>,
    pub stall_offset_ns: u64,
}

/// A gap in sending this long is a stall (the bench calls an encoder stale after 3 ms).
pub const STALL_NS: u64 = 2_000_000;
pub const MAX_STALLS: usize = 10_000;

/// Runs `vl` on `sock` until `duration` has passed or `stop` resolves. When the bus goes away
/// (ENETDOWN, ENODEV, ENXIO) it keeps running, its frames counted as lost, and reopens the
/// socket with [`Backoff`] until the bus is back; other errors end the run.
pub async fn drive<S: FrameSource + FrameSink>(
    vl: &mut VirtualLauncher,
    sock: &mut S,
    duration: Option<Duration>,
    stop: impl std::future::Future<Output = ()>,
    opts: DriveOptions,
) -> Result<LauncherRun, TransportError> {
    const PERIOD: Duration = Duration::from_millis(1);
    let start = Instant::now();
    let mut run = LauncherRun::default();
    let mut interval = tokio::time::interval(PERIOD);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut due = start;
    let mut out = Vec::with_capacity(64);
    let (mut on_time_ns, mut reported_ns) = (0u64, 0u64);
    // While the bus is away: when to try again, and the backoff.
    let mut away: Option<(Instant, Backoff)> = None;
    tokio::pin!(stop);
    loop {
        match opts.pacing {
            Pacing::Interval => tokio::select! {
                _ = &mut stop => break,
                _ = interval.tick() => {}
            },
            Pacing::Spin { spin } => {
                // Let the runtime look at its sockets and timers once per tick.
                tokio::task::yield_now().await;
                if (&mut stop).now_or_never().is_some() {
                    break;
                }
                wait_until(due, spin);
                // The next due time on the 1 ms grid, missed ones skipped.
                let behind = Instant::now().saturating_duration_since(due);
                due += PERIOD * (behind.as_nanos() / PERIOD.as_nanos() + 1) as u32;
            }
        }
        let elapsed = start.elapsed();
        if duration.is_some_and(|d| elapsed >= d) {
            break;
        }
        let t_ns = elapsed.as_nanos() as u64;
        // A stall: since the end of the last tick that sent everything it owed (a loop that did
        // not run, a send that blocked, frames refused by a full send queue), reported again as
        // it grows, before the frames after it go out.
        if t_ns.saturating_sub(on_time_ns) >= STALL_NS
            && t_ns.saturating_sub(reported_ns) >= STALL_NS
            && run.stalls.len() < MAX_STALLS
        {
            reported_ns = t_ns;
            let stall = Stall {
                from_ns: on_time_ns,
                to_ns: t_ns,
            };
            run.stalls.push(stall);
            if let Some(tx) = &opts.stalls {
                let _ = tx.send(Stall {
                    from_ns: stall.from_ns + opts.stall_offset_ns,
                    to_ns: stall.to_ns + opts.stall_offset_ns,
                });
            }
        }
        if let Some((at, backoff)) = away.as_mut() {
            if Instant::now() >= *at {
                match sock.reopen() {
                    Ok(()) => {
                        away = None;
                        if let Some(o) = run.outages.last_mut() {
                            o.to_ns = Some(t_ns);
                        }
                    }
                    Err(e) => {
                        *at = Instant::now() + backoff.next_delay();
                        if let Some(o) = run.outages.last_mut() {
                            o.failed_reopens += 1;
                            o.last_reopen_error = Some(e.to_string());
                        }
                    }
                }
            }
        }
        let mut failed = None;
        if away.is_none() {
            loop {
                match sock.try_recv() {
                    Ok(Some(f)) => {
                        run.frames_received += 1;
                        vl.handle(t_ns, &f.frame);
                    }
                    Ok(None) => break,
                    Err(e) => {
                        failed = Some(e);
                        break;
                    }
                }
            }
        }
        vl.tick(t_ns, &mut out);
        if out.len() > 20 {
            run.late_ticks += 1;
        }
        let mut refused = false;
        for f in out.drain(..) {
            if away.is_some() || failed.is_some() {
                run.frames_lost_in_outages += 1;
                continue;
            }
            match sock.send(&f).await {
                Ok(()) => run.frames_sent += 1,
                Err(TransportError::SendBufferFull { .. }) => {
                    run.send_errors += 1;
                    refused = true;
                }
                Err(e) => {
                    run.frames_lost_in_outages += 1;
                    failed = Some(e);
                }
            }
        }
        if !refused {
            // Owed nothing it could not send (a bus away is an outage, not a stall).
            on_time_ns = start.elapsed().as_nanos() as u64;
        }
        if let Some(e) = failed {
            if !e.is_bus_gone() {
                return Err(e);
            }
            run.outages.push(Outage {
                from_ns: t_ns,
                to_ns: None,
                why: e.to_string(),
                failed_reopens: 0,
                last_reopen_error: None,
            });
            let mut backoff = Backoff::new();
            away = Some((Instant::now() + backoff.next_delay(), backoff));
        }
    }
    run.ran_ns = start.elapsed().as_nanos() as u64;
    Ok(run)
}

/// Sleeps until `spin` before `due`, then yields the CPU in a loop until `due`.
fn wait_until(due: Instant, spin: Duration) {
    loop {
        let now = Instant::now();
        if now >= due {
            return;
        }
        let left = due - now;
        if left > spin {
            std::thread::sleep(left - spin);
        } else {
            std::thread::yield_now();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launcher::LauncherOptions;
    use crate::shell::memory::MemoryBus;

    #[tokio::test(flavor = "current_thread")]
    async fn spin_paced_it_ticks_on_time_and_reports_each_stall_as_it_happens() {
        let cfg = crate::config::reference();
        let bus = MemoryBus::new();
        let mut sock = bus.socket(4096);
        let mut listener = bus.socket(1 << 16);
        let mut vl = VirtualLauncher::new(
            &cfg.launcher,
            cfg.solver.plant_step_s,
            &cfg.bus,
            LauncherOptions::default(),
        );
        // Something on its thread that does not yield for 6 ms, three times: stalls.
        let hog = tokio::spawn(async {
            for _ in 0..3 {
                tokio::time::sleep(Duration::from_millis(60)).await;
                std::thread::sleep(Duration::from_millis(6));
            }
        });
        let (tx, rx) = std::sync::mpsc::channel();
        let opts = DriveOptions {
            pacing: Pacing::Spin { spin: DEFAULT_SPIN },
            stalls: Some(tx),
            stall_offset_ns: 1_000,
        };
        let run = drive(
            &mut vl,
            &mut sock,
            Some(Duration::from_millis(400)),
            std::future::pending(),
            opts,
        )
        .await
        .unwrap();
        hog.await.unwrap();
        assert!(run.stalls.len() >= 3, "{:?}", run.stalls);
        let told: Vec<Stall> = rx.try_iter().collect();
        let shifted: Vec<Stall> = run
            .stalls
            .iter()
            .map(|s| Stall {
                from_ns: s.from_ns + 1_000,
                to_ns: s.to_ns + 1_000,
            })
            .collect();
        assert_eq!(told, shifted, "each stall told, on the listener's clock");
        assert!(run.stalls.iter().all(|s| s.duration_ns() >= STALL_NS));
        let heard = std::iter::from_fn(|| listener.try_recv().ok().flatten()).count() as u64;
        assert_eq!(heard, run.frames_sent);
        assert!(run.frames_sent > 1000, "{run:?}");
    }

    /// A socket whose send queue refuses every frame from 100 to 130 ms after it is made.
    struct Refusing {
        inner: crate::shell::memory::MemorySocket,
        made: std::time::Instant,
    }

    impl FrameSource for Refusing {
        async fn recv(&mut self) -> Result<Option<crate::can::TimedFrame>, TransportError> {
            self.inner.recv().await
        }
        fn try_recv(&mut self) -> Result<Option<crate::can::TimedFrame>, TransportError> {
            self.inner.try_recv()
        }
        fn stats(&self) -> crate::shell::transport::SourceStats {
            self.inner.stats()
        }
    }

    impl FrameSink for Refusing {
        async fn send(&mut self, frame: &crate::can::Frame) -> Result<(), TransportError> {
            let ms = self.made.elapsed().as_millis();
            if (100..130).contains(&ms) {
                return Err(TransportError::SendBufferFull {
                    iface: "test".into(),
                    attempts: 1,
                    waited_ms: 0,
                });
            }
            self.inner.send(frame).await
        }
        fn sink_stats(&self) -> crate::shell::transport::SinkStats {
            self.inner.sink_stats()
        }
    }

    /// Frames the send queue refused are a silence the launcher made, whatever its loop did:
    /// a stall covers them, told before the frames after it.
    #[tokio::test(flavor = "current_thread")]
    async fn frames_refused_by_a_full_send_queue_are_a_stall() {
        let cfg = crate::config::reference();
        let bus = MemoryBus::new();
        let made = std::time::Instant::now();
        let mut sock = Refusing {
            inner: bus.socket(4096),
            made,
        };
        let _listener = bus.socket(1 << 16);
        let mut vl = VirtualLauncher::new(
            &cfg.launcher,
            cfg.solver.plant_step_s,
            &cfg.bus,
            LauncherOptions::default(),
        );
        let run = drive(
            &mut vl,
            &mut sock,
            Some(Duration::from_millis(250)),
            std::future::pending(),
            DriveOptions {
                pacing: Pacing::Spin { spin: DEFAULT_SPIN },
                ..Default::default()
            },
        )
        .await
        .unwrap();
        assert!(run.send_errors > 20, "{run:?}");
        // On the launcher's clock (from its start, a little after `made`): the refusals from
        // 100 to 130 ms lie inside one reported stall.
        let (from, to) = (105_000_000u64, 125_000_000u64);
        assert!(
            run.stalls.iter().any(|s| s.from_ns <= from && s.to_ns >= to),
            "{:?}",
            run.stalls
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_virtual_launcher_rides_out_an_outage_and_reopens() {
        let cfg = crate::config::reference();
        let bus = MemoryBus::new();
        let mut sock = bus.socket(4096);
        let mut listener = bus.socket(1 << 16);
        let mut vl = VirtualLauncher::new(
            &cfg.launcher,
            cfg.solver.plant_step_s,
            &cfg.bus,
            LauncherOptions::default(),
        );
        let link = bus.clone();
        let flip = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(100)).await;
            link.set_link(false);
            tokio::time::sleep(Duration::from_millis(150)).await;
            link.set_link(true);
        });
        let run = drive(
            &mut vl,
            &mut sock,
            Some(Duration::from_millis(500)),
            std::future::pending(),
            DriveOptions::default(),
        )
        .await
        .expect("an outage does not end the launcher");
        flip.await.unwrap();
        assert_eq!(run.outages.len(), 1, "{:?}", run.outages);
        let o = &run.outages[0];
        let ms = o.duration_ns(0) as f64 * 1e-6;
        assert!(o.to_ns.is_some() && (100.0..400.0).contains(&ms), "{o:?}");
        assert!(o.failed_reopens >= 2 && run.frames_lost_in_outages > 0, "{run:?}");
        let mut heard = 0;
        // (Its first call says the link went down, once.)
        loop {
            match listener.try_recv() {
                Ok(Some(_)) => heard += 1,
                Ok(None) => break,
                Err(e) => assert!(e.is_bus_gone(), "{e}"),
            }
        }
        assert_eq!(heard, run.frames_sent, "what it sent got through");
    }
}
