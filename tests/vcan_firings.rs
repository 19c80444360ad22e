//! Firings over a real kernel vcan bus: `run` against `sim-launcher` (a process), acceptance
//! campaigns, the second launcher (Kestrel, classic and CAN FD), and twenty nominal firings with
//! candump beside. Run by scripts/vcan-test (local vcan, or a VM); without a bus each test
//! skips, except under `CI=true`, where it fails.

mod common;

use common::vcan::{
    bus, candump_to, flag_kinds, inspect_json, kestrel_config, only_stall_flags, releases_said, replay_json,
    run_summary, sent_by_launcher, sigint, sim_launcher, sim_launcher_for_campaign, sim_launcher_for_campaign_with,
    sim_launcher_with, spawn_run, spawn_run_with, temp, OwnVcan,
};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[test]
fn nominal_firing_over_vcan_records_every_frame_and_the_twin_predicts_the_plant() {
    let Some(iface) = bus() else { return };
    let rec = temp("nominal.mcap");
    let run = spawn_run(&iface, &rec, &["--unit", "SN-VCAN-1", "--operator", "ci"]);
    let sim = sim_launcher(&iface, "1.0", "3.5").output().unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    // Stopped once the launcher has stopped sending (not after a fixed time, which a slow start
    // of sim-launcher under TCG outlasts), so every frame sent could have been received.
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: a signal to our own child process.
    unsafe { libc::kill(run.id() as i32, libc::SIGINT) };
    let summary = run_summary(&run.wait_with_output().unwrap());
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
    let kinds = flag_kinds(t);
    eprintln!(
        "nominal over vcan (TCG): measured {v:.3} m/s, twin {twin:.3} m/s, launcher {truth:.3} m/s, flags {kinds:?}"
    );
    assert!(
        kinds.iter().all(|k| k == "sensor_stale"),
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
    // (by the kernel's drop counter or as a record the writer could not take). (On the
    // in-process bus, tests/recording.rs asserts 0 drops; under TCG the writer thread sometimes
    // falls behind, and the count says so.)
    assert!(
        recorded <= sent && recorded + dropped >= sent,
        "sent {sent}, recorded {recorded}, dropped {dropped} (kernel {kernel_dropped})"
    );
    assert!(i["truncated"].is_null());
    eprintln!(
        "nominal over vcan: {sent} frames sent, {recorded} recorded, {kernel_dropped} dropped by the kernel, {} by the recorder",
        dropped - kernel_dropped
    );
    // The session and its trial in the ledger, as the summary and the recording have them.
    let ledger = launchbench::shell::ledger::Ledger::open_existing(&common::ledger_path()).unwrap();
    let sessions = ledger.sessions(Some("SN-VCAN-1")).unwrap();
    assert_eq!(sessions.len(), 1, "one session of the unit: {sessions:?}");
    let s = &sessions[0];
    assert_eq!((s.command.as_str(), s.outcome.as_str()), ("run", "recorded"), "{s:?}");
    assert_eq!(s.operator.as_deref(), Some("ci"));
    let bytes = std::fs::read(&rec).unwrap();
    assert_eq!(
        s.recording_sha256.as_deref(),
        Some(launchbench::shell::recorder::sha256_hex(&bytes).as_str()),
        "the ledger names the recording that proves it"
    );
    let trials = ledger
        .trials(&launchbench::shell::ledger::TrialFilter {
            unit: Some("SN-VCAN-1".into()),
            ..Default::default()
        })
        .unwrap();
    assert_eq!(trials.len(), 1, "{trials:?}");
    let row = &trials[0].1;
    assert_eq!(row.launch_velocity_mps, t["launch_velocity_mps"].as_f64());
    assert_eq!(row.twin_launch_velocity_mps, Some(twin));
    assert_eq!(row.unit.as_deref(), Some("SN-VCAN-1"));
    let _ = std::fs::remove_file(&rec);
}

/// `accept` on the bus against `sim-launcher` (a process): report.json, and the replay of its
/// recording.
fn campaign_over_vcan(
    iface: &str,
    fault: Option<&str>,
    tag: &str,
) -> (Option<i32>, serde_json::Value, serde_json::Value) {
    eprintln!("accept over vcan: the {tag} campaign");
    let dir = temp(&format!("accept-{tag}"));
    let mut sim = sim_launcher_for_campaign(iface, "60", fault.as_slice())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let (code, report) = accept(iface, &common::repo("bench-configs/acceptance/vcan-nominal.toml"), &dir);
    let _ = sim.kill();
    let _ = sim.wait();
    let replayed = replay_json(&dir.join("campaign.mcap"), &[]);
    let _ = std::fs::remove_dir_all(&dir);
    (code, report, replayed)
}

/// `accept --yes` of `plan` on the bus with the reference config, its report written to `dir`:
/// its exit code and report.json.
fn accept(iface: &str, plan: &Path, dir: &Path) -> (Option<i32>, serde_json::Value) {
    accept_with(iface, &common::reference(), plan, dir)
}

/// [`accept`] with another bench config.
fn accept_with(iface: &str, config: &Path, plan: &Path, dir: &Path) -> (Option<i32>, serde_json::Value) {
    let out = common::bin()
        .args(["accept", "--iface", iface, "--config"])
        .arg(config)
        .arg("--plan")
        .arg(plan)
        .args(["--yes", "--report"])
        .arg(dir)
        .output()
        .unwrap();
    // The campaign's table, for the log; the test reads report.json.
    eprintln!("accept over vcan:\n{}", String::from_utf8_lossy(&out.stdout));
    let report = serde_json::from_slice(
        &std::fs::read(dir.join("report.json"))
            .unwrap_or_else(|e| panic!("no report ({e}): {}", String::from_utf8_lossy(&out.stderr))),
    )
    .unwrap();
    (out.status.code(), report)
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

/// One firing of the second launcher (Kestrel, `bench-configs/kestrel/`) over `iface`, with
/// `candump -L` recording beside the bench as a new user would: `run`'s trial, the launcher's
/// own release velocity, and the candump log.
fn kestrel_firing(iface: &str, set: &[&str], fault: Option<&str>, tag: &str) -> (serde_json::Value, f64, PathBuf) {
    let config = kestrel_config();
    let (rec, log) = (
        temp(&format!("kestrel-{tag}.mcap")),
        temp(&format!("kestrel-{tag}.log")),
    );
    let mut candump = candump_to(iface, None, &log);
    let mut extra = vec!["--duration", "5"];
    let mut sets = Vec::new();
    for s in set {
        sets.push("--set".to_string());
        sets.push(s.to_string());
    }
    extra.extend(sets.iter().map(String::as_str));
    let run = spawn_run_with(iface, &config, &rec, &extra);
    let mut sim = sim_launcher_with(iface, &config, "1.0", "3.5");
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
    let summary = run_summary(&out);
    let truth = releases_said(&sim.stderr)
        .first()
        .copied()
        .expect("sim-launcher reports its release");
    let _ = std::fs::remove_file(&rec);
    (summary["trials"][0].clone(), truth, log)
}

/// The second launcher over vcan: its nominal firing within 1 % and flagged with nothing the
/// machine's stalls do not explain; its leak flagged; its candump log replayed to the same
/// trial; and the same on CAN FD (an mtu-72 vcan, the encoder in 16-byte FD frames).
#[test]
fn a_second_launcher_over_vcan_classic_and_fd_with_candump_beside() {
    let Some(iface) = bus() else { return };
    let config = kestrel_config();
    let fd_bus = OwnVcan::create("lbkfd0", 72);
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
        assert!(only_stall_flags(&kinds), "{kinds:?}");
        if let Some(v) = v {
            assert!((v - truth).abs() / truth < 0.01, "measured {v} vs launcher {truth}");
        }
        // Its candump log, replayed with the same config, gives the same trial: no deviation
        // flag, the same figures. A log holds frames, not the bench's ticks: replay ticks it at
        // 1 kHz on the frames' clock, so a silence at the staleness limit (3 periods) can be
        // judged on the other side of it (seen: 6.1 ms against 6.0 ms, live `ok`, replayed
        // `warn`); a stall's flag may differ, and with it whether the figures are judged; where
        // both are, they agree.
        let mut extra = vec!["--config", config.as_str()];
        for s in set {
            extra.extend(["--set", s]);
        }
        let r = replay_json(&log, &extra);
        let rt0 = &r["trials"][0];
        assert!(only_stall_flags(&flag_kinds(rt0)), "replayed {rt0}");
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

/// Twenty nominal firings of the reference launcher over vcan in the emulated machine, an
/// acceptance campaign with `candump -L` recording beside the bench. None may be off the
/// launcher's own release velocity by more than 1 %, or carry a flag the launcher's stalls do
/// not explain (a silence, or a stretch no counter could date: not judged, figures absent); at
/// least 9 in 10 are judged. `LAUNCHBENCH_FIRINGS` sets the count.
#[test]
fn twenty_nominal_firings_over_vcan_with_candump_beside() {
    let Some(iface) = bus() else { return };
    let n: usize = std::env::var("LAUNCHBENCH_FIRINGS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    nominal_campaign_over_vcan(&iface, &common::reference(), n, "twenty");
}

/// The same for the counterless launcher (Kestrel's map: no rolling counter, so each frame is
/// dated by its arrival alone, through the emulator's bursts): ten firings, at least nine judged
/// (issue 20's bar), each within 1 % of the launcher's own launch velocity.
#[test]
fn ten_counterless_firings_over_vcan_are_judged_with_candump_beside() {
    let Some(iface) = bus() else { return };
    nominal_campaign_over_vcan(&iface, Path::new(&kestrel_config()), 10, "kestrel-ten");
}

/// `n` repeats of the vcan nominal plan with `config` on bench and launcher, candump beside:
/// the checks of the two tests above.
fn nominal_campaign_over_vcan(iface: &str, config: &Path, n: usize, tag: &str) {
    let dir = temp(tag);
    std::fs::create_dir_all(&dir).unwrap();
    let nominal = std::fs::read_to_string(common::repo("bench-configs/acceptance/vcan-nominal.toml")).unwrap();
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, nominal.replace("repeats = 3", &format!("repeats = {n}"))).unwrap();
    let log = dir.join("candump.log");
    let mut candump = candump_to(iface, None, &log);
    let sim = sim_launcher_for_campaign_with(iface, &config.display().to_string(), "600", &[])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let (_, report) = accept_with(iface, config, &plan, &dir.join("report"));
    sigint(sim.id());
    let sim_out = sim.wait_with_output().unwrap();
    let _ = candump.kill();
    let _ = candump.wait();
    let truths = releases_said(&sim_out.stderr);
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
        let kinds = flag_kinds(s);
        assert!(
            only_stall_flags(&kinds),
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
        "{tag}: {n} nominal firings over vcan (TCG) with candump beside ({lines} lines logged): {} fired, {judged} judged, worst {:.3} % off the launcher; {invalid} not judged (the launcher's stalls)",
        truths.len(),
        worst * 100.0
    );
    assert!(
        judged * 10 >= n * 9,
        "at least 9 in 10 firings are judged: {judged} of {n}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
