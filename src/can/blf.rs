//! Vector BLF (binary logging format) logs, as python-can and Vector's tools write them.
//!
//! A file header (`LOGG`, its size, the measurement's start as a SYSTEMTIME) and then objects
//! (`LOBJ`: header size, header version, object size, object type). Log containers (type 10)
//! hold further objects, zlib-compressed or stored; an object may run on from one container
//! into the next. Frames are CAN_MESSAGE (1), CAN_MESSAGE2 (86), CAN_FD_MESSAGE (100),
//! CAN_FD_MESSAGE_64 (101) and CAN_ERROR_EXT (73); other kinds are skipped and counted. An
//! object's time is in 10 µs or ns (its flags) since the file's start time, read as UTC (the
//! header has no zone; python-can writes UTC).
//!
//! Pure and bounded: bytes in, frames and positioned problems out, never a panic; a container
//! declaring more than [`MAX_INFLATED`] bytes is refused before it is inflated.

use super::frame::{Frame, FrameKind, TimedFrame, CLASSIC_MAX_DATA, MAX_DATA};
use super::log::{self, ChannelFrame, Log, LogKind, Position};
use flate2::{Decompress, FlushDecompress, Status};

pub const MAGIC: &[u8] = b"LOGG";
const LOBJ: &[u8] = b"LOBJ";

/// The most bytes a container may declare inflated (python-can writes 128 KiB, Vector's tools
/// about as much): a larger one is corrupt or hostile, refused unread.
pub const MAX_INFLATED: usize = 16 << 20;

const FILE_HEADER_SIZE: usize = 144;
const BASE: usize = 16;
const LOG_CONTAINER: u32 = 10;
const CAN_MESSAGE: u32 = 1;
const CAN_ERROR_EXT: u32 = 73;
const CAN_MESSAGE2: u32 = 86;
const CAN_FD_MESSAGE: u32 = 100;
const CAN_FD_MESSAGE_64: u32 = 101;
const CAN_MSG_EXT: u32 = 0x8000_0000;
const REMOTE_FLAG: u8 = 0x80;
const TIME_TEN_MICS: u32 = 1;
const TIME_ONE_NANS: u32 = 2;

fn u16_at(b: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(i..i + 2)?.try_into().ok()?))
}
fn u32_at(b: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(i..i + 4)?.try_into().ok()?))
}
fn u64_at(b: &[u8], i: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(i..i + 8)?.try_into().ok()?))
}

/// The length of an FD data length code.
fn dlc_len(dlc: u8) -> usize {
    super::frame::FD_LENS[(dlc & 0xF) as usize]
}

/// A SYSTEMTIME (year, month, weekday, day, hour, minute, second, ms) as unix ns; None for the
/// zeros a writer leaves when it had no wall-clock time.
fn systemtime_ns(b: &[u8]) -> Option<u64> {
    let w = |i: usize| u16_at(b, 2 * i).map(u32::from);
    let ms = w(7)?;
    if ms > 999 {
        return None;
    }
    log::unix_ns(w(0)? as i64, w(1)?, w(3)?, w(4)?, w(5)?, w(6)?, ms as u64 * 1_000_000)
}

/// Reads a BLF log whole; None if it does not start with `LOGG`.
pub fn read(buf: &[u8]) -> Option<Log> {
    if !buf.starts_with(MAGIC) {
        return None;
    }
    let mut r = Reader {
        log: Log::new(LogKind::Blf),
        start_ns: 0,
        last: None,
        last_channel: None,
    };
    let header_size = u32_at(buf, 4).unwrap_or(0) as usize;
    if buf.len() < 72 || header_size < 72 || header_size > buf.len() {
        r.log.bad.push(Position::Byte(0), || {
            format!("the file header is cut short ({} bytes)", buf.len())
        });
        r.log.anchor = "nothing (no header)".into();
        return Some(r.log);
    }
    match systemtime_ns(&buf[40..56]) {
        Some(t) => {
            r.start_ns = t;
            r.log.anchor = format!("the header's start time, {}", log::utc_text(t));
        }
        None => r.log.anchor = "0 (the header has no start time): times are since the measurement's start".into(),
    }
    r.top_level(buf, header_size);
    Some(r.log)
}

struct Reader {
    log: Log,
    start_ns: u64,
    last: Option<u64>,
    /// The last channel number seen and its index: frames of one bus run in long stretches.
    last_channel: Option<(u16, u16)>,
}

impl Reader {
    fn top_level(&mut self, buf: &[u8], mut pos: usize) {
        // Inflated bytes of an object that runs on into the next container.
        let mut tail: Vec<u8> = Vec::new();
        let mut inflated = Vec::new();
        while pos < buf.len() {
            let at = Position::Byte(pos as u64);
            let rest = &buf[pos..];
            if rest.len() < BASE {
                // Writers pad the last object; a few zeros at the end are no object.
                if rest.iter().any(|&b| b != 0) {
                    self.log
                        .bad
                        .push(at, || format!("{} bytes at the end are no object", rest.len()));
                }
                break;
            }
            if &rest[..4] != LOBJ {
                let Some(next) = find(rest, 1) else {
                    self.log.bad.push(at, || "no object here, nor after".into());
                    break;
                };
                self.log
                    .bad
                    .push(at, || format!("no object here: {next} bytes skipped to the next"));
                pos += next;
                continue;
            }
            let size = u32_at(rest, 8).unwrap_or(0) as usize;
            let kind = u32_at(rest, 12).unwrap_or(0);
            if size < BASE {
                self.log.bad.push(at, || format!("an object of {size} bytes"));
                pos += 4;
                continue;
            }
            if size > rest.len() {
                self.log.bad.push(at, || {
                    format!("the file is cut short: an object of {size} bytes, {} left", rest.len())
                });
                break;
            }
            let obj = &rest[..size];
            if kind == LOG_CONTAINER {
                if self.container(obj, pos as u64, &mut inflated) {
                    let data: &[u8] = if tail.is_empty() {
                        &inflated
                    } else {
                        tail.extend_from_slice(&inflated);
                        &tail
                    };
                    let used = self.objects(data, pos as u64, false);
                    let left = data[used..].to_vec();
                    if left.len() > MAX_INFLATED {
                        self.log
                            .bad
                            .push(at, || "an object runs on past 16 MiB of containers".into());
                        tail.clear();
                    } else {
                        tail = left;
                    }
                }
            } else {
                // An object outside any container (a file written without them).
                let used = self.objects(obj, pos as u64, true);
                if used < obj.len() {
                    self.log
                        .bad
                        .push(at, || "an object that does not fit its own size".into());
                }
            }
            // Objects are padded to 4 bytes by their size modulo 4 (as Vector writes them).
            pos += size + size % 4;
        }
        if tail.iter().any(|&b| b != 0) {
            self.log.bad.push(Position::Byte(buf.len() as u64), || {
                format!("the file ends inside an object ({} bytes of it)", tail.len())
            });
        }
    }

    /// Inflates a container into `out`; false (counted) for one that is corrupt.
    fn container(&mut self, obj: &[u8], at: u64, out: &mut Vec<u8>) -> bool {
        out.clear();
        let pos = Position::Byte(at);
        let (Some(method), Some(declared)) = (u16_at(obj, BASE), u32_at(obj, BASE + 8)) else {
            self.log.bad.push(pos, || "a container cut short".into());
            return false;
        };
        let declared = declared as usize;
        let data = obj.get(BASE + 16..).unwrap_or_default();
        if declared > MAX_INFLATED {
            self.log.bad.push(pos, || {
                format!("a container declares {declared} bytes inflated, more than the {MAX_INFLATED} bound")
            });
            return false;
        }
        match method {
            0 => {
                out.extend_from_slice(&data[..declared.min(data.len())]);
                if data.len() < declared {
                    self.log.bad.push(pos, || {
                        format!("a stored container of {} bytes declares {declared}", data.len())
                    });
                }
                true
            }
            2 => {
                // Inflated into exactly the declared room: a stream that would give more stops there.
                out.reserve_exact(declared);
                let mut z = Decompress::new(true);
                match z.decompress_vec(data, out, FlushDecompress::Finish) {
                    Ok(Status::StreamEnd) if out.len() == declared => true,
                    Ok(_) => {
                        self.log.bad.push(pos, || {
                            format!(
                                "a container inflates to other than its declared {declared} bytes (to {} or more)",
                                out.len()
                            )
                        });
                        true
                    }
                    Err(e) => {
                        self.log.bad.push(pos, || format!("a corrupt container: {e}"));
                        // What inflated before the damage is still read.
                        true
                    }
                }
            }
            m => {
                self.log
                    .bad
                    .push(pos, || format!("a container of unknown compression {m}"));
                false
            }
        }
    }

    /// Reads the objects of `data` (inflated, from the container at `container`; or, `outside`
    /// any, the file's bytes from there); returns how many bytes were used: the rest is an
    /// object that runs on into the next container.
    fn objects(&mut self, data: &[u8], container: u64, outside: bool) -> usize {
        let position = |p: usize| {
            if outside {
                Position::Byte(container + p as u64)
            } else {
                Position::Inflated {
                    container,
                    offset: p as u64,
                }
            }
        };
        let mut p = 0usize;
        loop {
            let at = position(p);
            let rest = &data[p..];
            // Padding (up to 3 bytes, and a writer's zeros) before the next object.
            let Some(skip) = rest.windows(4).take(8).position(|w| w == LOBJ) else {
                if rest.len() < 12 {
                    return p;
                }
                match find(rest, 0) {
                    Some(n) => {
                        self.log
                            .bad
                            .push(at, || format!("no object here: {n} bytes skipped to the next"));
                        p += n;
                        continue;
                    }
                    None if rest.len() < MAX_INFLATED => {
                        // Perhaps the start of an object cut by the container's end: kept.
                        let keep = rest.len().saturating_sub(3);
                        self.log
                            .bad
                            .push(at, || format!("no object here: {keep} bytes skipped"));
                        return p + keep;
                    }
                    None => return data.len(),
                }
            };
            p += skip;
            let rest = &data[p..];
            if rest.len() < BASE {
                return p;
            }
            let at = position(p);
            let size = u32_at(rest, 8).unwrap_or(0) as usize;
            if !(BASE..=MAX_INFLATED).contains(&size) {
                self.log.bad.push(at, || format!("an object of {size} bytes"));
                p += 4;
                continue;
            }
            if size > rest.len() {
                return p;
            }
            self.object(&rest[..size], at);
            p += size;
        }
    }

    /// One object, whole.
    fn object(&mut self, obj: &[u8], at: Position) {
        let version = u16_at(obj, 6).unwrap_or(0);
        let kind = u32_at(obj, 12).unwrap_or(0);
        let header = match version {
            1 => 32,
            2 => 40,
            v => {
                self.log.bad.push(at, || format!("an object header of version {v}"));
                return;
            }
        };
        if !matches!(
            kind,
            CAN_MESSAGE | CAN_MESSAGE2 | CAN_FD_MESSAGE | CAN_FD_MESSAGE_64 | CAN_ERROR_EXT
        ) {
            self.log
                .skipped
                .push(at, || format!("an object of kind {kind}, not a CAN frame"));
            return;
        }
        let (Some(flags), Some(ts)) = (u32_at(obj, 16), u64_at(obj, 24)) else {
            self.log.bad.push(at, || "an object header cut short".into());
            return;
        };
        let rel = match flags {
            TIME_TEN_MICS => ts.checked_mul(10_000),
            TIME_ONE_NANS => Some(ts),
            // python-can reads any other flags as nanoseconds too.
            _ => Some(ts),
        };
        let Some(t_ns) = rel.and_then(|r| r.checked_add(self.start_ns)) else {
            self.log.bad.push(at, || format!("a timestamp out of range ({ts})"));
            return;
        };
        let body = &obj[header.min(obj.len())..];
        let parsed = match kind {
            CAN_MESSAGE | CAN_MESSAGE2 => can_message(body),
            CAN_FD_MESSAGE => can_fd_message(body),
            CAN_FD_MESSAGE_64 => can_fd_message_64(body, obj.len(), header),
            _ => can_error_ext(body),
        };
        match parsed {
            Ok((channel, frame)) => {
                let channel = self.channel(channel);
                self.log.check_order(&mut self.last, t_ns, at);
                self.log.frames.push(ChannelFrame {
                    tf: TimedFrame { t_ns, frame },
                    channel,
                });
            }
            Err(why) => self.log.bad.push(at, || format!("object of kind {kind}: {why}")),
        }
    }

    fn channel(&mut self, number: u16) -> u16 {
        if let Some((n, i)) = self.last_channel {
            if n == number {
                return i;
            }
        }
        let i = self.log.channel(&number.to_string());
        self.last_channel = Some((number, i));
        i
    }
}

/// Where the next `LOBJ` starts in `b`, searching from `from`.
fn find(b: &[u8], from: usize) -> Option<usize> {
    b.get(from..)?.windows(4).position(|w| w == LOBJ).map(|i| i + from)
}

/// An identifier with the extended flag, checked.
fn ident(raw: u32) -> Result<(u32, bool), String> {
    let extended = raw & CAN_MSG_EXT != 0;
    let id = raw & 0x1FFF_FFFF;
    if !extended && id > 0x7FF {
        return Err(format!("standard id 0x{id:X} above 0x7FF"));
    }
    Ok((id, extended))
}

type Parsed = Result<(u16, Frame), String>;

fn can_message(b: &[u8]) -> Parsed {
    if b.len() < 16 {
        return Err("cut short".into());
    }
    let (channel, flags, dlc) = (u16_at(b, 0).unwrap_or(0), b[2], b[3]);
    let (id, extended) = ident(u32_at(b, 4).unwrap_or(0))?;
    // A classic DLC above 8 still means 8 bytes.
    let len = (dlc as usize).min(CLASSIC_MAX_DATA);
    let mut f = Frame {
        id,
        extended,
        len: len as u8,
        ..Default::default()
    };
    if flags & REMOTE_FLAG != 0 {
        f.kind = FrameKind::Remote;
    } else {
        f.data[..len].copy_from_slice(&b[8..8 + len]);
    }
    Ok((channel, f))
}

fn can_fd_message(b: &[u8]) -> Parsed {
    if b.len() < 84 {
        return Err("cut short".into());
    }
    let (channel, flags, dlc) = (u16_at(b, 0).unwrap_or(0), b[2], b[3]);
    let (id, extended) = ident(u32_at(b, 4).unwrap_or(0))?;
    let fd_flags = b[13];
    let fd = fd_flags & 0x1 != 0;
    let mut f = Frame {
        id,
        extended,
        fd,
        brs: fd && fd_flags & 0x2 != 0,
        esi: fd && fd_flags & 0x4 != 0,
        ..Default::default()
    };
    let len = if fd {
        dlc_len(dlc)
    } else {
        (dlc as usize).min(CLASSIC_MAX_DATA)
    };
    f.len = len as u8;
    if !fd && flags & REMOTE_FLAG != 0 {
        f.kind = FrameKind::Remote;
    } else {
        // Bytes past the valid ones are zero, as CANoe shows them.
        let valid = (b[14] as usize).min(len);
        f.data[..valid].copy_from_slice(&b[20..20 + valid]);
    }
    Ok((channel, f))
}

fn can_fd_message_64(b: &[u8], obj_len: usize, header: usize) -> Parsed {
    if b.len() < 40 {
        return Err("cut short".into());
    }
    let (channel, dlc, valid) = (b[0] as u16, b[1], b[2] as usize);
    let (id, extended) = ident(u32_at(b, 4).unwrap_or(0))?;
    let flags = u32_at(b, 12).unwrap_or(0);
    let ext_offset = b[35] as usize;
    let fd = flags & 0x1000 != 0;
    let mut f = Frame {
        id,
        extended,
        fd,
        brs: fd && flags & 0x2000 != 0,
        esi: fd && flags & 0x4000 != 0,
        ..Default::default()
    };
    let len = if fd {
        dlc_len(dlc)
    } else {
        (dlc as usize).min(CLASSIC_MAX_DATA)
    };
    f.len = len as u8;
    if !fd && flags & 0x10 != 0 {
        f.kind = FrameKind::Remote;
        return Ok((channel, f));
    }
    // The data field ends at the extended data, if any (python-can's issue 1905: `valid` can
    // claim more than is there; the rest reads as zeros).
    let field_end = if ext_offset != 0 { ext_offset } else { obj_len };
    let avail = field_end.saturating_sub(header + 40).min(b.len() - 40);
    let n = valid.min(len).min(avail).min(MAX_DATA);
    f.data[..n].copy_from_slice(&b[40..40 + n]);
    Ok((channel, f))
}

fn can_error_ext(b: &[u8]) -> Parsed {
    if b.len() < 32 {
        return Err("cut short".into());
    }
    let channel = u16_at(b, 0).unwrap_or(0);
    let dlc = (b[10] as usize).min(8);
    let class = u32_at(b, 16).unwrap_or(0) & 0x1FFF_FFFF;
    let mut details = [0u8; 8];
    details[..dlc].copy_from_slice(&b[24..24 + dlc]);
    Ok((channel, Frame::error(class, details)))
}

/// A whole BLF log of `frames` in memory ([`Writer`]'s layout), its start the earliest frame's
/// millisecond (a log's times may go back). For tests and benchmarks.
pub fn write(frames: &[(TimedFrame, u16)], container: usize, compress: bool) -> Vec<u8> {
    let start_ns = frames.iter().map(|(f, _)| f.t_ns).min().unwrap_or(0);
    let mut w = Writer::new(Vec::new(), start_ns, container, compress).expect("writing to memory");
    for (tf, channel) in frames {
        w.frame(tf, *channel).expect("writing to memory");
    }
    w.finish().expect("writing to memory")
}

/// A BLF writer, streamed: frames on channels (numbers, from 1) as python-can writes them
/// (CAN_MESSAGE, CAN_FD_MESSAGE, CAN_ERROR_EXT; ns times since the header's start, the given
/// start's millisecond), in zlib containers of `container` bytes inflated (at least 1; stored,
/// uncompressed, without `compress`), objects running on from one container into the next.
/// Memory: one container.
pub struct Writer<W: std::io::Write> {
    out: W,
    start_ns: u64,
    container: usize,
    compress: bool,
    objects: Vec<u8>,
}

impl<W: std::io::Write> Writer<W> {
    /// Writes the header. `start_ns`: the earliest frame's time (a frame before it is dated at
    /// the start).
    pub fn new(mut out: W, start_ns: u64, container: usize, compress: bool) -> std::io::Result<Self> {
        // The header's start time has milliseconds: the times count from its millisecond.
        let start_ns = start_ns - start_ns % 1_000_000;
        let mut head = vec![0u8; FILE_HEADER_SIZE];
        head[..4].copy_from_slice(MAGIC);
        head[4..8].copy_from_slice(&(FILE_HEADER_SIZE as u32).to_le_bytes());
        if start_ns > 0 {
            let secs = start_ns / 1_000_000_000;
            let (y, m, d) = crate::calendar::civil_from_days((secs / 86_400) as i64);
            let s = secs % 86_400;
            let st = [
                y as u16,
                m as u16,
                0,
                d as u16,
                (s / 3600) as u16,
                (s / 60 % 60) as u16,
                (s % 60) as u16,
                (start_ns % 1_000_000_000 / 1_000_000) as u16,
            ];
            for (i, w) in st.iter().enumerate() {
                head[40 + 2 * i..42 + 2 * i].copy_from_slice(&w.to_le_bytes());
            }
        }
        out.write_all(&head)?;
        let container = container.max(1);
        Ok(Writer {
            out,
            start_ns,
            container,
            compress,
            objects: Vec::with_capacity(container + 128),
        })
    }

    pub fn frame(&mut self, tf: &TimedFrame, channel: u16) -> std::io::Result<()> {
        let f = &tf.frame;
        let raw_id = f.id | if f.extended { CAN_MSG_EXT } else { 0 };
        let mut body = Vec::with_capacity(84);
        let kind = match (f.kind, f.fd) {
            (FrameKind::Error, _) => {
                body.extend_from_slice(&channel.to_le_bytes());
                body.extend_from_slice(&[0; 8]);
                body.extend_from_slice(&[f.len.min(8), 0]);
                body.extend_from_slice(&[0; 4]);
                body.extend_from_slice(&f.id.to_le_bytes());
                body.extend_from_slice(&[0; 4]);
                body.extend_from_slice(&f.data[..8]);
                CAN_ERROR_EXT
            }
            (_, true) => {
                let fd_flags = 1 | (f.brs as u8) << 1 | (f.esi as u8) << 2;
                body.extend_from_slice(&channel.to_le_bytes());
                body.extend_from_slice(&[0, super::frame::fd_dlc(f.len as usize).unwrap_or(0)]);
                body.extend_from_slice(&raw_id.to_le_bytes());
                body.extend_from_slice(&[0; 5]);
                body.extend_from_slice(&[fd_flags, f.len, 0, 0, 0, 0, 0]);
                body.extend_from_slice(&f.data);
                CAN_FD_MESSAGE
            }
            (kind, false) => {
                let flags = if kind == FrameKind::Remote { REMOTE_FLAG } else { 0 };
                body.extend_from_slice(&channel.to_le_bytes());
                body.extend_from_slice(&[flags, f.len]);
                body.extend_from_slice(&raw_id.to_le_bytes());
                body.extend_from_slice(&f.data[..8]);
                CAN_MESSAGE
            }
        };
        let size = (32 + body.len()) as u32;
        let o = &mut self.objects;
        o.extend_from_slice(LOBJ);
        o.extend_from_slice(&32u16.to_le_bytes());
        o.extend_from_slice(&1u16.to_le_bytes());
        o.extend_from_slice(&size.to_le_bytes());
        o.extend_from_slice(&kind.to_le_bytes());
        o.extend_from_slice(&TIME_ONE_NANS.to_le_bytes());
        o.extend_from_slice(&[0; 4]);
        o.extend_from_slice(&tf.t_ns.saturating_sub(self.start_ns).to_le_bytes());
        o.extend_from_slice(&body);
        o.extend(std::iter::repeat_n(0, body.len() % 4));
        // Whole containers out; the rest runs on into the next.
        let full = self.objects.len() / self.container * self.container;
        if full > 0 {
            let objects = std::mem::take(&mut self.objects);
            for chunk in objects[..full].chunks(self.container) {
                self.container_out(chunk)?;
            }
            self.objects = objects[full..].to_vec();
            self.objects.reserve(self.container + 128);
        }
        Ok(())
    }

    fn container_out(&mut self, chunk: &[u8]) -> std::io::Result<()> {
        let data = if self.compress {
            use std::io::Write;
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
            z.write_all(chunk)?;
            z.finish()?
        } else {
            chunk.to_vec()
        };
        let size = (32 + data.len()) as u32;
        let mut head = Vec::with_capacity(32);
        head.extend_from_slice(LOBJ);
        head.extend_from_slice(&16u16.to_le_bytes());
        head.extend_from_slice(&1u16.to_le_bytes());
        head.extend_from_slice(&size.to_le_bytes());
        head.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        head.extend_from_slice(&(if self.compress { 2u16 } else { 0 }).to_le_bytes());
        head.extend_from_slice(&[0; 6]);
        head.extend_from_slice(&(chunk.len() as u32).to_le_bytes());
        head.extend_from_slice(&[0; 4]);
        self.out.write_all(&head)?;
        self.out.write_all(&data)?;
        self.out.write_all(&vec![0; size as usize % 4])
    }

    /// The last container out; the output.
    pub fn finish(mut self) -> std::io::Result<W> {
        let rest = std::mem::take(&mut self.objects);
        if !rest.is_empty() {
            self.container_out(&rest)?;
        }
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frames() -> impl Strategy<Value = Vec<(TimedFrame, u16)>> {
        crate::can::frame::any_log(0u64..10_000_000, 0..200)
    }

    use crate::can::log::numbered_frames as back;

    #[test]
    fn reads_what_it_writes_across_containers() {
        let mut fs = Vec::new();
        for i in 0..1000u64 {
            let f = Frame::data(0x100 + (i % 7) as u32, &i.to_le_bytes()).unwrap();
            fs.push((
                TimedFrame {
                    t_ns: 1_700_000_000_123_456_789 + i * 1_000_000,
                    frame: f,
                },
                1 + (i % 2) as u16,
            ));
        }
        for (container, compress) in [(100, true), (4096, true), (131_072, false), (7, false)] {
            let log = read(&write(&fs, container, compress)).unwrap();
            assert_eq!(log.bad, Default::default(), "{container}");
            assert_eq!(back(&log), fs);
            assert_eq!(log.channels, ["1", "2"]);
            assert_eq!(log.anchor, "the header's start time, 2023-11-14 22:13:20.123 UTC");
        }
    }

    #[test]
    fn bad_input_is_counted_with_its_position() {
        let f = |t| {
            (
                TimedFrame {
                    t_ns: t,
                    frame: Frame::data(0x123, &[1, 2]).unwrap(),
                },
                1u16,
            )
        };
        let file = write(
            &[
                f(1_700_000_000_000_000_000),
                f(1_700_000_000_500_000_000),
                f(1_700_000_000_100_000_000),
            ],
            1 << 17,
            true,
        );
        let log = read(&file).unwrap();
        assert_eq!(log.frames.len(), 3);
        assert_eq!(log.backwards.count, 1);
        assert_eq!(
            log.backwards.first.as_ref().unwrap().to_string(),
            "byte 96 inflated of the container at byte 144: time goes back 400000000 ns"
        );
        // Cut short inside the container.
        let cut = read(&file[..file.len() - 10]).unwrap();
        assert!(cut.frames.is_empty() && cut.bad.count == 1, "{:?}", cut.bad);
        assert!(cut.bad.first.unwrap().message.starts_with("the file is cut short"));
        // A corrupt container: its zlib stream damaged.
        let mut bad = file.clone();
        bad[144 + 32 + 4] ^= 0xFF;
        let log = read(&bad).unwrap();
        assert!(log.bad.count >= 1, "{log:?}");
        // A container declaring a huge size is refused before inflating.
        let mut huge = file.clone();
        huge[144 + 24..144 + 28].copy_from_slice(&u32::MAX.to_le_bytes());
        let log = read(&huge).unwrap();
        assert_eq!(
            log.bad.first.unwrap().message,
            format!(
                "a container declares {} bytes inflated, more than the {MAX_INFLATED} bound",
                u32::MAX
            )
        );
        // An unknown kind is skipped and counted.
        let mut objects = Vec::new();
        objects.extend_from_slice(LOBJ);
        objects.extend_from_slice(&32u16.to_le_bytes());
        objects.extend_from_slice(&1u16.to_le_bytes());
        objects.extend_from_slice(&40u32.to_le_bytes());
        objects.extend_from_slice(&96u32.to_le_bytes());
        objects.extend_from_slice(&[0; 24]);
        let mut file = write(&[], 1, false);
        file.extend_from_slice(&objects);
        let log = read(&file).unwrap();
        assert_eq!(log.skipped.count, 1);
        assert_eq!(
            log.skipped.first.unwrap().to_string(),
            "byte 144: an object of kind 96, not a CAN frame"
        );
        assert_eq!(read(b"LOGG").unwrap().bad.count, 1);
        assert!(read(b"LOGX").is_none());
    }

    proptest! {
        /// Frames written and read back: the same frames, times and channels, in every
        /// container size (objects cut across containers).
        #[test]
        fn round_trips(fs in frames(), container in 1usize..5000, compress in any::<bool>()) {
            let log = read(&write(&fs, container, compress)).unwrap();
            prop_assert_eq!(&log.bad, &Default::default());
            prop_assert_eq!(back(&log), fs);
        }

        /// Arbitrary bytes after the magic never panic.
        #[test]
        fn arbitrary_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..2000)) {
            let mut file = MAGIC.to_vec();
            file.extend_from_slice(&b);
            let _ = read(&file);
        }

        /// A good file with bytes changed or cut: never a panic.
        #[test]
        fn damaged_files_never_panic(fs in frames(), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8), cut in any::<usize>(), compress in any::<bool>()) {
            let mut file = write(&fs, 300, compress);
            for (i, b) in flips {
                let n = file.len();
                file[i % n] ^= b;
            }
            file.truncate(cut % (file.len() + 1));
            let _ = read(&file);
        }
    }
}
