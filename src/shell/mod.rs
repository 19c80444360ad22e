//! The shells: everything that touches a socket, a file, a thread or a clock.

pub mod live;
pub mod liveview;
pub mod memory;
pub mod plot;
pub mod recorder;
pub mod replay;
pub mod report;
pub mod sim;
pub mod socketcan;
pub mod transport;
