//! launchbench: a hardware-in-the-loop test bench for pneumatic wedge-shaped UAV launchers.
//!
//! A pure core ([`model`]) driven by timestamps and parameters, with thin shells around it
//! (config files, CLI). See `README.md` for the tour.

pub mod acceptance;
pub mod bench;
pub mod calibrate;
pub mod can;
pub mod config;
pub mod identify;
pub mod launcher;
pub mod live;
pub mod liveview;
pub mod model;
pub mod paper;
pub mod plot;
pub mod recorder;
pub mod replay;
pub mod report;
pub mod study;
