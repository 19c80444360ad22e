//! Design studies (sweeps reproduce the paper's qualitative findings; the optimum meets its
//! constraints when re-simulated from the written config; the wedge beats the variables alone).

mod common;
use common::bin;
use launchbench::config;
use launchbench::design::study::{self, Axis, OptimizeSpec, Variable};
use launchbench::model::{LaunchMetrics, ModelKind};
use std::path::PathBuf;

fn metrics(sw: &study::Sweep) -> Vec<LaunchMetrics> {
    sw.points
        .iter()
        .map(|p| *p.outcome.as_ref().expect("every point launches"))
        .collect()
}

fn axis(s: &str) -> Axis {
    s.parse().unwrap()
}

#[test]
fn overload_rises_with_inflation_pressure_and_piston_area() {
    // Fig. 9, on both models: strictly increasing along each axis of a 5 × 5 grid.
    let base = config::reference();
    for kind in [ModelKind::Twin, ModelKind::Plant] {
        let sw = study::sweep(
            &base,
            &[axis("P0=0.3e6:0.581e6:5"), axis("S=0.032:0.072:5")],
            kind,
            false,
        )
        .unwrap();
        let m = metrics(&sw);
        let at = |i: usize, j: usize| m[i * 5 + j].max_overload_g;
        for i in 0..5 {
            for j in 0..5 {
                if i > 0 {
                    assert!(at(i, j) > at(i - 1, j), "{kind:?}: P0 step {i} at S {j}");
                }
                if j > 0 {
                    assert!(at(i, j) > at(i, j - 1), "{kind:?}: S step {j} at P0 {i}");
                }
            }
        }
        // And by a lot: the range spans several g.
        assert!(at(4, 4) - at(0, 0) > 5.0, "{kind:?}: {} → {}", at(0, 0), at(4, 4));
    }
}

#[test]
fn raising_the_mass_ratio_lowers_the_peak_and_barely_moves_the_velocity() {
    // Fig. 10: u from 0.2 to 0.6 at a fixed total slider mass.
    let base = config::reference();
    for kind in [ModelKind::Twin, ModelKind::Plant] {
        let sw = study::sweep(&base, &[axis("u=0.2:0.6:5")], kind, false).unwrap();
        let m = metrics(&sw);
        for w in m.windows(2) {
            assert!(
                w[1].max_acceleration_mps2 < w[0].max_acceleration_mps2,
                "{kind:?}: {} then {}",
                w[0].max_acceleration_mps2,
                w[1].max_acceleration_mps2
            );
        }
        let (v0, v1) = (m[0].launch_velocity_mps, m[4].launch_velocity_mps);
        assert!(((v1 - v0) / v0).abs() < 0.005, "{kind:?}: v {v0} → {v1}");
    }
}

#[test]
fn the_launch_angle_matters_little() {
    let base = config::reference();
    let sw = study::sweep(&base, &[axis("alpha=20:30:3")], ModelKind::Plant, false).unwrap();
    let m = metrics(&sw);
    for k in [0, 2] {
        let dv = (m[k].launch_velocity_mps - m[1].launch_velocity_mps) / m[1].launch_velocity_mps;
        let da = (m[k].max_acceleration_mps2 - m[1].max_acceleration_mps2) / m[1].max_acceleration_mps2;
        assert!(
            dv.abs() < 0.01 && da.abs() < 0.01,
            "±5° changes v by {dv:.4} and a_max by {da:.4}"
        );
    }
    // But it is not ignored: a steeper rail launches slower.
    assert!(m[2].launch_velocity_mps < m[0].launch_velocity_mps);
}

#[test]
fn a_refused_value_names_the_field_and_a_dud_point_is_kept() {
    let base = config::reference();
    let e = study::sweep(&base, &[axis("V=-0.01:0.05:3")], ModelKind::Twin, false).unwrap_err();
    assert!(e.to_string().contains("cylinder.volume_m3"), "{e}");
    // Zero gauge pressure does not launch: that point is reported, the sweep goes on.
    let sw = study::sweep(&base, &[axis("P0=0:0.5e6:2")], ModelKind::Twin, false).unwrap();
    assert!(sw.points[0].outcome.is_err());
    assert!(sw.points[1].outcome.is_ok());
}

fn tmp(name: &str) -> PathBuf {
    common::scratch("study").join(name)
}

/// Runs `optimize` with `args`, writes the config, and re-simulates it with `simulate --json`.
fn optimize_and_resimulate(args: &[&str], file: &str) -> (serde_json::Value, serde_json::Value) {
    let written = tmp(file);
    let reference = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench-configs/reference.toml");
    let out = bin()
        .arg("optimize")
        .args(args)
        .args(["--json", "--config"])
        .arg(&reference)
        .arg("--write")
        .arg(&written)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "optimize: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let opt: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sim = bin()
        .args(["simulate", "--json", "--model", "twin", "--config"])
        .arg(&written)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "simulate: {}",
        String::from_utf8_lossy(&sim.stderr)
    );
    (opt, serde_json::from_slice(&sim.stdout).unwrap())
}

#[test]
fn optimum_meets_its_constraints_from_the_written_config_and_the_wedge_beats_the_variables() {
    let (vars, vars_sim) = optimize_and_resimulate(&[], "vars.toml");
    let (wedge, wedge_sim) = optimize_and_resimulate(&["--wedge"], "wedge.toml");
    for (name, opt, sim) in [("variables", &vars, &vars_sim), ("wedge", &wedge, &wedge_sim)] {
        assert_eq!(opt["feasible"], true, "{name}: {opt}");
        let v = sim["launch_velocity_mps"].as_f64().unwrap();
        assert!((27.0..=27.2).contains(&v), "{name}: re-simulated v = {v}");
        let a = sim["max_acceleration_mps2"].as_f64().unwrap();
        let claimed = opt["after"]["max_acceleration_mps2"].as_f64().unwrap();
        assert!(
            (a - claimed).abs() / claimed < 1e-3,
            "{name}: re-simulated {a}, optimiser said {claimed}"
        );
        let before = opt["before"]["max_acceleration_mps2"].as_f64().unwrap();
        assert!(a < before, "{name}: {before} → {a}");
        // Table 3's ranges hold.
        for (var, range) in [
            (Variable::Volume, (33.5e-3, 100.6e-3)),
            (Variable::PistonArea, (3.2e-2, 7.2e-2)),
            (Variable::InflationPressure, (0.22e6, 0.581e6)),
            (Variable::MassRatio, (0.3, 0.6)),
        ] {
            let x = opt["after"]["variables"][var.name()].as_f64().unwrap();
            assert!(
                x >= range.0 * (1.0 - 1e-9) && x <= range.1 * (1.0 + 1e-9),
                "{name}: {var} = {x}"
            );
        }
    }
    let a_vars = vars_sim["max_acceleration_mps2"].as_f64().unwrap();
    let a_wedge = wedge_sim["max_acceleration_mps2"].as_f64().unwrap();
    assert!(a_wedge < a_vars, "wedge {a_wedge} vs variables {a_vars}");
    // The physical bound, and what the wedge held fixed.
    let b = &wedge["wedge"]["bound"];
    let ratio = b["ratio"].as_f64().unwrap();
    assert!(ratio <= 1.10, "peak is {ratio}× v²/(2d)");
    let d = wedge_sim["launch_distance_m"].as_f64().unwrap();
    assert!(
        d <= b["max_launch_distance_m"].as_f64().unwrap() + 1e-3,
        "launch distance {d}"
    );
    let stroke = wedge["after"]["piston_stroke_m"].as_f64().unwrap();
    assert!(
        stroke <= b["max_piston_stroke_m"].as_f64().unwrap() + 1e-6,
        "stroke {stroke}"
    );
}

#[test]
fn optimize_refuses_what_it_cannot_vary() {
    let base = config::reference();
    let mut spec = OptimizeSpec::paper(ModelKind::Twin);
    spec.variables = vec![Variable::Key("friction.slider_rail".into())];
    let e = study::optimize(&base, &spec).unwrap_err().to_string();
    assert!(e.contains("friction.slider_rail") && e.contains("Table 3"), "{e}");
    spec.variables.clear();
    assert!(study::optimize(&base, &spec).is_err(), "nothing to vary");
}
