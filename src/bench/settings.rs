//! What the live bench needs beyond the physics: how a trial starts, the estimator's noise, the
//! windows it averages and settles over, the monitor's tubes. Built by `config` from the
//! `[bench]` and `[monitor]` tables.

use super::detect::DetectorSettings;
use super::monitor::MonitorSettings;
use super::noise::NoiseModel;
pub use super::prerelease::PreReleaseSettings;

/// How long after its release a trial ends if the launcher never reports the stop: far beyond
/// any launch (the reference's UAV leaves the rail 0.2 s after release), short enough that a
/// launcher gone quiet does not hold the next firing's permit for long.
pub const DEFAULT_TRIAL_TIMEOUT_S: f64 = 3.0;

/// How a trial starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReleaseDetection {
    /// LAUNCHER_STATE goes to firing.
    State,
    /// The upper encoder moves past `release_motion_threshold_m`.
    Motion,
}

/// What the live bench needs beyond the physics.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchSettings {
    pub release_detection: ReleaseDetection,
    pub release_motion_threshold_m: f64,
    /// Encoder noise (standard deviation) the estimator assumes.
    pub encoder_noise_m: f64,
    /// Inflation pressure: mean of the pressure frames this long before release.
    pub pre_release_window_s: f64,
    /// Acceleration is compared only this long after release (the estimator settles).
    pub acceleration_settle_s: f64,
    /// A trial whose launcher never reports the stop ends this long after its release
    /// ([`DEFAULT_TRIAL_TIMEOUT_S`]).
    pub trial_timeout_s: f64,
    pub monitor: MonitorSettings,
    /// The leak check while armed and the bias check at rest (their defaults derived in
    /// bench/prerelease.rs).
    pub pre_release: PreReleaseSettings,
    /// The unit's noise model (`[noise]`, written by `identify --write`); None: the tubes only.
    pub noise: Option<NoiseModel>,
    /// The detectors' thresholds (`[detect]`); used only with a noise model.
    pub detect: Option<DetectorSettings>,
}
