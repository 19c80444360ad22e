//! Everything between the wire and the pure core: frames, the DBC codec, error-frame
//! classification, and the transports (SocketCAN, candump logs).

pub mod candump;
pub mod codec;
pub mod error;
pub mod frame;

pub use codec::{Codec, DecodeError};

pub use frame::{Frame, FrameKind, TimedFrame};
