//! MCAP records read from a recording's bytes with every record's length bounded: the `mcap`
//! crate's own streams set no bound on a record inside a chunk, so a corrupt length there
//! makes them allocate what it says (an abort, not an error). The bound is the file's size or
//! [`RECORD_LIMIT`], whichever is larger (a compressed chunk may hold more than its file).

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::McapError;
use std::collections::HashMap;

/// The largest record read from inside a compressed chunk of a small file.
pub const RECORD_LIMIT: usize = 64 << 20;

/// The records of `buf` in file order: chunks decompressed into their records (or, with
/// `emit_chunks`, given whole, unread), reading stopped at the first error.
pub struct Records<'a> {
    buf: &'a [u8],
    reader: LinearReader,
    failed: bool,
    /// Cut before a chunk that cannot be read: an error once the rest is.
    cut: bool,
}

/// `buf` up to the first chunk stored uncompressed whose records run past the chunk's end (the
/// reader would count its remaining bytes below zero), and whether it was cut there.
fn before_bad_chunk(buf: &[u8]) -> (&[u8], bool) {
    const CHUNK: u8 = 0x06;
    let u64_at = |b: &[u8], i: usize| {
        b.get(i..i + 8)
            .map(|x| u64::from_le_bytes(x.try_into().unwrap_or([0; 8])))
    };
    let mut at = mcap::MAGIC.len();
    while let (Some(&op), Some(len)) = (buf.get(at), u64_at(buf, at + 1)) {
        let start = at + 9;
        // A record cut short by the file's end is checked on what there is.
        let end = usize::try_from(len).ok().and_then(|l| start.checked_add(l));
        let have = end.map_or(buf.len(), |e| e.min(buf.len()));
        if op == CHUNK && !uncompressed_records_fit(&buf[start.min(have)..have]) {
            return (&buf[..at], true);
        }
        match end {
            Some(e) if e <= buf.len() => at = e,
            _ => break,
        }
    }
    (buf, false)
}

/// Whether a chunk record's body, if stored uncompressed, holds whole records only (a chunk
/// that is compressed, or whose header does not parse, is left to the reader to judge).
fn uncompressed_records_fit(chunk: &[u8]) -> bool {
    // start, end, uncompressed size (u64 each), CRC (u32), compression (u32 length + name).
    let Some(name_len) = chunk
        .get(28..32)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    else {
        return true;
    };
    if name_len != 0 {
        return true;
    }
    let Some(records_len) = chunk
        .get(32..40)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    else {
        return true;
    };
    let records = chunk.get(40..).unwrap_or_default();
    let Some(mut left) = usize::try_from(records_len)
        .ok()
        .filter(|&l| l <= chunk.len().saturating_sub(40))
    else {
        return false;
    };
    let mut at = 0usize;
    while left > 0 {
        if left < 9 {
            return false;
        }
        // Bytes the file does not have: the reader stops there itself.
        let Some(len) = records
            .get(at + 1..at + 9)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
        else {
            return true;
        };
        match usize::try_from(len)
            .ok()
            .and_then(|l| l.checked_add(9))
            .filter(|&n| n <= left)
        {
            Some(n) => {
                left -= n;
                at += n;
            }
            None => return false,
        }
    }
    true
}

impl<'a> Records<'a> {
    pub fn new(buf: &'a [u8], emit_chunks: bool) -> Self {
        let (buf, cut) = before_bad_chunk(buf);
        let options = LinearReaderOptions::default()
            .with_record_length_limit(buf.len().max(RECORD_LIMIT))
            .with_skip_end_magic(true)
            .with_emit_chunks(emit_chunks);
        Records {
            buf,
            reader: LinearReader::new_with_options(options),
            failed: false,
            cut,
        }
    }
}

impl Iterator for Records<'_> {
    type Item = Result<Record<'static>, McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            let out = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    // Nothing left: 0 read tells the reader it is at the end.
                    let len = need.min(self.buf.len());
                    self.reader.insert(len).copy_from_slice(&self.buf[..len]);
                    self.reader.notify_read(len);
                    self.buf = &self.buf[len..];
                    continue;
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    mcap::parse_record(opcode, data).map(Record::into_owned)
                }
                Err(e) => Err(e),
            };
            self.failed = out.is_err();
            return Some(out);
        }
        self.failed = true;
        // A chunk's records that run past its end: the chunk ends unexpectedly.
        self.cut.then_some(Err(McapError::UnexpectedEoc))
    }
}

/// One message of a recording, with its channel's topic.
pub struct Message<'a> {
    pub topic: &'a str,
    pub sequence: u32,
    pub log_time: u64,
    pub data: &'a [u8],
}

/// Every message of the data section, in order, to `each`; Err is where reading stopped (a
/// file cut short or corrupt), after the messages before it. A message of a channel not yet
/// defined stops it, as does a channel of a schema not yet defined.
pub fn messages(buf: &[u8], mut each: impl FnMut(Message<'_>)) -> Result<(), McapError> {
    let mut topics: HashMap<u16, String> = HashMap::new();
    let mut schemas: std::collections::HashSet<u16> = Default::default();
    for r in Records::new(buf, false) {
        match r? {
            Record::Schema { header, .. } => {
                schemas.insert(header.id);
            }
            Record::Channel(c) => {
                if c.schema_id != 0 && !schemas.contains(&c.schema_id) {
                    return Err(McapError::UnknownSchema(c.topic, c.schema_id));
                }
                topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let topic = topics
                    .get(&header.channel_id)
                    .ok_or(McapError::UnknownChannel(header.sequence, header.channel_id))?;
                each(Message {
                    topic,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    data: &data,
                });
            }
            Record::DataEnd(_) | Record::Footer(_) => break,
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_claiming_a_huge_record_is_an_error_not_an_allocation() {
        // Magic, header, then a chunk (uncompressed) whose one record claims 2^62 bytes.
        let mut buf = mcap::MAGIC.to_vec();
        let header = [0u8; 8]; // profile "", library "" (two empty strings)
        buf.push(0x01);
        buf.extend_from_slice(&(header.len() as u64).to_le_bytes());
        buf.extend_from_slice(&header);
        let mut records = vec![0x05u8]; // a message record
        records.extend_from_slice(&(1u64 << 62).to_le_bytes());
        let mut chunk = Vec::new();
        chunk.extend_from_slice(&0u64.to_le_bytes()); // start time
        chunk.extend_from_slice(&0u64.to_le_bytes()); // end time
        chunk.extend_from_slice(&(records.len() as u64).to_le_bytes()); // uncompressed size
        chunk.extend_from_slice(&0u32.to_le_bytes()); // crc: none
        chunk.extend_from_slice(&0u32.to_le_bytes()); // compression: ""
        chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
        chunk.extend_from_slice(&records);
        buf.push(0x06);
        buf.extend_from_slice(&(chunk.len() as u64).to_le_bytes());
        buf.extend_from_slice(&chunk);
        let mut n = 0;
        let r = messages(&buf, |_| n += 1);
        assert!(r.is_err(), "{r:?}");
        assert_eq!(n, 0);
    }
}
