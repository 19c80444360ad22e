//! `power` on small runs (a few dozen lock-step firings each): reproducible by its seed; a
//! fault of zero size is detected as often as nothing is; a gross one always, with its minimum
//! detectable magnitude inside the grid; the tubes' recorded statistic says what their flags
//! say; the ROC is monotone; a leak is caught before the release and the launcher not fired.

mod common;

use launchbench::config;
use launchbench::power::aggregate::FamilyReport;
use launchbench::power::stats::{clopper_pearson_upper, interval95, Detectable};
use launchbench::power::{FaultFamily, PowerPlan, PowerReport, Timeline, Variation};
use launchbench::shell::power;

fn plan(seed: u64, nominal: u32, per_point: u32, faults: Vec<(FaultFamily, Vec<f64>)>) -> PowerPlan {
    PowerPlan {
        seed,
        nominal_firings: nominal,
        firings_per_point: per_point,
        faults,
        variation: Variation::around(&config::reference()),
        timeline: Timeline::default(),
    }
}

fn run(p: &PowerPlan) -> PowerReport {
    power::run(&config::reference(), p, "tubes")
}

fn family(r: &PowerReport, f: FaultFamily) -> &FamilyReport {
    r.faults.iter().find(|x| x.fault == f).expect("the family was run")
}

/// The report without its timing (which the machine decides).
fn json(r: &PowerReport) -> String {
    let mut r = r.clone();
    r.timing = Default::default();
    serde_json::to_string(&r).unwrap()
}

#[test]
fn a_run_is_reproduced_by_its_seed() {
    let faults = || vec![(FaultFamily::Friction, vec![0.0, 400.0])];
    let a = run(&plan(7, 12, 6, faults()));
    let b = run(&plan(7, 12, 6, faults()));
    assert_eq!(json(&a), json(&b));
    let c = run(&plan(8, 12, 6, faults()));
    assert_ne!(
        a.nominal.launch_velocity_error_mean, c.nominal.launch_velocity_error_mean,
        "another seed, other firings"
    );
}

#[test]
fn zero_size_is_detected_as_often_as_nothing_and_a_gross_fault_always() {
    let grid = vec![1.0, 0.97, 0.9, 0.8, 0.7];
    // Without the launcher's stalls: a stall can leave a trial not judged (no deviation flag on
    // it), which would make "always" a matter of the seed.
    let mut p = plan(3, 40, 20, vec![(FaultFamily::Efficiency, grid)]);
    p.variation.stalls_per_firing = (0, 0);
    let r = run(&p);
    let f = family(&r, FaultFamily::Efficiency);
    let zero = &f.points[0];
    assert_eq!(zero.magnitude, 1.0);
    // The same firings' conditions without the fault: its P_D is a false-alarm rate, and each
    // of the two lies within the other's 95 % interval.
    let fa = r.nominal.false_flags.per_1000 / 1000.0;
    assert!(zero.p_d_low95 <= fa && fa <= zero.p_d_high95, "{zero:?} vs {fa}");
    let (lo, hi) = interval95(r.nominal.false_flags.count, r.nominal.false_flags.firings);
    assert!(lo <= zero.p_d && zero.p_d <= hi, "{zero:?} vs [{lo}, {hi}]");
    let gross = f.points.last().unwrap();
    assert_eq!(
        (gross.magnitude, gross.p_d, gross.p_d_tubes),
        (0.7, 1.0, 1.0),
        "{gross:?}"
    );
    assert!(gross.velocity_deficit > 0.1, "{gross:?}");
    for m in [f.minimum_detectable, f.minimum_detectable_tubes] {
        let at = m.at.magnitude().unwrap_or_else(|| panic!("reached in the grid: {m:?}"));
        assert!((0.7..1.0).contains(&at), "{m:?}");
        assert!(m
            .velocity_deficit
            .is_some_and(|d| d > 0.0 && d < gross.velocity_deficit));
    }
    // The deficit grows along the grid.
    assert!(f
        .points
        .windows(2)
        .all(|w| w[1].velocity_deficit > w[0].velocity_deficit));
}

#[test]
fn the_tubes_statistic_agrees_with_their_flags_and_the_roc_is_monotone() {
    let r = run(&plan(5, 30, 20, vec![(FaultFamily::Efficiency, vec![1.0, 0.95, 0.9])]));
    let f = family(&r, FaultFamily::Efficiency);
    let tube = f.roc.iter().find(|c| c.detector == "tube").expect("the tubes' ROC");
    let at = f.points.iter().find(|p| p.magnitude == tube.magnitude).unwrap();
    // At the tubes as set (ratio 1) the statistic flags exactly the firings the tubes flagged.
    assert_eq!(tube.at_threshold.p_d, at.p_d_tubes, "{tube:?} vs {at:?}");
    assert_eq!(
        tube.at_threshold.p_fa,
        r.nominal.tube_false_flags.per_1000 / 1000.0,
        "{tube:?}"
    );
    for c in &f.roc {
        assert!(
            c.points
                .windows(2)
                .all(|w| w[1].threshold_ratio > w[0].threshold_ratio && w[1].p_fa <= w[0].p_fa && w[1].p_d <= w[0].p_d),
            "{c:?}"
        );
        assert!((0.0..=1.0).contains(&c.auc));
    }
}

#[test]
fn a_leak_is_caught_before_the_release_and_not_fired() {
    let r = run(&plan(
        11,
        10,
        10,
        vec![
            (FaultFamily::Leak, vec![0.0, 0.05]),
            (FaultFamily::PressureBias, vec![0.0, 5000.0]),
        ],
    ));
    let leak = &family(&r, FaultFamily::Leak).points[1];
    assert_eq!(
        (leak.detected, leak.before_release, leak.fired),
        (10, 10, 0),
        "{leak:?}"
    );
    assert_eq!(leak.correct_cause, 10);
    let bias = &family(&r, FaultFamily::PressureBias).points[1];
    assert_eq!(
        (bias.detected, bias.before_release, bias.correct_cause),
        (10, 10, 10),
        "{bias:?}"
    );
    assert_eq!(bias.velocity_deficit, 0.0, "a sensor's fault costs no launch velocity");
}

#[test]
fn the_false_flag_bound_is_clopper_pearson() {
    // Zero of 1 000: the exact one-sided 95 % bound, close to the rule of three's 3/n.
    let b = clopper_pearson_upper(0, 1000, 0.05);
    assert!(
        (b - (1.0 - 0.05f64.powf(1e-3))).abs() < 1e-9 && (b - 0.003).abs() < 1e-5,
        "{b}"
    );
    assert!((clopper_pearson_upper(3, 100, 0.05) - 0.075_71).abs() < 1e-4);
    let r = run(&plan(2, 20, 1, vec![]));
    let ff = r.nominal.false_flags;
    assert_eq!(ff.firings, 20);
    assert!((ff.upper95_per_1000 - 1000.0 * clopper_pearson_upper(ff.count, 20, 0.05)).abs() < 1e-9);
    assert!(matches!(
        launchbench::power::stats::minimum_detectable(&[(0.0, 0.0, 0.0)], 0.95),
        Detectable::NotReached { .. }
    ));
}

#[test]
fn the_cli_writes_a_report_refuses_to_replace_it_and_accept_states_it_for_its_config_only() {
    let dir = common::scratch("power").join("report");
    let _ = std::fs::remove_dir_all(&dir);
    let cli = |force: bool| {
        let mut c = common::bin();
        c.args(["power", "--config"])
            .arg(common::reference())
            .args([
                "--faults",
                "leak",
                "--magnitudes",
                "leak=0.05",
                "--firings",
                "3",
                "--nominal",
                "3",
                "--report",
            ])
            .arg(&dir);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    let out = cli(false);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("minimum detectable"));
    let html = std::fs::read_to_string(dir.join(power::POWER_HTML)).unwrap();
    assert!(html.contains("<svg") && html.contains("P_D against magnitude"));
    let again = cli(false);
    assert_eq!(
        again.status.code(),
        Some(2),
        "an earlier report is not replaced without --force"
    );
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert!(cli(true).status.success());

    let file = dir.join(power::POWER_JSON);
    let cfg = launchbench::shell::files::load_config(&common::reference(), &[]).unwrap();
    let line = power::power_statement(&file, &cfg).unwrap();
    assert!(
        line.contains("false flags 0 of 3") && line.contains("leak ≤ 0.05 1/s"),
        "{line}"
    );
    let mut other = cfg.clone();
    other.text.push_str("\n# another unit\n");
    let e = power::power_statement(&file, &other).unwrap_err();
    assert!(matches!(e, power::PowerFileError::OtherConfig { .. }), "{e}");
}
