//! The CAN contract between launcher and bench (pure): one place for every message ID, the
//! launcher's states, the FIRE_COMMAND the bench (or an operator) sends, BENCH_STATUS and the
//! firing permit. Messages are encoded and decoded through the contract's DBC
//! (`dbc/launcher.dbc`, compiled in), the same file other tools load; nothing here packs bytes
//! by hand but the permit's CRC.
//!
//! `docs/ARCHITECTURE.md` has the contract as a table.

pub mod command;
pub mod ids;
pub mod map;
pub mod permit;
pub mod state;
pub mod status;
pub mod units;

pub use command::{Command, FireCommand};
pub use state::LauncherState;
pub use status::{BenchStatus, Verdict};

use crate::can::Codec;
use std::sync::OnceLock;

/// The contract's DBC, compiled in.
pub const DBC: &str = include_str!("../../dbc/launcher.dbc");
/// Where [`DBC`] lives in the repository (for messages and recordings).
pub const DBC_PATH: &str = "dbc/launcher.dbc";

/// The contract's codec, compiled once.
pub fn codec() -> &'static Codec {
    static CODEC: OnceLock<Codec> = OnceLock::new();
    CODEC.get_or_init(|| Codec::from_dbc(DBC_PATH, DBC).expect("the built-in launcher DBC is valid"))
}
