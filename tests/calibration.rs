//! The reference launcher reproduces the paper's Sect. 3 figures, and the calibration that
//! produced it re-derives the committed config.

use launchbench::config;
use launchbench::design::calibrate;
use launchbench::design::paper::{self, PaperFigures};
use launchbench::model::{self, LaunchMetrics, ModelKind};

fn within(m: &LaunchMetrics, p: &PaperFigures) {
    let t = &paper::TOLERANCE;
    let check = |name: &str, got: f64, want: f64, tol: f64| {
        let rel = (got - want).abs() / want;
        assert!(
            rel <= tol,
            "{name}: {got} vs paper {want} ({:.3} % > {:.1} %)",
            rel * 100.0,
            tol * 100.0
        );
    };
    check(
        "launch velocity",
        m.launch_velocity_mps,
        p.launch_velocity_mps,
        t.launch_velocity_mps,
    );
    check("max overload", m.max_overload_g, p.max_overload_g, t.max_overload_g);
    check(
        "launch distance",
        m.launch_distance_m,
        p.launch_distance_m,
        t.launch_distance_m,
    );
    check("launch time", m.launch_time_s, p.launch_time_s, t.launch_time_s);
}

#[test]
fn twin_reproduces_the_papers_lagrange_model() {
    let c = config::reference();
    let m = model::simulate(ModelKind::Twin, &c.launcher, &c.solver, &mut ()).unwrap();
    within(&m, &paper::TWIN);
}

#[test]
fn plant_reproduces_the_papers_adams_model() {
    let c = config::reference();
    let m = model::simulate(ModelKind::Plant, &c.launcher, &c.solver, &mut ()).unwrap();
    within(&m, &paper::PLANT);
}

#[test]
fn twin_acceleration_is_nearly_constant_first_and_falls_at_the_end() {
    let c = config::reference();
    let (m, curves) = model::simulate_with_curves(ModelKind::Twin, &c.launcher, &c.solver).unwrap();
    let t_end = m.launch_time_s;
    let first: Vec<f64> = curves
        .samples
        .iter()
        .filter(|s| s.t_s <= 0.25 * t_end)
        .map(|s| s.upper_a_mps2)
        .collect();
    let (lo, hi) = first
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &a| (l.min(a), h.max(a)));
    assert!(
        hi / lo < 1.10,
        "first quarter of the launch: acceleration {lo:.1}..{hi:.1} m/s² varies by more than 10 %"
    );
    // The fall: from 90 % of the peak to zero in less than the last half of the launch.
    let last_high = curves
        .samples
        .iter()
        .filter(|s| s.upper_a_mps2 >= 0.9 * m.max_acceleration_mps2)
        .map(|s| s.t_s)
        .fold(0.0, f64::max);
    assert!(
        t_end - last_high < 0.5 * t_end,
        "fall from 90 % of peak takes {:.3} s of {:.3} s",
        t_end - last_high,
        t_end
    );
    assert!(
        curves.samples.last().unwrap().upper_a_mps2.abs() < 1e-6,
        "launch ends at zero acceleration"
    );
}

#[test]
fn calibration_re_derives_the_committed_reference() {
    let c = config::reference();
    let cal = calibrate::calibrate(&c.launcher, &c.solver).unwrap();
    within(&cal.twin, &paper::TWIN);
    within(&cal.plant, &paper::PLANT);
    // Writing the result over the reference text gives the reference text back.
    let written = calibrate::write_config(&c, &cal.launcher).unwrap();
    assert_eq!(
        written, c.text,
        "bench-configs/reference.toml is not what `launchbench calibrate` derives"
    );
}
