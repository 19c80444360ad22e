//! The real-time driver of the virtual launcher: a 1 ms loop that feeds it the frames read from
//! the bus, ticks it with the elapsed time, and sends what it emits. The only place that reads
//! a clock for the virtual launcher.

use crate::launcher::VirtualLauncher;
use crate::shell::transport::{FrameSink, FrameSource, TransportError};
use std::time::{Duration, Instant};

/// What a run of the virtual launcher did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LauncherRun {
    pub frames_sent: u64,
    pub frames_received: u64,
    pub send_errors: u64,
    pub late_ticks: u64,
    /// Where its 1 ms loop did not run for [`STALL_NS`] or more (this machine's scheduling):
    /// the sensors really were silent then. The first [`MAX_STALLS`] are kept.
    pub stalls: Vec<Stall>,
}

/// A stretch of launcher time (ns since its start) in which the launcher sent nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Stall {
    pub from_ns: u64,
    pub to_ns: u64,
}

/// A loop gap this long is a stall (the bench calls an encoder stale after 3 ms).
pub const STALL_NS: u64 = 2_000_000;
pub const MAX_STALLS: usize = 10_000;

/// Runs `vl` on `sock` until `duration` has passed or `stop` resolves.
pub async fn drive<S: FrameSource + FrameSink>(
    vl: &mut VirtualLauncher,
    sock: &mut S,
    duration: Option<Duration>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<LauncherRun, TransportError> {
    let start = Instant::now();
    let mut run = LauncherRun::default();
    let mut interval = tokio::time::interval(Duration::from_millis(1));
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut out = Vec::with_capacity(64);
    let mut last_ns = 0u64;
    tokio::pin!(stop);
    loop {
        tokio::select! {
            _ = &mut stop => break,
            _ = interval.tick() => {}
        }
        let elapsed = start.elapsed();
        if duration.is_some_and(|d| elapsed >= d) {
            break;
        }
        let t_ns = elapsed.as_nanos() as u64;
        if t_ns.saturating_sub(last_ns) >= STALL_NS && run.stalls.len() < MAX_STALLS {
            run.stalls.push(Stall {
                from_ns: last_ns,
                to_ns: t_ns,
            });
        }
        last_ns = t_ns;
        while let Some(f) = sock.try_recv()? {
            run.frames_received += 1;
            vl.handle(t_ns, &f.frame);
        }
        vl.tick(t_ns, &mut out);
        if out.len() > 20 {
            run.late_ticks += 1;
        }
        for f in out.drain(..) {
            match sock.send(&f).await {
                Ok(()) => run.frames_sent += 1,
                Err(TransportError::SendBufferFull { .. }) => run.send_errors += 1,
                Err(e) => return Err(e),
            }
        }
    }
    Ok(run)
}
