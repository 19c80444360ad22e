//! Acceptance campaigns in lock step with the virtual launcher (simulated time, exact): a
//! nominal plan passes, a faulty launcher fails on the right criterion and trial, and the
//! paper's Fig. 8 validation campaign gives its twin-vs-measured error.

use launchbench::bench::FlagKind;
use launchbench::campaign::{self, Campaign, Unattended};
use launchbench::config;
use launchbench::launcher::LauncherOptions;
use launchbench::lockstep::Lockstep;
use std::path::PathBuf;

fn plan(name: &str) -> campaign::Plan {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("bench-configs/acceptance")
        .join(name);
    launchbench::shell::files::load_plan(&p).unwrap()
}

fn run(plan: campaign::Plan, faults: &str) -> Vec<campaign::TrialResult> {
    let cfg = config::reference();
    let opts = LauncherOptions {
        charge_time_s: plan.charge_time_s,
        faults: faults
            .split(';')
            .filter(|s| !s.is_empty())
            .map(|f| f.parse().unwrap())
            .collect(),
        ..LauncherOptions::default()
    };
    let mut ls = Lockstep::new(&cfg, opts);
    ls.run_until(200_000_000); // sensors flowing before the first trial
    let n = plan.trials.len();
    let mut campaign = Campaign::new(plan, Box::new(Unattended));
    let finished = ls.run_controlled(&mut campaign, (n as u64 + 1) * 20_000_000_000);
    assert!(finished, "the campaign did not finish");
    campaign.results
}

fn print(results: &[campaign::TrialResult]) {
    for r in results {
        let failed: Vec<String> = r
            .criteria
            .iter()
            .filter(|c| !c.pass)
            .map(|c| format!("{} = {}", c.name, c.measured))
            .collect();
        let s = r.summary.as_ref();
        eprintln!(
            "trial {}: pass {} v {:?} twin {:?} n {:?} fl {:?} res {:?} failed {failed:?}",
            r.planned.index,
            r.pass,
            s.map(|t| t.launch_velocity_mps),
            s.map(|t| t.twin_launch_velocity_mps),
            s.map(|t| t.max_overload_g),
            s.map(|t| t.acceleration_fluctuation_mps2),
            s.map(|t| t.largest_residuals)
        );
    }
}

#[test]
fn nominal_plan_passes_every_criterion() {
    let results = run(plan("nominal.toml"), "");
    print(&results);
    assert_eq!(results.len(), 3);
    for r in &results {
        assert!(r.pass, "trial {}: {:?}", r.planned.index, r.criteria);
        assert!(r.criteria.len() >= 11, "every criterion judged: {:?}", r.criteria);
    }
}

#[test]
fn a_fault_in_the_second_firing_fails_that_trial_on_the_right_criteria() {
    let results = run(plan("fault-friction.toml"), "friction:n=400,firing=2");
    print(&results);
    assert_eq!(results.len(), 3);
    assert!(results[0].pass && results[2].pass, "trials 1 and 3 are nominal");
    let failed: Vec<&str> = results[1].criteria.iter().filter(|c| !c.pass).map(|c| c.name).collect();
    assert!(!results[1].pass);
    for name in ["no_deviation_flags", "twin_velocity_error", "launch_velocity_min"] {
        assert!(failed.contains(&name), "trial 2 fails {name}: failed {failed:?}");
    }
    assert!(
        !failed.contains(&"no_sensor_faults") && !failed.contains(&"zero_dropped_frames"),
        "{failed:?}"
    );
    let flags = &results[1].summary.as_ref().unwrap().flags;
    assert!(
        flags
            .iter()
            .any(|f| f.kind == FlagKind::Mechanical && f.cause.contains("friction")),
        "the flag names the mechanical side: {flags:?}"
    );
}

#[test]
fn fig8_validation_campaign_gives_the_twin_agreement() {
    let p = plan("fig8-validation.toml");
    assert_eq!(p.trials.len(), 40);
    let results = run(p, "");
    assert_eq!(results.len(), 40);
    let a = campaign::twin_agreement(&results);
    eprintln!(
        "Fig. 8 campaign (lock step): {} trials, twin vs measured: mean {:.3} %, max {:.3} % (paper: 0.578 %, 1.981 %)",
        a.trials,
        a.mean_abs_error_rel * 100.0,
        a.max_abs_error_rel * 100.0
    );
    assert_eq!(a.trials, 40);
    assert!(
        results.iter().all(|r| r.pass),
        "{:?}",
        results
            .iter()
            .filter(|r| !r.pass)
            .map(|r| &r.criteria)
            .collect::<Vec<_>>()
    );
    assert!(a.max_abs_error_rel < 0.02 && a.mean_abs_error_rel < 0.01, "{a:?}");
    // The sets differ: the velocity spans the pressure and mass range.
    let v: Vec<f64> = results
        .iter()
        .map(|r| r.summary.as_ref().unwrap().launch_velocity_mps)
        .collect();
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(l, h), &x| (l.min(x), h.max(x)));
    assert!(hi - lo > 4.0, "velocities {lo}..{hi}");
}

#[test]
fn frames_dropped_by_the_interface_fail_the_campaign_and_its_junit() {
    let p = plan("nominal.toml");
    let results = run(p.clone(), "");
    let mut report = launchbench::shell::report::CampaignReport {
        plan: p,
        curves: vec![Default::default(); results.len()],
        results,
        trace: launchbench::shell::report::Traceability {
            interface: "can0".into(),
            ..Default::default()
        },
        monitor: config::reference().bench.monitor,
        stopped: None,
        launcher_stalls: Vec::new(),
    };
    assert!(report.pass());
    let case = r#"<testcase classname="campaign" name="interface_dropped""#;
    let junit = report.junit();
    assert!(junit.contains(case) && junit.contains(r#"failures="0""#), "{junit}");
    report.trace.interface_dropped = 7;
    assert!(!report.pass(), "7 frames lost below the socket");
    let junit = report.junit();
    let at = junit.find(case).unwrap();
    assert!(
        junit[at..].starts_with(&format!("{case} time=\"0\">\n      <failure")),
        "{junit}"
    );
    assert!(junit.contains(r#"failures="1""#), "{junit}");
}
