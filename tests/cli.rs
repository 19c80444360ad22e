//! The `launchbench` binary end to end: outputs, files and exit codes.

use std::path::PathBuf;

mod common;
use common::{bin, reference};

fn tmp(name: &str) -> PathBuf {
    common::scratch("cli").join(name)
}

#[test]
fn simulate_json_has_the_documented_keys() {
    let out = bin()
        .args(["simulate", "--json", "--config"])
        .arg(reference())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let arr = v.as_array().expect("both models: an array");
    assert_eq!(arr.len(), 2);
    for (obj, name) in arr.iter().zip(["twin", "plant"]) {
        assert_eq!(obj["model"], name);
        for key in [
            "launch_velocity_mps",
            "max_overload_g",
            "max_acceleration_mps2",
            "launch_distance_m",
            "launch_time_s",
            "acceleration_fluctuation_mps2",
        ] {
            assert!(
                obj[key].as_f64().is_some_and(f64::is_finite),
                "{name}.{key} missing: {obj}"
            );
        }
    }
    let one = bin()
        .args(["simulate", "--json", "--model", "twin", "--config"])
        .arg(reference())
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&one.stdout).unwrap();
    assert_eq!(v["model"], "twin", "one model: one object");
}

#[test]
fn simulate_table_compares_with_the_paper() {
    let out = bin().args(["simulate", "--config"]).arg(reference()).output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("launch velocity [m/s]") && text.contains("27.010") && text.contains("diff %"),
        "{text}"
    );
}

#[test]
fn simulate_writes_csv_and_a_readable_svg() {
    let (csv, svg) = (tmp("l.csv"), tmp("l.svg"));
    let out = bin()
        .args(["simulate", "--model", "both", "--config"])
        .arg(reference())
        .arg("--csv")
        .arg(&csv)
        .arg("--plot")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(csv).unwrap();
    assert!(csv.starts_with("model,t_s,upper_x_m"));
    assert!(csv.lines().filter(|l| l.starts_with("plant,")).count() > 500);
    let svg = std::fs::read_to_string(svg).unwrap();
    for label in [
        "t [s]",
        "v [m/s]",
        "a [m/s²]",
        "twin (both sliders)",
        "plant, lower slider",
    ] {
        assert!(svg.contains(label), "svg lacks {label}");
    }
}

#[test]
fn bad_config_exits_2_naming_file_line_and_field() {
    let path = tmp("bad.toml");
    let text = std::fs::read_to_string(reference())
        .unwrap()
        .replacen("lower_mass_kg = 2.7", "lower_mass_kg = -2.7", 1);
    std::fs::write(&path, &text).unwrap();
    let line = text.lines().position(|l| l.contains("-2.7")).unwrap() + 1;
    let out = bin().args(["simulate", "--config"]).arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("bad.toml:{line}: sliders.lower_mass_kg: -2.7 is out of range")),
        "{err}"
    );
}

#[test]
fn set_override_changes_the_launch() {
    let run = |p: &str| {
        let out = bin()
            .args(["simulate", "--json", "--model", "twin", "--set"])
            .arg(format!("cylinder.inflation_pressure_pa={p}"))
            .arg("--config")
            .arg(reference())
            .output()
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["launch_velocity_mps"].as_f64().unwrap()
    };
    assert!(run("450000") < run("531000"));
    let out = bin()
        .args(["simulate", "--set", "cylinder.inflation_pressure_pa=0", "--config"])
        .arg(reference())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no launch"));
}

#[test]
fn demo_runs_the_whole_pipeline_and_inspect_reads_it() {
    let rec = tmp("demo.mcap");
    let out = bin()
        .args(["demo", "--json", "--record-file"])
        .arg(&rec)
        .output()
        .unwrap();
    // 0: the nominal firing is clean and the leak flagged. (On a loaded machine the real-time
    // virtual launcher stalls and its sensors go silent; the demo does not hold those silences
    // against the nominal firing, and says so.)
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let trials = v["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    assert!(
        trials[1]["flags"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["kind"] == "pressure"),
        "leak: {}",
        trials[1]
    );
    for key in ["frames_received", "frames_dropped", "recorder_dropped"] {
        assert!(v[key].is_u64(), "{key}");
    }
    // The bench measured itself: in the summary, in the recording, and shown by inspect.
    for key in ["frame_to_processed", "tick_lateness", "frame_to_sent"] {
        let p = &v["latency"][key];
        assert!(p["count"].as_u64().is_some_and(|n| n > 0), "{key}: {}", v["latency"]);
        assert!(
            p["p50_us"].as_f64().unwrap() <= p["max_us"].as_f64().unwrap(),
            "{key}: {p}"
        );
    }
    let i = bin().arg("inspect").arg(&rec).output().unwrap();
    let text = String::from_utf8_lossy(&i.stdout);
    assert!(text.contains("/can/raw") && text.contains("trial 2"), "{text}");
    assert!(text.contains("/bench/latency"), "{text}");
    assert!(
        text.contains("bench latency (whole session") && text.contains("tick lateness") && text.contains("p99.9"),
        "{text}"
    );
    let j: serde_json::Value =
        serde_json::from_slice(&bin().args(["inspect", "--json"]).arg(&rec).output().unwrap().stdout).unwrap();
    assert_eq!(j["bench_latency"]["whole_session"], true, "{}", j["bench_latency"]);
    assert_eq!(
        j["bench_latency"]["frame_to_processed"]["count"], v["latency"]["frame_to_processed"]["count"],
        "inspect shows the summary's figures"
    );
    // The demo says how its virtual launcher was scheduled and how often it stalled.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("virtual launcher: ") && err.contains("per minute"),
        "{err}"
    );
}

/// `run --rt` where real time is not permitted, and with a CPU that is not ours: a one-line
/// error and exit 2, no panic, nothing recorded.
#[test]
fn run_rt_refuses_with_one_line_where_not_permitted() {
    let dir = tmp("rt");
    std::fs::create_dir_all(&dir).unwrap();
    let check = |out: std::process::Output, want: &str| {
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(want), "{want}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    };
    let run = |extra: &[&str]| {
        let mut c = bin();
        c.current_dir(&dir)
            .args(["run", "--iface", "lo", "--config"])
            .arg(reference())
            .args(extra);
        c
    };
    // Parse-time refusals: out of range, NaN, negative.
    for bad in ["0", "100", "nan", "-3"] {
        let out = run(&[&format!("--rt={bad}")]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "--rt={bad}");
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    }
    check(
        run(&["--cpu", "1000"]).output().unwrap(),
        "CPU 1000 is not one this process may run on",
    );
    // Without CAP_SYS_NICE (and with no rtprio limit): EPERM, said in one line.
    let mut c = std::process::Command::new("setpriv");
    c.current_dir(&dir)
        .args(["--bounding-set=-sys_nice", "--inh-caps=-sys_nice"]);
    c.arg(env!("CARGO_BIN_EXE_launchbench"))
        .args(["run", "--iface", "lo", "--config"])
        .arg(reference())
        .args(["--rt", "10"]);
    match c.output() {
        Ok(out) if !String::from_utf8_lossy(&out.stderr).contains("setpriv:") => check(out, "not permitted"),
        _ => eprintln!("setpriv cannot drop CAP_SYS_NICE here: the EPERM path is not tried"),
    }
    assert!(!dir.join("recordings").exists(), "nothing recorded before the refusal");
}

/// `decode` of a log with CAN FD lines against a DBC with an FD message (64 bytes, extended,
/// `VFrameFormat` ExtendedCAN_FD) and a standard message of the same number: each frame by its
/// own message; an FD frame of the wrong length and a bad FD line are counted, not printed.
#[test]
fn decode_reads_fd_lines_by_their_own_messages() {
    let dir = common::scratch("cli-fd");
    let dbc = dir.join("fd.dbc");
    std::fs::write(
        &dbc,
        "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\n\
         BO_ 2147483904 PT_FD: 64 A\n SG_ P_abs : 496|16@1+ (0.001,0) [0|65] \"bar\" A\n SG_ Mode : 0|8@1+ (1,0) [0|3] \"\" A\n\n\
         BO_ 256 STD: 8 A\n SG_ X : 0|8@1+ (1,0) [0|255] \"\" A\n\n\
         BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";\n\
         BA_ \"VFrameFormat\" BO_ 2147483904 15;\n\
         VAL_ 2147483904 Mode 0 \"safe\" 1 \"filling\" 2 \"ready\" 3 \"launch\" ;\n",
    )
    .unwrap();
    let mut pt = vec![0u8; 64];
    pt[0] = 2;
    pt[62..].copy_from_slice(&3029u16.to_le_bytes());
    let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02X}")).collect::<String>();
    let log = dir.join("fd.log");
    std::fs::write(
        &log,
        format!(
            "(1.000000) can0 00000100##1{}\n(1.000100) can0 100#0700000000000000\n(1.000200) can0 00000100##1{}\n(1.000300) can0 100##0{}\n",
            hex(&pt),
            hex(&pt[..48]),
            "00".repeat(13)
        ),
    )
    .unwrap();
    let out = bin().arg("decode").arg("--dbc").arg(&dbc).arg(&log).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        text, "1.000000 PT_FD          P_abs=3.029bar Mode=ready\n1.000100 STD            X=7\n",
        "{stderr}"
    );
    assert!(
        stderr.contains(
            "2 frames decoded; 0 unknown id, 1 wrong length, 0 error frames, 0 remote frames, 1 unreadable lines"
        ),
        "{stderr}"
    );
    let out = bin()
        .args(["decode", "--json", "--dbc"])
        .arg(&dbc)
        .arg(&log)
        .output()
        .unwrap();
    let first: serde_json::Value = serde_json::from_slice(out.stdout.split(|&b| b == b'\n').next().unwrap()).unwrap();
    assert_eq!(first["name"], "PT_FD");
    assert_eq!(first["signals"]["P_abs"], 3.029);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_lists_each_command_in_one_line_each_a_whole_sentence() {
    // 100 columns: what clap wraps at where it cannot tell a terminal's width.
    let out = bin().arg("--help").env("COLUMNS", "100").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let commands: Vec<&str> = text
        .lines()
        .skip_while(|l| *l != "Commands:")
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .collect();
    let names: Vec<&str> = commands.iter().filter_map(|l| l.split_whitespace().next()).collect();
    for name in [
        "demo", "run", "accept", "inspect", "replay", "identify", "decode", "survey",
    ] {
        assert!(names.contains(&name), "{name} missing:\n{text}");
    }
    for line in &commands {
        // A continuation line would start with the summary column's indent.
        assert!(
            !line.starts_with("   "),
            "a summary broken over lines: `{line}`\n{text}"
        );
        let summary = line.split_whitespace().skip(1).collect::<Vec<_>>().join(" ");
        if !line.trim_start().starts_with("help ") {
            assert!(summary.ends_with('.'), "not a whole sentence: `{line}`");
        }
    }
}

#[test]
fn run_refuses_a_uav_mass_outside_the_config_tables_range_before_opening_anything() {
    let out = bin()
        .args([
            "run",
            "--iface",
            "no-such-iface",
            "--no-record",
            "--uav-mass",
            "1000.5",
            "--config",
        ])
        .arg(reference())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--uav-mass 1000.5: allowed is (0, 1000] kg"), "{err}");
}
