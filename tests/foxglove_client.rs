//! Foxglove's own protocol client (`@foxglove/ws-protocol`, run by Node.js from
//! `scripts/foxglove-client`) against `launchbench demo --live`: it is greeted, sees every
//! channel, subscribes before the firings and receives every recorded message, each one a JSON
//! object whose fields its channel's schema declares; the demo's account of that viewer
//! (sent, lost) matches what it received.
//!
//! Needs `node` and `npm ci --prefix scripts/foxglove-client` (scripts/test runs it). Without
//! them the test skips, saying so, except under CI=true, where it fails.

mod common;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn client_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/foxglove-client")
}

fn have_client() -> bool {
    let node = Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    node && client_dir().join("node_modules/@foxglove/ws-protocol").is_dir()
}

#[test]
fn foxglove_reference_client_receives_every_recorded_message() {
    if !have_client() {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true: node and scripts/foxglove-client/node_modules are needed (scripts/test runs npm ci)"
        );
        eprintln!("skipping: no node or no `npm ci --prefix scripts/foxglove-client` here; scripts/test and CI run it");
        return;
    }
    let dir = common::scratch("foxglove");
    let record = dir.join("demo.mcap");
    let mut demo = common::bin()
        .args([
            "demo",
            "--json",
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "1.5",
            "--record-file",
        ])
        .arg(&record)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(demo.stderr.take().unwrap()).lines();
    let url = stderr
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| {
            l.strip_prefix("live view: ")
                .and_then(|r| r.split_whitespace().next())
                .map(String::from)
        })
        .expect("the demo says where the live view is");
    let client = Command::new("node")
        .arg(client_dir().join("check.cjs"))
        .arg(&url)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = demo.stdout.take().unwrap();
    let summary = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut text).unwrap();
        text
    });
    let rest: Vec<String> = stderr.map_while(Result::ok).collect();
    let status = demo.wait().unwrap();
    let summary: serde_json::Value = serde_json::from_str(&summary.join().unwrap()).expect("demo --json");
    let out = client.wait_with_output().unwrap();
    assert!(status.code().is_some(), "demo: {status}\n{}", rest.join("\n"));
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("client output ({e}): {}", String::from_utf8_lossy(&out.stdout)));
    eprintln!("{seen:#}\n{}", rest.join("\n"));

    assert_eq!(seen["subprotocol"], "foxglove.websocket.v1");
    assert_eq!(seen["serverInfo"]["name"], "launchbench");
    assert_eq!(seen["problemCount"], 0, "{}", seen["problems"]);
    assert!(seen["statuses"].as_array().unwrap().is_empty(), "{}", seen["statuses"]);

    // The demo's account of its one viewer, in its JSON summary: every message on its
    // subscriptions offered and sent, none lost.
    let counts = seen["counts"].as_object().unwrap();
    let received: u64 = counts.values().map(|v| v.as_u64().unwrap()).sum();
    let viewers = summary["live_view"]["viewers"].as_array().unwrap();
    assert_eq!(viewers.len(), 1, "{}", summary["live_view"]);
    let v = &viewers[0];
    assert_eq!(
        (v["offered"].as_u64(), v["sent"].as_u64(), v["lost"].as_u64()),
        (Some(received), Some(received), Some(0)),
        "{v}"
    );

    // Every recorded channel, message for message (/session is written when the file closes).
    let info = launchbench::shell::inspect::inspect(&record).unwrap();
    let mut compared = 0;
    for (topic, n) in &info.channels {
        if topic == "/session" {
            continue;
        }
        assert_eq!(counts.get(topic).and_then(|v| v.as_u64()), Some(*n), "{topic}");
        compared += 1;
    }
    assert!(
        compared >= 12 && counts["/can/raw"].as_u64().unwrap() > 5_000,
        "{compared} channels"
    );
    assert_eq!(
        compared,
        counts.len(),
        "the client saw no channel that was not recorded"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
