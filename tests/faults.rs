//! Each fault class of the virtual launcher is flagged with the right flag and cause, within a
//! stated latency. The launcher and the bench run in lock step on simulated time (the same pure
//! cores as the live run), so these tests are exact and independent of machine load.

use launchbench::bench::monitor::Severity;
use launchbench::bench::{EventKind, Flag, FlagKind, Record, TrialSummary, Verdict};
use launchbench::config;
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;

const MS: u64 = 1_000_000;

/// Auto-fire at 0.6 s with the given faults; returns the trial and the session.
fn trial(faults: &[&str]) -> (TrialSummary, Lockstep) {
    let cfg = config::reference();
    let opts = LauncherOptions {
        auto_fire_s: Some(0.6),
        faults: faults.iter().map(|f| f.parse().unwrap()).collect(),
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    s.run_until(2_500 * MS);
    assert_eq!(s.bench.trials().len(), 1, "one trial detected");
    (s.bench.trials()[0].clone(), s)
}

fn first(t: &TrialSummary, kind: FlagKind) -> &Flag {
    t.flags
        .iter()
        .find(|f| f.kind == kind)
        .unwrap_or_else(|| panic!("no {kind} flag in {:#?}", t.flags))
}

#[test]
fn nominal_firing_raises_no_flag_and_matches_the_twin() {
    let (t, s) = trial(&[]);
    assert!(t.flags.is_empty(), "{:#?}", t.flags);
    assert_eq!(t.verdict, Verdict::Ok);
    let truth = s.launcher.releases()[0].launch_velocity_mps;
    assert!(
        (t.launch_velocity_mps - truth).abs() / truth < 0.01,
        "measured {} vs plant {truth}",
        t.launch_velocity_mps
    );
    assert!(
        (t.launch_velocity_mps - t.twin_launch_velocity_mps).abs() / t.twin_launch_velocity_mps < 0.01,
        "measured {} vs twin {}",
        t.launch_velocity_mps,
        t.twin_launch_velocity_mps
    );
    assert!(s.bench.permit());
    let c = s.bench.counts();
    assert_eq!((c.lost_frames, c.unknown_id, c.wrong_length), (0, 0, 0));
}

#[test]
fn leak_is_an_air_side_pressure_flag_within_20_ms() {
    let (t, _) = trial(&["leak:rate=1.5,start=0.6"]);
    let f = first(&t, FlagKind::Pressure);
    let d = f.deviation.as_ref().unwrap();
    assert!(d.residual < 0.0 && f.cause.starts_with("air side"), "{f:#?}");
    assert!(
        d.raised_t_ns - d.t_ns <= 20 * MS,
        "raised {} ms after leaving the tube",
        (d.raised_t_ns - d.t_ns) / MS
    );
    assert!(
        t.flags.iter().all(|f| f.kind != FlagKind::Mechanical),
        "the pressure-fed twin explains the motion: {:#?}",
        t.flags
    );
}

#[test]
fn friction_is_a_mechanical_flag() {
    let (t, _) = trial(&["friction:n=600,start=0.6"]);
    let f = first(&t, FlagKind::Mechanical);
    assert!(
        f.cause.starts_with("mechanical") && f.deviation.as_ref().unwrap().residual < 0.0,
        "{f:#?}"
    );
    assert!(t.flags.iter().all(|f| f.kind != FlagKind::Pressure), "{:#?}", t.flags);
}

#[test]
fn lower_piston_efficiency_is_mechanical() {
    let (t, _) = trial(&["efficiency:factor=0.8,start=0.6"]);
    let f = first(&t, FlagKind::Mechanical);
    assert!(f.cause.starts_with("mechanical"), "{f:#?}");
}

#[test]
fn drive_cable_slip_shows_as_pressure_below_the_twin_for_the_position() {
    // A slipping drive cable lets the piston travel further than the wedge says: the pressure at
    // a given slider position is lower, and the motion follows that pressure.
    let (t, _) = trial(&["cable-slip:rate=0.6,start=0.6"]);
    let f = first(&t, FlagKind::Pressure);
    assert!(
        f.deviation.as_ref().unwrap().residual < 0.0 && f.cause.contains("cable slipping"),
        "{f:#?}"
    );
}

#[test]
fn pressure_sensor_bias_reads_above_the_twin() {
    // From just after release: a bias present before it would be taken into the inflation pressure.
    let (t, _) = trial(&["pressure-bias:pa=60000,start=0.65"]);
    let f = first(&t, FlagKind::Pressure);
    assert!(
        f.deviation.as_ref().unwrap().residual > 0.0 && f.cause.contains("above"),
        "{f:#?}"
    );
}

#[test]
fn encoder_dropout_is_a_sensor_timeout_within_3_periods() {
    for (which, name) in [("upper", "upper"), ("lower", "lower")] {
        let (t, _) = trial(&[&format!("encoder-dropout:which={which},start=0.7,end=0.75")]);
        let f = first(&t, FlagKind::SensorStale);
        assert!(f.cause.contains(name), "{f:#?}");
        // Last frame at 0.699 s (the one due at 0.700 s is the first missing); silent for more
        // than 3 periods: flagged at the first 1 ms tick past 3 ms.
        let silent = f.t_ns - 699 * MS;
        assert!(
            silent > 3 * MS && silent <= 4 * MS,
            "flagged {} ms after the last frame",
            silent as f64 / 1e6
        );
    }
}

#[test]
fn stuck_upper_encoder_is_flagged_as_stuck() {
    let (t, _) = trial(&["encoder-stuck:which=upper,start=0.7,end=0.75"]);
    let f = first(&t, FlagKind::SensorStuck);
    assert!(f.cause.contains("stuck"));
}

#[test]
fn counter_skips_are_counted() {
    let (_, s) = trial(&["counter-skip:every=100"]);
    assert!(s.bench.counts().lost_frames > 10);
    // The pressure sensor skips too, and is dated by its counter like the encoders.
    assert!(s.bench.counts().pressure_frames_lost > 10, "{:?}", s.bench.counts());
    assert!(s.records.iter().any(|r| matches!(
        r,
        Record::Event {
            kind: EventKind::CounterGap,
            ..
        }
    )));
}

#[test]
fn an_abort_withdraws_the_permit_within_one_permit_period() {
    let (t, s) = trial(&["friction:n=3000,start=0.6"]);
    assert_eq!(t.verdict, Verdict::Abort);
    let abort = t.flags.iter().find(|f| f.severity == Severity::Abort).unwrap();
    let raised = abort.deviation.as_ref().unwrap().raised_t_ns;
    // The first permit frame sent at or after the abort says inhibit, and comes within 10 ms.
    let next_permit = s
        .records
        .iter()
        .filter_map(|r| if let Record::Sent(f) = r { Some(f) } else { None })
        .find(|f| f.frame.id == 0x201 && f.t_ns >= raised)
        .unwrap();
    assert_eq!(next_permit.frame.data[0] & 1, 0, "permit withdrawn");
    assert!(next_permit.t_ns - raised <= 10 * MS);
}

#[test]
fn malformed_traffic_at_1000_per_second_loses_no_valid_frame() {
    let faults = ["wrong-length:rate=400", "unknown-id:rate=400", "error-frames:rate=200"];
    let (t, s) = trial(&faults);
    let c = s.bench.counts();
    assert!(
        c.wrong_length >= 900 && c.unknown_id >= 900 && c.error_frames >= 450,
        "{c:?}"
    );
    assert_eq!(c.lost_frames, 0, "no valid frame lost");
    assert_eq!(c.frames, s.launcher_frames, "every frame counted");
    assert!(t.flags.iter().all(|f| f.deviation.is_none()), "{:#?}", t.flags);
    assert_eq!(t.verdict, Verdict::Ok);
}

#[test]
fn a_stalled_launcher_delivering_its_backlog_in_bursts_is_not_a_deviation() {
    // The vcan VM's pattern: the sender's loop does not run for 10–30 ms, then sends what it
    // owes within one tick. Its samples carry their counters; their timestamps are the burst's.
    let cfg = config::reference();
    let opts = LauncherOptions {
        auto_fire_s: Some(0.6),
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    // Fired at 0.6 s, the UAV leaves at 0.82 s: stalls early, mid-stroke and over the release.
    s.launcher_stalls = vec![
        (615 * MS, 630 * MS),
        (660 * MS, 690 * MS),
        (720 * MS, 750 * MS),
        (805 * MS, 835 * MS),
    ];
    s.run_until(2_500 * MS);
    assert_eq!(s.bench.trials().len(), 1, "one trial detected");
    let t = &s.bench.trials()[0];
    let truth = s.launcher.releases()[0].launch_velocity_mps;
    let r = &s.launcher.releases()[0];
    let plant_time_s = (r.t_ns - r.fire_t_ns) as f64 * 1e-9;
    eprintln!(
        "stalled launcher: measured {:.3} m/s, plant {truth:.3}, twin {:.3}; launch time {:.4} s, plant {:.4} s; largest residuals {:?}; flags {:?}",
        t.launch_velocity_mps,
        t.twin_launch_velocity_mps,
        t.launch_time_s,
        plant_time_s,
        t.largest_residuals,
        t.flags.iter().map(|f| f.kind).collect::<Vec<_>>()
    );
    // The bench hears the silences (the sensors really were silent on the bus), nothing else.
    assert!(
        t.flags.iter().any(|f| f.kind == FlagKind::SensorStale),
        "{:#?}",
        t.flags
    );
    assert!(
        t.flags.iter().all(|f| f.kind == FlagKind::SensorStale),
        "{:#?}",
        t.flags
    );
    assert!(
        (t.launch_velocity_mps - truth).abs() / truth < 0.01,
        "measured {} vs plant {truth}",
        t.launch_velocity_mps
    );
    // Judged on the samples' own times: the peak velocity of the stall over the release is
    // not dated at the burst (arrival times gave 0.235 s; without stalls it is 0.215 s).
    assert!(
        (t.launch_time_s - plant_time_s).abs() < 0.005,
        "launch time {} s vs plant {plant_time_s} s",
        t.launch_time_s
    );
    // The pressure-fed twin, given the backlog's pressure at its own sample times, follows.
    // (Dated by arrival, the 30 ms stalls gave it 0.48 m/s; the run without stalls, 0.09 m/s.)
    assert!(t.largest_residuals.mechanical_mps < 0.25, "{:?}", t.largest_residuals);
    assert_eq!(s.bench.counts().lost_frames, 0);
}
