//! The DBC signal codec: bit layouts compiled from a DBC (`can/dbc.rs` loads it), then decode
//! and encode of signals at run time. Pure: bytes in, numbers out.
//!
//! Bit numbering follows the DBC convention. A classic frame is read as one 64-bit word: Intel
//! (little-endian) signals count bits from the least significant bit of byte 0; Motorola
//! (big-endian) signals give the position of their most significant bit in the same numbering
//! and continue into the *next* byte ("sawtooth"), so they are extracted from the frame read as a
//! big-endian word. IEEE floats are declared with `SIG_VALTYPE_` (1 = float32, 2 = float64).
//! Simple multiplexing (one `M` switch, `mN` signals) is supported.
//!
//! CAN FD messages (up to 64 bytes) are read the same way through a window of 8 bytes per
//! signal, starting at the signal's first byte: a signal in a frame longer than 8 bytes must lie
//! within 8 consecutive bytes (only a field of more than 57 bits off a byte boundary does not,
//! and is refused). Classic messages keep the one word for all signals.
//!
//! Loading refuses signals that leave the frame or overlap (unless both are multiplexed on
//! different switch values), naming the message and the signals. Decoding a frame of the wrong
//! length is an error value, never a panic; callers count them.
//!
//! Physical values are `f64`: an integer field wider than 53 bits (or, with a factor or offset,
//! beyond about 2^40) cannot round-trip every raw value exactly.

pub use super::dbc::DbcError;
use super::frame::Frame;
use std::collections::HashMap;

/// How a signal's raw bits are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawKind {
    Unsigned,
    Signed,
    Float32,
    Float64,
}

/// Where a signal's raw bits sit in its frame and how they are read: a DBC signal line's
/// `start|size@order kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitField {
    pub start_bit: u32,
    pub size: u32,
    pub big_endian: bool,
    pub kind: RawKind,
}

/// Where a signal sits in the multiplexing scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mux {
    Plain,
    Switch,
    /// Present only when the switch has this value.
    When(u64),
}

/// One signal's compiled layout.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalLayout {
    pub name: String,
    pub start_bit: u32,
    pub size: u32,
    pub big_endian: bool,
    pub kind: RawKind,
    pub factor: f64,
    pub offset: f64,
    pub unit: String,
    pub mux: Mux,
    /// Value table (raw value → name), e.g. the launcher states.
    pub values: Vec<(i64, String)>,
    /// First byte of the 8-byte window the signal is read from (0 in a classic frame).
    base: usize,
    /// Shift of the field in the little- or big-endian window word.
    shift: u32,
    mask: u64,
    /// Which bits of the frame (little-endian numbering, 512 of them) the signal occupies.
    occupied: [u64; 8],
}

/// Why a signal layout is impossible.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    #[error("size {0} bits: allowed 1..=64")]
    BadSize(u32),
    #[error("{kind:?} needs {need} bits, the signal has {size}")]
    FloatSize { kind: RawKind, need: u32, size: u32 },
    #[error("bits outside the {frame_bits}-bit frame")]
    OutsideFrame { frame_bits: u32 },
    #[error("spans more than 8 bytes of a CAN FD frame (a field of over 57 bits off a byte boundary)")]
    SpansNineBytes,
    #[error("factor must be finite and non-zero")]
    BadFactor,
}

impl SignalLayout {
    /// Compiles a layout of the bits `field`, physical value `raw × factor + offset`, for a
    /// frame of `frame_bytes` bytes.
    pub fn new(name: &str, field: BitField, factor: f64, offset: f64, frame_bytes: u32) -> Result<Self, LayoutError> {
        let BitField {
            start_bit,
            size,
            big_endian,
            kind,
        } = field;
        if !(1..=64).contains(&size) {
            return Err(LayoutError::BadSize(size));
        }
        match kind {
            RawKind::Float32 if size != 32 => return Err(LayoutError::FloatSize { kind, need: 32, size }),
            RawKind::Float64 if size != 64 => return Err(LayoutError::FloatSize { kind, need: 64, size }),
            _ => {}
        }
        if !(factor.is_finite() && factor != 0.0 && offset.is_finite()) {
            return Err(LayoutError::BadFactor);
        }
        let frame_bits = frame_bytes.min(64) * 8;
        let outside = LayoutError::OutsideFrame { frame_bits };
        if start_bit >= frame_bits {
            return Err(outside);
        }
        let mut occupied = [0u64; 8];
        let mut occupy = |p: u32| occupied[(p / 64) as usize] |= 1 << (p % 64);
        // The window's first byte (the field's, in a frame longer than 8 bytes) and the
        // field's shift in the window's word.
        let (base, shift) = if big_endian {
            // Index of the MSB counted from the most significant bit of byte 0 of the
            // big-endian byte stream.
            let msb = (start_bit / 8) * 8 + (7 - start_bit % 8);
            if msb + size > frame_bits {
                return Err(outside);
            }
            let mut p = start_bit;
            for _ in 0..size {
                occupy(p);
                p = if p % 8 == 0 { p + 15 } else { p - 1 };
            }
            let first = msb / 8;
            if (msb + size - 1) / 8 - first >= 8 {
                return Err(LayoutError::SpansNineBytes);
            }
            let base = if frame_bytes <= 8 { 0 } else { first };
            (base, 64 - (msb - base * 8 + size))
        } else {
            if start_bit + size > frame_bits {
                return Err(outside);
            }
            (start_bit..start_bit + size).for_each(&mut occupy);
            let first = start_bit / 8;
            if (start_bit + size - 1) / 8 - first >= 8 {
                return Err(LayoutError::SpansNineBytes);
            }
            let base = if frame_bytes <= 8 { 0 } else { first };
            (base, start_bit - base * 8)
        };
        let base = base as usize;
        let mask = if size == 64 { u64::MAX } else { (1u64 << size) - 1 };
        Ok(SignalLayout {
            name: name.to_string(),
            start_bit,
            size,
            big_endian,
            kind,
            factor,
            offset,
            unit: String::new(),
            mux: Mux::Plain,
            values: Vec::new(),
            base,
            shift,
            mask,
            occupied,
        })
    }

    /// Its bits (to lay the same signal out elsewhere).
    pub fn field(&self) -> BitField {
        BitField {
            start_bit: self.start_bit,
            size: self.size,
            big_endian: self.big_endian,
            kind: self.kind,
        }
    }

    /// The raw field, right-aligned.
    #[inline]
    fn raw_bits(&self, le: u64, be: u64) -> u64 {
        let word = if self.big_endian { be } else { le };
        (word >> self.shift) & self.mask
    }

    /// Raw bits → raw integer value (sign-extended), as f64 for the physical conversion.
    #[inline]
    fn raw_value(&self, bits: u64) -> f64 {
        match self.kind {
            RawKind::Unsigned => bits as f64,
            RawKind::Signed => {
                let s = 64 - self.size;
                (((bits << s) as i64) >> s) as f64
            }
            RawKind::Float32 => f32::from_bits(bits as u32) as f64,
            RawKind::Float64 => f64::from_bits(bits),
        }
    }

    /// Physical value from the words of the signal's window (the frame's words in a classic
    /// frame).
    #[inline]
    pub fn decode_words(&self, le: u64, be: u64) -> f64 {
        self.raw_value(self.raw_bits(le, be)) * self.factor + self.offset
    }

    /// First byte of the 8-byte window the signal is read from ([`Self::decode_words`] takes
    /// the words of `data[window..]`); 0 in a classic frame.
    pub fn window(&self) -> usize {
        self.base
    }

    /// The physical value of this signal in a frame's data (of any length).
    pub fn decode(&self, data: &[u8]) -> f64 {
        let (le, be) = words(data.get(self.base..).unwrap_or(&[]));
        self.decode_words(le, be)
    }

    /// Raw integer value (for switches, counters and value tables); floats truncate.
    pub fn decode_raw(&self, data: &[u8]) -> i64 {
        let (le, be) = words(data.get(self.base..).unwrap_or(&[]));
        let bits = self.raw_bits(le, be);
        match self.kind {
            RawKind::Signed => {
                let s = 64 - self.size;
                ((bits << s) as i64) >> s
            }
            RawKind::Unsigned => bits as i64,
            _ => self.raw_value(bits) as i64,
        }
    }

    /// Physical value → raw bits, rounded and saturated to the field.
    pub fn encode_bits(&self, physical: f64) -> u64 {
        let raw = (physical - self.offset) / self.factor;
        match self.kind {
            RawKind::Float32 => (raw as f32).to_bits() as u64,
            RawKind::Float64 => raw.to_bits(),
            RawKind::Unsigned => {
                let max = self.mask as f64;
                let r = raw.round();
                if r.is_nan() || r <= 0.0 {
                    0
                } else if r >= max {
                    self.mask
                } else {
                    r as u64
                }
            }
            RawKind::Signed => {
                let half = (1u64 << (self.size - 1)) as f64;
                let r = raw.round().clamp(-half, half - 1.0);
                let r = if r.is_nan() { 0 } else { r as i64 };
                (r as u64) & self.mask
            }
        }
    }

    /// Writes raw bits into the window's words.
    pub fn insert_bits(&self, bits: u64, le: &mut u64, be: &mut u64) {
        let word = if self.big_endian { be } else { le };
        *word = (*word & !(self.mask << self.shift)) | ((bits & self.mask) << self.shift);
    }

    pub fn value_name(&self, raw: i64) -> Option<&str> {
        self.values.iter().find(|(v, _)| *v == raw).map(|(_, n)| n.as_str())
    }
}

#[inline]
fn words(data: &[u8]) -> (u64, u64) {
    let mut b = [0u8; 8];
    let n = data.len().min(8);
    b[..n].copy_from_slice(&data[..n]);
    (u64::from_le_bytes(b), u64::from_be_bytes(b))
}

/// One message's compiled layout.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageLayout {
    pub id: u32,
    /// A 29-bit identifier: a standard and an extended frame with the same number are
    /// different messages (the DBC marks extended IDs with bit 31).
    pub extended: bool,
    pub name: String,
    /// Data bytes: up to 8 classic, up to 64 CAN FD (in a length FD allows).
    pub len: u8,
    /// Sent as CAN FD (`VFrameFormat` `StandardCAN_FD` / `ExtendedCAN_FD`, or longer than 8
    /// bytes). Decoding goes by identifier and length: a classic frame of an FD message's
    /// identifier and length decodes too.
    pub fd: bool,
    pub sender: String,
    pub signals: Vec<SignalLayout>,
    switch: Option<usize>,
    /// Cycle time from `GenMsgCycleTime`, if given.
    pub cycle_time_ms: Option<u32>,
}

impl MessageLayout {
    pub fn new(id: u32, name: &str, len: u8, signals: Vec<SignalLayout>) -> Result<Self, DbcError> {
        let switch = signals.iter().position(|s| s.mux == Mux::Switch);
        for (i, a) in signals.iter().enumerate() {
            for b in &signals[i + 1..] {
                let exclusive = matches!((a.mux, b.mux), (Mux::When(x), Mux::When(y)) if x != y);
                if !exclusive && a.occupied.iter().zip(&b.occupied).any(|(x, y)| x & y != 0) {
                    return Err(DbcError::Overlap {
                        message: name.to_string(),
                        a: a.name.clone(),
                        b: b.name.clone(),
                    });
                }
            }
        }
        Ok(MessageLayout {
            id,
            extended: id > 0x7FF,
            name: name.to_string(),
            len,
            fd: len > 8,
            sender: String::new(),
            signals,
            switch,
            cycle_time_ms: None,
        })
    }

    pub fn signal(&self, name: &str) -> Option<(usize, &SignalLayout)> {
        self.signals.iter().enumerate().find(|(_, s)| s.name == name)
    }

    /// Decodes every signal into `out` (physical values; NaN for multiplexed signals that are
    /// not present). `out` must hold `signals.len()` values.
    #[inline]
    pub fn decode_into(&self, data: &[u8], out: &mut [f64]) -> Result<(), DecodeError> {
        if data.len() != self.len as usize {
            return Err(DecodeError::WrongLength {
                id: self.id,
                name: self.name.clone(),
                expected: self.len,
                got: data.len(),
            });
        }
        if self.len <= 8 {
            let (le, be) = words(data);
            let switch = self.switch.map(|i| self.signals[i].raw_bits(le, be));
            for (s, o) in self.signals.iter().zip(out.iter_mut()) {
                *o = match s.mux {
                    Mux::When(v) if Some(v) != switch => f64::NAN,
                    _ => s.decode_words(le, be),
                };
            }
        } else {
            // CAN FD: each signal from its own window.
            let window = |s: &SignalLayout| words(data.get(s.base..).unwrap_or(&[]));
            let switch = self.switch.map(|i| {
                let (le, be) = window(&self.signals[i]);
                self.signals[i].raw_bits(le, be)
            });
            for (s, o) in self.signals.iter().zip(out.iter_mut()) {
                *o = match s.mux {
                    Mux::When(v) if Some(v) != switch => f64::NAN,
                    _ => {
                        let (le, be) = window(s);
                        s.decode_words(le, be)
                    }
                };
            }
        }
        Ok(())
    }

    /// Encodes physical values (one per signal, in order; NaN leaves the field zero): the
    /// first 8 bytes, all of a classic message. Any length: [`Self::encode_into`],
    /// [`Self::encode_frame`].
    pub fn encode(&self, values: &[f64]) -> [u8; 8] {
        if self.len > 8 {
            let mut out = [0u8; 64];
            self.encode_into(values, &mut out);
            let mut first = [0u8; 8];
            first.copy_from_slice(&out[..8]);
            return first;
        }
        let (mut le, mut be) = (0u64, 0u64);
        for (s, &v) in self.signals.iter().zip(values) {
            if v.is_nan() {
                continue;
            }
            // Both words describe the same bytes: insert in one, convert, keep them in step.
            s.insert_bits(s.encode_bits(v), &mut le, &mut be);
            if s.big_endian {
                le = u64::from_le_bytes(be.to_be_bytes());
            } else {
                be = u64::from_be_bytes(le.to_le_bytes());
            }
        }
        le.to_le_bytes()
    }

    /// Encodes physical values into `out` (zeroed first; what does not fit in it is left
    /// out): a message of any length, CAN FD ones too. Returns the bytes written, at most the
    /// message's length.
    pub fn encode_into(&self, values: &[f64], out: &mut [u8]) -> usize {
        let n = out.len().min(self.len as usize);
        let out = &mut out[..n];
        out.fill(0);
        for (s, &v) in self.signals.iter().zip(values) {
            if v.is_nan() {
                continue;
            }
            let Some(w) = out.get_mut(s.base..) else { continue };
            let k = w.len().min(8);
            let mut b = [0u8; 8];
            b[..k].copy_from_slice(&w[..k]);
            let (mut le, mut be) = (u64::from_le_bytes(b), u64::from_be_bytes(b));
            s.insert_bits(s.encode_bits(v), &mut le, &mut be);
            let bytes = if s.big_endian {
                be.to_be_bytes()
            } else {
                le.to_le_bytes()
            };
            w[..k].copy_from_slice(&bytes[..k]);
        }
        n
    }

    /// The frame of this message with these values: its identifier and format (standard or
    /// extended, classic or FD), its length. `None` only for a layout no frame can carry (an
    /// identifier beyond its format, an FD length FD does not have).
    pub fn encode_frame(&self, values: &[f64]) -> Option<Frame> {
        let mut data = [0u8; 64];
        let n = self.encode_into(values, &mut data);
        Frame::new_data(self.id, self.extended, self.fd, &data[..n])
    }
}

/// A frame the codec could not decode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("unknown message id 0x{0:X}")]
    UnknownId(u32),
    #[error("message {name} (0x{id:X}): {got} data bytes, the DBC says {expected}")]
    WrongLength {
        id: u32,
        name: String,
        expected: u8,
        got: usize,
    },
}

/// A loaded DBC.
#[derive(Debug, Clone)]
pub struct Codec {
    messages: Vec<MessageLayout>,
    by_id: HashMap<u32, usize>,
}

impl Codec {
    pub fn from_messages(messages: Vec<MessageLayout>) -> Result<Self, DbcError> {
        let mut by_id = HashMap::new();
        for (i, m) in messages.iter().enumerate() {
            if let Some(j) = by_id.insert(key(m.id, m.extended), i) {
                return Err(DbcError::DuplicateId {
                    id: m.id,
                    a: messages[j].name.clone(),
                    b: m.name.clone(),
                });
            }
        }
        Ok(Codec { messages, by_id })
    }

    pub fn messages(&self) -> &[MessageLayout] {
        &self.messages
    }

    /// The message of an identifier as commonly written: up to 0x7FF standard, above extended.
    #[inline]
    pub fn message(&self, id: u32) -> Option<&MessageLayout> {
        self.message_of(id, id > 0x7FF)
    }

    /// The message of a standard (`extended` false) or extended identifier.
    #[inline]
    pub fn message_of(&self, id: u32, extended: bool) -> Option<&MessageLayout> {
        self.by_id.get(&key(id, extended)).map(|&i| &self.messages[i])
    }

    pub fn message_by_name(&self, name: &str) -> Option<&MessageLayout> {
        self.messages.iter().find(|m| m.name == name)
    }

    /// Decodes a frame into `out` (resized to the message's signal count).
    #[inline]
    pub fn decode_into<'a>(
        &'a self,
        id: u32,
        data: &[u8],
        out: &mut Vec<f64>,
    ) -> Result<&'a MessageLayout, DecodeError> {
        let m = self.message(id).ok_or(DecodeError::UnknownId(id))?;
        out.resize(m.signals.len(), 0.0);
        m.decode_into(data, out)?;
        Ok(m)
    }

    /// Decodes a received frame by its identifier and format: an extended frame whose number
    /// is a standard message's is not that message.
    #[inline]
    pub fn decode_frame<'a>(&'a self, f: &Frame, out: &mut Vec<f64>) -> Result<&'a MessageLayout, DecodeError> {
        let m = self.message_of(f.id, f.extended).ok_or(DecodeError::UnknownId(f.id))?;
        out.resize(m.signals.len(), 0.0);
        m.decode_into(f.payload(), out)?;
        Ok(m)
    }
}

impl Codec {
    /// [`Codec::decode_frame`], returning the message's index in [`Codec::messages`] (what a
    /// signal map is keyed by).
    #[inline]
    pub fn decode_indexed(&self, f: &Frame, out: &mut Vec<f64>) -> Result<usize, DecodeError> {
        let &i = self
            .by_id
            .get(&key(f.id, f.extended))
            .ok_or(DecodeError::UnknownId(f.id))?;
        let m = &self.messages[i];
        out.resize(m.signals.len(), 0.0);
        m.decode_into(f.payload(), out)?;
        Ok(i)
    }
}

/// The lookup key of an identifier: the DBC's own numbering (bit 31 for extended).
fn key(id: u32, extended: bool) -> u32 {
    id | (extended as u32) << 31
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_extended_frame_is_not_the_standard_message_of_its_number() {
        let c = crate::protocol::codec();
        let mut out = Vec::new();
        let mut f = Frame::data(0x100, &[3, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(c.decode_frame(&f, &mut out).unwrap().name, "LAUNCHER_STATE");
        f.extended = true;
        assert_eq!(c.decode_frame(&f, &mut out).unwrap_err(), DecodeError::UnknownId(0x100));
        let ext = "VERSION \"\"\nBO_ 2147483904 EXT: 8 X\n SG_ A : 0|8@1+ (1,0) [0|255] \"\" Y\nBO_ 256 STD: 8 X\n SG_ B : 0|8@1+ (1,0) [0|255] \"\" Y\n";
        let c = Codec::from_dbc("ext.dbc", ext).unwrap();
        assert_eq!(c.message_of(0x100, true).unwrap().name, "EXT");
        assert_eq!(c.message_of(0x100, false).unwrap().name, "STD");
        assert!(c.message_of(0x100, true).unwrap().extended);
    }

    #[test]
    fn launcher_dbc_loads_with_the_contract() {
        let c = crate::protocol::codec().clone();
        let p = c.message(0x101).unwrap();
        assert_eq!(p.name, "CYL_PRESSURE");
        assert_eq!(p.signal("PressureGauge").unwrap().1.kind, RawKind::Float32);
        let amb = c.message(0x102).unwrap().signal("AmbientPressure").unwrap().1;
        assert!(amb.big_endian);
        assert_eq!(
            c.message(0x100).unwrap().signal("State").unwrap().1.value_name(3),
            Some("firing")
        );
        assert_eq!(c.message(0x110).unwrap().cycle_time_ms, Some(1));
        assert_eq!(c.message(0x201).unwrap().cycle_time_ms, Some(10));
    }

    #[test]
    fn motorola_signal_reads_big_endian_bytes() {
        let c = crate::protocol::codec().clone();
        let m = c.message(0x102).unwrap();
        // 101325 Pa / 2 = 50662 = 0xC5E6 in bytes 0..2 big-endian; 20 °C = raw 60.
        let data = [0xC5, 0xE6, 60, 0, 0, 0, 0, 0x30];
        let mut out = vec![0.0; 3];
        m.decode_into(&data, &mut out).unwrap();
        assert_eq!(out, vec![101_324.0, 20.0, 3.0]);
        assert_eq!(m.encode(&out), data);
    }

    #[test]
    fn wrong_length_is_an_error_not_a_panic() {
        let c = crate::protocol::codec().clone();
        let mut out = Vec::new();
        let e = c.decode_into(0x110, &[1, 2, 3], &mut out).unwrap_err();
        assert_eq!(
            e.to_string(),
            "message UPPER_ENCODER (0x110): 3 data bytes, the DBC says 8"
        );
        assert_eq!(
            c.decode_into(0x7FF, &[], &mut out).unwrap_err(),
            DecodeError::UnknownId(0x7FF)
        );
    }

    const HEADER: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\n";

    #[test]
    fn overlapping_signals_are_refused_by_name() {
        let text = format!(
            "{HEADER}BO_ 16 M1: 8 A\n SG_ One : 0|12@1+ (1,0) [0|0] \"\" A\n SG_ Two : 8|8@1+ (1,0) [0|0] \"\" A\n\n"
        );
        let e = Codec::from_dbc("x.dbc", &text).unwrap_err();
        assert_eq!(e.to_string(), "message M1: signals One and Two overlap");
    }

    #[test]
    fn signal_outside_the_frame_is_refused() {
        let text = format!("{HEADER}BO_ 16 M1: 4 A\n SG_ Wide : 16|32@1+ (1,0) [0|0] \"\" A\n\n");
        let e = Codec::from_dbc("x.dbc", &text).unwrap_err();
        assert_eq!(e.to_string(), "message M1: signal Wide: bits outside the 32-bit frame");
        let text = format!("{HEADER}BO_ 16 M1: 2 A\n SG_ Moto : 7|24@0+ (1,0) [0|0] \"\" A\n\n");
        assert!(Codec::from_dbc("x.dbc", &text).is_err());
    }

    #[test]
    fn multiplexed_signals_share_bits_and_decode_by_switch() {
        let text = format!(
            "{HEADER}BO_ 32 MUX: 8 A\n SG_ Sel M : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ Temp m0 : 8|16@1- (0.1,0) [0|0] \"\" A\n SG_ Volt m1 : 8|16@1+ (0.01,0) [0|0] \"\" A\n\n"
        );
        let c = Codec::from_dbc("x.dbc", &text).unwrap();
        let m = c.message(32).unwrap();
        let mut out = vec![0.0; 3];
        m.decode_into(&m.encode(&[1.0, f64::NAN, 12.34]), &mut out).unwrap();
        assert_eq!(out[0], 1.0);
        assert!(out[1].is_nan());
        assert!((out[2] - 12.34).abs() < 1e-9);
        m.decode_into(&m.encode(&[0.0, -5.5, f64::NAN]), &mut out).unwrap();
        assert!((out[1] + 5.5).abs() < 1e-9 && out[2].is_nan());
    }

    #[test]
    fn encoding_saturates_instead_of_wrapping() {
        let m = MessageLayout::new(
            1,
            "M",
            8,
            vec![SignalLayout::new(
                "S",
                BitField {
                    start_bit: 0,
                    size: 8,
                    big_endian: false,
                    kind: RawKind::Signed,
                },
                1.0,
                0.0,
                8,
            )
            .unwrap()],
        )
        .unwrap();
        let mut out = [0.0];
        m.decode_into(&m.encode(&[1000.0]), &mut out).unwrap();
        assert_eq!(out[0], 127.0);
        m.decode_into(&m.encode(&[-1000.0]), &mut out).unwrap();
        assert_eq!(out[0], -128.0);
    }
}
