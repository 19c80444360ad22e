//! The bench's detection power, measured: Monte-Carlo lock-step firings of the virtual launcher
//! over varied nominal conditions, then each fault over a grid of magnitudes, each firing judged
//! by the bench exactly as a live one would be. Pure: a plan ([`PowerPlan`]), its firings
//! ([`scenario`]: what each varies, [`firing`]: one firing run and read), and the statistics
//! ([`stats`]) and their aggregation ([`aggregate`]). The shell runs the firings in parallel and
//! writes the reports.

pub mod aggregate;
pub mod firing;
pub mod rng;
pub mod scenario;
pub mod stats;

pub use aggregate::{aggregate, PowerReport};
pub use firing::{run_firing, run_firing_on, velocity_deficit, Outcome};
pub use scenario::{Scenario, Timeline, Variation};

use crate::bench::detect::{Cause, DetectorSettings, DEFAULT_FALSE_ALARM_PER_FIRING};
use crate::bench::noise::NoiseModel;
use crate::launcher::{Fault, FaultKind};

/// A fault the power run sweeps, by its one magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultFamily {
    /// Cylinder leak, fraction of the absolute charge lost per second, from the arming.
    Leak,
    /// Piston efficiency multiplied by the factor, during the firing.
    Efficiency,
    /// Extra Coulomb friction on the upper slider (N), during the firing.
    Friction,
    /// Drive cable slipping through its clamp (m/s), during the firing.
    CableSlip,
    /// The pressure sensor reads high by this (Pa), the whole session.
    PressureBias,
    /// The upper encoder repeats its value from 50 ms after the fire command (1: on).
    EncoderStuck,
    /// The upper encoder goes silent from 50 ms after the fire command (1: on).
    EncoderDropout,
}

/// When an encoder fault starts after the fire command: in the launch, where it matters.
pub const ENCODER_FAULT_DELAY_S: f64 = 0.05;

impl FaultFamily {
    pub const ALL: [FaultFamily; 7] = [
        FaultFamily::Leak,
        FaultFamily::Efficiency,
        FaultFamily::Friction,
        FaultFamily::CableSlip,
        FaultFamily::PressureBias,
        FaultFamily::EncoderStuck,
        FaultFamily::EncoderDropout,
    ];

    /// Its name on the command line (`--faults leak,friction`) and in the reports.
    pub fn name(self) -> &'static str {
        match self {
            FaultFamily::Leak => "leak",
            FaultFamily::Efficiency => "efficiency",
            FaultFamily::Friction => "friction",
            FaultFamily::CableSlip => "cable-slip",
            FaultFamily::PressureBias => "pressure-bias",
            FaultFamily::EncoderStuck => "encoder-stuck",
            FaultFamily::EncoderDropout => "encoder-dropout",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }

    /// The magnitude's unit.
    pub fn unit(self) -> &'static str {
        match self {
            FaultFamily::Leak => "1/s",
            FaultFamily::Efficiency => "×",
            FaultFamily::Friction => "N",
            FaultFamily::CableSlip => "m/s",
            FaultFamily::PressureBias => "Pa",
            FaultFamily::EncoderStuck | FaultFamily::EncoderDropout => "on",
        }
    }

    /// The magnitude that is no fault at all.
    pub fn null(self) -> f64 {
        match self {
            FaultFamily::Efficiency => 1.0,
            _ => 0.0,
        }
    }

    /// How far a magnitude is from no fault (grows with the fault; for ordering and for the
    /// minimum detectable magnitude's interpolation).
    pub fn size(self, magnitude: f64) -> f64 {
        (magnitude - self.null()).abs()
    }

    /// The default grid, the null magnitude first (it measures the false-alarm rate with the
    /// same firings' conditions). Spaced to bracket both the tubes' reach (2–5 % of launch
    /// velocity) and what a noise-derived threshold should reach (0.5 %).
    pub fn default_grid(self) -> Vec<f64> {
        match self {
            FaultFamily::Leak => vec![0.0, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2],
            FaultFamily::Efficiency => vec![1.0, 0.995, 0.99, 0.98, 0.97, 0.95, 0.9, 0.8, 0.7],
            FaultFamily::Friction => vec![0.0, 25.0, 50.0, 100.0, 150.0, 250.0, 400.0, 600.0, 1000.0],
            FaultFamily::CableSlip => vec![0.0, 0.02, 0.05, 0.1, 0.2, 0.4, 0.6, 1.0],
            FaultFamily::PressureBias => vec![0.0, 500.0, 1000.0, 2000.0, 5000.0, 10_000.0, 20_000.0, 60_000.0],
            FaultFamily::EncoderStuck | FaultFamily::EncoderDropout => vec![0.0, 1.0],
        }
    }

    /// The magnitude the ROC is drawn at: one near the tubes' edge, where a detector's choice of
    /// threshold matters.
    pub fn reference_magnitude(self) -> f64 {
        match self {
            FaultFamily::Leak => 0.05,
            FaultFamily::Efficiency => 0.95,
            FaultFamily::Friction => 250.0,
            FaultFamily::CableSlip => 0.2,
            FaultFamily::PressureBias => 5000.0,
            FaultFamily::EncoderStuck | FaultFamily::EncoderDropout => 1.0,
        }
    }

    /// The cause the bench should name for it.
    pub fn cause(self) -> Cause {
        match self {
            FaultFamily::Leak => Cause::Leak,
            FaultFamily::Efficiency => Cause::Efficiency,
            FaultFamily::Friction => Cause::Friction,
            FaultFamily::CableSlip => Cause::CableSlip,
            FaultFamily::PressureBias => Cause::PressureBias,
            FaultFamily::EncoderStuck | FaultFamily::EncoderDropout => Cause::EncoderFault,
        }
    }

    /// A sensor's fault (the launcher itself launches as it should).
    pub fn is_sensor(self) -> bool {
        matches!(
            self,
            FaultFamily::PressureBias | FaultFamily::EncoderStuck | FaultFamily::EncoderDropout
        )
    }

    /// The virtual launcher's fault of this magnitude in a firing on `timeline` (None for the
    /// null magnitude).
    pub fn fault(self, magnitude: f64, timeline: &Timeline) -> Option<Fault> {
        if self.size(magnitude) == 0.0 {
            return None;
        }
        let (armed, fire) = (timeline.armed_s(), timeline.fire_s());
        let (kind, start_s) = match self {
            FaultFamily::Leak => (FaultKind::Leak { rate_per_s: magnitude }, armed),
            FaultFamily::Efficiency => (FaultKind::Efficiency { factor: magnitude }, fire),
            FaultFamily::Friction => (FaultKind::Friction { extra_n: magnitude }, fire),
            FaultFamily::CableSlip => (FaultKind::CableSlip { rate_mps: magnitude }, fire),
            FaultFamily::PressureBias => (FaultKind::PressureBias { bias_pa: magnitude }, 0.0),
            FaultFamily::EncoderStuck => (FaultKind::EncoderStuck { upper: true }, fire + ENCODER_FAULT_DELAY_S),
            FaultFamily::EncoderDropout => (FaultKind::EncoderDropout { upper: true }, fire + ENCODER_FAULT_DELAY_S),
        };
        Some(Fault {
            kind,
            start_s,
            end_s: f64::INFINITY,
            firing: None,
        })
    }
}

/// One point of the run: a fault family at one magnitude (None: the nominal firings).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Point {
    pub family: Option<FaultFamily>,
    pub magnitude: f64,
    pub firings: u32,
}

/// What a power run fires.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PowerPlan {
    pub seed: u64,
    /// Nominal firings (no fault): the false flags.
    pub nominal_firings: u32,
    /// Firings at each magnitude of each fault.
    pub firings_per_point: u32,
    /// Each family swept, with its grid of magnitudes (null first).
    pub faults: Vec<(FaultFamily, Vec<f64>)>,
    pub variation: Variation,
    pub timeline: Timeline,
}

impl PowerPlan {
    /// Every point, the nominal one first.
    pub fn points(&self) -> Vec<Point> {
        let mut v = vec![Point {
            family: None,
            magnitude: 0.0,
            firings: self.nominal_firings,
        }];
        for (family, grid) in &self.faults {
            v.extend(grid.iter().map(|&magnitude| Point {
                family: Some(*family),
                magnitude,
                firings: self.firings_per_point,
            }));
        }
        v
    }

    /// Every firing of the run, in order: (point index, firing index in the run). The firing
    /// index seeds it.
    pub fn jobs(&self) -> Vec<(usize, u64)> {
        let mut jobs = Vec::new();
        let mut index = 0u64;
        for (p, point) in self.points().iter().enumerate() {
            for _ in 0..point.firings {
                jobs.push((p, index));
                index += 1;
            }
        }
        jobs
    }
}

/// Why a plan cannot be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PowerError {
    #[error(
        "unknown fault `{0}`: leak, efficiency, friction, cable-slip, pressure-bias, encoder-stuck, encoder-dropout"
    )]
    UnknownFault(String),
    #[error("{family}: magnitude {value} is not allowed ({why})")]
    BadMagnitude {
        family: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error("--magnitudes `{0}`: FAMILY=M1:M2:… (e.g. friction=0:50:100)")]
    BadGrid(String),
    #[error("{0} firings: at least 1")]
    NoFirings(u32),
}

/// The families named in `list` (comma-separated; "all" or empty: every one).
/// What judges a power run's firings, and the words for it: thresholds derived for
/// `false_alarm` when one is asked for, else the config's own `[detect]` (what its trials are
/// judged with), else derived for the default rate; without a noise model the tubes and the
/// pre-release checks alone (`detect` is then what the config had).
pub fn judged_by(
    noise: Option<&NoiseModel>,
    detect: Option<DetectorSettings>,
    false_alarm: Option<f64>,
) -> (Option<DetectorSettings>, String) {
    let Some(noise) = noise else {
        return (
            detect,
            "the hand-set tubes and the pre-release checks (the config has no [noise] model)".to_string(),
        );
    };
    match (false_alarm, detect) {
        (None, Some(d)) => (
            Some(d),
            format!(
                "the tubes and the detectors, the config's [detect] thresholds (derived for {} false flags per firing)",
                d.false_alarm_per_firing
            ),
        ),
        (p, _) => {
            let p = p.unwrap_or(DEFAULT_FALSE_ALARM_PER_FIRING);
            (
                Some(DetectorSettings::derive(noise, p)),
                format!("the tubes and the detectors, thresholds from the config's noise model for {p} false flags per firing"),
            )
        }
    }
}

pub fn parse_families(list: &str) -> Result<Vec<FaultFamily>, PowerError> {
    let list = list.trim();
    if list.is_empty() || list == "all" {
        return Ok(FaultFamily::ALL.to_vec());
    }
    list.split(',')
        .map(|s| FaultFamily::parse(s.trim()).ok_or_else(|| PowerError::UnknownFault(s.trim().into())))
        .collect()
}

/// A grid given on the command line, `FAMILY=M1:M2:…`, checked against what the fault allows;
/// sorted by size, the null magnitude put first if it was left out.
pub fn parse_grid(spec: &str) -> Result<(FaultFamily, Vec<f64>), PowerError> {
    let (name, values) = spec.split_once('=').ok_or_else(|| PowerError::BadGrid(spec.into()))?;
    let family = FaultFamily::parse(name.trim()).ok_or_else(|| PowerError::UnknownFault(name.trim().into()))?;
    let mut grid = Vec::new();
    for v in values.split(':') {
        let x: f64 = v.trim().parse().map_err(|_| PowerError::BadGrid(spec.into()))?;
        let bad = |why| PowerError::BadMagnitude {
            family: family.name(),
            value: x,
            why,
        };
        match family {
            _ if !x.is_finite() => return Err(bad("not a number")),
            FaultFamily::Efficiency if !(0.0..=1.0).contains(&x) => return Err(bad("a factor in [0, 1]")),
            FaultFamily::EncoderStuck | FaultFamily::EncoderDropout if x != 0.0 && x != 1.0 => {
                return Err(bad("0 or 1"))
            }
            FaultFamily::Efficiency | FaultFamily::PressureBias => {}
            _ if x < 0.0 => return Err(bad("≥ 0")),
            _ => {}
        }
        grid.push(x);
    }
    if !grid.iter().any(|&m| family.size(m) == 0.0) {
        grid.push(family.null());
    }
    grid.sort_by(|a, b| family.size(*a).total_cmp(&family.size(*b)));
    grid.dedup();
    Ok((family, grid))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The config's own [detect] judges unless a rate is asked for; without a noise model,
    /// the tubes judge whatever is asked.
    #[test]
    fn a_power_run_is_judged_by_the_configs_thresholds_unless_a_rate_is_asked_for() {
        use crate::bench::noise::{ChannelNoise, FigureNoise};
        let ch = ChannelNoise {
            bias: 0.0,
            sigma: 1.0,
            rho1: 0.5,
            n_eff: 20.0,
        };
        let fig = FigureNoise {
            bias: 0.0,
            sigma: 0.01,
            firings: 5,
        };
        let noise = NoiseModel {
            velocity: ch,
            acceleration: ch,
            pressure: ch,
            mechanical: ch,
            uav_accel: ch,
            launch_velocity: fig,
            peak_acceleration: fig,
            profile: None,
        };
        let configured = DetectorSettings::derive(&noise, 1e-4);
        let (d, said) = judged_by(Some(&noise), Some(configured), None);
        assert_eq!(d, Some(configured));
        assert!(
            said.contains("the config's [detect]") && said.contains("0.0001"),
            "{said}"
        );
        let (d, said) = judged_by(Some(&noise), Some(configured), Some(1e-2));
        assert_eq!(d, Some(DetectorSettings::derive(&noise, 1e-2)));
        assert!(said.contains("0.01 false flags"), "{said}");
        let (d, _) = judged_by(Some(&noise), None, None);
        assert_eq!(
            d,
            Some(DetectorSettings::derive(&noise, DEFAULT_FALSE_ALARM_PER_FIRING))
        );
        let (d, said) = judged_by(None, None, Some(1e-2));
        assert_eq!(d, None);
        assert!(said.contains("no [noise]"), "{said}");
    }

    #[test]
    fn families_and_grids_parse_and_refuse_nonsense() {
        assert_eq!(parse_families("").unwrap().len(), 7);
        assert_eq!(
            parse_families("leak, friction").unwrap(),
            vec![FaultFamily::Leak, FaultFamily::Friction]
        );
        assert!(parse_families("leak,nope").is_err());
        let (f, g) = parse_grid("efficiency=0.9:0.99").unwrap();
        assert_eq!((f, g), (FaultFamily::Efficiency, vec![1.0, 0.99, 0.9]));
        assert!(parse_grid("efficiency=1.5").is_err());
        assert!(parse_grid("friction=-3").is_err());
        assert!(parse_grid("friction").is_err());
        assert!(parse_grid("encoder-stuck=0.5").is_err());
    }

    #[test]
    fn the_null_magnitude_is_no_fault() {
        let t = Timeline::default();
        for f in FaultFamily::ALL {
            assert!(f.fault(f.null(), &t).is_none(), "{f:?}");
            assert!(f.default_grid()[0] == f.null());
            assert!(f.fault(f.reference_magnitude(), &t).is_some());
            assert!(f.default_grid().windows(2).all(|w| f.size(w[1]) > f.size(w[0])));
        }
    }

    #[test]
    fn jobs_number_every_firing_once() {
        let plan = PowerPlan {
            seed: 1,
            nominal_firings: 3,
            firings_per_point: 2,
            faults: vec![(FaultFamily::Leak, vec![0.0, 0.1])],
            variation: Variation::default(),
            timeline: Timeline::default(),
        };
        let jobs = plan.jobs();
        assert_eq!(jobs.len(), 7);
        assert_eq!(jobs[3], (1, 3));
        assert!(jobs.windows(2).all(|w| w[1].1 == w[0].1 + 1));
    }
}
