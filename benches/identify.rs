//! Speed of `identify` (target: five trials, two free parameters, under 10 s on two cores).
//! The trials come from a lock-step campaign of the virtual launcher whose plant differs from
//! the config (efficiency 0.82, rail friction 4×), built once before timing; `identify` also
//! prints its own run time.

use criterion::{criterion_group, criterion_main, Criterion};
use launchbench::bench::Record;
use launchbench::campaign::{self, Campaign, Unattended};
use launchbench::config::{self, Override};
use launchbench::identify::{self, FitOptions, TrialData, DEFAULT_FREE};
use launchbench::launcher::{LauncherOptions, VirtualLauncher};
use launchbench::lockstep::Lockstep;
use launchbench::replay::{Input, Session};

/// Six firings at 20 kg: 400, 430, 460, 490 and 531 kPa, and a sixth at 450 kPa with 400 N of
/// extra friction (the outlier; a leak would be caught before its release and never fired).
fn session() -> Session {
    let mut plan = String::from("[campaign]\nname = \"bench\"\ncharge_time_s = 0.2\npause_s = 0.2\n");
    for p in [400e3, 430e3, 460e3, 490e3, 531e3, 450e3] {
        plan += &format!("[[trial]]\nuav_mass_kg = 20.0\ninflation_pressure_pa = {p:.1}\n");
    }
    plan += "[criteria]\nlaunch_velocity_min_mps = 0.0\n";
    let plan = campaign::parse_plan("bench-plan.toml", &plan).unwrap();
    let cfg = config::reference();
    let set = |s: &str| s.parse::<Override>().unwrap();
    let plant = config::parse(
        "plant",
        config::REFERENCE_TOML,
        &[set("cylinder.efficiency=0.82"), set("friction.slider_rail=0.02")],
    )
    .unwrap();
    let opts = LauncherOptions {
        charge_time_s: plan.charge_time_s,
        faults: vec!["friction:n=400,firing=6".parse().unwrap()],
        ..LauncherOptions::default()
    };
    let mut ls = Lockstep::new(&cfg, opts.clone());
    ls.launcher = VirtualLauncher::new(&plant.launcher, plant.solver.plant_step_s, &plant.bus, opts);
    let mut campaign = Campaign::new(plan, Box::new(Unattended));
    ls.run_controlled(&mut campaign, 200_000_000_000);
    let inputs = ls
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Raw(f) => Some(Input::Frame(*f)),
            Record::Tick(t) => Some(Input::Tick(*t)),
            Record::UavMass { t_ns, kg } => Some(Input::UavMass { t_ns: *t_ns, kg: *kg }),
            _ => None,
        })
        .collect();
    Session {
        source: "lockstep".into(),
        format: "mcap",
        inputs,
        ..Default::default()
    }
}

fn fits(c: &mut Criterion) {
    let cfg = config::reference();
    let s = session();
    let trials = identify::trials_from_session(&s, &cfg, 1);
    assert_eq!(trials.len(), 6);
    let params = identify::free_params(&cfg, &DEFAULT_FREE.map(String::from)).unwrap();
    let pick = |ns: &[usize]| -> Vec<TrialData> { ns.iter().map(|&n| trials[n - 1].clone()).collect() };
    let (clean, with_outlier) = (pick(&[1, 2, 3, 4, 5]), pick(&[1, 2, 3, 5, 6]));
    let mut g = c.benchmark_group("identify");
    g.sample_size(10);
    g.bench_function("read_6_trials", |b| {
        b.iter(|| identify::trials_from_session(&s, &cfg, 1))
    });
    g.bench_function("5_trials_2_params", |b| {
        b.iter(|| identify::identify(&cfg, &params, &clean, &[], &FitOptions::default()).unwrap())
    });
    g.bench_function("5_trials_2_params_one_outlier", |b| {
        b.iter(|| identify::identify(&cfg, &params, &with_outlier, &[], &FitOptions::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, fits);
criterion_main!(benches);
