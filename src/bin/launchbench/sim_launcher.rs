//! `launchbench sim-launcher`: the virtual launcher on a SocketCAN interface.

use crate::common::ConfigArgs;
use anyhow::{Context, Result};
use clap::Args;
use launchbench::launcher::{Fault, LauncherOptions, SensorNoise, VirtualLauncher};
use launchbench::shell::sim;
use launchbench::shell::socketcan::SocketCan;
use std::process::ExitCode;
use std::time::Duration;

/// Emulate the launcher hardware on a CAN bus (for tests and demos without hardware).
///
/// State machine: idle → charging (FIRE_COMMAND charge with a target pressure, or automatically
/// with --auto-fire) → armed → firing (FIRE_COMMAND fire while valid BENCH_PERMITs arrive, or at
/// --auto-fire) → stopped → idle. While firing it integrates the plant model of the config in
/// real time and sends every sensor frame of dbc/launcher.dbc at its cycle time, with rolling
/// counters, the DBC's quantisation and sensor noise.
///
/// Faults: see --fault below and the list after the options.
///
/// Examples:
///   launchbench sim-launcher --iface vcan0 --config bench-configs/reference.toml --auto-fire 1 --duration 3
///   launchbench sim-launcher --iface vcan0 --config bench-configs/reference.toml --auto-fire 1 --fault leak:rate=2,start=1.05
#[derive(Args)]
#[command(verbatim_doc_comment, after_help = launchbench::launcher::FAULT_HELP)]
pub struct SimLauncherArgs {
    /// CAN interface, e.g. vcan0.
    #[arg(long)]
    iface: String,
    #[command(flatten)]
    cfg: ConfigArgs,
    /// Inject a fault (repeatable), KIND[:key=value,...]; kinds listed below.
    #[arg(long = "fault", value_name = "SPEC")]
    faults: Vec<Fault>,
    /// Charge at start and fire at this time (seconds) without commands or permits.
    #[arg(long, value_name = "SECONDS", value_parser = crate::common::seconds)]
    auto_fire: Option<f64>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "SECONDS", value_parser = crate::common::seconds)]
    duration: Option<f64>,
    /// Time to charge from 0 to the target pressure.
    #[arg(long, value_name = "SECONDS", default_value_t = 0.5, value_parser = crate::common::seconds)]
    charge_time: f64,
    /// Pressure sensor noise (standard deviation).
    #[arg(long, value_name = "PA", default_value_t = SensorNoise::default().pressure_pa, value_parser = crate::common::non_negative)]
    pressure_noise: f64,
    /// Encoder noise (standard deviation).
    #[arg(long, value_name = "M", default_value_t = SensorNoise::default().encoder_m, value_parser = crate::common::non_negative)]
    encoder_noise: f64,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn sim_launcher(a: SimLauncherArgs) -> Result<ExitCode> {
    let cfg = a.cfg.load()?;
    crate::common::check_interface(&a.iface)?;
    let opts = LauncherOptions {
        charge_time_s: a.charge_time,
        auto_fire_s: a.auto_fire,
        noise: SensorNoise {
            pressure_pa: a.pressure_noise,
            encoder_m: a.encoder_noise,
            ..SensorNoise::default()
        },
        seed: a.seed,
        faults: a.faults,
        ..LauncherOptions::default()
    };
    // Paced like the in-process virtual launcher: real-time priority where allowed and a short
    // spin before each due time, so a loaded machine stalls it less (the emulator is not the
    // hardware, but the less it stalls the less its stalls look like the launcher's faults).
    let scheduling = launchbench::shell::demo::schedule_virtual_launcher();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let mut sock = SocketCan::open_even_if_down(&a.iface, cfg.bus.fd)?;
        let mut vl = VirtualLauncher::new(&cfg.launcher, cfg.solver.plant_step_s, &cfg.bus, opts);
        let stop = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        let run = sim::drive(
            &mut vl,
            &mut sock,
            a.duration.map(Duration::from_secs_f64),
            stop,
            sim::DriveOptions {
                pacing: sim::Pacing::Spin { spin: sim::DEFAULT_SPIN },
                ..sim::DriveOptions::default()
            },
        )
        .await
        .context("virtual launcher")?;
        for r in vl.releases() {
            eprintln!(
                "sim-launcher: fired at {:.3} s, released after {:.4} s at {:.3} m/s",
                r.fire_t_ns as f64 * 1e-9,
                (r.t_ns - r.fire_t_ns) as f64 * 1e-9,
                r.launch_velocity_mps
            );
        }
        eprintln!(
            "sim-launcher: {} frames sent, {} received, {} send failures, {} late ticks; {scheduling}, paced with a {} µs spin",
            run.frames_sent,
            run.frames_received,
            run.send_errors,
            run.late_ticks,
            sim::DEFAULT_SPIN.as_micros()
        );
        if !run.outages.is_empty() {
            eprintln!(
                "sim-launcher: the bus went away {} time(s); {} frames emitted meanwhile were lost",
                run.outages.len(),
                run.frames_lost_in_outages
            );
            // (Launcher time: since its start.)
            for l in crate::common::outage_lines(&run.outages, run.ran_ns) {
                eprintln!("sim-launcher:   {l}");
            }
        }
        // (Its stalls in launcher seconds, since its start.)
        if let Some(note) = crate::common::stalls_note(&run.stalls) {
            eprintln!("sim-launcher: {note}");
        }
        Ok(ExitCode::SUCCESS)
    })
}
