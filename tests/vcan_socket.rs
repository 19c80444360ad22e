//! `SocketCan` on a real kernel vcan bus: frames, kernel timestamps, drop accounting and error
//! frames, beside can-utils (candump, cangen), and the virtual launcher's rates on a socket.
//! Run by scripts/vcan-test (local vcan, or a VM); without a bus each test skips, except under
//! `CI=true`, where it fails.

mod common;

use common::vcan::{bus, candump_to, rt};
use launchbench::can::{Frame, FrameKind};
use launchbench::shell::socketcan::SocketCan;
use launchbench::shell::transport::{FrameSink, FrameSource};
use std::time::Duration;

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
        let _ = std::fs::remove_file(&log);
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
