//! Identification of the twin's unknowns from recorded firings (issue 15).
//!
//! `calibrate` fits the twin to the paper's four figures; this fits it to a launcher's own
//! firings. Pure: it takes the sessions already read into memory (the `replay` readers do the
//! files), runs the bench core over them to find the trials, and fits in memory.
//!
//! **Data.** Each trial is what the bench compares: the upper slider's estimated velocity and
//! the cylinder pressure at the measured position since release, from the release to the
//! measured peak velocity (the launch), with the inflation pressure, ambient pressure and UAV
//! mass the bench started the twin with. The residuals are the bench's own comparison,
//! measured minus twin at the measured position, each divided by its sensor's noise. That noise
//! is measured too, at rest before each release (the spread of the velocity estimate and of the
//! pressure samples over the pre-release window), so no figure is assumed for it.
//!
//! **Parameters.** Any numeric launcher key of the config (`--free`), set through the config's
//! own `--set` path (so every value the solver tries is validated as a user's would be), with
//! the bounds that validation allows; and [`WEDGE_SCALE`], a factor on every wedge slope.
//!
//! **Solver** ([`fit`]): Levenberg–Marquardt within the bounds, the trials evaluated in parallel,
//! inside an iteratively reweighted loop with a Cauchy weight per trial, so that one bad firing
//! (a leak, a slipping cable) is weighed down and named instead of pulling the fit.

pub mod fit;
mod lm;
mod stats;

use crate::bench::twin::{launcher_at_release, Prediction};
use crate::bench::{Bench, EventKind, Record, Slider, TrialSummary};
use crate::can::Codec;
use crate::config::{self, BenchConfig, ConfigError, Override};
use crate::model::ModelError;
use crate::replay::{Input, Session};
use std::collections::VecDeque;

pub use fit::{identify, Fit, FitOptions, FittedParam, Inseparable, Separator, TrialFit};

/// The pseudo-key of the wedge correction: every slope of `[wedge] slope` times this factor.
pub const WEDGE_SCALE: &str = "wedge.slope_scale";
/// Bounds of the wedge correction: a wedge more than a factor of two off its drawing is not a
/// correction but another wedge.
pub const WEDGE_SCALE_BOUNDS: (f64, f64) = (0.5, 2.0);
/// The keys fitted when `--free` is not given.
pub const DEFAULT_FREE: [&str; 2] = ["cylinder.efficiency", "friction.slider_rail"];

/// Velocity noise below this is not believed (a noiseless simulation): 1 mm/s.
pub const MIN_VELOCITY_NOISE_MPS: f64 = 1e-3;
/// Pressure noise below this is not believed: 50 Pa.
pub const MIN_PRESSURE_NOISE_PA: f64 = 50.0;
/// A trial whose measured launch velocity is below this did not move.
pub const MIN_MOTION_MPS: f64 = 1.0;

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
    #[error("writing the config: {0}")]
    Write(String),
}

/// One trial as the bench compared it, ready to fit.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialData {
    /// 1-based, across all inputs in order.
    pub number: usize,
    pub source: String,
    /// The bench's trial number within its source.
    pub source_trial: u32,
    pub inflation_pressure_pa: f64,
    pub ambient_pressure_pa: f64,
    pub uav_mass_kg: f64,
    /// The peak of the velocity estimate after release.
    pub measured_launch_velocity_mps: f64,
    /// (position since release, velocity estimate), in time order.
    pub velocity: Vec<(f64, f64)>,
    /// (position since release, cylinder gauge pressure), in time order.
    pub pressure: Vec<(f64, f64)>,
    /// Spread of the velocity estimate at rest before release (at least the minimum).
    pub velocity_noise_mps: f64,
    /// Spread of the pressure samples before release (at least the minimum).
    pub pressure_noise_pa: f64,
    /// The bench's own launch velocity for the trial (within the config's twin's launch).
    pub bench_launch_velocity_mps: f64,
    /// The kinds of the flags the bench raised on the trial with the config it was read with.
    pub flags: Vec<String>,
}

impl TrialData {
    pub fn has_motion(&self) -> bool {
        self.measured_launch_velocity_mps >= MIN_MOTION_MPS && self.velocity.len() >= 3
    }

    /// The twin's prediction for this trial with `cfg`'s launcher.
    pub fn predict(&self, cfg: &BenchConfig) -> Result<Prediction, ModelError> {
        let l = launcher_at_release(
            &cfg.launcher,
            self.inflation_pressure_pa,
            self.ambient_pressure_pa,
            self.uav_mass_kg,
        );
        Prediction::new(&l, &cfg.solver)
    }
}

#[derive(Debug, Clone, Copy)]
enum Sample {
    /// Upper slider estimate: sample time, absolute position, velocity.
    Velocity { t_ns: u64, x_m: f64, v_mps: f64 },
    /// Pressure frame: arrival time, the upper slider's position then, pressure.
    Pressure { t_ns: u64, x_m: f64, p_pa: f64 },
}

impl Sample {
    fn t_ns(&self) -> u64 {
        match *self {
            Sample::Velocity { t_ns, .. } | Sample::Pressure { t_ns, .. } => t_ns,
        }
    }
}

/// Collects the trials from the bench's records, as they come.
struct Collector {
    codec: Codec,
    values: Vec<f64>,
    window_ns: u64,
    samples: VecDeque<Sample>,
    x_m: f64,
    in_trial: bool,
    trials: Vec<(TrialSummary, Vec<Sample>)>,
}

impl Collector {
    fn on_record(&mut self, r: &Record) {
        match r {
            Record::Estimate {
                slider: Slider::Upper,
                estimate: e,
                ..
            } => {
                self.x_m = e.x_m;
                self.samples.push_back(Sample::Velocity {
                    t_ns: e.t_ns,
                    x_m: e.x_m,
                    v_mps: e.v_mps,
                });
            }
            Record::Raw(tf) if tf.frame.id == 0x101 && !tf.frame.extended => {
                if let Ok(m) = self.codec.decode_into(0x101, tf.frame.payload(), &mut self.values) {
                    let p = m
                        .signal("PressureGauge")
                        .map_or(self.values[0], |(i, _)| self.values[i]);
                    self.samples.push_back(Sample::Pressure {
                        t_ns: tf.t_ns,
                        x_m: self.x_m,
                        p_pa: p,
                    });
                }
            }
            Record::Event {
                kind: EventKind::Release,
                ..
            } => self.in_trial = true,
            Record::Trial(s) => {
                self.in_trial = false;
                let samples: Vec<Sample> = self.samples.drain(..).collect();
                self.trials.push(((**s).clone(), samples));
            }
            _ => {}
        }
        if !self.in_trial {
            // Between trials keep only what a release may need: its pre-release window (and
            // a margin for a release dated earlier from the first motion).
            let now = self.samples.back().map_or(0, Sample::t_ns);
            let keep = self.window_ns + 200_000_000;
            while self
                .samples
                .front()
                .is_some_and(|s| now.saturating_sub(s.t_ns()) > keep)
            {
                self.samples.pop_front();
            }
        }
    }
}

/// Standard deviation of a series (the velocity estimate at rest: its filter makes consecutive
/// values alike, so the spread about the mean is what counts).
fn spread(values: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = values.collect();
    if v.len() < 5 {
        return None;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    Some((v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt())
}

/// Noise of raw sensor samples from their second differences (median absolute deviation, / √6
/// for white noise): a ramp (the end of the charge) or a slow drain (a leak in the armed
/// cylinder) inside the pre-release window does not count as noise, only its kinks.
fn difference_noise(values: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = values.collect();
    if v.len() < 7 {
        return None;
    }
    let mut d: Vec<f64> = v.windows(3).map(|w| w[2] - 2.0 * w[1] + w[0]).collect();
    d.sort_by(f64::total_cmp);
    let med = d[d.len() / 2];
    let mut dev: Vec<f64> = d.iter().map(|x| (x - med).abs()).collect();
    dev.sort_by(f64::total_cmp);
    Some(1.4826 * dev[dev.len() / 2] / 6f64.sqrt())
}

fn trial_data(summary: &TrialSummary, samples: &[Sample], window_ns: u64, source: &str, number: usize) -> TrialData {
    let release = summary.release_t_ns;
    // The launch ends at the peak of the velocity estimate after release (the samples end when
    // the trial does). Not the bench's own launch window: that ends where the config's twin
    // releases the UAV, and a twin that is off (what is being fitted) would cut it short.
    let (end, peak_mps) = samples
        .iter()
        .filter_map(|s| match *s {
            Sample::Velocity { t_ns, v_mps, .. } if t_ns >= release => Some((t_ns, v_mps)),
            _ => None,
        })
        .fold(
            (release, f64::NEG_INFINITY),
            |best, (t, v)| if v > best.1 { (t, v) } else { best },
        );
    // The rest position: the last estimate taken at or before release (the bench's own
    // reference is the position it rested at).
    let x0 = samples
        .iter()
        .rev()
        .find_map(|s| match *s {
            Sample::Velocity { t_ns, x_m, .. } if t_ns <= release => Some(x_m),
            _ => None,
        })
        .or_else(|| {
            samples.iter().find_map(|s| match *s {
                Sample::Velocity { x_m, .. } => Some(x_m),
                _ => None,
            })
        })
        .unwrap_or(0.0);
    let before = |t: u64| t < release && release - t <= window_ns;
    let during = |t: u64| t >= release && t <= end;
    let velocity_noise = spread(samples.iter().filter_map(|s| match *s {
        Sample::Velocity { t_ns, v_mps, .. } if before(t_ns) => Some(v_mps),
        _ => None,
    }));
    let pressure_noise = difference_noise(samples.iter().filter_map(|s| match *s {
        Sample::Pressure { t_ns, p_pa, .. } if before(t_ns) => Some(p_pa),
        _ => None,
    }));
    TrialData {
        number,
        source: source.to_string(),
        source_trial: summary.trial,
        inflation_pressure_pa: summary.inflation_pressure_pa,
        ambient_pressure_pa: summary.ambient_pressure_pa,
        uav_mass_kg: summary.uav_mass_kg,
        measured_launch_velocity_mps: if peak_mps.is_finite() { peak_mps } else { 0.0 },
        velocity: samples
            .iter()
            .filter_map(|s| match *s {
                Sample::Velocity { t_ns, x_m, v_mps } if during(t_ns) => Some((x_m - x0, v_mps)),
                _ => None,
            })
            .collect(),
        pressure: samples
            .iter()
            .filter_map(|s| match *s {
                Sample::Pressure { t_ns, x_m, p_pa } if during(t_ns) => Some((x_m - x0, p_pa)),
                _ => None,
            })
            .collect(),
        velocity_noise_mps: velocity_noise.unwrap_or(0.0).max(MIN_VELOCITY_NOISE_MPS),
        pressure_noise_pa: pressure_noise.unwrap_or(0.0).max(MIN_PRESSURE_NOISE_PA),
        bench_launch_velocity_mps: summary.launch_velocity_mps,
        flags: summary.flags.iter().map(|f| f.kind.to_string()).collect(),
    }
}

/// Runs the bench core over a session's inputs with `cfg` (as `replay` does) and returns its
/// trials, numbered from `first_number`. A candump log's trials get the config's UAV mass; an
/// MCAP recording's the mass it recorded.
pub fn trials_from_session(session: &Session, cfg: &BenchConfig, first_number: usize) -> Vec<TrialData> {
    let codec = crate::protocol::codec().clone();
    let window_ns = (cfg.bench.pre_release_window_s * 1e9) as u64;
    let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, codec.clone(), None);
    let mut c = Collector {
        codec,
        values: Vec::with_capacity(8),
        window_ns,
        samples: VecDeque::with_capacity(4096),
        x_m: 0.0,
        in_trial: false,
        trials: Vec::new(),
    };
    let (mut records, mut send) = (Vec::with_capacity(64), Vec::with_capacity(8));
    for input in &session.inputs {
        match input {
            Input::Frame(f) => bench.on_frame(f, &mut records, &mut send),
            Input::Tick(t) => bench.tick(*t, &mut records, &mut send),
            Input::UavMass { t_ns, kg } => bench.set_uav_mass(*t_ns, *kg, &mut Vec::new()),
        }
        send.clear();
        for r in records.drain(..) {
            c.on_record(&r);
        }
    }
    c.trials
        .iter()
        .enumerate()
        .map(|(i, (s, samples))| trial_data(s, samples, window_ns, &session.source, first_number + i))
        .collect()
}

/// A parameter to fit: its name, the config's value, and the bounds the config allows.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FreeParam {
    pub name: String,
    pub initial: f64,
    pub lower: f64,
    pub upper: f64,
    /// The range as the validation says it, e.g. `(0, 1]`.
    pub allowed: String,
}

/// Keys that are the trial's own inputs, or the bench's settings, not the launcher's unknowns.
fn refused(key: &str) -> Option<&'static str> {
    match key {
        "cylinder.inflation_pressure_pa" | "environment.atmospheric_pressure_pa" | "uav.mass_kg" => {
            Some("each trial sets it from its own measurement")
        }
        k if ["bench.", "monitor.", "solver."].iter().any(|p| k.starts_with(p)) => {
            Some("a setting of the bench, not of the launcher's twin")
        }
        _ => None,
    }
}

fn bad_key(key: &str, message: impl Into<String>) -> IdentifyError {
    IdentifyError::BadKey {
        key: key.to_string(),
        message: message.into(),
    }
}

/// Reads `allowed is [lo, hi]` (or with open ends) from a validation message.
fn allowed_range(message: &str) -> Option<(f64, bool, f64, bool)> {
    let rest = &message[message.find("allowed is ")? + "allowed is ".len()..];
    let lo_open = match rest.chars().next()? {
        '(' => true,
        '[' => false,
        _ => return None,
    };
    let close = rest.find([')', ']'])?;
    let hi_open = rest[close..].starts_with(')');
    let (lo, hi) = rest[1..close].split_once(',')?;
    Some((lo.trim().parse().ok()?, lo_open, hi.trim().parse().ok()?, hi_open))
}

/// Formats a value for a `--set` (always a TOML float).
fn toml_float(v: f64) -> String {
    let s = format!("{v:?}");
    if s.contains(['.', 'e', 'E']) || s.contains("inf") {
        s
    } else {
        format!("{s}.0")
    }
}

/// The free parameters named by `keys`, with the config's values and its validation's bounds
/// (found by asking the validation about values far outside any range).
pub fn free_params(cfg: &BenchConfig, keys: &[String]) -> Result<Vec<FreeParam>, IdentifyError> {
    let doc: toml_edit::DocumentMut = cfg
        .text
        .parse()
        .map_err(|e: toml_edit::TomlError| bad_key("", format!("the config is not TOML: {e}")))?;
    let mut out: Vec<FreeParam> = Vec::new();
    for key in keys {
        let key = key.trim();
        if out.iter().any(|p| p.name == key) {
            return Err(bad_key(key, "named twice"));
        }
        if key == WEDGE_SCALE {
            out.push(FreeParam {
                name: key.to_string(),
                initial: 1.0,
                lower: WEDGE_SCALE_BOUNDS.0,
                upper: WEDGE_SCALE_BOUNDS.1,
                allowed: format!("[{}, {}]", WEDGE_SCALE_BOUNDS.0, WEDGE_SCALE_BOUNDS.1),
            });
            continue;
        }
        if let Some(why) = refused(key) {
            return Err(bad_key(key, why));
        }
        let mut item = doc.as_item();
        for part in key.split('.') {
            item = item
                .get(part)
                .ok_or_else(|| bad_key(key, format!("no such key in {}", cfg.origin)))?;
        }
        let initial = match item.as_value() {
            Some(toml_edit::Value::Float(f)) => *f.value(),
            Some(toml_edit::Value::Integer(_)) => {
                return Err(bad_key(key, "an integer (a count), not a continuous parameter"))
            }
            _ => return Err(bad_key(key, "not a number")),
        };
        let probe = |v: f64| -> Result<Option<(f64, bool, f64, bool)>, IdentifyError> {
            let o = Override {
                key: key.to_string(),
                value: toml_float(v),
            };
            match config::parse(&cfg.origin, &cfg.text, &[o]) {
                Ok(_) => Ok(None),
                Err(e) => allowed_range(&e.to_string())
                    .map(Some)
                    .ok_or_else(|| bad_key(key, format!("cannot read its bounds from the validation: {e}"))),
            }
        };
        let below = probe(-1e300)?;
        let above = probe(1e300)?;
        let range = below.or(above);
        let Some((lo, lo_open, hi, hi_open)) = range else {
            return Err(bad_key(
                key,
                "the config's validation sets no bounds on it: not a launcher parameter to fit",
            ));
        };
        // Inside an open end by a hair, so the value the solver tries is allowed.
        let width = (hi - lo).abs().max(1e-12);
        out.push(FreeParam {
            name: key.to_string(),
            initial,
            lower: if lo_open { lo + 1e-9 * width } else { lo },
            upper: if hi_open { hi - 1e-9 * width } else { hi },
            allowed: format!(
                "{}{lo}, {hi}{}",
                if lo_open { '(' } else { '[' },
                if hi_open { ')' } else { ']' }
            ),
        });
    }
    if out.is_empty() {
        return Err(bad_key("", "no parameter to fit"));
    }
    Ok(out)
}

/// The config with the parameters set to `values`, through the config's own validation.
pub fn config_with(cfg: &BenchConfig, params: &[FreeParam], values: &[f64]) -> Result<BenchConfig, ConfigError> {
    let overrides: Vec<Override> = params
        .iter()
        .zip(values)
        .map(|(p, &v)| {
            if p.name == WEDGE_SCALE {
                let slopes: Vec<String> = cfg.launcher.wedge.slopes().iter().map(|s| toml_float(s * v)).collect();
                Override {
                    key: "wedge.slope".into(),
                    value: format!("[{}]", slopes.join(", ")),
                }
            } else {
                Override {
                    key: p.name.clone(),
                    value: toml_float(v),
                }
            }
        })
        .collect();
    let mut c = config::parse(&cfg.origin, &cfg.text, &overrides)?;
    // The text stays the caller's (the overrides are the solver's, not the user's).
    c.text.clone_from(&cfg.text);
    Ok(c)
}

/// Rounds to `digits` significant digits, so the written file stays readable.
fn round(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// The config text with the fitted values, its layout and comments kept, and `note` (lines,
/// without `#`) put on top as a comment.
pub fn write_config(text: &str, fitted: &[(String, f64)], note: &[String]) -> Result<String, IdentifyError> {
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e: toml_edit::TomlError| IdentifyError::Write(e.to_string()))?;
    for (name, value) in fitted {
        let (path, v): (&str, toml_edit::Value) = if name == WEDGE_SCALE {
            let slopes = doc
                .get("wedge")
                .and_then(|w| w.get("slope"))
                .and_then(|s| s.as_array())
                .ok_or_else(|| IdentifyError::Write("no [wedge] slope array".into()))?;
            let mut a = toml_edit::Array::new();
            for s in slopes.iter() {
                let s = s
                    .as_float()
                    .ok_or_else(|| IdentifyError::Write("a wedge slope is not a number".into()))?;
                a.push(round(s * value, 9));
            }
            ("wedge.slope", a.into())
        } else {
            (name.as_str(), round(*value, 6).into())
        };
        let mut item = doc.as_item_mut();
        for part in path.split('.') {
            item = item
                .get_mut(part)
                .ok_or_else(|| IdentifyError::Write(format!("no key {path} in the config")))?;
        }
        let mut v = v;
        if let Some(old) = item.as_value() {
            *v.decor_mut() = old.decor().clone();
        }
        *item = toml_edit::Item::Value(v);
    }
    let mut out = String::new();
    for line in note {
        out.push_str("# ");
        out.push_str(line);
        out.push('\n');
    }
    out.push_str(&doc.to_string());
    Ok(out)
}

/// Parses a trial list: `1,2,5` or ranges `1-3,6`.
pub fn parse_list(s: &str) -> Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |t: &str| {
            t.trim()
                .parse::<usize>()
                .ok()
                .filter(|&n| n >= 1)
                .ok_or_else(|| format!("`{t}` is not a trial number (1, 2, …)"))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("`{part}`: the range runs backwards"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
    }
    if out.is_empty() {
        return Err("an empty trial list".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_come_from_the_config_validation() {
        let cfg = config::reference();
        let p = free_params(
            &cfg,
            &[
                "cylinder.efficiency".into(),
                "friction.slider_rail".into(),
                WEDGE_SCALE.into(),
            ],
        )
        .unwrap();
        assert_eq!(p[0].initial, cfg.launcher.cylinder.efficiency);
        // (0, 1]: open below, closed above.
        assert!(p[0].lower > 0.0 && p[0].lower < 1e-6, "{:?}", p[0]);
        assert_eq!(p[0].upper, 1.0);
        assert_eq!(p[0].allowed, "(0, 1]");
        assert_eq!((p[1].lower, p[1].upper), (0.0, 0.5));
        assert_eq!(p[1].initial, cfg.launcher.friction.slider_rail);
        assert_eq!((p[2].lower, p[2].upper, p[2].initial), (0.5, 2.0, 1.0));
    }

    #[test]
    fn keys_that_are_not_launcher_unknowns_are_refused_by_name() {
        let cfg = config::reference();
        for (key, why) in [
            ("uav.mass_kg", "own measurement"),
            ("monitor.velocity_rel", "setting of the bench"),
            ("plant.drive_pulleys", "integer"),
            ("cylinder.colour", "no such key"),
            ("solver.twin_step_s", "setting of the bench"),
        ] {
            let e = free_params(&cfg, &[key.into()]).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains(why), "{key}: {e}");
        }
    }

    #[test]
    fn config_with_sets_values_through_validation() {
        let cfg = config::reference();
        let p = free_params(&cfg, &["cylinder.efficiency".into(), WEDGE_SCALE.into()]).unwrap();
        let c = config_with(&cfg, &p, &[0.8, 1.1]).unwrap();
        assert_eq!(c.launcher.cylinder.efficiency, 0.8);
        let (a, b) = (cfg.launcher.wedge.slopes(), c.launcher.wedge.slopes());
        assert!(a.iter().zip(b).all(|(x, y)| (y - 1.1 * x).abs() < 1e-12));
        assert!(
            config_with(&cfg, &p, &[1.5, 1.0]).is_err(),
            "efficiency above 1 is refused"
        );
    }

    #[test]
    fn written_config_keeps_comments_and_parses_to_the_fitted_values() {
        let cfg = config::reference();
        let text = write_config(
            &cfg.text,
            &[("cylinder.efficiency".into(), 0.8234567891), (WEDGE_SCALE.into(), 1.5)],
            &["fitted by a test".into()],
        )
        .unwrap();
        assert!(text.starts_with("# fitted by a test\n"));
        assert!(text.contains("# piston efficiency μ (seals, leakage)"), "comment kept");
        let c = config::parse("written", &text, &[]).unwrap();
        assert_eq!(c.launcher.cylinder.efficiency, 0.823457);
        let (a, b) = (cfg.launcher.wedge.slopes(), c.launcher.wedge.slopes());
        assert!(a.iter().zip(b).all(|(x, y)| (y - 1.5 * x).abs() < 1e-8 * x.max(1e-3)));
    }

    #[test]
    fn pressure_noise_ignores_a_ramp() {
        // 500 Pa of Gaussian noise (Box–Muller on a fixed LCG) after a ramp of 2 kPa per sample.
        let mut seed = 12345u64;
        let mut uniform = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let series: Vec<f64> = (0..400)
            .map(|i| {
                let base = 500_000.0 - 2000.0 * (60 - i.min(60)) as f64;
                let g = (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos();
                base + 500.0 * g
            })
            .collect();
        let n = difference_noise(series.iter().copied()).unwrap();
        assert!((n - 500.0).abs() < 75.0, "{n}");
        assert!(
            spread(series.into_iter()).unwrap() > 5000.0,
            "the plain spread sees the ramp"
        );
    }

    #[test]
    fn trial_lists() {
        assert_eq!(parse_list("1,3-5, 7").unwrap(), vec![1, 3, 4, 5, 7]);
        for bad in ["", "0", "a", "3-1", "1,,x"] {
            assert!(parse_list(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn allowed_ranges_parse() {
        assert_eq!(
            allowed_range("x: -1 is out of range: allowed is (0, 1000] kg"),
            Some((0.0, true, 1000.0, false))
        );
        assert_eq!(allowed_range("no range here"), None);
    }
}
