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

use crate::bench::Record;
use crate::can::Codec;
use crate::topics;
use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::Message;

/// The default address: loopback only. Any other must be named on the command line.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// The WebSocket subprotocols spoken, preferred first (Foxglove offers both; they are the same
/// for what is used here: channels advertised with inline schemas).
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// Opcode of a server's binary message-data frame.
const OP_MESSAGE_DATA: u8 = 1;

/// How much each stage holds.
#[derive(Debug, Clone, Copy)]
pub struct Capacity {
    /// Records the bench may queue ahead of the feeder.
    pub queue: usize,
    /// Messages kept per viewer before its oldest is dropped. The default is about 1 s of the
    /// bench's traffic: a viewer that stalls longer misses messages, and the bench does not notice.
    pub viewer_backlog: usize,
    /// How long [`LiveView::finish`] lets viewers catch up before it closes them.
    pub drain: Duration,
}

impl Default for Capacity {
    fn default() -> Self {
        Capacity {
            queue: 1 << 18,
            viewer_backlog: 16_384,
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
        let hub = Arc::new(Hub::new(capacity.viewer_backlog));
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

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicked holder leaves plain data behind (queues, counters): keep serving it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

struct Channel {
    topic: String,
    advertisement: serde_json::Value,
}

/// What the feeder and the server share: the channels and the viewers.
///
/// Lock order: `channels`, then `viewers`, then a viewer's own locks.
struct Hub {
    /// Channel id = index + 1.
    channels: Mutex<Vec<Channel>>,
    viewers: Mutex<Vec<Arc<Viewer>>>,
    backlog: usize,
    messages: AtomicU64,
}

impl Hub {
    fn new(backlog: usize) -> Self {
        Hub {
            channels: Mutex::new(Vec::new()),
            viewers: Mutex::new(Vec::new()),
            backlog: backlog.max(1),
            messages: AtomicU64::new(0),
        }
    }

    /// The id of `topic`'s channel, created and advertised to every viewer if new.
    fn channel(&self, topic: &str) -> u32 {
        let mut channels = lock(&self.channels);
        if let Some(i) = channels.iter().position(|c| c.topic == topic) {
            return i as u32 + 1;
        }
        let id = channels.len() as u32 + 1;
        let schema = topics::schema(topic).to_string();
        let advertisement = json!({
            "id": id,
            "topic": topic,
            "encoding": "json",
            "schemaName": format!("launchbench{}", topic.replace('/', ".")),
            "schemaEncoding": "jsonschema",
            "schema": schema,
        });
        let advertise = json!({"op": "advertise", "channels": [&advertisement]}).to_string();
        channels.push(Channel {
            topic: topic.to_string(),
            advertisement,
        });
        for v in lock(&self.viewers).iter() {
            v.control(Message::text(advertise.clone()));
        }
        id
    }

    /// Puts a message in the outbox of every viewer subscribed to its channel.
    fn publish(&self, topic: &str, t_ns: u64, value: &serde_json::Value) {
        let channel = self.channel(topic);
        self.messages.fetch_add(1, Ordering::Relaxed);
        let mut payload: Option<Vec<u8>> = None;
        for v in lock(&self.viewers).iter() {
            let Some(sub) = lock(&v.subscriptions).get(&channel).copied() else {
                continue;
            };
            let payload = payload.get_or_insert_with(|| serde_json::to_vec(value).expect("JSON serialises"));
            let mut frame = Vec::with_capacity(13 + payload.len());
            frame.push(OP_MESSAGE_DATA);
            frame.extend_from_slice(&sub.to_le_bytes());
            frame.extend_from_slice(&t_ns.to_le_bytes());
            frame.extend_from_slice(payload);
            v.data(Message::binary(frame), self.backlog);
        }
    }

    /// Registers a new viewer and queues its greeting: serverInfo and every channel so far
    /// (under the channel lock, so no channel falls between the snapshot and the registration).
    fn join(&self, viewer: Arc<Viewer>) {
        let channels = lock(&self.channels);
        let info = json!({
            "op": "serverInfo",
            "name": "launchbench",
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": {"version": env!("CARGO_PKG_VERSION"), "viewerBacklog": self.backlog.to_string()},
            "sessionId": format!("{}", std::process::id()),
        });
        viewer.control(Message::text(info.to_string()));
        let all: Vec<&serde_json::Value> = channels.iter().map(|c| &c.advertisement).collect();
        viewer.control(Message::text(json!({"op": "advertise", "channels": all}).to_string()));
        lock(&self.viewers).push(viewer);
    }

    fn channel_exists(&self, id: u32) -> bool {
        id >= 1 && (id as usize) <= lock(&self.channels).len()
    }
}

/// One connected (or gone) viewer: its subscriptions, its outbox and its account.
struct Viewer {
    addr: SocketAddr,
    /// channel id → subscription id
    subscriptions: Mutex<HashMap<u32, u32>>,
    outbox: Mutex<Outbox>,
    wake: tokio::sync::Notify,
    offered: AtomicU64,
    sent: AtomicU64,
    lost: AtomicU64,
    /// A data message taken from the outbox and being written (0 or 1): lost if the write
    /// fails or is cut short.
    in_flight: AtomicU64,
}

#[derive(Default)]
struct Outbox {
    /// Protocol messages (greeting, advertisements, replies): never dropped, and few.
    control: VecDeque<Message>,
    /// Message data, bounded: the oldest goes first.
    data: VecDeque<Message>,
    /// Losses the viewer has not been told of yet, and when it was last told.
    untold: u64,
    told_at: Option<Instant>,
    gone: bool,
}

/// How often a viewer that keeps losing messages is told so.
const LOSS_STATUS_EVERY: Duration = Duration::from_secs(1);

impl Viewer {
    fn new(addr: SocketAddr) -> Self {
        Viewer {
            addr,
            subscriptions: Mutex::new(HashMap::new()),
            outbox: Mutex::new(Outbox::default()),
            wake: tokio::sync::Notify::new(),
            offered: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            lost: AtomicU64::new(0),
            in_flight: AtomicU64::new(0),
        }
    }

    fn control(&self, m: Message) {
        let mut o = lock(&self.outbox);
        if !o.gone {
            o.control.push_back(m);
            drop(o);
            self.wake.notify_one();
        }
    }

    fn data(&self, m: Message, backlog: usize) {
        let mut o = lock(&self.outbox);
        if o.gone {
            return;
        }
        self.offered.fetch_add(1, Ordering::Relaxed);
        if o.data.len() >= backlog {
            o.data.pop_front();
            o.untold += 1;
            self.lost.fetch_add(1, Ordering::Relaxed);
        }
        o.data.push_back(m);
        drop(o);
        self.wake.notify_one();
    }

    /// The next message to write: protocol messages first, then news of losses (at most once a
    /// second), then data. The flag says whether it is data (counted as sent once written).
    fn next(&self) -> Option<(Message, bool)> {
        let mut o = lock(&self.outbox);
        if let Some(m) = o.control.pop_front() {
            return Some((m, false));
        }
        if o.untold > 0 && o.told_at.is_none_or(|t| t.elapsed() >= LOSS_STATUS_EVERY) {
            let n = std::mem::take(&mut o.untold);
            o.told_at = Some(Instant::now());
            let lost = self.lost.load(Ordering::Relaxed);
            return Some((status(1, &format!(
                "launchbench: this viewer reads too slowly; {n} more messages dropped ({lost} in all). The recording has them all."
            )), false));
        }
        let m = o.data.pop_front()?;
        self.in_flight.store(1, Ordering::Relaxed);
        Some((m, true))
    }

    /// The data message in flight was written.
    fn delivered(&self) {
        self.in_flight.store(0, Ordering::Relaxed);
        self.sent.fetch_add(1, Ordering::Relaxed);
    }

    /// Marks it gone: what is still queued counts as lost and nothing more is queued.
    fn leave(&self) {
        lock(&self.subscriptions).clear();
        let mut o = lock(&self.outbox);
        o.gone = true;
        let undelivered = o.data.len() as u64 + self.in_flight.swap(0, Ordering::Relaxed);
        self.lost.fetch_add(undelivered, Ordering::Relaxed);
        o.data.clear();
        o.control.clear();
    }

    fn stats(&self) -> ViewerStats {
        let queued = lock(&self.outbox).data.len() as u64 + self.in_flight.load(Ordering::Relaxed);
        ViewerStats {
            addr: self.addr,
            offered: self.offered.load(Ordering::Relaxed),
            sent: self.sent.load(Ordering::Relaxed),
            lost: self.lost.load(Ordering::Relaxed),
            queued,
        }
    }

    /// Applies a client's text message; replies (warnings) go to the outbox.
    fn on_text(&self, hub: &Hub, text: &str) {
        let v: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => return self.control(status(2, &format!("launchbench: not JSON: {e}"))),
        };
        let ids = |key: &str| -> Vec<serde_json::Value> { v[key].as_array().cloned().unwrap_or_default() };
        match v["op"].as_str() {
            Some("subscribe") => {
                for s in ids("subscriptions") {
                    let (Some(id), Some(channel)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                        self.control(status(1, &format!("launchbench: bad subscription {s}")));
                        continue;
                    };
                    let (id, channel) = (id as u32, channel as u32);
                    if !hub.channel_exists(channel) {
                        self.control(status(1, &format!("launchbench: no channel {channel}")));
                        continue;
                    }
                    let mut subs = lock(&self.subscriptions);
                    if subs.values().any(|&s| s == id) {
                        drop(subs);
                        self.control(status(1, &format!("launchbench: subscription {id} already in use")));
                    } else {
                        subs.insert(channel, id);
                    }
                }
            }
            Some("unsubscribe") => {
                let gone: Vec<u64> = ids("subscriptionIds").iter().filter_map(|i| i.as_u64()).collect();
                lock(&self.subscriptions).retain(|_, id| !gone.contains(&(*id as u64)));
            }
            Some(op) => self.control(status(
                1,
                &format!("launchbench: '{op}' is not supported (a read-only live view)"),
            )),
            None => self.control(status(2, "launchbench: a message without \"op\"")),
        }
    }
}

/// A protocol status message (level 0 info, 1 warning, 2 error).
fn status(level: u8, message: &str) -> Message {
    Message::text(json!({"op": "status", "level": level, "message": message}).to_string())
}

/// Accepts viewers until closing; then lets them drain for up to `drain` and closes them.
async fn serve(
    listener: std::net::TcpListener,
    hub: Arc<Hub>,
    mut closing: tokio::sync::watch::Receiver<bool>,
    drain: Duration,
) {
    let Ok(listener) = tokio::net::TcpListener::from_std(listener) else {
        return;
    };
    let mut tasks = tokio::task::JoinSet::new();
    let for_viewers = closing.clone();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                match accepted {
                    Ok((stream, addr)) => {
                        let _ = stream.set_nodelay(true);
                        limit_send_buffer(&stream);
                        tasks.spawn(connection(stream, addr, hub.clone(), for_viewers.clone()));
                    }
                    // Out of descriptors, say: try again shortly rather than spin.
                    Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
                }
            }
            _ = closing.wait_for(|c| *c) => break,
        }
    }
    drop(listener);
    let _ = tokio::time::timeout(drain, async { while tasks.join_next().await.is_some() {} }).await;
    tasks.shutdown().await;
    // Viewers cut off by the deadline: their unsent messages are lost.
    for v in lock(&hub.viewers).iter() {
        v.leave();
    }
}

/// Bytes the kernel may hold for a viewer (it doubles what is asked). Fixed rather than
/// autotuned (up to megabytes): a stalled viewer's backlog then waits in its outbox, where it is
/// bounded and counted, instead of unseen in the kernel. 256 KiB is still far more than the
/// bench's traffic (about 1.5 MB/s) needs on a local network.
const SEND_BUFFER_BYTES: libc::c_int = 128 << 10;

fn limit_send_buffer(stream: &tokio::net::TcpStream) {
    use std::os::fd::AsRawFd;
    let size = SEND_BUFFER_BYTES;
    // SAFETY: a valid socket descriptor and a c_int option value of the size given.
    let _ = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

/// One viewer's connection: the handshake, then its reader and writer until either ends.
async fn connection(
    stream: tokio::net::TcpStream,
    addr: SocketAddr,
    hub: Arc<Hub>,
    mut closing: tokio::sync::watch::Receiver<bool>,
) {
    let negotiate = |req: &Request, mut res: Response| -> Result<Response, ErrorResponse> {
        let offered: Vec<String> = req
            .headers()
            .get_all("sec-websocket-protocol")
            .iter()
            .flat_map(|h| h.to_str().unwrap_or_default().split(','))
            .map(|s| s.trim().to_string())
            .collect();
        match SUBPROTOCOLS.iter().find(|p| offered.iter().any(|o| o == *p)) {
            Some(p) => {
                res.headers_mut()
                    .insert("sec-websocket-protocol", HeaderValue::from_static(p));
                Ok(res)
            }
            None => {
                let mut e = ErrorResponse::new(Some(format!(
                    "launchbench live view: speaks {} (open it in Foxglove: Open connection, Foxglove WebSocket)",
                    SUBPROTOCOLS.join(" or ")
                )));
                *e.status_mut() = tokio_tungstenite::tungstenite::http::StatusCode::BAD_REQUEST;
                Err(e)
            }
        }
    };
    // Viewers send only small JSON requests; a stalled handshake is dropped.
    let config = WebSocketConfig::default().max_message_size(Some(1 << 20));
    let handshake = tokio_tungstenite::accept_hdr_async_with_config(stream, negotiate, Some(config));
    let Ok(Ok(ws)) = tokio::time::timeout(Duration::from_secs(10), handshake).await else {
        return;
    };
    let viewer = Arc::new(Viewer::new(addr));
    hub.join(viewer.clone());
    let (mut sink, mut stream) = ws.split();
    let reader = async {
        while let Some(Ok(m)) = stream.next().await {
            match m {
                Message::Text(t) => viewer.on_text(&hub, &t),
                Message::Close(_) => break,
                _ => {}
            }
        }
    };
    let writer = async {
        loop {
            match viewer.next() {
                Some((m, is_data)) => {
                    if sink.send(m).await.is_err() {
                        return;
                    }
                    if is_data {
                        viewer.delivered();
                    }
                }
                // Drained after closing: say goodbye.
                None if *closing.borrow() => {
                    let _ = sink.send(Message::Close(None)).await;
                    return;
                }
                None => {
                    tokio::select! {
                        _ = viewer.wake.notified() => {}
                        _ = closing.changed() => {}
                    }
                }
            }
        }
    };
    tokio::select! {
        _ = reader => {}
        _ = writer => {}
    }
    viewer.leave();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hub(backlog: usize) -> Hub {
        Hub::new(backlog)
    }

    fn texts(v: &Viewer) -> Vec<serde_json::Value> {
        let mut out = Vec::new();
        while let Some((m, false)) = v.next() {
            out.push(serde_json::from_str(m.to_text().unwrap()).unwrap());
        }
        out
    }

    #[test]
    fn a_viewer_is_greeted_with_every_channel_and_told_of_new_ones() {
        let h = hub(4);
        h.channel("/twin");
        let v = Arc::new(Viewer::new("127.0.0.1:1".parse().unwrap()));
        h.join(v.clone());
        h.channel("/can/NEW");
        let t = texts(&v);
        assert_eq!(t[0]["op"], "serverInfo");
        assert_eq!(t[1]["channels"][0]["topic"], "/twin");
        assert_eq!(t[1]["channels"][0]["schemaEncoding"], "jsonschema");
        assert_eq!(t[2]["channels"][0]["topic"], "/can/NEW");
        assert_eq!(t[2]["channels"][0]["id"], 2);
    }

    #[test]
    fn message_data_goes_only_to_subscribers_in_the_protocol_layout() {
        let h = hub(4);
        let twin = h.channel("/twin");
        let (a, b) = (
            Arc::new(Viewer::new("127.0.0.1:1".parse().unwrap())),
            Arc::new(Viewer::new("127.0.0.1:2".parse().unwrap())),
        );
        h.join(a.clone());
        h.join(b.clone());
        a.on_text(
            &h,
            &json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": twin}]}).to_string(),
        );
        texts(&a);
        texts(&b);
        h.publish("/twin", 0x0102, &json!({"v_mps": 1.5}));
        let (m, is_data) = a.next().unwrap();
        assert!(is_data);
        let bytes = m.into_data();
        assert_eq!(bytes[0], OP_MESSAGE_DATA);
        assert_eq!(u32::from_le_bytes(bytes[1..5].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(bytes[5..13].try_into().unwrap()), 0x0102);
        assert_eq!(&bytes[13..], br#"{"v_mps":1.5}"#);
        assert!(b.next().is_none(), "not subscribed, nothing queued");
        a.on_text(&h, r#"{"op":"unsubscribe","subscriptionIds":[7]}"#);
        h.publish("/twin", 2, &json!({}));
        assert!(a.next().is_none());
        assert_eq!(h.messages.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn a_full_outbox_drops_the_oldest_counts_and_tells_the_viewer() {
        let h = hub(3);
        let twin = h.channel("/twin");
        let v = Arc::new(Viewer::new("127.0.0.1:1".parse().unwrap()));
        h.join(v.clone());
        v.on_text(
            &h,
            &json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": twin}]}).to_string(),
        );
        texts(&v);
        for i in 0..10u64 {
            h.publish("/twin", i, &json!({}));
        }
        let s = v.stats();
        assert_eq!((s.offered, s.lost, s.queued, s.sent), (10, 7, 3, 0));
        let (m, is_data) = v.next().unwrap();
        assert!(!is_data);
        let status: serde_json::Value = serde_json::from_str(m.to_text().unwrap()).unwrap();
        assert_eq!(
            (status["op"].as_str(), status["level"].as_u64()),
            (Some("status"), Some(1))
        );
        assert!(status["message"].as_str().unwrap().contains("7 more messages dropped"));
        // The newest three remain, in order.
        let times: Vec<u64> = std::iter::from_fn(|| v.next())
            .map(|(m, _)| {
                v.delivered();
                u64::from_le_bytes(m.into_data()[5..13].try_into().unwrap())
            })
            .collect();
        assert_eq!(times, [7, 8, 9]);
        // One queued, one taken but never written: both lost when the viewer goes.
        h.publish("/twin", 10, &json!({}));
        h.publish("/twin", 11, &json!({}));
        assert!(v.next().is_some());
        v.leave();
        let s = v.stats();
        assert_eq!((s.offered, s.sent, s.lost, s.queued), (12, 3, 9, 0));
    }

    #[test]
    fn bad_client_messages_get_a_status_reply_not_a_panic() {
        let h = hub(3);
        let v = Viewer::new("127.0.0.1:1".parse().unwrap());
        for bad in [
            "not json",
            "{}",
            r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":99}]}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":"x"}]}"#,
            r#"{"op":"advertise","channels":[]}"#,
            r#"{"op":"subscribe"}"#,
        ] {
            v.on_text(&h, bad);
        }
        let replies = texts(&v);
        assert_eq!(replies.len(), 5, "{replies:?}");
        assert!(replies.iter().all(|r| r["op"] == "status"));
        assert!(lock(&v.subscriptions).is_empty());
    }
}
