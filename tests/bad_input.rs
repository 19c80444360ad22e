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
        // A table to a closed stdout: the reader's choice, not an error.
        assert_eq!(
            closed(&["simulate", "--config", cfg, "--model", "twin"], false),
            Some(0)
        );
        // Warnings and progress on a closed stderr, or the result on a closed stdout.
        let power = [
            "power",
            "--config",
            cfg,
            "--nominal",
            "2",
            "--firings",
            "1",
            "--faults",
            "leak",
        ];
        for stderr_closed in [true, false] {
            assert_eq!(closed(&power, stderr_closed), Some(0), "stderr closed: {stderr_closed}");
        }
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
        // Refused as a definition (a unit that would drive the terminal), quoted escaped.
        let o = run(&["decode", "--dbc", dbc_path.to_str().unwrap(), log.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(!o.stderr.contains(&0x1b) && !o.stdout.contains(&0x1b), "{}", stderr(&o));
        assert!(stderr(&o).contains("m\\u{1b}[2J"), "{}", stderr(&o));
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

// ---------------------------------------------------------------------------------------------
// Reading: one input layer (regular files, bounds per kind), errors that quote no file,
// definitions validated.
// ---------------------------------------------------------------------------------------------
mod reading {
    use super::common::{self, reference, repo};
    use super::{refused, run, stderr};
    use std::path::Path;

    const SECRET: &str = "SECRET_TOKEN=hunter2-do-not-print";

    /// Refused (exit 2, `needle` said) and nothing of the secret printed.
    fn refused_unquoted(args: &[&str], needle: &str) {
        let o = run(args);
        refused(&o, needle);
        let all = format!("{}{}", stderr(&o), String::from_utf8_lossy(&o.stdout));
        assert!(!all.contains("hunter2"), "{args:?} printed the file: {all}");
        assert!(!all.contains("SECRET_TOKEN"), "{args:?} printed the file: {all}");
    }

    fn s(p: &Path) -> &str {
        p.to_str().unwrap()
    }

    #[test]
    fn only_regular_files_are_read_and_errors_say_what_the_path_is() {
        let dir = common::scratch("reading-kinds");
        let fifo = dir.join("fifo");
        let _ = std::fs::remove_file(&fifo);
        assert!(std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success());
        let dbc = repo("dbc/launcher.dbc");
        let cfg = reference();
        let log = dir.join("one.log");
        std::fs::write(&log, "(1.000000) vcan0 110#0000000000000000\n").unwrap();
        for (args, needle) in [
            (
                vec!["decode", "--dbc", "/proc/self/environ", "/dev/null"],
                "not a regular file but a kernel file",
            ),
            (
                vec!["decode", "--dbc", "/dev/zero", "/dev/null"],
                "not a regular file but a device",
            ),
            (
                vec!["decode", "--dbc", s(&fifo), "/dev/null"],
                "not a regular file but a FIFO",
            ),
            (
                vec!["decode", "--dbc", s(&dir), "/dev/null"],
                "not a regular file but a directory",
            ),
            (vec!["decode", "--dbc", s(&dbc), "/dev/zero"], "cannot read the log"),
            (vec!["survey", "/dev/zero"], "not a regular file but a device"),
            (vec!["survey", s(&fifo)], "not a regular file but a FIFO"),
            (vec!["replay", "/dev/zero"], "not a regular file but a device"),
            (
                vec!["replay", "/proc/self/environ"],
                "not a regular file but a kernel file",
            ),
            (vec!["inspect", "/dev/zero"], "not a regular file but a device"),
            (vec!["identify", "--config", s(&cfg), "/dev/zero"], "not a regular file"),
            (
                vec!["decode", "--config", "/dev/zero", "/dev/null"],
                "cannot read the bench config",
            ),
            (
                vec!["replay", s(&log), "--config", s(&cfg), "--plan", s(&dir)],
                "cannot read the campaign plan: not a regular file but a directory",
            ),
        ] {
            let o = run(&args);
            refused(&o, needle);
            assert!(!stderr(&o).contains("hunter2"));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_of_another_kind_is_named_as_such_and_never_quoted() {
        let dir = common::scratch("reading-secrets");
        let secret = dir.join("secret.txt");
        std::fs::write(&secret, format!("{SECRET}\nsecond line hunter2\n")).unwrap();
        let shadowish = dir.join("shadow");
        std::fs::write(&shadowish, "root:$6$hunter2:19000:0:99999:7:::\n").unwrap();
        let esc = dir.join("esc.txt");
        std::fs::write(&esc, "\u{1b}[2J\u{1b}]0;hunter2\u{7}\n").unwrap();
        // A bench config whose DBC is the secret, by `[bus] dbc` and by `--set bus.dbc=`.
        let cfg_text = std::fs::read_to_string(reference()).unwrap();
        let via_config = dir.join("via.toml");
        std::fs::write(
            &via_config,
            cfg_text.replace("[bus]", &format!("[bus]\ndbc = {:?}", s(&secret))),
        )
        .unwrap();
        assert!(std::fs::read_to_string(&via_config).unwrap().contains("secret.txt"));
        let set = format!("bus.dbc={}", s(&secret));
        let cfg = reference();
        let log = dir.join("one.log");
        std::fs::write(&log, "(1.000000) vcan0 110#0000000000000000\n").unwrap();
        for f in [&secret, &shadowish, &esc] {
            refused_unquoted(&["decode", "--dbc", s(f), "/dev/null"], "not a DBC");
            refused_unquoted(&["survey", s(&log), "--dbc", s(f)], "not a DBC");
            refused_unquoted(&["decode", "--config", s(f), "/dev/null"], "not a bench config (TOML)");
            refused_unquoted(&["replay", s(f)], "neither an MCAP recording nor a candump log");
            refused_unquoted(&["survey", s(f)], "not a candump log");
            refused_unquoted(&["inspect", s(f)], "not an MCAP recording");
            refused_unquoted(
                &["replay", s(&log), "--config", s(&cfg), "--plan", s(f)],
                "not a campaign plan (TOML)",
            );
        }
        refused_unquoted(&["decode", "--config", s(&via_config), "/dev/null"], "not a DBC");
        let own_dbc = dir.join("own.toml");
        let real = repo("dbc/launcher.dbc");
        std::fs::write(
            &own_dbc,
            cfg_text.replace("[bus]", &format!("[bus]\ndbc = {:?}", s(&real))),
        )
        .unwrap();
        refused_unquoted(
            &["replay", s(&log), "--config", s(&own_dbc), "--set", &set],
            "not a DBC",
        );
        // Control characters of a bad log line are escaped, its text cut short.
        let ctl = dir.join("ctl.log");
        std::fs::write(
            &ctl,
            format!(
                "(1.0) vcan0 1\u{1b}[2J{}#00\n(1.0) vcan0 {}\n(1.000000) vcan0 110#0000000000000000\n",
                "A".repeat(500),
                "B".repeat(5000)
            ),
        )
        .unwrap();
        let o = run(&["decode", "--dbc", s(&repo("dbc/launcher.dbc")), s(&ctl)]);
        assert!(o.status.success(), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(!e.contains('\u{1b}') && e.len() < 1000, "{e}");
        assert!(
            e.contains("2 unreadable lines") && e.contains("line 1: bad id `1\\u{1b}[2JAAA"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn huge_and_sparse_logs_cost_bounded_memory_and_echo_nothing() {
        let dir = common::scratch("reading-huge");
        // One 100 MB line, then a frame: the line is a bad line (its length said), not echoed.
        let long = dir.join("long.log");
        {
            use std::io::Write;
            let mut f = std::io::BufWriter::new(std::fs::File::create(&long).unwrap());
            f.write_all(b"(1.0) vcan0 ").unwrap();
            let chunk = vec![b'A'; 1 << 20];
            for _ in 0..100 {
                f.write_all(&chunk).unwrap();
            }
            f.write_all(b"\n(2.000000) vcan0 110#0000000000000000\n").unwrap();
        }
        let dbc = repo("dbc/launcher.dbc");
        let o = limited(&["decode", "--dbc", s(&dbc), s(&long)], 256);
        assert!(o.status.success(), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.len() < 1000 && e.contains("104857612 bytes long"),
            "{}",
            &e[..e.len().min(2000)]
        );
        // A 1 GB sparse log (all NULs): not a candump log, said at once, within 256 MB.
        let sparse = dir.join("sparse.log");
        std::fs::File::create(&sparse).unwrap().set_len(1 << 30).unwrap();
        for args in [vec!["replay", s(&sparse)], vec!["survey", s(&sparse)]] {
            let o = limited(&args, 256);
            refused(&o, "candump log: it does not start with");
            assert!(stderr(&o).len() < 500, "{}", stderr(&o).len());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The command run with its address space limited to `mb` MB (an allocation beyond fails,
    /// and the command with it).
    fn limited(args: &[&str], mb: u64) -> std::process::Output {
        let bin = env!("CARGO_BIN_EXE_launchbench");
        std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("ulimit -v {}; exec \"$0\" \"$@\"", mb * 1024))
            .arg(bin)
            .args(args)
            .output()
            .unwrap()
    }

    /// 6 h of frames 4.9 s apart (200 kB): each gap is ticked through; memory follows the log's
    /// size, not its time span (it took 2 GB before the synthetic clock's ticks were held as
    /// runs and the replayed channels compared as they came).
    #[test]
    fn a_long_sparse_log_replays_in_memory_of_its_size() {
        let dir = common::scratch("reading-span");
        let log = dir.join("sparse-6h.log");
        let gap_us = 4_900_000u64;
        let text: String = (0..6 * 3600 * 1_000_000 / gap_us)
            .map(|k| {
                let t = 1_700_000_000_000_000 + k * gap_us;
                format!("({}.{:06}) vcan0 110#{k:016X}\n", t / 1_000_000, t % 1_000_000)
            })
            .collect();
        std::fs::write(&log, &text).unwrap();
        assert!(text.len() < 250_000);
        let cfg = reference();
        let o = limited(&["replay", s(&log), "--config", s(&cfg), "--json"], 512);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["frames"], 4408, "{}", v["frames"]);
        assert_eq!(v["clock_anomalies"]["forward_jumps"], 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A copy of the reference config in `dir` as `name`, `edit`ed, its DBC `dbc` if given.
    fn config_with(dir: &Path, name: &str, dbc: Option<&Path>, edit: impl Fn(String) -> String) -> std::path::PathBuf {
        let mut text = std::fs::read_to_string(reference()).unwrap();
        if let Some(d) = dbc {
            text = text.replace("# dbc = \"my-launcher.dbc\"", &format!("dbc = {:?}", s(d)));
        }
        let text = edit(text);
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn definitions_that_would_be_misread_are_refused_with_file_line_and_field() {
        let dir = common::scratch("reading-definitions");
        let contract = std::fs::read_to_string(repo("dbc/launcher.dbc")).unwrap();
        let dbc = |name: &str, text: String| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        // An id beyond its format: 65808 (0x10110) would have decoded frames of 0x110.
        let first_bo = contract.find("\nBO_ ").unwrap() + 1;
        let line = contract[..first_bo].lines().count() + 1;
        let wide = dbc("wide.dbc", {
            let mut t = contract.clone();
            t.insert_str(
                first_bo,
                "BO_ 65808 WIDE: 8 BENCH\n SG_ W : 0|8@1+ (1,0) [0|0] \"\" BENCH\n\n",
            );
            t
        });
        super::refused(
            &run(&["decode", "--dbc", s(&wide), "/dev/null"]),
            &format!("wide.dbc:{line}: message WIDE: id 65808: a standard id is at most 0x7FF"),
        );
        // Names twice; the bench's own message redefined; the same through a config's `[bus] dbc`.
        let twice = dbc(
            "twice.dbc",
            contract.replacen("BO_ 512 BENCH_STATUS:", "BO_ 1000 BENCH_STATUS:", 1)
                + "\nBO_ 514 BENCH_STATUS: 8 BENCH\n",
        );
        super::refused(
            &run(&["decode", "--dbc", s(&twice), "/dev/null"]),
            "message BENCH_STATUS is defined twice",
        );
        let moved = dbc(
            "moved.dbc",
            contract.replacen("BO_ 512 BENCH_STATUS:", "BO_ 1000 BENCH_STATUS:", 1),
        );
        let cfg = config_with(&dir, "moved.toml", Some(&moved), |t| t);
        super::refused(&run(&["decode", "--config", s(&cfg), "/dev/null"]), "bus.dbc: ");
        super::refused(
            &run(&["decode", "--config", s(&cfg), "/dev/null"]),
            "defines the bench's own BENCH_STATUS otherwise than the contract",
        );
        // A control character in a value name (decode prints them): refused, escaped.
        let ctl = dbc("ctl.dbc", contract.replacen("\"armed\"", "\"armed\u{1b}]0;x\u{7}\"", 1));
        assert!(std::fs::read_to_string(&ctl).unwrap().contains('\u{1b}'));
        let o = run(&["decode", "--dbc", s(&ctl), "/dev/null"]);
        super::refused(&o, "its value name has a control character");
        assert!(!stderr(&o).contains('\u{1b}'), "{}", stderr(&o));
        // An FD-only message on a classic bus.
        let kestrel = repo("bench-configs/kestrel/kestrel.toml");
        let fd_dbc = repo("bench-configs/kestrel/kestrel-fd.dbc");
        let k = std::fs::read_to_string(&kestrel)
            .unwrap()
            .replace("dbc = \"kestrel.dbc\"", &format!("dbc = {:?}", s(&fd_dbc)));
        let kfd = dir.join("kestrel-classic.toml");
        std::fs::write(&kfd, &k).unwrap();
        super::refused(
            &run(&["decode", "--config", s(&kfd), "/dev/null"]),
            "bus.fd: message ENC_CARRIAGE has 16 bytes: a CAN FD bus (`fd = true`)",
        );
        // A period that rounds to 0 ns; state values the signal cannot carry; invert on the
        // state. Each named in its table, also where the table's header has a comment.
        for (edit, field, says) in [
            (
                (
                    "counter = \"Counter\"                # unit and period",
                    "period_s = 1e-12\ncounter = \"Counter\" # unit and period",
                ),
                "signals.upper_position.period_s",
                "must be in [0.0001, 10] s",
            ),
            (
                ("fault = [\"fault\"]", "fault = [\"fault\", 99]"),
                "signals.launcher_state.fault",
                "does not fit",
            ),
            (
                ("fault = [\"fault\"]", "fault = [\"fault\"]\ninvert = true"),
                "signals.launcher_state.invert",
                "no invert",
            ),
            (
                ("fault = [\"fault\"]", "fault = [\"fault\"]\noffset = 2.0"),
                "signals.launcher_state.offset",
                "no offset",
            ),
            (
                ("message = \"UPPER_ENCODER\"", "message = \"UPPER_ENCODER\"\ninvert = 3"),
                "signals.upper_position.invert",
                "invalid type",
            ),
        ] {
            let cfg = config_with(&dir, "edited.toml", None, |t| {
                assert!(t.contains(edit.0), "{}", edit.0);
                t.replacen(edit.0, edit.1, 1)
            });
            let text = std::fs::read_to_string(&cfg).unwrap();
            let key = edit.1.lines().find(|l| !edit.0.contains(l.trim())).unwrap_or(edit.1);
            let line = text.lines().position(|l| l == key).map_or(0, |i| i + 1);
            let o = run(&["decode", "--config", s(&cfg), "/dev/null"]);
            super::refused(&o, &format!("edited.toml:{line}: {field}: "));
            assert!(stderr(&o).contains(says), "{}", stderr(&o));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
