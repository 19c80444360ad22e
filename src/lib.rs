//! launchbench: a hardware-in-the-loop test bench for pneumatic wedge-shaped UAV launchers.
//!
//! It reads cylinder-pressure and slider-encoder frames over CAN, runs the launcher's dynamic
//! model beside them as a digital twin, flags where the measured acceleration and velocity
//! leave the twin's tolerance tubes, and records everything (MCAP).
//!
//! # Layout
//!
//! A pure core, driven by timestamps, that touches no socket, file, thread or clock:
//!
//! - [`model`]: the physics (gas force, wedge, twin, plant, RK4 with event location).
//! - [`protocol`]: the CAN contract: message IDs, launcher states, FIRE_COMMAND, BENCH_STATUS,
//!   the permit, the compiled-in DBC; and the signal map ([`protocol::map`]) through which the
//!   bench and the virtual launcher read and speak any launcher's bus.
//! - [`can`]: frames (classic and CAN FD), the DBC codec, candump text, error-frame
//!   classification.
//! - [`bench`](mod@bench): the live comparison: each sensor's frames dated on its sample clock, the
//!   estimator, the twin, the monitor, trials, flags, outages, the status and permit it sends.
//! - [`launcher`]: the virtual launcher (state machine, plant, sensors, faults).
//! - [`campaign`]: acceptance plans, criteria and the campaign controller.
//! - [`config`]: TOML text to validated settings and the bus map, errors naming file, line and
//!   field.
//! - [`design`]: the paper's figures, the calibration, sweeps and optimisation.
//! - [`identify`]: the twin fitted to a launcher's own recorded firings.
//! - [`calendar`]: UTC civil dates and day counts, the crate's one calendar.
//! - [`excerpt`]: foreign text (a file's, a bus's) escaped and cut short before it is printed.
//! - [`survey`]: a launcher's bus surveyed for onboarding: rates, counters, candidate signals.
//! - [`lockstep`]: launcher and bench on simulated time; [`topics`]: records as channel
//!   messages.
//! - [`replay`]: a session's recorded inputs through a new core, and the byte-exact comparison
//!   of what it records with what was recorded.
//!
//! and [`shell`], everything that does I/O: the live loop, SocketCAN, the recorder, reading
//! recordings and logs, reports, the live view, files. `docs/ARCHITECTURE.md` walks through the layers, a frame's path
//! from socket to recorder and permit, and the CAN contract; `tests/architecture.rs` checks that
//! no pure module imports a shell.

#![deny(unsafe_code)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod bench;
pub mod calendar;
pub mod campaign;
pub mod can;
pub mod config;
pub mod design;
pub mod excerpt;
pub mod identify;
pub mod launcher;
pub mod ledger;
pub mod lockstep;
pub mod model;
pub mod power;
pub mod protocol;
pub mod replay;
pub mod shell;
pub mod survey;
pub mod topics;
