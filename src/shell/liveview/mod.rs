//! The live view (a shell): the bench's records served to Foxglove over its WebSocket protocol
//! (`foxglove.sdk.v1`, also offered as `foxglove.websocket.v1`), on the same topics, with the same
//! JSON messages and schemas as the recording.
//!
//! Three stages, none of which can hold up the one before it:
//! 1. the real-time path `push`es records into a bounded queue and never waits (overflow counted);
//! 2. a feeder thread turns them into messages ([`topics::message`], [`topics::decoded`]: one
//!    conversion for file and view) and puts each into the outbox of every viewer subscribed to
//!    its channel: a bounded queue per viewer that drops its oldest message when full, and counts;
//! 3. a server thread (its own tokio runtime) writes each outbox to its socket.
//!
//! So a slow or stuck viewer loses messages, counted per viewer (and told so by a protocol status
//! message), and nothing else does: not the bench, not the recording, not the other viewers.
//!
//! Why not the Foxglove SDK's server (the `foxglove` crate): it drops a slow client's oldest
//! messages the same way, but counts nothing and tells no one (0.30.3, `send_lossy` logs a
//! throttled line), so "a slow viewer loses messages, counted" cannot be met with it. The part of
//! the protocol a viewer needs (serverInfo, advertise, subscribe, unsubscribe, message data,
//! status) is small. The recording stays with [`crate::shell::recorder`] in any case: `replay` needs the
//! core's inputs in push order, crash-safe 100 ms chunks, attachments and drop counters.
//!
//! Here: the handle with stage 1's queue, and the feeder thread of stage 2. `hub` holds what the
//! feeder and the server share (channels, viewers and their outboxes); `server` is stage 3.

mod hub;
mod server;

use crate::bench::Record;
use crate::can::Codec;
use crate::topics;
use hub::{lock, Backlog, Hub};
use server::serve;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

/// The default address: loopback only. Any other must be named on the command line.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Viewers served at once by default.
pub const DEFAULT_MAX_VIEWERS: usize = 8;

/// Bytes of messages one viewer may have waiting by default.
pub const DEFAULT_VIEWER_BYTES: usize = 4 << 20;

/// Whether serving on `addr` reaches beyond this machine (anything but a loopback address).
pub fn is_public(addr: &SocketAddr) -> bool {
    !addr.ip().is_loopback()
}

/// The WebSocket subprotocols spoken, preferred first (Foxglove offers both; they are the same
/// for what is used here: channels advertised with inline schemas).
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// How much each stage holds.
#[derive(Debug, Clone, Copy)]
pub struct Capacity {
    /// Records the bench may queue ahead of the feeder.
    pub queue: usize,
    /// Messages kept per viewer before its oldest is dropped. The default is about 1 s of the
    /// bench's traffic: a viewer that stalls longer misses messages, and the bench does not notice.
    pub viewer_backlog: usize,
    /// Bytes kept per viewer, whatever the count: the bound on what a viewer that never reads
    /// costs (the default 4 MiB is a few seconds of the bench's traffic).
    pub viewer_bytes: usize,
    /// Viewers served at once; one more is turned away (HTTP 503, saying why) until one leaves.
    /// With [`Capacity::viewer_bytes`] this bounds the view's memory (default: 8 × 4 MiB).
    pub max_viewers: usize,
    /// How long [`LiveView::finish`] lets viewers catch up before it closes them.
    pub drain: Duration,
}

impl Default for Capacity {
    fn default() -> Self {
        Capacity {
            queue: 1 << 18,
            viewer_backlog: 16_384,
            viewer_bytes: DEFAULT_VIEWER_BYTES,
            max_viewers: DEFAULT_MAX_VIEWERS,
            drain: Duration::from_secs(1),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LiveViewError {
    #[error("live view on {addr}: {source}")]
    Start { addr: SocketAddr, source: std::io::Error },
}

/// One viewer's account. `offered = sent + lost + queued`; once it has gone, `queued` is 0
/// (what was still queued then counts as lost).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ViewerStats {
    pub addr: SocketAddr,
    /// Messages on its subscriptions put in its outbox.
    pub offered: u64,
    /// Messages written to its socket.
    pub sent: u64,
    /// Messages dropped because it read too slowly (or had not read them when it went).
    pub lost: u64,
    /// Messages waiting in its outbox (or being written) now.
    pub queued: u64,
}

/// The live view's account: its own queue and every viewer seen.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LiveViewStats {
    /// Messages the feeder produced (every channel, subscribed or not).
    pub messages: u64,
    /// Records the bench's queue to the view could not take (0 unless the feeder fell behind).
    pub queue_dropped: u64,
    /// Connected viewers and those gone, in the order they connected.
    pub viewers: Vec<ViewerStats>,
}

impl LiveViewStats {
    /// Messages lost by all viewers together.
    pub fn viewers_lost(&self) -> u64 {
        self.viewers.iter().map(|v| v.lost).sum()
    }
}

/// Handle to the live view.
pub struct LiveView {
    tx: Option<SyncSender<Record>>,
    queue_dropped: Arc<AtomicU64>,
    hub: Arc<Hub>,
    feeder: Option<std::thread::JoinHandle<()>>,
    server: Option<std::thread::JoinHandle<()>>,
    closing: tokio::sync::watch::Sender<bool>,
    addr: SocketAddr,
}

impl LiveView {
    /// Starts the server on `addr` (port 0: any free port) and the thread that feeds it.
    pub fn start(addr: SocketAddr, codec: Codec, capacity: Capacity) -> Result<Self, LiveViewError> {
        let err = |source| LiveViewError::Start { addr, source };
        let listener = std::net::TcpListener::bind(addr).map_err(err)?;
        listener.set_nonblocking(true).map_err(err)?;
        let local = listener.local_addr().map_err(err)?;
        let hub = Arc::new(Hub::new(
            Backlog {
                messages: capacity.viewer_backlog,
                bytes: capacity.viewer_bytes,
            },
            capacity.max_viewers,
        ));
        // Every topic the bench can produce is advertised from the start, so a viewer connected
        // before a firing can follow one-off channels such as /trials; anything else is added
        // (and advertised) with its first message.
        for topic in topics::TOPICS {
            hub.channel(topic);
        }
        for m in codec.messages() {
            hub.channel(&format!("/can/{}", m.name));
        }
        let (closing, closing_rx) = tokio::sync::watch::channel(false);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(err)?;
        let server_hub = hub.clone();
        let server = std::thread::Builder::new()
            .name("live-view-server".into())
            .spawn(move || rt.block_on(serve(listener, server_hub, closing_rx, capacity.drain)))
            .map_err(err)?;
        let (tx, rx) = sync_channel::<Record>(capacity.queue.max(1));
        let feeder_hub = hub.clone();
        let feeder = std::thread::Builder::new()
            .name("live-view".into())
            .spawn(move || {
                let mut values = Vec::new();
                for r in rx {
                    let (topic, t_ns, value) = topics::message(&r);
                    feeder_hub.publish(topic, t_ns, &value);
                    if let Some((topic, t_ns, signals)) = topics::decoded(&r, &codec, &mut values) {
                        feeder_hub.publish(&topic, t_ns, &signals);
                    }
                }
            })
            .map_err(err)?;
        Ok(LiveView {
            tx: Some(tx),
            queue_dropped: Arc::new(AtomicU64::new(0)),
            hub,
            feeder: Some(feeder),
            server: Some(server),
            closing,
            addr: local,
        })
    }

    /// The address it listens on (with the port chosen for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn port(&self) -> u16 {
        self.addr.port()
    }

    /// Queues a record without waiting; a full queue drops it and counts.
    #[inline]
    pub fn push(&self, r: &Record) {
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(r.clone()) {
                self.queue_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// The account so far.
    pub fn stats(&self) -> LiveViewStats {
        LiveViewStats {
            messages: self.hub.messages.load(Ordering::Relaxed),
            queue_dropped: self.queue_dropped.load(Ordering::Relaxed),
            viewers: lock(&self.hub.viewers).iter().map(|v| v.stats()).collect(),
        }
    }

    /// Serves what is queued, lets the viewers catch up for up to [`Capacity::drain`], closes
    /// them and stops; returns the final account.
    pub fn finish(mut self) -> LiveViewStats {
        drop(self.tx.take());
        if let Some(t) = self.feeder.take() {
            let _ = t.join();
        }
        let _ = self.closing.send(true);
        if let Some(t) = self.server.take() {
            let _ = t.join();
        }
        self.stats()
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        // Without `finish` (an error path): stop serving without waiting for anyone.
        drop(self.tx.take());
        let _ = self.closing.send(true);
    }
}
