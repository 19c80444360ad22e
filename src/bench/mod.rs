//! The bench: frames in, estimates, twin comparisons, flags, status/permit frames and records
//! out. One code path for live runs, replays and tests: everything is driven by the frames'
//! timestamps and by [`Bench::tick`] with the same clock.

pub mod clock;
pub mod estimator;
pub mod monitor;
pub mod record;
pub mod settings;
pub mod twin;

mod flags;
mod outage;
mod trial;

use self::trial::Trial;

use self::clock::{FrameCheck, SampleClock, Unresolved};
use self::estimator::{SliderEstimator, DEFAULT_JERK_DENSITY};
use self::monitor::{flag_bits, Deviation, Monitor, Quantity};
pub use self::record::{BenchCounts, EventKind, Flag, FlagKind, LiveStatus, Record, Residuals, Slider, TrialSummary};
use self::settings::{BenchSettings, ReleaseDetection};
use crate::can::{DecodeError, Frame, FrameKind, TimedFrame};
use crate::model::{Launcher, Solver};
use crate::protocol::map::{BusMap, Role};
use crate::protocol::permit::permit_frame;
use crate::protocol::{ids, BenchStatus, LauncherState};

use self::outage::OutageInhibit;
use crate::protocol::status::STATUS_PERIOD_NS;
pub use crate::protocol::Verdict;

/// An invalid measurement this long before a release invalidates the trial (its rest position
/// and inflation pressure come from the stretch before it).
const PENDING_INVALID_NS: u64 = 200_000_000;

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
}

/// Encoder gaps kept ([`Bench::encoder_gaps`]).
const ENCODER_GAPS_KEPT: usize = 4096;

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
        }
    }

    /// Puts a stream problem of a sensor's frame on record; false when the frame is dropped. A
    /// sample time the counter could not resolve (`unresolved`) is an event, and makes the
    /// measurement invalid where the trial's figures rest on the sensor (`judged_on`: the upper
    /// encoder, the pressure, the IMU; not the lower encoder or the ambient frame).
    #[allow(clippy::too_many_arguments)]
    fn stream_event(
        &mut self,
        t: u64,
        sensor: &str,
        check: FrameCheck,
        unresolved: Option<Unresolved>,
        judged_on: bool,
        records: &mut Vec<Record>,
    ) -> bool {
        if let Some(why) = unresolved.filter(|_| !judged_on) {
            records.push(Record::Event {
                t_ns: t,
                kind: EventKind::SampleTimeUnresolved,
                detail: format!("{sensor}: sample time not resolved: {}", why.describe()),
            });
        }
        if let Some(why) = unresolved.filter(|_| judged_on) {
            let lost = match check {
                FrameCheck::Gap { lost } => format!("{lost} frames lost by the count (or whole counter cycles more)"),
                _ => "no frame lost by the count".into(),
            };
            let detail = format!("{sensor}: sample time not resolved: {}; {lost}", why.describe());
            records.push(Record::Event {
                t_ns: t,
                kind: EventKind::SampleTimeUnresolved,
                detail: detail.clone(),
            });
            self.measurement_invalid(
                t,
                detail,
                format!("{sensor} frames lost or delayed beyond what the rolling counter (or, without one, the timestamps) can date (a sender that stalled and dropped part of its backlog, a bus outage)"),
                records,
            );
        }
        let (kind, detail) = match check {
            FrameCheck::Ok => return true,
            FrameCheck::Gap { lost } => {
                self.session_bits |= flag_bits::COUNTER_GAP;
                if sensor.ends_with("encoder") {
                    if self.encoder_gaps.len() >= ENCODER_GAPS_KEPT {
                        self.encoder_gaps.pop_front();
                    }
                    self.encoder_gaps.push_back((t, lost as u64));
                }
                (EventKind::CounterGap, format!("{sensor}: {lost} frames lost"))
            }
            FrameCheck::Duplicate => (EventKind::Duplicate, sensor.to_string()),
            FrameCheck::OutOfOrder => (EventKind::OutOfOrder, sensor.to_string()),
        };
        records.push(Record::Event { t_ns: t, kind, detail });
        check.taken()
    }

    /// The sensors cannot support the trial's measurement (`detail`: what was seen): a
    /// `measurement_invalid` flag, once per trial, and the trial's figures absent at its end.
    /// Only while the figures are being taken (the powered phase); outside a trial, it is kept
    /// for a release that follows within [`PENDING_INVALID_NS`].
    fn measurement_invalid(&mut self, t: u64, detail: String, cause: String, records: &mut Vec<Record>) {
        let Some(tr) = self.trial.as_ref() else {
            self.pending_invalid = Some((t, detail, cause));
            return;
        };
        if !tr.powered || tr.is_invalid() {
            return;
        }
        // The bus carries warn; the trial's own verdict becomes `Invalid` at its end.
        let f = tr.warning(FlagKind::MeasurementInvalid, t, detail, cause);
        self.raise(f, records);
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
        }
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
    }

    /// LAUNCHER_STATE: a change starts or ends a trial.
    fn on_state(&mut self, t: u64, records: &mut Vec<Record>) {
        let state = self.bus.state_of(&self.values);
        let previous = self.launcher_state;
        self.launcher_state = state;
        if state != previous {
            self.outage_inhibit_on_state(state);
            records.push(Record::Event {
                t_ns: t,
                kind: EventKind::State,
                detail: format!("{previous:?} → {state:?}"),
            });
            match state {
                Some(LauncherState::Firing) if self.settings.release_detection == ReleaseDetection::State => {
                    self.start_trial(t, records)
                }
                Some(LauncherState::Stopped | LauncherState::Idle | LauncherState::Fault) => self.end_trial(t, records),
                _ => {}
            }
        }
    }

    /// CYL_PRESSURE: kept for the release, fed to the pressure-fed twin, compared with the twin.
    fn on_pressure(&mut self, t: u64, records: &mut Vec<Record>) {
        let b = self.bus.binding(Role::Pressure).expect("a map has a pressure");
        let (p, counter) = (b.si(&self.values), b.counter_value(&self.values));
        // The bench works in gauge pressure.
        let p = if b.absolute { p - self.ambient_pa } else { p };
        // Dated like the encoders, on its sample clock: a backlog delivered in a burst must
        // drive the pressure-fed twin through the stall with its own samples.
        let (check, sample) = self.pressure_clock.take(t, counter, self.upper.at_rest());
        let unresolved = self.pressure_clock.unresolved();
        if !self.stream_event(t, "pressure", check, unresolved, true, records) {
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

    /// An encoder frame: the slider's estimate; the upper one drives the trial.
    fn on_encoder(&mut self, t: u64, upper: bool, records: &mut Vec<Record>) {
        let role = if upper {
            Role::UpperPosition
        } else {
            Role::LowerPosition
        };
        let b = self.bus.binding(role).expect("the frame carries the role");
        let (x, counter) = (b.si(&self.values), b.counter_value(&self.values));
        let est = if upper { &mut self.upper } else { &mut self.lower };
        let was_moving = !est.at_rest();
        let check = est.update(t, x, counter);
        let e = est.estimate();
        let unresolved = est.clock.unresolved();
        let jump = (est.jumped() && unresolved.is_none()).then_some((est.innovation_m, est.innovation_sigma_m));
        let name = if upper { "upper encoder" } else { "lower encoder" };
        if !self.stream_event(t, name, check, unresolved, upper, records) {
            return;
        }
        // A jump in motion before the trial has started (its state frame late) counts too: the
        // filter carries it into the trial. One at rest does not (a slider put back by hand).
        if let Some((nu, sigma)) = jump.filter(|_| upper && (self.trial.is_some() || was_moving)) {
            // An estimate that jumps: the position is not where any motion could have taken it.
            self.measurement_invalid(
                e.t_ns,
                format!(
                    "upper encoder jumped {:+.1} mm from the estimate's prediction ({:.0} σ of {:.3} mm)",
                    nu * 1e3,
                    nu.abs() / sigma.max(1e-12),
                    sigma * 1e3
                ),
                "upper encoder sample dated wrongly (frames lost or delayed beyond what the counter can date) or an encoder glitch".into(),
                records,
            );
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

    /// AMBIENT: its pressure and temperature for the next release, dated and checked like the
    /// other periodic sensors.
    fn on_ambient(&mut self, t: u64, records: &mut Vec<Record>) {
        let b = self
            .bus
            .binding(Role::AmbientPressure)
            .expect("the frame carries the role");
        let (pa, counter) = (b.si(&self.values), b.counter_value(&self.values));
        let (check, _) = self.ambient_clock.take(t, counter, self.upper.at_rest());
        // Its value only feeds the next release's twin, and changes slowly: an unresolved time
        // there is an event.
        let unresolved = self.ambient_clock.unresolved();
        if self.stream_event(t, "ambient", check, unresolved, false, records) {
            self.ambient_pa = pa;
        }
    }

    /// UAV_ACCEL: the IMU against the upper slider's estimated acceleration, at the IMU's sample
    /// time (its own counter and clock, like the encoders), and only while the UAV is on the
    /// rail: in the powered phase, short of the twin's release position, and against an
    /// encoder estimate of about the same instant. (Dated by arrival, a burst compared the IMU of
    /// a UAV already gone with the encoders' acceleration from before.)
    fn on_uav_accel(&mut self, t: u64, records: &mut Vec<Record>) {
        let b = self
            .bus
            .binding(Role::UavAcceleration)
            .expect("the frame carries the role");
        let (a_imu, counter) = (b.si(&self.values), b.counter_value(&self.values));
        let (check, sample) = self.imu_clock.take(t, counter, self.upper.at_rest());
        let unresolved = self.imu_clock.unresolved();
        if !self.stream_event(t, "UAV IMU", check, unresolved, true, records) {
            return;
        }
        let ts = sample.unwrap_or(t);
        let same_instant_ns = 2 * self.imu_clock.period_ns().max(self.upper.clock.period_ns());
        let settle = self.settings.acceleration_settle_s;
        if let Some(tr) = self.trial.as_mut() {
            let e = self.upper.estimate();
            let x = e.x_m - tr.x0_m;
            let on_rail = tr.powered && tr.prediction.as_ref().is_none_or(|p| x <= p.end_m());
            let since = ts.saturating_sub(tr.release_ns) as f64 * 1e-9;
            if on_rail && ts.abs_diff(e.t_ns) <= same_instant_ns && since > settle {
                tr.last.uav_accel_mps2 = a_imu - e.a_mps2;
                self.monitor.check(
                    Quantity::UavAccel,
                    ts,
                    tr.release_ns,
                    a_imu,
                    e.a_mps2,
                    x,
                    &mut self.deviations,
                );
            }
        }
    }

    /// Periodic work at `now_ns` (same clock as the frames): status and permit at 100 Hz,
    /// stale sensors.
    pub fn tick(&mut self, now_ns: u64, records: &mut Vec<Record>, send: &mut Vec<Frame>) {
        self.record_mass_once(now_ns, records);
        self.newest_ns = self.newest_ns.max(now_ns);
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
        for i in 0..2 {
            let Some(tr) = self.trial.as_mut() else { break };
            let est = if i == 0 { &self.upper } else { &self.lower };
            if tr.powered && est.stale(now_ns) && !tr.stale_reported[i] {
                tr.stale_reported[i] = true;
                let name = if i == 0 { "upper" } else { "lower" };
                let since = now_ns.saturating_sub(est.last_arrival_ns().unwrap_or(now_ns));
                let period_ms = est.clock.period_ns() as f64 * 1e-6;
                let f = tr.warning(
                    FlagKind::SensorStale,
                    now_ns,
                    format!(
                        "{name} encoder silent for {:.1} ms (3 periods: {:.3} ms)",
                        since as f64 * 1e-6,
                        3.0 * period_ms
                    ),
                    format!("{name} encoder dropout (sensor, cable or connector)"),
                );
                self.raise(f, records);
            }
        }
        if let Some(tr) = self.trial.as_ref() {
            // A trial whose launcher never reports the stop ends 3 s after release.
            if now_ns.saturating_sub(tr.release_ns) > 3_000_000_000 {
                self.end_trial(now_ns, records);
            }
        }
        // Nothing can be sent while the bus is away (the shell would drop it): no status then.
        if now_ns < self.next_status_ns || self.bus_down_since.is_some() {
            return;
        }
        self.next_status_ns = if self.next_status_ns == 0 || now_ns - self.next_status_ns > STATUS_PERIOD_NS {
            now_ns + STATUS_PERIOD_NS
        } else {
            self.next_status_ns + STATUS_PERIOD_NS
        };
        let bits = self.session_bits | self.trial.as_ref().map_or(0, |t| t.flag_bits());
        let r = self.trial.as_ref().map_or(Residuals::default(), |t| t.last);
        self.status_counter = (self.status_counter + 1) % 16;
        let status = BenchStatus {
            verdict: self.verdict,
            flags: bits,
            velocity_residual_mps: r.velocity_mps,
            acceleration_residual_mps2: r.acceleration_mps2,
            counter: self.status_counter,
        };
        // What the launcher does not read is not sent (the map's [outputs]).
        if self.bus.outputs.status {
            send.push(status.to_frame());
        }
        self.permit_counter = (self.permit_counter + 1) % 16;
        if self.bus.outputs.permit {
            send.push(permit_frame(self.permit, self.permit_counter));
        }
        records.push(Record::Status {
            t_ns: now_ns,
            verdict: self.verdict,
            flags: bits,
            permit: self.permit,
        });
    }

    /// A new session state for the next firing: the permit comes back once the trial is over.
    /// Not while an outage inhibits it (see [`Bench::bus_down`]).
    pub fn rearm(&mut self) {
        if self.trial.is_none() && self.outage_inhibit == OutageInhibit::None {
            self.permit = true;
            self.verdict = Verdict::Idle;
        }
    }
}
