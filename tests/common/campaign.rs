//! A campaign of the virtual launcher run in lock step and recorded as `accept` would record it.

use launchbench::bench::Record;
use launchbench::campaign::{Campaign, Plan, TrialResult, Unattended};
use launchbench::can::candump;
use launchbench::config::BenchConfig;
use launchbench::launcher::{LauncherOptions, VirtualLauncher};
use launchbench::lockstep::Lockstep;
use launchbench::shell::recorder::{Recorder, RecordingInfo, SessionStats};
use std::path::Path;
use std::time::Duration;

/// The ledger tests' plan: three firings of 20 kg at 400, 460 and 531 kPa, loose launch limits
/// and the paper's twin agreement, under the campaign name `name`.
#[allow(dead_code)]
pub fn three_pressures_plan(name: &str) -> String {
    format!(
        r#"
[campaign]
name = "{name}"
charge_time_s = 0.2
pause_s = 0.2

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 400000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 460000.0

[[trial]]
uav_mass_kg = 20.0
inflation_pressure_pa = 531000.0

[criteria]
launch_velocity_min_mps = 10.0
launch_velocity_max_mps = 40.0
max_twin_velocity_error_rel = 0.01
"#
    )
}

/// What a recorded campaign gave.
pub struct Recorded {
    /// The plant's own launch velocities, per firing.
    pub plant_velocities: Vec<f64>,
    /// The campaign's judged trials, as the live session judged them.
    pub results: Vec<TrialResult>,
}

/// Runs `plan` with the bench on `cfg` against a virtual launcher of `plant`'s physics,
/// recording to `mcap` (with `info`; the plan attached) and, if given, a candump log.
pub fn record(
    cfg: &BenchConfig,
    plant: &BenchConfig,
    plan: Plan,
    opts: LauncherOptions,
    mcap: &Path,
    mut info: RecordingInfo,
    log: Option<&Path>,
) -> Recorded {
    let mut ls = Lockstep::new(cfg, opts.clone());
    ls.launcher = VirtualLauncher::new(&plant.launcher, plant.solver.plant_step_s, &plant.bus, opts);
    info.attachments.push(("plan.toml".into(), plan.text.clone()));
    let rec = Recorder::create(
        mcap,
        info,
        launchbench::protocol::codec().clone(),
        1 << 18,
        Duration::from_millis(100),
    )
    .unwrap();
    let mut log =
        log.map(|p| candump::LogWriter::new(std::io::BufWriter::new(std::fs::File::create(p).unwrap()), "can0"));
    let n = plan.trials.len();
    let mut campaign = Campaign::new(plan, Box::new(Unattended));
    let mut frames = 0u64;
    let mut until = 0;
    loop {
        // In slices, so the recorder's queue keeps up.
        until += 20_000_000;
        let done = ls.run_controlled(&mut campaign, until);
        for r in ls.records.drain(..) {
            if let Record::Raw(f) = &r {
                if let Some(log) = log.as_mut() {
                    log.write(f).unwrap();
                }
                frames += 1;
            }
            rec.push(r);
        }
        std::thread::yield_now();
        if done || until > (n as u64 + 1) * 20_000_000_000 {
            break;
        }
    }
    assert!(campaign.done(), "the campaign finished");
    assert_eq!(rec.dropped(), 0, "the recorder kept up");
    rec.finish(SessionStats {
        frames_received: frames,
        ..Default::default()
    })
    .unwrap();
    if let Some(mut log) = log {
        log.flush().unwrap();
    }
    assert_eq!(ls.launcher.releases().len(), n);
    Recorded {
        plant_velocities: ls.launcher.releases().iter().map(|r| r.launch_velocity_mps).collect(),
        results: campaign.results,
    }
}
