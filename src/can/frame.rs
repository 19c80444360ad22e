//! CAN frames as the core sees them: plain data, independent of any socket library.
//!
//! Classic CAN only (8 data bytes at most). Error frames are the kernel's error messages
//! (`CAN_ERR_FLAG` set): their "data" is the kernel's error report, decoded in [`crate::can::error`].

use std::fmt;

/// One classic CAN frame.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    /// 11-bit or 29-bit identifier (for error frames: the error class bits).
    pub id: u32,
    pub extended: bool,
    pub kind: FrameKind,
    pub len: u8,
    pub data: [u8; 8],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameKind {
    Data,
    Remote,
    Error,
}

impl Frame {
    /// A data frame; `data` longer than 8 bytes is refused.
    pub fn data(id: u32, payload: &[u8]) -> Option<Frame> {
        if payload.len() > 8 || id > 0x1FFF_FFFF {
            return None;
        }
        let mut data = [0; 8];
        data[..payload.len()].copy_from_slice(payload);
        Some(Frame {
            id,
            extended: id > 0x7FF,
            kind: FrameKind::Data,
            len: payload.len() as u8,
            data,
        })
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

/// candump's compact form: `123#DEADBEEF`, `12345678#00`, `123#R`, error frames `20000004#...`.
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
