//! What the feeder and the server share: the channels (one per topic, advertised with its
//! schema) and the viewers, each with its subscriptions, its bounded outbox (the oldest message
//! goes first when full) and its account. The feeder publishes into the outboxes; the server's
//! connections drain them and apply the viewers' requests.

use super::ViewerStats;
use crate::topics;
use serde_json::json;
use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// Opcode of a server's binary message-data frame.
const OP_MESSAGE_DATA: u8 = 1;

pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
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
pub(super) struct Hub {
    /// Channel id = index + 1.
    channels: Mutex<Vec<Channel>>,
    pub(super) viewers: Mutex<Vec<Arc<Viewer>>>,
    backlog: Backlog,
    pub(super) messages: AtomicU64,
    /// Viewers connected (or being greeted) now, and the most there may be.
    active: AtomicUsize,
    max_viewers: usize,
}

/// How much one viewer's outbox holds before its oldest message goes: a count, and bytes (so
/// that large messages cannot make the count's worth a lot of memory).
#[derive(Debug, Clone, Copy)]
pub(super) struct Backlog {
    pub(super) messages: usize,
    pub(super) bytes: usize,
}

impl Hub {
    pub(super) fn new(backlog: Backlog, max_viewers: usize) -> Self {
        Hub {
            channels: Mutex::new(Vec::new()),
            viewers: Mutex::new(Vec::new()),
            backlog: Backlog {
                messages: backlog.messages.max(1),
                bytes: backlog.bytes.max(1),
            },
            messages: AtomicU64::new(0),
            active: AtomicUsize::new(0),
            max_viewers,
        }
    }

    /// A place for one more viewer, if there is one (given back with [`Hub::exit`]).
    pub(super) fn enter(&self) -> bool {
        self.active
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < self.max_viewers).then_some(n + 1)
            })
            .is_ok()
    }

    pub(super) fn exit(&self) {
        self.active.fetch_sub(1, Ordering::AcqRel);
    }

    pub(super) fn max_viewers(&self) -> usize {
        self.max_viewers
    }

    /// The id of `topic`'s channel, created and advertised to every viewer if new.
    pub(super) fn channel(&self, topic: &str) -> u32 {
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
    pub(super) fn publish(&self, topic: &str, t_ns: u64, value: &serde_json::Value) {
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
    pub(super) fn join(&self, viewer: Arc<Viewer>) {
        let channels = lock(&self.channels);
        let info = json!({
            "op": "serverInfo",
            "name": "launchbench",
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": {
                "version": env!("CARGO_PKG_VERSION"),
                "viewerBacklog": self.backlog.messages.to_string(),
                "viewerBacklogBytes": self.backlog.bytes.to_string(),
            },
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
pub(super) struct Viewer {
    addr: SocketAddr,
    /// channel id → subscription id
    subscriptions: Mutex<HashMap<u32, u32>>,
    outbox: Mutex<Outbox>,
    pub(super) wake: tokio::sync::Notify,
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
    /// Message data, bounded in count and bytes: the oldest goes first.
    data: VecDeque<Message>,
    /// The bytes of `data`.
    bytes: usize,
    /// Losses the viewer has not been told of yet, and when it was last told.
    untold: u64,
    told_at: Option<Instant>,
    gone: bool,
}

/// Replies (status messages) a viewer may have waiting: one that keeps sending requests and
/// never reads gets no more until it reads (its requests are still applied).
const MAX_REPLIES: usize = 256;

/// How often a viewer that keeps losing messages is told so.
const LOSS_STATUS_EVERY: Duration = Duration::from_secs(1);

impl Viewer {
    pub(super) fn new(addr: SocketAddr) -> Self {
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

    /// A reply to the viewer's request: queued unless it already has many waiting.
    fn reply(&self, m: Message) {
        if lock(&self.outbox).control.len() < MAX_REPLIES {
            self.control(m);
        }
    }

    fn data(&self, m: Message, backlog: Backlog) {
        let mut o = lock(&self.outbox);
        if o.gone {
            return;
        }
        self.offered.fetch_add(1, Ordering::Relaxed);
        let len = m.len();
        while !o.data.is_empty() && (o.data.len() >= backlog.messages || o.bytes + len > backlog.bytes) {
            if let Some(old) = o.data.pop_front() {
                o.bytes -= old.len();
            }
            o.untold += 1;
            self.lost.fetch_add(1, Ordering::Relaxed);
        }
        o.bytes += len;
        o.data.push_back(m);
        drop(o);
        self.wake.notify_one();
    }

    /// The next message to write: protocol messages first, then news of losses (at most once a
    /// second), then data. The flag says whether it is data (counted as sent once written).
    pub(super) fn next(&self) -> Option<(Message, bool)> {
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
        o.bytes -= m.len();
        self.in_flight.store(1, Ordering::Relaxed);
        Some((m, true))
    }

    /// The data message in flight was written.
    pub(super) fn delivered(&self) {
        self.in_flight.store(0, Ordering::Relaxed);
        self.sent.fetch_add(1, Ordering::Relaxed);
    }

    /// Marks it gone: what is still queued counts as lost and nothing more is queued.
    pub(super) fn leave(&self) {
        lock(&self.subscriptions).clear();
        let mut o = lock(&self.outbox);
        o.gone = true;
        let undelivered = o.data.len() as u64 + self.in_flight.swap(0, Ordering::Relaxed);
        self.lost.fetch_add(undelivered, Ordering::Relaxed);
        o.data.clear();
        o.bytes = 0;
        o.control.clear();
    }

    pub(super) fn stats(&self) -> ViewerStats {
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
    pub(super) fn on_text(&self, hub: &Hub, text: &str) {
        let v: serde_json::Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => {
                return self.reply(status(
                    2,
                    &format!("launchbench: not JSON: {}", crate::excerpt::excerpt(&e.to_string())),
                ))
            }
        };
        let ids = |key: &str| -> Vec<serde_json::Value> { v[key].as_array().cloned().unwrap_or_default() };
        match v["op"].as_str() {
            Some("subscribe") => {
                for s in ids("subscriptions") {
                    let (Some(id), Some(channel)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                        self.reply(status(
                            1,
                            &format!(
                                "launchbench: bad subscription {}",
                                crate::excerpt::excerpt(&s.to_string())
                            ),
                        ));
                        continue;
                    };
                    let (id, channel) = (id as u32, channel as u32);
                    if !hub.channel_exists(channel) {
                        self.reply(status(1, &format!("launchbench: no channel {channel}")));
                        continue;
                    }
                    let mut subs = lock(&self.subscriptions);
                    if subs.values().any(|&s| s == id) {
                        drop(subs);
                        self.reply(status(1, &format!("launchbench: subscription {id} already in use")));
                    } else {
                        subs.insert(channel, id);
                    }
                }
            }
            Some("unsubscribe") => {
                let gone: Vec<u64> = ids("subscriptionIds").iter().filter_map(|i| i.as_u64()).collect();
                lock(&self.subscriptions).retain(|_, id| !gone.contains(&(*id as u64)));
            }
            Some(op) => self.reply(status(
                1,
                &format!(
                    "launchbench: '{}' is not supported (a read-only live view)",
                    crate::excerpt::excerpt(op)
                ),
            )),
            None => self.reply(status(2, "launchbench: a message without \"op\"")),
        }
    }
}

/// A protocol status message (level 0 info, 1 warning, 2 error).
fn status(level: u8, message: &str) -> Message {
    Message::text(json!({"op": "status", "level": level, "message": message}).to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hub(backlog: usize) -> Hub {
        Hub::new(
            Backlog {
                messages: backlog,
                bytes: 1 << 20,
            },
            8,
        )
    }

    /// A viewer that joined `h` and subscribed to `/twin` (subscription 1), its greeting read.
    fn subscribed_to_twin(h: &Hub) -> Arc<Viewer> {
        let twin = h.channel("/twin");
        let v = Arc::new(Viewer::new("127.0.0.1:1".parse().unwrap()));
        h.join(v.clone());
        v.on_text(
            h,
            &json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": twin}]}).to_string(),
        );
        texts(&v);
        v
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
        let v = subscribed_to_twin(&h);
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
    fn an_outbox_is_bounded_in_bytes_and_replies_too() {
        let h = Hub::new(
            Backlog {
                messages: 1000,
                bytes: 1000,
            },
            1,
        );
        assert!(h.enter() && !h.enter(), "one viewer at most");
        h.exit();
        assert!(h.enter());
        let v = subscribed_to_twin(&h);
        let big = json!({"x": "y".repeat(300)});
        for i in 0..10u64 {
            h.publish("/twin", i, &big);
        }
        let s = v.stats();
        // About 320 bytes each: three fit in 1000.
        assert_eq!((s.offered, s.queued, s.lost), (10, 3, 7), "{s:?}");
        assert!(lock(&v.outbox).bytes <= 1000);
        // A viewer that sends nonsense and never reads gets a bounded number of replies.
        for _ in 0..10 * MAX_REPLIES {
            v.on_text(&h, "{}");
        }
        assert_eq!(lock(&v.outbox).control.len(), MAX_REPLIES);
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
