//! The real-time driver of the virtual launcher: a 1 ms loop that feeds it the frames read from
//! the bus, ticks it with the elapsed time, and sends what it emits. The only place that reads
//! a clock for the virtual launcher.

use super::VirtualLauncher;
use crate::can::transport::{FrameSink, FrameSource, TransportError};
use std::time::{Duration, Instant};

/// What a run of the virtual launcher did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LauncherRun {
    pub frames_sent: u64,
    pub frames_received: u64,
    pub send_errors: u64,
    pub late_ticks: u64,
}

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
