//! A second launcher, Kestrel (`bench-configs/kestrel/`), that differs from the reference in
//! every way a bought launcher does: its own DBC and IDs (one 29-bit), absolute pressure in bar
//! (Motorola, 200 Hz, an 8-bit counter), an encoder in mm at 500 Hz without a counter that counts
//! down, no lower encoder, no ambient sensor, no IMU, its own state enum, no permits. The
//! virtual launcher speaks its map; the bench reads it; no code knows it. Lock step, so exact.

mod common;

use launchbench::bench::{FlagKind, TrialSummary, Verdict};
use launchbench::can::candump;
use launchbench::config::BenchConfig;
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;
use launchbench::protocol::map::Role;
use launchbench::replay;

const MS: u64 = 1_000_000;

fn kestrel() -> BenchConfig {
    launchbench::shell::files::load_config(&common::repo("bench-configs/kestrel/kestrel.toml"), &[]).unwrap()
}

/// Kestrel's CAN FD bus: the same config with its FD DBC (the encoder in a 16-byte FD frame).
fn kestrel_fd() -> BenchConfig {
    let set: Vec<launchbench::config::Override> = ["bus.dbc=kestrel-fd.dbc", "bus.fd=true"]
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
    launchbench::shell::files::load_config(&common::repo("bench-configs/kestrel/kestrel.toml"), &set).unwrap()
}

fn fire(cfg: &BenchConfig, faults: &[&str]) -> (TrialSummary, Lockstep) {
    let opts = LauncherOptions {
        auto_fire_s: Some(0.6),
        faults: faults.iter().map(|f| f.parse().unwrap()).collect(),
        ..Default::default()
    };
    let mut s = Lockstep::new(cfg, opts);
    s.run_until(2_500 * MS);
    assert_eq!(s.bench.trials().len(), 1, "one trial: {:#?}", s.bench.trials());
    (s.bench.trials()[0].clone(), s)
}

/// The frames on the bus of a lock-step session, as the bench received them.
fn raw_frames(s: &Lockstep) -> Vec<launchbench::can::TimedFrame> {
    s.records
        .iter()
        .filter_map(|r| match r {
            launchbench::bench::Record::Raw(tf) => Some(*tf),
            _ => None,
        })
        .collect()
}

#[test]
fn kestrels_map_is_what_its_config_says() {
    let cfg = kestrel();
    let bus = &cfg.bus;
    let enc = bus.message_of(Role::UpperPosition).unwrap();
    assert_eq!((enc.id, enc.extended), (0x18FF_1020, true));
    let b = bus.binding(Role::UpperPosition).unwrap();
    assert_eq!((b.counter, b.period_ns, b.invert), (None, Some(2 * MS), true));
    let p = bus.binding(Role::Pressure).unwrap();
    assert_eq!(
        (p.absolute, p.counter.map(|c| c.modulus), p.period_ns),
        (true, Some(256), Some(5 * MS))
    );
    for r in [Role::LowerPosition, Role::AmbientPressure, Role::UavAcceleration] {
        assert!(bus.binding(r).is_none(), "{r:?}");
    }
    assert!(!bus.outputs.permit);
}

#[test]
fn a_nominal_kestrel_firing_matches_the_twin_and_flags_nothing() {
    let cfg = kestrel();
    let (t, s) = fire(&cfg, &[]);
    assert!(t.flags.is_empty(), "{:#?}", t.flags);
    assert_eq!(t.verdict, Verdict::Ok);
    let truth = s.launcher.releases()[0].launch_velocity_mps;
    let v = t.launch_velocity_mps;
    eprintln!(
        "kestrel nominal: measured {v:.3} m/s, plant {truth:.3}, twin {:.3}; inflation {:.0} Pa; frames {:?}",
        t.twin_launch_velocity_mps,
        t.inflation_pressure_pa,
        s.launcher.frames_sent()
    );
    assert!((v - truth).abs() / truth < 0.01, "measured {v} vs plant {truth}");
    assert!(
        (v - t.twin_launch_velocity_mps).abs() / t.twin_launch_velocity_mps < 0.01,
        "measured {v} vs twin {}",
        t.twin_launch_velocity_mps
    );
    // Gauge, from the absolute sensor less the config's atmosphere.
    assert!(
        (t.inflation_pressure_pa - 531_000.0).abs() < 2_000.0,
        "{}",
        t.inflation_pressure_pa
    );
    let c = s.bench.counts();
    assert_eq!(
        (c.lost_frames, c.unknown_id, c.wrong_length, c.unresolved),
        (0, 0, 0, 0)
    );
    // It speaks Kestrel: no frame of the built-in contract's sensors went out.
    for (id, _) in s.launcher.frames_sent() {
        assert!([0x18FF_1020, 0x321, 0x3A0].contains(&id), "0x{id:X}");
    }
}

#[test]
fn a_kestrel_leak_is_flagged() {
    let (t, _) = fire(&kestrel(), &["leak:rate=1.5,start=0.6"]);
    assert!(t.flags.iter().any(|f| f.kind == FlagKind::Pressure), "{:#?}", t.flags);
    assert_ne!(t.verdict, Verdict::Ok);
}

#[test]
fn a_kestrel_candump_log_replays_to_the_same_trial() {
    let cfg = kestrel();
    let (t, s) = fire(&cfg, &[]);
    // The bus as `candump -L` would have written it, read back as a log.
    let raws = raw_frames(&s);
    assert!(
        raws.iter().any(|tf| tf.frame.extended),
        "the 29-bit encoder is on the bus"
    );
    let log = common::scratch("kestrel").join("kestrel.log");
    {
        let mut w = candump::LogWriter::new(std::fs::File::create(&log).unwrap(), "vcan0");
        for tf in &raws {
            w.write(tf).unwrap();
        }
        w.flush().unwrap();
    }
    let session = launchbench::shell::reader::read(&log).unwrap();
    assert_eq!(session.format, "candump");
    let out = replay::replay(&session, cfg);
    assert_eq!(out.trials.len(), 1);
    let r = &out.trials[0];
    assert!(
        (r.launch_velocity_mps - t.launch_velocity_mps).abs() < 0.05,
        "{} vs {}",
        r.launch_velocity_mps,
        t.launch_velocity_mps
    );
    assert_eq!(r.verdict, t.verdict);
}

#[test]
fn kestrel_on_can_fd_fires_the_same_and_a_classic_bus_is_refused_its_fd_dbc() {
    let cfg = kestrel_fd();
    assert!(cfg.bus.fd);
    let (t, s) = fire(&cfg, &[]);
    assert!(t.flags.is_empty(), "{:#?}", t.flags);
    let truth = s.launcher.releases()[0].launch_velocity_mps;
    assert!((t.launch_velocity_mps - truth).abs() / truth < 0.01);
    let fd: Vec<_> = raw_frames(&s).into_iter().map(|tf| tf.frame).filter(|f| f.fd).collect();
    assert!(
        !fd.is_empty() && fd.iter().all(|f| f.extended && f.len == 16),
        "{:?}",
        fd.first()
    );
    // The FD DBC on a bus said to be classic: a config error naming bus.fd.
    let set: Vec<launchbench::config::Override> =
        ["bus.dbc=kestrel-fd.dbc"].iter().map(|s| s.parse().unwrap()).collect();
    let e =
        launchbench::shell::files::load_config(&common::repo("bench-configs/kestrel/kestrel.toml"), &set).unwrap_err();
    assert_eq!(e.field(), Some("bus.fd"), "{e}");
}

#[test]
fn survey_finds_every_signal_kestrels_map_names_present_and_plausible() {
    let cfg = kestrel();
    let (_, s) = fire(&cfg, &[]);
    let frames = raw_frames(&s);
    let mapped = launchbench::survey::check_map(&frames, &cfg.bus, cfg.launcher.cylinder.atmospheric_pressure_pa);
    assert_eq!(mapped.len(), 3, "{mapped:#?}");
    for m in &mapped {
        assert!(m.plausible, "{m:#?}");
    }
    let enc = mapped.iter().find(|m| m.role == "upper_position").unwrap();
    assert!(enc.max_si.unwrap() > 3.0, "the carriage ran the rail: {enc:?}");
    assert!((enc.period_ms.unwrap() - 2.0).abs() < 0.1);
    // The reference's map over Kestrel's bus finds none of its messages: said, not guessed.
    let wrong = launchbench::survey::check_map(&frames, &launchbench::config::reference().bus, 101_325.0);
    assert!(wrong.iter().all(|m| !m.plausible && m.frames == 0), "{wrong:#?}");
}
