//! CAN below our contract (pure): frames, the DBC codec, candump's text form, decoded frames as
//! text and JSON lines, error-frame classification. The transports are shells
//! (`shell::socketcan`, `shell::memory`).

pub mod asc;
pub mod blf;
pub mod candump;
pub mod codec;
pub mod dbc;
pub mod error;
pub mod frame;
pub mod log;
pub mod mdf4;
pub mod text;

pub use codec::{Codec, DecodeError};

pub use frame::{Frame, FrameKind, TimedFrame};
