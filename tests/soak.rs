//! A soak in lock step (simulated time, deterministic): hundreds of firings of the virtual
//! launcher with random stalls of its loop (up to 100 ms, over the release too), the bursts they
//! make, and a bus that drops, duplicates, reorders and holds back frames and has outages. The
//! invariant that matters: every trial either reports a launch velocity within 1 % of the
//! launcher's own or is marked invalid with a reason; never a wrong figure with confidence. No
//! panic; the verdict is Ok only when nothing was flagged.

use launchbench::bench::settings::ReleaseDetection;
use launchbench::bench::{FlagKind, TrialSummary, Verdict};
use launchbench::can::Frame;
use launchbench::config;
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;
use launchbench::protocol::{FireCommand, LauncherState};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

const MS: u64 = 1_000_000;

/// xorshift64: deterministic, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

/// What the bus does during one firing.
#[derive(Default, Clone, Copy, Debug)]
struct BusFaults {
    drop: f64,
    duplicate: f64,
    /// Swap a frame with the next in the same delivery.
    swap: f64,
    /// Hold a frame back to the next millisecond (behind the next frames of its sensor).
    hold: f64,
    /// All frames lost in [from, to).
    outage: Option<(u64, u64)>,
}

struct Bus {
    rng: Rng,
    faults: BusFaults,
    held: Vec<Frame>,
}

impl Bus {
    fn deliver(&mut self, t: u64, frames: &mut Vec<Frame>) {
        let mut out: Vec<Frame> = Vec::with_capacity(frames.len() + self.held.len());
        let held = std::mem::take(&mut self.held);
        let f = self.faults;
        for fr in frames.drain(..) {
            if f.outage.is_some_and(|(a, b)| a <= t && t < b) || self.rng.chance(f.drop) {
                continue;
            }
            if self.rng.chance(f.hold) {
                self.held.push(fr);
                continue;
            }
            out.push(fr);
            if self.rng.chance(f.duplicate) {
                out.push(fr);
            }
        }
        // Held frames come after this millisecond's own.
        out.extend(held);
        for i in 1..out.len() {
            if self.rng.chance(f.swap) {
                out.swap(i - 1, i);
            }
        }
        *frames = out;
    }
}

#[derive(Default, Debug)]
struct Tally {
    firings: usize,
    trials: usize,
    valid: usize,
    invalid: BTreeMap<String, usize>,
    missed: usize,
    max_error_rel: f64,
    /// Firings with good data, or with only a stall whose whole backlog is delivered, and how
    /// many of them were marked invalid (none may be).
    nominal_firings: usize,
    nominal_invalid: usize,
}

/// The reason's kind, for the tally: its text up to the first number or colon-separated detail.
fn reason_kind(why: &str) -> String {
    let why = why.strip_prefix("before the release: ").unwrap_or(why);
    if let Some(rest) = why.split(": sample time not resolved: ").nth(1) {
        return format!("unresolved: {}", rest.split(';').next().unwrap_or(rest));
    }
    why.split(|c: char| c.is_ascii_digit() || c == '+' || c == '-')
        .next()
        .unwrap_or(why)
        .trim()
        .to_string()
}

fn check_trial(t: &TrialSummary, truth: Option<f64>, tally: &mut Tally, firing: usize) {
    tally.trials += 1;
    if t.verdict == Verdict::Ok {
        assert!(
            t.flags.is_empty(),
            "firing {firing}: verdict Ok with flags {:#?}",
            t.flags
        );
    }
    match t.not_judged() {
        Some(why) => {
            assert_eq!(t.verdict, Verdict::Invalid, "firing {firing}: {t:#?}");
            assert!(!why.is_empty());
            assert!(
                t.launch_velocity_mps.is_nan(),
                "firing {firing}: an invalid trial shows a figure"
            );
            assert!(
                t.flags.iter().any(|f| f.kind == FlagKind::MeasurementInvalid),
                "firing {firing}: invalid without its flag"
            );
            *tally.invalid.entry(reason_kind(why)).or_default() += 1;
        }
        None => {
            assert_ne!(t.verdict, Verdict::Invalid);
            let truth = truth.unwrap_or_else(|| panic!("firing {firing}: a valid trial with no firing: {t:#?}"));
            let err = (t.launch_velocity_mps - truth).abs() / truth;
            assert!(
                err < 0.01,
                "firing {firing}: measured {} m/s vs the launcher's {truth} m/s ({:.2} %), not marked invalid: {:#?}",
                t.launch_velocity_mps,
                err * 100.0,
                t.flags
            );
            tally.valid += 1;
            tally.max_error_rel = tally.max_error_rel.max(err);
        }
    }
}

#[test]
fn hundreds_of_firings_through_stalls_bursts_and_a_bad_bus_never_report_a_wrong_figure() {
    soak(ReleaseDetection::State, 500);
}

/// The same with the release detected by motion (the state frame may come late or not at all).
#[test]
fn released_by_motion_the_same_holds() {
    soak(ReleaseDetection::Motion, 200);
}

fn soak(release: ReleaseDetection, default_firings: usize) {
    let firings: usize = std::env::var("SOAK_FIRINGS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default_firings);
    // Another seed for a longer hunt: SOAK_SEED=n SOAK_FIRINGS=n cargo test --test soak.
    let seed: u64 = std::env::var("SOAK_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let mut cfg = config::reference();
    cfg.bench.release_detection = release;
    let opts = LauncherOptions {
        charge_time_s: 0.15,
        stopped_hold_s: 0.25,
        seed: 7 + seed,
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    let bus = Rc::new(RefCell::new(Bus {
        rng: Rng(0x005e_ed0f_50a4 ^ seed.wrapping_mul(0x9e37_79b9)),
        faults: BusFaults::default(),
        held: Vec::new(),
    }));
    let b = bus.clone();
    s.bus = Some(Box::new(move |t, frames| b.borrow_mut().deliver(t, frames)));
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ seed.wrapping_mul(0x2545_f491));
    let mut tally = Tally::default();
    let target_pa = cfg.launcher.cylinder.inflation_pressure_pa;
    s.run_until(300 * MS);
    for k in 0..firings {
        // A clean bus while charging: the faults are for the firing.
        bus.borrow_mut().faults = BusFaults::default();
        s.command(FireCommand::charge(target_pa, 0.0).to_frame());
        let charge_from = s.t_ns();
        while s.launcher.state() != LauncherState::Armed && s.t_ns() < charge_from + 2_000 * MS {
            s.run_until(s.t_ns() + 10 * MS);
        }
        assert_eq!(s.launcher.state(), LauncherState::Armed, "firing {k}: not armed");
        s.run_until(s.t_ns() + 100 * MS);
        let fire = s.t_ns();
        // One firing in four is nominal, one in four has only one stall of its launcher (up to
        // 100 ms, anywhere from before the firing to after the release) whose whole backlog
        // arrives in a burst: both must stay valid and within 1 %.
        let nominal = k % 4 == 0;
        let stall_only = k % 4 == 1;
        if stall_only {
            let from = fire - 50 * MS + rng.below(350) * MS;
            s.launcher_stalls.push((from, from + (1 + rng.below(100)) * MS));
        } else if !nominal {
            for _ in 0..rng.below(4) {
                let from = fire - 50 * MS + rng.below(350) * MS;
                s.launcher_stalls.push((from, from + (1 + rng.below(100)) * MS));
            }
            let mut f = BusFaults::default();
            if rng.chance(0.5) {
                f.drop = rng.uniform() * 0.05;
            }
            if rng.chance(0.3) {
                f.duplicate = rng.uniform() * 0.05;
            }
            if rng.chance(0.3) {
                f.swap = rng.uniform() * 0.02;
            }
            if rng.chance(0.3) {
                f.hold = rng.uniform() * 0.02;
            }
            if rng.chance(0.25) {
                let from = fire - 50 * MS + rng.below(350) * MS;
                f.outage = Some((from, from + (1 + rng.below(80)) * MS));
            }
            bus.borrow_mut().faults = f;
        }
        let releases_before = s.launcher.releases().len();
        let trials_before = s.bench.trials().len();
        s.command(FireCommand::fire().to_frame());
        s.run_until(fire + 700 * MS);
        let faults = bus.borrow().faults;
        bus.borrow_mut().faults = BusFaults::default();
        while s.launcher.state() != LauncherState::Idle && s.t_ns() < fire + 3_000 * MS {
            s.run_until(s.t_ns() + 10 * MS);
        }
        s.run_until(s.t_ns() + 50 * MS);
        tally.firings += 1;
        let release = s.launcher.releases().get(releases_before).copied();
        assert!(release.is_some(), "firing {k}: the launcher did not fire");
        let new: Vec<TrialSummary> = s.bench.trials()[trials_before..].to_vec();
        if new.is_empty() {
            tally.missed += 1;
        }
        if nominal || stall_only {
            tally.nominal_firings += 1;
        }
        if std::env::var("SOAK_DEBUG").ok().and_then(|v| v.parse::<usize>().ok()) == Some(k) {
            eprintln!("firing {k} at {fire}: stalls {:?}, bus {:?}", s.launcher_stalls, faults);
            for r in &s.records {
                match r {
                    launchbench::bench::Record::Event { t_ns, kind, detail } => {
                        eprintln!("{:.4} {kind:?} {detail}", (*t_ns as f64 - fire as f64) * 1e-9)
                    }
                    launchbench::bench::Record::Estimate {
                        t_ns,
                        slider: launchbench::bench::Slider::Upper,
                        estimate,
                    } => {
                        eprintln!(
                            "{:.4} upper {:.4} {:.3} {:.1} (sample {:.4})",
                            (*t_ns as f64 - fire as f64) * 1e-9,
                            estimate.x_m,
                            estimate.v_mps,
                            estimate.a_mps2,
                            (estimate.t_ns as f64 - fire as f64) * 1e-9
                        )
                    }
                    _ => {}
                }
            }
        }
        for t in &new {
            let truth = release
                .filter(|r| t.release_t_ns + 100 * MS >= r.fire_t_ns && t.release_t_ns <= r.t_ns)
                .map(|r| r.launch_velocity_mps);
            if (nominal || stall_only) && t.not_judged().is_some() {
                eprintln!("firing {k} ({:?}): {:?}", s.launcher_stalls, t.not_judged());
                tally.nominal_invalid += 1;
            }
            check_trial(t, truth, &mut tally, k);
        }
        s.launcher_stalls.clear();
        // Keep the session's memory bounded: the records are not what this test is about.
        s.records.clear();
    }
    eprintln!("soak ({release:?}): {tally:#?}");
    assert_eq!(tally.firings, firings);
    assert_eq!(tally.nominal_invalid, 0, "good data marked invalid: {tally:#?}");
    assert!(tally.valid >= firings / 4, "{tally:#?}");
}

/// The aliasing case in lock step: the launcher stalls for 17 to 40 ms mid-stroke or
/// over the release and its backlog arrives in one burst, but without its first frames (the
/// sender dropped them), so the 4-bit counter may have wrapped. Never an impossible velocity:
/// the trial is within 1 % or not judged.
#[test]
fn a_backlog_of_17_to_40_periods_with_frames_lost_is_measured_right_or_not_judged() {
    let cfg = config::reference();
    let (mut valid, mut invalid) = (0, 0);
    for backlog_ms in 17..=40u64 {
        for start_ms in [660u64, 720, 805] {
            for lost in [5u64, 10, 15, 16, 20, 32].into_iter().filter(|&l| l < backlog_ms) {
                let opts = LauncherOptions {
                    auto_fire_s: Some(0.6),
                    ..Default::default()
                };
                let mut s = Lockstep::new(&cfg, opts);
                let end = (start_ms + backlog_ms) * MS;
                s.launcher_stalls = vec![(start_ms * MS, end)];
                s.bus = Some(Box::new(move |t, frames| {
                    if t == end {
                        // The head of each periodic sensor's backlog is lost (not the state).
                        let mut n: BTreeMap<u32, u64> = BTreeMap::new();
                        frames.retain(|f| {
                            let c = n.entry(f.id).or_default();
                            *c += 1;
                            f.id == 0x100 || *c > lost
                        });
                    }
                }));
                s.run_until(2_500 * MS);
                let truth = s.launcher.releases()[0].launch_velocity_mps;
                let trials = s.bench.trials();
                assert_eq!(trials.len(), 1, "backlog {backlog_ms} ms at {start_ms} ms, {lost} lost");
                let t = &trials[0];
                match t.not_judged() {
                    Some(why) => {
                        invalid += 1;
                        if std::env::var("SOAK_DEBUG").is_ok() {
                            eprintln!("backlog {backlog_ms} at {start_ms}, {lost} lost: {why}");
                        }
                    }
                    None => {
                        assert!(
                            (t.launch_velocity_mps - truth).abs() / truth < 0.01,
                            "backlog {backlog_ms} ms at {start_ms} ms, {lost} lost: {} m/s vs {truth} m/s, {:#?}",
                            t.launch_velocity_mps,
                            t.flags
                        );
                        valid += 1;
                    }
                }
            }
        }
    }
    eprintln!("aliasing sweep: {valid} measured within 1 %, {invalid} not judged");
    assert!(invalid > 0 && valid > 0);
}

/// A nominal session's frames, re-timed by `time(i)` for the i-th frame, through a new bench.
fn retimed(time: impl Fn(u64) -> u64) -> Vec<TrialSummary> {
    let cfg = config::reference();
    let opts = LauncherOptions {
        auto_fire_s: Some(0.6),
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    s.run_until(2_500 * MS);
    let mut bench = launchbench::bench::Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
    let (mut records, mut send) = (Vec::new(), Vec::new());
    let frames = s.records.iter().filter_map(|r| match r {
        launchbench::bench::Record::Raw(f) => Some(f.frame),
        _ => None,
    });
    for (i, frame) in frames.enumerate() {
        let t_ns = time(i as u64);
        bench.on_frame(&launchbench::can::TimedFrame { t_ns, frame }, &mut records, &mut send);
        if i % 6 == 0 {
            bench.tick(t_ns, &mut records, &mut send);
        }
    }
    bench.trials().to_vec()
}

#[test]
fn timestamps_that_stand_still_or_go_back_are_not_judged() {
    for (name, trials) in [
        ("all equal", retimed(|_| 5_000_000_000)),
        ("going back", retimed(|i| 10_000_000_000 - i * 200_000)),
    ] {
        assert!(!trials.is_empty(), "{name}: the state frames still start a trial");
        for t in &trials {
            assert_eq!(t.verdict, Verdict::Invalid, "{name}: {t:#?}");
            assert!(t.launch_velocity_mps.is_nan(), "{name}");
            eprintln!("{name}: not judged: {}", t.not_judged().unwrap());
        }
    }
}
