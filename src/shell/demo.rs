//! The virtual launcher on an in-process bus, in real time ([`VirtualOnBus`]: what a session's
//! [`BusChoice::Virtual`] runs, for `demo` and `accept --iface virtual`), and the demo itself:
//! launcher, operator and bench in one process, and its verdict ([`judge_demo`]).

use crate::bench::{FlagKind, TrialSummary};
use crate::config::BenchConfig;
use crate::launcher::{Fault, LauncherOptions, VirtualLauncher};
use crate::protocol::{FireCommand, LauncherState};
use crate::shell::live::{flagged, Limits, RunSummary};
use crate::shell::liveview::LiveView;
use crate::shell::memory::MemoryBus;
use crate::shell::recorder::Recorder;
use crate::shell::session::{BusChoice, Session, SessionOptions};
use crate::shell::sim;
use crate::shell::transport::{FrameSink, FrameSource, TransportError};
use std::time::{Duration, Instant};

/// The demo's plan: firings, and the fault of the second one.
#[derive(Debug, Clone)]
pub struct DemoPlan {
    pub firings: usize,
    /// Fault active from the second firing on (launcher time), e.g. a leak.
    pub fault: Option<String>,
    /// Earliest launcher time of the second firing.
    pub second_fire_s: f64,
}

impl Default for DemoPlan {
    fn default() -> Self {
        DemoPlan {
            firings: 2,
            fault: Some("leak:rate=1.5,start=3.0".into()),
            second_fire_s: 3.0,
        }
    }
}

/// The whole pipeline in one process: virtual launcher (plant), operator, bench (twin).
pub async fn demo(
    cfg: &BenchConfig,
    recorder: Option<&Recorder>,
    view: Option<&LiveView>,
    plan: DemoPlan,
) -> Result<(RunSummary, VirtualOutcome), TransportError> {
    let mut faults: Vec<Fault> = Vec::new();
    if let Some(f) = &plan.fault {
        faults.push(f.parse().map_err(|e: String| TransportError::Io {
            iface: "demo".into(),
            context: "fault",
            source: std::io::Error::other(e),
        })?);
    }
    let bus = MemoryBus::new();
    let launcher = LauncherOptions {
        faults,
        ..LauncherOptions::default()
    };
    let session = Session::open(SessionOptions {
        limits: Limits {
            trials: Some(plan.firings),
            duration: Some(Duration::from_secs(30)),
        },
        recorder,
        view,
        ..SessionOptions::new(
            cfg,
            BusChoice::Virtual {
                bus: bus.clone(),
                launcher,
            },
        )
    })?;
    // The operator: charge, fire when armed, again after the launcher is back to idle.
    let mut op = bus.socket(4096);
    let target = cfg.launcher.cylinder.inflation_pressure_pa;
    let firings = plan.firings;
    let second_fire_s = plan.second_fire_s;
    let map = cfg.bus.clone();
    let operator = tokio::spawn(async move {
        let start = Instant::now();
        let mut fired = 0usize;
        let mut last_state = None;
        op.send(&FireCommand::charge(target, 0.0).to_frame()).await?;
        let mut charged = true;
        while fired < firings {
            let Some(f) = op.recv().await? else { break };
            let Some(state) = map.state_of_frame(&f.frame).map(Some) else {
                continue;
            };
            if state == last_state {
                continue;
            }
            last_state = state;
            match state {
                Some(LauncherState::Armed) => {
                    // Permits arrive every 10 ms; give the launcher a few.
                    tokio::time::sleep(Duration::from_millis(40)).await;
                    op.send(&FireCommand::fire().to_frame()).await?;
                    fired += 1;
                    charged = false;
                }
                Some(LauncherState::Idle) if fired > 0 && !charged && fired < firings => {
                    let wait = second_fire_s - start.elapsed().as_secs_f64() - 0.6;
                    if wait > 0.0 {
                        tokio::time::sleep(Duration::from_secs_f64(wait)).await;
                    }
                    op.send(&FireCommand::charge(target, 0.0).to_frame()).await?;
                    charged = true;
                }
                _ => {}
            }
        }
        Ok::<usize, TransportError>(fired)
    });
    let outcome = session.run(std::future::pending(), |_| {}).await;
    // The operator may still wait for a state frame that will not come.
    operator.abort();
    let _ = operator.await;
    let outcome = outcome?;
    Ok((outcome.summary, outcome.launcher.unwrap_or_default()))
}

/// The demo's verdict on its two firings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DemoVerdict {
    /// The nominal firing passed and the faulty one was flagged.
    pub pass: bool,
    /// The nominal firing's only flags were sensor silences inside the virtual launcher's own
    /// stalls, and it was taken as passed.
    pub nominal_excused: bool,
}

/// Judges the demo: its nominal firing must pass and its faulty one be flagged. A sensor
/// silence inside one of the virtual launcher's stalls is this machine's doing, not the
/// launcher's ([`VirtualOutcome::explains`]): it stays in the summary and the recording, but
/// does not fail the nominal firing (nor make the faulty one flagged). Any other number of
/// trials than two fails.
pub fn judge_demo(trials: &[TrialSummary], launcher: &VirtualOutcome) -> DemoVerdict {
    let real = |t: &TrialSummary| t.flags.iter().any(|f| !launcher.explains(f));
    let [nominal, faulty] = trials else {
        return DemoVerdict {
            pass: false,
            nominal_excused: false,
        };
    };
    DemoVerdict {
        pass: !real(nominal) && real(faulty),
        nominal_excused: flagged(nominal) && !real(nominal),
    }
}

/// The virtual launcher in real time on an in-process bus, on a thread of its own (as separate
/// hardware would be): sharing the bench's runtime, it would wait whenever the bench's worker
/// is busy, and its frames would come late and in bursts.
///
/// Its thread asks for real-time priority ([`VIRTUAL_LAUNCHER_PRIORITY`], `SCHED_FIFO`) and
/// paces its 1 ms loop with a short spin before each due time ([`sim::Pacing::Spin`]), so
/// this machine's scheduling stalls it far less; where the priority is not permitted it runs
/// at normal priority and says so ([`VirtualOutcome::scheduling`]). Each stall it still has is
/// reported as it happens ([`VirtualOnBus::take_stalls`]) for the bench to record and the
/// campaign to take into account.
pub struct VirtualOnBus {
    done: tokio::sync::watch::Sender<bool>,
    thread: std::thread::JoinHandle<VirtualOutcome>,
    stalls: Option<std::sync::mpsc::Receiver<sim::Stall>>,
}

/// The virtual launcher thread's `SCHED_FIFO` priority: above every normal thread, well below
/// the kernel's own real-time threads (and below `run --rt`'s default, 50).
pub const VIRTUAL_LAUNCHER_PRIORITY: i32 = 20;

/// What the virtual launcher did: its releases (ground truth), and where this machine did not
/// run it for a while (its sensors were silent then: a `sensor_stale` flag there is the
/// machine's, not the bench's), on the bus's clock like the bench's records.
#[derive(Debug, Clone, Default)]
pub struct VirtualOutcome {
    pub releases: Vec<crate::launcher::Release>,
    pub stalls: Vec<sim::Stall>,
    /// How its thread was scheduled: `SCHED_FIFO` or why not.
    pub scheduling: String,
    /// How long it ran (ns).
    pub ran_ns: u64,
}

impl VirtualOutcome {
    /// Whether `flag` is this machine's doing rather than the launcher's: a sensor silence
    /// that began inside one of the stretches where the launcher's loop did not run (or within
    /// the 2 ms before it noticed).
    pub fn explains(&self, flag: &crate::bench::Flag) -> bool {
        flag.kind == FlagKind::SensorStale && crate::campaign::stall_explaining(flag, &self.stalls).is_some()
    }

    /// Its stalls per minute of running.
    pub fn stalls_per_minute(&self) -> f64 {
        if self.ran_ns == 0 {
            return 0.0;
        }
        self.stalls.len() as f64 * 60e9 / self.ran_ns as f64
    }
    /// The line `demo` and `accept` print about it: scheduling, stalls, stalls per minute.
    pub fn pacing_line(&self) -> String {
        format!(
            "virtual launcher: {}; {} stall(s) of {:.0} ms or more in {:.1} s ({:.1} per minute)",
            self.scheduling,
            self.stalls.len(),
            sim::STALL_NS as f64 * 1e-6,
            self.ran_ns as f64 * 1e-9,
            self.stalls_per_minute()
        )
    }
}

/// Asks for real-time priority ([`VIRTUAL_LAUNCHER_PRIORITY`]) for the calling thread, the
/// virtual launcher's; says how it is scheduled (`SCHED_FIFO`, or normal priority and why).
pub fn schedule_virtual_launcher() -> String {
    match crate::shell::rt::set_fifo(VIRTUAL_LAUNCHER_PRIORITY) {
        Ok(()) => format!("SCHED_FIFO priority {VIRTUAL_LAUNCHER_PRIORITY}"),
        Err(e) => format!("normal priority ({e})"),
    }
}

impl VirtualOnBus {
    pub fn spawn(bus: &MemoryBus, cfg: &BenchConfig, opts: LauncherOptions) -> Self {
        let mut sock = bus.socket(4096);
        let clock = bus.clone();
        let mut vl = VirtualLauncher::new(&cfg.launcher, cfg.solver.plant_step_s, &cfg.bus, opts);
        let (done, mut rx) = tokio::sync::watch::channel(false);
        let (stall_tx, stall_rx) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("virtual-launcher".into())
            .spawn(move || {
                let scheduling = schedule_virtual_launcher();
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .expect("a runtime for the virtual launcher");
                // The launcher's own clock starts here; the bus's started earlier.
                let started_ns = clock.now_ns();
                let opts = sim::DriveOptions {
                    pacing: sim::Pacing::Spin {
                        spin: sim::DEFAULT_SPIN,
                    },
                    stalls: Some(stall_tx),
                    stall_offset_ns: started_ns,
                };
                let run = rt.block_on(async {
                    let stop = async move {
                        let _ = rx.wait_for(|d| *d).await;
                    };
                    sim::drive(&mut vl, &mut sock, None, stop, opts)
                        .await
                        .unwrap_or_default()
                });
                VirtualOutcome {
                    scheduling: format!(
                        "{scheduling}, 1 ms loop paced with a {} µs spin",
                        sim::DEFAULT_SPIN.as_micros()
                    ),
                    ran_ns: run.ran_ns,
                    releases: vl.releases().to_vec(),
                    stalls: run
                        .stalls
                        .iter()
                        .map(|s| sim::Stall {
                            from_ns: s.from_ns + started_ns,
                            to_ns: s.to_ns + started_ns,
                        })
                        .collect(),
                }
            })
            .expect("spawning the virtual launcher thread");
        VirtualOnBus {
            done,
            thread,
            stalls: Some(stall_rx),
        }
    }

    /// Its stalls (bench clock) as it reports them, each before the frames it sent after it;
    /// once (then None).
    pub fn take_stalls(&mut self) -> Option<std::sync::mpsc::Receiver<sim::Stall>> {
        self.stalls.take()
    }

    /// Stops it; returns what it did.
    pub async fn stop(self) -> Result<VirtualOutcome, TransportError> {
        let _ = self.done.send(true);
        let thread = self.thread;
        tokio::task::spawn_blocking(move || thread.join())
            .await
            .ok()
            .and_then(Result::ok)
            .ok_or_else(|| TransportError::Io {
                iface: "memory".into(),
                context: "virtual launcher thread",
                source: std::io::Error::other("the virtual launcher thread panicked"),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::monitor::Severity;
    use crate::bench::{Flag, Residuals, Verdict};

    fn flag(kind: FlagKind, t_ns: u64) -> Flag {
        Flag {
            trial: 1,
            kind,
            severity: Severity::Warn,
            t_ns,
            since_release_s: 0.0,
            detail: String::new(),
            cause: String::new(),
            deviation: None,
            statistic: None,
            threshold: None,
        }
    }

    fn trial(flags: Vec<Flag>) -> TrialSummary {
        TrialSummary {
            trial: 1,
            release_t_ns: 0,
            verdict: if flags.is_empty() { Verdict::Ok } else { Verdict::Warn },
            flags,
            invalid: None,
            inflation_pressure_pa: 531e3,
            inflation_pressure_u_pa: 1e3,
            ambient_pressure_pa: 101_325.0,
            uav_mass_kg: 20.0,
            launch_velocity_mps: 27.0,
            launch_velocity_u_mps: 0.01,
            twin_launch_velocity_mps: 27.0,
            max_overload_g: 18.0,
            max_overload_u_g: 0.3,
            twin_max_overload_g: 18.0,
            launch_time_s: 0.22,
            launch_time_u_s: 0.0006,
            twin_launch_time_s: 0.22,
            acceleration_fluctuation_mps2: 0.0,
            largest_residuals: Residuals::default(),
            largest_residuals_u: Residuals::default(),
            detectors: Vec::new(),
            causes: Vec::new(),
        }
    }

    #[test]
    fn the_demo_passes_when_the_nominal_firing_passes_and_the_faulty_one_is_flagged() {
        let stalled = VirtualOutcome {
            stalls: vec![sim::Stall {
                from_ns: 1_000_000_000,
                to_ns: 1_004_000_000,
            }],
            ..Default::default()
        };
        let pressure = || flag(FlagKind::Pressure, 3_100_000_000);
        // A silence inside the stall: this machine's, not the launcher's.
        let excused = || flag(FlagKind::SensorStale, 1_002_000_000);
        let v = judge_demo(&[trial(vec![]), trial(vec![pressure()])], &stalled);
        assert_eq!(
            v,
            DemoVerdict {
                pass: true,
                nominal_excused: false
            }
        );
        let v = judge_demo(&[trial(vec![excused()]), trial(vec![pressure()])], &stalled);
        assert_eq!(
            v,
            DemoVerdict {
                pass: true,
                nominal_excused: true
            }
        );
        // The same silence without a stall to explain it fails the nominal firing.
        let v = judge_demo(
            &[trial(vec![excused()]), trial(vec![pressure()])],
            &VirtualOutcome::default(),
        );
        assert!(!v.pass && !v.nominal_excused, "{v:?}");
        // A faulty firing flagged only inside a stall was not caught.
        let v = judge_demo(&[trial(vec![]), trial(vec![excused()])], &stalled);
        assert!(!v.pass, "{v:?}");
        let v = judge_demo(&[trial(vec![pressure()]), trial(vec![pressure()])], &stalled);
        assert!(!v.pass, "a flagged nominal firing fails");
        for trials in [
            vec![],
            vec![trial(vec![])],
            vec![trial(vec![]), trial(vec![pressure()]), trial(vec![])],
        ] {
            assert!(!judge_demo(&trials, &stalled).pass, "{} trials", trials.len());
        }
    }
}
