//! The bench: frames in, estimates, twin comparisons, flags, status/permit frames and records
//! out. One code path for live runs, replays and tests: everything is driven by the frames'
//! timestamps and by [`Bench::tick`] with the same clock.

pub mod clock;
pub mod estimator;
pub mod monitor;
pub mod record;
pub mod settings;
pub mod twin;

use self::clock::{FrameCheck, SampleClock};
use self::estimator::{Estimate, SliderEstimator, DEFAULT_JERK_DENSITY};
use self::monitor::{flag_bits, Deviation, Monitor, Quantity, Severity};
pub use self::record::{BenchCounts, EventKind, Flag, FlagKind, LiveStatus, Record, Residuals, Slider, TrialSummary};
use self::settings::{BenchSettings, ReleaseDetection};
use self::twin::{launcher_at_release, Prediction, PressureFedTwin};
use crate::can::codec::Codec;
use crate::can::error::classify;
use crate::can::{DecodeError, Frame, FrameKind, TimedFrame};
use crate::model::STANDARD_GRAVITY_MPS2;
use crate::model::{Launcher, Solver};
use crate::protocol::permit::permit_frame;
use crate::protocol::{ids, BenchStatus, LauncherState};

use crate::protocol::status::STATUS_PERIOD_NS;
pub use crate::protocol::Verdict;

struct Trial {
    id: u32,
    release_ns: u64,
    x0_m: f64,
    prediction: Option<Prediction>,
    fed: PressureFedTwin,
    inflation_pa: f64,
    ambient_pa: f64,
    mass_kg: f64,
    peak_v: f64,
    peak_v_t_ns: u64,
    peak_a: f64,
    min_a_before_peak: f64,
    min_a: f64,
    flags: Vec<Flag>,
    verdict: Verdict,
    flag_bits: u16,
    stale_reported: [bool; 2],
    stuck_reported: bool,
    last: Residuals,
    powered: bool,
    /// Whether the release time has been checked against the first motion.
    release_dated: bool,
    inflation_launcher: crate::model::Launcher,
}

/// The live bench core.
pub struct Bench {
    launcher: Launcher,
    solver: Solver,
    settings: BenchSettings,
    codec: Codec,
    values: Vec<f64>,
    upper: SliderEstimator,
    lower: SliderEstimator,
    /// Cylinder pressure samples (sample time, Pa), kept for the release dating.
    pressure: std::collections::VecDeque<(u64, f64)>,
    pressure_clock: SampleClock,
    ambient_pa: f64,
    air_temp_c: f64,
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
}

impl Bench {
    /// A bench for `launcher` (the twin's parameters; the UAV mass unless `uav_mass_kg` is
    /// given), integrated with `solver`, judged with `settings`, decoding with `codec`.
    pub fn new(
        launcher: &Launcher,
        solver: &Solver,
        settings: &BenchSettings,
        codec: Codec,
        uav_mass_kg: Option<f64>,
    ) -> Self {
        let noise = settings.encoder_noise_m;
        // Sample periods from the DBC's cycle times (1 ms where it names none).
        let period_ns = |id| {
            codec
                .message(id)
                .and_then(|m| m.cycle_time_ms)
                .filter(|&ms| ms > 0)
                .map_or(1_000_000, |ms| ms as u64 * 1_000_000)
        };
        let (upper_ns, lower_ns, pressure_ns) = (
            period_ns(ids::UPPER_ENCODER),
            period_ns(ids::LOWER_ENCODER),
            period_ns(ids::CYL_PRESSURE),
        );
        Bench {
            uav_mass_kg: uav_mass_kg.unwrap_or(launcher.uav_mass_kg),
            monitor: Monitor::new(settings.monitor.clone()),
            ambient_pa: launcher.cylinder.atmospheric_pressure_pa,
            launcher: launcher.clone(),
            solver: *solver,
            settings: settings.clone(),
            codec,
            values: Vec::with_capacity(8),
            upper: SliderEstimator::new(noise, DEFAULT_JERK_DENSITY, upper_ns),
            lower: SliderEstimator::new(noise, DEFAULT_JERK_DENSITY, lower_ns),
            pressure: std::collections::VecDeque::with_capacity(512),
            pressure_clock: SampleClock::new(pressure_ns),
            air_temp_c: f64::NAN,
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
        }
    }

    /// Puts a stream problem of a sensor's frame on record; false when the frame is dropped.
    fn stream_event(&mut self, t: u64, sensor: &str, id: u32, check: FrameCheck, records: &mut Vec<Record>) -> bool {
        let (kind, detail) = match check {
            FrameCheck::Ok => return true,
            FrameCheck::Gap { lost } => {
                self.session_bits |= flag_bits::COUNTER_GAP;
                (EventKind::CounterGap, format!("{sensor}: {lost} frames lost"))
            }
            FrameCheck::Duplicate => (EventKind::Duplicate, format!("0x{id:X}")),
            FrameCheck::OutOfOrder => (EventKind::OutOfOrder, format!("0x{id:X}")),
        };
        records.push(Record::Event { t_ns: t, kind, detail });
        check.taken()
    }

    pub fn trials(&self) -> &[TrialSummary] {
        &self.trials
    }

    pub fn counts(&self) -> BenchCounts {
        let mut c = self.counts;
        c.lost_frames = self.upper.clock.lost_frames + self.lower.clock.lost_frames;
        c.duplicates = self.upper.clock.duplicates + self.lower.clock.duplicates + self.pressure_clock.duplicates;
        c.out_of_order =
            self.upper.clock.out_of_order + self.lower.clock.out_of_order + self.pressure_clock.out_of_order;
        c.pressure_frames_lost = self.pressure_clock.lost_frames;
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
        }
    }

    /// One received frame. `records` and `send` are appended to (the caller drains them).
    pub fn on_frame(&mut self, tf: &TimedFrame, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        self.record_mass_once(tf.t_ns, records);
        self.counts.frames += 1;
        records.push(Record::Raw(*tf));
        let t = tf.t_ns;
        match tf.frame.kind {
            FrameKind::Error => {
                self.counts.error_frames += 1;
                let e = classify(&tf.frame);
                self.counts.bus_off += e.bus_off as u64;
                self.counts.error_passive += e.error_passive as u64;
                self.session_bits |= flag_bits::BUS_ERROR;
                if e.bus_off || e.error_passive {
                    records.push(Record::Event {
                        t_ns: t,
                        kind: if e.bus_off {
                            EventKind::BusOff
                        } else {
                            EventKind::ErrorPassive
                        },
                        detail: format!("{:?}", e.classes),
                    });
                }
                return;
            }
            FrameKind::Remote => return,
            FrameKind::Data => {}
        }
        let id = tf.frame.id;
        let layout = match self.codec.decode_into(id, tf.frame.payload(), &mut self.values) {
            Ok(m) => m.id,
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
        let v = &self.values;
        match layout {
            ids::LAUNCHER_STATE => {
                let state = LauncherState::from_raw(v[0] as i64);
                let previous = self.launcher_state;
                self.launcher_state = state;
                if state != previous {
                    records.push(Record::Event {
                        t_ns: t,
                        kind: EventKind::State,
                        detail: format!("{previous:?} → {state:?}"),
                    });
                    match state {
                        Some(LauncherState::Firing) if self.settings.release_detection == ReleaseDetection::State => {
                            self.start_trial(t, records)
                        }
                        Some(LauncherState::Stopped | LauncherState::Idle | LauncherState::Fault) => {
                            self.end_trial(t, records)
                        }
                        _ => {}
                    }
                }
            }
            ids::CYL_PRESSURE => {
                let p = v[0];
                // Dated like the encoders, by its counter: a backlog delivered in a burst must
                // drive the pressure-fed twin through the stall with its own samples.
                let (check, sample) = self.pressure_clock.take(t, v[2] as u8, self.upper.at_rest());
                if !self.stream_event(t, "pressure", id, check, records) {
                    return;
                }
                let ts = sample.unwrap_or(t);
                self.pressure.push_back((ts, p));
                let keep_ns = (self.settings.pre_release_window_s * 1e9) as u64 * 4;
                while self
                    .pressure
                    .front()
                    .is_some_and(|&(t0, _)| ts.saturating_sub(t0) > keep_ns)
                {
                    self.pressure.pop_front();
                }
                if let Some(tr) = self.trial.as_mut() {
                    tr.fed.on_pressure(ts, p);
                    let x = self.upper.estimate().x_m - tr.x0_m;
                    if tr.powered {
                        if let Some(pred) = tr.prediction.as_ref().and_then(|pr| pr.at(x)) {
                            tr.last.pressure_pa = p - pred.pressure_pa;
                            self.monitor.check(
                                Quantity::Pressure,
                                ts,
                                tr.release_ns,
                                p,
                                pred.pressure_pa,
                                x,
                                &mut self.deviations,
                            );
                        }
                    }
                }
            }
            ids::AMBIENT => {
                self.ambient_pa = v[0];
                self.air_temp_c = v[1];
            }
            ids::UPPER_ENCODER | ids::LOWER_ENCODER => {
                let upper = layout == ids::UPPER_ENCODER;
                let est = if upper { &mut self.upper } else { &mut self.lower };
                let check = est.update(t, v[0], v[1] as u8);
                let e = est.estimate();
                let name = if upper { "upper encoder" } else { "lower encoder" };
                if !self.stream_event(t, name, id, check, records) {
                    return;
                }
                records.push(Record::Estimate {
                    t_ns: t,
                    slider: if upper { Slider::Upper } else { Slider::Lower },
                    estimate: e,
                });
                if upper {
                    self.on_upper(t, e, records);
                }
            }
            ids::UAV_ACCEL => {
                if let Some(tr) = self.trial.as_mut() {
                    let e = self.upper.estimate();
                    if tr.powered && t.saturating_sub(tr.release_ns) as f64 * 1e-9 > self.settings.acceleration_settle_s
                    {
                        tr.last.uav_accel_mps2 = v[0] - e.a_mps2;
                        self.monitor.check(
                            Quantity::UavAccel,
                            t,
                            tr.release_ns,
                            v[0],
                            e.a_mps2,
                            e.x_m - tr.x0_m,
                            &mut self.deviations,
                        );
                    }
                }
            }
            _ => {}
        }
        self.raise_deviations(t, records, send);
    }

    /// One upper-slider estimate: `t` is when its frame arrived (the records' time), `e.t_ns`
    /// when its sample was taken, on which the trial is judged (a backlog delivered in a burst
    /// arrives at once, but its samples keep their spacing).
    fn on_upper(&mut self, t: u64, e: Estimate, records: &mut Vec<Record>) {
        let ts = e.t_ns;
        if self.trial.is_none() {
            // Motion release: the first position past the threshold from where the slider rested.
            if self.settings.release_detection == ReleaseDetection::Motion
                && self
                    .rest_x_m
                    .is_some_and(|x0| e.x_m - x0 > self.settings.release_motion_threshold_m)
            {
                self.start_trial(ts, records);
            } else if self.upper.at_rest() {
                self.rest_x_m = Some(e.x_m);
                self.motion_since = None;
            } else if self.motion_since.is_none()
                && self
                    .rest_x_m
                    .is_some_and(|x0| e.x_m - x0 > self.settings.release_motion_threshold_m)
            {
                // Moving before the state says so (a late LAUNCHER_STATE frame): remember
                // when, and how fast it was accelerating, to date the release.
                self.motion_since = Some((ts, e.a_mps2));
            }
        }
        let settle = self.settings.acceleration_settle_s;
        let Some(tr) = self.trial.as_mut() else { return };
        let x = e.x_m - tr.x0_m;
        if !tr.release_dated && x > self.settings.release_motion_threshold_m {
            // The first motion dates the release on the sensor's own clock: the state frame
            // may have come late (the launcher stalled after firing and then sent its backlog).
            tr.release_dated = true;
            let a0 = tr
                .prediction
                .as_ref()
                .and_then(|p| p.at(0.0))
                .map_or(e.a_mps2, |p| p.a_mps2)
                .max(1.0);
            let from_motion = ts.saturating_sub(((2.0 * x / a0).sqrt() * 1e9) as u64);
            if from_motion + 1_000_000 < tr.release_ns {
                let shift_ms = (tr.release_ns - from_motion) as f64 * 1e-6;
                tr.release_ns = from_motion;
                tr.fed = PressureFedTwin::new(&tr.inflation_launcher, from_motion, tr.inflation_pa);
                for &(tp, p) in self.pressure.iter().filter(|&&(tp, _)| tp > from_motion) {
                    tr.fed.on_pressure(tp, p);
                }
                tr.peak_v_t_ns = tr.peak_v_t_ns.max(from_motion);
                records.push(Record::Event {
                    t_ns: t,
                    kind: EventKind::ReleaseDated,
                    detail: format!("release dated {shift_ms:.1} ms earlier, from the first motion"),
                });
            }
        }
        // The powered phase ends where the twin releases the UAV, or when the slider clearly
        // slows (it has hit the buffers); the launch figures are taken inside it.
        let end = tr.prediction.as_ref().map_or(0.0, |p| p.end_m());
        if tr.powered && (x > end + 0.05 || (x > 0.9 * end && tr.peak_v > 2.0 && e.v_mps < 0.8 * tr.peak_v)) {
            tr.powered = false;
        }
        if !tr.powered {
            return;
        }
        if e.v_mps > tr.peak_v {
            tr.peak_v = e.v_mps;
            tr.peak_v_t_ns = ts;
        }
        if ts.saturating_sub(tr.release_ns) as f64 * 1e-9 > settle {
            tr.min_a = tr.min_a.min(e.a_mps2);
            if e.a_mps2 > tr.peak_a {
                tr.peak_a = e.a_mps2;
                tr.min_a_before_peak = tr.min_a;
            }
        }
        let Some(pred) = tr.prediction.as_ref().and_then(|p| p.at(x)) else {
            return;
        };
        let fed = tr.fed.velocity_at_position(x);
        let fed_v = fed.unwrap_or(f64::NAN);
        let since = ts.saturating_sub(tr.release_ns) as f64 * 1e-9;
        tr.last.velocity_mps = e.v_mps - pred.v_mps;
        if fed.is_some() {
            tr.last.mechanical_mps = e.v_mps - fed_v;
        }
        self.monitor.check(
            Quantity::Velocity,
            ts,
            tr.release_ns,
            e.v_mps,
            pred.v_mps,
            x,
            &mut self.deviations,
        );
        if fed.is_some() {
            self.monitor.check(
                Quantity::Mechanical,
                ts,
                tr.release_ns,
                e.v_mps,
                fed_v,
                x,
                &mut self.deviations,
            );
        }
        if since > settle {
            tr.last.acceleration_mps2 = e.a_mps2 - pred.a_mps2;
            self.monitor.check(
                Quantity::Acceleration,
                ts,
                tr.release_ns,
                e.a_mps2,
                pred.a_mps2,
                x,
                &mut self.deviations,
            );
        }
        // A stuck encoder: the same count again and again while the twin says it moves fast.
        if self.upper.repeated_positions >= 5 && pred.v_mps > 1.0 && !tr.stuck_reported {
            tr.stuck_reported = true;
            tr.flag_bits |= flag_bits::SENSOR_STUCK;
            let f = Flag {
                trial: tr.id,
                kind: FlagKind::SensorStuck,
                severity: Severity::Warn,
                t_ns: ts,
                since_release_s: since,
                detail: format!(
                    "upper encoder repeated {:.5} m for {} frames at a predicted {:.1} m/s",
                    e.x_m, self.upper.repeated_positions, pred.v_mps
                ),
                cause: "upper encoder stuck (repeats its value)".into(),
                deviation: None,
            };
            tr.flags.push(f.clone());
            tr.verdict = tr.verdict.max(Verdict::Warn);
            records.push(Record::Flag(Box::new(f)));
        }
        records.push(Record::Twin {
            t_ns: t,
            x_m: x,
            v_mps: pred.v_mps,
            a_mps2: pred.a_mps2,
            pressure_pa: pred.pressure_pa,
            pressure_fed_v_mps: fed_v,
        });
        let m = &self.settings.monitor;
        let edges = |reference: f64, tube: self::monitor::Tube| {
            let w = tube.width(reference);
            [reference - w, reference + w]
        };
        records.push(Record::Tube {
            t_ns: t,
            v_mps: edges(pred.v_mps, m.velocity),
            a_mps2: edges(pred.a_mps2, m.acceleration),
            pressure_pa: edges(pred.pressure_pa, m.pressure),
        });
        records.push(Record::Residuals {
            t_ns: t,
            residuals: tr.last,
        });
    }

    fn start_trial(&mut self, t_seen: u64, records: &mut Vec<Record>) {
        if self.trial.is_some() {
            return;
        }
        // If the slider already moved when the release was seen, the release was earlier:
        // when it crossed the motion threshold, less the time that travel took from rest.
        let moving = self.motion_since.take();
        let t = match moving {
            Some((tm, a)) if tm <= t_seen => {
                let travel_s = if a > 1.0 {
                    (2.0 * self.settings.release_motion_threshold_m / a).sqrt()
                } else {
                    0.0
                };
                tm.saturating_sub((travel_s * 1e9) as u64)
            }
            _ => t_seen,
        };
        let window = (self.settings.pre_release_window_s * 1e9) as u64;
        let before: Vec<f64> = self
            .pressure
            .iter()
            .filter(|&&(tp, _)| tp <= t && t - tp <= window)
            .map(|&(_, p)| p)
            .collect();
        let inflation = if before.is_empty() {
            self.pressure.back().map_or(0.0, |x| x.1)
        } else {
            before.iter().sum::<f64>() / before.len() as f64
        };
        let launcher = launcher_at_release(&self.launcher, inflation, self.ambient_pa, self.uav_mass_kg);
        let prediction = match Prediction::new(&launcher, &self.solver) {
            Ok(p) => Some(p),
            Err(e) => {
                records.push(Record::Event {
                    t_ns: t,
                    kind: EventKind::TwinFailed,
                    detail: e.to_string(),
                });
                None
            }
        };
        let x0 = self.rest_x_m.unwrap_or(self.upper.estimate().x_m);
        if moving.is_none() {
            // At rest: start the filters afresh there. (Moving, they are tracking: leave them.)
            self.upper.reset_at(self.upper.estimate().x_m);
            let x0_lower = self.lower.estimate().x_m;
            self.lower.reset_at(x0_lower);
        }
        self.monitor.reset();
        let id = self.next_trial;
        self.next_trial += 1;
        records.push(Record::Event {
            t_ns: t,
            kind: EventKind::Release,
            detail: format!(
                "trial {id}: inflation {:.0} Pa, ambient {:.0} Pa, UAV {:.2} kg, twin predicts {:.3} m/s",
                inflation,
                self.ambient_pa,
                self.uav_mass_kg,
                prediction.as_ref().map_or(f64::NAN, |p| p.metrics.launch_velocity_mps)
            ),
        });
        self.verdict = Verdict::Ok;
        self.trial = Some(Trial {
            id,
            release_ns: t,
            x0_m: x0,
            fed: PressureFedTwin::new(&launcher, t, inflation),
            prediction,
            inflation_pa: inflation,
            ambient_pa: self.ambient_pa,
            mass_kg: self.uav_mass_kg,
            peak_v: 0.0,
            peak_v_t_ns: t,
            peak_a: 0.0,
            min_a_before_peak: f64::INFINITY,
            min_a: f64::INFINITY,
            flags: Vec::new(),
            verdict: Verdict::Ok,
            flag_bits: 0,
            stale_reported: [false; 2],
            stuck_reported: false,
            last: Residuals::default(),
            powered: true,
            release_dated: false,
            inflation_launcher: launcher.clone(),
        });
    }

    fn end_trial(&mut self, t: u64, records: &mut Vec<Record>) {
        let Some(tr) = self.trial.take() else { return };
        let pred = tr.prediction.as_ref().map(|p| p.metrics);
        let summary = TrialSummary {
            trial: tr.id,
            release_t_ns: tr.release_ns,
            verdict: tr.verdict,
            flags: tr.flags,
            inflation_pressure_pa: tr.inflation_pa,
            ambient_pressure_pa: tr.ambient_pa,
            uav_mass_kg: tr.mass_kg,
            launch_velocity_mps: tr.peak_v,
            twin_launch_velocity_mps: pred.map_or(f64::NAN, |m| m.launch_velocity_mps),
            max_overload_g: tr.peak_a / STANDARD_GRAVITY_MPS2,
            twin_max_overload_g: pred.map_or(f64::NAN, |m| m.max_overload_g),
            launch_time_s: tr.peak_v_t_ns.saturating_sub(tr.release_ns) as f64 * 1e-9,
            twin_launch_time_s: pred.map_or(f64::NAN, |m| m.launch_time_s),
            acceleration_fluctuation_mps2: if tr.min_a_before_peak.is_finite() {
                tr.peak_a - tr.min_a_before_peak
            } else {
                f64::NAN
            },
            largest_residuals: Residuals {
                velocity_mps: self.monitor.peak(Quantity::Velocity),
                acceleration_mps2: self.monitor.peak(Quantity::Acceleration),
                pressure_pa: self.monitor.peak(Quantity::Pressure),
                mechanical_mps: self.monitor.peak(Quantity::Mechanical),
                uav_accel_mps2: self.monitor.peak(Quantity::UavAccel),
            },
        };
        records.push(Record::Event {
            t_ns: t,
            kind: EventKind::TrialEnd,
            detail: format!("trial {}: {:?}", summary.trial, summary.verdict),
        });
        records.push(Record::Trial(Box::new(summary.clone())));
        self.trials.push(summary);
    }

    fn cause(&self, d: &Deviation) -> String {
        let outside = |q: Quantity| self.deviations_active(q);
        match d.quantity {
            Quantity::Pressure if d.residual < 0.0 => {
                "air side: cylinder pressure below the twin's at this position (leak, valve or low charge; or the drive cable slipping, so the piston travels further than the wedge says)".into()
            }
            Quantity::Pressure => "air side: cylinder pressure above the twin's (sensor bias or restricted expansion)".into(),
            Quantity::Mechanical if d.residual < 0.0 => "mechanical: slower than the pressure-fed twin (friction, cable slip or binding)".into(),
            Quantity::Mechanical => "mechanical: faster than the pressure-fed twin (lighter payload or less friction than modelled)".into(),
            Quantity::UavAccel => "UAV accelerometer disagrees with the encoders (IMU fault, loose mounting or encoder fault)".into(),
            _ if outside(Quantity::Pressure) => "follows the pressure deviation (air side)".into(),
            _ if outside(Quantity::Mechanical) => "mechanical: the motion differs given the measured pressure".into(),
            _ => "motion differs from the twin while the pressure and the pressure-fed twin agree (sensor or model)".into(),
        }
    }

    fn deviations_active(&self, q: Quantity) -> bool {
        let r = self.trial.as_ref().map_or(Residuals::default(), |t| t.last);
        let value = match q {
            Quantity::Pressure => r.pressure_pa,
            Quantity::Mechanical => r.mechanical_mps,
            _ => 0.0,
        };
        self.trial.as_ref().is_some_and(|t| {
            t.flags
                .iter()
                .any(|f| f.deviation.as_ref().is_some_and(|d| d.quantity == q))
        }) || value.abs() > self.settings.monitor.tube(q).abs
    }

    fn raise_deviations(&mut self, t: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        if self.deviations.is_empty() {
            return;
        }
        let devs = std::mem::take(&mut self.deviations);
        for d in devs {
            let cause = self.cause(&d);
            let Some(tr) = self.trial.as_mut() else { continue };
            let f = Flag {
                trial: tr.id,
                kind: d.quantity.into(),
                severity: d.severity,
                t_ns: d.t_ns,
                since_release_s: d.since_release_s,
                detail: format!(
                    "{} {:.3} {u} vs twin {:.3} {u}: residual {:+.3} {u} outside ±{:.3} {u} at x = {:.3} m, {:.1} ms after release",
                    match d.quantity {
                        Quantity::Mechanical => "velocity (vs pressure-fed twin)",
                        Quantity::UavAccel => "UAV acceleration (vs encoders)",
                        _ => "measured",
                    },
                    d.measured,
                    d.reference,
                    d.residual,
                    d.tube,
                    d.position_m,
                    d.since_release_s * 1e3,
                    u = d.unit
                ),
                cause,
                deviation: Some(d.clone()),
            };
            tr.flag_bits |= d.quantity.bit();
            let v = if d.severity == Severity::Abort {
                Verdict::Abort
            } else {
                Verdict::Warn
            };
            tr.verdict = tr.verdict.max(v);
            self.verdict = self.verdict.max(v);
            tr.flags.push(f.clone());
            records.push(Record::Flag(Box::new(f)));
            if d.severity == Severity::Abort && self.permit {
                // Withdraw the permit at once, not at the next period.
                self.permit = false;
                self.permit_counter = (self.permit_counter + 1) % 16;
                let pf = permit_frame(false, self.permit_counter);
                send.push(pf);
                records.push(Record::Event {
                    t_ns: t,
                    kind: EventKind::PermitWithdrawn,
                    detail: format!("abort: {:?}", d.quantity),
                });
            }
        }
    }

    /// Periodic work at `now_ns` (same clock as the frames): status and permit at 100 Hz,
    /// stale sensors.
    pub fn tick(&mut self, now_ns: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        self.record_mass_once(now_ns, records);
        records.push(Record::Tick(now_ns));
        self.periodic(now_ns, records, send);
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

    fn periodic(&mut self, now_ns: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        if let Some(tr) = self.trial.as_mut() {
            for (i, est) in [&self.upper, &self.lower].into_iter().enumerate() {
                if tr.powered && est.stale(now_ns) && !tr.stale_reported[i] {
                    tr.stale_reported[i] = true;
                    tr.flag_bits |= flag_bits::SENSOR_STALE;
                    let name = if i == 0 { "upper" } else { "lower" };
                    let since = now_ns.saturating_sub(est.last_arrival_ns().unwrap_or(now_ns));
                    let f = Flag {
                        trial: tr.id,
                        kind: FlagKind::SensorStale,
                        severity: Severity::Warn,
                        t_ns: now_ns,
                        since_release_s: now_ns.saturating_sub(tr.release_ns) as f64 * 1e-9,
                        detail: format!(
                            "{name} encoder silent for {:.1} ms (3 periods: 3 ms)",
                            since as f64 * 1e-6
                        ),
                        cause: format!("{name} encoder dropout (sensor, cable or connector)"),
                        deviation: None,
                    };
                    tr.verdict = tr.verdict.max(Verdict::Warn);
                    self.verdict = self.verdict.max(Verdict::Warn);
                    tr.flags.push(f.clone());
                    records.push(Record::Flag(Box::new(f)));
                }
            }
            // A trial whose launcher never reports the stop ends 3 s after release.
            if now_ns.saturating_sub(tr.release_ns) > 3_000_000_000 {
                self.end_trial(now_ns, records);
            }
        }
        if now_ns < self.next_status_ns {
            return;
        }
        self.next_status_ns = if self.next_status_ns == 0 || now_ns - self.next_status_ns > STATUS_PERIOD_NS {
            now_ns + STATUS_PERIOD_NS
        } else {
            self.next_status_ns + STATUS_PERIOD_NS
        };
        let bits = self.session_bits | self.trial.as_ref().map_or(0, |t| t.flag_bits);
        let r = self.trial.as_ref().map_or(Residuals::default(), |t| t.last);
        self.status_counter = (self.status_counter + 1) % 16;
        let status = BenchStatus {
            verdict: self.verdict,
            flags: bits,
            velocity_residual_mps: r.velocity_mps,
            acceleration_residual_mps2: r.acceleration_mps2,
            counter: self.status_counter,
        };
        send.push(status.to_frame());
        self.permit_counter = (self.permit_counter + 1) % 16;
        send.push(permit_frame(self.permit, self.permit_counter));
        records.push(Record::Status {
            t_ns: now_ns,
            verdict: self.verdict,
            flags: bits,
            permit: self.permit,
        });
    }

    /// A new session state for the next firing: the permit comes back once the trial is over.
    pub fn rearm(&mut self) {
        if self.trial.is_none() {
            self.permit = true;
            self.verdict = Verdict::Idle;
        }
    }
}
