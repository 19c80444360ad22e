//! Everything between the wire and the pure core: frames, the DBC codec, error-frame
//! classification, and the transports (SocketCAN, candump logs).

pub mod candump;
pub mod codec;
pub mod error;
pub mod frame;

pub use codec::{Codec, DecodeError};

/// Now on the clock the kernel stamps received frames with (`SO_TIMESTAMPNS`: Unix time, ns).
pub fn unix_time_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
pub use frame::{Frame, FrameKind, TimedFrame};
