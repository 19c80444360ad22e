//! Bad input from a user: a clear one-line error (exit 2) or a counted, reported anomaly, never
//! a panic, and never an earlier output destroyed.

mod common;

use common::{bin, reference, repo};
use std::process::Output;

fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2 with one error line that contains `needle`, and no panic.
fn refused(o: &Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(e.contains(needle), "wanted `{needle}` in: {e}");
}

#[test]
fn numbers_that_are_not_numbers_are_refused_by_name() {
    let cfg = reference();
    let cfg = cfg.to_str().unwrap();
    for (args, needle) in [
        (
            vec!["run", "--iface", "lo", "--config", cfg, "--duration", "nan"],
            "--duration",
        ),
        (
            vec!["run", "--iface", "lo", "--config", cfg, "--duration=-1"],
            "--duration",
        ),
        (
            vec!["run", "--iface", "lo", "--config", cfg, "--uav-mass", "inf"],
            "--uav-mass",
        ),
        (
            vec!["demo", "--live", "127.0.0.1:0", "--live-wait", "nan"],
            "--live-wait",
        ),
        (
            vec!["sim-launcher", "--iface", "lo", "--config", cfg, "--duration", "nan"],
            "--duration",
        ),
        (
            vec!["sim-launcher", "--iface", "lo", "--config", cfg, "--auto-fire", "1e300"],
            "--auto-fire",
        ),
    ] {
        refused(&run(&args), needle);
    }
}

#[test]
fn outputs_never_destroy_inputs_or_earlier_evidence() {
    let dir = common::scratch("bad-input");
    let cfg = dir.join("c.toml");
    std::fs::copy(reference(), &cfg).unwrap();
    let original = std::fs::read(&cfg).unwrap();
    let c = cfg.to_str().unwrap();
    // The config as the CSV output: refused even with --force.
    refused(
        &run(&["simulate", "--config", c, "--csv", c, "--force"]),
        "input of this command",
    );
    assert_eq!(std::fs::read(&cfg).unwrap(), original);
    // An earlier recording, on an interface that does not exist: untouched.
    let keep = dir.join("keep.mcap");
    std::fs::write(&keep, b"earlier evidence").unwrap();
    let k = keep.to_str().unwrap();
    refused(
        &run(&["run", "--iface", "nosuchif0", "--config", c, "--record-file", k]),
        "no such network interface",
    );
    // An existing file, on a good path, needs --force.
    let csv = dir.join("out.csv");
    std::fs::write(&csv, b"earlier").unwrap();
    refused(
        &run(&[
            "simulate",
            "--config",
            c,
            "--model",
            "twin",
            "--csv",
            csv.to_str().unwrap(),
        ]),
        "exists",
    );
    assert_eq!(std::fs::read(&csv).unwrap(), b"earlier");
    let o = run(&[
        "simulate",
        "--config",
        c,
        "--model",
        "twin",
        "--csv",
        csv.to_str().unwrap(),
        "--force",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&csv).unwrap().starts_with("model,t_s"));
    // A report directory with an earlier campaign's files.
    let report = dir.join("report");
    std::fs::create_dir_all(&report).unwrap();
    std::fs::write(report.join("report.json"), b"{}").unwrap();
    let plan = repo("bench-configs/acceptance/nominal.toml");
    refused(
        &run(&[
            "accept",
            "--iface",
            "virtual",
            "--config",
            c,
            "--plan",
            plan.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]),
        "exists",
    );
    assert!(!report.join("campaign.mcap").exists(), "nothing written");
    assert_eq!(std::fs::read(&keep).unwrap(), b"earlier evidence");
    // A full disk is named.
    refused(
        &run(&[
            "simulate",
            "--config",
            c,
            "--model",
            "twin",
            "--csv",
            "/dev/full",
            "--force",
        ]),
        "/dev/full",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn files_that_are_not_what_they_claim_are_refused_or_counted() {
    let dir = common::scratch("bad-files");
    // inspect: an empty file, a DBC, an MCAP with its magic flipped are not recordings.
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    refused(&run(&["inspect", empty.to_str().unwrap()]), "not an MCAP recording");
    let dbc = repo("dbc/launcher.dbc");
    refused(&run(&["inspect", dbc.to_str().unwrap()]), "not an MCAP recording");
    let flipped = dir.join("flipped.mcap");
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes[1] ^= 0x20;
    bytes.extend_from_slice(&[0u8; 64]);
    std::fs::write(&flipped, &bytes).unwrap();
    refused(&run(&["inspect", flipped.to_str().unwrap()]), "not an MCAP recording");
    // A DBC syntax error names file, line and column, not the parser's debug dump.
    let bad_dbc = dir.join("bad.dbc");
    std::fs::write(&bad_dbc, "VERSION \"\"\nBO_ x\n").unwrap();
    let o = run(&["decode", "--dbc", bad_dbc.to_str().unwrap(), "/dev/null"]);
    refused(&o, "line 2, column 5");
    assert!(!stderr(&o).contains("Pest("), "{}", stderr(&o));
    // A line that is not text is counted with its line number; the rest is decoded.
    let log = dir.join("mixed.log");
    std::fs::write(&log, b"abc\xff\n(1.000000) vcan0 110#0000000000000000\n").unwrap();
    let o = run(&[
        "decode",
        "--json",
        "--dbc",
        dbc.to_str().unwrap(),
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let decoded: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(decoded.len(), 1, "{decoded:?}{}", stderr(&o));
    assert_eq!(decoded[0]["id"], 0x110, "{decoded:?}");
    // The bad line is named on stderr (decode's JSON is its frames only).
    assert!(stderr(&o).contains("line 1: not UTF-8 text"), "{}", stderr(&o));
    // A forward jump of 300 years in a log: replayed in bounded time and memory, and said.
    let jump = dir.join("jump.log");
    std::fs::write(
        &jump,
        "(1.000000) vcan0 110#0000000000000000\n(1.001000) vcan0 110#0000000000000001\n(9999999999.000000) vcan0 300#00\n",
    )
    .unwrap();
    let started = std::time::Instant::now();
    let cfg = reference();
    let o = run(&[
        "replay",
        jump.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--json",
    ]);
    assert!(started.elapsed().as_secs() < 30, "replay took {:?}", started.elapsed());
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("replay --json ({e}): {}", stderr(&o)));
    assert_eq!(v["clock_anomalies"]["forward_jumps"], 1, "{}", v["clock_anomalies"]);
    // A plan that does not parse is refused before the replay runs.
    let bad_plan = dir.join("bad-plan.toml");
    std::fs::write(&bad_plan, "[campaign]\nname = 3\n").unwrap();
    refused(
        &run(&[
            "replay",
            jump.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--plan",
            bad_plan.to_str().unwrap(),
        ]),
        "bad-plan.toml",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Outputs: whole or absent, each its own file, never through a link, and a failed start
/// leaves nothing in the way of a rerun.
mod outputs {
    use super::{refused, run, stderr};
    use crate::common::{self, reference};
    use std::path::Path;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn the_same_path_twice_a_link_or_a_file_for_a_directory_is_refused_before_the_work() {
        let dir = common::scratch("outputs-refused");
        let cfg = reference();
        let c = cfg.to_str().unwrap();
        let x = dir.join("x");
        let x = x.to_str().unwrap();
        refused(
            &run(&[
                "simulate", "--config", c, "--model", "twin", "--csv", x, "--plot", x, "--force",
            ]),
            "given twice",
        );
        // The same file by another name is the same file.
        let again = format!("{}/./x", dir.display());
        refused(
            &run(&[
                "simulate", "--config", c, "--model", "twin", "--csv", x, "--plot", &again,
            ]),
            "given twice",
        );
        // A dangling link is not followed: its target is not created, even with --force.
        let link = dir.join("dangling.csv");
        std::os::unix::fs::symlink(dir.join("target.csv"), &link).unwrap();
        refused(
            &run(&[
                "simulate",
                "--config",
                c,
                "--model",
                "twin",
                "--csv",
                link.to_str().unwrap(),
                "--force",
            ]),
            "symbolic link",
        );
        assert!(!dir.join("target.csv").exists());
        // A file where the output's directory must be: said before anything runs.
        let file = dir.join("plain");
        std::fs::write(&file, b"").unwrap();
        let o = run(&[
            "simulate",
            "--config",
            c,
            "--model",
            "twin",
            "--csv",
            &format!("{}/x.csv", file.display()),
        ]);
        refused(&o, "not a directory");
        assert!(
            o.stdout.is_empty(),
            "refused before the run: {}",
            String::from_utf8_lossy(&o.stdout)
        );
        assert_eq!(names(&dir), ["dangling.csv", "plain"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_session_that_fails_to_start_leaves_no_recording_and_a_rerun_is_not_blocked() {
        let dir = common::scratch("outputs-failed-start");
        let cfg = reference();
        let rec = dir.join("trial.mcap");
        let args = [
            "run",
            "--iface",
            "lo",
            "--config",
            cfg.to_str().unwrap(),
            "--record-file",
            rec.to_str().unwrap(),
            "--duration",
            "1",
        ];
        // `lo` exists but is not CAN: the socket cannot be opened.
        let first = run(&args);
        assert_eq!(first.status.code(), Some(2), "{}", stderr(&first));
        assert!(names(&dir).is_empty(), "left behind: {:?}", names(&dir));
        // The rerun fails for the same reason, not because of a recording of the first.
        let second = run(&args);
        assert_eq!(second.status.code(), Some(2));
        assert!(!stderr(&second).contains("exists"), "{}", stderr(&second));
        assert!(names(&dir).is_empty(), "left behind: {:?}", names(&dir));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_second_identify_report_or_power_report_is_not_written_over_without_force() {
        let dir = common::scratch("outputs-reports");
        let report = dir.join("r");
        std::fs::create_dir_all(&report).unwrap();
        std::fs::write(report.join("power.json"), b"earlier").unwrap();
        let cfg = reference();
        refused(
            &run(&[
                "power",
                "--config",
                cfg.to_str().unwrap(),
                "--report",
                report.to_str().unwrap(),
            ]),
            "exists",
        );
        assert_eq!(std::fs::read(report.join("power.json")).unwrap(), b"earlier");
        assert!(!report.join("power.html").exists());
        std::fs::write(report.join("identify.html"), b"earlier").unwrap();
        let log = dir.join("x.log");
        std::fs::write(&log, "(1.000000) vcan0 110#0000000000000000\n").unwrap();
        refused(
            &run(&[
                "identify",
                "--config",
                cfg.to_str().unwrap(),
                "--report",
                report.to_str().unwrap(),
                log.to_str().unwrap(),
            ]),
            "exists",
        );
        assert_eq!(std::fs::read(report.join("identify.html")).unwrap(), b"earlier");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// Numbers that would have been allocations, and pipes closed by the reader: a clear error or
/// a quiet end, never a panic or an abort.
mod no_panics {
    use super::{refused, run};
    use crate::common::{self, bin, reference};
    use std::process::Stdio;

    #[test]
    fn huge_trial_ranges_and_firing_counts_are_refused_by_name() {
        let dir = common::scratch("no-panics");
        let log = dir.join("x.log");
        std::fs::write(&log, "(1.000000) vcan0 110#0000000000000000\n").unwrap();
        let (cfg, log) = (reference(), log.to_str().unwrap().to_string());
        let cfg = cfg.to_str().unwrap();
        for (list, needle) in [
            ("1-18446744073709551615", "more than 10000 trials"),
            ("1-99999999999", "more than 10000 trials"),
            ("99", "trial 99: the recordings hold 0 trial(s)"),
        ] {
            refused(&run(&["identify", "--config", cfg, "--trials", list, &log]), needle);
            refused(&run(&["identify", "--config", cfg, "--validate", list, &log]), needle);
        }
        refused(
            &run(&["power", "--config", cfg, "--firings", "4294967295"]),
            "at most 1000000",
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The command with its stderr (or stdout) a pipe nobody reads any more.
    fn closed(args: &[&str], stderr: bool) -> Option<i32> {
        let mut c = bin();
        c.args(args).stdin(Stdio::null());
        if stderr {
            c.stderr(Stdio::piped()).stdout(Stdio::null());
        } else {
            c.stdout(Stdio::piped()).stderr(Stdio::null());
        }
        let mut child = c.spawn().unwrap();
        // The reading end closed before the child writes a word.
        drop(child.stderr.take());
        drop(child.stdout.take());
        child.wait().unwrap().code()
    }

    #[test]
    fn a_closed_stderr_or_stdout_pipe_does_not_panic_the_printer() {
        let cfg = reference();
        let cfg = cfg.to_str().unwrap();
        // An error said to a closed stderr: still exit 2 (a panic is 101).
        assert_eq!(closed(&["simulate", "--config", "/nonexistent.toml"], true), Some(2));
        // Warnings and progress on a closed stderr, the result on stdout.
        assert_eq!(
            closed(
                &[
                    "power",
                    "--config",
                    cfg,
                    "--nominal",
                    "2",
                    "--firings",
                    "1",
                    "--faults",
                    "leak"
                ],
                true
            ),
            Some(0)
        );
        // A table to a closed stdout: the reader's choice, not an error.
        assert_eq!(
            closed(&["simulate", "--config", cfg, "--model", "twin"], false),
            Some(0)
        );
        assert_eq!(
            closed(
                &[
                    "power",
                    "--config",
                    cfg,
                    "--nominal",
                    "2",
                    "--firings",
                    "1",
                    "--faults",
                    "leak"
                ],
                false
            ),
            Some(0)
        );
    }
}

/// The live view beyond this machine only when asked for, and said.
mod exposure {
    use super::{refused, run, stderr};
    use crate::common::reference;

    #[test]
    fn a_live_view_on_the_network_needs_live_public_and_says_what_it_exposes() {
        let cfg = reference();
        let c = cfg.to_str().unwrap();
        for addr in ["0.0.0.0:0", "[::]:0", "192.0.2.1:8765"] {
            refused(&run(&["demo", "--live", addr, "--live-wait", "0"]), "--live-public");
            refused(
                &run(&["run", "--iface", "lo", "--config", c, "--no-record", "--live", addr]),
                "--live-public",
            );
        }
        refused(&run(&["demo", "--live-public"]), "give --live ADDR too");
        // Given: said at start, before the session (here one that cannot open its bus).
        let o = run(&[
            "run",
            "--iface",
            "lo",
            "--config",
            c,
            "--no-record",
            "--live",
            "0.0.0.0:0",
            "--live-public",
        ]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("on every interface") && e.contains("without authentication"),
            "{e}"
        );
        assert!(e.contains("at most 8 viewers"), "{e}");
    }
}

/// Messages that say what is so: a file another program wrote is named as such, and foreign
/// text reaches the terminal escaped.
mod honest_messages {
    use super::{refused, run, stderr};
    use crate::common::{self, reference, repo};
    use std::path::Path;

    /// A whole MCAP file as another program writes one: its own channels, a footer.
    fn foreign_mcap(path: &Path, topic: &str) {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .library("other-tool 1.0")
            .create(file)
            .unwrap();
        let schema = w.add_schema("Pose", "jsonschema", b"{}").unwrap();
        let ch = w
            .add_channel(schema, topic, "json", &std::collections::BTreeMap::new())
            .unwrap();
        for i in 0..10u32 {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i,
                log_time: u64::from(i) * 1_000_000,
                publish_time: u64::from(i) * 1_000_000,
            };
            w.write_to_known_channel(&header, br#"{"x":1}"#).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn a_whole_mcap_of_another_program_is_not_called_cut_short_nor_replayed_as_identical() {
        let dir = common::scratch("honest-foreign");
        let file = dir.join("other.mcap");
        foreign_mcap(&file, "/pose");
        let f = file.to_str().unwrap();
        let o = run(&["inspect", f]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(!out.contains("cut short"), "{out}");
        assert!(
            out.contains("not a launchbench recording")
                && out.contains("/can/raw, /bench/clock, /session")
                && out.contains("other-tool 1.0")
                && out.contains("/pose"),
            "{out}"
        );
        let cfg = reference();
        let o = run(&["replay", f, "--config", cfg.to_str().unwrap()]);
        refused(&o, "not a launchbench recording");
        assert!(!String::from_utf8_lossy(&o.stdout).contains("identical"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn control_characters_of_a_dbc_or_a_recording_never_reach_the_terminal_raw() {
        let dir = common::scratch("honest-control");
        // A unit with a terminal escape (clear screen) in a DBC.
        let dbc = std::fs::read_to_string(repo("dbc/launcher.dbc")).unwrap();
        assert!(dbc.contains("\"m\""));
        let dbc = dbc.replacen("\"m\"", "\"m\u{1b}[2J\"", 1);
        let dbc_path = dir.join("esc.dbc");
        std::fs::write(&dbc_path, dbc).unwrap();
        let log = dir.join("x.log");
        std::fs::write(&log, "(1.000000) vcan0 110#0100000000000000\n").unwrap();
        let o = run(&["decode", "--dbc", dbc_path.to_str().unwrap(), log.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert!(!o.stdout.contains(&0x1b), "{:?}", String::from_utf8_lossy(&o.stdout));
        assert!(String::from_utf8_lossy(&o.stdout).contains("m\\u{1b}[2J"));
        // A recording's channel names.
        let file = dir.join("esc.mcap");
        foreign_mcap(&file, "/x\u{1b}]0;owned\u{7}");
        let o = run(&["inspect", file.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert!(
            !o.stdout.iter().any(|&b| b == 0x1b || b == 0x07),
            "{:?}",
            String::from_utf8_lossy(&o.stdout)
        );
        assert!(String::from_utf8_lossy(&o.stdout).contains("/x\\u{1b}]0;owned\\u{7}"));
        // And an error that quotes a path or a file.
        let o = run(&["inspect", &format!("{}/no\u{1b}[2Jsuch.mcap", dir.display())]);
        assert_eq!(o.status.code(), Some(2));
        assert!(!o.stderr.contains(&0x1b), "{}", stderr(&o));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
