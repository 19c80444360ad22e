//! The pre-release checks in lock step (exact): a leak while armed is flagged and the permit
//! withheld, so the virtual launcher does not fire; a pressure bias is flagged at rest before the
//! charge; nominal firings over varied pressures, armed times and seeds raise neither.

mod common;

use launchbench::bench::prerelease::PRE_RELEASE_FALSE_ALARM;
use launchbench::bench::{EventKind, Flag, FlagKind, Record, Verdict};
use launchbench::config::{self, BenchConfig};
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;
use launchbench::protocol::{FireCommand, LauncherState};

const MS: u64 = 1_000_000;
const LEAK_BIT: u16 = 1 << 12;
const BIAS_BIT: u16 = 1 << 13;

fn kestrel() -> BenchConfig {
    launchbench::shell::files::load_config(&common::repo("bench-configs/kestrel/kestrel.toml"), &[]).unwrap()
}

/// A commanded firing: idle until `charge_ms`, charged to `pressure_pa` (0.5 s), a fire command
/// at `fire_ms`, run until `end_ms`.
struct Firing {
    pressure_pa: f64,
    charge_ms: u64,
    fire_ms: u64,
    end_ms: u64,
    seed: u64,
    faults: Vec<&'static str>,
}

fn run(cfg: &BenchConfig, f: &Firing) -> Lockstep {
    let opts = LauncherOptions {
        seed: f.seed,
        faults: f.faults.iter().map(|s| s.parse().unwrap()).collect(),
        ..Default::default()
    };
    let mut s = Lockstep::new(cfg, opts);
    s.run_until(f.charge_ms * MS);
    s.command(FireCommand::charge(f.pressure_pa, cfg.launcher.uav_mass_kg).to_frame());
    s.run_until(f.fire_ms * MS);
    s.command(FireCommand::fire().to_frame());
    s.run_until(f.end_ms * MS);
    s
}

fn flags(s: &Lockstep, kind: FlagKind) -> Vec<&Flag> {
    s.records
        .iter()
        .filter_map(|r| match r {
            Record::Flag(f) if f.kind == kind => Some(&**f),
            _ => None,
        })
        .collect()
}

/// When the bench saw the launcher arm (its state event).
fn armed_at(s: &Lockstep) -> u64 {
    s.records
        .iter()
        .find_map(|r| match r {
            Record::Event {
                t_ns,
                kind: EventKind::State,
                detail,
            } if detail.ends_with("→ Some(Armed)") => Some(*t_ns),
            _ => None,
        })
        .expect("the launcher armed")
}

fn pre_release_events(s: &Lockstep) -> Vec<&str> {
    s.records
        .iter()
        .filter_map(|r| match r {
            Record::Event {
                kind: EventKind::PreReleaseChecks,
                detail,
                ..
            } => Some(detail.as_str()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_leak_while_armed_withholds_the_permit_and_the_launcher_does_not_fire() {
    let cfg = config::reference();
    let s = run(
        &cfg,
        &Firing {
            pressure_pa: cfg.launcher.cylinder.inflation_pressure_pa,
            charge_ms: 300,
            fire_ms: 1_800,
            end_ms: 2_500,
            seed: 1,
            faults: vec!["leak:rate=0.01"],
        },
    );
    let leak = flags(&s, FlagKind::LeakArmed);
    assert_eq!(leak.len(), 1, "one leak flag: {leak:#?}");
    let f = leak[0];
    let armed = armed_at(&s);
    eprintln!(
        "leak flagged {:.0} ms after arming: {}",
        (f.t_ns - armed) as f64 * 1e-6,
        f.detail
    );
    assert!(
        f.t_ns > armed && f.t_ns < 1_800 * MS,
        "while armed, before the fire command"
    );
    assert!(
        f.detail.contains("Pa/s") && f.detail.contains("threshold"),
        "{}",
        f.detail
    );
    assert!(f.cause.starts_with("air side"), "{}", f.cause);
    // The withholding is immediate (an inhibit frame) and lasts while it stays armed.
    let withdrawn = s.records.iter().any(|r| {
        matches!(r, Record::Event { t_ns, kind: EventKind::PermitWithdrawn, detail } if *t_ns == f.t_ns && detail.starts_with("leak while armed"))
    });
    assert!(withdrawn, "the permit withdrawn when the leak is flagged");
    let statuses_after: Vec<(bool, u16, Verdict)> = s
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Status {
                t_ns,
                permit,
                flags,
                verdict,
            } if *t_ns > f.t_ns => Some((*permit, *flags, *verdict)),
            _ => None,
        })
        .collect();
    assert!(statuses_after.len() > 50);
    assert!(
        statuses_after
            .iter()
            .all(|&(p, bits, v)| !p && bits & LEAK_BIT != 0 && v == Verdict::Abort),
        "no permit, the leak bit and abort on every status after the flag"
    );
    assert!(s.launcher.releases().is_empty(), "the launcher did not fire");
    assert_eq!(s.launcher.state(), LauncherState::Armed);
    assert!(s.bench.trials().is_empty());
}

#[test]
fn after_a_leak_a_vented_launcher_gets_its_permit_back() {
    let cfg = config::reference();
    let mut s = run(
        &cfg,
        &Firing {
            pressure_pa: cfg.launcher.cylinder.inflation_pressure_pa,
            charge_ms: 300,
            fire_ms: 1_800,
            end_ms: 1_900,
            seed: 2,
            faults: vec!["leak:rate=0.01,end=1.9"],
        },
    );
    assert_eq!(flags(&s, FlagKind::LeakArmed).len(), 1);
    assert!(!s.bench.permit());
    s.command(FireCommand::vent_abort().to_frame());
    s.run_until(2_000 * MS);
    assert!(s.bench.permit(), "idle again: the hold ends with the armed phase");
    // The leak is over (end=1.9): the next charge arms, passes the check and fires.
    s.command(FireCommand::charge(cfg.launcher.cylinder.inflation_pressure_pa, cfg.launcher.uav_mass_kg).to_frame());
    s.run_until(3_000 * MS);
    s.command(FireCommand::fire().to_frame());
    s.run_until(4_500 * MS);
    assert_eq!(s.launcher.releases().len(), 1, "fired once the leak was gone");
    assert_eq!(flags(&s, FlagKind::LeakArmed).len(), 1, "no second leak flag");
    let t = &s.bench.trials()[0];
    // The flag of the vented charge is on record, and on the next trial (raised before it).
    assert!(t
        .flags
        .iter()
        .any(|f| f.kind == FlagKind::LeakArmed && f.since_release_s < 0.0));
}

#[test]
fn on_kestrel_without_permits_the_leak_is_still_flagged_and_on_its_trial() {
    let cfg = kestrel();
    assert!(!cfg.bus.outputs.permit);
    let s = run(
        &cfg,
        &Firing {
            pressure_pa: cfg.launcher.cylinder.inflation_pressure_pa,
            charge_ms: 300,
            fire_ms: 1_800,
            end_ms: 3_500,
            seed: 3,
            faults: vec!["leak:rate=0.01"],
        },
    );
    let leak = flags(&s, FlagKind::LeakArmed);
    assert_eq!(leak.len(), 1, "{leak:#?}");
    eprintln!("Kestrel: {}", leak[0].detail);
    assert!(leak[0].t_ns < 1_800 * MS);
    // Its PLC reads no permit: it fires, and the trial carries the flag raised before it.
    assert_eq!(s.launcher.releases().len(), 1);
    let t = &s.bench.trials()[0];
    let f = t
        .flags
        .iter()
        .find(|f| f.kind == FlagKind::LeakArmed)
        .expect("on the trial");
    assert!(f.since_release_s < 0.0, "{f:?}");
    assert_eq!(t.verdict, Verdict::Abort);
}

#[test]
fn a_pressure_bias_is_flagged_at_rest_before_the_charge() {
    let cfg = config::reference();
    let s = run(
        &cfg,
        &Firing {
            pressure_pa: cfg.launcher.cylinder.inflation_pressure_pa,
            charge_ms: 300,
            fire_ms: 1_000,
            end_ms: 2_500,
            seed: 4,
            faults: vec!["pressure-bias:pa=2000"],
        },
    );
    // Flagged in each idle phase: before the charge, and again after the firing.
    let bias = flags(&s, FlagKind::PressureBiasAtRest);
    assert_eq!(bias.len(), 2, "{bias:#?}");
    let f = bias[0];
    eprintln!("bias flagged at {:.0} ms: {}", f.t_ns as f64 * 1e-6, f.detail);
    assert!(f.t_ns < 300 * MS, "before the charge");
    assert!(
        f.detail.contains("+2") && f.detail.contains("threshold"),
        "{}",
        f.detail
    );
    assert!(f.cause.starts_with("pressure sensor"), "{}", f.cause);
    assert!(s.records.iter().any(|r| matches!(r, Record::Status { t_ns, flags, verdict: Verdict::Warn, .. } if *t_ns > f.t_ns && *t_ns < 300 * MS && flags & BIAS_BIT != 0)),
        "BENCH_STATUS says so before the charge");
    // A bias is not a reason to refuse the firing: it fires, and the trial carries the flag.
    assert_eq!(s.launcher.releases().len(), 1);
    let t = &s.bench.trials()[0];
    assert!(t.flags.iter().any(|f| f.kind == FlagKind::PressureBiasAtRest));
    assert!(t.verdict >= Verdict::Warn);
    assert!(flags(&s, FlagKind::LeakArmed).is_empty(), "a constant bias is no decay");
}

#[test]
fn an_absolute_pressure_without_an_ambient_is_not_judged_for_bias() {
    // Kestrel's transducer is absolute and it has no ambient sensor: against the configured
    // ambient the weather would be a bias.
    let s = run(
        &kestrel(),
        &Firing {
            pressure_pa: 531_000.0,
            charge_ms: 500,
            fire_ms: 1_200,
            end_ms: 1_300,
            seed: 5,
            faults: vec!["pressure-bias:pa=5000"],
        },
    );
    assert!(flags(&s, FlagKind::PressureBiasAtRest).is_empty());
}

/// Nominal firings, commanded: pressures 300–600 kPa, armed 0.1–1.0 s, each with its own seed.
/// Neither check may flag, and every armed phase long enough is judged.
fn nominal(cfg: &BenchConfig, n: u64, seed0: u64) -> (u64, u64) {
    let (mut judged, mut fired) = (0, 0);
    for i in 0..n {
        let armed_ms = 100 + (i * 137) % 900;
        let charge_ms = 200 + (i * 53) % 300;
        let s = run(
            cfg,
            &Firing {
                pressure_pa: 300_000.0 + ((i * 7_919) % 300) as f64 * 1_000.0,
                charge_ms,
                fire_ms: charge_ms + 500 + armed_ms,
                end_ms: charge_ms + 500 + armed_ms + 1_500,
                seed: seed0 + i,
                faults: vec![],
            },
        );
        let pre: Vec<&Flag> = [FlagKind::LeakArmed, FlagKind::PressureBiasAtRest]
            .iter()
            .flat_map(|&k| flags(&s, k))
            .collect();
        assert!(pre.is_empty(), "nominal firing {i} (seed {}): {pre:#?}", seed0 + i);
        fired += s.launcher.releases().len() as u64;
        let ev = pre_release_events(&s);
        assert_eq!(ev.len(), 1, "{ev:?}");
        if ev[0].starts_with("leak check: passed") {
            judged += 1;
        }
        // Idle 200–500 ms before the charge: the bias check judged it where it can (Kestrel:
        // absolute, no ambient sensor).
        let absolute = cfg
            .bus
            .binding(launchbench::protocol::map::Role::Pressure)
            .unwrap()
            .absolute;
        let bias = if !absolute {
            "bias check: passed"
        } else {
            "bias check: not judged, an absolute reading"
        };
        assert!(ev[0].contains(bias), "{}", ev[0]);
    }
    (fired, judged)
}

#[test]
fn nominal_firings_raise_no_pre_release_flag() {
    let (n_ref, n_kes) = (200, 100);
    let (fired_ref, judged_ref) = nominal(&config::reference(), n_ref, 100);
    let (fired_kes, judged_kes) = nominal(&kestrel(), n_kes, 500);
    let n = n_ref + n_kes;
    // None flagged in n: the false-flag probability per firing is below 3/n at 95 % (the rule
    // of three), and by construction below 2·P_fa (two checks).
    eprintln!(
        "nominal: {fired_ref}/{n_ref} reference firings (leak check judged {judged_ref}), {fired_kes}/{n_kes} Kestrel (judged {judged_kes}); no pre-release flag: ≤ {:.3} per firing at 95 % (design {:.0e})",
        3.0 / n as f64,
        2.0 * PRE_RELEASE_FALSE_ALARM
    );
    assert_eq!(fired_ref, n_ref, "every reference firing fired (the permit given)");
    assert_eq!(fired_kes, n_kes);
    // Armed ≥ 100 ms: at 1 kHz every phase reaches the first look (32 samples); at Kestrel's
    // 200 Hz only from 160 ms.
    assert_eq!(judged_ref, n_ref);
    assert!(judged_kes >= n_kes * 3 / 4, "{judged_kes}");
}

/// A LAUNCHER_STATE frame lost at the release (a bus that drops it, the next one 20 ms later):
/// the launch's falling pressure, still under `armed`, is not a leak. The fire command is timed
/// so that the 256-sample look would fall 30 ms into the launch.
#[test]
fn the_launch_under_a_late_state_frame_is_not_a_leak() {
    let cfg = config::reference();
    let state_id = cfg
        .bus
        .message_of(launchbench::protocol::map::Role::LauncherState)
        .unwrap()
        .id;
    let opts = LauncherOptions {
        seed: 6,
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    s.run_until(200 * MS);
    s.command(FireCommand::charge(cfg.launcher.cylinder.inflation_pressure_pa, cfg.launcher.uav_mass_kg).to_frame());
    s.run_until(800 * MS);
    let armed = armed_at(&s);
    let fire_ns = armed + 226 * MS;
    s.bus = Some(Box::new(move |t, frames| {
        if t >= fire_ns && t < fire_ns + 80 * MS {
            frames.retain(|f| f.id != state_id);
        }
    }));
    s.run_until(fire_ns);
    s.command(FireCommand::fire().to_frame());
    s.run_until(fire_ns + 1_500 * MS);
    assert_eq!(s.launcher.releases().len(), 1);
    assert!(
        flags(&s, FlagKind::LeakArmed).is_empty(),
        "{:#?}",
        flags(&s, FlagKind::LeakArmed)
    );
    assert_eq!(s.bench.trials().len(), 1);
    // The check stopped taking samples when the carriage moved, not when the state said so.
    let ev = pre_release_events(&s)[0];
    let samples: u64 = ev.split(' ').nth(3).and_then(|n| n.parse().ok()).expect(ev);
    assert!(samples < 226 + 10, "{ev}");
}

/// What the checks saw before the release names the cause of the launch's deviations: a leak
/// on Kestrel (fired anyway: its PLC reads no permit), a large bias on the reference.
#[test]
fn the_pre_release_flags_name_the_cause_of_the_launchs_deviations() {
    let firing = |fault| Firing {
        pressure_pa: 531_000.0,
        charge_ms: 300,
        fire_ms: 1_300,
        end_ms: 3_000,
        seed: 9,
        faults: vec![fault],
    };
    let s = run(&kestrel(), &firing("leak:rate=0.3"));
    let t = &s.bench.trials()[0];
    let p = t
        .flags
        .iter()
        .find(|f| f.kind == FlagKind::Pressure)
        .expect("a pressure deviation");
    assert!(
        p.cause.contains("a leak (the charged pressure was seen decaying"),
        "{}",
        p.cause
    );

    let s = run(&config::reference(), &firing("pressure-bias:pa=80000"));
    let t = &s.bench.trials()[0];
    let deviations: Vec<&Flag> = t.flags.iter().filter(|f| f.deviation.is_some()).collect();
    assert!(
        deviations.iter().any(|f| f.kind == FlagKind::Pressure)
            && deviations.iter().any(|f| f.kind == FlagKind::Mechanical),
        "{deviations:#?}"
    );
    for f in deviations {
        assert!(f.cause.contains("bias"), "{}: {}", f.kind, f.cause);
    }
}

/// The twin's charge is the armed charge: a firing armed for less than the pre-release window
/// (20 ms of 50) does not average the charge's ramp into it, and a state frame that comes late
/// in a backlog (the launcher stalled across the fire command) leaves the whole window.
#[test]
fn the_twins_charge_is_the_armed_charge_however_short_the_wait_or_late_the_state_frame() {
    let cfg = config::reference();
    let target_pa = 450_000.0;
    let summary = |s: &Lockstep| {
        let t = s.bench.trials().first().cloned().expect("a trial");
        (t.inflation_pressure_pa, t.inflation_pressure_u_pa)
    };
    for seed in 1..=3 {
        let f = |fire_ms| Firing {
            pressure_pa: target_pa,
            charge_ms: 100,
            fire_ms,
            end_ms: fire_ms + 600,
            seed,
            faults: vec![],
        };
        // Armed 0.5 s after the charge command, fired 20 ms later.
        let short = run(&cfg, &f(620));
        assert!(armed_at(&short) < 620 * MS);
        let (p, u) = summary(&short);
        assert!(u > 50.0 && u < 300.0, "u {u} Pa: from the 20 armed samples' scatter");
        assert!(
            (p - target_pa).abs() < 4.0 * u,
            "seed {seed}: armed 20 ms: {p} Pa ± {u}"
        );
        // Stalled from 20 ms before the fire command (its permit still valid) to 35 ms after.
        let opts = LauncherOptions {
            seed,
            ..Default::default()
        };
        let mut s = Lockstep::new(&cfg, opts);
        s.launcher_stalls = vec![(880 * MS, 935 * MS)];
        s.run_until(100 * MS);
        s.command(FireCommand::charge(target_pa, cfg.launcher.uav_mass_kg).to_frame());
        s.run_until(900 * MS);
        s.command(FireCommand::fire().to_frame());
        s.run_until(1500 * MS);
        let (p, u) = summary(&s);
        let (_, u_punctual) = summary(&run(&cfg, &f(900)));
        assert!(
            u < 1.2 * u_punctual,
            "seed {seed}: the whole window: u {u} vs {u_punctual} Pa"
        );
        assert!(
            (p - target_pa).abs() < 4.0 * u,
            "seed {seed}: stalled across the fire: {p} Pa ± {u}"
        );
    }
}
