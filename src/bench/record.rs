//! What the bench reports: flags, trial summaries, residuals, counters, and the records it hands
//! to the recorder and the live view. Kinds are enums, serialised as the strings the recordings
//! and reports have always carried.

use super::estimator::Estimate;
use super::monitor::{flag_bits, Deviation, Quantity, Severity};
use crate::can::TimedFrame;
use crate::protocol::{LauncherState, Verdict};

/// What a flag is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FlagKind {
    /// A deviation of a [`Quantity`] from the twin.
    Velocity,
    Acceleration,
    Pressure,
    Mechanical,
    UavAccel,
    /// An encoder went silent during a trial.
    SensorStale,
    /// The upper encoder kept its value while the twin moved.
    SensorStuck,
    /// The sensors cannot support the trial's figures: a gap the rolling counter cannot resolve,
    /// an estimate beyond what the launcher's physics allows, or one that jumps. The trial is
    /// not judged ([`TrialSummary::invalid`]).
    MeasurementInvalid,
    /// The bus went away during the trial (interface down or gone, bus-off): the sensors were
    /// not heard, so the trial is not judgeable.
    BusDown,
    /// The charged cylinder's pressure decays while armed (a leak): the permit is withheld.
    LeakArmed,
    /// The gauge pressure is not zero at rest, the cylinder vented (a sensor bias).
    PressureBiasAtRest,
    /// A small persistent deviation of a channel's normalised residual during the launch (the
    /// CUSUM crossed its threshold; bench/detect.rs).
    Drift,
    /// The launch velocity off the twin's prediction beyond its scatter (end of firing).
    EndLaunchVelocity,
    /// The peak acceleration off the twin's prediction beyond its scatter (end of firing).
    EndPeakAcceleration,
    /// A fault's signature found in the whole launch's residuals (end of firing; the detail
    /// names the fault).
    Signature,
}

impl FlagKind {
    /// The name recordings and reports use.
    pub fn as_str(self) -> &'static str {
        match self {
            FlagKind::Velocity => "velocity",
            FlagKind::Acceleration => "acceleration",
            FlagKind::Pressure => "pressure",
            FlagKind::Mechanical => "mechanical",
            FlagKind::UavAccel => "uav_accel",
            FlagKind::SensorStale => "sensor_stale",
            FlagKind::SensorStuck => "sensor_stuck",
            FlagKind::MeasurementInvalid => "measurement_invalid",
            FlagKind::BusDown => "bus_down",
            FlagKind::LeakArmed => "leak_armed",
            FlagKind::PressureBiasAtRest => "pressure_bias_at_rest",
            FlagKind::Drift => "drift",
            FlagKind::EndLaunchVelocity => "end_launch_velocity",
            FlagKind::EndPeakAcceleration => "end_peak_acceleration",
            FlagKind::Signature => "signature",
        }
    }

    /// Its bit in BENCH_STATUS.Flags (a bus outage is a bus error there).
    pub(super) fn bit(self) -> u16 {
        match self {
            FlagKind::Velocity => Quantity::Velocity.bit(),
            FlagKind::Acceleration => Quantity::Acceleration.bit(),
            FlagKind::Pressure => Quantity::Pressure.bit(),
            FlagKind::Mechanical => Quantity::Mechanical.bit(),
            FlagKind::UavAccel => Quantity::UavAccel.bit(),
            FlagKind::SensorStale => flag_bits::SENSOR_STALE,
            FlagKind::SensorStuck => flag_bits::SENSOR_STUCK,
            FlagKind::MeasurementInvalid => flag_bits::MEASUREMENT_INVALID,
            FlagKind::BusDown => flag_bits::BUS_ERROR,
            FlagKind::LeakArmed => flag_bits::LEAK_ARMED,
            FlagKind::PressureBiasAtRest => flag_bits::PRESSURE_BIAS,
            FlagKind::Drift => flag_bits::DRIFT,
            FlagKind::EndLaunchVelocity | FlagKind::EndPeakAcceleration | FlagKind::Signature => flag_bits::END_FIGURE,
        }
    }

    /// The trial it is raised on is not judged: the sensors could not support its figures.
    pub(super) fn invalidates(self) -> bool {
        matches!(self, FlagKind::MeasurementInvalid | FlagKind::BusDown)
    }

    /// A deviation of the launcher from its twin (a tube, a drift, an end-of-firing figure, a
    /// pre-release check): what the causes are ranked for.
    pub fn is_deviation(self) -> bool {
        matches!(
            self,
            FlagKind::Velocity
                | FlagKind::Acceleration
                | FlagKind::Pressure
                | FlagKind::Mechanical
                | FlagKind::UavAccel
                | FlagKind::Drift
                | FlagKind::EndLaunchVelocity
                | FlagKind::EndPeakAcceleration
                | FlagKind::Signature
                | FlagKind::LeakArmed
                | FlagKind::PressureBiasAtRest
                | FlagKind::SensorStuck
        )
    }

    /// A sensor fault rather than a deviation of the launcher.
    pub fn is_sensor_fault(self) -> bool {
        matches!(
            self,
            FlagKind::SensorStale
                | FlagKind::SensorStuck
                | FlagKind::MeasurementInvalid
                | FlagKind::BusDown
                | FlagKind::PressureBiasAtRest
        )
    }
}

impl From<Quantity> for FlagKind {
    fn from(q: Quantity) -> Self {
        match q {
            Quantity::Velocity => FlagKind::Velocity,
            Quantity::Acceleration => FlagKind::Acceleration,
            Quantity::Pressure => FlagKind::Pressure,
            Quantity::Mechanical => FlagKind::Mechanical,
            Quantity::UavAccel => FlagKind::UavAccel,
        }
    }
}

impl std::fmt::Display for FlagKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Which slider an estimate is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Slider {
    /// The UAV carriage along the rail.
    Upper,
    /// The lower slider on the wedge.
    Lower,
}

/// What an event records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    BusOff,
    ErrorPassive,
    /// LAUNCHER_STATE changed.
    State,
    /// A trial started.
    Release,
    /// A release seen late was dated back to the start of motion.
    ReleaseDated,
    TrialEnd,
    /// The twin could not be run for a trial.
    TwinFailed,
    PermitWithdrawn,
    /// A sensor's rolling counter skipped: frames lost.
    CounterGap,
    Duplicate,
    OutOfOrder,
    /// A sensor's sample time could not be resolved by its counter (bench/clock.rs).
    SampleTimeUnresolved,
    /// The bus went away (the shell's word: ENETDOWN, ENODEV, ENXIO, bus-off).
    BusDown,
    /// The bus is back (the socket reopened, or frames again after bus-off).
    BusUp,
    /// At a release: what the pre-release checks concluded (bench/prerelease.rs).
    PreReleaseChecks,
}

/// The bench at this instant, for a status line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveStatus {
    pub launcher_state: Option<LauncherState>,
    /// The last cylinder pressure (Pa gauge; NaN before the first).
    pub pressure_pa: f64,
    pub upper: Estimate,
    pub residuals: Residuals,
    /// The detector nearest its threshold in the trial under way (largest statistic over
    /// threshold), with a noise model; None otherwise.
    pub detector: Option<super::detect::DetectorReading>,
}

/// A flag as reported: what deviated, by how much, when, and the likely cause.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Flag {
    pub trial: u32,
    pub kind: FlagKind,
    pub severity: Severity,
    pub t_ns: u64,
    pub since_release_s: f64,
    pub detail: String,
    pub cause: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deviation: Option<Deviation>,
    /// The test statistic that raised it and the threshold it crossed, in the detector's units
    /// (a tube: |residual| and the tube's width). Set by the detectors, and on the tubes' and
    /// pre-release checks' flags where a noise model is configured (without one, flags stay as
    /// they were recorded before).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub statistic: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threshold: Option<f64>,
}

/// One trial's summary.
///
/// When the sensors could not support the measurement (`invalid`: why), the measured figures
/// (launch velocity, overload, launch time, fluctuation, largest residuals) are NaN, which every
/// JSON output leaves out or writes as null, and every table prints as `not judged: <why>`
/// ([`TrialSummary::not_judged`]); the twin's figures and the inflation pressure stay.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrialSummary {
    pub trial: u32,
    pub release_t_ns: u64,
    pub verdict: Verdict,
    pub flags: Vec<Flag>,
    /// Why the measured figures are absent (None: they are valid).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub invalid: Option<String>,
    pub inflation_pressure_pa: f64,
    /// Standard uncertainties (`…_u_…`, same units) of the measured figures: the sensor's
    /// noise and the sample times' ambiguity (bench/uncertainty.rs). NaN where not judged.
    pub inflation_pressure_u_pa: f64,
    pub ambient_pressure_pa: f64,
    pub uav_mass_kg: f64,
    pub launch_velocity_mps: f64,
    pub launch_velocity_u_mps: f64,
    pub twin_launch_velocity_mps: f64,
    pub max_overload_g: f64,
    pub max_overload_u_g: f64,
    pub twin_max_overload_g: f64,
    pub launch_time_s: f64,
    pub launch_time_u_s: f64,
    pub twin_launch_time_s: f64,
    /// Measured peak acceleration minus the lowest before it (after the settle time).
    pub acceleration_fluctuation_mps2: f64,
    pub largest_residuals: Residuals,
    /// The largest residuals' standard uncertainties.
    pub largest_residuals_u: Residuals,
    /// Each detector's largest statistic in the trial against its threshold.
    pub detectors: Vec<super::detect::DetectorReading>,
    /// The likely causes of what was flagged, best first (empty when nothing was).
    pub causes: Vec<super::detect::RankedCause>,
}

impl TrialSummary {
    /// Why the trial is not judged, if it is not (its measured figures are then NaN).
    pub fn not_judged(&self) -> Option<&str> {
        self.invalid.as_deref()
    }

    /// A measured figure with its standard uncertainty as text, to its resolution
    /// ([`Measured`]: `27.08 ± 0.02 m/s`), or `not judged: <why>`.
    pub fn show(&self, value: f64, u: f64, unit: &str) -> String {
        match self.not_judged() {
            Some(why) => format!("not judged: {why}"),
            None => Measured::new(value, u, unit).to_string(),
        }
    }

    /// The launch velocity as text ([`TrialSummary::show`]).
    pub fn show_launch_velocity(&self) -> String {
        self.show(self.launch_velocity_mps, self.launch_velocity_u_mps, "m/s")
    }

    /// The peak overload as text ([`TrialSummary::show`]).
    pub fn show_max_overload(&self) -> String {
        self.show(self.max_overload_g, self.max_overload_u_g, "g")
    }

    /// The launch time as text ([`TrialSummary::show`]).
    pub fn show_launch_time(&self) -> String {
        self.show(self.launch_time_s, self.launch_time_u_s, "s")
    }

    /// The inflation pressure as text (kPa; it is measured even where the motion is not judged).
    pub fn show_inflation_pressure(&self) -> String {
        Measured::new(self.inflation_pressure_pa, self.inflation_pressure_u_pa, "Pa").to_string()
    }
}

/// A measured value and its standard uncertainty, printed to its resolution: the uncertainty
/// rounded to two significant digits when they start with 1 or 2 (`0.012`, `0.25`), else to
/// one (`0.5`, `3`), and the value to the same decimal: `27.08 ± 0.02 m/s`. Pressures are
/// printed in kPa. Without an uncertainty (NaN: not known) the value is printed with three
/// decimals and no `±`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured<'a> {
    pub value: f64,
    pub u: f64,
    pub unit: &'a str,
}

impl<'a> Measured<'a> {
    pub fn new(value: f64, u: f64, unit: &'a str) -> Self {
        Measured { value, u, unit }
    }

    /// The value and uncertainty as printed, in the printed unit: (value, uncertainty,
    /// decimals, unit). The uncertainty is None when it is not known (NaN or not positive).
    pub fn rounded(&self) -> (f64, Option<f64>, usize, &'a str) {
        let (scale, unit) = match self.unit {
            "Pa" => (1e-3, "kPa"),
            u => (1.0, u),
        };
        let (v, u) = (self.value * scale, self.u * scale);
        if !(u.is_finite() && u > 0.0 && v.is_finite()) {
            return (v, None, 3, unit);
        }
        let exp = u.log10().floor() as i32;
        let lead = u / 10f64.powi(exp);
        // Two significant digits for a leading 1 or 2 (where one would round by up to 25 %),
        // one otherwise.
        let digits = if lead < 2.95 { 2 } else { 1 };
        let place = exp - (digits - 1);
        let step = 10f64.powi(place);
        let decimals = (-place).max(0) as usize;
        (
            (v / step).round() * step,
            Some((u / step).round() * step),
            decimals,
            unit,
        )
    }
}

impl std::fmt::Display for Measured<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (v, u, d, unit) = self.rounded();
        let sep = if unit.is_empty() { "" } else { " " };
        match u {
            Some(u) => write!(f, "{v:.d$} ± {u:.d$}{sep}{unit}"),
            None => write!(f, "{v:.d$}{sep}{unit}"),
        }
    }
}

/// Residuals at one instant (NaN when not compared).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Residuals {
    pub velocity_mps: f64,
    pub acceleration_mps2: f64,
    pub pressure_pa: f64,
    pub mechanical_mps: f64,
    pub uav_accel_mps2: f64,
}

/// Everything the bench hands to the recorder (and the live view).
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// Every frame, as received (error frames and bad frames included).
    Raw(TimedFrame),
    Estimate {
        t_ns: u64,
        slider: Slider,
        estimate: Estimate,
    },
    Twin {
        t_ns: u64,
        x_m: f64,
        v_mps: f64,
        a_mps2: f64,
        pressure_pa: f64,
        pressure_fed_v_mps: f64,
    },
    /// The warn tube around the twin at the same instant: [low, high] edges, for plots.
    Tube {
        t_ns: u64,
        v_mps: [f64; 2],
        a_mps2: [f64; 2],
        pressure_pa: [f64; 2],
    },
    Residuals {
        t_ns: u64,
        residuals: Residuals,
    },
    Flag(Box<Flag>),
    Event {
        t_ns: u64,
        kind: EventKind,
        detail: String,
    },
    Status {
        t_ns: u64,
        verdict: Verdict,
        flags: u16,
        permit: bool,
    },
    Trial(Box<TrialSummary>),
    /// A frame the bench sent.
    Sent(TimedFrame),
    /// Each detector's statistic so far against its threshold, every status period during a
    /// trial (with a noise model only): `/bench/detectors`.
    Detectors {
        t_ns: u64,
        trial: u32,
        readings: Vec<super::detect::DetectorReading>,
    },
    /// The core's clock: every [`Bench::tick`](super::Bench::tick). With the raw frames, these are all of the core's
    /// inputs, in the order it saw them, so a replay reproduces the session exactly.
    Tick(u64),
    /// The UAV mass the trials are compared for from now on (an input, like the ticks).
    UavMass {
        t_ns: u64,
        kg: f64,
    },
    /// The bus went away (`up: false`) or came back (an input from the shell, like the ticks:
    /// replay calls [`Bench::bus_down`] / [`Bench::bus_up`] at the same point).
    ///
    /// [`Bench::bus_down`]: super::Bench::bus_down
    /// [`Bench::bus_up`]: super::Bench::bus_up
    Bus {
        t_ns: u64,
        up: bool,
        detail: String,
    },
    /// The virtual launcher reported that its own 1 ms loop did not run (this machine's
    /// scheduling): its sensors were silent then. Pushed by the shell that runs it, never by
    /// the core, and never for real hardware (`/launcher/stall`).
    LauncherStall(LauncherStall),
    /// The bench's own latencies, measured by the live shell (`/bench/latency`). Not a core
    /// output: replay does not compare it.
    Latency(Box<LatencyReport>),
}

/// A stretch in which the virtual launcher's loop did not run (on the bench's clock, ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct LauncherStall {
    pub from_ns: u64,
    pub to_ns: u64,
}

impl LauncherStall {
    pub fn duration_ns(&self) -> u64 {
        self.to_ns.saturating_sub(self.from_ns)
    }
}

/// Percentiles of one latency (µs; absent — NaN — without values).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// The bench's latencies over a window (`whole_session`: the session so far).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LatencyReport {
    pub t_ns: u64,
    pub whole_session: bool,
    pub window_ns: u64,
    /// A frame's kernel timestamp → the core has taken it.
    pub frame_to_processed: Percentiles,
    /// A 1 ms tick's due time → it ran.
    pub tick_lateness: Percentiles,
    /// The freshest frame the core had (kernel timestamp) → a BENCH_STATUS or BENCH_PERMIT sent,
    /// over those sent with a frame new since the one before (while frames arrive).
    pub frame_to_sent: Percentiles,
    /// BENCH_STATUS/BENCH_PERMIT frames sent with no frame new since the one before: the bus
    /// was silent, which is not latency.
    pub sent_while_silent: u64,
    /// The longest silence those saw: from the newest frame to such a send, in µs (0: none).
    pub longest_silence_us: f64,
}

/// Counters over the whole session.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct BenchCounts {
    pub frames: u64,
    pub unknown_id: u64,
    pub wrong_length: u64,
    pub error_frames: u64,
    pub bus_off: u64,
    pub error_passive: u64,
    /// Encoder frames missing by their counters (both sliders).
    pub lost_frames: u64,
    /// Cylinder pressure frames missing by their counters.
    pub pressure_frames_lost: u64,
    /// Duplicated and out-of-order sensor frames (dropped).
    pub duplicates: u64,
    pub out_of_order: u64,
    /// Sensor frames whose sample time the rolling counter could not resolve.
    pub unresolved: u64,
    /// Times the bus went away, and for how long in all (ns; an outage still on at the end
    /// counts up to the last input).
    pub bus_outages: u64,
    pub bus_down_ns: u64,
}

#[cfg(test)]
mod measured_tests {
    use super::Measured;

    #[test]
    fn a_figure_is_printed_to_its_uncertainty() {
        let show = |v, u, unit| Measured::new(v, u, unit).to_string();
        assert_eq!(show(27.0812, 0.0173, "m/s"), "27.081 ± 0.017 m/s");
        assert_eq!(show(27.0812, 0.04, "m/s"), "27.08 ± 0.04 m/s");
        assert_eq!(show(377_965.219, 480.0, "Pa"), "378.0 ± 0.5 kPa");
        assert_eq!(show(377_965.219, 1_500.0, "Pa"), "378.0 ± 1.5 kPa");
        assert_eq!(show(16.237, 0.31, "g"), "16.2 ± 0.3 g");
        assert_eq!(show(1234.0, 37.0, "m/s²"), "1230 ± 40 m/s²");
        assert_eq!(show(-0.0123, 0.0021, "m/s"), "-0.0123 ± 0.0021 m/s");
        assert_eq!(show(0.2153, f64::NAN, "s"), "0.215 s", "no uncertainty: no ±");
    }
}
