//! The recording under stress on a real kernel vcan bus: `run` stopped by SIGINT and killed by
//! SIGKILL, a full bus, a full disk. Run by scripts/vcan-test (local vcan, or a VM); without a
//! bus each test skips, except under `CI=true`, where it fails.

mod common;

use common::vcan::{bus, inspect_json, run_summary, sim_launcher, spawn_run, temp};
use launchbench::protocol::ids;
use std::time::Duration;

#[test]
fn sigint_finishes_the_file_and_sigkill_loses_at_most_the_flush_interval() {
    let Some(iface) = bus() else { return };
    for signal in [libc::SIGINT, libc::SIGKILL] {
        let rec = temp(&format!("signal-{signal}.mcap"));
        let carried_before = KernelCounters::read(&iface);
        let run = spawn_run(&iface, &rec, &["--flush-ms", "100"]);
        // And until the bench has flushed something (it is up and keeping up), so the kill
        // below lands during the firing even on a slow emulated machine.
        let start = std::time::Instant::now();
        // Until the first chunk is written the file is not yet a readable recording (inspect
        // says so, exit 2): that is "no messages yet" here.
        let messages_so_far = |p: &std::path::Path| {
            let out = common::bin().arg("inspect").arg(p).arg("--json").output().unwrap();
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
        // Timed from the launcher's first frame in the recording, not from its spawn (a slow
        // process start in the emulated machine outlasts a fixed delay), and without polling
        // while the firing runs (each poll is a process on the same emulated CPUs).
        let raw_so_far = |p: &std::path::Path| {
            let out = common::bin().arg("inspect").arg(p).arg("--json").output().unwrap();
            serde_json::from_slice::<serde_json::Value>(&out.stdout)
                .map_or(0, |v| v["channels"]["/can/raw"].as_u64().unwrap_or(0))
        };
        let since = std::time::Instant::now();
        while raw_so_far(&rec) == 0 {
            assert!(
                since.elapsed() < Duration::from_secs(20),
                "no frame of the launcher recorded"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        // SIGINT after the firing; SIGKILL during it (release at about 0.8 s of the launcher's
        // time, launch 0.22 s; the first frame is on disk up to a flush, 100 ms, after it came).
        std::thread::sleep(Duration::from_millis(if signal == libc::SIGINT { 2500 } else { 850 }));
        let carried = KernelCounters::read(&iface).since(&carried_before).tx_packets;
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
            let summary = run_summary(&out);
            assert!(
                i["truncated"].is_null(),
                "SIGINT leaves a finished file: {}",
                i["truncated"]
            );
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
            // What a kill loses is counted in frames: every frame the kernel carried on the bus
            // until the kill (the launcher's and the bench's own) against those in the file
            // (received and sent). A time from the last frame to the kill would count a silence
            // of the launcher as loss, and under TCG the launcher's process stalls for up to
            // seconds when the machine is loaded. What is lost is what the recorder had not yet
            // flushed (one interval, 100 ms) and what the bench had not yet read or handed to it
            // (its lag behind the bus, 26–330 ms seen); the bound is a second of the launcher's
            // traffic at its DBC's rates.
            let in_file =
                i["channels"]["/can/raw"].as_u64().unwrap_or(0) + i["channels"]["/can/sent"].as_u64().unwrap_or(0);
            let lost_frames = carried.saturating_sub(in_file);
            let frames_per_s: f64 = launchbench::protocol::codec()
                .messages()
                .iter()
                .filter(|m| ![ids::BENCH_STATUS, ids::BENCH_PERMIT].contains(&m.id))
                .filter_map(|m| m.cycle_time_ms)
                .map(|ms| 1000.0 / ms as f64)
                .sum();
            let lost_ms = lost_frames as f64 / frames_per_s * 1e3;
            // The recorder's own part: it writes at least every flush interval, so its last
            // write (the file's mtime) is at most one interval, plus the emulated machine's
            // stalls (2–60 ms) and a chunk's compression, before the kill.
            let written_ns = std::fs::metadata(&rec)
                .and_then(|m| m.modified())
                .unwrap()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64;
            let idle_ms = kill_ns.saturating_sub(written_ns) as f64 * 1e-6;
            let last_frame_ms = kill_ns.saturating_sub(end) as f64 * 1e-6;
            eprintln!(
                "SIGKILL: {carried} frames on the bus until the kill, {in_file} in the file: {lost_frames} lost, \
                 {lost_ms:.0} ms of the launcher's traffic ({frames_per_s:.0} frames/s); the recorder's last write \
                 {idle_ms:.0} ms before the kill (flush interval 100 ms); the last frame in the file {last_frame_ms:.0} ms \
                 before it; bench latency (last second recorded): {}",
                i["bench_latency"]
            );
            assert!(
                carried > in_file / 2,
                "the kernel's count covers the session: {carried} carried, {in_file} in the file"
            );
            assert!(
                lost_ms <= 1000.0,
                "lost {lost_frames} frames, {lost_ms:.0} ms of traffic"
            );
            assert!(
                idle_ms <= 500.0,
                "the recorder's last write was {idle_ms:.0} ms before the kill"
            );
            assert!(
                i["channels"]["/events"].as_u64().unwrap_or(0) > 0,
                "the release event made it to disk: {i}"
            );
        }
        let _ = std::fs::remove_file(&rec);
    }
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
    let rec = temp("fullbus.mcap");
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

#[test]
fn disk_full_stops_the_recording_cleanly_and_run_still_judges() {
    let Some(iface) = bus() else { return };
    // A 400 kB file system of its own (root, as in the VM): filled within seconds.
    let dir = temp("full");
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
    // The messages themselves: the warning at start, and the stop said as it happens.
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
    assert!(
        summary["recording_incomplete"]
            .as_str()
            .is_some_and(|why| why.contains("No space left on device")),
        "the summary says why the recording is incomplete: {summary}"
    );
    eprintln!(
        "disk full: trial 1 {} at {} m/s; inspect: {} messages, truncated: {}",
        summary["trials"][0]["verdict"], summary["trials"][0]["launch_velocity_mps"], i["messages"], i["truncated"]
    );
    assert!(i["messages"].as_u64().unwrap() > 100, "the file reads back: {i}");
    assert!(!i["truncated"].is_null());
}
