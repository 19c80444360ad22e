//! Sweeps: a grid over one or more design variables (`NAME=FROM:TO:STEPS` each), every point
//! configured and validated like a config, then run on the chosen model in parallel.

use super::{configure, StudyError, Variable};
use crate::config::BenchConfig;
use crate::model::{self, Curves, LaunchMetrics, ModelError, ModelKind};
use rayon::prelude::*;

/// One swept variable: `NAME=FROM:TO:STEPS`.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub variable: Variable,
    pub from: f64,
    pub to: f64,
    pub steps: usize,
}

impl std::str::FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let usage = || format!("`{s}` is not NAME=FROM:TO:STEPS (e.g. P0=0.22e6:0.581e6:20)");
        let (name, range) = s.split_once('=').ok_or_else(usage)?;
        let variable = Variable::parse(name).map_err(|e| e.to_string())?;
        let parts: Vec<&str> = range.split(':').collect();
        let [from, to, steps] = parts[..] else {
            return Err(usage());
        };
        let num = |t: &str| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("`{t}` in `{s}` is not a finite number"))
        };
        let steps: usize = steps
            .trim()
            .parse()
            .ok()
            .filter(|n| (1..=10_000).contains(n))
            .ok_or_else(|| format!("STEPS in `{s}` must be a whole number from 1 to 10000"))?;
        Ok(Axis {
            variable,
            from: num(from)?,
            to: num(to)?,
            steps,
        })
    }
}

impl Axis {
    /// The values, evenly spaced from `from` to `to` inclusive.
    pub fn values(&self) -> Vec<f64> {
        if self.steps == 1 {
            return vec![self.from];
        }
        let n = (self.steps - 1) as f64;
        (0..self.steps)
            .map(|i| self.from + (self.to - self.from) * i as f64 / n)
            .collect()
    }
}

/// One point of a sweep: the values (in axis order) and what the model made of them.
#[derive(Debug, Clone)]
pub struct SweepPoint {
    pub values: Vec<f64>,
    pub outcome: Result<LaunchMetrics, ModelError>,
    pub curves: Option<Curves>,
}

#[derive(Debug, Clone)]
pub struct Sweep {
    pub axes: Vec<Axis>,
    pub kind: ModelKind,
    /// Row-major over the axes: the last axis varies fastest.
    pub points: Vec<SweepPoint>,
}

/// Most points a sweep may have (a 1000 × 1000 grid).
pub const MAX_SWEEP_POINTS: usize = 1_000_000;

/// Runs `kind` at every point of the grid, in parallel. A value the config refuses ends the sweep
/// with that error; a point where the launcher does not launch is kept, with its model error.
pub fn sweep(base: &BenchConfig, axes: &[Axis], kind: ModelKind, keep_curves: bool) -> Result<Sweep, StudyError> {
    if axes.is_empty() {
        return Err(StudyError::Spec("a sweep needs at least one --vary".into()));
    }
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.variable == a.variable) {
            return Err(StudyError::Spec(format!("{} is varied twice", a.variable)));
        }
    }
    let total = axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.steps));
    let total = total
        .filter(|&n| n <= MAX_SWEEP_POINTS)
        .ok_or_else(|| StudyError::Spec(format!("the grid has more than {MAX_SWEEP_POINTS} points")))?;
    let values: Vec<Vec<f64>> = axes.iter().map(Axis::values).collect();
    let points = (0..total)
        .into_par_iter()
        .map(|index| {
            let mut rest = index;
            let mut at = vec![0.0; axes.len()];
            for (k, vals) in values.iter().enumerate().rev() {
                at[k] = vals[rest % vals.len()];
                rest /= vals.len();
            }
            let assignments: Vec<(&Variable, f64)> = axes.iter().map(|a| &a.variable).zip(at.iter().copied()).collect();
            let cfg = configure(base, &assignments)?;
            let (outcome, curves) = if keep_curves {
                match model::simulate_with_curves(kind, &cfg.launcher, &cfg.solver) {
                    Ok((m, c)) => (Ok(m), Some(c)),
                    Err(e) => (Err(e), None),
                }
            } else {
                (model::simulate(kind, &cfg.launcher, &cfg.solver, &mut ()), None)
            };
            Ok(SweepPoint {
                values: at,
                outcome,
                curves,
            })
        })
        .collect::<Result<Vec<_>, StudyError>>()?;
    Ok(Sweep {
        axes: axes.to_vec(),
        kind,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_parses_and_spaces_evenly() {
        let a: Axis = "P0=0.2e6:0.6e6:5".parse().unwrap();
        assert_eq!(a.variable, Variable::InflationPressure);
        assert_eq!(a.values(), vec![0.2e6, 0.3e6, 0.4e6, 0.5e6, 0.6e6]);
        let k: Axis = "friction.slider_rail=0:0.01:2".parse().unwrap();
        assert_eq!(k.variable, Variable::Key("friction.slider_rail".into()));
        for bad in ["P0", "P0=1:2", "P0=1:2:0", "P0=a:2:3", "Q=1:2:3", "P0=1:inf:3"] {
            assert!(bad.parse::<Axis>().is_err(), "{bad}");
        }
    }
}
