//! Vector BLF and ASC logs written by python-can (the reference other tools are judged by) of
//! the same frames as a candump log of a firing: `replay` of each gives the same trials and
//! `decode` of each the same signal values. Without python-can the test is skipped outside CI
//! and fails in CI (`.ci/run` installs it).

mod common;

use common::{bin, reference, repo, scratch};
use std::path::Path;
use std::process::Command;

/// Reads the candump log `src` with python-can and writes it as BLF and ASC (names that do
/// not say the format: the kind is told by content).
const CONVERT: &str = r#"
import sys, can
src, blf, asc = sys.argv[1:4]
msgs = list(can.CanutilsLogReader(src))
with can.ASCWriter(asc) as w:
    for m in msgs:
        w.on_message_received(m)
# BLFWriter truncates (t - start) * 1e9 to whole ns: half a ns makes it round, so that
# 0.123456 s is 123456000 ns, not 123455999.
for m in msgs:
    m.timestamp += 0.5e-9
with can.BLFWriter(blf) as w:
    for m in msgs:
        w.on_message_received(m)
print(len(msgs))
"#;

fn python_can() -> bool {
    common::python_module("can", "python-can", "interchange")
}

fn json(args: &[&str]) -> serde_json::Value {
    let o = bin().args(args).output().unwrap();
    assert!(
        o.status.code().is_some_and(|c| c < 2),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{args:?}: {e}"))
}

fn decoded(log: &Path) -> Vec<serde_json::Value> {
    let cfg = reference();
    let o = bin()
        .args([
            "decode",
            "--config",
            cfg.to_str().unwrap(),
            "--json",
            log.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            // Times are compared apart (ASC anchors to the millisecond).
            v.as_object_mut().unwrap().remove("t");
            v
        })
        .collect()
}

#[test]
fn blf_and_asc_of_python_can_replay_and_decode_as_the_candump_log() {
    if !python_can() {
        return;
    }
    let dir = scratch("interchange");
    let (_, log) = common::demo_firing_as_candump(&dir);
    let (blf, asc) = (dir.join("firing-b.bin"), dir.join("firing-a.txt"));
    let py = Command::new("python3")
        .env("TZ", "UTC")
        .args([
            "-c",
            CONVERT,
            log.to_str().unwrap(),
            blf.to_str().unwrap(),
            asc.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    let cfg = reference();
    let replayed = |p: &Path| {
        json(&[
            "replay",
            p.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--json",
        ])
    };
    let base = replayed(&log);
    assert_eq!(base["format"], "candump");
    let trials = &base["trials"];
    assert_eq!(trials.as_array().unwrap().len(), 2, "the demo's two firings");
    for (p, format) in [(&blf, "blf"), (&asc, "asc")] {
        let r = replayed(p);
        assert_eq!(r["format"], format);
        assert_eq!(r["frames"], base["frames"], "{format}");
        assert_eq!(r["unreadable_lines"], 0, "{format}: {}", r["notes"]);
        assert_eq!(&r["trials"], trials, "{format}");
        assert!(
            r["notes"].to_string().contains("times count from"),
            "{format}: {}",
            r["notes"]
        );
    }
    let want = decoded(&log);
    assert!(want.len() > 1000, "{}", want.len());
    for p in [&blf, &asc] {
        assert_eq!(decoded(p), want, "{}", p.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A BLF log of two buses, written by python-can: all read by default (and said), one with
/// --channel, a channel it does not have refused naming those it has.
#[test]
fn channels_of_a_blf_log() {
    if !python_can() {
        return;
    }
    let dir = scratch("interchange-channels");
    let blf = dir.join("two-buses");
    let py = Command::new("python3")
        .args([
            "-c",
            r#"
import sys, can
with can.BLFWriter(sys.argv[1]) as w:
    for i in range(100):
        w.on_message_received(can.Message(timestamp=1700000000 + i * 0.01, arbitration_id=0x110, data=bytes(8), channel=i % 2))
"#,
            blf.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    let dbc = repo("dbc/launcher.dbc");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "survey",
            blf.to_str().unwrap(),
            "--dbc",
            dbc.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(extra);
        bin().args(&args).output().unwrap()
    };
    let all = run(&[]);
    assert!(all.status.success());
    let v: serde_json::Value = serde_json::from_slice(&all.stdout).unwrap();
    assert_eq!(v["frames"], 100);
    assert!(String::from_utf8_lossy(&all.stderr).contains("blf log of channels 1, 2: all read"));
    let one: serde_json::Value = serde_json::from_slice(&run(&["--channel", "2"]).stdout).unwrap();
    assert_eq!(one["frames"], 50);
    let none = run(&["--channel", "3"]);
    assert!(!none.status.success());
    assert!(
        String::from_utf8_lossy(&none.stderr).contains("no channel 3 in this blf log; it has channels 1, 2"),
        "{}",
        String::from_utf8_lossy(&none.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `inspect` of a CAN log (python-can's BLF and ASC, the candump text) counts its frames by
/// channel and kind; one cut short says what it could not read and where; `ledger rebuild`
/// refuses a log by its kind and says how its firings reach the ledger.
#[test]
fn inspect_counts_a_logs_frames_and_rebuild_refuses_a_log() {
    if !python_can() {
        return;
    }
    let dir = scratch("interchange-inspect");
    let (blf, asc) = (dir.join("bus-a"), dir.join("bus-b"));
    let py = Command::new("python3")
        .args([
            "-c",
            r#"
import sys, can
msgs = []
for i in range(90):
    msgs.append(can.Message(timestamp=1700000000 + i * 0.01, arbitration_id=0x110 + i % 3, is_extended_id=False, data=bytes(8), channel=i % 2))
msgs.append(can.Message(timestamp=1700000001.0, arbitration_id=0x18FF0001, is_extended_id=True, data=bytes(8), channel=0))
msgs.append(can.Message(timestamp=1700000001.1, arbitration_id=0x120, is_extended_id=False, is_fd=True, bitrate_switch=True, data=bytes(range(12)), channel=1))
msgs.append(can.Message(timestamp=1700000001.2, arbitration_id=0x121, is_extended_id=False, is_remote_frame=True, dlc=2, channel=1))
msgs.append(can.Message(timestamp=1700000001.3, is_error_frame=True, channel=0))
# python-can numbers channels from 0 and writes them from 1.
for path, writer in ((sys.argv[1], can.BLFWriter), (sys.argv[2], can.ASCWriter)):
    with writer(path) as w:
        for m in msgs:
            w.on_message_received(m)
"#,
            blf.to_str().unwrap(),
            asc.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    for (path, kind) in [(&blf, "blf"), (&asc, "asc")] {
        let v = json(&["inspect", path.to_str().unwrap(), "--json"]);
        assert_eq!(v["kind"], kind, "{v}");
        assert_eq!(v["frames"], 94, "{v}");
        assert_eq!(
            (
                &v["classic_frames"],
                &v["fd_frames"],
                &v["remote_frames"],
                &v["error_frames"]
            ),
            (&91.into(), &1.into(), &1.into(), &1.into()),
            "{v}"
        );
        // 0x110–0x112, the 29-bit one, 0x120, 0x121.
        assert_eq!(
            (&v["identifiers"], &v["extended_frames"]),
            (&6.into(), &1.into()),
            "{v}"
        );
        let channels: Vec<(String, u64)> = v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c["name"].as_str().unwrap().to_string(), c["frames"].as_u64().unwrap()))
            .collect();
        assert_eq!(channels, [("1".to_string(), 47), ("2".to_string(), 47)], "{v}");
        let span_ns = v["end_ns"].as_u64().unwrap() - v["start_ns"].as_u64().unwrap();
        assert!((span_ns as i64 - 1_300_000_000).abs() < 1_000_000, "{span_ns}");
        let text = bin().args(["inspect", path.to_str().unwrap()]).output().unwrap();
        assert!(text.status.success());
        let text = String::from_utf8_lossy(&text.stdout);
        assert!(
            text.contains(&format!("({kind} log)")) && text.contains("94 frames over 1.300 s"),
            "{text}"
        );

        let rebuilt = bin()
            .args(["ledger", "rebuild", path.to_str().unwrap(), "--ledger"])
            .arg(dir.join(format!("{kind}.sqlite")))
            .output()
            .unwrap();
        assert_eq!(rebuilt.status.code(), Some(1));
        let err = String::from_utf8_lossy(&rebuilt.stderr);
        assert!(
            err.contains(&format!("a {kind} CAN log, not a launchbench recording"))
                && err.contains("launchbench replay LOG"),
            "{err}"
        );
    }
    // A BLF cut short: what was read is counted, what was not is said with its position.
    let bytes = std::fs::read(&blf).unwrap();
    let cut = dir.join("cut");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let v = json(&["inspect", cut.to_str().unwrap(), "--json"]);
    assert_eq!(v["kind"], "blf");
    let problems = v["problems"].as_array().unwrap();
    assert!(
        problems
            .iter()
            .any(|p| p["what"].as_str().unwrap().starts_with("unreadable")
                && p["first"].as_str().unwrap().contains("byte")),
        "{v}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
