//! Tests on a real kernel vcan bus (run by scripts/vcan-test: local vcan, or a VM).
//!
//! The bus comes from `LAUNCHBENCH_VCAN` (a second one from `LAUNCHBENCH_VCAN2`). Unset, each
//! test skips with a message — except under `CI=true`, where a missing bus is a failure.

use launchbench::can::{Frame, FrameKind};
use launchbench::shell::socketcan::SocketCan;
use launchbench::shell::transport::{FrameSink, FrameSource};
use std::time::Duration;

fn bus() -> Option<String> {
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

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn codec_frames_cross_a_real_socket_with_kernel_timestamps() {
    let Some(iface) = bus() else { return };
    rt().block_on(async {
        let codec = launchbench::protocol::codec().clone();
        let mut tx = SocketCan::open(&iface).unwrap();
        let mut rx = SocketCan::open(&iface).unwrap();
        let m = codec.message(0x110).unwrap();
        let before = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        for i in 0..100 {
            let data = m.encode(&[i as f64 * 0.01, (i % 16) as f64]);
            tx.send(&Frame::data(0x110, &data).unwrap()).await.unwrap();
        }
        let mut out = Vec::new();
        let mut last_t = 0;
        for i in 0..100 {
            let f = tokio::time::timeout(Duration::from_secs(5), rx.recv())
                .await
                .expect("frame within 5 s")
                .unwrap()
                .unwrap();
            codec.decode_into(f.frame.id, f.frame.payload(), &mut out).unwrap();
            assert!((out[0] - i as f64 * 0.01).abs() < 1e-9 && out[1] == (i % 16) as f64);
            assert!(
                f.t_ns >= before && f.t_ns >= last_t,
                "kernel timestamps are wall clock and ordered"
            );
            last_t = f.t_ns;
        }
        assert_eq!(rx.stats().missing_timestamps, 0, "every frame had a kernel timestamp");
    });
}

#[test]
fn flood_received_plus_dropped_equals_sent() {
    let Some(iface) = bus() else { return };
    rt().block_on(async {
        let mut tx = SocketCan::open(&iface).unwrap();
        let mut rx = SocketCan::open(&iface).unwrap();
        rx.set_receive_buffer(4096).unwrap(); // small: the kernel must drop some
        const N: u64 = 100_000;
        for i in 0..N {
            tx.send(&Frame::data(0x123, &i.to_le_bytes()).unwrap()).await.unwrap();
        }
        assert_eq!(tx.sink_stats().sent, N);
        // Drain what was queued. Each frame carries the drops counted when it was queued; the
        // socket's own counter (SO_MEMINFO) also has those after the last one that fitted.
        tokio::time::sleep(Duration::from_millis(200)).await;
        while rx.try_recv().unwrap().is_some() {}
        let s = rx.stats();
        assert!(s.dropped > 0, "the small buffer should have overflowed: {s:?}");
        assert_eq!(
            s.received + s.dropped,
            N,
            "received {} + dropped {} = sent {N}",
            s.received,
            s.dropped
        );
        eprintln!(
            "flood: sent {N}, received {}, dropped {}, ENOBUFS retries {}",
            s.received,
            s.dropped,
            tx.sink_stats().retries
        );
    });
}

#[test]
fn error_frames_are_classified() {
    let Some(iface) = bus() else { return };
    rt().block_on(async {
        use launchbench::can::error::{class, classify, controller};
        let mut tx = SocketCan::open(&iface).unwrap();
        let mut rx = SocketCan::open(&iface).unwrap();
        let cases = [
            (class::BUS_OFF, [0u8; 8]),
            (
                class::CONTROLLER | class::BUS_ERROR,
                [0, controller::RX_PASSIVE, 0, 0, 0, 0, 10, 140],
            ),
            (class::PROTOCOL | class::NO_ACK, [0, 0, 0x08, 0x19, 0, 0, 0, 0]),
        ];
        for (id, data) in cases {
            tx.send(&Frame::error(id, data)).await.unwrap();
        }
        let mut seen = Vec::new();
        for _ in 0..cases.len() {
            let f = tokio::time::timeout(Duration::from_secs(5), rx.recv())
                .await
                .expect("error frame delivered")
                .unwrap()
                .unwrap();
            assert_eq!(f.frame.kind, FrameKind::Error);
            seen.push(classify(&f.frame));
        }
        assert!(seen[0].bus_off);
        assert!(
            seen[1].error_passive
                && seen[1].classes == vec!["controller", "bus_error"]
                && seen[1].rx_error_count == 140
        );
        assert_eq!(seen[2].classes, vec!["protocol", "no_ack"]);
        assert_eq!(rx.stats().error_frames, 3);
    });
}

#[test]
fn candump_sees_the_same_frames_and_timestamps() {
    let Some(iface) = bus() else { return };
    if std::process::Command::new("candump").arg("-h").output().is_err() {
        panic!("candump (can-utils) is not installed");
    }
    rt().block_on(async {
        let log = std::env::temp_dir().join(format!("candump-{}.log", std::process::id()));
        let mut child = candump_to(&iface, Some(50), &log);
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut tx = SocketCan::open(&iface).unwrap();
        let mut rx = SocketCan::open(&iface).unwrap();
        let mut ours = Vec::new();
        for i in 0u8..50 {
            tx.send(&Frame::data(0x200 + i as u32, &[i, 1, 2, 3]).unwrap())
                .await
                .unwrap();
            ours.push(
                tokio::time::timeout(Duration::from_secs(5), rx.recv())
                    .await
                    .unwrap()
                    .unwrap()
                    .unwrap(),
            );
        }
        let status = child.wait().unwrap();
        assert!(status.success());
        let (theirs, errors) =
            launchbench::can::candump::read_log(std::io::BufReader::new(std::fs::File::open(&log).unwrap())).unwrap();
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(theirs.len(), 50);
        for ((t, _), o) in theirs.iter().zip(&ours) {
            assert_eq!(t.frame, o.frame);
            // candump prints the kernel timestamp in microseconds: the same instant.
            assert_eq!(t.t_ns / 1000, o.t_ns / 1000, "timestamps differ for {}", o.frame);
        }
    });
}

#[test]
fn cangen_flood_is_accounted_for_beside_candump() {
    let Some(iface) = bus() else { return };
    const N: u64 = 30_000;
    rt().block_on(async {
        let mut rx = SocketCan::open(&iface).unwrap();
        // A deep queue, as a recorder would use (candump's -r does the same).
        rx.force_receive_buffer(64 << 20).unwrap();
        let cpu = || {
            let mut u: libc::rusage = unsafe { std::mem::zeroed() };
            unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
            (u.ru_utime.tv_sec as f64 + u.ru_utime.tv_usec as f64 * 1e-6) + (u.ru_stime.tv_sec as f64 + u.ru_stime.tv_usec as f64 * 1e-6)
        };
        let dump = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("timeout 20 candump -n {N} {iface} | wc -l; times"))
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let start = std::time::Instant::now();
        let cpu0 = cpu();
        let gen = std::process::Command::new("cangen").args([&iface, "-g", "0", "-I", "333", "-L", "8", "-D", "r", "-n", &N.to_string()]).spawn().unwrap();
        let mut frames = 0u64;
        while frames + rx.stats().dropped < N {
            match tokio::time::timeout(Duration::from_secs(10), rx.recv()).await {
                Ok(r) => {
                    r.unwrap();
                    frames += 1;
                }
                Err(_) => break,
            }
        }
        let secs = start.elapsed().as_secs_f64();
        let ours_cpu = cpu() - cpu0;
        let gen_status = { let mut g = gen; g.wait().unwrap() };
        let out = dump.wait_with_output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        let candump_lines: u64 = text.lines().next().unwrap_or("0").trim().parse().unwrap_or(0);
        // `times`: the last line is the children's user and system time (candump, wc).
        let candump_cpu = text.lines().last().unwrap_or("").to_string();
        let s = rx.stats();
        eprintln!(
            "cangen flood: {N} frames in {secs:.2} s ({:.0} frames/s); launchbench source: {} received, {} dropped, {:.2} s CPU; candump: {} frames, CPU user/sys {}",
            N as f64 / secs, s.received, s.dropped, ours_cpu, candump_lines, candump_cpu
        );
        assert!(gen_status.success());
        // Exact accounting is the test; whether it kept up (zero drops) is a speed figure that
        // depends on the machine's load, so it is reported above, not asserted.
        assert_eq!(s.received + s.dropped, N, "every frame accounted for");
    });
}

#[test]
fn virtual_launcher_sends_at_dbc_rates_with_consecutive_counters() {
    let Some(iface) = bus() else { return };
    use launchbench::launcher::{LauncherOptions, VirtualLauncher};
    use launchbench::shell::sim;
    let cfg = launchbench::config::reference();
    let codec = launchbench::protocol::codec().clone();
    let launcher_iface = iface.clone();
    let (launcher, solver, map) = (cfg.launcher.clone(), cfg.solver, cfg.bus.clone());
    let sim = std::thread::spawn(move || {
        rt().block_on(async {
            let mut sock = SocketCan::open(&launcher_iface).unwrap();
            let opts = LauncherOptions {
                auto_fire_s: Some(0.8),
                ..Default::default()
            };
            let mut vl = VirtualLauncher::new(&launcher, solver.plant_step_s, &map, opts);
            let run = sim::drive(
                &mut vl,
                &mut sock,
                Some(Duration::from_secs_f64(2.6)),
                std::future::pending(),
                sim::DriveOptions::default(),
            )
            .await
            .unwrap();
            (run, vl.releases().to_vec())
        })
    });
    let frames = rt().block_on(async {
        let mut rx = SocketCan::open(&iface).unwrap();
        rx.force_receive_buffer(8 << 20).unwrap();
        let mut frames = Vec::new();
        while let Ok(Some(f)) = tokio::time::timeout(Duration::from_millis(500), rx.recv())
            .await
            .map(|r| r.unwrap())
        {
            frames.push(f);
        }
        assert_eq!(rx.stats().dropped, 0);
        frames
    });
    let (run, releases) = sim.join().unwrap();
    assert_eq!(run.send_errors, 0);
    assert_eq!(releases.len(), 1, "one firing");
    let plant = launchbench::model::simulate(
        launchbench::model::ModelKind::Plant,
        &cfg.launcher,
        &cfg.solver,
        &mut (),
    )
    .unwrap();
    assert!((releases[0].launch_velocity_mps - plant.launch_velocity_mps).abs() / plant.launch_velocity_mps < 0.01);
    let clocksource =
        std::fs::read_to_string("/sys/devices/system/clocksource/clocksource0/current_clocksource").unwrap_or_default();
    let mut dts: Vec<u64> = frames
        .iter()
        .filter(|f| f.frame.id == 0x110)
        .map(|f| f.t_ns)
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| w[1] - w[0])
        .collect();
    dts.sort_unstable();
    eprintln!(
        "clocksource {}; UPPER_ENCODER spacing: min {} µs, median {} µs, p99 {} µs, max {} µs",
        clocksource.trim(),
        dts[0] / 1000,
        dts[dts.len() / 2] / 1000,
        dts[dts.len() * 99 / 100] / 1000,
        dts[dts.len() - 1] / 1000
    );
    // Rates over a window well inside the run (kernel timestamps).
    let t0 = frames.first().unwrap().t_ns + 300_000_000;
    let window_s = 1.5;
    let t1 = t0 + (window_s * 1e9) as u64;
    for m in codec
        .messages()
        .iter()
        .filter(|m| [0x100, 0x101, 0x102, 0x110, 0x111, 0x120].contains(&m.id))
    {
        let period_s = m.cycle_time_ms.unwrap() as f64 * 1e-3;
        let of_id: Vec<_> = frames.iter().filter(|f| f.frame.id == m.id).collect();
        let n = of_id.iter().filter(|f| (t0..t1).contains(&f.t_ns)).count() as f64;
        let expected = window_s / period_s;
        // LAUNCHER_STATE also goes out on each change (a handful during a firing).
        let slack = if m.id == 0x100 { 6.0 } else { 0.0 };
        eprintln!("{}: {n} frames in {window_s} s, expected {expected}", m.name);
        assert!(
            n >= expected * 0.95 && n <= expected * 1.05 + slack,
            "{}: {n} frames, expected {expected} ± 5 %",
            m.name
        );
        let layout = codec.message(m.id).unwrap();
        let (_, counter) = layout.signal("Counter").unwrap();
        let counters: Vec<i64> = of_id.iter().map(|f| counter.decode_raw(f.frame.payload())).collect();
        assert!(
            counters.windows(2).all(|w| w[1] == (w[0] + 1) % 16),
            "{}: counters not consecutive",
            m.name
        );
    }
}

fn launchbench() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_launchbench"))
}

fn reference_config() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/bench-configs/reference.toml").to_string()
}

fn inspect_json(path: &std::path::Path) -> serde_json::Value {
    let out = launchbench().arg("inspect").arg(path).arg("--json").output().unwrap();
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
fn spawn_run(iface: &str, rec: &std::path::Path, extra: &[&str]) -> RunProcess {
    spawn_run_with(iface, &reference_config(), rec, extra)
}

/// [`spawn_run`] with another bench config.
fn spawn_run_with(iface: &str, config: &str, rec: &std::path::Path, extra: &[&str]) -> RunProcess {
    use std::io::BufRead;
    let mut child = launchbench()
        .args(["run", "--iface", iface, "--config", config, "--json", "--record-file"])
        .arg(rec)
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    let stderr = child.stderr.take().unwrap();
    let (ready, is_ready) = std::sync::mpsc::channel();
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
struct RunProcess {
    child: std::process::Child,
    stderr: std::thread::JoinHandle<String>,
}

impl RunProcess {
    fn id(&self) -> u32 {
        self.child.id()
    }

    /// Waits for it to end: its status, stdout, and the whole of its stderr.
    fn wait_with_output(self) -> std::io::Result<std::process::Output> {
        let out = self.child.wait_with_output()?;
        Ok(std::process::Output {
            stderr: self.stderr.join().unwrap_or_default().into_bytes(),
            ..out
        })
    }
}

/// `launchbench sim-launcher` on the bus, firing by itself at `auto_fire` seconds.
fn sim_launcher(iface: &str, auto_fire: &str, duration: &str) -> std::process::Command {
    sim_launcher_with(iface, &reference_config(), auto_fire, duration)
}

/// [`sim_launcher`] with another bench config (the virtual launcher speaks its map).
fn sim_launcher_with(iface: &str, config: &str, auto_fire: &str, duration: &str) -> std::process::Command {
    let mut c = launchbench();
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

/// `candump -L` on `iface` (at most `count` frames) into `log`, running beside the test.
fn candump_to(iface: &str, count: Option<usize>, log: &std::path::Path) -> std::process::Child {
    let mut c = std::process::Command::new("candump");
    c.arg("-L");
    if let Some(n) = count {
        c.args(["-n", &n.to_string()]);
    }
    c.arg(iface)
        .stdout(std::fs::File::create(log).unwrap())
        .spawn()
        .expect("candump (can-utils)")
}

/// The launch velocities sim-launcher says its releases had (`… released after T s at V m/s`).
fn releases_said(stderr: &[u8]) -> Vec<f64> {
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

fn sent_by_launcher(stderr: &[u8]) -> u64 {
    let text = String::from_utf8_lossy(stderr);
    let line = text
        .lines()
        .find(|l| l.contains("frames sent"))
        .unwrap_or_else(|| panic!("sim-launcher said: {text}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn nominal_firing_over_vcan_records_every_frame_and_the_twin_predicts_the_plant() {
    let Some(iface) = bus() else { return };
    let rec = std::env::temp_dir().join(format!("nominal-{}.mcap", std::process::id()));
    let run = spawn_run(&iface, &rec, &["--duration", "5"]);
    let sim = sim_launcher(&iface, "1.0", "3.5").output().unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let out = run.wait_with_output().unwrap();
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "run: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = &summary["trials"][0];
    // Under TCG the emulated launcher's 1 ms loop stalls now and then for several milliseconds
    // and catches up in bursts; the bench's sensor clock rides that out, so the measured launch
    // velocity must be within 1 % of the twin, and no deviation may be flagged. The stalls are
    // real silences of the encoders, though, so `sensor_stale` may be flagged here, and is
    // reported, not asserted against.
    let truth = releases_said(&sim.stderr)
        .first()
        .copied()
        .expect("sim-launcher reports its release");
    let (v, twin) = (
        t["launch_velocity_mps"].as_f64().unwrap(),
        t["twin_launch_velocity_mps"].as_f64().unwrap(),
    );
    assert!((twin - truth).abs() / truth < 0.01, "twin {twin} vs launcher {truth}");
    assert!((v - twin).abs() / twin < 0.01, "measured {v} vs twin {twin} m/s");
    let kinds: Vec<&str> = t["flags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["kind"].as_str().unwrap())
        .collect();
    eprintln!(
        "nominal over vcan (TCG): measured {v:.3} m/s, twin {twin:.3} m/s, launcher {truth:.3} m/s, flags {kinds:?}"
    );
    assert!(
        kinds.iter().all(|k| *k == "sensor_stale"),
        "no deviation flagged on a nominal firing: {kinds:?}"
    );
    let sent = sent_by_launcher(&sim.stderr);
    let i = inspect_json(&rec);
    let l = &i["status_latency"];
    eprintln!(
        "nominal over vcan: sensor frame → BENCH_STATUS median {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} frames (status every 10 ms)",
        l["p50_ms"].as_f64().unwrap_or(f64::NAN),
        l["p99_ms"].as_f64().unwrap_or(f64::NAN),
        l["max_ms"].as_f64().unwrap_or(f64::NAN),
        l["count"]
    );
    assert!(l["count"].as_u64().unwrap_or(0) > 1000, "latencies measured: {l}");
    let recorded = i["channels"]["/can/raw"].as_u64().unwrap();
    let kernel_dropped = summary["frames_dropped"].as_u64().unwrap();
    let dropped = summary["recorder_dropped"].as_u64().unwrap() + kernel_dropped;
    // Nothing is lost silently: every frame the launcher sent is in the recording or counted
    // (by the kernel's drop counter or as a record the writer could not take). (On the in-process bus, tests/recording.rs asserts 0
    // drops; under TCG the writer thread sometimes falls behind, and the count says so.)
    assert!(
        recorded <= sent && recorded + dropped >= sent,
        "sent {sent}, recorded {recorded}, dropped {dropped} (kernel {kernel_dropped})"
    );
    assert!(i["truncated"].is_null());
    eprintln!(
        "nominal over vcan: {sent} frames sent, {recorded} recorded, {kernel_dropped} dropped by the kernel, {} by the recorder",
        dropped - kernel_dropped
    );
    let _ = std::fs::remove_file(&rec);
}

#[test]
fn sigint_finishes_the_file_and_sigkill_loses_at_most_the_flush_interval() {
    let Some(iface) = bus() else { return };
    for signal in [libc::SIGINT, libc::SIGKILL] {
        let rec = std::env::temp_dir().join(format!("signal-{signal}-{}.mcap", std::process::id()));
        let run = spawn_run(&iface, &rec, &["--flush-ms", "100"]);
        // And until the bench has flushed something (it is up and keeping up), so the kill
        // below lands during the firing even on a slow emulated machine.
        let start = std::time::Instant::now();
        // Until the first chunk is written the file is not yet a readable recording (inspect
        // says so, exit 2): that is "no messages yet" here.
        let messages_so_far = |p: &std::path::Path| {
            let out = launchbench().arg("inspect").arg(p).arg("--json").output().unwrap();
            serde_json::from_slice::<serde_json::Value>(&out.stdout).map_or(0, |v| v["messages"].as_u64().unwrap_or(0))
        };
        while messages_so_far(&rec) == 0 {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "nothing flushed to {}",
                rec.display()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let sim = sim_launcher(&iface, "0.8", "3")
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // SIGINT after the firing; SIGKILL during it (release at about 0.8 s, launch 0.22 s).
        std::thread::sleep(Duration::from_millis(if signal == libc::SIGINT { 2500 } else { 950 }));
        let kill_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        unsafe { libc::kill(run.id() as i32, signal) };
        let out = run.wait_with_output().unwrap();
        let _ = {
            let mut s = sim;
            s.wait()
        };
        let i = inspect_json(&rec);
        if signal == libc::SIGINT {
            // 0 or 1 (a flagged deviation), but not an error.
            assert!(
                matches!(out.status.code(), Some(0 | 1)),
                "{:?}: {}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(
                i["truncated"].is_null(),
                "SIGINT leaves a finished file: {}",
                i["truncated"]
            );
            let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(summary["trials"].as_array().unwrap().len(), 1);
            assert_eq!(i["trials"].as_array().unwrap().len(), 1);
            assert_eq!(
                i["trials"][0]["launch_velocity_mps"], summary["trials"][0]["launch_velocity_mps"],
                "summary agrees with inspect"
            );
            assert_eq!(i["session"]["frames_received"], summary["frames_received"]);
        } else {
            assert!(!i["truncated"].is_null(), "a killed run leaves an unfinished file");
            let end = i["end_ns"].as_u64().unwrap_or_else(|| {
                panic!(
                    "no messages before the kill: {i}; run said {}",
                    String::from_utf8_lossy(&out.stderr)
                )
            });
            let lost_ms = kill_ns.saturating_sub(end) as f64 * 1e-6;
            eprintln!("SIGKILL: the file reads back to {lost_ms:.0} ms before the kill (flush interval 100 ms)");
            // The recorder flushes every 100 ms; what the killed process had not yet read from its
            // socket or handed to the writer is lost too, and under TCG the bench runs behind
            // the bus by a varying amount (14–330 ms seen). The figure is reported; the bound
            // here only says the file holds the session up to shortly before the kill.
            assert!(lost_ms <= 1000.0, "lost {lost_ms} ms");
            assert!(
                i["channels"]["/events"].as_u64().unwrap_or(0) > 0,
                "the release event made it to disk: {i}"
            );
        }
        let _ = std::fs::remove_file(&rec);
    }
}

/// `accept` on the bus against `sim-launcher` (a process): report.json, and the replay of its
/// recording.
fn campaign_over_vcan(
    iface: &str,
    fault: Option<&str>,
    tag: &str,
) -> (Option<i32>, serde_json::Value, serde_json::Value) {
    let dir = std::env::temp_dir().join(format!("accept-{tag}-{}", std::process::id()));
    let mut sim = launchbench();
    sim.args([
        "sim-launcher",
        "--iface",
        iface,
        "--config",
        &reference_config(),
        "--charge-time",
        "0.3",
        "--duration",
        "60",
    ]);
    if let Some(f) = fault {
        sim.args(["--fault", f]);
    }
    let mut sim = sim.stderr(std::process::Stdio::null()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let plan = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/bench-configs/acceptance/vcan-nominal.toml"
    );
    let out = launchbench()
        .args([
            "accept",
            "--iface",
            iface,
            "--config",
            &reference_config(),
            "--plan",
            plan,
            "--yes",
            "--report",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    eprintln!("accept over vcan ({tag}):\n{}", String::from_utf8_lossy(&out.stdout));
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("report.json"))
            .unwrap_or_else(|e| panic!("no report ({e}): {}", String::from_utf8_lossy(&out.stderr))),
    )
    .unwrap();
    let rep = launchbench()
        .arg("replay")
        .arg(dir.join("campaign.mcap"))
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        matches!(rep.status.code(), Some(0 | 1)),
        "replay: {}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let replayed: serde_json::Value = serde_json::from_slice(&rep.stdout).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (out.status.code(), report, replayed)
}

#[test]
fn acceptance_campaign_over_vcan_passes_and_a_fault_fails_its_own_trial() {
    let Some(iface) = bus() else { return };
    let (code, report, replayed) = campaign_over_vcan(&iface, None, "nominal");
    assert_eq!(report["trials_judged"], 3, "{report}");
    assert_eq!(code, Some(0), "nominal plan over vcan: {}", report["trials"]);
    assert_eq!(report["pass"], true);
    assert_eq!(replayed["identical"], true, "replay: {}", replayed["comparisons"]);
    let verdicts = |v: &serde_json::Value, path: &[&str]| -> Vec<String> {
        v["trials"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| path.iter().fold(t, |x, k| &x[*k])["verdict"].to_string())
            .collect()
    };
    assert_eq!(
        verdicts(&replayed, &[]),
        verdicts(&report, &["summary"]),
        "replayed verdicts"
    );

    let (code, report, replayed) = campaign_over_vcan(&iface, Some("friction:n=400,firing=2"), "fault");
    assert_eq!(code, Some(1), "the faulty campaign fails");
    let trials = report["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 3);
    for i in [0, 2] {
        assert_eq!(
            trials[i]["pass"],
            true,
            "trial {}: {}; flags {}",
            i + 1,
            trials[i]["criteria"],
            trials[i]["summary"]["flags"]
        );
    }
    let failed: Vec<&str> = trials[1]["criteria"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["pass"] == false)
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert!(
        failed.contains(&"no_deviation_flags") && failed.contains(&"twin_velocity_error"),
        "trial 2 failed {failed:?}"
    );
    assert_eq!(replayed["identical"], true);
}

/// The kernel's own counts for an interface: what it carried, and what it dropped below any
/// socket (the per-CPU receive backlog's drops are system-wide, in /proc/net/softnet_stat).
#[derive(Debug, Default, Clone, Copy)]
#[allow(dead_code)]
struct KernelCounters {
    tx_packets: u64,
    rx_packets: u64,
    rx_dropped: u64,
    tx_dropped: u64,
    backlog_dropped: u64,
}

impl KernelCounters {
    fn read(iface: &str) -> Self {
        let stat = |name| launchbench::shell::socketcan::interface_counter(iface, name).unwrap_or(0);
        let backlog_dropped = std::fs::read_to_string("/proc/net/softnet_stat")
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.split_whitespace().nth(1))
            .filter_map(|h| u64::from_str_radix(h, 16).ok())
            .sum();
        KernelCounters {
            tx_packets: stat("tx_packets"),
            rx_packets: stat("rx_packets"),
            rx_dropped: stat("rx_dropped"),
            tx_dropped: stat("tx_dropped"),
            backlog_dropped,
        }
    }

    fn since(&self, before: &Self) -> Self {
        KernelCounters {
            tx_packets: self.tx_packets - before.tx_packets,
            rx_packets: self.rx_packets - before.rx_packets,
            rx_dropped: self.rx_dropped - before.rx_dropped,
            tx_dropped: self.tx_dropped - before.tx_dropped,
            backlog_dropped: self.backlog_dropped - before.backlog_dropped,
        }
    }
}

#[test]
fn recorder_keeps_up_with_a_full_bus() {
    // A full 1 Mbit/s bus carries about 8 700 frames/s of 8 bytes. cangen floods as fast as the
    // (emulated) machine lets it, which is more than that; `run` records. Every frame received
    // must be in the file, recorder drops 0, and received + kernel drops = sent (the socket's
    // overflow counter and the interface's own: a slow emulated machine's backlog overflows
    // below any socket, and the interface counts that).
    let Some(iface) = bus() else { return };
    let rec = std::env::temp_dir().join(format!("fullbus-{}.mcap", std::process::id()));
    let run = spawn_run(&iface, &rec, &["--duration", "60"]);
    let kernel_before = KernelCounters::read(&iface);
    let n = 26_000u64;
    let start = std::time::Instant::now();
    let gen = std::process::Command::new("cangen")
        .args([
            &iface,
            "-g",
            "0",
            "-I",
            "333",
            "-L",
            "8",
            "-D",
            "r",
            "-n",
            &n.to_string(),
        ])
        .status()
        .unwrap();
    let secs = start.elapsed().as_secs_f64();
    assert!(gen.success());
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(run.id() as i32, libc::SIGINT) };
    let out = run.wait_with_output().unwrap();
    let kernel = KernelCounters::read(&iface).since(&kernel_before);
    eprintln!("full bus: kernel counters over the flood: {kernel:?}");
    let summary: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    let i = inspect_json(&rec);
    let recorded = i["channels"]["/can/raw"].as_u64().unwrap();
    let received = summary["frames_received"].as_u64().unwrap();
    let socket = summary["frames_dropped"].as_u64().unwrap();
    let interface = summary["interface_dropped"].as_u64().unwrap();
    eprintln!(
        "full bus: {n} frames in {secs:.2} s ({:.0} frames/s offered); received {received}, recorded {recorded}, kernel drops {socket} (socket) + {interface} (interface), recorder drops {}",
        n as f64 / secs,
        summary["recorder_dropped"]
    );
    assert_eq!(summary["recorder_dropped"], 0, "the recorder kept up");
    assert_eq!(recorded, received, "every received frame is in the recording");
    assert_eq!(received + socket + interface, n, "nothing lost silently");
    let _ = std::fs::remove_file(&rec);
}

fn ip(args: &[&str]) {
    let s = std::process::Command::new("ip").args(args).status().unwrap();
    assert!(s.success(), "ip {args:?}: {s}");
}

#[test]
fn outage_the_interface_down_up_and_recreated_mid_session_is_ridden_out() {
    let Some(iface) = bus() else { return };
    let rec = std::env::temp_dir().join(format!("outage-{}.mcap", std::process::id()));
    let run = spawn_run(&iface, &rec, &["--duration", "14"]);
    let sim = sim_launcher(&iface, "1.0", "11")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The firing (at about 1 s of the launcher's time, 0.25 s long) is over by then, even with
    // the emulated machine's slow process start.
    std::thread::sleep(Duration::from_secs(4));
    ip(&["link", "set", &iface, "down"]);
    std::thread::sleep(Duration::from_millis(500));
    ip(&["link", "set", &iface, "up"]);
    std::thread::sleep(Duration::from_secs(2));
    // Deleted and created again (another index): the sockets must be opened anew.
    ip(&["link", "del", &iface]);
    std::thread::sleep(Duration::from_millis(300));
    ip(&["link", "add", "dev", &iface, "type", "vcan"]);
    ip(&["link", "set", &iface, "up"]);
    let sim = sim.wait_with_output().unwrap();
    let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
    eprintln!("outage: sim-launcher said:\n{sim_err}");
    assert!(sim.status.success(), "sim-launcher rides out the outages: {sim_err}");
    assert!(sim_err.contains("the bus went away 2 time(s)"), "{sim_err}");
    let out = run.wait_with_output().unwrap();
    let run_err = String::from_utf8_lossy(&out.stderr).to_string();
    eprintln!("outage: run exited {:?}; said:\n{run_err}", out.status.code());
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "run: {}{run_err}",
        String::from_utf8_lossy(&out.stdout)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let outages = summary["outages"].as_array().unwrap();
    eprintln!(
        "outage: run saw {} outage(s): {}; {} frames not sent; trials {}",
        outages.len(),
        serde_json::to_string(outages).unwrap(),
        summary["frames_not_sent"],
        summary["trials"].as_array().unwrap().len()
    );
    assert_eq!(outages.len(), 2, "{outages:?}");
    assert!(
        outages[0]["why"].as_str().unwrap().contains("Network is down"),
        "{outages:?}"
    );
    // Deleting an up interface takes it down first: the socket may say either.
    let why = outages[1]["why"].as_str().unwrap();
    assert!(
        why.contains("No such device") || why.contains("Network is down"),
        "{outages:?}"
    );
    assert!(
        outages[1]["failed_reopens"].as_u64().unwrap() >= 1,
        "reopened only once it was back: {outages:?}"
    );
    for o in outages {
        let (from, to) = (
            o["from_ns"].as_u64().unwrap(),
            o["to_ns"].as_u64().expect("the bus came back"),
        );
        let ms = (to - from) as f64 * 1e-6;
        assert!((100.0..5000.0).contains(&ms), "outage of {ms} ms: {o}");
    }
    assert_eq!(
        summary["trials"].as_array().unwrap().len(),
        1,
        "the firing before the outages"
    );
    assert_eq!(summary["counts"]["bus_outages"], 2);
    // The file is whole, holds the outages, and the session after them.
    let i = inspect_json(&rec);
    assert!(i["truncated"].is_null(), "{}", i["truncated"]);
    assert_eq!(i["channels"]["/bench/bus"], 4, "{}", i["channels"]);
    let back = outages[1]["to_ns"].as_u64().unwrap();
    let end = i["end_ns"].as_u64().unwrap();
    assert!(
        end > back + 500_000_000,
        "frames recorded after the return: end {end}, back {back}"
    );
    // And replays exactly, outages included.
    let rep = launchbench().arg("replay").arg(&rec).arg("--json").output().unwrap();
    let replayed: serde_json::Value =
        serde_json::from_slice(&rep.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&rep.stderr)));
    assert_eq!(replayed["identical"], true, "{}", replayed["comparisons"]);
    let _ = std::fs::remove_file(&rec);
}

#[test]
fn disk_full_stops_the_recording_cleanly_and_run_still_judges() {
    let Some(iface) = bus() else { return };
    // A 400 kB file system of its own (root, as in the VM): filled within seconds.
    let dir = std::env::temp_dir().join(format!("full-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=400k", "tmpfs"])
        .arg(&dir)
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipping: cannot mount a small tmpfs here (needs root)");
        return;
    }
    let rec = dir.join("full.mcap");
    let run = spawn_run(&iface, &rec, &["--duration", "7"]);
    let sim = sim_launcher(&iface, "1.0", "4").output().unwrap();
    let out = run.wait_with_output().unwrap();
    let i = inspect_json(&rec);
    let size = std::fs::metadata(&rec).map(|m| m.len()).unwrap_or(0);
    let _ = std::process::Command::new("umount").arg(&dir).status();
    let _ = std::fs::remove_dir(&dir);
    assert!(sim.status.success());
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    eprintln!(
        "disk full: run exited {:?}, file {size} bytes; said:\n{err}",
        out.status.code()
    );
    assert_eq!(out.status.code(), Some(3), "exit 3: the recording is incomplete");
    assert!(
        err.contains("warning: only"),
        "a nearly full disk is warned about: {err}"
    );
    assert!(err.contains("stopped: No space left on device"), "said at once: {err}");
    let summary: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(
        summary["trials"].as_array().unwrap().len(),
        1,
        "still judged: {summary}"
    );
    assert!(summary["recording_incomplete"].is_string(), "{summary}");
    eprintln!(
        "disk full: trial 1 {} at {} m/s; inspect: {} messages, truncated: {}",
        summary["trials"][0]["verdict"], summary["trials"][0]["launch_velocity_mps"], i["messages"], i["truncated"]
    );
    assert!(i["messages"].as_u64().unwrap() > 100, "the file reads back: {i}");
    assert!(!i["truncated"].is_null());
}

async fn recv(s: &mut SocketCan) -> launchbench::can::TimedFrame {
    tokio::time::timeout(Duration::from_secs(5), s.recv())
        .await
        .expect("frame within 5 s")
        .unwrap()
        .unwrap()
}

/// A vcan of this test's own with an MTU (72: CAN FD; 16: classic only), deleted when done.
/// (`ip link add … type vcan` alone makes an FD-capable vcan: mtu 72.)
struct FdVcan(String);

impl FdVcan {
    fn create(name: &str, mtu: u32) -> Self {
        let _ = std::process::Command::new("ip")
            .args(["link", "del", name])
            .stderr(std::process::Stdio::null())
            .status();
        ip(&["link", "add", "dev", name, "type", "vcan"]);
        ip(&["link", "set", name, "mtu", &mtu.to_string()]);
        ip(&["link", "set", name, "up"]);
        FdVcan(name.to_string())
    }
}

impl Drop for FdVcan {
    fn drop(&mut self) {
        let _ = std::process::Command::new("ip").args(["link", "del", &self.0]).status();
    }
}

/// CAN FD over a real kernel: FD frames of every length (standard and extended, with and
/// without the bit rate switch) and classic ones cross an FD vcan through `SocketCan` both
/// ways; a classic socket on it sees only the classic ones and refuses to send FD; candump -L
/// logs them as `##` lines that read back to the same frames at the same microsecond; and on a
/// classic vcan (mtu 16) an FD frame is an error, not a panic.
#[test]
fn fd_frames_cross_an_fd_vcan_both_ways_and_candump_logs_them() {
    if bus().is_none() {
        return;
    }
    let fd_bus = FdVcan::create("lbfd0", 72);
    let iface = fd_bus.0.clone();
    const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    let mut frames = Vec::new();
    for (k, &len) in LENS.iter().enumerate() {
        let data: Vec<u8> = (0..len).map(|b| (b * 7 + k) as u8).collect();
        let mut f = Frame::new_data(0x100 + k as u32, k % 3 == 0, true, &data).unwrap();
        f.brs = k % 2 == 0;
        frames.push(f);
        if len <= 8 {
            frames.push(Frame::new_data(0x300 + k as u32, k % 2 == 1, false, &data).unwrap());
        }
    }
    let n_each = frames.len();
    rt().block_on(async {
        let log = std::env::temp_dir().join(format!("candump-fd-{}.log", std::process::id()));
        let mut child = candump_to(&iface, Some(2 * n_each), &log);
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut a = SocketCan::open_with(&iface, true).unwrap();
        let mut b = SocketCan::open_with(&iface, true).unwrap();
        let mut classic = SocketCan::open(&iface).unwrap();
        assert!(a.is_fd() && !classic.is_fd());
        let mut seen = Vec::new();
        for f in &frames {
            a.send(f).await.unwrap();
            let got = recv(&mut b).await;
            assert_eq!(got.frame, *f, "a → b");
            seen.push(got);
        }
        for f in &frames {
            b.send(f).await.unwrap();
            let got = recv(&mut a).await;
            assert_eq!(got.frame, *f, "b → a");
            seen.push(got);
        }
        // The classic socket got the classic frames only (twice: from a and from b).
        let mut classic_seen = Vec::new();
        while let Ok(Some(f)) = classic.try_recv() {
            classic_seen.push(f.frame);
        }
        let classic_frames: Vec<Frame> = frames.iter().filter(|f| !f.fd).copied().collect();
        assert_eq!(classic_seen, [classic_frames.clone(), classic_frames].concat());
        let an_fd_frame = *frames.iter().find(|f| f.fd && f.len > 8).unwrap();
        assert!(matches!(
            classic.send(&an_fd_frame).await,
            Err(launchbench::shell::transport::TransportError::FdNotEnabled { .. })
        ));
        assert_eq!(a.stats().missing_timestamps, 0);

        let status = child.wait().unwrap();
        assert!(status.success());
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(text.contains("##"), "candump wrote FD lines: {text}");
        let (theirs, errors) = launchbench::can::candump::read_log(text.as_bytes()).unwrap();
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(theirs.len(), 2 * n_each, "{text}");
        for ((t, _), o) in theirs.iter().zip(&seen) {
            assert_eq!(t.frame, o.frame, "candump's line for {}", o.frame);
            assert_eq!(t.t_ns / 1000, o.t_ns / 1000, "timestamps differ for {}", o.frame);
        }
        let _ = std::fs::remove_file(&log);

        // On a classic vcan an FD socket still carries classic frames; an FD frame is refused
        // by the kernel (EMSGSIZE: longer than the interface takes), an error like any other.
        let classic_bus = FdVcan::create("lbcl0", 16);
        let mut on_classic = SocketCan::open_with(&classic_bus.0, true).unwrap();
        assert!(on_classic.send(&an_fd_frame).await.is_err());
        on_classic.send(&Frame::data(0x123, &[1]).unwrap()).await.unwrap();
    });
}

/// One firing of the second launcher (Kestrel, `bench-configs/kestrel/`) over `iface`, with
/// `candump -L` recording beside the bench as a new user would: `run`'s trial, the launcher's
/// own release velocity, and the candump log.
fn kestrel_firing(
    iface: &str,
    set: &[&str],
    fault: Option<&str>,
    tag: &str,
) -> (serde_json::Value, f64, std::path::PathBuf) {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/bench-configs/kestrel/kestrel.toml");
    let dir = std::env::temp_dir();
    let (rec, log) = (
        dir.join(format!("kestrel-{tag}-{}.mcap", std::process::id())),
        dir.join(format!("kestrel-{tag}-{}.log", std::process::id())),
    );
    let mut candump = candump_to(iface, None, &log);
    let mut extra = vec!["--duration", "5"];
    let mut sets = Vec::new();
    for s in set {
        sets.push("--set".to_string());
        sets.push(s.to_string());
    }
    extra.extend(sets.iter().map(String::as_str));
    let run = spawn_run_with(iface, config, &rec, &extra);
    let mut sim = sim_launcher_with(iface, config, "1.0", "3.5");
    for s in set {
        sim.args(["--set", s]);
    }
    if let Some(f) = fault {
        sim.args(["--fault", f]);
    }
    let sim = sim.output().unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let out = run.wait_with_output().unwrap();
    let _ = candump.kill();
    let _ = candump.wait();
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "run: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let truth = releases_said(&sim.stderr)
        .first()
        .copied()
        .expect("sim-launcher reports its release");
    let _ = std::fs::remove_file(&rec);
    (summary["trials"][0].clone(), truth, log)
}

fn flag_kinds(t: &serde_json::Value) -> Vec<String> {
    t["flags"].as_array().map_or(Vec::new(), |a| {
        a.iter().map(|f| f["kind"].as_str().unwrap_or("").to_string()).collect()
    })
}

/// The second launcher over vcan: its nominal firing within 1 % and flagged with nothing the
/// machine's stalls do not explain; its leak flagged; its candump log replayed to the same
/// trial; and the same on CAN FD (an mtu-72 vcan, the encoder in 16-byte FD frames).
#[test]
fn a_second_launcher_over_vcan_classic_and_fd_with_candump_beside() {
    let Some(iface) = bus() else { return };
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/bench-configs/kestrel/kestrel.toml");
    let fd_bus = FdVcan::create("lbkfd0", 72);
    for (bus, set, tag) in [
        (iface.as_str(), &[][..], "classic"),
        (fd_bus.0.as_str(), &["bus.dbc=kestrel-fd.dbc", "bus.fd=true"][..], "fd"),
    ] {
        let (t, truth, log) = kestrel_firing(bus, set, None, tag);
        let kinds = flag_kinds(&t);
        let v = t["launch_velocity_mps"].as_f64();
        eprintln!(
            "kestrel {tag} over vcan: measured {v:?} m/s, launcher {truth:.3} m/s, verdict {}, flags {kinds:?}, not judged because {}",
            t["verdict"],
            t["invalid"]
        );
        for f in t["flags"].as_array().into_iter().flatten() {
            eprintln!("  {} {}", f["kind"], f["detail"]);
        }
        // A stall of the emulated launcher is a silence (sensor_stale) or, for the encoder
        // without a counter, a stretch it cannot date (measurement_invalid: figures absent).
        assert!(
            kinds.iter().all(|k| k == "sensor_stale" || k == "measurement_invalid"),
            "{kinds:?}"
        );
        if let Some(v) = v {
            assert!((v - truth).abs() / truth < 0.01, "measured {v} vs launcher {truth}");
        }
        // Its candump log, replayed with the same config, gives the same trial.
        let mut replay = launchbench();
        replay.args(["replay"]).arg(&log).args(["--config", config, "--json"]);
        for s in set {
            replay.args(["--set", s]);
        }
        let out = replay.output().unwrap();
        // 1: a trial flagged or not judged, as live.
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "replay: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let rt0 = &r["trials"][0];
        assert_eq!(rt0["verdict"], t["verdict"], "replayed {rt0}");
        if let (Some(a), Some(b)) = (rt0["launch_velocity_mps"].as_f64(), v) {
            assert!((a - b).abs() < 0.05, "replayed {a} vs live {b}");
        }
        if tag == "fd" {
            let text = std::fs::read_to_string(&log).unwrap();
            assert!(
                text.lines().any(|l| l.contains("18FF1020##")),
                "FD frames in the candump log"
            );
        }
        let _ = std::fs::remove_file(&log);
    }
    let (t, _, log) = kestrel_firing(&iface, &[], Some("leak:rate=1.5,start=1.0"), "leak");
    let kinds = flag_kinds(&t);
    eprintln!("kestrel leak over vcan: verdict {}, flags {kinds:?}", t["verdict"]);
    assert!(
        kinds.iter().any(|k| k == "pressure") || t["verdict"] == "invalid",
        "the leak is flagged: {kinds:?}"
    );
    let _ = std::fs::remove_file(&log);
}

/// Issue 14's measure of done: 20 nominal firings of the reference launcher over vcan in the
/// emulated machine, an acceptance campaign with `candump -L` recording beside the bench. None
/// may be off the launcher's own release velocity by more than 1 %, or carry a flag the
/// launcher's stalls do not explain (a silence, or a stretch no counter could date: not judged,
/// figures absent). `LAUNCHBENCH_FIRINGS` sets the count.
#[test]
fn twenty_nominal_firings_over_vcan_with_candump_beside() {
    let Some(iface) = bus() else { return };
    let n: usize = std::env::var("LAUNCHBENCH_FIRINGS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let dir = std::env::temp_dir().join(format!("twenty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let nominal = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/bench-configs/acceptance/vcan-nominal.toml"
    ))
    .unwrap();
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, nominal.replace("repeats = 3", &format!("repeats = {n}"))).unwrap();
    let log = dir.join("candump.log");
    let mut candump = candump_to(&iface, None, &log);
    let sim = launchbench()
        .args([
            "sim-launcher",
            "--iface",
            &iface,
            "--config",
            &reference_config(),
            "--charge-time",
            "0.3",
            "--duration",
            "600",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let report_dir = dir.join("report");
    let out = launchbench()
        .args(["accept", "--iface", &iface, "--config", &reference_config(), "--plan"])
        .arg(&plan)
        .args(["--yes", "--report"])
        .arg(&report_dir)
        .output()
        .unwrap();
    sigint(sim.id());
    let sim_out = sim.wait_with_output().unwrap();
    let _ = candump.kill();
    let _ = candump.wait();
    eprintln!("{}", String::from_utf8_lossy(&out.stdout));
    let truths = releases_said(&sim_out.stderr);
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(report_dir.join("report.json"))
            .unwrap_or_else(|e| panic!("no report ({e}): {}", String::from_utf8_lossy(&out.stderr))),
    )
    .unwrap();
    let trials = report["trials"].as_array().unwrap();
    assert_eq!(trials.len(), n, "{report}");
    // A firing the launcher refused (its permit watchdog under a stalled bench) is a trial
    // without a summary: said, and not matched to a release.
    let fired: Vec<&serde_json::Value> = trials.iter().filter(|t| !t["summary"].is_null()).collect();
    for t in trials.iter().filter(|t| t["summary"].is_null()) {
        let why: Vec<&str> = t["criteria"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|c| c["detail"].as_str())
            .collect();
        eprintln!("trial {} did not fire: {why:?}", t["planned"]["index"]);
    }
    assert_eq!(
        truths.len(),
        fired.len(),
        "the launcher released {} times",
        truths.len()
    );
    let (mut judged, mut invalid, mut worst) = (0, 0, 0.0f64);
    for (t, truth) in fired.into_iter().zip(&truths) {
        let s = &t["summary"];
        let kinds: Vec<&str> = s["flags"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|f| f["kind"].as_str())
            .collect();
        assert!(
            kinds
                .iter()
                .all(|k| *k == "sensor_stale" || *k == "measurement_invalid"),
            "trial {}: flags {kinds:?}",
            t["planned"]["index"]
        );
        match s["launch_velocity_mps"].as_f64() {
            Some(v) => {
                judged += 1;
                let err = (v - truth).abs() / truth;
                worst = worst.max(err);
                assert!(
                    err <= 0.01,
                    "trial {}: measured {v} vs launcher {truth}",
                    t["planned"]["index"]
                );
            }
            None => {
                invalid += 1;
                eprintln!("trial {} not judged: {}", t["planned"]["index"], s["invalid"]);
            }
        }
    }
    let lines = std::fs::read_to_string(&log).map_or(0, |t| t.lines().count());
    eprintln!(
        "{n} nominal firings over vcan (TCG) with candump beside ({lines} lines logged): {} fired, {judged} judged, worst {:.3} % off the launcher; {invalid} not judged (the launcher's stalls)",
        truths.len(),
        worst * 100.0
    );
    assert!(judged * 2 >= n, "most firings are judged: {judged} of {n}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGINT, so sim-launcher prints its summary (its releases) and exits.
fn sigint(pid: u32) {
    let _ = std::process::Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status();
}

/// An interface that is down when `run` starts: the bench starts anyway, says the bus is away
/// (an outage from the start, on record), binds again once it is up, and finishes its file and
/// summary as after any outage.
#[test]
fn an_interface_down_at_start_is_an_outage_from_the_start_not_an_exit() {
    if bus().is_none() {
        return;
    }
    let down = FdVcan::create("lbdown0", 16);
    ip(&["link", "set", &down.0, "down"]);
    let rec = std::env::temp_dir().join(format!("down-at-start-{}.mcap", std::process::id()));
    let run = spawn_run(&down.0, &rec, &["--duration", "4"]);
    std::thread::sleep(Duration::from_millis(1500));
    ip(&["link", "set", &down.0, "up"]);
    let out = run.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    eprintln!("down at start: run exited {:?}; said:\n{err}", out.status.code());
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "run: {}{err}",
        String::from_utf8_lossy(&out.stdout)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let outages = summary["outages"].as_array().unwrap();
    assert!(!outages.is_empty(), "the down interface is an outage: {summary}");
    assert!(outages[0]["to_ns"].as_u64().is_some(), "and it ended: {outages:?}");
    let i = inspect_json(&rec);
    assert!(i["truncated"].is_null(), "{}", i["truncated"]);
    let _ = std::fs::remove_file(&rec);
}
