//! launchbench: a hardware-in-the-loop test bench for pneumatic wedge-shaped UAV launchers.
//!
//! A pure core driven by timestamps and parameters, with thin shells around it.
//! `docs/ARCHITECTURE.md` walks through the layers, a frame's path and the CAN contract.

pub mod bench;
pub mod campaign;
pub mod can;
pub mod config;
pub mod design;
pub mod launcher;
pub mod lockstep;
pub mod model;
pub mod protocol;
pub mod shell;
pub mod topics;
