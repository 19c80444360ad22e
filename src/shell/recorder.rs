//! The MCAP recorder (a shell): the bench's records, written on a thread of their own.
//!
//! The real-time path only `push`es into a bounded queue; what the queue cannot take is counted
//! (and that count must stay 0). The writer thread turns records into JSON messages on
//! Foxglove-friendly topics (JSON Schema per channel, so Foxglove can plot every field), decodes
//! raw frames into per-message signal topics itself (off the hot path), and finishes a
//! zstd-compressed chunk at least every flush interval, so a crash (SIGKILL, power) loses at most
//! that interval and the file reads back up to there. `finish` writes the summary section.
//!
//! Log time of every message = the kernel receive timestamp of the frame it came from.
//!
//! Topics: `/can/raw` (every received frame, error frames too), `/can/sent` (frames the bench
//! sent), `/can/<MESSAGE>` (decoded signals), `/estimate/upper`, `/estimate/lower`, `/twin`,
//! `/tube` (the warn tube's edges around the twin),
//! `/residuals`, `/flags`, `/events`, `/status`, `/trials`, `/session` (counters), and the core's
//! other inputs: `/bench/clock` (every tick) and `/bench/uav_mass` (what `replay` needs).
//! Attachments: the bench config and the DBC as loaded. Metadata `launchbench`: version, config
//! and DBC SHA-256, origin, interface.

use crate::bench::Record;
use crate::can::codec::Codec;
use crate::protocol::ids;
use crate::topics::{decoded, message, schema};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: MCAP: {source}")]
    Mcap { path: String, source: mcap::McapError },
    #[error("recorder thread panicked")]
    Panicked,
    #[error("{path}: not an MCAP recording ({why})")]
    NotARecording { path: String, why: String },
}

/// Session counters written to `/session` at every flush and at the end.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SessionStats {
    pub frames_received: u64,
    pub frames_dropped: u64,
    pub recorder_dropped: u64,
    pub messages_written: u64,
}

enum Msg {
    Record(Record),
    Stats(SessionStats),
}

/// What the recording is about (metadata).
#[derive(Debug, Clone, Default)]
pub struct RecordingInfo {
    pub config_name: String,
    pub config_text: String,
    pub dbc_text: String,
    pub interface: String,
    pub notes: String,
    /// More text attachments: (name, text), e.g. a campaign's plan.toml.
    pub attachments: Vec<(String, String)>,
}

pub fn sha256_hex(data: &[u8]) -> String {
    format!("{:x}", Sha256::digest(data))
}

/// Handle to the writer thread.
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    dropped: Arc<AtomicU64>,
    handle: Option<std::thread::JoinHandle<Result<u64, RecorderError>>>,
    path: PathBuf,
}

impl Recorder {
    /// Creates `path` and starts the writer; `queue` records may wait, flushes every `flush`.
    pub fn create(
        path: &Path,
        info: RecordingInfo,
        codec: Codec,
        queue: usize,
        flush: Duration,
    ) -> Result<Self, RecorderError> {
        let p = path.display().to_string();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RecorderError::Io {
                path: dir.display().to_string(),
                source,
            })?;
        }
        let file = File::create(path).map_err(|source| RecorderError::Io {
            path: p.clone(),
            source,
        })?;
        let mut w = Writer::new(BufWriter::new(file), &p, codec)?;
        w.header(&info)?;
        let (tx, rx) = sync_channel::<Msg>(queue);
        let dropped = Arc::new(AtomicU64::new(0));
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut last_flush = Instant::now();
                loop {
                    match rx.recv_timeout(flush) {
                        Ok(Msg::Record(r)) => w.record(&r)?,
                        Ok(Msg::Stats(s)) => w.stats(s)?,
                        Err(RecvTimeoutError::Timeout) => {}
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    if last_flush.elapsed() >= flush {
                        w.flush()?;
                        last_flush = Instant::now();
                    }
                }
                w.finish()
            })
            .map_err(|source| RecorderError::Io { path: p, source })?;
        Ok(Recorder {
            tx: Some(tx),
            dropped,
            handle: Some(handle),
            path: path.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Queues a record without waiting; a full queue drops it and counts.
    #[inline]
    pub fn push(&self, r: Record) {
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(Msg::Record(r)) {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Queues the session counters (waits: they are rare and must not be lost).
    pub fn stats(&self, mut s: SessionStats) {
        s.recorder_dropped = self.dropped();
        if let Some(tx) = &self.tx {
            let _ = tx.send(Msg::Stats(s));
        }
    }

    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Writes the end of the file; returns the number of messages written.
    pub fn finish(mut self, final_stats: SessionStats) -> Result<u64, RecorderError> {
        self.stats(final_stats);
        drop(self.tx.take());
        self.handle
            .take()
            .expect("joined once")
            .join()
            .map_err(|_| RecorderError::Panicked)?
    }
}

struct Writer {
    mcap: mcap::Writer<BufWriter<File>>,
    path: String,
    codec: Codec,
    channels: HashMap<String, u16>,
    sequence: HashMap<u16, u32>,
    values: Vec<f64>,
    written: u64,
}

impl Writer {
    fn new(out: BufWriter<File>, path: &str, codec: Codec) -> Result<Self, RecorderError> {
        let mcap = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("launchbench ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(1 << 20))
            .create(out)
            .map_err(|source| RecorderError::Mcap {
                path: path.into(),
                source,
            })?;
        Ok(Writer {
            mcap,
            path: path.into(),
            codec,
            channels: HashMap::new(),
            sequence: HashMap::new(),
            values: Vec::new(),
            written: 0,
        })
    }

    fn err(&self) -> impl Fn(mcap::McapError) -> RecorderError + '_ {
        move |source| RecorderError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn header(&mut self, info: &RecordingInfo) -> Result<(), RecorderError> {
        let mut meta = BTreeMap::new();
        meta.insert("software".into(), format!("launchbench {}", env!("CARGO_PKG_VERSION")));
        meta.insert("config".into(), info.config_name.clone());
        meta.insert("config_sha256".into(), sha256_hex(info.config_text.as_bytes()));
        meta.insert("dbc_sha256".into(), sha256_hex(info.dbc_text.as_bytes()));
        meta.insert("interface".into(), info.interface.clone());
        meta.insert("notes".into(), info.notes.clone());
        let r = self.mcap.write_metadata(&mcap::records::Metadata {
            name: "launchbench".into(),
            metadata: meta,
        });
        r.map_err(self.err())?;
        let now = crate::shell::unix_time_ns();
        let base = [
            ("bench-config.toml", "application/toml", &info.config_text),
            ("launcher.dbc", "text/plain", &info.dbc_text),
        ];
        let extra = info.attachments.iter().map(|(n, t)| (n.as_str(), "text/plain", t));
        for (name, media, data) in base.into_iter().chain(extra) {
            let a = mcap::Attachment {
                log_time: now,
                create_time: now,
                name: name.into(),
                media_type: media.into(),
                data: std::borrow::Cow::Borrowed(data.as_bytes()),
            };
            let r = self.mcap.attach(&a);
            r.map_err(self.err())?;
        }
        Ok(())
    }

    fn channel(&mut self, topic: &str) -> Result<u16, RecorderError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_text = serde_json::to_vec(&schema(topic)).expect("schema serialises");
        let name = format!("launchbench{}", topic.replace('/', "."));
        let sid = self
            .mcap
            .add_schema(&name, "jsonschema", &schema_text)
            .map_err(|source| RecorderError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        let id = self
            .mcap
            .add_channel(sid, topic, "json", &BTreeMap::new())
            .map_err(|source| RecorderError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write(&mut self, topic: &str, t_ns: u64, value: &serde_json::Value) -> Result<(), RecorderError> {
        let channel_id = self.channel(topic)?;
        let seq = self.sequence.entry(channel_id).or_insert(0);
        *seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: t_ns,
            publish_time: t_ns,
        };
        let data = serde_json::to_vec(value).expect("JSON serialises");
        let r = self.mcap.write_to_known_channel(&header, &data);
        r.map_err(self.err())?;
        self.written += 1;
        Ok(())
    }

    fn record(&mut self, r: &Record) -> Result<(), RecorderError> {
        let (topic, t_ns, value) = message(r);
        self.write(topic, t_ns, &value)?;
        if let Some((topic, t_ns, signals)) = decoded(r, &self.codec, &mut self.values) {
            self.write(&topic, t_ns, &signals)?;
        }
        Ok(())
    }

    fn stats(&mut self, mut s: SessionStats) -> Result<(), RecorderError> {
        s.messages_written = self.written;
        let t = crate::shell::unix_time_ns();
        self.write("/session", t, &serde_json::to_value(s).expect("stats"))?;
        self.flush()
    }

    fn flush(&mut self) -> Result<(), RecorderError> {
        let r = self.mcap.flush();
        r.map_err(self.err())
    }

    fn finish(mut self) -> Result<u64, RecorderError> {
        let r = self.mcap.finish();
        r.map_err(self.err())?;
        Ok(self.written)
    }
}

/// What `inspect` reports of a recording.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Inspection {
    pub channels: BTreeMap<String, u64>,
    pub messages: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub trials: Vec<serde_json::Value>,
    pub session: Option<SessionStats>,
    pub metadata: BTreeMap<String, String>,
    /// Set when the file ends early (a crash): where reading stopped and why.
    pub truncated: Option<String>,
    /// From a sensor frame's kernel timestamp to the first BENCH_STATUS sent after the core took
    /// it (records are in the order the core saw them), over the session.
    pub status_latency: Option<LatencySummary>,
}

/// Percentiles of a latency, in milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct LatencySummary {
    pub count: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl LatencySummary {
    pub fn of(mut ns: Vec<u64>) -> Option<Self> {
        if ns.is_empty() {
            return None;
        }
        ns.sort_unstable();
        let q = |f: f64| ns[((ns.len() - 1) as f64 * f).round() as usize] as f64 * 1e-6;
        Some(LatencySummary {
            count: ns.len(),
            p50_ms: q(0.5),
            p99_ms: q(0.99),
            max_ms: q(1.0),
        })
    }
}

/// Reads a recording, finished or cut short.
pub fn inspect(path: &Path) -> Result<Inspection, RecorderError> {
    let p = path.display().to_string();
    let buf = std::fs::read(path).map_err(|source| RecorderError::Io {
        path: p.clone(),
        source,
    })?;
    // A file that does not start with MCAP's magic (or has no message at all) is not a
    // recording, however it is named: say so, rather than list an empty one.
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    if !buf.starts_with(MAGIC) {
        let why = if buf.is_empty() {
            "the file is empty".to_string()
        } else if buf.len() < MAGIC.len() && MAGIC.starts_with(&buf) {
            format!("only {} bytes of its header", buf.len())
        } else {
            "its first bytes are not MCAP's magic".to_string()
        };
        return Err(RecorderError::NotARecording { path: p, why });
    }
    let mut out = Inspection::default();
    let (mut pending, mut latencies): (Vec<u64>, Vec<u64>) = (Vec::new(), Vec::new());
    let stream =
        mcap::MessageStream::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into()).map_err(|source| {
            RecorderError::Mcap {
                path: p.clone(),
                source,
            }
        })?;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) if out.messages == 0 => {
                return Err(RecorderError::NotARecording {
                    path: p,
                    why: format!("no message could be read: {e}"),
                })
            }
            Err(e) => {
                out.truncated = Some(format!("reading stopped: {e}"));
                break;
            }
        };
        out.messages += 1;
        *out.channels.entry(m.channel.topic.clone()).or_insert(0) += 1;
        if m.channel.topic != "/session" {
            out.start_ns = Some(out.start_ns.map_or(m.log_time, |s: u64| s.min(m.log_time)));
            out.end_ns = Some(out.end_ns.map_or(m.log_time, |s: u64| s.max(m.log_time)));
        }
        match m.channel.topic.as_str() {
            "/can/raw" | "/can/sent" => {
                let id = serde_json::from_slice::<serde_json::Value>(&m.data)
                    .ok()
                    .and_then(|v| v["id"].as_u64());
                match (m.channel.topic.as_str(), id) {
                    ("/can/raw", Some(id)) if ids::CLOCKED_SENSORS.iter().any(|&s| s as u64 == id) => {
                        pending.push(m.log_time)
                    }
                    ("/can/sent", Some(id)) if id == ids::BENCH_STATUS as u64 => {
                        latencies.extend(pending.drain(..).map(|t| m.log_time.saturating_sub(t)));
                    }
                    _ => {}
                }
            }
            "/trials" => out
                .trials
                .push(serde_json::from_slice(&m.data).unwrap_or(serde_json::Value::Null)),
            "/session" => out.session = serde_json::from_slice(&m.data).ok(),
            _ => {}
        }
    }
    // Metadata records, scanned linearly (works on a cut file too).
    if let Ok(reader) = mcap::read::LinearReader::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into()) {
        // Stop at the first damaged record: the reader would report it again and again.
        for rec in reader.map_while(Result::ok) {
            if let mcap::records::Record::Metadata(md) = rec {
                out.metadata.extend(md.metadata.clone());
            }
        }
    }
    out.status_latency = LatencySummary::of(latencies);
    if out.truncated.is_none() && !buf.ends_with(mcap::MAGIC) {
        out.truncated = Some("no footer: the file was not finished (crash or still being written)".into());
    }
    Ok(out)
}
