//! `launchbench export`: a demo firing's frames as a candump log exported to MF4, BLF and ASC
//! and back to candump give the same frames and times (each format's resolution: candump's
//! microseconds bound them all), replay to the same trials and decode to the same signals; a
//! recording (MCAP) exports its received and sent frames to every format, and to MF4 the decoded
//! signals, the twin's predictions and the residuals. asammdf (the reference MDF reader) opens
//! every MF4 export and its `extract_bus_logging` with the DBC gives `decode`'s values, as do
//! the signal channels launchbench wrote. Without asammdf that check is skipped outside CI and
//! fails in CI (`.ci/run` installs it).

mod common;

use common::{bin, reference, repo, scratch};
use launchbench::can::candump::LogWriter;
use launchbench::can::log::Log;
use launchbench::can::{mdf4, TimedFrame};
use launchbench::replay::Input;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// One demo recording and its frames as a candump log (first frame at 0), made once for the
/// file's tests.
fn firing() -> &'static (PathBuf, PathBuf) {
    static FIRING: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    FIRING.get_or_init(|| common::demo_firing_as_candump(&scratch("export-firing")))
}

fn export(args: &[&str]) -> std::process::Output {
    let mut all = vec!["export"];
    all.extend_from_slice(args);
    bin().args(&all).output().unwrap()
}

fn exported(args: &[&str]) -> serde_json::Value {
    let mut all = args.to_vec();
    all.push("--json");
    let o = export(&all);
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("export: "), "the summary line: {stderr}");
    serde_json::from_slice(&o.stdout).unwrap()
}

fn frames(log: &Log) -> Vec<TimedFrame> {
    log.frames.iter().map(|f| f.tf).collect()
}

fn read(p: &Path) -> Log {
    launchbench::shell::logs::read(p, None).unwrap()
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

/// `decode --json` of a log: one object per decoded frame.
fn decoded(log: &Path) -> Vec<serde_json::Value> {
    let dbc = repo("dbc/launcher.dbc");
    let o = bin()
        .args([
            "decode",
            "--dbc",
            dbc.to_str().unwrap(),
            "--json",
            log.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn candump_to_each_format_and_back_is_identical_and_replays_alike() {
    let (_, log) = firing();
    let dir = scratch("export-round");
    let want = read(log);
    assert!(want.frames.len() > 1000, "{}", want.frames.len());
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
    let base = replayed(log);
    let trials = &base["trials"];
    assert_eq!(trials.as_array().unwrap().len(), 2, "the demo's two firings");
    let want_decoded = decoded(log);
    for (ext, kind) in [("mf4", "mf4"), ("blf", "blf"), ("asc", "asc")] {
        let out = dir.join(format!("firing.{ext}"));
        let s = exported(&[log.to_str().unwrap(), "--to", out.to_str().unwrap(), "--force"]);
        assert_eq!(s["frames"], want.frames.len(), "{ext}");
        assert_eq!(s["format"], ext, "{ext}");
        let got = read(&out);
        assert_eq!(got.kind.name(), kind);
        assert_eq!(got.bad.count, 0, "{ext}: {:?}", got.bad);
        // Every format keeps candump's microseconds.
        assert_eq!(frames(&got), frames(&want), "{ext}");
        // And back to candump: the same frames again.
        let back = dir.join(format!("back-{ext}.log"));
        exported(&[out.to_str().unwrap(), "--to", back.to_str().unwrap(), "--force"]);
        assert_eq!(frames(&read(&back)), frames(&want), "{ext} → candump");
        // The same trials and signals from the format itself.
        let r = replayed(&out);
        assert_eq!(r["format"], kind);
        assert_eq!(r["frames"], base["frames"], "{ext}");
        assert_eq!(&r["trials"], trials, "{ext}");
        assert_eq!(decoded(&out), want_decoded, "{ext}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_exports_its_frames_and_to_mf4_its_signals_twin_and_residuals() {
    let (mcap, _) = firing();
    let dir = scratch("export-mcap");
    let session = launchbench::shell::reader::read(mcap).unwrap();
    let raw: Vec<TimedFrame> = session
        .inputs
        .iter()
        .filter_map(|i| if let Input::Frame(f) = i { Some(*f) } else { None })
        .collect();
    let cfg = reference();
    let out = dir.join("session.mf4");
    let s = exported(&[
        mcap.to_str().unwrap(),
        "--to",
        out.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(s["input_format"], "mcap");
    let sent = s["frames_sent"].as_u64().unwrap();
    assert!(sent > 100, "the bench's status and permit frames: {s}");
    assert_eq!(s["frames"].as_u64().unwrap(), raw.len() as u64 + sent);
    let (log, signals) = mdf4::read_signals(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(log.bad.count, 0, "{:?}", log.bad);
    assert_eq!(log.frames.len() as u64, raw.len() as u64 + sent);
    // The received frames among them, in order, to the ns.
    let mut got_raw = frames(&log);
    got_raw.retain(|f| raw.contains(f));
    assert_eq!(got_raw.len(), raw.len());
    let names: Vec<&str> = signals.iter().map(|s| s.name.as_str()).collect();
    for want in [
        "CYL_PRESSURE.PressureGauge",
        "UPPER_ENCODER.Position",
        "twin.v_mps",
        "residual.velocity_mps",
    ] {
        assert!(names.contains(&want), "{want} in {names:?}");
    }
    let unit = |n: &str| signals.iter().find(|s| s.name == n).unwrap().unit.clone();
    assert_eq!(unit("CYL_PRESSURE.PressureGauge"), "Pa");
    assert_eq!(unit("twin.v_mps"), "m/s");
    assert_eq!(s["signal_channels"].as_u64().unwrap() as usize, signals.len());
    assert!(signals.iter().all(|s| !s.samples.is_empty()));
    // Frames only, to the other formats (signals refused there).
    for ext in ["blf", "asc", "log"] {
        let p = dir.join(format!("session.{ext}"));
        let s = exported(&[mcap.to_str().unwrap(), "--to", p.to_str().unwrap()]);
        assert_eq!(s["frames"].as_u64().unwrap(), raw.len() as u64 + sent, "{ext}");
        assert_eq!(read(&p).frames.len() as u64, raw.len() as u64 + sent, "{ext}");
    }
    let refused = export(&[
        mcap.to_str().unwrap(),
        "--to",
        dir.join("signals.blf").to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("go into an .mf4 export only"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn outputs_are_checked_before_the_work() {
    let (_, log) = firing();
    let dir = scratch("export-refuse");
    let e = export(&[log.to_str().unwrap(), "--to", dir.join("x.mdf").to_str().unwrap()]);
    assert_eq!(e.status.code(), Some(2));
    let err = String::from_utf8_lossy(&e.stderr);
    for ext in [".mf4", ".blf", ".asc", ".log"] {
        assert!(err.contains(ext), "{err}");
    }
    // Its own input, and an existing file without --force.
    let e = export(&[log.to_str().unwrap(), "--to", log.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("an input of this command"));
    let out = dir.join("x.blf");
    std::fs::write(&out, b"theirs").unwrap();
    let e = export(&[log.to_str().unwrap(), "--to", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("--force"));
    assert_eq!(std::fs::read(&out).unwrap(), b"theirs");
    let entries = std::fs::read_dir(&dir).unwrap().count();
    assert_eq!(entries, 1, "nothing left beside it");
    let help = bin().args(["export", "--help"]).output().unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("launchbench export firing.log --to firing.blf"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// asammdf reads each file: its frames' count, the signals `extract_bus_logging` decodes with
/// the DBC (by `MESSAGE.signal`, absolute times) and the plain signal channels in the file.
const ASAMMDF: &str = r#"
import sys, json, warnings
warnings.simplefilter("ignore")
from asammdf import MDF
path, dbc = sys.argv[1:3]
mdf = MDF(path)
start = mdf.header.start_time.timestamp()
frames = 0
plain = {}
for i, g in enumerate(mdf.groups):
    names = [c.name for c in g.channels]
    if "CAN_DataFrame" in names:
        frames += len(mdf.get("CAN_DataFrame.ID", group=i).samples)
    elif len(names) == 2 and not g.channel_group.flags:
        s = mdf.get(names[1], group=i, index=1)
        plain[names[1]] = [[start + float(t), float(v)] for t, v in zip(s.timestamps, s.samples)]
out = mdf.extract_bus_logging({"CAN": [(dbc, 0)]})
extracted = {}
for i, g in enumerate(out.groups):
    for j in range(1, len(g.channels)):
        s = out.get(group=i, index=j, raw=False)
        if s.samples.dtype.kind in "SUO":
            # A value table's names: its raw numbers are what decode --json gives.
            s = out.get(group=i, index=j, raw=True)
        key = [n for n, kind in s.display_names.items() if kind == "message"][0]
        extracted[key] = [[start + float(t), float(v)] for t, v in zip(s.timestamps, s.samples)]
print(json.dumps({"frames": frames, "plain": plain, "extracted": extracted}))
"#;

fn asammdf() -> bool {
    common::python_module("asammdf", "asammdf", "export")
}

/// `decode --json`'s values by `MESSAGE.signal`: (time s, value) in order.
fn decode_series(log: &Path) -> BTreeMap<String, Vec<(f64, f64)>> {
    let mut out: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for v in decoded(log) {
        let t = v["t"].as_f64().unwrap();
        let m = v["name"].as_str().unwrap();
        for (s, x) in v["signals"].as_object().unwrap() {
            out.entry(format!("{m}.{s}"))
                .or_default()
                .push((t, x.as_f64().unwrap()));
        }
    }
    out
}

fn close(a: f64, b: f64) -> bool {
    // decode prints to the signal's resolution, f32 signals as f32.
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

/// Checks asammdf's reading of `mf4` against `decode` of `log`; returns how many values it compared.
fn check_with_asammdf(mf4: &Path, log: &Path, frames: usize) -> usize {
    let dbc = repo("dbc/launcher.dbc");
    let py = Command::new("python3")
        .args(["-c", ASAMMDF, mf4.to_str().unwrap(), dbc.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(py.status.success(), "asammdf: {}", String::from_utf8_lossy(&py.stderr));
    let v: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    assert_eq!(v["frames"].as_u64().unwrap() as usize, frames, "CAN_DataFrame records");
    let want = decode_series(log);
    let series = |x: &serde_json::Value| -> BTreeMap<String, Vec<(f64, f64)>> {
        x.as_object()
            .unwrap()
            .iter()
            .map(|(k, s)| {
                let pts = s
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
                    .collect();
                (k.clone(), pts)
            })
            .collect()
    };
    let extracted = series(&v["extracted"]);
    let plain = series(&v["plain"]);
    assert_eq!(
        extracted.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "the signals asammdf decodes"
    );
    let mut compared = 0;
    for (name, w) in &want {
        for (what, got) in [
            ("extract_bus_logging", &extracted[name]),
            ("launchbench's channel", &plain[name]),
        ] {
            assert_eq!(got.len(), w.len(), "{name}: {what}");
            for (g, x) in got.iter().zip(w) {
                // decode prints seconds to the µs; MF4 keeps the ns.
                assert!((g.0 - x.0).abs() < 1e-6, "{name}: {what}: t {} vs {}", g.0, x.0);
                assert!(close(g.1, x.1), "{name}: {what}: {} vs {} at {}", g.1, x.1, x.0);
                compared += 1;
            }
        }
    }
    compared
}

#[test]
fn asammdf_reads_each_mf4_export_as_decode_does() {
    if !asammdf() {
        return;
    }
    let (mcap, log) = firing();
    let dir = scratch("export-asammdf");
    let dbc = repo("dbc/launcher.dbc");
    // From the candump log, with the DBC's signals.
    let from_log = dir.join("firing.mf4");
    exported(&[
        log.to_str().unwrap(),
        "--to",
        from_log.to_str().unwrap(),
        "--dbc",
        dbc.to_str().unwrap(),
    ]);
    let n = read(log).frames.len();
    let compared = check_with_asammdf(&from_log, log, n);
    assert!(compared > 10_000, "{compared}");
    // What asammdf writes: the export saved again by asammdf (its own blocks: plain, and
    // deflated and transposed), read by launchbench as the same frames.
    for compression in [0, 1, 2] {
        let saved = dir.join(format!("asammdf-{compression}.mf4"));
        let py = Command::new("python3")
            .args([
                "-c",
                "import sys; from asammdf import MDF; MDF(sys.argv[1]).save(sys.argv[2], overwrite=True, compression=int(sys.argv[3]))",
                from_log.to_str().unwrap(),
                saved.to_str().unwrap(),
                &compression.to_string(),
            ])
            .output()
            .unwrap();
        assert!(
            py.status.success(),
            "asammdf save: {}",
            String::from_utf8_lossy(&py.stderr)
        );
        let got = read(&saved);
        assert_eq!(got.bad.count, 0, "compression {compression}: {:?}", got.bad);
        assert_eq!(frames(&got), frames(&read(log)), "compression {compression}");
    }
    // From the recording: its received frames only are decoded (as a candump log of them).
    let from_mcap = dir.join("session.mf4");
    let s = exported(&[
        mcap.to_str().unwrap(),
        "--to",
        from_mcap.to_str().unwrap(),
        "--dbc",
        dbc.to_str().unwrap(),
    ]);
    let received = dir.join("received.log");
    let got = launchbench::can::mdf4::read(&std::fs::read(&from_mcap).unwrap()).unwrap();
    assert_eq!(got.frames.len() as u64, s["frames"].as_u64().unwrap());
    let session = launchbench::shell::reader::read(mcap).unwrap();
    let mut w = LogWriter::new(std::fs::File::create(&received).unwrap(), "can0");
    for i in &session.inputs {
        if let Input::Frame(f) = i {
            w.write(f).unwrap();
        }
    }
    drop(w);
    // asammdf decodes every CAN_DataFrame, sent ones too: compared against decode of the whole
    // export read back as a log.
    let whole = dir.join("whole.log");
    exported(&[from_mcap.to_str().unwrap(), "--to", whole.to_str().unwrap()]);
    let v = Command::new("python3")
        .args(["-c", ASAMMDF, from_mcap.to_str().unwrap(), dbc.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(v.status.success(), "asammdf: {}", String::from_utf8_lossy(&v.stderr));
    let v: serde_json::Value = serde_json::from_slice(&v.stdout).unwrap();
    assert_eq!(v["frames"].as_u64().unwrap(), s["frames"].as_u64().unwrap());
    let want = decode_series(&whole);
    let extracted = v["extracted"].as_object().unwrap();
    for (name, w) in &want {
        let got = extracted[name].as_array().unwrap();
        assert_eq!(got.len(), w.len(), "{name}");
        for (g, x) in got.iter().zip(w) {
            assert!(close(g[1].as_f64().unwrap(), x.1), "{name}: {g} vs {x:?}");
        }
    }
    // launchbench's own channels: the received frames' signals (decode of the received log),
    // and the twin's and residuals' series.
    let want = decode_series(&received);
    let plain = v["plain"].as_object().unwrap();
    for (name, w) in &want {
        let got = plain[name].as_array().unwrap();
        assert_eq!(got.len(), w.len(), "{name}");
        for (g, x) in got.iter().zip(w) {
            assert!(close(g[1].as_f64().unwrap(), x.1), "{name}: {g} vs {x:?}");
        }
    }
    assert!(plain.contains_key("twin.v_mps") && plain.contains_key("residual.velocity_mps"));
    let _ = std::fs::remove_dir_all(&dir);
}
