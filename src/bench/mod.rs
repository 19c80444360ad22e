//! The live bench core (pure): estimator, twin predictions, monitor, and the bench that ties
//! them to frames. Driven by frame timestamps; no clock, no socket, no file.
pub mod clock;
pub mod core;
pub mod estimator;
pub mod monitor;
pub mod twin;
