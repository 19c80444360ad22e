//! The detectors shaped to each fault, on the reference virtual launcher in lock step: a noise
//! model measured on nominal firings (inflation varied a little, each firing its own sensor
//! noise), thresholds derived from it for 1e-3 false flags per firing, then nominal firings
//! stay unflagged while an efficiency drop and an extra friction that cost 0.5 % of the launch
//! velocity are caught on their first firing and named. Today's tubes alone (no noise model)
//! pass both faults: the contrast is the point.

use launchbench::bench::detect::{Cause, Detector, DetectorSettings};
use launchbench::bench::monitor::Quantity;
use launchbench::bench::noise::{ChannelNoise, FigureNoise, NoiseModel, ResidualProfile, PROFILE_BINS};
use launchbench::bench::{FlagKind, Record, TrialSummary};
use launchbench::config::{self, BenchConfig};
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;
use launchbench::model::STANDARD_GRAVITY_MPS2;

const MS: u64 = 1_000_000;
const P_FA: f64 = 1e-3;

/// A deterministic uniform source in [−1, 1] for the nominal variation.
fn uniform(seed: u64) -> f64 {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 33;
    x = x.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    x ^= x >> 33;
    (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// One auto-fired firing: the reference with its inflation varied by up to ±2 % (`seed`), its
/// own sensor noise, the bench judged with `cfg`'s settings, and `faults` on the plant.
fn firing(cfg: &BenchConfig, seed: u64, faults: &[&str]) -> (TrialSummary, Vec<Record>) {
    let mut c = cfg.clone();
    c.launcher.cylinder.inflation_pressure_pa *= 1.0 + 0.02 * uniform(seed);
    let opts = LauncherOptions {
        auto_fire_s: Some(0.6),
        seed: seed + 1,
        faults: faults.iter().map(|f| f.parse().unwrap()).collect(),
        ..Default::default()
    };
    let mut s = Lockstep::new(&c, opts);
    s.run_until(1_200 * MS);
    assert_eq!(s.bench.trials().len(), 1, "one trial");
    (s.bench.trials()[0].clone(), std::mem::take(&mut s.records))
}

/// Bias, σ, lag-1 autocorrelation and effective samples of residual sequences (one a firing).
fn channel(seqs: &[Vec<f64>]) -> ChannelNoise {
    let all: Vec<f64> = seqs.iter().flatten().copied().collect();
    let n = all.len() as f64;
    let bias = all.iter().sum::<f64>() / n;
    let var = all.iter().map(|r| (r - bias).powi(2)).sum::<f64>() / (n - 1.0);
    let (mut c1, mut pairs) = (0.0, 0.0);
    for s in seqs {
        for w in s.windows(2) {
            c1 += (w[0] - bias) * (w[1] - bias);
            pairs += 1.0;
        }
    }
    let per_firing = n / seqs.len() as f64;
    // Lag-1 misses what persists through a whole firing (a firing's inflation moves its
    // residual as one): the variance inflation that the firings' means show, `n·Var(mean)/σ²`,
    // as the AR(1) coefficient that gives it, when it is the larger.
    let means: Vec<f64> = seqs.iter().map(|s| s.iter().sum::<f64>() / s.len() as f64).collect();
    let var_means = means.iter().map(|m| (m - bias).powi(2)).sum::<f64>() / (means.len() as f64 - 1.0);
    let f = (per_firing * var_means / var).max(1.0);
    let rho1 = (c1 / pairs / var).max((f - 1.0) / (f + 1.0)).clamp(0.0, 0.999);
    ChannelNoise {
        bias,
        sigma: var.sqrt(),
        rho1,
        n_eff: per_firing * (1.0 - rho1) / (1.0 + rho1),
    }
}

fn figure(d: &[f64]) -> FigureNoise {
    let n = d.len() as f64;
    let bias = d.iter().sum::<f64>() / n;
    FigureNoise {
        bias,
        sigma: (d.iter().map(|x| (x - bias).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
        firings: d.len() as u32,
    }
}

/// The noise model of `firings` nominal firings (seeds from 1000), from the residuals the bench
/// recorded: velocity, acceleration and mechanical at each upper-encoder sample, pressure and
/// UAV acceleration when they changed (the record repeats the last value between samples), each
/// at the travel of the twin record before it. With `profiled`, the mean residual along the rail
/// is measured too, and each channel's bias and σ are about it.
fn noise_model(cfg: &BenchConfig, firings: u64, profiled: bool) -> NoiseModel {
    // Per channel, per firing: (x, residual).
    let mut seqs: [Vec<Vec<(f64, f64)>>; 5] = Default::default();
    let (mut lv, mut pa) = (Vec::new(), Vec::new());
    let mut end_m = 0.0f64;
    for i in 0..firings {
        let (t, records) = firing(cfg, 1000 + i, &[]);
        assert!(t.flags.is_empty(), "a nominal firing: {:#?}", t.flags);
        let mut s: [Vec<(f64, f64)>; 5] = Default::default();
        let mut x = 0.0;
        for r in &records {
            match r {
                Record::Twin { x_m, .. } => {
                    x = *x_m;
                    end_m = end_m.max(x);
                }
                Record::Residuals { residuals: r, .. } => {
                    let vals = [
                        r.velocity_mps,
                        r.acceleration_mps2,
                        r.pressure_pa,
                        r.mechanical_mps,
                        r.uav_accel_mps2,
                    ];
                    for (k, v) in vals.into_iter().enumerate() {
                        // 0 exactly: not compared yet (before the settle time, before a sample).
                        let repeated = (k == 2 || k == 4) && s[k].last().is_some_and(|l| l.1 == v);
                        if v.is_finite() && v != 0.0 && !repeated {
                            s[k].push((x, v));
                        }
                    }
                }
                _ => {}
            }
        }
        for (k, v) in s.into_iter().enumerate() {
            seqs[k].push(v);
        }
        lv.push(t.launch_velocity_mps - t.twin_launch_velocity_mps);
        pa.push((t.max_overload_g - t.twin_max_overload_g) * STANDARD_GRAVITY_MPS2);
    }
    let profile = profiled.then(|| {
        let mut p = ResidualProfile {
            end_m,
            mean: [[0.0; PROFILE_BINS]; 5],
        };
        for (k, firings) in seqs.iter().enumerate() {
            let (mut sum, mut n) = ([0.0; PROFILE_BINS], [0.0; PROFILE_BINS]);
            for &(x, r) in firings.iter().flatten() {
                let b = p.bin(x);
                sum[b] += r;
                n[b] += 1.0;
            }
            for b in 0..PROFILE_BINS {
                p.mean[k][b] = if n[b] > 0.0 { sum[b] / n[b] } else { 0.0 };
            }
        }
        p
    });
    let ch = |k: usize, q: Quantity| {
        let about: Vec<Vec<f64>> = seqs[k]
            .iter()
            .map(|s| {
                s.iter()
                    .map(|&(x, r)| r - profile.map_or(0.0, |p| p.at(q, x)))
                    .collect()
            })
            .collect();
        channel(&about)
    };
    NoiseModel {
        velocity: ch(0, Quantity::Velocity),
        acceleration: ch(1, Quantity::Acceleration),
        pressure: ch(2, Quantity::Pressure),
        mechanical: ch(3, Quantity::Mechanical),
        uav_accel: ch(4, Quantity::UavAccel),
        launch_velocity: figure(&lv),
        peak_acceleration: figure(&pa),
        profile,
    }
}

/// The reference judged with a noise model from 20 nominal firings and thresholds for P_FA.
fn with_detectors() -> (BenchConfig, NoiseModel, DetectorSettings) {
    let tubes = config::reference();
    let noise = noise_model(&tubes, 20, true);
    let detect = DetectorSettings::derive(&noise, P_FA);
    let mut cfg = tubes.clone();
    cfg.bench.noise = Some(noise);
    cfg.bench.detect = Some(detect);
    (cfg, noise, detect)
}

fn deviation_flags(t: &TrialSummary) -> Vec<String> {
    t.flags
        .iter()
        .filter(|f| f.kind.is_deviation())
        .map(|f| format!("{}: {} ({})", f.kind, f.detail, f.cause))
        .collect()
}

/// A fault's deficit of launch velocity against the nominal firing of the same seed.
fn deficit(cfg: &BenchConfig, seed: u64, fault: &str) -> f64 {
    let (n, _) = firing(cfg, seed, &[]);
    let (f, _) = firing(cfg, seed, &[fault]);
    1.0 - f.launch_velocity_mps / n.launch_velocity_mps
}

/// The detection and the top cause of `fault` over `seeds`, its deficit checked to be ≈ 0.5 %.
fn caught_and_named(cfg: &BenchConfig, tubes: &BenchConfig, fault: &str, cause: Cause, seeds: std::ops::Range<u64>) {
    let d = deficit(cfg, 7, fault);
    assert!(
        (0.004..0.006).contains(&d),
        "{fault}: a launch-velocity deficit of {:.3} %",
        100.0 * d
    );
    let (mut detected, mut named, n) = (0, 0, seeds.end - seeds.start);
    for seed in seeds {
        let (t, _) = firing(cfg, seed, &[fault]);
        if !deviation_flags(&t).is_empty() {
            detected += 1;
        }
        let top: Vec<String> = t
            .causes
            .iter()
            .take(3)
            .map(|c| format!("{:?} {:.2}", c.cause, c.score))
            .collect();
        eprintln!("{fault}, seed {seed}: {top:?}");
        if t.causes.first().is_some_and(|c| c.cause == cause) {
            named += 1;
        }
        // Today's tubes alone: blind to it.
        let (t, _) = firing(tubes, seed, &[fault]);
        assert!(t.flags.is_empty(), "{fault}, tubes only: {:#?}", t.flags);
        assert!(t.detectors.is_empty() && t.causes.is_empty());
    }
    eprintln!(
        "{fault} ({:.2} % deficit): detected in {detected}/{n} first firings, {cause:?} ranked first in {named}/{n}",
        100.0 * d
    );
    assert_eq!(detected, n, "{fault}: detected on every first firing");
    assert!(named * 10 >= n * 9, "{fault}: {cause:?} named first in {named} of {n}");
}

/// 200 nominal firings over the varied conditions (other seeds than the noise model's): no
/// deviation flag; each carries every detector's reading below its threshold.
#[test]
fn nominal_firings_raise_no_deviation_flag() {
    let (cfg, noise, detect) = with_detectors();
    eprintln!("{detect:?}; velocity {:?}", noise.velocity);
    let mut worst = std::collections::BTreeMap::new();
    for seed in 0..200 {
        let (t, _) = firing(&cfg, seed, &[]);
        assert!(
            deviation_flags(&t).is_empty(),
            "seed {seed}: {:#?}",
            deviation_flags(&t)
        );
        assert!(t.causes.is_empty());
        // Tubes ×5, CUSUMs ×5, end tests ×2, the leak check (armed).
        assert!(t.detectors.len() >= 13, "{:?}", t.detectors);
        for r in &t.detectors {
            let e = worst
                .entry(format!("{:?}/{:?}", r.detector, r.channel))
                .or_insert(0.0f64);
            *e = e.max(r.statistic / r.threshold);
        }
    }
    eprintln!("largest statistic/threshold over 200 nominal firings: {worst:#?}");
}

#[test]
fn an_efficiency_drop_of_half_a_percent_is_caught_and_named() {
    let (cfg, _, _) = with_detectors();
    caught_and_named(
        &cfg,
        &config::reference(),
        "efficiency:factor=0.99,start=0.6",
        Cause::Efficiency,
        0..10,
    );
}

#[test]
fn extra_friction_of_half_a_percent_is_caught_and_named() {
    let (cfg, _, _) = with_detectors();
    caught_and_named(
        &cfg,
        &config::reference(),
        "friction:n=31,start=0.6",
        Cause::Friction,
        0..10,
    );
}

/// Every new flag says its statistic and threshold, and the status carries its bit.
#[test]
fn the_flags_carry_their_statistic_and_threshold() {
    let (cfg, _, _) = with_detectors();
    let (t, records) = firing(&cfg, 3, &["efficiency:factor=0.99,start=0.6"]);
    let end = t
        .flags
        .iter()
        .find(|f| f.kind == FlagKind::EndLaunchVelocity)
        .expect("an end_launch_velocity flag");
    let (s, h) = (end.statistic.unwrap(), end.threshold.unwrap());
    assert!(s > h && h > 3.0, "{end:#?}");
    assert!(end.cause.starts_with("piston efficiency"), "{}", end.cause);
    let json = serde_json::to_value(end).unwrap();
    assert_eq!(json["statistic"].as_f64(), Some(s));
    let bits = records
        .iter()
        .filter_map(|r| match r {
            Record::Status { flags, .. } => Some(*flags),
            _ => None,
        })
        .fold(0, |a, b| a | b);
    assert_ne!(bits & launchbench::bench::monitor::flag_bits::END_FIGURE, 0);
    // The live channel: each detector's statistic against its threshold during the trial.
    let live = records
        .iter()
        .filter_map(|r| match r {
            Record::Detectors { readings, .. } => Some(readings.len()),
            _ => None,
        })
        .count();
    assert!(live > 10, "{live} /bench/detectors messages");
}

/// A commanded firing on `cfg`: idle until 0.3 s (the bias check at rest), charged (0.5 s), armed
/// until the fire command at 1.8 s (the leak check), run to 3.5 s.
fn commanded(cfg: &BenchConfig, seed: u64, faults: &[&str]) -> Lockstep {
    use launchbench::protocol::FireCommand;
    let opts = LauncherOptions {
        seed,
        faults: faults.iter().map(|f| f.parse().unwrap()).collect(),
        ..Default::default()
    };
    let mut s = Lockstep::new(cfg, opts);
    s.run_until(300 * MS);
    s.command(FireCommand::charge(cfg.launcher.cylinder.inflation_pressure_pa, cfg.launcher.uav_mass_kg).to_frame());
    s.run_until(1_800 * MS);
    s.command(FireCommand::fire().to_frame());
    s.run_until(3_500 * MS);
    s
}

/// What the pre-release checks saw names the cause: a leak of 1 %/s seen armed on Kestrel
/// (whose PLC fires without a permit; its own noise model, from its own nominal firings) ranks
/// the leak first; a 2 kPa bias seen at rest on the reference ranks the bias first.
#[test]
fn a_leak_seen_armed_and_a_bias_seen_at_rest_are_named() {
    let kestrel = launchbench::shell::files::load_config(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/bench-configs/kestrel/kestrel.toml"
        )),
        &[],
    )
    .unwrap();
    let noise = noise_model(&kestrel, 20, true);
    let mut kestrel = kestrel.clone();
    kestrel.bench.noise = Some(noise);
    kestrel.bench.detect = Some(DetectorSettings::derive(&noise, P_FA));
    let (reference, _, _) = with_detectors();
    for (cfg, fault, kind, cause, reading) in [
        (
            &kestrel,
            "leak:rate=0.01",
            FlagKind::LeakArmed,
            Cause::Leak,
            Detector::LeakArmed,
        ),
        (
            &reference,
            "pressure-bias:pa=2000",
            FlagKind::PressureBiasAtRest,
            Cause::PressureBias,
            Detector::PressureBias,
        ),
    ] {
        let s = commanded(cfg, 5, &[fault]);
        let t = &s.bench.trials()[0];
        let causes: Vec<_> = t.causes.iter().map(|c| (c.cause, c.score)).collect();
        eprintln!(
            "{fault}: flags {:?}, causes {causes:?}",
            t.flags.iter().map(|f| f.kind).collect::<Vec<_>>()
        );
        assert!(t.flags.iter().any(|f| f.kind == kind), "{fault}: {:#?}", t.flags);
        assert_eq!(t.causes.first().map(|c| c.cause), Some(cause), "{fault}: {causes:?}");
        let r = t.detectors.iter().find(|r| r.detector == reading).expect("its reading");
        assert!(r.statistic > r.threshold, "{r:?}");
    }
}

/// With the detectors, a gross fault still trips its tube, and the tube's flag names the cause
/// by the faults' signatures, not by which tube tripped first.
#[test]
fn a_tube_flag_names_the_cause_by_signature() {
    let (cfg, _, _) = with_detectors();
    for (fault, cause) in [
        ("friction:n=600,start=0.6", Cause::Friction),
        ("efficiency:factor=0.8,start=0.6", Cause::Efficiency),
    ] {
        let (t, _) = firing(&cfg, 2, &[fault]);
        let tube = t
            .flags
            .iter()
            .find(|f| f.deviation.is_some())
            .unwrap_or_else(|| panic!("{fault}: a tube flag in {:#?}", t.flags));
        assert!(tube.cause.starts_with(cause.describe()), "{fault}: {}", tube.cause);
        assert_eq!(t.causes[0].cause, cause, "{fault}: {:?}", t.causes);
        assert!(tube.statistic.unwrap() > tube.threshold.unwrap(), "{tube:#?}");
    }
}
