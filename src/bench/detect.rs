//! The detectors beyond the tubes, shaped to the faults they look for: a two-sided sequential
//! test (CUSUM) on each channel's normalised residual during the launch, and end-of-firing
//! tests of the launch figures against the twin's prediction and its scatter. Their
//! thresholds come from the unit's noise model for a stated false-alarm rate per firing.

use super::noise::NoiseModel;

/// False flags per nominal firing a config gets unless it says otherwise.
pub const DEFAULT_FALSE_ALARM_PER_FIRING: f64 = 1e-3;

/// The detectors' settings (written by `identify --write` into `[detect]`, or by hand).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DetectorSettings {
    /// The false-alarm probability per nominal firing the thresholds were derived for.
    pub false_alarm_per_firing: f64,
    /// CUSUM reference value k: the smallest persistent shift looked for, in σ of the
    /// residual's mean over an effective sample (half the shift to detect).
    pub cusum_k: f64,
    /// CUSUM decision threshold h, in the same units.
    pub cusum_h: f64,
    /// End-of-firing tests: |measured − twin − bias| / σ above this flags the figure.
    pub end_z: f64,
}

/// Which detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Detector {
    /// The hand-set tolerance tubes (gross faults, the abort).
    Tube,
    /// The sequential test on normalised residuals.
    Cusum,
    /// The launch velocity against the twin's.
    EndLaunchVelocity,
    /// The peak acceleration against the twin's.
    EndPeakAcceleration,
    /// The charged pressure's decay while armed.
    LeakArmed,
    /// The pressure sensor's reading at rest before charging.
    PressureBias,
}

/// When in a firing a detector looks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    BeforeRelease,
    Launch,
    End,
}

/// A detector's largest statistic in one trial, against its threshold (for `power`'s ROC and
/// for the record: the statistic may be below the threshold).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectorReading {
    pub detector: Detector,
    /// The residual channel it watched, for per-channel detectors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channel: Option<super::monitor::Quantity>,
    pub phase: Phase,
    pub statistic: f64,
    pub threshold: f64,
}

impl DetectorSettings {
    /// The thresholds for `false_alarm_per_firing` on a unit with this noise model.
    pub fn derive(noise: &NoiseModel, false_alarm_per_firing: f64) -> Self {
        // Placeholder to be replaced with the derivation from the noise model.
        let _ = noise;
        DetectorSettings {
            false_alarm_per_firing,
            cusum_k: 0.5,
            cusum_h: 5.0,
            end_z: 4.0,
        }
    }
}

/// A fault the bench can name, ranked by how well its signature fits what was seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    Leak,
    Efficiency,
    Friction,
    CableSlip,
    PressureBias,
    EncoderFault,
}

/// One candidate cause and its score (higher fits better; the ranking's order is the answer).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RankedCause {
    pub cause: Cause,
    pub score: f64,
}
