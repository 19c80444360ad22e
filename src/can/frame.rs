//! CAN frames as the core sees them: plain data, independent of any socket library.
//!
//! Classic CAN (up to 8 data bytes) and CAN FD (`fd`: up to 64 bytes, in the lengths FD allows:
//! 0–8, 12, 16, 20, 24, 32, 48, 64; with the bit-rate-switch and error-state-indicator flags).
//! Error frames are the kernel's error messages (`CAN_ERR_FLAG` set): their "data" is the
//! kernel's error report, decoded in [`crate::can::error`].
//!
//! A frame is 76 bytes and `Copy`: the hot path copies it per frame. Bytes beyond `len` are
//! always zero (the constructors and readers keep them so), so that equality and hashing see
//! only the payload.

use std::fmt;

/// The most data bytes of a frame (CAN FD).
pub const MAX_DATA: usize = 64;
/// The most data bytes of a classic frame.
pub const CLASSIC_MAX_DATA: usize = 8;

/// The data lengths a CAN FD frame can have: 0–8, 12, 16, 20, 24, 32, 48, 64.
pub const fn is_fd_len(len: usize) -> bool {
    matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

/// The FD data length code (0–15) of a valid FD length; `None` for any other length.
pub const fn fd_dlc(len: usize) -> Option<u8> {
    Some(match len {
        0..=8 => len as u8,
        12 => 9,
        16 => 10,
        20 => 11,
        24 => 12,
        32 => 13,
        48 => 14,
        64 => 15,
        _ => return None,
    })
}

/// The data length of each FD data length code (0–15): [`fd_dlc`]'s inverse.
pub const FD_LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Any frame the logs carry, for the readers' property tests: FD data (with BRS and ESI),
/// remote, error (with its id and data where the format keeps them, `error_details`) and
/// classic data, standard or extended.
/// Frames of [`any_frame`] on channels 1–3 at rising times (from a unix time in 2020–2030,
/// each `gap_ns` after the one before), for the log writers' and readers' round trips.
#[cfg(test)]
pub(crate) fn any_log(
    gap_ns: std::ops::Range<u64>,
    frames: std::ops::Range<usize>,
) -> impl proptest::strategy::Strategy<Value = Vec<(TimedFrame, u16)>> {
    use proptest::prelude::*;
    (
        1_600_000_000_000_000_000u64..1_900_000_000_000_000_000,
        proptest::collection::vec((any_frame(true), gap_ns, 1u16..4), frames),
    )
        .prop_map(|(t0, fs)| {
            let mut t = t0;
            fs.into_iter()
                .map(|(frame, dt, ch)| {
                    t += dt;
                    (TimedFrame { t_ns: t, frame }, ch)
                })
                .collect()
        })
}

#[cfg(test)]
pub(crate) fn any_frame(error_details: bool) -> impl proptest::strategy::Strategy<Value = Frame> {
    use proptest::prelude::*;
    (
        0u32..0x2000_0000,
        any::<bool>(),
        0u8..4,
        0usize..16,
        proptest::collection::vec(any::<u8>(), 64),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(move |(id, ext, kind, len_i, data, brs, esi)| {
            let id = if ext { id } else { id & 0x7FF };
            match kind {
                0 => {
                    let mut f = Frame::new_data(id, ext, true, &data[..FD_LENS[len_i]]).unwrap();
                    f.brs = brs;
                    f.esi = esi;
                    f
                }
                1 => Frame {
                    id,
                    extended: ext,
                    kind: FrameKind::Remote,
                    len: len_i.min(8) as u8,
                    ..Default::default()
                },
                2 if error_details => Frame::error(id, data[..8].try_into().unwrap()),
                2 => Frame::error(0, [0; 8]),
                _ => Frame::new_data(id, ext, false, &data[..len_i.min(8)]).unwrap(),
            }
        })
}

/// One classic or CAN FD frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    /// 11-bit or 29-bit identifier (for error frames: the error class bits).
    pub id: u32,
    pub extended: bool,
    pub kind: FrameKind,
    pub len: u8,
    /// A CAN FD frame (FDF): up to 64 data bytes, no remote frames.
    pub fd: bool,
    /// CAN FD bit rate switch (`CANFD_BRS`): the data phase at the higher rate.
    pub brs: bool,
    /// CAN FD error state indicator (`CANFD_ESI`): the sender was error passive.
    pub esi: bool,
    /// The payload in `data[..len]`; the rest zero.
    pub data: [u8; MAX_DATA],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameKind {
    Data,
    Remote,
    Error,
}

/// An empty classic data frame with identifier 0: a base for `Frame { id, ..Default::default() }`.
impl Default for Frame {
    fn default() -> Self {
        Frame {
            id: 0,
            extended: false,
            kind: FrameKind::Data,
            len: 0,
            fd: false,
            brs: false,
            esi: false,
            data: [0; MAX_DATA],
        }
    }
}

impl Frame {
    /// A classic data frame; `data` longer than 8 bytes is refused. Identifiers above 0x7FF
    /// are extended (a 29-bit identifier of a lower number: [`Frame::new_data`]).
    pub fn data(id: u32, payload: &[u8]) -> Option<Frame> {
        Self::new_data(id, id > 0x7FF, false, payload)
    }

    /// A data frame of either format: standard (`id` up to 0x7FF) or extended (up to
    /// 0x1FFF_FFFF), classic (up to 8 bytes) or CAN FD (`fd`: a length FD allows, up to 64
    /// bytes; the bit rate switch off). `None` for an identifier or length the format cannot
    /// carry.
    pub fn new_data(id: u32, extended: bool, fd: bool, payload: &[u8]) -> Option<Frame> {
        let max_id = if extended { 0x1FFF_FFFF } else { 0x7FF };
        let len_ok = if fd {
            is_fd_len(payload.len())
        } else {
            payload.len() <= CLASSIC_MAX_DATA
        };
        if id > max_id || !len_ok {
            return None;
        }
        let mut data = [0; MAX_DATA];
        data[..payload.len()].copy_from_slice(payload);
        Some(Frame {
            id,
            extended,
            kind: FrameKind::Data,
            len: payload.len() as u8,
            fd,
            data,
            ..Default::default()
        })
    }

    /// An error frame as the kernel reports it: the class bits (`can::error::class`, without
    /// `CAN_ERR_FLAG`) and the 8 bytes of details.
    pub fn error(class: u32, details: [u8; 8]) -> Frame {
        let mut data = [0; MAX_DATA];
        data[..8].copy_from_slice(&details);
        Frame {
            id: class & 0x1FFF_FFFF,
            kind: FrameKind::Error,
            len: 8,
            data,
            ..Default::default()
        }
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(MAX_DATA)]
    }

    /// candump's flags nibble of an FD frame (`ID##F…`): bit 0 BRS, bit 1 ESI.
    pub fn fd_flags(&self) -> u8 {
        self.brs as u8 | (self.esi as u8) << 1
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

/// candump's compact form: `123#DEADBEEF`, `12345678#00`, `123#R`, error frames `20000004#...`,
/// CAN FD frames `123##1DEADBEEF` (`##`, the flags nibble, the data).
impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let id_width = if self.extended || self.kind == FrameKind::Error {
            8
        } else {
            3
        };
        let id = if self.kind == FrameKind::Error {
            self.id | 0x2000_0000
        } else {
            self.id
        };
        write!(f, "{id:0id_width$X}#")?;
        if self.kind == FrameKind::Remote {
            return write!(f, "R");
        }
        if self.fd && self.kind == FrameKind::Data {
            write!(f, "#{:X}", self.fd_flags())?;
        }
        for b in self.payload() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// A frame with the time it was received (kernel timestamp, nanoseconds since the Unix epoch,
/// or since the start of a replay).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimedFrame {
    pub t_ns: u64,
    pub frame: Frame,
}

impl TimedFrame {
    pub fn t_s(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classic_constructor_is_unchanged() {
        let f = Frame::data(0x123, &[1, 2, 3]).unwrap();
        assert!(!f.fd && !f.extended && f.len == 3 && f.payload() == [1, 2, 3]);
        assert!(Frame::data(0x800, &[]).unwrap().extended);
        assert!(Frame::data(0x123, &[0; 9]).is_none());
        assert!(Frame::data(0x2000_0000, &[]).is_none());
    }

    #[test]
    fn fd_frames_take_the_fd_lengths_only() {
        for len in 0..=64 {
            let f = Frame::new_data(0x18DA_F110, true, true, &vec![0xA5; len]);
            assert_eq!(f.is_some(), is_fd_len(len), "{len}");
            assert_eq!(fd_dlc(len).is_some(), is_fd_len(len));
        }
        let f = Frame::new_data(0x100, true, true, &[7; 64]).unwrap();
        assert!(f.fd && f.extended && f.id == 0x100 && f.payload().len() == 64);
        assert_eq!(fd_dlc(64), Some(15));
        assert!(
            Frame::new_data(0x800, false, true, &[]).is_none(),
            "standard ids stop at 0x7FF"
        );
        assert!(
            Frame::new_data(0x100, false, false, &[0; 12]).is_none(),
            "classic stops at 8"
        );
    }

    #[test]
    fn display_is_candumps() {
        let mut f = Frame::new_data(0x123, false, true, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap();
        f.brs = true;
        assert_eq!(f.to_string(), "123##1DEADBEEF");
        let f = Frame::new_data(0x1234, true, true, &[]).unwrap();
        assert_eq!(f.to_string(), "00001234##0");
        assert_eq!(Frame::error(0x40, [0; 8]).to_string(), "20000040#0000000000000000");
    }

    #[test]
    fn a_frame_stays_small_enough_to_copy() {
        assert!(std::mem::size_of::<Frame>() <= 76, "{}", std::mem::size_of::<Frame>());
    }
}
