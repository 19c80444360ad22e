//! An in-process bus with the semantics of vcan: every socket sees every frame the *other*
//! sockets send (not its own), stamped with the bus's clock at delivery; each socket has a
//! bounded receive queue, and what does not fit is dropped and counted, as the kernel does.
//! For the demo and fast unit tests. Its link can be taken down and up ([`MemoryBus::set_link`]),
//! as `ip link set vcan0 down` does: each socket's next call fails with ENETDOWN, nothing is
//! carried meanwhile, and a socket reopens once the link is up again.

use super::transport::{FrameSink, FrameSource, SinkStats, SourceStats, TransportError};
use crate::can::frame::{Frame, TimedFrame};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use tokio::sync::mpsc;

struct Member {
    id: u64,
    tx: mpsc::Sender<TimedFrame>,
    dropped: Arc<AtomicU64>,
    /// Set when the link went down: the socket's next call says so once (as the kernel's
    /// pending socket error does).
    went_down: Arc<AtomicBool>,
    /// Wakes a socket waiting in `recv` when the link goes down.
    wake: Arc<tokio::sync::Notify>,
}

/// The bus; clone it to hand it around, [`MemoryBus::socket`] to attach.
///
/// Senders share the member list (a read lock): a sender descheduled mid-delivery (the bench, at
/// normal priority on a busy machine) does not hold up another (the virtual launcher, at real-time
/// priority), as a mutex would — a priority inversion that stalled the launcher for milliseconds.
#[derive(Clone)]
pub struct MemoryBus {
    members: Arc<RwLock<Vec<Member>>>,
    next_id: Arc<AtomicU64>,
    clock: Arc<dyn Fn() -> u64 + Send + Sync>,
    up: Arc<AtomicBool>,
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
            members: Arc::new(RwLock::new(Vec::new())),
            next_id: Arc::new(AtomicU64::new(0)),
            clock,
            up: Arc::new(AtomicBool::new(true)),
        }
    }

    /// Takes the link down (`false`) or up: down, frames go nowhere and every socket's next
    /// call fails with ENETDOWN.
    pub fn set_link(&self, up: bool) {
        let was = self.up.swap(up, Ordering::SeqCst);
        if was && !up {
            for m in self.members.read().expect("bus lock").iter() {
                m.went_down.store(true, Ordering::SeqCst);
                m.wake.notify_one();
            }
        }
    }

    pub fn link_up(&self) -> bool {
        self.up.load(Ordering::SeqCst)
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
        let went_down = Arc::new(AtomicBool::new(false));
        let wake = Arc::new(tokio::sync::Notify::new());
        self.members.write().expect("bus lock").push(Member {
            id,
            tx,
            dropped: dropped.clone(),
            went_down: went_down.clone(),
            wake: wake.clone(),
        });
        MemorySocket {
            bus: self.clone(),
            id,
            rx,
            dropped,
            went_down,
            wake,
            stats: SourceStats::default(),
            sink: SinkStats::default(),
        }
    }

    fn deliver(&self, from: u64, frame: &Frame) {
        if !self.link_up() {
            return;
        }
        let t_ns = (self.clock)();
        let mut closed = false;
        for m in self.members.read().expect("bus lock").iter().filter(|m| m.id != from) {
            match m.tx.try_send(TimedFrame { t_ns, frame: *frame }) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Closed(_)) => closed = true,
                Err(mpsc::error::TrySendError::Full(_)) => {
                    m.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        // A socket dropped: let it go (rare; the only writer besides attaching).
        if closed {
            self.members.write().expect("bus lock").retain(|m| !m.tx.is_closed());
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
    went_down: Arc<AtomicBool>,
    wake: Arc<tokio::sync::Notify>,
    stats: SourceStats,
    sink: SinkStats,
}

fn down(context: &'static str) -> TransportError {
    TransportError::Io {
        iface: "memory".into(),
        context,
        source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
    }
}

impl MemorySocket {
    /// The link went down since the last call: said once, like a socket's pending error.
    fn check_link(&self, context: &'static str) -> Result<(), TransportError> {
        if self.went_down.swap(false, Ordering::SeqCst) {
            return Err(down(context));
        }
        Ok(())
    }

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
        let wake = self.wake.clone();
        // A wake-up is only a reason to look at the link again (it may have been said already).
        let f = loop {
            self.check_link("recv")?;
            tokio::select! {
                f = self.rx.recv() => break f,
                _ = wake.notified() => {}
            }
        };
        if let Some(f) = &f {
            self.count(f);
        }
        Ok(f)
    }

    fn try_recv(&mut self) -> Result<Option<TimedFrame>, TransportError> {
        self.check_link("recv")?;
        Ok(self.take())
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        if !self.bus.link_up() {
            return Err(down("reopen"));
        }
        self.went_down.store(false, Ordering::SeqCst);
        Ok(())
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
        self.check_link("send")?;
        if !self.bus.link_up() {
            return Err(down("send"));
        }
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

    #[tokio::test]
    async fn fd_frames_cross_whole() {
        let bus = MemoryBus::with_clock(Arc::new(|| 7));
        let (mut a, mut b) = (bus.socket(4), bus.socket(4));
        let mut f = Frame::new_data(0x18DA_F110, true, true, &[0x5A; 64]).unwrap();
        f.brs = true;
        a.send(&f).await.unwrap();
        assert_eq!(b.take(), Some(TimedFrame { t_ns: 7, frame: f }));
    }
}
