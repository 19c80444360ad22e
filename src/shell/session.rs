//! A live session (a shell): a bus — a SocketCAN interface, or the virtual launcher on an
//! in-process bus — and the bench on it, with its recorder, live view and controller, all
//! given in one [`SessionOptions`]. `run`, `accept` and `demo` are each one of these; they
//! differ only in what they pass.

use crate::bench::Bench;
use crate::campaign::Controller;
use crate::config::BenchConfig;
use crate::launcher::LauncherOptions;
use crate::shell::demo::{VirtualOnBus, VirtualOutcome};
use crate::shell::live::{self, Limits, LoopOptions, RunSummary};
use crate::shell::liveview::LiveView;
use crate::shell::memory::{MemoryBus, MemorySocket};
use crate::shell::recorder::{Recorder, RecorderError, SessionStats};
use crate::shell::sim::Stall;
use crate::shell::socketcan::{self, SocketCan};
use crate::shell::transport::TransportError;
use std::future::Future;

/// Records that may wait for the recorder's writer (and the live view's): deep enough to ride
/// out a slow disk (or an emulated machine) for several seconds at a full bus; each is at most
/// a few dozen bytes.
pub const RECORDER_QUEUE: usize = 1 << 18;

/// A socket's receive buffer: several seconds of a full bus, so that scheduling hiccups delay
/// frames instead of losing them (without CAP_NET_ADMIN the kernel caps it at rmem_max).
const RECEIVE_BUFFER_BYTES: i32 = 4 << 20;

/// Where the bench meets the launcher.
pub enum BusChoice {
    /// A SocketCAN interface, opened even if it is down (the outage is then one from the
    /// start), classic or CAN FD as the config's `[bus] fd` says.
    Socket { iface: String },
    /// The virtual launcher on the in-process `bus`, in real time, on a thread of its own.
    Virtual { bus: MemoryBus, launcher: LauncherOptions },
}

/// Everything a session is made of.
pub struct SessionOptions<'a> {
    pub cfg: &'a BenchConfig,
    pub bus: BusChoice,
    /// The twin's UAV mass (None: the config's `uav.mass_kg`).
    pub uav_mass_kg: Option<f64>,
    pub limits: Limits,
    pub recorder: Option<&'a Recorder>,
    pub view: Option<&'a LiveView>,
    /// Run after each tick (a campaign).
    pub controller: Option<&'a mut dyn Controller>,
}

impl<'a> SessionOptions<'a> {
    /// `cfg`'s bench on `bus`, with the config's UAV mass, without limits, recorder, live view
    /// or controller.
    pub fn new(cfg: &'a BenchConfig, bus: BusChoice) -> Self {
        SessionOptions {
            cfg,
            bus,
            uav_mass_kg: None,
            limits: Limits::default(),
            recorder: None,
            view: None,
            controller: None,
        }
    }
}

/// What a session did.
#[derive(Debug)]
pub struct SessionOutcome {
    pub summary: RunSummary,
    /// The virtual launcher's own account (in-process sessions only).
    pub launcher: Option<VirtualOutcome>,
}

enum Link {
    Socket {
        sock: SocketCan,
        iface: String,
        /// The interface's own drop counter when the session began (where it has one).
        drops_before: Option<u64>,
    },
    Virtual {
        bus: MemoryBus,
        sock: MemorySocket,
        launcher: VirtualOnBus,
        stalls: Option<std::sync::mpsc::Receiver<Stall>>,
    },
}

/// A session whose bus is open: [`Session::run`] runs it.
pub struct Session<'a> {
    cfg: &'a BenchConfig,
    uav_mass_kg: Option<f64>,
    limits: Limits,
    recorder: Option<&'a Recorder>,
    view: Option<&'a LiveView>,
    controller: Option<&'a mut dyn Controller>,
    link: Link,
}

impl<'a> Session<'a> {
    /// Opens the bus (inside a tokio runtime): binds the socket — from here on nothing on the
    /// bus is missed — or starts the virtual launcher.
    pub fn open(opts: SessionOptions<'a>) -> Result<Self, TransportError> {
        let SessionOptions {
            cfg,
            bus,
            uav_mass_kg,
            limits,
            recorder,
            view,
            controller,
        } = opts;
        let link = match bus {
            BusChoice::Socket { iface } => {
                let drops_before = socketcan::interface_rx_drops(&iface);
                let mut sock = SocketCan::open_even_if_down(&iface, cfg.bus.fd)?;
                sock.force_receive_buffer(RECEIVE_BUFFER_BYTES)?;
                Link::Socket {
                    sock,
                    iface,
                    drops_before,
                }
            }
            BusChoice::Virtual { bus, launcher } => {
                let mut launcher = VirtualOnBus::spawn(&bus, cfg, launcher);
                let stalls = launcher.take_stalls();
                // The bench's socket attaches now, before anyone else the caller puts on the bus
                // sends (the demo's operator charges at once): it hears the whole session.
                let sock = bus.socket(1 << 16);
                Link::Virtual {
                    bus,
                    sock,
                    launcher,
                    stalls,
                }
            }
        };
        Ok(Session {
            cfg,
            uav_mass_kg,
            limits,
            recorder,
            view,
            controller,
            link,
        })
    }

    /// Runs the bench until `stop`, the limits, the controller or the source ends it; `on_live`
    /// sees the bench every 100 ms. A virtual launcher is stopped at the end and its account
    /// returned; on an interface, what the interface itself dropped below the socket meanwhile
    /// is added to the summary.
    pub async fn run(
        self,
        stop: impl Future<Output = ()>,
        on_live: impl FnMut(&Bench),
    ) -> Result<SessionOutcome, TransportError> {
        let Session {
            cfg,
            uav_mass_kg,
            limits,
            recorder,
            view,
            controller,
            link,
        } = self;
        let new_bench = || Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), uav_mass_kg);
        match link {
            Link::Socket {
                mut sock,
                iface,
                drops_before,
            } => {
                let opts = LoopOptions {
                    limits,
                    recorder,
                    view,
                    controller: controller.map(|c| c as &mut dyn Controller),
                    ..LoopOptions::new(&crate::shell::unix_time_ns)
                };
                let mut bench = new_bench();
                let mut summary = live::run_bench(&mut sock, &mut bench, opts, stop, on_live).await?;
                if let (Some(before), Some(after)) = (drops_before, socketcan::interface_rx_drops(&iface)) {
                    summary.interface_dropped = after.saturating_sub(before);
                }
                Ok(SessionOutcome {
                    summary,
                    launcher: None,
                })
            }
            Link::Virtual {
                bus,
                mut sock,
                launcher,
                stalls,
            } => {
                let mut bench = new_bench();
                let clock = move || bus.now_ns();
                let opts = LoopOptions {
                    limits,
                    recorder,
                    view,
                    controller: controller.map(|c| c as &mut dyn Controller),
                    launcher_stalls: stalls.as_ref(),
                    ..LoopOptions::new(&clock)
                };
                let summary = live::run_bench(&mut sock, &mut bench, opts, stop, on_live).await?;
                let launcher = launcher.stop().await?;
                Ok(SessionOutcome {
                    summary,
                    launcher: Some(launcher),
                })
            }
        }
    }
}

/// Finishes a session's recording with its counters. One that stopped early on a failed write
/// (a full disk) is not an error here: why is set in the summary (`recording_incomplete`), and
/// the session's verdicts still count.
pub fn finish_recording(rec: Recorder, summary: &mut RunSummary) -> Result<(), RecorderError> {
    let stats = SessionStats {
        frames_received: summary.frames_received,
        frames_dropped: summary.frames_dropped,
        ..Default::default()
    };
    match rec.finish(stats) {
        Ok(_) => Ok(()),
        Err(e @ RecorderError::Incomplete { .. }) => {
            summary.recording_incomplete = Some(e.to_string());
            Ok(())
        }
        Err(e) => Err(e),
    }
}
