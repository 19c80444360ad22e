//! Bus outages on a real kernel vcan bus: the interface taken down, brought up, deleted and
//! created again mid-session, and down when `run` starts. Run by scripts/vcan-test (local
//! vcan, or a VM); without a bus each test skips, except under `CI=true`, where it fails.

mod common;

use common::vcan::{bus, inspect_json, ip, replay_json, run_summary, sim_launcher, spawn_run, temp, OwnVcan};
use std::time::Duration;

#[test]
fn outage_the_interface_down_up_and_recreated_mid_session_is_ridden_out() {
    let Some(iface) = bus() else { return };
    let rec = temp("outage.mcap");
    let run = spawn_run(&iface, &rec, &["--duration", "16"]);
    let sim = sim_launcher(&iface, "1.0", "13")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The firing (at about 1 s of the launcher's time, 0.25 s long) is over by then, even with
    // the emulated machine's slow process start.
    std::thread::sleep(Duration::from_secs(4));
    ip(&["link", "set", &iface, "down"]);
    std::thread::sleep(Duration::from_millis(500));
    ip(&["link", "set", &iface, "up"]);
    // Long enough for both to reopen (backoff up to 1 s, and the emulated machine's stalls)
    // before the next outage.
    std::thread::sleep(Duration::from_secs(4));
    // Deleted and created again (another index): the sockets must be opened anew.
    ip(&["link", "del", &iface]);
    std::thread::sleep(Duration::from_millis(300));
    ip(&["link", "add", "dev", &iface, "type", "vcan"]);
    ip(&["link", "set", &iface, "up"]);
    let sim = sim.wait_with_output().unwrap();
    let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
    eprintln!("outage: sim-launcher said:\n{sim_err}");
    assert!(sim.status.success(), "sim-launcher rides out the outages: {sim_err}");
    // sim-launcher's own account of the outages (it has no JSON output).
    assert!(sim_err.contains("the bus went away 2 time(s)"), "{sim_err}");
    let out = run.wait_with_output().unwrap();
    eprintln!(
        "outage: run exited {:?}; said:\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = run_summary(&out);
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
    let replayed = replay_json(&rec, &[]);
    assert_eq!(replayed["identical"], true, "{}", replayed["comparisons"]);
    let _ = std::fs::remove_file(&rec);
}

/// An interface that is down when `run` starts: the bench starts anyway, says the bus is away
/// (an outage from the start, on record), binds again once it is up, and finishes its file and
/// summary as after any outage.
#[test]
fn an_interface_down_at_start_is_an_outage_from_the_start_not_an_exit() {
    if bus().is_none() {
        return;
    }
    let down = OwnVcan::create("lbdown0", 16);
    ip(&["link", "set", &down.0, "down"]);
    let rec = temp("down-at-start.mcap");
    let run = spawn_run(&down.0, &rec, &["--duration", "4"]);
    std::thread::sleep(Duration::from_millis(1500));
    ip(&["link", "set", &down.0, "up"]);
    let out = run.wait_with_output().unwrap();
    eprintln!(
        "down at start: run exited {:?}; said:\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = run_summary(&out);
    let outages = summary["outages"].as_array().unwrap();
    assert!(!outages.is_empty(), "the down interface is an outage: {summary}");
    assert!(outages[0]["to_ns"].as_u64().is_some(), "and it ended: {outages:?}");
    let i = inspect_json(&rec);
    assert!(i["truncated"].is_null(), "{}", i["truncated"]);
    let _ = std::fs::remove_file(&rec);
}
