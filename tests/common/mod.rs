//! Helpers shared by the integration tests (each test file is its own crate and uses a part).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

pub mod campaign;
pub mod postgres;
pub mod rows;
#[cfg(feature = "vcan-tests")]
pub mod vcan;

/// The `launchbench` binary cargo built for these tests, its default ledger a file of this
/// test process (never the repository's working directory).
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_launchbench"));
    c.env("LAUNCHBENCH_LEDGER", ledger_path());
    c
}

/// The ledger [`bin`]'s commands write to (one per test process: each test runs alone).
#[allow(dead_code)]
pub fn ledger_path() -> PathBuf {
    std::env::temp_dir().join(format!("launchbench-ledger-{}.sqlite", std::process::id()))
}

/// A file of the repository.
pub fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The reference launcher's config.
pub fn reference() -> PathBuf {
    repo("bench-configs/reference.toml")
}

/// A scratch directory of this test process for `suite`, created.
pub fn scratch(suite: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("launchbench-{suite}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
