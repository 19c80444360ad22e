//! One `FrameSource` / `FrameSink` pair for every transport: SocketCAN, the in-process bus,
//! candump logs. Frames come with their receive timestamp; sources count what they lost.

use crate::can::frame::{Frame, TimedFrame};

/// What a source has seen and lost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SourceStats {
    /// Frames handed to the caller (error frames included).
    pub received: u64,
    /// Frames the kernel (or the in-process bus) dropped because our queue was full.
    pub dropped: u64,
    pub error_frames: u64,
    /// Frames that came without a kernel timestamp (the time of reading was used instead).
    pub missing_timestamps: u64,
}

/// What a sink had to do to get frames out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SinkStats {
    pub sent: u64,
    /// ENOBUFS (queue full) answers that were retried.
    pub retries: u64,
    /// Frames given up after the retry bound.
    pub failed: u64,
}

/// The OS errors that say the bus went away rather than that something is wrong with us: the
/// interface down (ENETDOWN), gone (ENODEV: deleted, adapter unplugged), or its device no more
/// (ENXIO). The loops then reopen with backoff instead of ending.
pub const BUS_GONE_ERRNOS: [i32; 3] = [libc::ENETDOWN, libc::ENODEV, libc::ENXIO];

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("{iface}: {context}: {source}")]
    Io {
        iface: String,
        context: &'static str,
        source: std::io::Error,
    },
    #[error("{iface}: send buffer still full after {attempts} attempts over {waited_ms} ms (ENOBUFS)")]
    SendBufferFull {
        iface: String,
        attempts: u32,
        waited_ms: u64,
    },
    #[error("{iface}: a CAN FD frame on a socket opened for classic CAN (open it with fd; [bus] fd = true)")]
    FdNotEnabled { iface: String },
    #[error("the bus is closed")]
    Closed,
}

impl TransportError {
    /// Whether this says the bus went away (see [`BUS_GONE_ERRNOS`]).
    pub fn is_bus_gone(&self) -> bool {
        matches!(self, TransportError::Io { source, .. }
            if source.raw_os_error().is_some_and(|e| BUS_GONE_ERRNOS.contains(&e)))
    }
}

/// Reopen delays after the bus went away: 10 ms, doubling, at most 1 s (a returning interface
/// is found within a second, and a missing one costs a syscall a second).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    next: std::time::Duration,
}

impl Backoff {
    pub const FIRST: std::time::Duration = std::time::Duration::from_millis(10);
    pub const MAX: std::time::Duration = std::time::Duration::from_secs(1);

    pub fn new() -> Self {
        Backoff { next: Self::FIRST }
    }

    /// The wait before the next attempt; each call doubles the one after, up to [`Backoff::MAX`].
    pub fn next_delay(&mut self) -> std::time::Duration {
        let d = self.next;
        self.next = (self.next * 2).min(Self::MAX);
        d
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new()
    }
}

/// A stretch in which the bus was away, as a loop saw it (times on its clock).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Outage {
    pub from_ns: u64,
    /// None when it was still away at the end.
    pub to_ns: Option<u64>,
    /// What was seen, e.g. `vcan0: recvmsg: Network is down (os error 100)` or `bus-off`.
    pub why: String,
    /// Reopen attempts that failed before it came back.
    pub failed_reopens: u32,
    /// The last reason a reopen failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_reopen_error: Option<String>,
}

impl Outage {
    pub fn duration_ns(&self, end_ns: u64) -> u64 {
        self.to_ns.unwrap_or(end_ns).saturating_sub(self.from_ns)
    }
}

/// Something frames come from.
#[allow(async_fn_in_trait)]
pub trait FrameSource {
    /// The next frame; `None` when the source has ended (a log, a closed bus).
    async fn recv(&mut self) -> Result<Option<TimedFrame>, TransportError>;
    /// A frame if one is queued now, without waiting.
    fn try_recv(&mut self) -> Result<Option<TimedFrame>, TransportError>;
    fn stats(&self) -> SourceStats;
    /// Opens the bus again after it went away ([`TransportError::is_bus_gone`]); an error while
    /// it is not back. Counters carry on. A source that cannot reopen says [`TransportError::Closed`].
    fn reopen(&mut self) -> Result<(), TransportError> {
        Err(TransportError::Closed)
    }
}

/// Something frames go to.
#[allow(async_fn_in_trait)]
pub trait FrameSink {
    async fn send(&mut self, frame: &Frame) -> Result<(), TransportError>;
    fn sink_stats(&self) -> SinkStats;
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn backoff_doubles_from_10_ms_to_at_most_1_s() {
        let mut b = Backoff::new();
        let got: Vec<Duration> = (0..10).map(|_| b.next_delay()).collect();
        let ms: Vec<u128> = got.iter().map(Duration::as_millis).collect();
        assert_eq!(ms, [10, 20, 40, 80, 160, 320, 640, 1000, 1000, 1000]);
    }

    #[test]
    fn only_down_gone_and_no_device_are_the_bus_going_away() {
        let io = |e| TransportError::Io {
            iface: "vcan0".into(),
            context: "recvmsg",
            source: std::io::Error::from_raw_os_error(e),
        };
        for e in BUS_GONE_ERRNOS {
            assert!(io(e).is_bus_gone(), "{e}");
        }
        for e in [libc::EBADF, libc::EINVAL, libc::ENOBUFS] {
            assert!(!io(e).is_bus_gone(), "{e}");
        }
        assert!(!TransportError::Closed.is_bus_gone());
    }
}
