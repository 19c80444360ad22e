//! An in-process bus with the semantics of vcan: every socket sees every frame the *other*
//! sockets send (not its own), stamped with the bus's clock at delivery; each socket has a
//! bounded receive queue, and what does not fit is dropped and counted, as the kernel does.
//! For the demo and fast unit tests.

use super::transport::{FrameSink, FrameSource, SinkStats, SourceStats, TransportError};
use crate::can::frame::{Frame, TimedFrame};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::mpsc;

struct Member {
    id: u64,
    tx: mpsc::Sender<TimedFrame>,
    dropped: Arc<AtomicU64>,
}

/// The bus; clone it to hand it around, [`MemoryBus::socket`] to attach.
#[derive(Clone)]
pub struct MemoryBus {
    members: Arc<Mutex<Vec<Member>>>,
    next_id: Arc<AtomicU64>,
    clock: Arc<dyn Fn() -> u64 + Send + Sync>,
}

impl MemoryBus {
    /// A bus stamping frames with nanoseconds since it was made.
    pub fn new() -> Self {
        let start = std::time::Instant::now();
        Self::with_clock(Arc::new(move || start.elapsed().as_nanos() as u64))
    }

    /// A bus with a given clock (tests: a fake one).
    pub fn with_clock(clock: Arc<dyn Fn() -> u64 + Send + Sync>) -> Self {
        MemoryBus {
            members: Arc::new(Mutex::new(Vec::new())),
            next_id: Arc::new(AtomicU64::new(0)),
            clock,
        }
    }

    /// The bus's clock (the timestamps it stamps frames with).
    pub fn now_ns(&self) -> u64 {
        (self.clock)()
    }

    /// Attaches a socket with a receive queue of `queue` frames.
    pub fn socket(&self, queue: usize) -> MemorySocket {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let (tx, rx) = mpsc::channel(queue.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        self.members.lock().expect("bus lock").push(Member {
            id,
            tx,
            dropped: dropped.clone(),
        });
        MemorySocket {
            bus: self.clone(),
            id,
            rx,
            dropped,
            stats: SourceStats::default(),
            sink: SinkStats::default(),
        }
    }

    fn deliver(&self, from: u64, frame: &Frame) {
        let t_ns = (self.clock)();
        let mut members = self.members.lock().expect("bus lock");
        members.retain(|m| !m.tx.is_closed());
        for m in members.iter().filter(|m| m.id != from) {
            if m.tx.try_send(TimedFrame { t_ns, frame: *frame }).is_err() {
                m.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl Default for MemoryBus {
    fn default() -> Self {
        Self::new()
    }
}

/// One socket on a [`MemoryBus`].
pub struct MemorySocket {
    bus: MemoryBus,
    id: u64,
    rx: mpsc::Receiver<TimedFrame>,
    dropped: Arc<AtomicU64>,
    stats: SourceStats,
    sink: SinkStats,
}

impl MemorySocket {
    fn take(&mut self) -> Option<TimedFrame> {
        let f = self.rx.try_recv().ok()?;
        self.count(&f);
        Some(f)
    }

    fn count(&mut self, f: &TimedFrame) {
        self.stats.received += 1;
        if f.frame.kind == crate::can::frame::FrameKind::Error {
            self.stats.error_frames += 1;
        }
    }
}

impl FrameSource for MemorySocket {
    async fn recv(&mut self) -> Result<Option<TimedFrame>, TransportError> {
        let f = self.rx.recv().await;
        if let Some(f) = &f {
            self.count(f);
        }
        Ok(f)
    }

    fn try_recv(&mut self) -> Result<Option<TimedFrame>, TransportError> {
        Ok(self.take())
    }

    fn stats(&self) -> SourceStats {
        SourceStats {
            dropped: self.dropped.load(Ordering::Relaxed),
            ..self.stats
        }
    }
}

impl FrameSink for MemorySocket {
    async fn send(&mut self, frame: &Frame) -> Result<(), TransportError> {
        self.bus.deliver(self.id, frame);
        self.sink.sent += 1;
        Ok(())
    }

    fn sink_stats(&self) -> SinkStats {
        self.sink
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn every_other_socket_sees_a_frame_and_overflow_is_counted() {
        let bus = MemoryBus::with_clock(Arc::new(|| 42));
        let (mut a, mut b, mut c) = (bus.socket(4), bus.socket(4), bus.socket(2));
        let f = Frame::data(0x110, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        for _ in 0..3 {
            a.send(&f).await.unwrap();
        }
        assert!(a.take().is_none(), "no echo to the sender");
        let got: Vec<_> = std::iter::from_fn(|| b.take()).collect();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0], TimedFrame { t_ns: 42, frame: f });
        let got_c = std::iter::from_fn(|| c.take()).count() as u64;
        assert_eq!(got_c + c.stats().dropped, 3, "received + dropped = sent");
        assert_eq!(c.stats().dropped, 1);
    }
}
