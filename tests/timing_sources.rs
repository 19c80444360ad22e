//! A counterless launcher (Kestrel's map: its encoder has no rolling counter) under the timing
//! of real interfaces and machines, in lock step: a USB adapter's 1 ms batches stamped on
//! arrival, and the emulated machine's bursts (the sender's loop stalls 2–60 ms, then sends its
//! backlog at once). Judged in at least 9 of 10 firings within 1 % of the plant's launch
//! velocity.

mod common;

use launchbench::bench::TrialSummary;
use launchbench::config::BenchConfig;
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::{emulator_bursts, Lockstep, UsbAdapter};
use launchbench::protocol::map::Role;

const MS: u64 = 1_000_000;

fn kestrel() -> BenchConfig {
    launchbench::shell::files::load_config(&common::repo("bench-configs/kestrel/kestrel.toml"), &[]).unwrap()
}

/// One firing at 0.6 s with `setup` applied to the session: its trial and the plant's launch
/// velocity.
fn fire(cfg: &BenchConfig, seed: u64, setup: &dyn Fn(&mut Lockstep, u64)) -> (Option<TrialSummary>, f64) {
    let opts = LauncherOptions {
        auto_fire_s: Some(0.6),
        seed,
        ..Default::default()
    };
    let mut s = Lockstep::new(cfg, opts);
    setup(&mut s, seed);
    s.run_until(2_500 * MS);
    let truth = s
        .launcher
        .releases()
        .first()
        .map_or(f64::NAN, |r| r.launch_velocity_mps);
    (s.bench.trials().first().cloned(), truth)
}

/// Ten firings under `setup`: how many are judged within 1 % of the plant (and, said, how many
/// of those have their error within two of their printed standard uncertainties). A firing
/// judged but more than 1 % off fails the test: a wrong figure printed with confidence is
/// worse than a trial not judged.
fn ten(name: &str, setup: &dyn Fn(&mut Lockstep, u64)) -> usize {
    let cfg = kestrel();
    let (mut good, mut covered) = (0, 0);
    let mut wrong = Vec::new();
    for seed in 1..=10u64 {
        let (t, truth) = fire(&cfg, seed, setup);
        let t = t.expect("a trial");
        let err = t.launch_velocity_mps - truth;
        eprintln!(
            "{name} {seed}: measured {} (plant {truth:.3} m/s, error {err:+.4}), verdict {:?}, flags {:?}",
            t.show_launch_velocity(),
            t.verdict,
            t.flags.iter().map(|f| (f.kind, f.detail.clone())).collect::<Vec<_>>()
        );
        if t.not_judged().is_none() && (err / truth).abs() < 0.01 {
            good += 1;
            covered += (err.abs() <= 2.0 * t.launch_velocity_u_mps) as usize;
        } else if t.not_judged().is_none() {
            wrong.push((seed, t.show_launch_velocity(), truth));
        }
    }
    assert!(
        wrong.is_empty(),
        "{name}: judged more than 1 % off the plant: {wrong:?}"
    );
    eprintln!("{name}: {good} of 10 judged within 1 %, {covered} of them within 2 u of the plant");
    good
}

#[test]
fn a_counterless_launcher_behind_a_usb_adapter_is_judged() {
    let good = ten("usb", &|s, seed| s.delivery = Some(UsbAdapter::new(seed).delivery()));
    assert!(good >= 9, "judged within 1 % in {good} of 10");
}

#[test]
fn a_counterless_launcher_on_the_emulators_bursts_is_judged() {
    let good = ten("bursts", &|s, seed| {
        // About the VM's rate (a campaign of 40 firings saw 1 356 stalls of 2 ms or more, a
        // few a second): 3 in the 0.7 s around each firing, one of them likely in its launch.
        s.launcher_stalls = emulator_bursts(seed, 3, 300 * MS, 1_000 * MS, 2, 60);
    });
    assert!(good >= 9, "judged within 1 % in {good} of 10");
}

/// What made a whole live firing "not judged" before: the pressure (an 8-bit counter at 5 ms)
/// silent for 1.75 s while armed, its counter wrapped, its next sample's time ambiguous by a
/// whole counter cycle (1.28 s) 50 ms before the release. The charged pressure did not change
/// over it: the ambiguity costs nothing, and the trial is judged.
#[test]
fn an_ambiguous_time_of_the_charged_pressure_before_the_release_costs_nothing() {
    let cfg = kestrel();
    let opts = LauncherOptions {
        auto_fire_s: Some(2.5),
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    let pressure = cfg.bus.message_of(Role::Pressure).unwrap().id;
    s.bus = Some(Box::new(move |t, frames| {
        if (700 * MS..2_450 * MS).contains(&t) {
            frames.retain(|f| f.id != pressure);
        }
    }));
    s.run_until(4_000 * MS);
    assert_eq!(s.bench.trials().len(), 1);
    let t = &s.bench.trials()[0];
    let truth = s.launcher.releases()[0].launch_velocity_mps;
    eprintln!(
        "charged pressure ambiguous before release: {}, inflation {}, plant {truth:.3} m/s; {} unresolved",
        t.show_launch_velocity(),
        t.show_inflation_pressure(),
        s.bench.counts().unresolved
    );
    assert!(
        s.bench.counts().unresolved > 0,
        "the pressure's sample time was ambiguous"
    );
    assert_eq!(t.not_judged(), None);
    assert!((t.launch_velocity_mps - truth).abs() / truth < 0.01);
}
