//! The written config: the fitted config's values written into its text by the config's one
//! writer ([`config::write_text`]), layout and comments kept, with a note on top; and with a
//! noise model, the `[noise]` and `[detect]` tables, each under a comment saying where its
//! numbers came from.

use super::{Fit, IdentifyError, NoiseEstimate, Recording, WEDGE_SCALE};
use crate::bench::detect::DetectorSettings;
use crate::bench::monitor::Quantity;
use crate::config::{self, TableNotes, Written};

/// Significant digits of a written fitted value: far below its standard error, readable.
const DIGITS: i32 = 6;

/// The noise model and thresholds written with the fitted values.
#[derive(Debug, Clone, Copy)]
pub struct NoiseWrite<'a> {
    pub estimate: &'a NoiseEstimate,
    pub detect: DetectorSettings,
    /// The recordings the trials came from (for the comment).
    pub recordings: &'a [Recording],
}

/// The fitted config's text with the fitted values (`fit.fitted`, the config the fit ended on)
/// and `note` (lines, without `#`) on top; with `noise`, its `[noise]` and `[detect]` tables.
pub fn write_config(fit: &Fit, note: &[String], noise: Option<&NoiseWrite<'_>>) -> Result<String, IdentifyError> {
    let keys: Vec<&str> = fit
        .params
        .iter()
        .map(|p| p.name.as_str())
        .filter(|&n| n != WEDGE_SCALE)
        .collect();
    let what = Written {
        keys: &keys,
        wedge: fit.params.iter().any(|p| p.name == WEDGE_SCALE),
        digits: DIGITS,
        note,
    };
    let Some(n) = noise else {
        return Ok(config::write_text(&fit.fitted, &what)?);
    };
    let mut cfg = fit.fitted.clone();
    cfg.bench.noise = Some(n.estimate.model);
    cfg.bench.detect = Some(n.detect);
    let (noise_note, detect_note) = table_notes(n);
    let notes = TableNotes {
        noise: &noise_note,
        detect: &detect_note,
    };
    Ok(config::write_text_and_tables(&cfg, &what, Some(&notes))?)
}

/// The comments above `[noise]` and `[detect]`.
fn table_notes(n: &NoiseWrite<'_>) -> (Vec<String>, Vec<String>) {
    let e = n.estimate;
    let trials: Vec<String> = e.trials.iter().map(usize::to_string).collect();
    let files: Vec<String> = n
        .recordings
        .iter()
        .map(|r| {
            let name = std::path::Path::new(&r.path)
                .file_name()
                .map_or_else(|| r.path.clone(), |f| f.to_string_lossy().into_owned());
            format!("{name} (sha256 {}…)", &r.sha256[..r.sha256.len().min(12)])
        })
        .collect();
    let samples: Vec<String> = Quantity::ALL
        .iter()
        .map(|&q| format!("{} {}", name(q), e.samples[q as usize]))
        .collect();
    let noise = vec![
        "The unit's noise model (launchbench identify): the residuals (measured − twin) of the fitted".to_string(),
        format!(
            "trial(s) {} of {}, replayed through the bench with the fitted config,",
            trials.join(", "),
            files.join(", ")
        ),
        "on the samples the monitor compares (the powered phase; accelerations after the settle time):".to_string(),
        format!("{} samples.", samples.join(", ")),
        "bias = mean residual, sigma = its σ about the bias, rho1 = lag-1 autocorrelation, n_eff =".to_string(),
        "effective independent samples per firing, n·(1 − ρ₁)/(1 + ρ₁) (AR(1)). Launch figures (measured − twin"
            .to_string(),
        "per firing): sigma = √(1 + 1/n)·max(s·t₀.₉₇₅(n−1)/1.96, √(σ_ch²/n_eff + σ_twin²)): the firings' own"
            .to_string(),
        "scatter widened for its n − 1 degrees of freedom, and at least the within-firing level and the fitted"
            .to_string(),
        "twin's prediction σ (its parameter covariance). See docs/noise-model.md.".to_string(),
    ];
    let d = n.detect;
    let detect = vec![
        format!(
            "The detectors' thresholds, derived from [noise] for {} false flags per nominal firing",
            d.false_alarm_per_firing
        ),
        "(identify --false-alarm; DetectorSettings::derive): each channel's CUSUM k and h in σ of its".to_string(),
        "normalised residual over an effective sample, end_z in σ of a launch figure. Hand-set tubes".to_string(),
        "([monitor]) stay as they are. See docs/noise-model.md.".to_string(),
    ];
    (noise, detect)
}

fn name(q: Quantity) -> &'static str {
    match q {
        Quantity::Velocity => "velocity",
        Quantity::Acceleration => "acceleration",
        Quantity::Pressure => "pressure",
        Quantity::Mechanical => "mechanical",
        Quantity::UavAccel => "UAV acceleration",
    }
}
