//! The live view (a shell): the bench's records served to Foxglove over its WebSocket protocol,
//! on the same topics, with the same JSON messages and schemas as the recording.
//!
//! The real-time path only `push`es into a bounded queue (like the recorder) and never waits:
//! what the queue cannot take is counted. A thread of its own turns records into messages
//! ([`recorder::message`], [`recorder::decoded`]: one conversion for file and view) and logs
//! them to Foxglove SDK channels; the SDK's server keeps a bounded backlog per client and drops
//! the oldest messages of a client that does not read, so a slow or stuck viewer loses messages
//! and nothing else does.
//!
//! The recording stays with [`crate::recorder`], not the SDK's MCAP writer: it holds what
//! `replay` needs in push order with crash-safe 100 ms chunks, attachments and drop counters.

use crate::bench::core::Record;
use crate::can::Codec;
use crate::recorder;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;

/// The default address: loopback only. Any other must be named on the command line.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages the server keeps per client before it drops the oldest (about 1 s of the bench's
/// traffic: a viewer that stalls longer misses messages, the bench does not notice).
const CLIENT_BACKLOG: usize = 16_384;

#[derive(Debug, thiserror::Error)]
pub enum LiveViewError {
    #[error("live view on {addr}: {message}")]
    Start { addr: SocketAddr, message: String },
}

/// Handle to the live view.
pub struct LiveView {
    tx: Option<SyncSender<Record>>,
    dropped: Arc<AtomicU64>,
    sent: Arc<AtomicU64>,
    thread: Option<std::thread::JoinHandle<()>>,
    port: u16,
    addr: SocketAddr,
    _server: foxglove::WebSocketServerHandle,
}

impl LiveView {
    /// Starts the server on `addr` (port 0: any free port) and the thread that feeds it.
    pub fn start(addr: SocketAddr, codec: Codec, queue: usize) -> Result<Self, LiveViewError> {
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name("launchbench")
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .start_blocking()
            .map_err(|e| LiveViewError::Start {
                addr,
                message: e.to_string(),
            })?;
        let port = server.port();
        let (tx, rx) = sync_channel::<Record>(queue);
        let dropped = Arc::new(AtomicU64::new(0));
        let sent = Arc::new(AtomicU64::new(0));
        let sent_by_thread = sent.clone();
        let thread = std::thread::Builder::new()
            .name("live-view".into())
            .spawn(move || {
                let mut channels: HashMap<String, Arc<RawChannel>> = HashMap::new();
                let mut values = Vec::new();
                let mut log = |topic: &str, t_ns: u64, value: &serde_json::Value| {
                    let channel = channels.entry(topic.to_string()).or_insert_with(|| {
                        let schema = serde_json::to_vec(&recorder::schema(topic)).expect("schema");
                        ChannelBuilder::new(topic)
                            .context(&ctx)
                            .message_encoding("json")
                            .schema(Schema::new(
                                format!("launchbench{}", topic.replace('/', ".")),
                                "jsonschema",
                                schema,
                            ))
                            .build_raw()
                            .expect("a new topic")
                    });
                    let bytes = serde_json::to_vec(value).expect("JSON serialises");
                    channel.log_with_meta(&bytes, PartialMetadata::with_log_time(t_ns));
                    sent_by_thread.fetch_add(1, Ordering::Relaxed);
                };
                for r in rx {
                    let (topic, t_ns, value) = recorder::message(&r);
                    log(topic, t_ns, &value);
                    if let Some((topic, t_ns, signals)) = recorder::decoded(&r, &codec, &mut values) {
                        log(&topic, t_ns, &signals);
                    }
                }
            })
            .map_err(|e| LiveViewError::Start {
                addr,
                message: e.to_string(),
            })?;
        Ok(LiveView {
            tx: Some(tx),
            dropped,
            sent,
            thread: Some(thread),
            port,
            addr,
            _server: server,
        })
    }

    /// The port it listens on (useful with port 0).
    pub fn port(&self) -> u16 {
        self.port
    }

    pub fn addr(&self) -> SocketAddr {
        SocketAddr::new(self.addr.ip(), self.port)
    }

    /// Queues a record without waiting; a full queue drops it and counts.
    #[inline]
    pub fn push(&self, r: &Record) {
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(r.clone()) {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Records the view's queue could not take.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Messages handed to the server.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Stops feeding the server (after what is queued); the server stops when this is dropped.
    pub fn finish(mut self) {
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
