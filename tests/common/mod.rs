//! Helpers shared by the integration tests (each test file is its own crate and uses a part).
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

pub mod campaign;
pub mod postgres;
pub mod rows;
#[cfg(feature = "vcan-tests")]
pub mod vcan;

/// The `launchbench` binary cargo built for these tests, its default ledger a file of this
/// test process (never the repository's working directory).
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_launchbench"));
    c.env("LAUNCHBENCH_LEDGER", ledger_path());
    c
}

/// The ledger [`bin`]'s commands write to (one per test process: each test runs alone).
#[allow(dead_code)]
pub fn ledger_path() -> PathBuf {
    std::env::temp_dir().join(format!("launchbench-ledger-{}.sqlite", std::process::id()))
}

/// A file of the repository.
pub fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The reference launcher's config.
pub fn reference() -> PathBuf {
    repo("bench-configs/reference.toml")
}

/// A scratch directory of this test process for `suite`, created.
pub fn scratch(suite: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("launchbench-{suite}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Whether python3 imports `module` (a field tool a test checks launchbench against). Absent
/// outside CI: said, and the caller skips; absent in CI: a failure (`.ci/run` installs it
/// with `pip install {pip}`).
pub fn python_module(module: &str, pip: &str, suite: &str) -> bool {
    let ok = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI: python3 cannot import {module} (.ci/run installs it: pip install {pip})"
        );
        eprintln!("{suite}: python3 cannot import {module}: skipped (pip install {pip})");
    }
    ok
}

/// A demo firing recorded into `dir`, and its received frames as a candump log, the first
/// frame at 0: ASC's start date has milliseconds (a log starting between two shifted by the
/// fraction), and python-can's BLF writer takes times as floats (at unix times, to about
/// 240 ns), so from 0 every format keeps every time exactly (README).
pub fn demo_firing_as_candump(dir: &std::path::Path) -> (PathBuf, PathBuf) {
    use launchbench::can::candump::LogWriter;
    use launchbench::replay::Input;
    let mcap = dir.join("firing.mcap");
    let o = bin()
        .args(["demo", "--record-file", mcap.to_str().unwrap(), "--force"])
        .output()
        .unwrap();
    assert!(mcap.exists(), "{}", String::from_utf8_lossy(&o.stderr));
    let session = launchbench::shell::reader::read(&mcap).unwrap();
    let log = dir.join("firing.log");
    let mut w = LogWriter::new(std::io::BufWriter::new(std::fs::File::create(&log).unwrap()), "vcan0");
    let mut first = None;
    for i in &session.inputs {
        if let Input::Frame(f) = i {
            let t0 = *first.get_or_insert(f.t_ns);
            let mut f = *f;
            f.t_ns -= t0;
            w.write(&f).unwrap();
        }
    }
    w.flush().unwrap();
    (mcap, log)
}
