//! Helpers of the tests on a real kernel vcan bus (tests/vcan_*.rs, run by scripts/vcan-test:
//! local vcan, or a VM).
//!
//! The bus comes from `LAUNCHBENCH_VCAN`. Unset, each test skips with a message — except under
//! `CI=true`, where a missing bus is a failure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

/// The vcan interface to test on, or `None` (said) where there is none outside CI.
pub fn bus() -> Option<String> {
    match std::env::var("LAUNCHBENCH_VCAN") {
        Ok(b) if !b.is_empty() => Some(b),
        _ if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("CI=true but LAUNCHBENCH_VCAN is not set: the vcan tests must run (scripts/vcan-test)")
        }
        _ => {
            eprintln!("skipping: LAUNCHBENCH_VCAN is not set (run scripts/vcan-test)");
            None
        }
    }
}

/// A single-threaded tokio runtime, for the tests that drive sockets themselves.
pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// `name-PID` in the temporary directory (in the VM a tmpfs: the 9p export is slow to write).
pub fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("{name}-{}", std::process::id()))
}

/// The reference launcher's config, as the argument the commands take.
pub fn reference_config() -> String {
    super::reference().display().to_string()
}

/// Kestrel's config (the second launcher, with a DBC of its own).
pub fn kestrel_config() -> String {
    super::repo("bench-configs/kestrel/kestrel.toml").display().to_string()
}

/// `ip ARGS`, which must succeed.
pub fn ip(args: &[&str]) {
    let s = Command::new("ip").args(args).status().unwrap();
    assert!(s.success(), "ip {args:?}: {s}");
}

/// A vcan of the test's own with an MTU (72: CAN FD; 16: classic only), deleted when dropped.
/// (`ip link add … type vcan` alone makes an FD-capable vcan: mtu 72.)
pub struct OwnVcan(pub String);

impl OwnVcan {
    pub fn create(name: &str, mtu: u32) -> Self {
        let _ = Command::new("ip")
            .args(["link", "del", name])
            .stderr(Stdio::null())
            .status();
        ip(&["link", "add", "dev", name, "type", "vcan"]);
        ip(&["link", "set", name, "mtu", &mtu.to_string()]);
        ip(&["link", "set", name, "up"]);
        OwnVcan(name.to_string())
    }
}

impl Drop for OwnVcan {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["link", "del", &self.0]).status();
    }
}

/// `launchbench inspect FILE --json`, which must succeed.
pub fn inspect_json(path: &Path) -> serde_json::Value {
    let out = super::bin().arg("inspect").arg(path).arg("--json").output().unwrap();
    assert!(
        out.status.success(),
        "inspect: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `launchbench run` on the bus, recording to `rec`, with JSON output and `extra` options;
/// returned once it says it is reading the bus (starting a process from the 9p root under TCG
/// can take over a second, and frames sent before its socket is bound never reach it).
pub fn spawn_run(iface: &str, rec: &Path, extra: &[&str]) -> RunProcess {
    spawn_run_with(iface, &reference_config(), rec, extra)
}

/// [`spawn_run`] with another bench config.
pub fn spawn_run_with(iface: &str, config: &str, rec: &Path, extra: &[&str]) -> RunProcess {
    use std::io::BufRead;
    let mut child = super::bin()
        .args(["run", "--iface", iface, "--config", config, "--json", "--record-file"])
        .arg(rec)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    let stderr = child.stderr.take().unwrap();
    let (ready, is_ready) = std::sync::mpsc::channel();
    // The one progress line a running `run` gives: its JSON summary comes only at the end.
    let want = format!("reading {iface}");
    let stderr = std::thread::spawn(move || {
        let mut text = String::new();
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.starts_with(&want) {
                let _ = ready.send(());
            }
            text.push_str(&line);
            text.push('\n');
        }
        text
    });
    if is_ready.recv_timeout(Duration::from_secs(30)).is_err() {
        let _ = child.kill();
        let _ = child.wait();
        panic!("run never said it was reading {iface}: {}", stderr.join().unwrap());
    }
    eprintln!(
        "run: reading {iface} {} ms after its start",
        started.elapsed().as_millis()
    );
    RunProcess { child, stderr }
}

/// A `launchbench run` process, its stderr read as it comes.
pub struct RunProcess {
    child: Child,
    stderr: std::thread::JoinHandle<String>,
}

impl RunProcess {
    pub fn id(&self) -> u32 {
        self.child.id()
    }

    /// Waits for it to end: its status, stdout, and the whole of its stderr.
    pub fn wait_with_output(self) -> std::io::Result<Output> {
        let out = self.child.wait_with_output()?;
        Ok(Output {
            stderr: self.stderr.join().unwrap_or_default().into_bytes(),
            ..out
        })
    }
}

/// A finished `run --json`'s summary; its exit must be 0 or 1 (a trial flagged or not judged),
/// not an error.
pub fn run_summary(out: &Output) -> serde_json::Value {
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "run exited {:?}: {}{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("run --json ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

/// `launchbench replay FILE --json EXTRA…`: its JSON; its exit must be 0 or 1 (a trial flagged),
/// not an error.
pub fn replay_json(file: &Path, extra: &[&str]) -> serde_json::Value {
    let out = super::bin()
        .arg("replay")
        .arg(file)
        .arg("--json")
        .args(extra)
        .output()
        .unwrap();
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "replay exited {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("replay --json ({e}): {}", String::from_utf8_lossy(&out.stderr)))
}

/// `launchbench sim-launcher` on the bus, firing by itself at `auto_fire` seconds.
pub fn sim_launcher(iface: &str, auto_fire: &str, duration: &str) -> Command {
    sim_launcher_with(iface, &reference_config(), auto_fire, duration)
}

/// [`sim_launcher`] with another bench config (the virtual launcher speaks its map).
pub fn sim_launcher_with(iface: &str, config: &str, auto_fire: &str, duration: &str) -> Command {
    let mut c = super::bin();
    c.args([
        "sim-launcher",
        "--iface",
        iface,
        "--config",
        config,
        "--auto-fire",
        auto_fire,
        "--duration",
        duration,
    ]);
    c
}

/// `launchbench sim-launcher` on the bus for a campaign: charging on command, for `duration`
/// seconds at most, with `faults`.
pub fn sim_launcher_for_campaign(iface: &str, duration: &str, faults: &[&str]) -> Command {
    sim_launcher_for_campaign_with(iface, &reference_config(), duration, faults)
}

/// [`sim_launcher_for_campaign`] with another bench config.
pub fn sim_launcher_for_campaign_with(iface: &str, config: &str, duration: &str, faults: &[&str]) -> Command {
    let mut c = super::bin();
    c.args([
        "sim-launcher",
        "--iface",
        iface,
        "--config",
        config,
        "--charge-time",
        "0.3",
        "--duration",
        duration,
    ]);
    for f in faults {
        c.args(["--fault", f]);
    }
    c
}

/// SIGINT, so sim-launcher prints its summary (its releases) and exits.
pub fn sigint(pid: u32) {
    let _ = Command::new("kill").args(["-INT", &pid.to_string()]).status();
}

// sim-launcher has no JSON output: what it did is read from its stderr, the only account it gives.

/// The launch velocities sim-launcher says its releases had (`… released after T s at V m/s`).
pub fn releases_said(stderr: &[u8]) -> Vec<f64> {
    String::from_utf8_lossy(stderr)
        .lines()
        .filter(|l| l.contains("released after"))
        .filter_map(|l| {
            l.rsplit(" at ")
                .next()
                .and_then(|r| r.strip_suffix(" m/s"))
                .and_then(|v| v.parse().ok())
        })
        .collect()
}

/// The frames sim-launcher says it sent (`sim-launcher: N frames sent, …`).
pub fn sent_by_launcher(stderr: &[u8]) -> u64 {
    let text = String::from_utf8_lossy(stderr);
    let line = text
        .lines()
        .find(|l| l.contains("frames sent"))
        .unwrap_or_else(|| panic!("sim-launcher said: {text}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// `candump -L` on `iface` (at most `count` frames) into `log`, running beside the test.
pub fn candump_to(iface: &str, count: Option<usize>, log: &Path) -> Child {
    let mut c = Command::new("candump");
    c.arg("-L");
    if let Some(n) = count {
        c.args(["-n", &n.to_string()]);
    }
    c.arg(iface)
        .stdout(std::fs::File::create(log).unwrap())
        .spawn()
        .expect("candump (can-utils)")
}

/// The kinds of a trial's flags (a `run`/`replay` trial or an acceptance trial's summary).
pub fn flag_kinds(t: &serde_json::Value) -> Vec<String> {
    t["flags"].as_array().map_or(Vec::new(), |a| {
        a.iter().map(|f| f["kind"].as_str().unwrap_or("").to_string()).collect()
    })
}

/// The flags a stall of the emulated launcher explains: a silence (`sensor_stale`), or for an
/// encoder without a counter a stretch it cannot date (`measurement_invalid`: figures absent).
pub fn only_stall_flags(kinds: &[String]) -> bool {
    kinds.iter().all(|k| k == "sensor_stale" || k == "measurement_invalid")
}
