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
    #[error("the bus is closed")]
    Closed,
}

/// Something frames come from.
#[allow(async_fn_in_trait)]
pub trait FrameSource {
    /// The next frame; `None` when the source has ended (a log, a closed bus).
    async fn recv(&mut self) -> Result<Option<TimedFrame>, TransportError>;
    /// A frame if one is queued now, without waiting.
    fn try_recv(&mut self) -> Result<Option<TimedFrame>, TransportError>;
    fn stats(&self) -> SourceStats;
}

/// Something frames go to.
#[allow(async_fn_in_trait)]
pub trait FrameSink {
    async fn send(&mut self, frame: &Frame) -> Result<(), TransportError>;
    fn sink_stats(&self) -> SinkStats;
}
