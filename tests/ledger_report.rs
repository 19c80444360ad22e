//! `ledger report`: the dashboard of a ledger of three units' campaigns of the virtual
//! launcher, one unit with a fault growing from campaign to campaign and a serial that is
//! markup. The page holds the CLI's figures (yield, the capability table in its Cpk order),
//! flags the drifting unit, escapes the hostile serial, is refused over an existing page
//! without --force, and renders in headless Chromium.

mod common;

use common::bin;
use launchbench::campaign;
use launchbench::config::{self, Override};
use launchbench::launcher::LauncherOptions;
use launchbench::ledger::{self, LedgerRows, ParameterRow};
use launchbench::shell::ledger::Ledger;
use launchbench::shell::recorder::RecordingInfo;
use serde_json::Value;
use std::path::Path;
use std::process::Command;

/// The unit whose serial is markup: it must reach the page as text.
const HOSTILE: &str = "<script>alert(\"SN-B\")</script>";

/// Three units, four campaigns each of three firings, run in lock step and written to the
/// ledger with the rows a live `accept` writes (`ledger::campaign_rows`); unit SN-C's extra
/// friction grows by 40 N from campaign to campaign. SN-C also gets four fits whose rail
/// friction rises (rows as `identify` writes them; tests/ledger.rs runs `identify` itself).
fn fleet(dir: &Path) -> std::path::PathBuf {
    let cfg = config::reference();
    let plan = campaign::parse_plan("fleet.toml", &common::campaign::three_pressures_plan("fleet")).unwrap();
    let path = dir.join("fleet.sqlite");
    let _ = std::fs::remove_file(&path);
    let mut l = Ledger::open(&path).unwrap();
    let day0: i64 = 1_797_000_000_000_000_000;
    for (u, unit) in ["SN-A", HOSTILE, "SN-C"].into_iter().enumerate() {
        for k in 0..4i64 {
            let started_ns = day0 + (k * 3 + u as i64) * 86_400_000_000_000;
            let mut faults = Vec::new();
            if unit == "SN-C" && k > 0 {
                faults.push(format!("friction:n={}", 40 * k).parse().unwrap());
            }
            let opts = LauncherOptions {
                charge_time_s: plan.charge_time_s,
                faults,
                ..LauncherOptions::default()
            };
            let id = ledger::Identity {
                unit: Some(config::Unit {
                    serial: unit.into(),
                    part_number: Some("WL-1".into()),
                    revision: None,
                }),
                // A station name is the operator's text too.
                station: if k % 2 == 0 {
                    "bench-0".into()
                } else {
                    "bench-1 <i>&</i>".into()
                },
                operator: None,
            };
            let plant = config::parse(
                "plant",
                config::REFERENCE_TOML,
                &[format!("cylinder.efficiency={}", [0.9, 0.901, 0.899][u])
                    .parse::<Override>()
                    .unwrap()],
            )
            .unwrap();
            let mcap = dir.join(format!("{u}-{k}.mcap"));
            let info = RecordingInfo {
                config_name: "reference".into(),
                config_text: cfg.text.clone(),
                dbc_text: cfg.bus.dbc_text.clone(),
                interface: "lockstep".into(),
                ..RecordingInfo::default()
            };
            let rec = common::campaign::record(&cfg, &plant, plan.clone(), opts, &mcap, info, None);
            let key = ledger::session_key("accept", &[&u.to_string(), &k.to_string()]);
            let start = ledger::SessionStart {
                key: &key,
                command: "accept",
                identity: &id,
                plan: Some(&plan),
                config: "reference.toml",
                config_sha256: "c",
                dbc_sha256: "d",
                software: "launchbench test",
                started_ns,
            };
            l.begin_session(&start.row()).unwrap();
            let rows: Vec<LedgerRows> = rec
                .results
                .iter()
                .map(|r| ledger::campaign_rows(&key, Some(unit), r))
                .collect();
            l.add_all(&rows).unwrap();
            let outcome = ledger::campaign_outcome(&plan, &rec.results, false);
            l.finish_session(&key, outcome, None).unwrap();
            let _ = std::fs::remove_file(&mcap);
        }
    }
    for k in 0..4i64 {
        let key = ledger::session_key("identify", &["SN-C", &k.to_string()]);
        let id = ledger::Identity {
            unit: Some(config::Unit {
                serial: "SN-C".into(),
                part_number: None,
                revision: None,
            }),
            station: "bench-0".into(),
            operator: None,
        };
        let start = ledger::SessionStart {
            key: &key,
            command: "identify",
            identity: &id,
            plan: None,
            config: "reference.toml",
            config_sha256: "c",
            dbc_sha256: "d",
            software: "launchbench test",
            started_ns: day0 + (k * 3 + 2) * 86_400_000_000_000 + 1,
        };
        l.begin_session(&start.row()).unwrap();
        l.add(&LedgerRows {
            parameters: vec![ParameterRow {
                session: key.clone(),
                unit: Some("SN-C".into()),
                key: "friction.slider_rail".into(),
                value: 0.05 + 0.004 * k as f64,
                std_error: 0.001,
                si_unit: "".into(),
            }],
            ..LedgerRows::default()
        })
        .unwrap();
        l.finish_session(&key, "fitted", None).unwrap();
    }
    path
}

fn ledger_cmd(l: &Path, args: &[&str]) -> std::process::Output {
    bin().arg("ledger").args(args).arg("--ledger").arg(l).output().unwrap()
}

fn ledger_json(l: &Path, args: &[&str]) -> Value {
    let out = ledger_cmd(l, &[args, &["--json"]].concat());
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn the_dashboard_shows_the_fleet_flags_the_drifting_unit_and_escapes_the_ledger() {
    let dir = common::scratch("ledger-report");
    let l = fleet(&dir);
    let out_dir = dir.join("dash");
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = ledger_cmd(&l, &["report", out_dir.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("3 units, 36 trials; drifting: SN-C"), "{stdout}");
    let index = out_dir.join("index.html");
    let html = std::fs::read_to_string(&index).unwrap();

    // Self-contained: nothing fetched, no script of its own.
    for bad in ["<script", "src=\"http", "href=\"http", "@import", "url("] {
        assert!(!html.contains(bad), "{bad} in the page");
    }
    // The hostile serial and station are there as text.
    assert!(
        html.contains("&lt;script&gt;alert(&quot;SN-B&quot;)&lt;/script&gt;"),
        "the serial, escaped"
    );
    assert!(
        html.contains("bench-1 &lt;i&gt;&amp;&lt;/i&gt;"),
        "the station, escaped"
    );
    assert!(!html.contains("<i>&</i>"));

    // Yield by plan as `ledger yield` gives it: 3 of 3 first campaigns passed, its interval.
    let y = &ledger_json(&l, &["yield"])[0];
    assert_eq!(
        (y["units"].as_u64(), y["first_pass"].as_u64()),
        (Some(3), Some(3)),
        "{y}"
    );
    let row = format!(
        "<td>{}</td><td>3</td><td>3</td><td class=\"num\">100.0 %</td><td>{:.1}–100.0 %</td>",
        y["group"].as_str().unwrap(),
        100.0 * y["ci95"][0].as_f64().unwrap()
    );
    assert!(html.contains(&row), "{row}");
    for by in ["plan", "station", "day"] {
        assert!(html.contains(&format!("ledger yield --by {by}")), "{by}");
    }
    // By station: every unit's first campaign was at bench-0 (the station of the first attempt).
    let ys = ledger_json(&l, &["yield", "--by", "station"]);
    assert_eq!(ys.as_array().unwrap().len(), 1, "{ys}");
    assert!(html.contains("<td>bench-0</td><td>3</td><td>3</td>"));

    // The capability table in `ledger capability`'s order (worst Cpk first), n = 12 marked few.
    let cap = ledger_json(&l, &["capability"]);
    let cap = cap.as_array().unwrap();
    let table = &html[html.find("<table class=\"cap\">").unwrap()..];
    let table = &table[..table.find("</table>").unwrap()];
    let rows: Vec<&str> = table.split("<tr>").skip(2).collect();
    assert_eq!(rows.len(), cap.len(), "{table}");
    let cpks: Vec<String> = cap
        .iter()
        .map(|r| {
            r["capability"]["cpk"]
                .as_f64()
                .map_or("–".to_string(), |v| format!("{v:.2}"))
        })
        .collect();
    for ((row, r), cpk) in rows.iter().zip(cap).zip(&cpks) {
        let name = r["name"].as_str().unwrap();
        let condition = r["condition"].as_str().unwrap();
        assert!(
            row.contains(&format!("<td>{condition}</td><td>{name}</td>")),
            "{row} is not {condition} {name}"
        );
        assert!(row.contains(&format!("\">{cpk}</td>")), "{row}: Cpk {cpk}");
        assert!(row.contains("<td>12 <span class=\"few\">few</span></td>"), "{row}");
    }
    let first: Vec<f64> = cap.iter().filter_map(|r| r["capability"]["cpk"].as_f64()).collect();
    assert!(first.windows(2).all(|w| w[0] <= w[1]), "worst first: {first:?}");
    assert!(
        first[0] < 1.0,
        "the twin error of the degrading fleet is not capable: {first:?}"
    );
    assert!(rows[0].contains("class=\"cpk bad\""), "{}", rows[0]);

    // Control charts of the measured figures, with rule violations ringed.
    for name in ["launch_velocity", "twin_velocity_error"] {
        assert!(html.contains(&format!("ledger control {name}</span>")), "{name}");
    }
    assert!(html.contains("class=\"ring\""), "a point breaking a rule is marked");
    assert!(
        !html.contains("ledger control no_sensor_faults"),
        "counts are not charted"
    );

    // SN-C drifts and is flagged: at the top, in the units table, in its own section. The
    // others are not.
    let drift_c = ledger_json(&l, &["drift", "SN-C"]);
    let tw = drift_c
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == "twin_error_rel")
        .unwrap();
    assert_eq!(tw["trend"]["drifting"], true, "{tw}");
    let top = &html[..html.find("<nav>").unwrap()];
    assert!(
        top.contains("<b>Drifting:</b> <a href=\"#unit-534e2d43\">SN-C</a>"),
        "{top}"
    );
    assert!(!top.contains("SN-A") && !top.contains("&lt;script"), "{top}");
    assert!(html.contains("<section class=\"unit drifting\" id=\"unit-534e2d43\">"));
    assert!(
        html.contains("<section class=\"unit\" id=\"unit-534e2d41\">"),
        "SN-A is not drifting"
    );
    assert_eq!(html.matches("<section class=\"unit drifting\"").count(), 1);
    // Its drift table: the CLI's slope, and the fits' row.
    let sn_c = &html[html.find("id=\"unit-534e2d43\"").unwrap()..];
    let sn_c = &sn_c[..sn_c.find("</section>").unwrap()];
    assert!(
        sn_c.contains(&format!("{:.3e}", tw["trend"]["slope"].as_f64().unwrap())),
        "{sn_c}"
    );
    assert!(sn_c.contains("friction.slider_rail"), "{sn_c}");
    assert!(
        sn_c.contains("too few to reject"),
        "four fits cannot reject at α = 0.01: {sn_c}"
    );
    // Its history: 12 trials, oldest first, with the failures of the later campaigns.
    let trials = &sn_c[sn_c.find("<table class=\"trials\">").unwrap()..];
    assert_eq!(trials.matches("<tr><td>").count(), 12, "{trials}");
    assert!(trials.contains("<td class=\"bad\">FAIL</td>"));
    assert!(trials.contains(" ± "), "figures with their uncertainty");

    // Not over an existing page without --force; with it, replaced.
    std::fs::write(&index, "earlier").unwrap();
    let out = ledger_cmd(&l, &["report", out_dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read_to_string(&index).unwrap(), "earlier");
    let out = ledger_cmd(&l, &["report", out_dir.to_str().unwrap(), "--force"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::read_to_string(&index).unwrap().starts_with("<!DOCTYPE html>"));

    render(&index);
}

/// Renders the page in headless Chromium (as tests/accept_cli.rs renders the campaign report):
/// the DOM has the tables and charts, the screenshot is not blank. Without Chromium the test
/// fails in CI and says so elsewhere.
fn render(html: &Path) {
    let chromium = ["chromium", "chromium-browser", "google-chrome"].into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    let Some(chromium) = chromium else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: headless Chromium is needed to render the dashboard (apt-get install chromium)"
        );
        eprintln!("skipping the rendering: no chromium here (apt-get install chromium); CI runs it");
        return;
    };
    let profile = html.with_file_name("chromium-profile");
    let run = |args: &[String]| {
        Command::new(chromium)
            .args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"])
            .arg(format!("--user-data-dir={}", profile.display()))
            .args(args)
            .arg(format!("file://{}", html.display()))
            .output()
            .unwrap()
    };
    let dom = run(&["--dump-dom".to_string()]);
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.contains("Trial ledger") && dom.matches("<svg").count() > 10,
        "{dom}"
    );
    let png = html.with_extension("png");
    let out = run(&[
        "--window-size=1100,3000".to_string(),
        format!("--screenshot={}", png.display()),
    ]);
    let bytes =
        std::fs::read(&png).unwrap_or_else(|e| panic!("no screenshot ({e}): {}", String::from_utf8_lossy(&out.stderr)));
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    // A blank 1100 × 3000 page compresses to a few kilobytes; tables and charts do not.
    assert!(bytes.len() > 50_000, "screenshot of {} bytes looks blank", bytes.len());
}
