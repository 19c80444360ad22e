//! The trial ledger's pure core: who and where (`Identity`), the rows a session, its trials,
//! their measurements and flags and a fit's parameters become (`rows.rs`), and the statistics
//! read from them (`stats.rs`: yield, capability, control charts, drift). The database behind
//! it (SQLite, and the schema) is in `shell/ledger.rs`; what is pure here is tested without one.

pub mod analysis;
pub mod rows;
pub mod stats;

pub use rows::{
    campaign_outcome, campaign_rows, run_rows, session_key, verdict_name, FlagRow, Identity, LedgerRows,
    MeasurementRow, ParameterRow, SessionRow, SessionStart, SharedSession, TrialRow, IDENTITY_KEYS,
};
