//! One power firing, run in lock step and read: did the bench flag it, when in the firing, what
//! cause did it name, and each detector's largest statistic against its threshold (for the ROC).

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use super::scenario::{Scenario, Timeline};
use super::FaultFamily;
use crate::bench::detect::{Cause, Phase};
use crate::bench::monitor::{MonitorSettings, Quantity, Severity};
use crate::bench::record::LauncherStall;
use crate::bench::{Flag, FlagKind, Record, TrialSummary};
use crate::campaign::stall_explaining;
use crate::config::BenchConfig;
use crate::launcher::{LauncherOptions, SensorNoise, VirtualLauncher};
use crate::lockstep::Lockstep;
use crate::protocol::{FireCommand, LauncherState};

const MS: u64 = 1_000_000;

/// What one firing gave.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Outcome {
    pub index: u64,
    /// The launcher launched (a withheld permit keeps a leaking launcher from it).
    pub fired: bool,
    /// The bench summarised a trial of it.
    pub trial: bool,
    /// The trial's figures were judged (not `measurement_invalid`).
    pub judged: bool,
    /// Any deviation flag (a tube, a detector, a pre-release check), warn or abort.
    pub detected: bool,
    /// A tube flag of the monitor (today's hand-set tubes alone).
    pub detected_tubes: bool,
    /// An abort among them.
    pub abort: bool,
    /// A flag about the sensors' stream: stale, stuck, measurement invalid, bus down; not one
    /// the launcher's own stall explains (those are [`Outcome::excused_sensor_flag`]).
    pub sensor_flag: bool,
    /// A `sensor_stale` flag inside a stall of the virtual launcher (its loop did not run, so
    /// its sensors were silent): excused by construction, as a live campaign excuses it
    /// ([`crate::campaign::stall_explaining`]), whatever the stall's length.
    pub excused_sensor_flag: bool,
    /// The first deviation flag, said (its kind, time since the release, detail), for the
    /// report's list of flagged nominal firings.
    pub first_deviation: Option<String>,
    /// When the first deviation flag came, and the first tube flag.
    pub phase: Option<Phase>,
    pub phase_tubes: Option<Phase>,
    /// The cause named: the trial's best-ranked one, else read from the first flag's kind and
    /// cause text.
    pub cause: Option<Cause>,
    pub launch_velocity_mps: f64,
    pub twin_launch_velocity_mps: f64,
    /// Each detector's largest statistic over its threshold in the firing (above 1: flagged).
    pub readings: Vec<(String, f64)>,
}

/// A stream flag, not a deviation of the launcher.
fn is_stream(kind: FlagKind) -> bool {
    matches!(
        kind,
        FlagKind::SensorStale | FlagKind::SensorStuck | FlagKind::MeasurementInvalid | FlagKind::BusDown
    )
}

fn phase_of(f: &Flag) -> Phase {
    match f.kind {
        FlagKind::LeakArmed | FlagKind::PressureBiasAtRest => Phase::BeforeRelease,
        _ => Phase::Launch,
    }
}

/// The cause a flag names today: by its kind, else by the first fault its cause text names
/// (the tubes' texts list the candidates in the order the bench finds likeliest).
pub fn cause_of(f: &Flag) -> Option<Cause> {
    match f.kind {
        FlagKind::LeakArmed => return Some(Cause::Leak),
        FlagKind::PressureBiasAtRest => return Some(Cause::PressureBias),
        FlagKind::SensorStale | FlagKind::SensorStuck | FlagKind::MeasurementInvalid => {
            return Some(Cause::EncoderFault)
        }
        FlagKind::BusDown => return None,
        _ => {}
    }
    let text = f.cause.to_ascii_lowercase();
    [
        ("bias", Cause::PressureBias),
        ("leak", Cause::Leak),
        ("efficiency", Cause::Efficiency),
        ("friction", Cause::Friction),
        ("cable", Cause::CableSlip),
        ("encoder", Cause::EncoderFault),
    ]
    .into_iter()
    .filter_map(|(word, c)| text.find(word).map(|at| (at, c)))
    .min_by_key(|(at, _)| *at)
    .map(|(_, c)| c)
}

/// The tubes' own statistic, read from the records as they pass: for each compared quantity, the
/// largest `c` for which a tube `c` times as wide would still have been left for the
/// persistence time (the largest over the trial of the smallest `|r|/width` across a
/// persistence window), so `c > 1` is exactly a warn flag of the tube as set. The reference
/// values come from the twin record beside each residual record; the pressure's residual is its
/// latest one, set against the twin's pressure at the upper slider's position (nearly, not
/// exactly, the monitor's own comparison at the pressure sample).
struct TubeFold {
    settings: MonitorSettings,
    persistence_ns: u64,
    reference: Option<(u64, [f64; 4])>,
    windows: [VecDeque<(u64, f64)>; 4],
    peak: [f64; 4],
}

const FOLDED: [Quantity; 4] = [
    Quantity::Velocity,
    Quantity::Acceleration,
    Quantity::Pressure,
    Quantity::Mechanical,
];

impl TubeFold {
    fn new(settings: MonitorSettings) -> Self {
        TubeFold {
            persistence_ns: (settings.persistence_s * 1e9) as u64,
            settings,
            reference: None,
            windows: Default::default(),
            peak: [0.0; 4],
        }
    }

    fn observe(&mut self, r: &Record) {
        match r {
            Record::Twin {
                t_ns,
                v_mps,
                a_mps2,
                pressure_pa,
                pressure_fed_v_mps,
                ..
            } => self.reference = Some((*t_ns, [*v_mps, *a_mps2, *pressure_pa, *pressure_fed_v_mps])),
            Record::Residuals { t_ns, residuals } => {
                let Some((tr, refs)) = self.reference.take().filter(|(tr, _)| tr == t_ns) else {
                    return;
                };
                let res = [
                    residuals.velocity_mps,
                    residuals.acceleration_mps2,
                    residuals.pressure_pa,
                    residuals.mechanical_mps,
                ];
                for i in 0..4 {
                    let w = self.settings.tube(FOLDED[i]).width(refs[i]);
                    let ratio = res[i].abs() / w;
                    if !ratio.is_finite() || w <= 0.0 {
                        continue;
                    }
                    let win = &mut self.windows[i];
                    win.push_back((tr, ratio));
                    // The window: from the latest sample at least the persistence time back.
                    let cut = tr.saturating_sub(self.persistence_ns);
                    while win.len() > 1 && win[1].0 <= cut {
                        win.pop_front();
                    }
                    if win[0].0 <= cut && tr >= self.persistence_ns {
                        let min = win.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
                        self.peak[i] = self.peak[i].max(min);
                    }
                }
            }
            Record::Trial(_) => {
                self.windows.iter_mut().for_each(VecDeque::clear);
            }
            _ => {}
        }
    }
}

fn detector_name(r: &crate::bench::detect::DetectorReading) -> String {
    let d = serde_json::to_value(r.detector)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default();
    match (r.channel, r.cause) {
        (Some(q), _) => format!("{d}/{}", FlagKind::from(q).as_str()),
        (None, Some(c)) => format!("{d}/{}", c.name()),
        (None, None) => d,
    }
}

/// The virtual launcher's options for a firing: a quick charge, its noise, its fault.
fn launcher_options(s: &Scenario) -> LauncherOptions {
    LauncherOptions {
        charge_time_s: s.timeline.charge_s,
        noise: s.noise,
        seed: s.noise_seed,
        faults: s.fault.iter().cloned().collect(),
        ..Default::default()
    }
}

/// Runs firing `s` against `cfg`'s bench, on `cfg`'s own launcher as the plant (perturbed as
/// the scenario says), and reads its outcome.
pub fn run_firing(cfg: &BenchConfig, s: &Scenario) -> Outcome {
    run_firing_on(cfg, cfg, s)
}

/// The same on the launcher of `plant` (a unit that differs from the config's twin, perturbed
/// as the scenario says); the bench judges with `cfg`.
pub fn run_firing_on(cfg: &BenchConfig, plant: &BenchConfig, s: &Scenario) -> Outcome {
    let plant = s.plant(plant);
    let mut ls = Lockstep::with_plant(cfg, &plant, launcher_options(s));
    ls.launcher_stalls = s.stalls.clone();
    let fold = Rc::new(RefCell::new(TubeFold::new(cfg.bench.monitor.clone())));
    let seen = Rc::clone(&fold);
    ls.keep = Some(Box::new(move |r| {
        seen.borrow_mut().observe(r);
        matches!(r, Record::Flag(_) | Record::Trial(_))
    }));
    let t = &s.timeline;
    let at = |x: f64| (x * 1e9) as u64;
    ls.run_until(at(t.idle_s));
    let now = ls.t_ns();
    ls.bench.set_uav_mass(now, s.uav_mass_kg, &mut ls.records);
    ls.command(FireCommand::charge(s.inflation_pa, s.uav_mass_kg).to_frame());
    ls.run_until(at(t.fire_s()));
    ls.command(FireCommand::fire().to_frame());
    let fire_ns = ls.t_ns();
    let limit = fire_ns + at(t.launch_limit_s);
    while ls.bench.trials().is_empty() && ls.t_ns() < limit {
        ls.run_until(ls.t_ns() + 5 * MS);
        if ls.launcher.state() == LauncherState::Armed {
            if !ls.bench.permit() && ls.t_ns() > fire_ns + 100 * MS {
                // The permit withheld (a pre-release flag): the launcher is not fired.
                break;
            }
            if ls.bench.permit() && (ls.t_ns() - fire_ns) % (20 * MS) == 0 {
                // A stalled launcher read the permit late and refused the command: as an
                // operator would, fire again.
                ls.command(FireCommand::fire().to_frame());
            }
        }
    }
    let fired = !ls.launcher.releases().is_empty();
    let flags: Vec<Flag> = ls
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Flag(f) => Some((**f).clone()),
            _ => None,
        })
        .collect();
    let summary: Option<TrialSummary> = ls.bench.trials().first().cloned();
    drop(ls);
    let fold = Rc::try_unwrap(fold).map(RefCell::into_inner).ok();
    let stalls: Vec<LauncherStall> = s
        .stalls
        .iter()
        .map(|&(from_ns, to_ns)| LauncherStall { from_ns, to_ns })
        .collect();
    read_outcome(s.index, fired, &flags, &stalls, summary.as_ref(), fold)
}

fn read_outcome(
    index: u64,
    fired: bool,
    flags: &[Flag],
    stalls: &[LauncherStall],
    summary: Option<&TrialSummary>,
    fold: Option<TubeFold>,
) -> Outcome {
    let mut flags: Vec<&Flag> = flags.iter().collect();
    flags.sort_by_key(|f| f.t_ns);
    let deviations: Vec<&Flag> = flags.iter().copied().filter(|f| !is_stream(f.kind)).collect();
    let tubes: Vec<&Flag> = deviations.iter().copied().filter(|f| f.deviation.is_some()).collect();
    let mut readings: Vec<(String, f64)> = Vec::new();
    let mut reading_phase: Option<Phase> = None;
    if let Some(t) = summary.filter(|t| !t.detectors.is_empty()) {
        for r in &t.detectors {
            let ratio = if r.threshold > 0.0 {
                r.statistic / r.threshold
            } else {
                f64::NAN
            };
            if ratio > 1.0 {
                reading_phase = Some(reading_phase.map_or(r.phase, |p| earlier(p, r.phase)));
            }
            match readings.iter_mut().find(|(n, _)| *n == detector_name(r)) {
                Some((_, v)) => *v = v.max(ratio),
                None => readings.push((detector_name(r), ratio)),
            }
        }
    }
    // A trial whose figures are not judged raises no deviation flag, whatever its residuals.
    let judged = summary.is_some_and(|t| t.invalid.is_none());
    if !readings.iter().any(|(n, _)| n.starts_with("tube")) {
        if let Some(fold) = fold.filter(|_| judged) {
            for (i, q) in FOLDED.iter().enumerate() {
                readings.push((format!("tube/{}", FlagKind::from(*q).as_str()), fold.peak[i]));
            }
            let any = fold.peak.iter().copied().fold(0.0, f64::max);
            readings.push(("tube".into(), any));
        }
    }
    let phase = deviations
        .first()
        .map(|f| phase_of(f))
        .map(|p| reading_phase.map_or(p, |r| earlier(p, r)));
    let cause = summary
        .and_then(|t| t.causes.first().map(|c| c.cause))
        .or_else(|| deviations.iter().find_map(|f| cause_of(f)))
        .or_else(|| flags.iter().find_map(|f| cause_of(f)));
    Outcome {
        index,
        fired,
        trial: summary.is_some(),
        judged,
        // What the bench said, its flags: a reading above its threshold without one (a tube's
        // |r| beyond its width for less than the persistence time) is not a detection.
        detected: !deviations.is_empty(),
        first_deviation: deviations.first().map(|f| {
            let when = if f.since_release_s.is_finite() {
                format!("{:+.3} s from the release", f.since_release_s)
            } else {
                "before the release".into()
            };
            format!("{} {when}: {}", f.kind.as_str(), f.detail)
        }),
        detected_tubes: !tubes.is_empty(),
        abort: deviations.iter().any(|f| f.severity == Severity::Abort),
        sensor_flag: flags
            .iter()
            .any(|f| is_stream(f.kind) && stall_explaining(f, stalls).is_none()),
        excused_sensor_flag: flags
            .iter()
            .any(|f| is_stream(f.kind) && stall_explaining(f, stalls).is_some()),
        phase,
        phase_tubes: tubes.first().map(|f| phase_of(f)),
        cause,
        launch_velocity_mps: summary.map_or(f64::NAN, |t| t.launch_velocity_mps),
        twin_launch_velocity_mps: summary.map_or(f64::NAN, |t| t.twin_launch_velocity_mps),
        readings,
    }
}

fn rank(p: Phase) -> u8 {
    match p {
        Phase::BeforeRelease => 0,
        Phase::Launch => 1,
        Phase::End => 2,
    }
}

fn earlier(a: Phase, b: Phase) -> Phase {
    if rank(b) < rank(a) {
        b
    } else {
        a
    }
}

/// The launch velocity a fault costs, as a fraction of the fault-free launch: `cfg`'s launcher
/// as the plant (pass the plant's config where it differs from the twin), no noise, no stalls, on `timeline` (permits sent as a clean bench would), with and
/// without `family` at `magnitude`. 0 for a sensor's fault; NaN if either did not launch.
pub fn velocity_deficit(cfg: &BenchConfig, family: FaultFamily, magnitude: f64, timeline: &Timeline) -> f64 {
    if family.is_sensor() {
        return 0.0;
    }
    let launch = |fault: Option<crate::launcher::Fault>| {
        let opts = LauncherOptions {
            charge_time_s: timeline.charge_s,
            noise: SensorNoise {
                pressure_pa: 0.0,
                encoder_m: 0.0,
                accel_mps2: 0.0,
            },
            faults: fault.into_iter().collect(),
            ..Default::default()
        };
        let mut vl = VirtualLauncher::new(&cfg.launcher, cfg.solver.plant_step_s, &cfg.bus, opts);
        let mut out = Vec::new();
        let (charge_ms, fire_ms) = ((timeline.idle_s * 1e3) as u64, (timeline.fire_s() * 1e3) as u64);
        let end_ms = fire_ms + (timeline.launch_limit_s * 1e3) as u64;
        for ms in 0..end_ms {
            let t = ms * MS;
            if ms % 10 == 0 {
                vl.handle(t, &crate::protocol::permit::permit_frame(true, (ms / 10) as u8));
            }
            if ms == charge_ms {
                let m = cfg.launcher.uav_mass_kg;
                vl.handle(
                    t,
                    &FireCommand::charge(cfg.launcher.cylinder.inflation_pressure_pa, m).to_frame(),
                );
            }
            if ms == fire_ms {
                vl.handle(t, &FireCommand::fire().to_frame());
            }
            vl.tick(t, &mut out);
            out.clear();
            if let Some(r) = vl.releases().first() {
                return r.launch_velocity_mps;
            }
        }
        f64::NAN
    };
    let v0 = launch(None);
    let v = launch(family.fault(magnitude, timeline));
    1.0 - v / v0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flag(kind: FlagKind, cause: &str) -> Flag {
        Flag {
            trial: 1,
            kind,
            severity: Severity::Warn,
            t_ns: 0,
            since_release_s: 0.0,
            detail: String::new(),
            cause: cause.into(),
            deviation: None,
            statistic: None,
            threshold: None,
        }
    }

    #[test]
    fn a_flag_names_the_first_cause_its_text_gives() {
        let c = |k, t| cause_of(&flag(k, t));
        assert_eq!(c(FlagKind::LeakArmed, ""), Some(Cause::Leak));
        assert_eq!(c(FlagKind::SensorStuck, ""), Some(Cause::EncoderFault));
        assert_eq!(
            c(
                FlagKind::Mechanical,
                "mechanical: slower than the pressure-fed twin (friction, cable slip or binding)"
            ),
            Some(Cause::Friction)
        );
        assert_eq!(
            c(FlagKind::Pressure, "air side: cylinder pressure below the twin's at this position (leak, valve or low charge; or the drive cable slipping, so the piston travels further than the wedge says)"),
            Some(Cause::Leak)
        );
        assert_eq!(
            c(
                FlagKind::Pressure,
                "pressure sensor bias (it read +2000 Pa at rest before the charge)"
            ),
            Some(Cause::PressureBias)
        );
        assert_eq!(c(FlagKind::Velocity, "motion differs from the twin"), None);
    }

    #[test]
    fn a_stale_sensor_inside_the_launchers_own_stall_is_excused_and_one_outside_is_not() {
        let stalls = [LauncherStall {
            from_ns: 100_000_000,
            to_ns: 140_000_000,
        }];
        let at = |t_ns, kind| Flag { t_ns, ..flag(kind, "") };
        // Inside the stall, and within the bench's notice after its end: excused.
        for t in [100_000_000, 139_000_000, 141_000_000] {
            let o = read_outcome(0, true, &[at(t, FlagKind::SensorStale)], &stalls, None, None);
            assert!(!o.sensor_flag && o.excused_sensor_flag, "{t}");
            assert!(!o.detected, "a stream flag is not a deviation");
        }
        // After the notice, or before the stall: the bench's own, counted.
        for t in [150_000_000, 90_000_000] {
            let o = read_outcome(0, true, &[at(t, FlagKind::SensorStale)], &stalls, None, None);
            assert!(o.sensor_flag && !o.excused_sensor_flag, "{t}");
        }
        // A stuck sensor is a fault whatever the launcher's loop did.
        let o = read_outcome(0, true, &[at(120_000_000, FlagKind::SensorStuck)], &stalls, None, None);
        assert!(o.sensor_flag && !o.excused_sensor_flag);
        // A deviation is said with its phase.
        let mut leak = at(50_000_000, FlagKind::LeakArmed);
        leak.since_release_s = f64::NAN;
        leak.detail = "decays".into();
        let o = read_outcome(0, true, &[leak], &stalls, None, None);
        assert!(o.detected);
        assert_eq!(
            o.first_deviation.as_deref(),
            Some("leak_armed before the release: decays")
        );
    }
    #[test]
    fn the_deficit_grows_with_the_fault_and_is_zero_for_sensors() {
        let cfg = crate::config::reference();
        let t = Timeline::default();
        let d = |f, m| velocity_deficit(&cfg, f, m, &t);
        assert_eq!(d(FaultFamily::PressureBias, 5000.0), 0.0);
        assert!(d(FaultFamily::Efficiency, 1.0).abs() < 1e-12);
        let (a, b) = (d(FaultFamily::Efficiency, 0.99), d(FaultFamily::Efficiency, 0.9));
        assert!(0.0 < a && a < b && b < 0.2, "{a} {b}");
        assert!(d(FaultFamily::Friction, 150.0) > 0.005);
        assert!(d(FaultFamily::Leak, 0.1) > 0.0);
    }
}
