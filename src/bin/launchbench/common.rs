//! Options several commands share.

use clap::Args;
use launchbench::config::{self, BenchConfig, ConfigError, Override};
use std::path::PathBuf;

/// The bench config and its command-line overrides.
#[derive(Args)]
pub struct ConfigArgs {
    /// Bench config (TOML), e.g. bench-configs/reference.toml.
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Override a config value, e.g. --set uav.mass_kg=18 (repeatable; the key must exist).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<Override>,
}

impl ConfigArgs {
    pub fn load(&self) -> Result<BenchConfig, ConfigError> {
        config::load(&self.config, &self.set)
    }
}
