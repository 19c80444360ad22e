//! ASAM MDF 4.1 bus logging (`.mf4`), written and read: CAN and CAN FD frames as the ASAM bus
//! logging convention lays them out (as asammdf, CANape and data loggers read them), and plain
//! signal channels beside them (decoded DBC signals, the twin's predictions and residuals).
//!
//! Our own writer and reader: no maintained Rust crate writes MDF4 bus logging (the crates
//! that exist read measurement channels, or write plain signals without the bus-event channel
//! groups and structures asammdf's `extract_bus_logging` looks for). The block layout follows
//! the ASAM MDF 4.1 specification as asammdf implements it.
//!
//! ## What is written
//!
//! An identification block (`MDF     `, `4.10`), the header (HD: the start time, UTC ns) and a
//! file history (FH). Then, per channel group, one data group (DG) of its own, sorted (no record
//! ids): its records go into data blocks (DT) of at most [`BLOCK_BYTES`] as they come, and a
//! data list (DL) at the end links them, so that writing streams (memory: one block per group)
//! and several groups interleave in one file. The metadata (DG, CG, CN, SI, TX) is written after
//! the data; the header, written first, is patched with its links on [`Writer::finish`].
//!
//! Frames, by kind, each kind a channel group flagged bus event and plain bus event, its
//! acquisition source a bus (type CAN):
//! - `CAN_DataFrame` (classic, 8 data bytes; CAN FD in a group of its own with 64): master
//!   `t`, then the structure `CAN_DataFrame` of `.BusChannel`, `.ID` (29 bits), `.IDE`, `.DLC`,
//!   `.DataLength`, `.Dir` (0 Rx, 1 Tx), `.EDL` (FD), `.BRS`, `.ESI`, `.DataBytes`;
//! - `CAN_RemoteFrame`: the same without the data and FD flags;
//! - `CAN_ErrorFrame`: as a data frame's, `.ID` the error class bits, `.DataBytes` the kernel's
//!   8 bytes of details.
//!
//! Signals: a channel group each, master `t` and one `f64` channel with its name, unit and
//! comment.
//!
//! Times: the header holds the start (unix ns, exact); each record's master `t` is seconds
//! since it as an `f64`. A frame's time reads back to the nanosecond for spans up to 2^51 ns
//! (26 days): the f64's 53 bits hold the ns count exactly with room for the conversion's two
//! roundings; beyond, the resolution is the f64's (2 ns at 52 days).
//!
//! ## What is read
//!
//! What this writer writes and what asammdf writes for `CAN_DataFrame`, `CAN_RemoteFrame` and
//! `CAN_ErrorFrame` groups: sorted and unsorted data groups (record ids of 1–8 bytes, VLSD
//! groups skipped), DT, DZ (deflate, transposed deflate), DL and HL blocks, data bytes fixed
//! in the record or variable-length (VLSD, in SD blocks), a master with no or a linear
//! conversion. Pure and bounded: every block's length is checked against the file before it is
//! read, a DZ block declaring more than [`MAX_INFLATED`] bytes is refused before it is
//! inflated, links that loop are cut; what cannot be read is counted with its position, never
//! a panic.

use super::frame::{is_fd_len, Frame, FrameKind, TimedFrame, CLASSIC_MAX_DATA, FD_LENS, MAX_DATA};
use super::log::{self, ChannelFrame, Log, LogKind, Position};
use std::borrow::Cow;
use std::collections::HashSet;
use std::io::{self, Seek, SeekFrom, Write};

/// The identification block's first 8 bytes: what tells an MDF file.
pub const MAGIC: &[u8] = b"MDF     ";

/// The most bytes of records a data block holds before it is written out (and so the memory a
/// channel group's buffer takes).
pub const BLOCK_BYTES: usize = 1 << 20;
/// A signal group's block (smaller: a file may have hundreds of signals).
const SIGNAL_BLOCK_BYTES: usize = 1 << 16;

/// The most bytes a DZ block (or a variable-length signal data stream) may declare inflated:
/// a larger one is refused unread.
pub const MAX_INFLATED: usize = 64 << 20;
/// The largest record read (a CAN FD frame's is under 100 bytes).
const MAX_RECORD: usize = 1 << 20;
/// The most blocks one file's links may visit (a loop or a hostile file stops there).
const MAX_BLOCKS: usize = 1 << 22;

const ID_SIZE: u64 = 64;
const HD_AT: u64 = 64;
const HD_SIZE: u64 = 104;
const COMMON: usize = 24;

const CN_MASTER: u8 = 2;
const CN_VIRTUAL_MASTER: u8 = 3;
const CN_VLSD: u8 = 1;
const SYNC_TIME: u8 = 1;
const DT_UINT_LE: u8 = 0;
const DT_UINT_BE: u8 = 1;
const DT_REAL_LE: u8 = 4;
const DT_REAL_BE: u8 = 5;
const DT_BYTES: u8 = 10;
const CG_VLSD: u16 = 1;
const CG_BUS_EVENT: u16 = 1 << 1;
const CG_PLAIN_BUS_EVENT: u16 = 1 << 2;
const CN_BUS_EVENT: u32 = 1 << 10;
const SOURCE_BUS: u8 = 2;
const BUS_CAN: u8 = 2;

// ---------------------------------------------------------------------------------------------
// Writing

/// The record of a frame group: master `t` (f64 seconds), then the structure's fields, a byte
/// each (the ID four), then the data bytes.
mod rec {
    pub const T: usize = 0;
    pub const BUS: usize = 8;
    pub const ID: usize = 9;
    pub const IDE: usize = 13;
    pub const DLC: usize = 14;
    pub const LEN: usize = 15;
    pub const DIR: usize = 16;
    pub const EDL: usize = 17;
    pub const BRS: usize = 18;
    pub const ESI: usize = 19;
    pub const DATA: usize = 20;
}

/// The kinds of frame group, in the order they are told apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameGroup {
    Classic,
    Fd,
    Remote,
    Error,
}

impl FrameGroup {
    fn structure(self) -> &'static str {
        match self {
            FrameGroup::Classic | FrameGroup::Fd => "CAN_DataFrame",
            FrameGroup::Remote => "CAN_RemoteFrame",
            FrameGroup::Error => "CAN_ErrorFrame",
        }
    }

    fn data_bytes(self) -> usize {
        match self {
            FrameGroup::Fd => MAX_DATA,
            FrameGroup::Classic | FrameGroup::Error => CLASSIC_MAX_DATA,
            FrameGroup::Remote => 0,
        }
    }

    fn record_bytes(self) -> usize {
        rec::DATA + self.data_bytes()
    }

    fn acq_name(self) -> &'static str {
        match self {
            FrameGroup::Classic => "CAN data frames (classic)",
            FrameGroup::Fd => "CAN FD data frames",
            FrameGroup::Remote => "CAN remote frames",
            FrameGroup::Error => "CAN error frames",
        }
    }

    /// The structure's fields: name, byte offset, bits.
    fn fields(self) -> Vec<(&'static str, usize, u32)> {
        let mut f = vec![
            ("BusChannel", rec::BUS, 8),
            ("ID", rec::ID, 29),
            ("IDE", rec::IDE, 1),
            ("DLC", rec::DLC, 4),
            ("DataLength", rec::LEN, 7),
            ("Dir", rec::DIR, 1),
        ];
        if matches!(self, FrameGroup::Classic | FrameGroup::Fd) {
            f.extend([("EDL", rec::EDL, 1), ("BRS", rec::BRS, 1), ("ESI", rec::ESI, 1)]);
        }
        if self.data_bytes() > 0 {
            f.push(("DataBytes", rec::DATA, (self.data_bytes() * 8) as u32));
        }
        f
    }
}

#[derive(Debug)]
enum GroupKind {
    Frames(FrameGroup),
    Signal {
        name: String,
        unit: String,
        comment: String,
    },
}

#[derive(Debug)]
struct Group {
    kind: GroupKind,
    record_bytes: usize,
    cap: usize,
    buf: Vec<u8>,
    /// The data blocks written: file offset of each (its records whole).
    blocks: Vec<(u64, u64)>,
    cycles: u64,
}

/// A streaming MF4 writer: frames and signal samples in, appended to per-group data blocks;
/// the metadata and the data lists are written, and the header patched, by [`Writer::finish`].
/// Memory: one block ([`BLOCK_BYTES`], a signal's 64 KiB) per channel group.
pub struct Writer<W: Write + Seek> {
    out: W,
    /// The file's length so far.
    pos: u64,
    start_ns: u64,
    groups: Vec<Group>,
    frame_groups: [Option<usize>; 4],
}

/// A signal channel added with [`Writer::add_signal`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignalId(usize);

fn header(id: &[u8; 4], len: u64, links: u64) -> [u8; COMMON] {
    let mut h = [0u8; COMMON];
    h[..4].copy_from_slice(id);
    h[8..16].copy_from_slice(&len.to_le_bytes());
    h[16..24].copy_from_slice(&links.to_le_bytes());
    h
}

fn pad8(n: u64) -> u64 {
    (8 - n % 8) % 8
}

/// Seconds since the start as the record's master: the ns difference (which may be negative: a
/// log's times may go back) divided once.
fn rel_s(t_ns: u64, start_ns: u64) -> f64 {
    (t_ns as i128 - start_ns as i128) as f64 / 1e9
}

impl<W: Write + Seek> Writer<W> {
    /// Starts a file at the current position of `out` (which must be its start): the
    /// identification block and a header whose start time is `start_ns` (unix ns, UTC); records'
    /// times are seconds since it.
    pub fn new(mut out: W, start_ns: u64) -> io::Result<Writer<W>> {
        let mut id = [0u8; ID_SIZE as usize];
        id[..8].copy_from_slice(MAGIC);
        id[8..16].copy_from_slice(b"4.10    ");
        id[16..24].copy_from_slice(b"lnchbnch");
        id[28..30].copy_from_slice(&410u16.to_le_bytes());
        out.write_all(&id)?;
        // The header, its links patched on finish.
        out.write_all(&hd_block(start_ns, 0, 0))?;
        Ok(Writer {
            out,
            pos: ID_SIZE + HD_SIZE,
            start_ns,
            groups: Vec::new(),
            frame_groups: [None; 4],
        })
    }

    /// Adds a signal channel group: its name, unit (`""` for none) and comment.
    pub fn add_signal(&mut self, name: &str, unit: &str, comment: &str) -> SignalId {
        self.groups.push(Group {
            kind: GroupKind::Signal {
                name: name.to_string(),
                unit: unit.to_string(),
                comment: comment.to_string(),
            },
            record_bytes: 16,
            cap: SIGNAL_BLOCK_BYTES,
            buf: Vec::new(),
            blocks: Vec::new(),
            cycles: 0,
        });
        SignalId(self.groups.len() - 1)
    }

    /// One sample of a signal added by [`Writer::add_signal`] (an id of another writer: nothing).
    pub fn signal(&mut self, id: SignalId, t_ns: u64, value: f64) -> io::Result<()> {
        let t = rel_s(t_ns, self.start_ns);
        let Some(g) = self.groups.get_mut(id.0) else {
            return Ok(());
        };
        if g.buf.len() + 16 > g.cap {
            flush(&mut self.out, &mut self.pos, g)?;
        }
        g.buf.extend_from_slice(&t.to_le_bytes());
        g.buf.extend_from_slice(&value.to_le_bytes());
        g.cycles += 1;
        Ok(())
    }

    /// One frame, on bus `channel` (a number, from 1, as BLF and ASC count them); `tx`: sent
    /// by the bench (`Dir` = Tx), else received.
    pub fn frame(&mut self, tf: &TimedFrame, channel: u16, tx: bool) -> io::Result<()> {
        let f = &tf.frame;
        let kind = match (f.kind, f.fd) {
            (FrameKind::Data, false) => FrameGroup::Classic,
            (FrameKind::Data, true) => FrameGroup::Fd,
            (FrameKind::Remote, _) => FrameGroup::Remote,
            (FrameKind::Error, _) => FrameGroup::Error,
        };
        let gi = match self.frame_groups[kind as usize] {
            Some(i) => i,
            None => {
                self.groups.push(Group {
                    kind: GroupKind::Frames(kind),
                    record_bytes: kind.record_bytes(),
                    cap: BLOCK_BYTES,
                    buf: Vec::with_capacity(BLOCK_BYTES),
                    blocks: Vec::new(),
                    cycles: 0,
                });
                self.frame_groups[kind as usize] = Some(self.groups.len() - 1);
                self.groups.len() - 1
            }
        };
        let t = rel_s(tf.t_ns, self.start_ns);
        let g = &mut self.groups[gi];
        if g.buf.len() + g.record_bytes > g.cap {
            flush(&mut self.out, &mut self.pos, g)?;
        }
        let at = g.buf.len();
        g.buf.resize(at + g.record_bytes, 0);
        let r = &mut g.buf[at..];
        r[rec::T..rec::T + 8].copy_from_slice(&t.to_le_bytes());
        r[rec::BUS] = channel.min(255) as u8;
        r[rec::ID..rec::ID + 4].copy_from_slice(&(f.id & 0x1FFF_FFFF).to_le_bytes());
        r[rec::IDE] = f.extended as u8;
        let len = f.len as usize;
        r[rec::DLC] = if f.fd {
            super::frame::fd_dlc(len).unwrap_or(15)
        } else {
            len.min(15) as u8
        };
        r[rec::LEN] = len.min(MAX_DATA) as u8;
        r[rec::DIR] = tx as u8;
        let data = kind.data_bytes();
        if matches!(kind, FrameGroup::Classic | FrameGroup::Fd) {
            r[rec::EDL] = f.fd as u8;
            r[rec::BRS] = f.brs as u8;
            r[rec::ESI] = f.esi as u8;
        }
        if data > 0 {
            r[rec::DATA..rec::DATA + data].copy_from_slice(&f.data[..data]);
        }
        g.cycles += 1;
        Ok(())
    }

    /// How many frames and signal samples were written so far.
    pub fn records(&self) -> u64 {
        self.groups.iter().map(|g| g.cycles).sum()
    }

    /// Writes the last blocks, the data lists and the metadata, patches the header; returns the
    /// output (its position at the end of the file).
    pub fn finish(mut self) -> io::Result<W> {
        for g in &mut self.groups {
            if !g.buf.is_empty() {
                flush(&mut self.out, &mut self.pos, g)?;
            }
        }
        let mut m = Meta {
            base: self.pos,
            bytes: Vec::with_capacity(4096),
        };
        // The data groups, last first, so that each links the one after it.
        let mut next_dg = 0;
        for g in self.groups.iter().rev() {
            next_dg = group_blocks(&mut m, g, next_dg);
        }
        let fh_comment = m.text(
            b"##MD",
            &format!(
                "<FHcomment>\n<TX>written by launchbench</TX>\n<tool_id>launchbench</tool_id>\n<tool_vendor>launchbench</tool_vendor>\n<tool_version>{}</tool_version>\n</FHcomment>",
                env!("CARGO_PKG_VERSION")
            ),
        );
        let mut fh = Vec::with_capacity(16);
        fh.extend_from_slice(&self.start_ns.to_le_bytes());
        fh.extend_from_slice(&[0; 8]);
        let fh_at = m.block(b"##FH", &[0, fh_comment], &fh);
        self.out.write_all(&m.bytes)?;
        self.out.seek(SeekFrom::Start(HD_AT))?;
        self.out.write_all(&hd_block(self.start_ns, next_dg, fh_at))?;
        self.out.seek(SeekFrom::End(0))?;
        self.out.flush()?;
        Ok(self.out)
    }
}

fn hd_block(start_ns: u64, first_dg: u64, fh: u64) -> Vec<u8> {
    let mut b = header(b"##HD", HD_SIZE, 6).to_vec();
    for link in [first_dg, fh, 0, 0, 0, 0] {
        b.extend_from_slice(&link.to_le_bytes());
    }
    b.extend_from_slice(&start_ns.to_le_bytes());
    // tz offset, DST offset (minutes), time flags (0: abs_time is UTC, offsets unused),
    // quality, flags, reserved, start angle and distance.
    b.extend_from_slice(&[0; 24]);
    b
}

/// Writes a group's buffered records as one DT block.
fn flush(out: &mut impl Write, pos: &mut u64, g: &mut Group) -> io::Result<()> {
    let pad = pad8(*pos);
    out.write_all(&[0u8; 8][..pad as usize])?;
    *pos += pad;
    let len = (COMMON + g.buf.len()) as u64;
    out.write_all(&header(b"##DT", len, 0))?;
    out.write_all(&g.buf)?;
    g.blocks.push((*pos, g.buf.len() as u64));
    *pos += len;
    g.buf.clear();
    Ok(())
}

/// Metadata blocks built in memory, at file offsets from `base`.
struct Meta {
    base: u64,
    bytes: Vec<u8>,
}

impl Meta {
    fn block(&mut self, id: &[u8; 4], links: &[u64], data: &[u8]) -> u64 {
        let pad = pad8(self.base + self.bytes.len() as u64);
        self.bytes.extend(std::iter::repeat_n(0, pad as usize));
        let at = self.base + self.bytes.len() as u64;
        let len = (COMMON + 8 * links.len() + data.len()) as u64;
        self.bytes.extend_from_slice(&header(id, len, links.len() as u64));
        for l in links {
            self.bytes.extend_from_slice(&l.to_le_bytes());
        }
        self.bytes.extend_from_slice(data);
        at
    }

    /// A TX or MD block (0 for no text): NUL-terminated, padded to 8 bytes.
    fn text(&mut self, id: &[u8; 4], text: &str) -> u64 {
        if text.is_empty() {
            return 0;
        }
        let mut data = text.as_bytes().to_vec();
        data.push(0);
        data.extend(std::iter::repeat_n(0, pad8(data.len() as u64) as usize));
        self.block(id, &[], &data)
    }

    #[allow(clippy::too_many_arguments)]
    fn channel(
        &mut self,
        next: u64,
        component: u64,
        name: &str,
        unit: &str,
        comment: &str,
        (channel_type, sync, data_type): (u8, u8, u8),
        byte_offset: usize,
        bits: u32,
        flags: u32,
    ) -> u64 {
        let name = self.text(b"##TX", name);
        let unit = self.text(b"##TX", unit);
        let comment = self.text(b"##TX", comment);
        let mut d = Vec::with_capacity(72);
        d.extend_from_slice(&[channel_type, sync, data_type, 0]);
        d.extend_from_slice(&(byte_offset as u32).to_le_bytes());
        d.extend_from_slice(&bits.to_le_bytes());
        d.extend_from_slice(&flags.to_le_bytes());
        d.extend_from_slice(&0u32.to_le_bytes()); // invalidation bit position
        d.extend_from_slice(&[0, 0, 0, 0]); // precision, reserved, attachments
        d.extend_from_slice(&[0u8; 48]); // ranges and limits (flags say none are valid)
        self.block(b"##CN", &[next, component, name, 0, 0, 0, unit, comment], &d)
    }
}

/// A group's metadata and data list; returns its DG's offset.
fn group_blocks(m: &mut Meta, g: &Group, next_dg: u64) -> u64 {
    let (acq_name, source, flags, first_value, comment) = match &g.kind {
        GroupKind::Frames(kind) => {
            let bus = m.text(b"##TX", "CAN");
            let mut si = vec![SOURCE_BUS, BUS_CAN, 0];
            si.extend_from_slice(&[0; 5]);
            let source = m.block(b"##SI", &[bus, bus, 0], &si);
            // The structure's fields, last first.
            let mut next = 0;
            for (field, offset, bits) in kind.fields().into_iter().rev() {
                let dt = if field == "DataBytes" { DT_BYTES } else { DT_UINT_LE };
                let name = format!("{}.{field}", kind.structure());
                next = m.channel(next, 0, &name, "", "", (0, 0, dt), offset, bits, CN_BUS_EVENT);
            }
            let bytes = (kind.record_bytes() - rec::BUS) as u32 * 8;
            let structure = m.channel(
                0,
                next,
                kind.structure(),
                "",
                "",
                (0, 0, DT_BYTES),
                rec::BUS,
                bytes,
                CN_BUS_EVENT,
            );
            (
                kind.acq_name().to_string(),
                source,
                CG_BUS_EVENT | CG_PLAIN_BUS_EVENT,
                structure,
                "",
            )
        }
        GroupKind::Signal { name, unit, comment } => {
            let value = m.channel(0, 0, name, unit, comment, (0, 0, DT_REAL_LE), 8, 64, 0);
            (name.clone(), 0, 0, value, comment.as_str())
        }
    };
    let t = m.channel(
        first_value,
        0,
        "t",
        "s",
        "",
        (CN_MASTER, SYNC_TIME, DT_REAL_LE),
        rec::T,
        64,
        0,
    );
    let acq = m.text(b"##TX", &acq_name);
    let cg_comment = m.text(b"##TX", comment);
    let mut cg = Vec::with_capacity(32);
    cg.extend_from_slice(&0u64.to_le_bytes()); // record id
    cg.extend_from_slice(&g.cycles.to_le_bytes());
    cg.extend_from_slice(&flags.to_le_bytes());
    cg.extend_from_slice(&(b'.' as u16).to_le_bytes()); // path separator
    cg.extend_from_slice(&[0; 4]);
    cg.extend_from_slice(&(g.record_bytes as u32).to_le_bytes());
    cg.extend_from_slice(&0u32.to_le_bytes()); // invalidation bytes
    let cg_at = m.block(b"##CG", &[0, t, acq, source, 0, cg_comment], &cg);
    let data = match g.blocks.len() {
        0 => 0,
        1 => g.blocks[0].0,
        n => {
            let links: Vec<u64> = std::iter::once(0).chain(g.blocks.iter().map(|b| b.0)).collect();
            let mut d = Vec::with_capacity(8 + 8 * n);
            d.extend_from_slice(&[0, 0, 0, 0]); // flags: lengths not equal (the last is shorter)
            d.extend_from_slice(&(n as u32).to_le_bytes());
            let mut offset = 0u64;
            for b in &g.blocks {
                d.extend_from_slice(&offset.to_le_bytes());
                offset += b.1;
            }
            m.block(b"##DL", &links, &d)
        }
    };
    m.block(b"##DG", &[next_dg, cg_at, data, 0], &[0; 8])
}

// ---------------------------------------------------------------------------------------------
// Reading

/// One block, checked to lie within the file.
struct Block<'a> {
    id: [u8; 4],
    links: &'a [u8],
    data: &'a [u8],
}

impl Block<'_> {
    fn link(&self, i: usize) -> u64 {
        u64_at(self.links, 8 * i).unwrap_or(0)
    }
}

fn u16_at(b: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(i..i + 2)?.try_into().ok()?))
}
fn u32_at(b: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(i..i + 4)?.try_into().ok()?))
}
fn u64_at(b: &[u8], i: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(i..i + 8)?.try_into().ok()?))
}
fn f64_at(b: &[u8], i: usize) -> Option<f64> {
    u64_at(b, i).map(f64::from_bits)
}

/// The block at `at`, every length checked against the file.
fn block(buf: &[u8], at: u64) -> Result<Block<'_>, String> {
    let start = usize::try_from(at).map_err(|_| format!("a link to byte {at}, past the file's end"))?;
    if start >= buf.len() {
        return Err(format!(
            "a link to byte {at}, past the file's end ({} bytes)",
            buf.len()
        ));
    }
    let head = buf
        .get(start..start.saturating_add(COMMON))
        .ok_or_else(|| format!("a block cut short by the file's end ({} bytes)", buf.len()))?;
    if &head[..2] != b"##" {
        return Err("no block here (no `##`)".into());
    }
    let id: [u8; 4] = head[..4].try_into().unwrap_or([0; 4]);
    let len = u64_at(head, 8).unwrap_or(0);
    let links = u64_at(head, 16).unwrap_or(0);
    let len = usize::try_from(len).unwrap_or(usize::MAX);
    if len < COMMON || len > buf.len() - start {
        return Err(format!(
            "a {} block of {len} bytes, {} left in the file",
            String::from_utf8_lossy(&id[2..]),
            buf.len() - start
        ));
    }
    let link_bytes = usize::try_from(links)
        .ok()
        .and_then(|l| l.checked_mul(8))
        .filter(|&l| l <= len - COMMON)
        .ok_or_else(|| format!("a block of {len} bytes with {links} links"))?;
    let body = &buf[start + COMMON..start + len];
    Ok(Block {
        id,
        links: &body[..link_bytes],
        data: &body[link_bytes..],
    })
}

/// A TX or MD block's text (an MD's `<TX>` element if it has one); empty for no link or no text.
fn text(buf: &[u8], at: u64) -> String {
    if at == 0 {
        return String::new();
    }
    let Ok(b) = block(buf, at) else {
        return String::new();
    };
    if &b.id != b"##TX" && &b.id != b"##MD" {
        return String::new();
    }
    let end = b.data.iter().position(|&c| c == 0).unwrap_or(b.data.len());
    let s = String::from_utf8_lossy(&b.data[..end]).into_owned();
    if &b.id == b"##MD" {
        if let (Some(i), Some(j)) = (s.find("<TX>"), s.find("</TX>")) {
            if i + 4 <= j {
                return s[i + 4..j].to_string();
            }
        }
    }
    s
}

/// A channel, flattened out of its structure.
#[derive(Debug, Clone)]
struct Channel {
    name: String,
    unit: String,
    comment: String,
    channel_type: u8,
    data_type: u8,
    bit_offset: u32,
    byte_offset: usize,
    bit_count: u32,
    /// A linear conversion (offset, factor), if any.
    linear: Option<(f64, f64)>,
    /// A VLSD channel's signal data link.
    data: u64,
}

impl Channel {
    fn uint(&self, r: &[u8]) -> Option<u64> {
        let bits = self.bit_offset + self.bit_count;
        let n = bits.div_ceil(8) as usize;
        if self.bit_count == 0 || self.bit_count > 64 || n > 8 {
            return None;
        }
        let b = r.get(self.byte_offset..self.byte_offset + n)?;
        let mut v = [0u8; 8];
        let raw = if self.data_type == DT_UINT_BE {
            v[8 - n..].copy_from_slice(b);
            u64::from_be_bytes(v)
        } else {
            v[..n].copy_from_slice(b);
            u64::from_le_bytes(v)
        };
        let v = raw >> self.bit_offset;
        Some(if self.bit_count == 64 {
            v
        } else {
            v & ((1u64 << self.bit_count) - 1)
        })
    }

    fn float(&self, r: &[u8]) -> Option<f64> {
        let raw = match (self.data_type, self.bit_count) {
            (DT_REAL_LE, 64) => f64::from_le_bytes(r.get(self.byte_offset..self.byte_offset + 8)?.try_into().ok()?),
            (DT_REAL_BE, 64) => f64::from_be_bytes(r.get(self.byte_offset..self.byte_offset + 8)?.try_into().ok()?),
            (DT_REAL_LE, 32) => {
                f32::from_le_bytes(r.get(self.byte_offset..self.byte_offset + 4)?.try_into().ok()?) as f64
            }
            (DT_REAL_BE, 32) => {
                f32::from_be_bytes(r.get(self.byte_offset..self.byte_offset + 4)?.try_into().ok()?) as f64
            }
            (DT_UINT_LE | DT_UINT_BE, _) => self.uint(r)? as f64,
            _ => return None,
        };
        Some(match self.linear {
            Some((a, b)) => a + b * raw,
            None => raw,
        })
    }

    fn bytes<'r>(&self, r: &'r [u8]) -> Option<&'r [u8]> {
        r.get(self.byte_offset..self.byte_offset + (self.bit_count / 8) as usize)
    }
}

/// A channel group as read.
#[derive(Debug)]
struct Cg {
    at: u64,
    record_id: u64,
    flags: u16,
    /// Data bytes plus invalidation bytes.
    record_bytes: usize,
    bus_can: bool,
    channels: Vec<Channel>,
}

/// Where in the file a piece of a data stream is: a DT's data from a byte, or a DZ inflated.
#[derive(Debug, Clone, Copy)]
enum Piece {
    Raw { at: u64, len: usize },
    Zipped { at: u64 },
}

/// What reading a file's blocks found, besides frames.
struct Walk<'a> {
    buf: &'a [u8],
    visited: HashSet<u64>,
    log: Log,
}

impl<'a> Walk<'a> {
    fn visit(&mut self, at: u64) -> bool {
        self.visited.len() < MAX_BLOCKS && self.visited.insert(at)
    }

    fn bad(&mut self, at: u64, message: impl FnOnce() -> String) {
        self.log.bad.push(Position::Byte(at), message);
    }

    /// The data blocks of a data link, in order (DT/SD/RD/DZ; DL lists and HL followed).
    fn pieces(&mut self, link: u64, out: &mut Vec<Piece>) {
        let mut stack = vec![link];
        // Depth first, in order: a DL's blocks before its next DL.
        while let Some(at) = stack.pop() {
            if at == 0 {
                continue;
            }
            if !self.visit(at) {
                self.bad(at, || "a data link visited twice (a loop)".into());
                continue;
            }
            let b = match block(self.buf, at) {
                Ok(b) => b,
                Err(e) => {
                    self.bad(at, || format!("a data block: {e}"));
                    continue;
                }
            };
            match &b.id {
                b"##DT" | b"##SD" | b"##RD" => out.push(Piece::Raw {
                    at: at + COMMON as u64,
                    len: b.data.len(),
                }),
                b"##DZ" => out.push(Piece::Zipped { at }),
                b"##DL" => {
                    let n = b.links.len() / 8;
                    stack.push(b.link(0));
                    for i in (1..n).rev() {
                        stack.push(b.link(i));
                    }
                }
                b"##HL" => stack.push(b.link(0)),
                id => {
                    let id = String::from_utf8_lossy(id).into_owned();
                    self.bad(at, || format!("a {id} block where data was linked"));
                }
            }
        }
    }

    /// A DZ block inflated (bounded), transposed back where it was.
    fn inflate(&mut self, at: u64) -> Option<Vec<u8>> {
        let b = block(self.buf, at).ok()?;
        let d = b.data;
        let (Some(zip_type), Some(param), Some(size), Some(zipped)) =
            (d.get(2), u32_at(d, 4), u64_at(d, 8), u64_at(d, 16))
        else {
            self.bad(at, || "a DZ block cut short".into());
            return None;
        };
        let size = usize::try_from(size).unwrap_or(usize::MAX);
        if size > MAX_INFLATED {
            self.bad(at, || {
                format!("a DZ block declares {size} bytes inflated, more than the {MAX_INFLATED} bound")
            });
            return None;
        }
        let body = &d[24.min(d.len())..];
        let body = &body[..usize::try_from(zipped).unwrap_or(usize::MAX).min(body.len())];
        if *zip_type > 1 {
            self.bad(at, || format!("a DZ block of compression {zip_type} (deflate only)"));
            return None;
        }
        let mut out = Vec::with_capacity(size);
        let mut z = flate2::Decompress::new(true);
        match z.decompress_vec(body, &mut out, flate2::FlushDecompress::Finish) {
            Ok(flate2::Status::StreamEnd) if out.len() == size => {}
            Ok(_) => self.bad(at, || {
                format!(
                    "a DZ block inflates to other than its declared {size} bytes ({})",
                    out.len()
                )
            }),
            Err(e) => self.bad(at, || format!("a corrupt DZ block: {e}")),
        }
        if *zip_type == 1 && param > 0 {
            // Transposed: the whole records' bytes column by column, the rest as is.
            let cols = param as usize;
            let lines = out.len() / cols;
            let mut t = out.clone();
            for i in 0..lines {
                for j in 0..cols {
                    t[i * cols + j] = out[j * lines + i];
                }
            }
            out = t;
        }
        Some(out)
    }

    fn channel_group(&mut self, at: u64) -> Result<(Cg, u64), String> {
        let b = block(self.buf, at)?;
        if &b.id != b"##CG" {
            return Err("not a channel group (CG) block".into());
        }
        let d = b.data;
        let (Some(record_id), Some(flags), Some(data_bytes), Some(inval)) =
            (u64_at(d, 0), u16_at(d, 16), u32_at(d, 24), u32_at(d, 28))
        else {
            return Err("a channel group block cut short".into());
        };
        let source = b.link(3);
        let bus_can = source != 0
            && block(self.buf, source)
                .ok()
                .is_some_and(|s| &s.id == b"##SI" && s.data.get(1) == Some(&BUS_CAN));
        let record_bytes = data_bytes as usize + inval as usize;
        let mut channels = Vec::new();
        if flags & CG_VLSD == 0 {
            self.channels(b.link(1), &mut channels, 0)?;
        }
        Ok((
            Cg {
                at,
                record_id,
                flags,
                record_bytes,
                bus_can,
                channels,
            },
            b.link(0),
        ))
    }

    /// The channels of a chain (and their structures' children), flattened.
    fn channels(&mut self, mut at: u64, out: &mut Vec<Channel>, depth: usize) -> Result<(), String> {
        while at != 0 {
            if depth > 8 || out.len() > 10_000 || !self.visit(at) {
                return Err("channels that loop or nest too deep".into());
            }
            let b = block(self.buf, at)?;
            if &b.id != b"##CN" {
                return Err(format!("not a channel (CN) block at byte {at}"));
            }
            let d = b.data;
            let (Some(&channel_type), Some(&data_type), Some(&bit_offset), Some(byte_offset), Some(bit_count)) =
                (d.first(), d.get(2), d.get(3), u32_at(d, 4), u32_at(d, 8))
            else {
                return Err(format!("a channel block cut short at byte {at}"));
            };
            let linear = self.linear(b.link(4));
            out.push(Channel {
                name: text(self.buf, b.link(2)),
                unit: text(self.buf, b.link(6)),
                comment: text(self.buf, b.link(7)),
                channel_type,
                data_type,
                bit_offset: bit_offset as u32,
                byte_offset: byte_offset as usize,
                bit_count,
                linear,
                data: b.link(5),
            });
            let component = b.link(1);
            if component != 0 && block(self.buf, component).is_ok_and(|c| &c.id == b"##CN") {
                self.channels(component, out, depth + 1)?;
            }
            at = b.link(0);
        }
        Ok(())
    }

    /// A CC block's linear conversion (offset, factor); identity and none are None.
    fn linear(&self, at: u64) -> Option<(f64, f64)> {
        if at == 0 {
            return None;
        }
        let b = block(self.buf, at).ok().filter(|b| &b.id == b"##CC")?;
        if b.data.first() != Some(&1) {
            return None;
        }
        Some((f64_at(b.data, 24)?, f64_at(b.data, 32)?))
    }
}

/// The bytes of a data stream (its pieces, DZ inflated as they are reached), taken in records.
struct Stream<'a> {
    buf: &'a [u8],
    pieces: Vec<Piece>,
    next: usize,
    cur: Cow<'a, [u8]>,
    cur_piece: Option<Piece>,
    off: usize,
    scratch: Vec<u8>,
}

impl<'a> Stream<'a> {
    fn new(buf: &'a [u8], pieces: Vec<Piece>) -> Self {
        Stream {
            buf,
            pieces,
            next: 0,
            cur: Cow::Borrowed(&[]),
            cur_piece: None,
            off: 0,
            scratch: Vec::new(),
        }
    }

    /// Where the next byte is.
    fn position(&self) -> Position {
        match self.cur_piece {
            Some(Piece::Raw { at, .. }) => Position::Byte(at + self.off as u64),
            Some(Piece::Zipped { at }) => Position::Inflated {
                container: at,
                offset: self.off as u64,
            },
            None => Position::Byte(0),
        }
    }

    /// Moves to the next piece that has bytes; false at the end.
    fn advance(&mut self, w: &mut Walk<'_>) -> bool {
        while self.off >= self.cur.len() {
            let Some(&p) = self.pieces.get(self.next) else {
                return false;
            };
            self.next += 1;
            self.cur_piece = Some(p);
            self.off = 0;
            self.cur = match p {
                Piece::Raw { at, len } => Cow::Borrowed(&self.buf[at as usize..at as usize + len]),
                Piece::Zipped { at } => Cow::Owned(w.inflate(at).unwrap_or_default()),
            };
        }
        true
    }

    /// The next `n` bytes, or None at the end (what was left, fewer than `n`, in `short`).
    fn take(&mut self, n: usize, w: &mut Walk<'_>, short: &mut usize) -> Option<&[u8]> {
        if !self.advance(w) {
            return None;
        }
        if self.off + n <= self.cur.len() {
            let s = self.off;
            self.off += n;
            return Some(&self.cur[s..s + n]);
        }
        // Across pieces: gathered.
        self.scratch.clear();
        while self.scratch.len() < n {
            if !self.advance(w) {
                *short = self.scratch.len();
                return None;
            }
            let k = (n - self.scratch.len()).min(self.cur.len() - self.off);
            self.scratch.extend_from_slice(&self.cur[self.off..self.off + k]);
            self.off += k;
        }
        Some(&self.scratch)
    }
}

/// Which of a bus group's structures, and its fields.
struct BusFields {
    kind: FrameKind,
    master: Option<Channel>,
    bus: Option<Channel>,
    id: Channel,
    ide: Option<Channel>,
    dlc: Option<Channel>,
    len: Option<Channel>,
    edl: Option<Channel>,
    brs: Option<Channel>,
    esi: Option<Channel>,
    data: Option<Channel>,
}

impl BusFields {
    fn of(cg: &Cg) -> Option<BusFields> {
        let (kind, s) = if cg.channels.iter().any(|c| c.name == "CAN_DataFrame") {
            (FrameKind::Data, "CAN_DataFrame")
        } else if cg.channels.iter().any(|c| c.name == "CAN_RemoteFrame") {
            (FrameKind::Remote, "CAN_RemoteFrame")
        } else if cg.channels.iter().any(|c| c.name == "CAN_ErrorFrame") {
            (FrameKind::Error, "CAN_ErrorFrame")
        } else {
            return None;
        };
        let field = |f: &str| {
            let full = format!("{s}.{f}");
            cg.channels.iter().find(|c| c.name == full || c.name == f).cloned()
        };
        Some(BusFields {
            kind,
            master: cg
                .channels
                .iter()
                .find(|c| c.channel_type == CN_MASTER || c.channel_type == CN_VIRTUAL_MASTER)
                .cloned(),
            bus: field("BusChannel"),
            id: field("ID")?,
            ide: field("IDE"),
            dlc: field("DLC"),
            len: field("DataLength"),
            edl: field("EDL"),
            brs: field("BRS"),
            esi: field("ESI"),
            data: field("DataBytes"),
        })
    }
}

/// A VLSD channel's signal data (its SD stream), bounded; empty if it has none.
fn signal_data(w: &mut Walk<'_>, link: u64) -> Vec<u8> {
    let mut pieces = Vec::new();
    w.pieces(link, &mut pieces);
    let buf = w.buf;
    let mut out = Vec::new();
    for p in pieces {
        let (at, bytes): (u64, Cow<'_, [u8]>) = match p {
            Piece::Raw { at, len } => (at, Cow::Borrowed(&buf[at as usize..at as usize + len])),
            Piece::Zipped { at } => (at, Cow::Owned(w.inflate(at).unwrap_or_default())),
        };
        if out.len() + bytes.len() > MAX_INFLATED {
            w.bad(at, || {
                format!("signal data of more than {MAX_INFLATED} bytes: the rest unread")
            });
            break;
        }
        out.extend_from_slice(&bytes);
    }
    out
}

/// A record's frame, or why not.
fn frame_of(f: &BusFields, r: &[u8], sd: &[u8]) -> Result<(u16, Frame), String> {
    let flag = |c: &Option<Channel>| c.as_ref().and_then(|c| c.uint(r)).unwrap_or(0) != 0;
    let raw_id = f.id.uint(r).ok_or("no ID in the record")?;
    let extended = match &f.ide {
        Some(c) => c.uint(r).unwrap_or(0) != 0,
        // Without IDE, bit 31 of the ID says it (as asammdf reads it).
        None => raw_id & 0x8000_0000 != 0,
    };
    let id = (raw_id & 0x1FFF_FFFF) as u32;
    if !extended && id > 0x7FF && f.kind != FrameKind::Error {
        return Err(format!("standard id 0x{id:X} above 0x7FF"));
    }
    let channel = f.bus.as_ref().and_then(|c| c.uint(r)).unwrap_or(0).min(u16::MAX as u64) as u16;
    let fd = f.kind == FrameKind::Data && flag(&f.edl);
    let dlc = f.dlc.as_ref().and_then(|c| c.uint(r));
    let len = match (f.len.as_ref().and_then(|c| c.uint(r)), dlc) {
        (Some(l), _) => l as usize,
        (None, Some(d)) if fd => FD_LENS[(d & 0xF) as usize],
        (None, Some(d)) => (d as usize).min(CLASSIC_MAX_DATA),
        (None, None) => 0,
    };
    let bytes: &[u8] = match &f.data {
        Some(c) if c.channel_type == CN_VLSD => {
            let off = c.uint(r).ok_or("no DataBytes offset")? as usize;
            let n = u32_at(sd, off).ok_or("DataBytes past the signal data's end")? as usize;
            sd.get(off + 4..off + 4 + n)
                .ok_or("DataBytes past the signal data's end")?
        }
        Some(c) => c.bytes(r).ok_or("DataBytes past the record's end")?,
        None => &[],
    };
    match f.kind {
        FrameKind::Error => {
            let mut details = [0u8; 8];
            let n = bytes.len().min(8);
            details[..n].copy_from_slice(&bytes[..n]);
            Ok((channel, Frame::error(id, details)))
        }
        FrameKind::Remote => Ok((
            channel,
            Frame {
                id,
                extended,
                kind: FrameKind::Remote,
                len: len.min(CLASSIC_MAX_DATA) as u8,
                ..Default::default()
            },
        )),
        FrameKind::Data => {
            let ok = if fd { is_fd_len(len) } else { len <= CLASSIC_MAX_DATA };
            if !ok {
                return Err(format!(
                    "a data length of {len} bytes in a {} frame",
                    if fd { "CAN FD" } else { "classic" }
                ));
            }
            // Bytes the record lacks read as zeros (a logger may store fewer than the length).
            let mut data = [0u8; MAX_DATA];
            let n = bytes.len().min(len);
            data[..n].copy_from_slice(&bytes[..n]);
            Ok((
                channel,
                Frame {
                    id,
                    extended,
                    kind: FrameKind::Data,
                    len: len as u8,
                    fd,
                    brs: fd && flag(&f.brs),
                    esi: fd && flag(&f.esi),
                    data,
                },
            ))
        }
    }
}

/// A signal channel group read back (see [`read_signals`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SignalRead {
    pub name: String,
    pub unit: String,
    pub comment: String,
    pub samples: Vec<(u64, f64)>,
}

/// Everything of a file, walked: frames into the log, signals (if `signals`) into the list.
fn walk(buf: &[u8], mut signals: Option<&mut Vec<SignalRead>>) -> Option<Log> {
    if !buf.starts_with(MAGIC) {
        return None;
    }
    let mut w = Walk {
        buf,
        visited: HashSet::new(),
        log: Log::new(LogKind::Mf4),
    };
    if buf.len() < (ID_SIZE + HD_SIZE) as usize {
        w.bad(0, || format!("the file is cut short ({} bytes): no header", buf.len()));
        w.log.anchor = "nothing (no header)".into();
        return Some(w.log);
    }
    let version = String::from_utf8_lossy(&buf[8..16]).trim().to_string();
    if !version.starts_with('4') {
        w.bad(8, || {
            format!("MDF version {}: only MDF 4 is read", crate::excerpt::excerpt(&version))
        });
        w.log.anchor = "nothing (not MDF 4)".into();
        return Some(w.log);
    }
    let hd = match block(buf, HD_AT) {
        Ok(b) if &b.id == b"##HD" && b.data.len() >= 8 => b,
        Ok(_) => {
            w.bad(HD_AT, || "no header (HD) block at byte 64".into());
            return Some(w.log);
        }
        Err(e) => {
            w.bad(HD_AT, || format!("the header: {e}"));
            return Some(w.log);
        }
    };
    let start_ns = u64_at(hd.data, 0).unwrap_or(0);
    w.log.anchor = format!("the header's start time, {}", log::utc_text(start_ns));
    let mut last_channel: Option<(u16, u16)> = None;
    // Where each data group's frames start in the log: merged by time at the end.
    let mut starts = Vec::new();
    let mut dg_at = hd.link(0);
    while dg_at != 0 {
        if !w.visit(dg_at) {
            w.bad(dg_at, || "data groups that loop".into());
            break;
        }
        let dg = match block(buf, dg_at) {
            Ok(b) if &b.id == b"##DG" => b,
            Ok(_) => {
                w.bad(dg_at, || "not a data group (DG) block".into());
                break;
            }
            Err(e) => {
                w.bad(dg_at, || format!("a data group: {e}"));
                break;
            }
        };
        let next_dg = dg.link(0);
        let id_len = dg.data.first().copied().unwrap_or(0) as usize;
        let mut groups = Vec::new();
        let mut cg_at = dg.link(1);
        while cg_at != 0 {
            match w.channel_group(cg_at) {
                Ok((cg, next)) => {
                    groups.push(cg);
                    cg_at = next;
                }
                Err(e) => {
                    w.bad(cg_at, || format!("a channel group: {e}"));
                    break;
                }
            }
            if groups.len() > 65_536 {
                break;
            }
        }
        starts.push(w.log.frames.len());
        read_group_data(
            &mut w,
            &dg,
            dg_at,
            id_len,
            &groups,
            start_ns,
            &mut None,
            &mut last_channel,
            signals.as_deref_mut(),
        );
        dg_at = next_dg;
    }
    merge(&mut w.log.frames, &starts);
    Some(w.log)
}

/// The frames of several data groups (each in its file order) merged by time, each group's
/// order kept (its times may go back: counted per group); at one time, the earlier group first.
fn merge(frames: &mut Vec<ChannelFrame>, starts: &[usize]) {
    use std::cmp::Reverse;
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (i, &s) in starts.iter().enumerate() {
        let e = starts.get(i + 1).copied().unwrap_or(frames.len());
        if e > s {
            runs.push((s, e));
        }
    }
    if runs.len() < 2 {
        return;
    }
    let mut heap: std::collections::BinaryHeap<Reverse<(u64, usize)>> = runs
        .iter()
        .enumerate()
        .map(|(r, &(s, _))| Reverse((frames[s].tf.t_ns, r)))
        .collect();
    let mut next: Vec<usize> = runs.iter().map(|r| r.0).collect();
    let mut out = Vec::with_capacity(frames.len());
    while let Some(Reverse((_, r))) = heap.pop() {
        out.push(frames[next[r]]);
        next[r] += 1;
        if next[r] < runs[r].1 {
            heap.push(Reverse((frames[next[r]].tf.t_ns, r)));
        }
    }
    *frames = out;
}

/// What one channel group's records become.
// One per channel group, made once: its size does not matter.
#[allow(clippy::large_enum_variant)]
enum Sink {
    Frames(BusFields, Vec<u8>),
    Signal(usize, Channel, Channel),
    Skip,
}

#[allow(clippy::too_many_arguments)]
fn read_group_data(
    w: &mut Walk<'_>,
    dg: &Block<'_>,
    dg_at: u64,
    id_len: usize,
    groups: &[Cg],
    start_ns: u64,
    last: &mut Option<u64>,
    last_channel: &mut Option<(u16, u16)>,
    mut signals: Option<&mut Vec<SignalRead>>,
) {
    if !matches!(id_len, 0 | 1 | 2 | 4 | 8) {
        w.bad(dg_at, || format!("record ids of {id_len} bytes"));
        return;
    }
    if id_len == 0 && groups.len() > 1 {
        w.bad(dg_at, || {
            format!("{} channel groups in a data group without record ids", groups.len())
        });
        return;
    }
    let mut sinks = Vec::with_capacity(groups.len());
    for cg in groups {
        if cg.record_bytes == 0 && cg.flags & CG_VLSD == 0 {
            w.bad(cg.at, || "records of 0 bytes".into());
            return;
        }
        if cg.record_bytes > MAX_RECORD {
            w.bad(cg.at, || {
                format!("records of {} bytes, more than the {MAX_RECORD} bound", cg.record_bytes)
            });
            return;
        }
        let sink = if cg.flags & CG_VLSD != 0 {
            Sink::Skip
        } else if let Some(f) = BusFields::of(cg) {
            if !cg.bus_can && cg.flags & CG_BUS_EVENT == 0 {
                w.log.skipped.push(Position::Byte(cg.at), || {
                    "a CAN frame structure in a group not flagged bus event".into()
                });
                Sink::Skip
            } else if f.master.is_none() {
                w.bad(cg.at, || "a bus event group without a master (time) channel".into());
                Sink::Skip
            } else {
                let sd = match &f.data {
                    Some(c) if c.channel_type == CN_VLSD => signal_data(w, c.data),
                    _ => Vec::new(),
                };
                Sink::Frames(f, sd)
            }
        } else {
            let master = cg.channels.iter().find(|c| c.channel_type == CN_MASTER).cloned();
            let value = cg
                .channels
                .iter()
                .find(|c| c.channel_type == 0 && c.data_type != DT_BYTES)
                .cloned();
            match (master, value, signals.as_deref_mut()) {
                (Some(m), Some(v), Some(list)) => {
                    list.push(SignalRead {
                        name: v.name.clone(),
                        unit: v.unit.clone(),
                        comment: v.comment.clone(),
                        samples: Vec::new(),
                    });
                    Sink::Signal(list.len() - 1, m, v)
                }
                _ => {
                    w.log.skipped.push(Position::Byte(cg.at), || {
                        "a channel group of signals, not CAN frames".into()
                    });
                    Sink::Skip
                }
            }
        };
        sinks.push(sink);
    }
    if sinks.iter().all(|s| matches!(s, Sink::Skip)) {
        return;
    }
    let mut pieces = Vec::new();
    w.pieces(dg.link(2), &mut pieces);
    let mut s = Stream::new(w.buf, pieces);
    loop {
        let at = {
            // The position of the record about to be read.
            s.advance(w);
            s.position()
        };
        let mut short = 0;
        let gi = if id_len == 0 {
            0
        } else {
            let Some(idb) = s.take(id_len, w, &mut short) else {
                if short > 0 {
                    w.log.bad.push(at, || "the data ends inside a record id".into());
                }
                break;
            };
            let mut v = [0u8; 8];
            v[..id_len].copy_from_slice(idb);
            let rid = u64::from_le_bytes(v);
            match groups.iter().position(|g| g.record_id == rid) {
                Some(i) => i,
                None => {
                    w.log.bad.push(at, || {
                        format!("a record id {rid} of no channel group: the rest of the data group unread")
                    });
                    break;
                }
            }
        };
        let cg = &groups[gi];
        let n = if cg.flags & CG_VLSD != 0 {
            let Some(l) = s.take(4, w, &mut short) else {
                w.log.bad.push(at, || "the data ends inside a record".into());
                break;
            };
            u32::from_le_bytes(l.try_into().unwrap_or([0; 4])) as usize
        } else {
            cg.record_bytes
        };
        if n > MAX_INFLATED {
            w.log.bad.push(at, || format!("a record of {n} bytes"));
            break;
        }
        let Some(r) = s.take(n, w, &mut short) else {
            if short > 0 || id_len > 0 {
                w.log.bad.push(at, || {
                    format!("the data ends inside a record ({short} of its {n} bytes)")
                });
            }
            break;
        };
        match &sinks[gi] {
            Sink::Skip => {}
            Sink::Signal(i, m, v) => {
                if let (Some(list), Some(t), Some(x)) = (signals.as_deref_mut(), m.float(r), v.float(r)) {
                    if let Some(t_ns) = abs_ns(start_ns, t) {
                        list[*i].samples.push((t_ns, x));
                    }
                }
            }
            Sink::Frames(f, sd) => {
                let t = f.master.as_ref().and_then(|m| m.float(r));
                let Some(t_ns) = t.and_then(|t| abs_ns(start_ns, t)) else {
                    w.log.bad.push(at, || format!("a time out of range ({t:?} s)"));
                    continue;
                };
                match frame_of(f, r, sd) {
                    Ok((number, frame)) => {
                        let channel = match *last_channel {
                            Some((n, i)) if n == number => i,
                            _ => {
                                let i = w.log.channel(&number.to_string());
                                *last_channel = Some((number, i));
                                i
                            }
                        };
                        w.log.check_order(last, t_ns, at);
                        w.log.frames.push(ChannelFrame {
                            tf: TimedFrame { t_ns, frame },
                            channel,
                        });
                    }
                    Err(e) => w.log.bad.push(at, || e),
                }
            }
        }
    }
}

/// The header's start plus `t_s` seconds, to the ns; None before 1970 or past u64.
fn abs_ns(start_ns: u64, t_s: f64) -> Option<u64> {
    if !t_s.is_finite() {
        return None;
    }
    let rel = (t_s * 1e9).round();
    if rel.abs() > 1.8e19 {
        return None;
    }
    u64::try_from(start_ns as i128 + rel as i128).ok()
}

/// Reads an MF4 bus log whole: its CAN frames (data, remote, error; channel names the bus
/// numbers), what could not be read counted with its position; None if it is not an MDF file.
pub fn read(buf: &[u8]) -> Option<Log> {
    walk(buf, None)
}

/// The signal channel groups of an MF4 file (master and one numeric channel each), with their
/// samples; and the frames' log.
pub fn read_signals(buf: &[u8]) -> Option<(Log, Vec<SignalRead>)> {
    let mut list = Vec::new();
    let log = walk(buf, Some(&mut list))?;
    Some((log, list))
}

/// Frames on channels written to memory as one MF4 file (tests, benchmarks, small exports):
/// start at the earliest frame (times may go back).
pub fn write(frames: &[(TimedFrame, u16)]) -> Vec<u8> {
    let start = frames.iter().map(|(f, _)| f.t_ns).min().unwrap_or(0);
    let mut w = Writer::new(io::Cursor::new(Vec::new()), start).expect("writing to memory");
    for (tf, ch) in frames {
        w.frame(tf, *ch, false).expect("writing to memory");
    }
    w.finish().expect("writing to memory").into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frames() -> impl Strategy<Value = Vec<(TimedFrame, u16)>> {
        // Distinct times: frames of two kinds (two groups) at one ns come back in group order.
        crate::can::frame::any_log(1u64..100_000_000_000, 0..300)
    }

    use crate::can::log::numbered_frames as back;

    #[test]
    fn reads_what_it_writes_across_blocks() {
        let mut fs = Vec::new();
        for i in 0..100_000u64 {
            let f = Frame::data(0x100 + (i % 7) as u32, &i.to_le_bytes()).unwrap();
            fs.push((
                TimedFrame {
                    t_ns: 1_700_000_000_123_456_789 + i * 250_003,
                    frame: f,
                },
                1 + (i % 2) as u16,
            ));
        }
        let file = write(&fs);
        assert!(file.len() > 2 * BLOCK_BYTES, "several data blocks: {}", file.len());
        let log = read(&file).unwrap();
        assert_eq!(log.bad, Default::default());
        assert_eq!(back(&log), fs);
        assert_eq!(log.channels, ["1", "2"]);
        assert_eq!(log.anchor, "the header's start time, 2023-11-14 22:13:20.123 UTC");
    }

    #[test]
    fn signals_and_frames_in_one_file() {
        let t0 = 1_700_000_000_000_000_000u64;
        let mut w = Writer::new(io::Cursor::new(Vec::new()), t0).unwrap();
        let p = w.add_signal("CYL_PRESSURE.PressureGauge", "Pa", "decoded by the DBC");
        let v = w.add_signal("twin.v_mps", "m/s", "");
        let mut want_p = Vec::new();
        for i in 0..20_000u64 {
            let t = t0 + i * 1_000_000;
            w.frame(
                &TimedFrame {
                    t_ns: t,
                    frame: Frame::data(0x101, &[1, 2, 3]).unwrap(),
                },
                1,
                i % 3 == 0,
            )
            .unwrap();
            w.signal(p, t, i as f64 * 0.5).unwrap();
            want_p.push((t, i as f64 * 0.5));
        }
        w.signal(v, t0 + 5, -1.25).unwrap();
        assert_eq!(w.records(), 40_001);
        let file = w.finish().unwrap().into_inner();
        let (log, signals) = read_signals(&file).unwrap();
        assert_eq!(log.frames.len(), 20_000);
        assert_eq!(log.bad.count, 0);
        assert_eq!(signals.len(), 2);
        assert_eq!(signals[0].name, "CYL_PRESSURE.PressureGauge");
        assert_eq!(signals[0].unit, "Pa");
        assert_eq!(signals[0].comment, "decoded by the DBC");
        assert_eq!(signals[0].samples, want_p);
        assert_eq!(signals[1].samples, [(t0 + 5, -1.25)]);
        // The frames' reader skips the signal groups, and says so.
        assert_eq!(read(&file).unwrap().skipped.count, 2);
    }

    #[test]
    fn bad_input_is_counted_with_its_position() {
        let f = |t: u64| {
            (
                TimedFrame {
                    t_ns: t,
                    frame: Frame::data(0x123, &[1, 2]).unwrap(),
                },
                1u16,
            )
        };
        let t0 = 1_700_000_000_000_000_000;
        let file = write(&[f(t0), f(t0 + 500_000_000), f(t0 + 100_000_000)]);
        let log = read(&file).unwrap();
        assert_eq!(log.frames.len(), 3);
        assert_eq!(log.backwards.count, 1);
        // The records start after the identification block and the header, in one DT block.
        assert_eq!(
            log.backwards.first.as_ref().unwrap().to_string(),
            format!("byte {}: time goes back 400000000 ns", 168 + 24 + 2 * 28)
        );
        // Cut inside the metadata at the end: its data group is gone.
        let dg = file.windows(4).position(|w| w == b"##DG").unwrap();
        let cut = read(&file[..dg + 10]).unwrap();
        assert!(cut.frames.is_empty() && cut.bad.count == 1, "{:?}", cut.bad);
        assert_eq!(
            cut.bad.first.unwrap().to_string(),
            format!(
                "byte {dg}: a data group: a block cut short by the file's end ({} bytes)",
                dg + 10
            )
        );
        // Cut inside the data block.
        let cut = read(&file[..200]).unwrap();
        assert!(cut.bad.first.unwrap().message.contains("past the file's end"));
        // A header block that is not one.
        let mut bad = file.clone();
        bad[64..68].copy_from_slice(b"##XX");
        assert_eq!(
            read(&bad).unwrap().bad.first.unwrap().to_string(),
            "byte 64: no header (HD) block at byte 64"
        );
        assert!(read(b"MDF     ").unwrap().bad.count == 1);
        assert!(read(b"LOGG").is_none());
        let mut v3 = file.clone();
        v3[8..16].copy_from_slice(b"3.30    ");
        assert!(read(&v3).unwrap().bad.first.unwrap().message.contains("only MDF 4"));
    }

    #[test]
    fn compressed_and_transposed_data_blocks_read() {
        // One DT block, rewritten as a DZ (transposed deflate, as asammdf saves compressed).
        let fs: Vec<(TimedFrame, u16)> = (0..50u64)
            .map(|i| {
                (
                    TimedFrame {
                        t_ns: 1_000_000_000 + i * 1000,
                        frame: Frame::data(0x101, &[i as u8; 8]).unwrap(),
                    },
                    1,
                )
            })
            .collect();
        let file = write(&fs);
        let dt_at = 168usize;
        assert_eq!(&file[dt_at..dt_at + 4], b"##DT");
        let len = u64_at(&file, dt_at + 8).unwrap() as usize;
        let data = &file[dt_at + 24..dt_at + len];
        let (cols, lines) = (28usize, data.len() / 28);
        let mut t = data.to_vec();
        for i in 0..lines {
            for j in 0..cols {
                t[j * lines + i] = data[i * cols + j];
            }
        }
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(&t).unwrap();
        let zipped = z.finish().unwrap();
        let mut dz = header(b"##DZ", (48 + zipped.len()) as u64, 0).to_vec();
        dz.extend_from_slice(b"DT");
        dz.extend_from_slice(&[1, 0]);
        dz.extend_from_slice(&(cols as u32).to_le_bytes());
        dz.extend_from_slice(&(data.len() as u64).to_le_bytes());
        dz.extend_from_slice(&(zipped.len() as u64).to_le_bytes());
        dz.extend_from_slice(&zipped);
        // Appended at the end; the DG's data link moved to it.
        let mut file2 = file.clone();
        file2.extend(std::iter::repeat_n(0, pad8(file2.len() as u64) as usize));
        let dz_at = file2.len() as u64;
        file2.extend_from_slice(&dz);
        let dg = file2.windows(4).rposition(|w| w == b"##DG").unwrap();
        file2[dg + 24 + 16..dg + 24 + 24].copy_from_slice(&dz_at.to_le_bytes());
        let log = read(&file2).unwrap();
        assert_eq!(log.bad, Default::default());
        assert_eq!(back(&log), fs);
        // A DZ that declares too much is refused before it is inflated.
        file2[dz_at as usize + 32..dz_at as usize + 40].copy_from_slice(&u64::MAX.to_le_bytes());
        let log = read(&file2).unwrap();
        assert!(
            log.bad.first.as_ref().unwrap().message.contains("more than the"),
            "{:?}",
            log.bad
        );
    }

    #[test]
    fn times_keep_their_nanoseconds_for_weeks() {
        let t0 = 1_700_000_000_000_000_001u64;
        for rel in [0u64, 1, 999_999_999, 3_600_000_000_123, (1u64 << 51) - 1] {
            assert_eq!(abs_ns(t0, rel_s(t0 + rel, t0)), Some(t0 + rel), "{rel}");
        }
        assert_eq!(abs_ns(t0, rel_s(t0 - 7, t0)), Some(t0 - 7));
        assert_eq!(abs_ns(5, -1.0), None);
        assert_eq!(abs_ns(5, f64::NAN), None);
    }

    proptest! {
        /// Frames written and read back: the same frames, times and channels, in order (each
        /// kind in a group of its own, merged by time).
        #[test]
        fn round_trips(fs in frames()) {
            let log = read(&write(&fs)).unwrap();
            prop_assert_eq!(&log.bad, &Default::default());
            prop_assert_eq!(log.backwards.count, 0);
            prop_assert_eq!(back(&log), fs);
        }

        /// Signal samples written and read back exactly.
        #[test]
        fn signals_round_trip(samples in proptest::collection::vec((0u64..1u64 << 50, any::<f64>()), 0..500)) {
            let t0 = 1_700_000_000_000_000_000u64;
            let mut w = Writer::new(io::Cursor::new(Vec::new()), t0).unwrap();
            let id = w.add_signal("x", "m", "");
            for &(t, v) in &samples {
                w.signal(id, t0 + t, v).unwrap();
            }
            let (_, s) = read_signals(&w.finish().unwrap().into_inner()).unwrap();
            prop_assert_eq!(s[0].samples.len(), samples.len());
            for (got, want) in s[0].samples.iter().zip(&samples) {
                prop_assert_eq!(got.0, t0 + want.0);
                prop_assert_eq!(got.1.to_bits(), want.1.to_bits());
            }
        }

        /// Arbitrary bytes after the magic never panic.
        #[test]
        fn arbitrary_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..2000)) {
            let mut file = MAGIC.to_vec();
            file.extend_from_slice(&b);
            let _ = read_signals(&file);
        }

        /// A good file with bytes changed or cut: never a panic.
        #[test]
        fn damaged_files_never_panic(fs in frames(), flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8), cut in any::<usize>()) {
            let mut file = write(&fs);
            for (i, b) in flips {
                let n = file.len();
                file[i % n] ^= b;
            }
            file.truncate(cut % (file.len() + 1));
            let _ = read_signals(&file);
        }
    }
}
