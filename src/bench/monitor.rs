//! Tolerance tubes, persistence and severities: residuals in, flags out.
//!
//! A residual `r = measured − reference` is inside its tube while `|r| ≤ abs + rel·|reference|`.
//! It becomes a **warn** flag once it has stayed outside for the persistence time, and an
//! **abort** flag once it has stayed outside `abort_factor` tubes for the persistence time.
//! Each quantity raises each severity at most once per trial; the flag keeps the first instant.

use crate::protocol::Verdict;

/// Which residual.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Measured upper-slider velocity vs the twin at the same position.
    Velocity,
    /// Measured upper-slider acceleration vs the twin at the same position.
    Acceleration,
    /// Measured cylinder pressure vs the twin at the same position (air side).
    Pressure,
    /// Measured velocity vs the pressure-fed twin (mechanical side).
    Mechanical,
    /// UAV accelerometer vs the estimated acceleration of the upper slider.
    UavAccel,
}

impl Quantity {
    pub const ALL: [Quantity; 5] = [
        Quantity::Velocity,
        Quantity::Acceleration,
        Quantity::Pressure,
        Quantity::Mechanical,
        Quantity::UavAccel,
    ];

    /// Bit in BENCH_STATUS.Flags.
    pub fn bit(self) -> u16 {
        match self {
            Quantity::Velocity => flag_bits::VELOCITY,
            Quantity::Acceleration => flag_bits::ACCELERATION,
            Quantity::Pressure => flag_bits::PRESSURE,
            Quantity::Mechanical => flag_bits::MECHANICAL,
            Quantity::UavAccel => flag_bits::UAV_ACCEL,
        }
    }

    /// Its name in records and status lines.
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Velocity => "velocity",
            Quantity::Acceleration => "acceleration",
            Quantity::Pressure => "pressure",
            Quantity::Mechanical => "mechanical",
            Quantity::UavAccel => "uav_accel",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Quantity::Velocity | Quantity::Mechanical => "m/s",
            Quantity::Acceleration | Quantity::UavAccel => "m/s²",
            Quantity::Pressure => "Pa",
        }
    }

    /// A value of this quantity (SI) as text for people, to a resolution its sensors can give:
    /// velocities to 1 mm/s, accelerations to 0.01 m/s², pressures in kPa to 10 Pa (a gauge of
    /// about 1 kPa noise; `377965.219 Pa` claimed a resolution nobody has). `signed` shows `+`.
    pub fn show(self, value: f64, signed: bool) -> String {
        let (v, decimals, unit) = match self {
            Quantity::Velocity | Quantity::Mechanical => (value, 3, "m/s"),
            Quantity::Acceleration | Quantity::UavAccel => (value, 2, "m/s²"),
            Quantity::Pressure => (value * 1e-3, 2, "kPa"),
        };
        if signed {
            format!("{v:+.decimals$} {unit}")
        } else {
            format!("{v:.decimals$} {unit}")
        }
    }
}

/// BENCH_STATUS.Flags bits.
pub mod flag_bits {
    pub const VELOCITY: u16 = 1 << 0;
    pub const ACCELERATION: u16 = 1 << 1;
    pub const PRESSURE: u16 = 1 << 2;
    pub const MECHANICAL: u16 = 1 << 3;
    pub const UAV_ACCEL: u16 = 1 << 4;
    pub const SENSOR_STALE: u16 = 1 << 5;
    pub const SENSOR_STUCK: u16 = 1 << 6;
    pub const COUNTER_GAP: u16 = 1 << 7;
    pub const BAD_FRAMES: u16 = 1 << 8;
    pub const BUS_ERROR: u16 = 1 << 9;
    pub const DROPPED: u16 = 1 << 10;
    /// A trial's measurement is invalid (not judged).
    pub const MEASUREMENT_INVALID: u16 = 1 << 11;
    /// The charged pressure decays while armed (the permit is withheld).
    pub const LEAK_ARMED: u16 = 1 << 12;
    /// The gauge pressure is not zero at rest.
    pub const PRESSURE_BIAS: u16 = 1 << 13;
    /// A CUSUM crossed its threshold (a small persistent deviation).
    pub const DRIFT: u16 = 1 << 14;
    /// A launch figure off the twin's beyond its scatter (end-of-firing test).
    pub const END_FIGURE: u16 = 1 << 15;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Severity {
    Warn,
    Abort,
}

impl Severity {
    /// The verdict a flag of this severity gives its trial and the bench.
    pub fn verdict(self) -> Verdict {
        match self {
            Severity::Warn => Verdict::Warn,
            Severity::Abort => Verdict::Abort,
        }
    }
}

/// One tube: `abs + rel·|reference|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tube {
    pub abs: f64,
    pub rel: f64,
}

impl Tube {
    pub fn width(&self, reference: f64) -> f64 {
        self.abs + self.rel * reference.abs()
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct MonitorSettings {
    pub velocity: Tube,
    pub acceleration: Tube,
    pub pressure: Tube,
    pub mechanical: Tube,
    pub uav_accel: Tube,
    pub persistence_s: f64,
    pub abort_factor: f64,
}

impl MonitorSettings {
    pub fn tube(&self, q: Quantity) -> Tube {
        match q {
            Quantity::Velocity => self.velocity,
            Quantity::Acceleration => self.acceleration,
            Quantity::Pressure => self.pressure,
            Quantity::Mechanical => self.mechanical,
            Quantity::UavAccel => self.uav_accel,
        }
    }
}

/// A residual that left its tube for long enough.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Deviation {
    pub quantity: Quantity,
    pub severity: Severity,
    /// When the residual left the tube (ns, frame time) and how long after release.
    pub t_ns: u64,
    pub since_release_s: f64,
    /// When the flag was raised (after the persistence time).
    pub raised_t_ns: u64,
    pub measured: f64,
    pub reference: f64,
    pub residual: f64,
    pub tube: f64,
    pub unit: &'static str,
    pub position_m: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Track {
    outside_since: Option<u64>,
    beyond_abort_since: Option<u64>,
    raised: [bool; 2],
    peak_abs: f64,
    /// Largest |residual| / tube width.
    peak_ratio: f64,
}

/// One measured value against its reference (the twin, the pressure-fed twin or the encoders), at
/// `t_ns` in a trial released at `release_ns`, the upper slider at `position_m` from its rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison {
    pub t_ns: u64,
    pub release_ns: u64,
    pub measured: f64,
    pub reference: f64,
    pub position_m: f64,
}

/// Per-trial monitor state.
#[derive(Debug, Clone)]
pub struct Monitor {
    settings: MonitorSettings,
    tracks: [Track; 5],
    persistence_ns: u64,
}

impl Monitor {
    pub fn new(settings: MonitorSettings) -> Self {
        let persistence_ns = (settings.persistence_s * 1e9) as u64;
        Monitor {
            settings,
            tracks: [Track::default(); 5],
            persistence_ns,
        }
    }

    pub fn reset(&mut self) {
        self.tracks = [Track::default(); 5];
    }

    /// Largest |residual| seen per quantity this trial.
    pub fn peak(&self, q: Quantity) -> f64 {
        self.tracks[q as usize].peak_abs
    }

    /// Largest |residual| over its warn tube's width per quantity this trial.
    pub fn peak_ratio(&self, q: Quantity) -> f64 {
        self.tracks[q as usize].peak_ratio
    }

    /// One residual sample of `q`; the deviations it raises go to `out`.
    pub fn check(&mut self, q: Quantity, c: Comparison, out: &mut Vec<Deviation>) {
        let Comparison {
            t_ns,
            release_ns,
            measured,
            reference,
            position_m,
        } = c;
        let tube = self.settings.tube(q).width(reference);
        let residual = measured - reference;
        let abort_factor = self.settings.abort_factor;
        let persistence = self.persistence_ns;
        let tr = &mut self.tracks[q as usize];
        tr.peak_abs = tr.peak_abs.max(residual.abs());
        if tube > 0.0 {
            tr.peak_ratio = tr.peak_ratio.max(residual.abs() / tube);
        }
        let outside = residual.abs() > tube;
        let beyond = residual.abs() > abort_factor * tube;
        tr.outside_since = if outside { tr.outside_since.or(Some(t_ns)) } else { None };
        tr.beyond_abort_since = if beyond {
            tr.beyond_abort_since.or(Some(t_ns))
        } else {
            None
        };
        for (sev, since) in [
            (Severity::Warn, tr.outside_since),
            (Severity::Abort, tr.beyond_abort_since),
        ] {
            let idx = sev as usize;
            if let Some(s) = since {
                if !tr.raised[idx] && t_ns - s >= persistence {
                    tr.raised[idx] = true;
                    out.push(Deviation {
                        quantity: q,
                        severity: sev,
                        t_ns: s,
                        since_release_s: s.saturating_sub(release_ns) as f64 * 1e-9,
                        raised_t_ns: t_ns,
                        measured,
                        reference,
                        residual,
                        tube: if sev == Severity::Abort {
                            abort_factor * tube
                        } else {
                            tube
                        },
                        unit: q.unit(),
                        position_m,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_shown_to_their_sensors_resolution() {
        assert_eq!(Quantity::Pressure.show(377_965.219, false), "377.97 kPa");
        assert_eq!(Quantity::Pressure.show(-1_234.5, true), "-1.23 kPa");
        assert_eq!(Quantity::Velocity.show(27.0731, false), "27.073 m/s");
        assert_eq!(Quantity::Mechanical.show(0.0004, true), "+0.000 m/s");
        assert_eq!(Quantity::UavAccel.show(178.612, true), "+178.61 m/s²");
    }

    fn settings() -> MonitorSettings {
        let t = Tube { abs: 1.0, rel: 0.1 };
        MonitorSettings {
            velocity: t,
            acceleration: t,
            pressure: t,
            mechanical: t,
            uav_accel: t,
            persistence_s: 0.01,
            abort_factor: 2.0,
        }
    }

    /// Velocity `measured` against 10 m/s at `t_ns`, released at 0, at 1 m.
    fn velocity(t_ns: u64, measured: f64) -> Comparison {
        Comparison {
            t_ns,
            release_ns: 0,
            measured,
            reference: 10.0,
            position_m: 1.0,
        }
    }

    #[test]
    fn flags_only_after_the_persistence_time_and_abort_beyond_factor() {
        let mut m = Monitor::new(settings());
        let mut out = Vec::new();
        // Reference 10: tube 2. Residual 3 (warn band) for 9 ms: nothing; at 10 ms: warn.
        for ms in 0..=9u64 {
            m.check(Quantity::Velocity, velocity(ms * 1_000_000, 13.0), &mut out);
        }
        assert!(out.is_empty());
        m.check(Quantity::Velocity, velocity(10_000_000, 13.0), &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].severity, out[0].t_ns, out[0].tube), (Severity::Warn, 0, 2.0));
        // Back inside resets the timer; beyond 2 tubes (residual 5) for 10 ms: abort.
        m.check(Quantity::Velocity, velocity(11_000_000, 10.0), &mut out);
        for ms in 12..=22u64 {
            m.check(Quantity::Velocity, velocity(ms * 1_000_000, 15.0), &mut out);
        }
        assert_eq!(out.len(), 2);
        assert_eq!((out[1].severity, out[1].t_ns), (Severity::Abort, 12_000_000));
        assert_eq!(m.peak(Quantity::Velocity), 5.0);
    }
}
