//! The bench: frames in, estimates, twin comparisons, flags, status/permit frames and records
//! out. One code path for live runs, replays and tests: everything is driven by the frames'
//! timestamps and by [`Bench::tick`] with the same clock.
//!
//! This module holds the bench's state and dispatches: a frame to the handler of each role its
//! message carries (`launcher_state`, `pressure`, `encoders`, `imu`, `ambient`; their streams
//! checked in `stream`), a tick to the stale-encoder check, the trial's timeout and the status
//! and permit (`status`). Trials are in `trial`, flags in `flags`, outages in `outage`.

pub mod clock;
pub mod detect;
pub mod estimator;
pub mod isolation;
pub mod monitor;
pub mod noise;
pub mod prerelease;
pub mod record;
pub mod settings;
pub mod stats;
pub mod twin;

mod ambient;
mod encoders;
mod flags;
mod imu;
mod launcher_state;
mod outage;
mod pressure;
mod status;
mod stream;
mod trial;
mod uncertainty;

use self::trial::Trial;

use self::clock::SampleClock;
use self::estimator::{SliderEstimator, DEFAULT_JERK_DENSITY};
use self::monitor::{flag_bits, Deviation, Monitor};
pub use self::record::{
    BenchCounts, EventKind, Flag, FlagKind, LiveStatus, Measured, Record, Residuals, Slider, TrialSummary,
};
use self::settings::BenchSettings;
use crate::can::{DecodeError, Frame, FrameKind, TimedFrame};
use crate::model::{Launcher, Solver};
use crate::protocol::map::{BusMap, Role};
use crate::protocol::{ids, LauncherState};

use self::outage::OutageInhibit;
pub use crate::protocol::Verdict;

/// The live bench core.
pub struct Bench {
    launcher: Launcher,
    solver: Solver,
    settings: BenchSettings,
    /// The bus: the DBC's codec and which signals carry what.
    bus: BusMap,
    values: Vec<f64>,
    upper: SliderEstimator,
    lower: SliderEstimator,
    /// Cylinder pressure samples (sample time, Pa), kept for the release dating.
    pressure: std::collections::VecDeque<(u64, f64)>,
    pressure_clock: SampleClock,
    /// The UAV's IMU and the AMBIENT frame, dated like the other periodic sensors.
    imu_clock: SampleClock,
    ambient_clock: SampleClock,
    /// A measurement found invalid outside a trial (arrival time, why): it invalidates a trial
    /// released soon after, whose rest position and inflation pressure came from that stretch.
    pending_invalid: Option<(u64, String, String)>,
    /// What ambiguous sample times cost before a release (bench/uncertainty.rs).
    pending_timing: self::uncertainty::TimingUncertainty,
    ambient_pa: f64,
    launcher_state: Option<LauncherState>,
    uav_mass_kg: f64,
    monitor: Monitor,
    deviations: Vec<Deviation>,
    trial: Option<Trial>,
    trials: Vec<TrialSummary>,
    next_trial: u32,
    counts: BenchCounts,
    session_bits: u16,
    verdict: Verdict,
    permit: bool,
    status_counter: u8,
    permit_counter: u8,
    next_status_ns: u64,
    rest_x_m: Option<f64>,
    /// Whether the UAV mass has been put on record (at the first input).
    mass_recorded: bool,
    /// When the upper slider left its rest position, and its acceleration then, while no trial
    /// had started yet.
    motion_since: Option<(u64, f64)>,
    /// The upper slider has been at rest since the last trial ended (a motion release needs it).
    rested_since_trial: bool,
    /// Since when the bus has been away (an outage under way), if it is.
    bus_down_since: Option<u64>,
    /// The permit stays withdrawn after an outage until the launcher is seen charging and
    /// arming again with the bus up: what it did meanwhile was not seen.
    outage_inhibit: OutageInhibit,
    /// The newest time of any input (ticks and frames), for an outage still on.
    newest_ns: u64,
    /// The latest encoder counter gaps (arrival time, frames lost), for a judge that excuses
    /// those inside the virtual launcher's own stalls; bounded.
    encoder_gaps: std::collections::VecDeque<(u64, u64)>,
    /// The leak check while armed and the bias check at rest (`prerelease`).
    prerelease: self::prerelease::PreRelease,
    /// The end-of-firing tests' bit, raised as the trial ends: BENCH_STATUS carries it until the
    /// next release (the trial's own bits end with it).
    end_bits: u16,
}

impl Bench {
    /// A bench for `launcher` (the twin's parameters; the UAV mass unless `uav_mass_kg` is
    /// given), integrated with `solver`, judged with `settings`, reading the bus through `bus`.
    pub fn new(
        launcher: &Launcher,
        solver: &Solver,
        settings: &BenchSettings,
        bus: BusMap,
        uav_mass_kg: Option<f64>,
    ) -> Self {
        let noise = settings.encoder_noise_m;
        // Each sensor on its own period (the map's, the DBC's, or learned) and counter.
        let clock = |role| {
            let b = bus.binding(role);
            SampleClock::with_counter(
                b.map_or(Some(1_000_000), |b| b.period_ns),
                b.and_then(|b| b.counter).map(|c| c.modulus),
            )
        };
        Bench {
            uav_mass_kg: uav_mass_kg.unwrap_or(launcher.uav_mass_kg),
            monitor: Monitor::new(settings.monitor.clone()),
            ambient_pa: launcher.cylinder.atmospheric_pressure_pa,
            launcher: launcher.clone(),
            solver: *solver,
            settings: settings.clone(),
            values: Vec::with_capacity(8),
            upper: SliderEstimator::with_clock(noise, DEFAULT_JERK_DENSITY, clock(Role::UpperPosition)),
            lower: SliderEstimator::with_clock(noise, DEFAULT_JERK_DENSITY, clock(Role::LowerPosition)),
            pressure: std::collections::VecDeque::with_capacity(512),
            pressure_clock: clock(Role::Pressure),
            imu_clock: clock(Role::UavAcceleration),
            ambient_clock: clock(Role::AmbientPressure),
            bus,
            pending_invalid: None,
            pending_timing: Default::default(),
            launcher_state: None,
            deviations: Vec::with_capacity(4),
            trial: None,
            trials: Vec::new(),
            next_trial: 1,
            counts: BenchCounts::default(),
            session_bits: 0,
            verdict: Verdict::Idle,
            permit: true,
            status_counter: 0,
            permit_counter: 0,
            next_status_ns: 0,
            rest_x_m: None,
            mass_recorded: false,
            motion_since: None,
            rested_since_trial: true,
            bus_down_since: None,
            outage_inhibit: OutageInhibit::None,
            newest_ns: 0,
            encoder_gaps: std::collections::VecDeque::new(),
            prerelease: self::prerelease::PreRelease::new(),
            end_bits: 0,
        }
    }

    /// The latest encoder counter gaps: (arrival time, frames lost), oldest first.
    pub fn encoder_gaps(&self) -> impl Iterator<Item = (u64, u64)> + '_ {
        self.encoder_gaps.iter().copied()
    }

    pub fn trials(&self) -> &[TrialSummary] {
        &self.trials
    }

    pub fn counts(&self) -> BenchCounts {
        let mut c = self.counts;
        c.lost_frames = self.upper.clock.lost_frames + self.lower.clock.lost_frames;
        let clocks = [
            &self.upper.clock,
            &self.lower.clock,
            &self.pressure_clock,
            &self.imu_clock,
            &self.ambient_clock,
        ];
        c.duplicates = clocks.iter().map(|k| k.duplicates).sum();
        c.out_of_order = clocks.iter().map(|k| k.out_of_order).sum();
        c.unresolved = clocks.iter().map(|k| k.unresolved).sum();
        c.pressure_frames_lost = self.pressure_clock.lost_frames;
        if let Some(since) = self.bus_down_since {
            c.bus_down_ns += self.newest_ns.saturating_sub(since);
        }
        c
    }

    pub fn verdict(&self) -> Verdict {
        self.verdict
    }

    pub fn permit(&self) -> bool {
        self.permit
    }

    pub fn in_trial(&self) -> bool {
        self.trial.is_some()
    }

    /// Live view: state, pressure, upper slider estimate, last residuals.
    pub fn live(&self) -> LiveStatus {
        LiveStatus {
            launcher_state: self.launcher_state,
            pressure_pa: self.pressure.back().map_or(f64::NAN, |x| x.1),
            upper: self.upper.estimate(),
            residuals: self.trial.as_ref().map_or(Residuals::default(), |t| t.last),
            detector: self
                .detector_readings()
                .into_iter()
                .max_by(|a, b| (a.statistic / a.threshold).total_cmp(&(b.statistic / b.threshold))),
        }
    }

    /// The trial under way's detectors so far (the tubes as |r|/width against 1, the CUSUMs),
    /// with a noise model; empty otherwise.
    pub fn detector_readings(&self) -> Vec<self::detect::DetectorReading> {
        let Some(det) = self.trial.as_ref().and_then(|t| t.det.as_ref()) else {
            return Vec::new();
        };
        self::monitor::Quantity::ALL
            .iter()
            .map(|&q| self::detect::DetectorReading {
                detector: self::detect::Detector::Tube,
                channel: Some(q),
                cause: None,
                phase: self::detect::Phase::Launch,
                statistic: self.monitor.peak_ratio(q),
                threshold: 1.0,
            })
            .chain(det.cusum_readings())
            .collect()
    }

    /// One received frame. `records` and `send` are appended to (the caller drains them).
    pub fn on_frame(&mut self, tf: &TimedFrame, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        self.record_mass_once(tf.t_ns, records);
        self.newest_ns = self.newest_ns.max(tf.t_ns);
        self.counts.frames += 1;
        records.push(Record::Raw(*tf));
        let t = tf.t_ns;
        match tf.frame.kind {
            FrameKind::Error => return self.on_error_frame(tf, records),
            FrameKind::Remote => return,
            FrameKind::Data => {}
        }
        let index = match self.bus.codec().decode_indexed(&tf.frame, &mut self.values) {
            Ok(i) => i,
            // The bench's own messages (and an operator's FIRE_COMMAND) on a bus whose DBC does
            // not have them are not the launcher's unknown frames.
            Err(DecodeError::UnknownId(id))
                if !tf.frame.extended && [ids::FIRE_COMMAND, ids::BENCH_STATUS, ids::BENCH_PERMIT].contains(&id) =>
            {
                return
            }
            Err(DecodeError::UnknownId(_)) => {
                self.counts.unknown_id += 1;
                self.session_bits |= flag_bits::BAD_FRAMES;
                return;
            }
            Err(DecodeError::WrongLength { .. }) => {
                self.counts.wrong_length += 1;
                self.session_bits |= flag_bits::BAD_FRAMES;
                return;
            }
        };
        // Signal values are in the DBC's order (`self.values`); the map says which carry what.
        // The ambient pressure first: an absolute cylinder pressure in the same frame uses it.
        for role in self.bus.roles_in(index) {
            match role {
                Role::LauncherState => self.on_state(t, records),
                Role::AmbientPressure => self.on_ambient(t, records),
                Role::Pressure => self.on_pressure(t, records),
                Role::UpperPosition => self.on_encoder(t, true, records),
                Role::LowerPosition => self.on_encoder(t, false, records),
                Role::UavAcceleration => self.on_uav_accel(t, records),
            }
        }
        // Only the handlers above raise deviations, and this drains them: a frame that
        // returned early has raised none.
        self.raise_deviations(t, records, send);
        self.prerelease_withhold(t, records, send);
    }

    /// Periodic work at `now_ns` (same clock as the frames): status and permit at 100 Hz,
    /// stale sensors.
    pub fn tick(&mut self, now_ns: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        self.record_mass_once(now_ns, records);
        self.newest_ns = self.newest_ns.max(now_ns);
        records.push(Record::Tick(now_ns));
        self.check_stale_encoders(now_ns, records);
        self.end_overdue_trial(now_ns, records);
        self.send_status(now_ns, records, send);
        if !self.in_trial() && !self.permit && !self.trials.is_empty() {
            // The aborted trial is over: the next firing may be permitted again.
            self.rearm();
        }
    }

    /// Sets the UAV mass the next trials are compared for (a campaign changes it between
    /// firings); recorded, so a replay sees it at the same point.
    pub fn set_uav_mass(&mut self, t_ns: u64, kg: f64, records: &mut Vec<Record>) {
        self.uav_mass_kg = kg;
        records.push(Record::UavMass { t_ns, kg });
    }

    fn record_mass_once(&mut self, t_ns: u64, records: &mut Vec<Record>) {
        if !self.mass_recorded {
            self.mass_recorded = true;
            records.push(Record::UavMass {
                t_ns,
                kg: self.uav_mass_kg,
            });
        }
    }

    pub fn uav_mass_kg(&self) -> f64 {
        self.uav_mass_kg
    }
}
