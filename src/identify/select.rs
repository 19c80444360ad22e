//! Which trials a fit uses: those named (`--trials`), else every trial with motion that is not
//! held out (`--validate`); each number once, each in the recordings, none both fitted and
//! held out.

use super::{IdentifyError, TrialData};

/// The trials of a fit, by number across the recordings (1-based).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Selection {
    #[serde(rename = "fitted_trials")]
    pub fitted: Vec<usize>,
    #[serde(rename = "held_out_trials")]
    pub held_out: Vec<usize>,
    /// Trials without motion left out of the default selection (none when `--trials` names them).
    pub skipped_without_motion: Vec<usize>,
}

impl Selection {
    /// The trials numbered by `numbers`, in that order.
    pub fn pick(all: &[TrialData], numbers: &[usize]) -> Vec<TrialData> {
        numbers.iter().filter_map(|&n| all.get(n - 1).cloned()).collect()
    }
}

/// The selection from the trials read and the lists given.
pub fn select(
    all: &[TrialData],
    trials: Option<&[usize]>,
    validate: Option<&[usize]>,
) -> Result<Selection, IdentifyError> {
    let held_out = validate.unwrap_or_default().to_vec();
    let fitted: Vec<usize> = match trials {
        Some(l) => l.to_vec(),
        None => all
            .iter()
            .filter(|t| t.has_motion() && !held_out.contains(&t.number))
            .map(|t| t.number)
            .collect(),
    };
    for list in [&fitted, &held_out] {
        for (i, &n) in list.iter().enumerate() {
            if n == 0 || n > all.len() {
                return Err(IdentifyError::NoSuchTrial(n));
            }
            // A trial counted twice would count as two firings and shrink the standard errors.
            if list[..i].contains(&n) {
                return Err(IdentifyError::NamedTwice(n));
            }
        }
    }
    if let Some(&n) = fitted.iter().find(|n| held_out.contains(n)) {
        return Err(IdentifyError::BothFittedAndHeldOut(n));
    }
    let skipped_without_motion = if trials.is_some() {
        Vec::new()
    } else {
        all.iter()
            .filter(|t| !t.has_motion() && !held_out.contains(&t.number))
            .map(|t| t.number)
            .collect()
    };
    Ok(Selection {
        fitted,
        held_out,
        skipped_without_motion,
    })
}
