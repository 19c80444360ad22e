//! `launchbench accept` end to end against the built-in virtual launcher (in-process bus, real
//! time): the reports, their formats, and the replay of the campaign recording.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{bin, repo};

/// The campaigns run in real time against a launcher on a thread of its own: two at once on a
/// two-core machine would starve each other's launcher (and the sensors would really go silent).
/// A test that runs one holds this throughout, its rendering and replays included.
static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn accept(plan: &str, faults: &[&str], dir: &Path) -> (Option<i32>, serde_json::Value) {
    let _ = std::fs::remove_dir_all(dir);
    let mut c = bin();
    c.args(["accept", "--iface", "virtual", "--config"])
        .arg(repo("bench-configs/reference.toml"))
        .arg("--plan")
        .arg(repo(&format!("bench-configs/acceptance/{plan}")))
        .arg("--report")
        .arg(dir);
    for f in faults {
        c.args(["--fault", f]);
    }
    let out = c.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}");
    // The text summary states the detection power, or how to state it.
    assert!(
        stdout.contains("detection power not stated: run `launchbench power"),
        "{stdout}"
    );
    let report = std::fs::read(dir.join("report.json"))
        .unwrap_or_else(|e| panic!("no report.json ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    (out.status.code(), serde_json::from_slice(&report).unwrap())
}

fn tmp(name: &str) -> PathBuf {
    common::scratch("accept").join(name)
}

/// Every test case of a JUnit file: (classname, name, failed).
fn junit_cases(path: &Path) -> Vec<(String, String, bool)> {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text).expect("junit.xml is well-formed XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "testsuites");
    let suites: Vec<_> = root.children().filter(|n| n.has_tag_name("testsuite")).collect();
    assert_eq!(suites.len(), 1);
    let suite = suites[0];
    let cases: Vec<_> = suite
        .children()
        .filter(|n| n.has_tag_name("testcase"))
        .map(|c| {
            (
                c.attribute("classname").unwrap().to_string(),
                c.attribute("name").unwrap().to_string(),
                c.children().any(|n| n.has_tag_name("failure")),
            )
        })
        .collect();
    let count = |a: &str| suite.attribute(a).unwrap().parse::<usize>().unwrap();
    assert_eq!(count("tests"), cases.len(), "tests= counts the test cases");
    assert_eq!(
        count("failures"),
        cases.iter().filter(|c| c.2).count(),
        "failures= counts the failures"
    );
    assert!(
        suite.children().any(|n| n.has_tag_name("properties")),
        "traceability as properties"
    );
    cases
}

/// The failed criteria (as "trial-NN/criterion") that this machine, not the bench, caused:
/// `no_sensor_faults` failed only by `sensor_stale` flags raised inside a stretch where the
/// machine did not run the virtual launcher, whose sensors were then really silent (the report
/// lists those stalls). Any other failed criterion is returned in the second list.
fn failures(report: &serde_json::Value) -> (Vec<String>, Vec<String>) {
    let stalls: Vec<(u64, u64)> = report["virtual_launcher_stalls"]
        .as_array()
        .expect("the report lists the virtual launcher's stalls")
        .iter()
        .map(|s| (s["from_ns"].as_u64().unwrap(), s["to_ns"].as_u64().unwrap()))
        .collect();
    let in_stall = |t: u64| stalls.iter().any(|&(from, to)| from <= t && t <= to + 2_000_000);
    let (mut machine, mut real) = (Vec::new(), Vec::new());
    for (i, trial) in report["trials"].as_array().unwrap().iter().enumerate() {
        let flags = trial["summary"]["flags"].as_array().cloned().unwrap_or_default();
        let stale_in_stalls = flags
            .iter()
            .all(|f| f["kind"] == "sensor_stale" && in_stall(f["t_ns"].as_u64().unwrap()));
        let lost = trial["counters"]["encoder_frames_lost"].as_u64().unwrap_or(0);
        for c in trial["criteria"].as_array().unwrap() {
            if c["pass"] == true {
                continue;
            }
            let name = format!("trial-{:02}/{}", i + 1, c["name"].as_str().unwrap());
            if c["name"] == "no_sensor_faults" && stale_in_stalls && lost == 0 {
                machine.push(name);
            } else {
                real.push(name);
            }
        }
    }
    (machine, real)
}

#[test]
fn nominal_campaign_passes_with_reports_that_parse_render_and_replay() {
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmp("nominal");
    let (code, report) = accept("nominal.toml", &[], &dir);
    let (machine, real) = failures(&report);
    assert!(real.is_empty(), "{real:?}: {}", report["trials"]);
    if !machine.is_empty() {
        eprintln!(
            "this machine stalled the virtual launcher {} times (its sensors went silent): {machine:?} failed for that",
            report["virtual_launcher_stalls"].as_array().map_or(0, Vec::len)
        );
    }
    let pass = machine.is_empty();
    assert_eq!(code, Some(if pass { 0 } else { 1 }), "{}", report["trials"]);
    assert_eq!(report["pass"], pass);
    assert_eq!(report["trials_judged"], 3);
    let t = &report["traceability"];
    for key in [
        "git_commit",
        "config_sha256",
        "plan_sha256",
        "dbc_sha256",
        "recording_sha256",
        "kernel",
    ] {
        assert!(
            t[key].as_str().is_some_and(|s| !s.is_empty()),
            "traceability.{key}: {t}"
        );
    }
    let rec = std::fs::read(dir.join("campaign.mcap")).unwrap();
    assert_eq!(t["recording_sha256"], launchbench::shell::recorder::sha256_hex(&rec));
    // Every criterion of every trial: measured, limit, pass.
    for trial in report["trials"].as_array().unwrap() {
        for c in trial["criteria"].as_array().unwrap() {
            assert!(
                c["measured"].is_number() && c["limit"].is_string() && c["pass"].is_boolean(),
                "{c}"
            );
        }
    }
    let cases = junit_cases(&dir.join("junit.xml"));
    let per_trial = report["trials"][0]["criteria"].as_array().unwrap().len();
    assert_eq!(
        cases.len(),
        3 * per_trial + 1,
        "one test case per trial × criterion, and the campaign's interface drops"
    );
    assert!(cases
        .iter()
        .any(|c| c.0 == "campaign" && c.1 == "interface_dropped" && !c.2));
    let failed: Vec<String> = cases
        .iter()
        .filter(|c| c.2)
        .map(|c| format!("{}/{}", &c.0[..8], c.1))
        .collect();
    assert_eq!(failed, machine, "JUnit fails exactly the failed criteria");

    // The HTML is self-contained: nothing fetched from elsewhere.
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    for outside in ["http://", "https://", "<script", "<link", "src=", "@import", "url("] {
        let hits: Vec<_> = html.match_indices(outside).collect();
        // SVG's own namespace declaration is an identifier, not a fetch.
        let fetches = hits
            .iter()
            .filter(|(i, _)| !html[..*i].ends_with("xmlns=\"") && !html[i.saturating_sub(12)..*i].contains("xmlns"))
            .count();
        assert_eq!(fetches, 0, "report.html refers outside itself: {outside}");
    }
    assert_eq!(html.matches("<svg").count(), 3, "a figure per trial");
    for panel in [
        "Velocity",
        "Acceleration",
        "Cylinder pressure",
        "tolerance tube",
        "twin",
        "measured",
    ] {
        assert!(html.matches(panel).count() >= 3, "{panel} in every trial's figure");
    }
    screenshot(&dir.join("report.html"));

    // Replay of the recording: identical channels and verdicts.
    let out = bin()
        .arg("replay")
        .arg(dir.join("campaign.mcap"))
        .arg("--json")
        .output()
        .unwrap();
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["identical"], true, "{}", r["comparisons"]);
    let verdicts: Vec<_> = r["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["verdict"].clone())
        .collect();
    let live: Vec<_> = report["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["summary"]["verdict"].clone())
        .collect();
    assert_eq!(verdicts, live);
    // Re-judged by replay --report with the attached plan: the same judgement.
    let again = tmp("nominal-replayed");
    let out = bin()
        .arg("replay")
        .arg(dir.join("campaign.mcap"))
        .arg("--report")
        .arg(&again)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(if pass { 0 } else { 1 }),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rj: serde_json::Value = serde_json::from_slice(&std::fs::read(again.join("report.json")).unwrap()).unwrap();
    assert_eq!(rj["pass"], pass);
    assert_eq!(rj["traceability"]["source"], "replay");
    // The virtual launcher's stalls come back from the recording (/launcher/stall), and with them
    // the same excused sensor silences.
    let excused = |r: &serde_json::Value| -> Vec<serde_json::Value> {
        r["trials"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["excused"].clone())
            .collect()
    };
    assert_eq!(
        excused(&rj),
        excused(&report),
        "the replayed report excuses what the live one did"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&again);
}

/// Renders the page in headless Chromium to a PNG and checks it is not blank. Chromium is
/// Debian's `chromium` (`.ci/run` installs it); without it the test fails in CI and says so
/// elsewhere.
fn screenshot(html: &Path) {
    let chromium = ["chromium", "chromium-browser", "google-chrome"].into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    let Some(chromium) = chromium else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: headless Chromium is needed to render report.html (apt-get install chromium)"
        );
        eprintln!("skipping the screenshot: no chromium here (apt-get install chromium); CI runs it");
        return;
    };
    let png = html.with_extension("png");
    let profile = html.with_file_name("chromium-profile");
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1100,2400",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}", html.display()))
        .output()
        .unwrap();
    let bytes =
        std::fs::read(&png).unwrap_or_else(|e| panic!("no screenshot ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    // A blank 1100 × 2400 page compresses to a few kilobytes; tables and plots do not.
    assert!(bytes.len() > 50_000, "screenshot of {} bytes looks blank", bytes.len());
}

#[test]
fn a_fault_in_the_second_firing_fails_that_trial_in_every_report() {
    let _one_at_a_time = REAL_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmp("fault");
    let (code, report) = accept("fault-friction.toml", &["friction:n=400,firing=2"], &dir);
    assert_eq!(code, Some(1));
    assert_eq!(report["pass"], false);
    // Only the second firing fails for the bench's reasons (the machine may add a stale sensor).
    let (_, real) = failures(&report);
    assert!(
        !real.is_empty() && real.iter().all(|c| c.starts_with("trial-02/")),
        "{real:?}"
    );
    let cases = junit_cases(&dir.join("junit.xml"));
    let failed: Vec<_> = cases.iter().filter(|c| c.2).collect();
    assert!(
        failed
            .iter()
            .all(|c| c.0.starts_with("trial-02") || c.1 == "no_sensor_faults"),
        "{failed:?}"
    );
    assert!(failed.iter().any(|c| c.1 == "no_deviation_flags"), "{failed:?}");
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(
        html.contains("Campaign FAIL") && html.contains("mechanical"),
        "the page shows the failure and the flag"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_plan_names_file_line_and_field() {
    let dir = tmp("badplan");
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("plan.toml");
    let text = std::fs::read_to_string(repo("bench-configs/acceptance/nominal.toml"))
        .unwrap()
        .replace("inflation_pressure_pa = 531000.0", "inflation_pressure_pa = -5.0");
    std::fs::write(&plan, &text).unwrap();
    let out = bin()
        .args(["accept", "--iface", "virtual", "--config"])
        .arg(repo("bench-configs/reference.toml"))
        .arg("--plan")
        .arg(&plan)
        .arg("--report")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = text.lines().position(|l| l.contains("= -5.0")).unwrap() + 1;
    assert!(
        err.contains(&format!("plan.toml:{line}: trial[0].inflation_pressure_pa")),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
