//! Identification of the twin's unknowns from recorded firings.
//!
//! `calibrate` fits the twin to the paper's four figures; this fits it to a launcher's own
//! firings. Pure: it takes the sessions already read into memory (the `replay` readers do the
//! files), runs the bench core over them to find the trials, and fits in memory.
//!
//! The trials (`trials.rs`) and which of them a fit uses (`select.rs`), the free parameters and their bounds (`params.rs`), the fit
//! (`fit.rs`, with `lm.rs` and `stats.rs`) and the written config (`write.rs`); this file is
//! the errors and the public paths. After the fit, `noise.rs` estimates the unit's noise model on
//! the fitted trials replayed with the fitted config.
//!
//! **Solver** ([`fit`]): Levenberg–Marquardt within the bounds, the trials evaluated in parallel,
//! inside an iteratively reweighted loop with a Cauchy weight per trial, so that one bad firing
//! (a leak, a slipping cable) is weighed down and named instead of pulling the fit.

pub mod fit;
mod lm;
pub mod noise;
mod params;
mod select;
mod stats;
mod trials;
mod write;

use crate::config::ConfigError;
use crate::model::ModelError;

pub use fit::{identify, Fit, FitOptions, FittedParam, Inseparable, Separator, TrialFit};
pub use noise::{noise_model, residuals_from_session, NoiseEstimate, TrialResiduals};
pub use params::{config_with, free_params, FreeParam, DEFAULT_FREE, WEDGE_SCALE, WEDGE_SCALE_BOUNDS};
pub use select::{select, Selection};
pub use trials::{
    parse_list, trials_from_session, TrialData, MIN_MOTION_MPS, MIN_PRESSURE_NOISE_PA, MIN_VELOCITY_NOISE_MPS,
};
pub use write::{write_config, NoiseWrite};

/// A recording a fit read: where, its SHA-256 (the evidence's identity) and its trials.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Recording {
    pub path: String,
    pub sha256: String,
    pub trials: usize,
}

impl Recording {
    /// Refuses a recording given twice (by content, whatever its name): its firings would count
    /// twice and shrink the standard errors.
    pub fn check_distinct(recordings: &[Recording]) -> Result<(), IdentifyError> {
        for (i, r) in recordings.iter().enumerate() {
            if let Some(first) = recordings[..i].iter().find(|f| f.sha256 == r.sha256) {
                return Err(IdentifyError::SameRecording {
                    first: first.path.clone(),
                    second: r.path.clone(),
                    sha256: r.sha256.clone(),
                });
            }
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    #[error(
        "no trial with motion in the recordings (a trial needs a launch velocity of at least {MIN_MOTION_MPS} m/s)"
    )]
    NoMotion,
    #[error(
        "trial {trial} ({source_name} trial {source_trial}) has no motion (launch velocity {velocity_mps:.3} m/s)"
    )]
    TrialWithoutMotion {
        trial: usize,
        source_name: String,
        source_trial: u32,
        velocity_mps: f64,
    },
    #[error("trial {trial} ({source_name} trial {source_trial}) has no cylinder pressure data during its launch")]
    NoPressure {
        trial: usize,
        source_name: String,
        source_trial: u32,
    },
    #[error("{trials} trial(s) to fit but {params} free parameter(s): fit at least as many trials as parameters")]
    TooFewTrials { trials: usize, params: usize },
    #[error("no trial {0} in the recordings")]
    NoSuchTrial(usize),
    #[error("trial {0} is both fitted and held out (--trials and --validate)")]
    BothFittedAndHeldOut(usize),
    #[error("trial {0} is named twice: each firing counts once")]
    NamedTwice(usize),
    #[error("{second} is the same recording as {first} (SHA-256 {sha256}): each firing counts once")]
    SameRecording {
        first: String,
        second: String,
        sha256: String,
    },
    #[error("--free {key}: {message}")]
    BadKey { key: String, message: String },
    #[error("the twin does not launch with the config as given, for trial {trial}: {source}")]
    Twin {
        trial: usize,
        #[source]
        source: ModelError,
    },
    #[error("{message}")]
    Model { message: String },
    #[error("{0}")]
    Config(#[from] ConfigError),
}
