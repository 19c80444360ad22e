//! Physics checks of the twin and the plant: energy balance, step convergence, no launch
//! without pressure, the plant's limit, and the paper's Fig. 6 effect.

use launchbench::config::{self, Override};
use launchbench::model::{self, ModelError, ModelKind, Plant, Twin};

fn reference_with(sets: &[&str]) -> config::BenchConfig {
    let o: Vec<Override> = sets.iter().map(|s| s.parse().unwrap()).collect();
    config::parse("reference.toml", config::REFERENCE_TOML, &o).unwrap()
}

#[test]
fn twin_energy_balance() {
    for friction in ["twin.friction=true", "twin.friction=false"] {
        let c = reference_with(&[friction]);
        let twin = Twin::new(&c.launcher);
        let end = twin.launch(c.solver.twin_step_s, 1.0, 100.0, &mut ()).unwrap();
        let work = twin.gas_work_j(&end.state);
        let balance = twin.mechanical_energy_j(&end.state) + end.state[2];
        assert!(
            (work - balance).abs() / work < 1e-6,
            "{friction}: gas work {work} J vs kinetic+potential+friction {balance} J"
        );
        if friction.ends_with("true") {
            assert!(end.state[2] > 0.001 * work, "friction dissipates something");
        } else {
            assert_eq!(end.state[2], 0.0);
        }
    }
}

#[test]
fn plant_energy_balance() {
    let c = config::reference();
    let plant = Plant::new(&c.launcher);
    let end = plant.launch(c.solver.plant_step_s, 1.0, 100.0, &mut ()).unwrap();
    let work = plant.gas_work_j(&end.state);
    let balance = plant.mechanical_energy_j(&end.state) + end.state[6];
    assert!(
        (work - balance).abs() / work < 1e-6,
        "gas work {work} J vs kinetic+potential+elastic+losses {balance} J"
    );
    assert!(end.state[6] > 0.0);
}

#[test]
fn halving_the_step_changes_launch_velocity_by_less_than_1e_6() {
    let c = config::reference();
    for kind in [ModelKind::Twin, ModelKind::Plant] {
        let mut fine = c.solver;
        fine.twin_step_s /= 2.0;
        fine.plant_step_s /= 2.0;
        let a = model::simulate(kind, &c.launcher, &c.solver, &mut ())
            .unwrap()
            .launch_velocity_mps;
        let b = model::simulate(kind, &c.launcher, &fine, &mut ())
            .unwrap()
            .launch_velocity_mps;
        assert!((a - b).abs() / b < 1e-6, "{}: {a} vs {b} m/s", kind.name());
    }
}

#[test]
fn zero_gauge_pressure_gives_no_launch() {
    let c = reference_with(&["cylinder.inflation_pressure_pa=0.0"]);
    for kind in [ModelKind::Twin, ModelKind::Plant] {
        let r = model::simulate(kind, &c.launcher, &c.solver, &mut ());
        assert!(matches!(r, Err(ModelError::NoLaunch { .. })), "{}: {r:?}", kind.name());
    }
}

#[test]
fn frictionless_plant_with_stiff_cable_approaches_the_twin() {
    let base = [
        "friction.slider_rail=0.0",
        "friction.pulley_block=0.0",
        "friction.pulley_bearing=0.0",
        "twin.friction=false",
        "solver.plant_step_s=2e-6",
    ];
    let twin = {
        let c = reference_with(&base);
        model::simulate(ModelKind::Twin, &c.launcher, &c.solver, &mut ()).unwrap()
    };
    let mut gaps = Vec::new();
    for (k, mass) in [("1e6", "0.1"), ("1e8", "0.001")] {
        let mut sets = base.to_vec();
        let (dk, lk, mm) = (
            format!("plant.drive_stiffness_n_per_m={k}"),
            format!("plant.link_stiffness_n_per_m={k}"),
            format!("plant.moving_mass_kg={mass}"),
        );
        sets.extend([dk.as_str(), lk.as_str(), mm.as_str()]);
        let c = reference_with(&sets);
        let plant = model::simulate(ModelKind::Plant, &c.launcher, &c.solver, &mut ()).unwrap();
        gaps.push((plant.launch_velocity_mps - twin.launch_velocity_mps).abs() / twin.launch_velocity_mps);
    }
    assert!(
        gaps[1] < 1e-3,
        "stiff frictionless plant within 0.1 % of the twin: {gaps:?}"
    );
    assert!(gaps[1] < gaps[0], "stiffer is closer: {gaps:?}");
}

#[test]
fn plant_sliders_move_asynchronously() {
    // The paper's Fig. 6: upper and lower slider velocities differ during the launch.
    let c = config::reference();
    let (_, curves) = model::simulate_with_curves(ModelKind::Plant, &c.launcher, &c.solver).unwrap();
    let max_gap = curves
        .samples
        .iter()
        .map(|s| (s.upper_v_mps - s.lower_v_mps).abs())
        .fold(0.0, f64::max);
    assert!(max_gap > 0.2, "largest velocity gap between the sliders: {max_gap} m/s");
}

#[test]
fn launch_ends_at_the_rail_stop_when_it_comes_first() {
    let c = reference_with(&[
        "rail.stop_position_m=2.0",
        "wedge.x_m=[0.0, 2.0]",
        "wedge.slope=[0.15, 0.15]",
    ]);
    let m = model::simulate(ModelKind::Twin, &c.launcher, &c.solver, &mut ()).unwrap();
    assert_eq!(m.end_reason, model::EndReason::RailStop);
    assert!((m.launch_distance_m - 2.0).abs() < 1e-9, "{}", m.launch_distance_m);
}
