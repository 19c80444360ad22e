//! `launchbench survey` on a candump log of a virtual launcher's firing: rates, counters, the
//! candidate signals and a skeleton that parses as TOML.

mod common;

use launchbench::can::candump::LogWriter;
use launchbench::lockstep::Lockstep;

#[test]
fn survey_of_a_firing_log_finds_the_contract_and_writes_a_skeleton() {
    let cfg = launchbench::config::reference();
    let opts = launchbench::launcher::LauncherOptions {
        auto_fire_s: Some(0.6),
        ..Default::default()
    };
    let mut s = Lockstep::new(&cfg, opts);
    s.run_until(1_500_000_000);
    let dir = common::scratch("survey");
    let log = dir.join("firing.log");
    let mut text = Vec::new();
    let mut w = LogWriter::new(&mut text, "can0");
    for r in &s.records {
        if let launchbench::bench::Record::Raw(f) = r {
            w.write(f).unwrap();
        }
    }
    // A line that is not text, and one that is not a frame: counted, not fatal.
    text.extend_from_slice(b"\xff\xfe\nnot a frame\n");
    std::fs::write(&log, &text).unwrap();
    let out = common::bin()
        .args(["survey", "--skeleton", "--json"])
        .arg(&log)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["unreadable_lines"], 2);
    let ids = v["ids"].as_array().unwrap();
    let enc = ids.iter().find(|i| i["message"] == "UPPER_ENCODER").unwrap();
    assert!((enc["rate_hz"].as_f64().unwrap() - 1000.0).abs() < 5.0, "{enc}");
    let state = ids.iter().find(|i| i["message"] == "LAUNCHER_STATE").unwrap();
    assert!((state["period_ms"].as_f64().unwrap() - 20.0).abs() < 1.0, "{state}");
    let skeleton: toml::Table = toml::from_str(v["skeleton"].as_str().unwrap()).unwrap();
    assert_eq!(
        skeleton["signals"]["pressure"]["signal"].as_str(),
        Some("PressureGauge")
    );
    assert_eq!(
        skeleton["signals"]["launcher_state"]["message"].as_str(),
        Some("LAUNCHER_STATE")
    );
    // The text form names what it found.
    let out = common::bin().arg("survey").arg(&log).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("UPPER_ENCODER") && text.contains("steps of +1"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
