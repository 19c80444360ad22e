//! The MCAP recorder (a shell): the bench's records, written on a thread of their own.
//!
//! The real-time path only `push`es into a bounded queue; what the queue cannot take is counted
//! (and that count must stay 0). The writer thread turns records into JSON messages on
//! Foxglove-friendly topics (JSON Schema per channel, so Foxglove can plot every field), decodes
//! raw frames into per-message signal topics itself (off the hot path), and finishes a
//! zstd-compressed chunk at least every flush interval, so a crash (SIGKILL, power) loses at most
//! that interval and the file reads back up to there. `finish` writes the summary section.
//!
//! A write that fails (a full disk: ENOSPC; any I/O error) stops the recording cleanly: the file
//! is cut back to the end of the last chunk written whole, so it reads back to there; it is said
//! at once on stderr; what comes after is counted, not written; and `finish` returns
//! [`RecorderError::Incomplete`] with the account, so the caller can still print its verdicts.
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
use crate::shell::output;
use crate::topics::{decoded, message, schema};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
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
    #[error("{path}: the recording is incomplete: {cause}; it reads back up to its last whole chunk ({good_bytes} bytes); {cut_messages} messages of the chunk being written were lost and {unwritten} records after it were not written")]
    Incomplete {
        path: String,
        cause: String,
        good_bytes: u64,
        /// Messages written into the chunk that could not be finished.
        cut_messages: u64,
        /// Records (and session counters) that came after the stop.
        unwritten: u64,
    },
}

/// Where a recording goes: a file, or (tests) anything that writes and seeks.
pub trait Sink: Write + Seek + Send {
    /// Cuts the output back to its first `len` bytes, dropping what is still buffered: after a
    /// failed write, so that it ends where the last whole chunk did.
    fn cut(self: Box<Self>, len: u64) -> std::io::Result<()>;

    /// Makes what was written durable (after the footer: the recording is whole on disk before
    /// it is called finished).
    fn sync(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Sink for BufWriter<File> {
    fn cut(self: Box<Self>, len: u64) -> std::io::Result<()> {
        // Not `into_inner`: that would try to write the buffer once more.
        let (file, _unwritten) = self.into_parts();
        // Shrinking needs no space, so this works on a full disk too.
        file.set_len(len)
    }

    fn sync(&mut self) -> std::io::Result<()> {
        self.get_ref().sync_all()
    }
}

/// The sink with its position kept (shared with the writer, which cannot ask the MCAP writer).
struct Counted {
    inner: Box<dyn Sink>,
    pos: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.pos.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        let p = self.inner.seek(to)?;
        self.pos.store(p, Ordering::Relaxed);
        Ok(p)
    }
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
    /// More metadata: the session's identity, command, start and ledger key
    /// (`ledger::IDENTITY_KEYS`), which `ledger rebuild` reads back.
    pub metadata: Vec<(&'static str, String)>,
}

pub fn sha256_hex(data: &[u8]) -> String {
    format!("{:x}", Sha256::digest(data))
}

/// Handle to the writer thread.
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    dropped: Arc<AtomicU64>,
    /// Records not written because the recording had stopped (a failed write).
    unwritten: Arc<AtomicU64>,
    handle: Option<std::thread::JoinHandle<Result<u64, RecorderError>>>,
    path: PathBuf,
    /// Until the recording is put in place: its temporary name beside `path`, and whether a file
    /// already at `path` may be replaced then.
    pending: std::sync::Mutex<Option<(PathBuf, bool)>>,
}

impl Recorder {
    /// Creates `path` and starts the writer; `queue` records may wait, flushes every `flush`.
    /// The file streams under a temporary name beside `path` until [`Recorder::publish`] (or
    /// [`Recorder::finish`]) puts it in place, replacing a file there; a recorder dropped before
    /// that removes it, so a session that failed to start leaves no recording.
    pub fn create(
        path: &Path,
        info: RecordingInfo,
        codec: Codec,
        queue: usize,
        flush: Duration,
    ) -> Result<Self, RecorderError> {
        Self::create_output(path, info, codec, queue, flush, true)
    }

    /// [`Recorder::create`], replacing a file at `path` when it is put in place only if `replace`
    /// (`--force`): without it, not even a file that appeared meanwhile is overwritten.
    pub fn create_output(
        path: &Path,
        info: RecordingInfo,
        codec: Codec,
        queue: usize,
        flush: Duration,
        replace: bool,
    ) -> Result<Self, RecorderError> {
        let p = path.display().to_string();
        let dir = output::dir_of(path);
        std::fs::create_dir_all(dir).map_err(|source| RecorderError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        let (file, tmp) = output::create_temp(path).map_err(|source| RecorderError::Io {
            path: p.clone(),
            source,
        })?;
        match Self::with_sink(Box::new(BufWriter::new(file)), path, info, codec, queue, flush) {
            Ok(r) => {
                *r.pending.lock().unwrap_or_else(|e| e.into_inner()) = Some((tmp, replace));
                Ok(r)
            }
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                Err(e)
            }
        }
    }

    /// Puts the recording in place under its name, once its session has started (from then on a
    /// crash leaves it there, readable up to its last chunk). A second call does nothing.
    pub fn publish(&self) -> Result<(), RecorderError> {
        let mut pending = self.pending.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((tmp, replace)) = pending.as_ref() {
            output::publish(tmp, &self.path, *replace).map_err(|e| RecorderError::Io {
                path: self.path.display().to_string(),
                source: std::io::Error::other(e.to_string()),
            })?;
            *pending = None;
        }
        Ok(())
    }

    /// The same onto any sink (`path` names it in messages): tests give one that fails.
    pub fn with_sink(
        sink: Box<dyn Sink>,
        path: &Path,
        info: RecordingInfo,
        codec: Codec,
        queue: usize,
        flush: Duration,
    ) -> Result<Self, RecorderError> {
        let p = path.display().to_string();
        let mut w = Writer::new(sink, &p, codec)?;
        w.header(&info)?;
        w.flush()?;
        let (tx, rx) = sync_channel::<Msg>(queue);
        let dropped = Arc::new(AtomicU64::new(0));
        let unwritten = Arc::new(AtomicU64::new(0));
        let not_written = unwritten.clone();
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut last_flush = Instant::now();
                loop {
                    let r = match rx.recv_timeout(flush) {
                        Ok(_) if w.stopped.is_some() => {
                            not_written.fetch_add(1, Ordering::Relaxed);
                            continue;
                        }
                        Ok(Msg::Record(r)) => w.record(&r),
                        Ok(Msg::Stats(s)) => w.stats(s),
                        Err(RecvTimeoutError::Timeout) => Ok(()),
                        Err(RecvTimeoutError::Disconnected) => break,
                    };
                    let r = r.and_then(|()| {
                        if last_flush.elapsed() >= flush && w.stopped.is_none() {
                            last_flush = Instant::now();
                            w.flush()
                        } else {
                            Ok(())
                        }
                    });
                    if let Err(e) = r {
                        w.stop(e);
                    }
                }
                if w.stopped.is_none() {
                    if let Err(e) = w.finish() {
                        w.stop(e);
                    }
                }
                match w.stopped.take() {
                    None => Ok(w.written),
                    Some((cause, good_bytes, cut_messages)) => Err(RecorderError::Incomplete {
                        path: w.path.clone(),
                        cause,
                        good_bytes,
                        cut_messages,
                        unwritten: not_written.load(Ordering::Relaxed),
                    }),
                }
            })
            .map_err(|source| RecorderError::Io { path: p, source })?;
        Ok(Recorder {
            tx: Some(tx),
            dropped,
            unwritten,
            handle: Some(handle),
            path: path.to_path_buf(),
            pending: std::sync::Mutex::new(None),
        })
    }

    /// Records not written since the recording stopped on a failed write (0 while it is fine).
    pub fn unwritten(&self) -> u64 {
        self.unwritten.load(Ordering::Relaxed)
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

    /// Writes the end of the file and puts it in place if it is not yet; returns the number of
    /// messages written.
    pub fn finish(mut self, final_stats: SessionStats) -> Result<u64, RecorderError> {
        self.stats(final_stats);
        drop(self.tx.take());
        let written = match self.handle.take() {
            Some(h) => h.join().map_err(|_| RecorderError::Panicked)?,
            None => Err(RecorderError::Panicked),
        };
        // A recording that stopped early (a full disk) is still evidence up to its last chunk.
        if let Err(e) = self.publish() {
            // Whole but not placeable (a file took its name meanwhile): kept, and said where.
            let kept = self.pending.get_mut().unwrap_or_else(|e| e.into_inner()).take();
            return Err(RecorderError::Io {
                path: self.path.display().to_string(),
                source: std::io::Error::other(format!(
                    "{e}; the recording is kept as {}",
                    kept.map_or(String::new(), |(t, _)| t.display().to_string())
                )),
            });
        }
        written
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Not finished (an error path): let the writer end, and remove a recording never put
        // in place (its session did not start).
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        if let Some((tmp, _)) = self.pending.get_mut().unwrap_or_else(|e| e.into_inner()).take() {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

struct Writer {
    /// None once stopped.
    mcap: Option<mcap::Writer<Counted>>,
    path: String,
    codec: Codec,
    channels: HashMap<String, u16>,
    sequence: HashMap<u16, u32>,
    values: Vec<f64>,
    written: u64,
    /// The sink's position now, and where the last whole flush ended (the file is good to
    /// there), with the messages written by then.
    pos: Arc<AtomicU64>,
    good: (u64, u64),
    /// Why writing stopped, the length the file was cut back to, and the messages lost with it.
    stopped: Option<(String, u64, u64)>,
    /// The sink after a finish whose last flush failed (to be cut back).
    spent: Option<Counted>,
}

impl Writer {
    fn new(out: Box<dyn Sink>, path: &str, codec: Codec) -> Result<Self, RecorderError> {
        let pos = Arc::new(AtomicU64::new(0));
        let out = Counted {
            inner: out,
            pos: pos.clone(),
        };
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
            mcap: Some(mcap),
            path: path.into(),
            codec,
            channels: HashMap::new(),
            sequence: HashMap::new(),
            values: Vec::new(),
            written: 0,
            pos,
            good: (0, 0),
            stopped: None,
            spent: None,
        })
    }

    fn mcap(&mut self) -> &mut mcap::Writer<Counted> {
        self.mcap.as_mut().expect("not written to once stopped")
    }

    /// A write failed: the file is cut back to the last whole flush, which is said at once.
    fn stop(&mut self, e: RecorderError) {
        let (good_bytes, good_messages) = self.good;
        // What the writer held since the last whole flush is lost with the cut.
        let cut_messages = self.written - good_messages;
        let sink = self.mcap.take().map(mcap::Writer::into_inner).or(self.spent.take());
        let cut = match sink {
            Some(c) => c.inner.cut(good_bytes),
            None => Ok(()),
        };
        let cause = match e {
            RecorderError::Io { source, .. } => source.to_string(),
            // The MCAP writer's own words hide the OS's ("I/O error from writing").
            RecorderError::Mcap {
                source: mcap::McapError::Io(io),
                ..
            } => io.to_string(),
            RecorderError::Mcap { source, .. } => source.to_string(),
            other => other.to_string(),
        };
        // Said, never at the cost of a panic (a closed stderr loses only the words).
        let _ = writeln!(
            std::io::stderr(),
            "launchbench: recording {} stopped: {cause}; {}, {cut_messages} messages after it lost; what follows is counted, not written",
            self.path,
            match cut {
                Ok(()) => format!("it reads back up to its last whole chunk ({good_bytes} bytes, {good_messages} messages)"),
                Err(c) => format!("cutting it back to its last whole chunk ({good_bytes} bytes) failed too ({c})"),
            }
        );
        self.stopped = Some((cause, good_bytes, cut_messages));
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
        for (k, v) in &info.metadata {
            meta.insert((*k).to_string(), v.clone());
        }
        let r = self.mcap().write_metadata(&mcap::records::Metadata {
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
            let r = self.mcap().attach(&a);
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
            .mcap()
            .add_schema(&name, "jsonschema", &schema_text)
            .map_err(|source| RecorderError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        let id = self
            .mcap()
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
        let r = self.mcap().write_to_known_channel(&header, &data);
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
        let r = self.mcap().flush();
        r.map_err(self.err())?;
        self.good = (self.pos.load(Ordering::Relaxed), self.written);
        Ok(())
    }

    fn finish(&mut self) -> Result<(), RecorderError> {
        let r = self.mcap().finish().map(|_| ());
        r.map_err(self.err())?;
        // The footer is in the buffer still: flushed here, so that a full disk is told (a
        // buffer dropped unflushed says nothing).
        let mut out = self.mcap.take().expect("finished once").into_inner();
        match out.flush().and_then(|()| out.inner.sync()) {
            Ok(()) => Ok(()),
            Err(source) => {
                self.spent = Some(out);
                Err(RecorderError::Io {
                    path: self.path.clone(),
                    source,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{Frame, TimedFrame};

    /// A file on a disk with `limit` bytes free: writes past it fail with ENOSPC (the part that
    /// fits is written, as a real disk does).
    struct Full {
        file: File,
        limit: u64,
        pos: u64,
    }

    impl Write for Full {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.pos >= self.limit && !buf.is_empty() {
                return Err(std::io::Error::from_raw_os_error(libc::ENOSPC));
            }
            let n = buf.len().min((self.limit - self.pos) as usize);
            let n = self.file.write(&buf[..n])?;
            self.pos += n as u64;
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.file.flush()
        }
    }

    impl Seek for Full {
        fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
            self.pos = self.file.seek(to)?;
            Ok(self.pos)
        }
    }

    impl Sink for Full {
        fn cut(self: Box<Self>, len: u64) -> std::io::Result<()> {
            self.file.set_len(len)
        }
    }

    #[test]
    fn a_recording_is_in_place_only_once_its_session_started_and_never_left_half_named() {
        let dir = std::env::temp_dir().join(format!("rec-publish-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("r.mcap");
        let names = || {
            let mut v: Vec<String> = std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        };
        let create = || {
            Recorder::create_output(
                &path,
                RecordingInfo::default(),
                crate::protocol::codec().clone(),
                64,
                Duration::from_millis(10),
                false,
            )
            .unwrap()
        };
        // A start that failed: dropped before it was put in place, it leaves nothing.
        let rec = create();
        assert!(!path.exists() && names().len() == 1, "streaming under a temporary name");
        drop(rec);
        assert!(names().is_empty(), "{:?}", names());
        // Started: in place while it streams, whole at the end.
        let rec = create();
        rec.publish().unwrap();
        assert_eq!(names(), ["r.mcap"]);
        rec.finish(SessionStats::default()).unwrap();
        assert!(std::fs::read(&path).unwrap().ends_with(mcap::MAGIC));
        // Without replacing, a name taken meanwhile is not overwritten; the new one is dropped.
        let rec = create();
        assert!(rec.publish().is_err());
        drop(rec);
        assert_eq!(names(), ["r.mcap"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_full_disk_stops_the_recording_at_its_last_whole_chunk_and_counts_the_rest() {
        let path = std::env::temp_dir().join(format!("full-{}.mcap", std::process::id()));
        let sink = Full {
            file: File::create(&path).unwrap(),
            limit: 120_000,
            pos: 0,
        };
        let cfg = crate::config::reference();
        let info = RecordingInfo {
            config_text: cfg.text.clone(),
            ..Default::default()
        };
        let rec = Recorder::with_sink(
            Box::new(sink),
            &path,
            info,
            crate::protocol::codec().clone(),
            1 << 16,
            Duration::from_millis(10),
        )
        .unwrap();
        // Frames that do not compress away (a xorshift's bytes), over a second.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for i in 0..40_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let f = Frame::data(0x123, &x.to_le_bytes()).unwrap();
            rec.push(Record::Raw(TimedFrame {
                t_ns: i * 25_000,
                frame: f,
            }));
            if i % 1000 == 0 {
                std::thread::sleep(Duration::from_millis(25));
            }
        }
        std::thread::sleep(Duration::from_millis(50));
        assert!(rec.unwritten() > 0, "the recorder says so while it runs");
        let Err(RecorderError::Incomplete {
            good_bytes,
            unwritten,
            cut_messages,
            cause,
            ..
        }) = rec.finish(SessionStats::default())
        else {
            panic!("a full disk is an incomplete recording");
        };
        assert!(cause.contains("No space left"), "{cause}");
        let len = std::fs::metadata(&path).unwrap().len();
        assert_eq!(len, good_bytes, "the file was cut back to its last whole chunk");
        assert!(good_bytes <= 120_000 && good_bytes > 20_000, "{good_bytes}");
        let i = crate::shell::inspect::inspect(&path).unwrap();
        let raw = i.channels.get("/can/raw").copied().unwrap_or(0);
        assert!(raw > 1000, "{i:?}");
        assert!(
            i.truncated.as_deref().is_some_and(|t| t.contains("no footer")),
            "{:?}",
            i.truncated
        );
        // Every record is accounted for: in the file, in the cut chunk, or counted after it.
        assert!(
            raw + cut_messages + unwritten >= 40_000,
            "{raw} + {cut_messages} + {unwritten}"
        );
        let _ = std::fs::remove_file(&path);
    }
}
