//! The trials: each firing of a replayed session as the bench compared it ([`TrialData`]),
//! collected from the bench core's records with its sensors' noise at rest, and trial lists
//! (`1-3,6`) naming them by number.
//!
//! **Data.** Each trial is what the bench compares: the upper slider's estimated velocity and
//! the cylinder pressure at the measured position since release, from the release to the
//! measured peak velocity (the launch), with the inflation pressure, ambient pressure and UAV
//! mass the bench started the twin with. The residuals are the bench's own comparison,
//! measured minus twin at the measured position, each divided by its sensor's noise. That noise
//! is measured too, at rest before each release (the spread of the velocity estimate and of the
//! pressure samples over the pre-release window), so no figure is assumed for it.

use crate::bench::twin::{launcher_at_release, Prediction};
use crate::bench::{Bench, EventKind, Record, Slider, TrialSummary};
use crate::config::BenchConfig;
use crate::model::ModelError;
use crate::protocol::map::{BusMap, Role};
use crate::replay::{feed, Session};
use std::collections::VecDeque;

/// Velocity noise below this is not believed (a noiseless simulation): 1 mm/s.
pub const MIN_VELOCITY_NOISE_MPS: f64 = 1e-3;
/// Pressure noise below this is not believed: 50 Pa.
pub const MIN_PRESSURE_NOISE_PA: f64 = 50.0;
/// A trial whose measured launch velocity is below this did not move.
pub const MIN_MOTION_MPS: f64 = 1.0;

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
    bus: BusMap,
    values: Vec<f64>,
    /// The ambient pressure, for an absolute pressure sensor (the bench's own rule).
    ambient_pa: f64,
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
            Record::Raw(tf) => {
                let Ok(index) = self.bus.codec().decode_indexed(&tf.frame, &mut self.values) else {
                    return;
                };
                for role in self.bus.roles_in(index) {
                    let b = self.bus.binding(role).expect("the message carries the role");
                    match role {
                        Role::AmbientPressure => self.ambient_pa = b.si(&self.values),
                        Role::Pressure => {
                            let p = b.si(&self.values);
                            self.samples.push_back(Sample::Pressure {
                                t_ns: tf.t_ns,
                                x_m: self.x_m,
                                p_pa: if b.absolute { p - self.ambient_pa } else { p },
                            });
                        }
                        _ => {}
                    }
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
    let window_ns = (cfg.bench.pre_release_window_s * 1e9) as u64;
    let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
    let mut c = Collector {
        bus: cfg.bus.clone(),
        ambient_pa: cfg.launcher.cylinder.atmospheric_pressure_pa,
        values: Vec::with_capacity(8),
        window_ns,
        samples: VecDeque::with_capacity(4096),
        x_m: 0.0,
        in_trial: false,
        trials: Vec::new(),
    };
    let (mut records, mut send) = (Vec::with_capacity(64), Vec::with_capacity(8));
    for input in crate::replay::each(&session.inputs) {
        feed(&mut bench, &input, &mut records, &mut send);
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

/// Parses a trial list: `1,2,5` or ranges `1-3,6`.
/// Most trials one list may name (a campaign plan holds at most as many firings).
pub const MAX_LISTED_TRIALS: usize = 10_000;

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
                if b - a >= MAX_LISTED_TRIALS {
                    return Err(format!("`{part}`: more than {MAX_LISTED_TRIALS} trials"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
        }
        if out.len() > MAX_LISTED_TRIALS {
            return Err(format!("more than {MAX_LISTED_TRIALS} trials"));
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
        // A range too long to be trials is refused before anything is allocated.
        for huge in ["1-18446744073709551615", "1-99999999999", "1-10001"] {
            assert!(parse_list(huge).unwrap_err().contains("more than"), "{huge}");
        }
        for bad in ["", "0", "a", "3-1", "1,,x"] {
            assert!(parse_list(bad).is_err(), "{bad}");
        }
    }
}
