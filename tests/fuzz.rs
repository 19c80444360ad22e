//! Fuzzing every parser of user input on the stable toolchain: a seeded mutator over the
//! committed corpus (`fuzz/corpus/<target>/`, plus the repository's own DBCs, configs and plans)
//! drives candump, BLF, ASC, MF4, DBC, config, plan and MCAP reading for a time budget per target. A parser
//! may refuse anything; it may not panic. A panicking input is written to
//! `target/fuzz-crashes/` and fails the test; once fixed, it goes into the corpus.
//!
//! Budget: `LAUNCHBENCH_FUZZ_SECONDS` per target (default 2; CI sets 20); the seed:
//! `LAUNCHBENCH_FUZZ_SEED` (default: from the clock, printed, so a failure can be rerun).

mod common;

use launchbench::can::{asc, blf, candump, log, mdf4, Codec};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The largest input the mutator makes: parsers are bounded by the input layer before them,
/// and a small input explores more per second.
const MAX_INPUT: usize = 64 << 10;

/// xorshift64*: deterministic from its seed, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

/// Bytes that mean something to one of the parsers: delimiters, digits, keywords' edges.
const INTERESTING: &[&[u8]] = &[
    b"\n",
    b"#",
    b"##",
    b"(",
    b")",
    b".",
    b" ",
    b"=",
    b"[",
    b"]",
    b"\"",
    b":",
    b"|",
    b"@",
    b"0",
    b"9",
    b"F",
    b"R",
    b"\xff",
    b"\x00",
    b"\x1b",
    b"BO_ ",
    b" SG_ ",
    b"VERSION",
    b"[bus]",
    b"dbc = ",
    b"1e308",
    b"-1",
    b"nan",
    b"4294967295",
    b"18446744073709551615",
    b"\x89MCAP0\r\n",
];

fn mutate(rng: &mut Rng, seeds: &[Vec<u8>], input: &mut Vec<u8>) {
    for _ in 0..1 + rng.below(4) {
        let len = input.len();
        match rng.below(9) {
            0 if len > 0 => {
                let i = rng.below(len);
                input[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                input[i] = rng.next() as u8;
            }
            2 => {
                let tok = INTERESTING[rng.below(INTERESTING.len())];
                let i = rng.below(len + 1);
                input.splice(i..i, tok.iter().copied());
            }
            3 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                input.drain(a..b);
            }
            4 if len > 0 => {
                // A stretch repeated: long lines, deep nesting, many records.
                let a = rng.below(len);
                let b = (a + 1 + rng.below(256)).min(len);
                let piece = input[a..b].to_vec();
                for _ in 0..1 + rng.below(16) {
                    input.splice(a..a, piece.iter().copied());
                }
            }
            5 if len >= 8 => {
                // A little-endian length or count overwritten, as MCAP's records carry.
                let i = rng.below(len - 7);
                let v = match rng.below(4) {
                    0 => u64::MAX,
                    1 => rng.next(),
                    2 => rng.next() & 0xFFFF,
                    _ => 0,
                };
                input[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
            6 => {
                // Spliced with another seed.
                let other = &seeds[rng.below(seeds.len())];
                if !other.is_empty() {
                    let a = rng.below(other.len());
                    let b = (a + 1 + rng.below(512)).min(other.len());
                    let i = rng.below(len + 1);
                    input.splice(i..i, other[a..b].iter().copied());
                }
            }
            7 => input.truncate(rng.below(len + 1)),
            _ if len > 0 => {
                // An ASCII digit run changed: ids, lengths, bit positions.
                let i = rng.below(len);
                let v = rng.next() % 100_000;
                input.splice(i..i, v.to_string().into_bytes());
            }
            _ => {}
        }
    }
    input.truncate(MAX_INPUT);
}

fn budget() -> Duration {
    let s = std::env::var("LAUNCHBENCH_FUZZ_SECONDS")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s >= 0.0)
        .unwrap_or(2.0);
    Duration::from_secs_f64(s)
}

fn seed() -> u64 {
    std::env::var("LAUNCHBENCH_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        })
        | 1
}

fn corpus(target: &str, extra: &[PathBuf]) -> Vec<Vec<u8>> {
    let dir = common::repo(&format!("fuzz/corpus/{target}"));
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files.extend(extra.iter().cloned());
    let seeds: Vec<Vec<u8>> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(!seeds.is_empty(), "no corpus for {target}");
    seeds
}

/// Every seed, then mutants for the budget, through `parse`; a panic fails with the input saved.
fn fuzz(target: &str, seeds: Vec<Vec<u8>>, parse: impl Fn(&[u8])) {
    let seed = seed();
    let mut rng = Rng(seed);
    let started = Instant::now();
    let (budget, mut runs) = (budget(), 0u64);
    let mut input = Vec::new();
    let mut i = 0usize;
    loop {
        if i < seeds.len() {
            input.clone_from(&seeds[i]);
        } else {
            if started.elapsed() >= budget {
                break;
            }
            input.clone_from(&seeds[rng.below(seeds.len())]);
            mutate(&mut rng, &seeds, &mut input);
        }
        i += 1;
        if catch_unwind(AssertUnwindSafe(|| parse(&input))).is_err() {
            let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-crashes");
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join(format!("{target}-{seed}-{runs}.bin"));
            std::fs::write(&path, &input).unwrap();
            panic!(
                "{target}: a panic on the input saved at {} (LAUNCHBENCH_FUZZ_SEED={seed})",
                path.display()
            );
        }
        runs += 1;
    }
    eprintln!(
        "fuzz {target}: {runs} inputs in {:.1} s, seed {seed}, no panic",
        started.elapsed().as_secs_f64()
    );
    assert!(runs as usize >= seeds.len());
}

fn text(bytes: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(bytes)
}

#[test]
fn candump_logs() {
    let codec = launchbench::protocol::codec();
    fuzz("candump", corpus("candump", &[]), |b| {
        let (frames, _) = candump::read_log(b).unwrap();
        let _ = candump::read_log_checked(b).unwrap();
        let mut values = Vec::new();
        for (f, _) in &frames {
            let _ = codec.decode_frame(&f.frame, &mut values);
            let _ = f.frame.to_string();
        }
        for line in text(b).lines().take(64) {
            let _ = candump::parse_line(line);
        }
    });
}

/// The candump corpus's frames, on channels 1 and 2, as the seeds of the Vector formats.
fn vector_frames() -> Vec<Vec<(launchbench::can::TimedFrame, u16)>> {
    corpus("candump", &[])
        .iter()
        .map(|b| {
            let (frames, _) = candump::read_log(&b[..]).unwrap();
            frames
                .into_iter()
                .enumerate()
                .map(|(i, (f, _))| (f, 1 + (i % 2) as u16))
                .collect::<Vec<_>>()
        })
        .filter(|f: &Vec<_>| !f.is_empty())
        .collect()
}

#[test]
fn blf_logs() {
    // Stored and zlib containers, small enough that objects run on from one into the next.
    let seeds: Vec<Vec<u8>> = vector_frames()
        .iter()
        .flat_map(|f| {
            [
                blf::write(f, 0, false),
                blf::write(f, 200, true),
                blf::write(f, 4096, true),
            ]
        })
        .collect();
    fuzz("blf", seeds, |b| {
        let _ = blf::read(b);
        let _ = log::sniff(b);
    });
}

#[test]
fn mf4_logs() {
    // Frames and a signal group, so that both readers of the blocks are reached.
    let seeds: Vec<Vec<u8>> = vector_frames()
        .iter()
        .map(|f| {
            let start = f.iter().map(|(tf, _)| tf.t_ns).min().unwrap_or(0);
            let mut w = mdf4::Writer::new(std::io::Cursor::new(Vec::new()), start).unwrap();
            let s = w.add_signal("CYL_PRESSURE.PressureGauge", "Pa", "");
            for (tf, ch) in f {
                w.frame(tf, *ch, *ch == 2).unwrap();
                w.signal(s, tf.t_ns, tf.frame.data[0] as f64).unwrap();
            }
            w.finish().unwrap().into_inner()
        })
        .collect();
    fuzz("mf4", seeds, |b| {
        let _ = mdf4::read_signals(b);
        let _ = log::sniff(b);
    });
}

#[test]
fn asc_logs() {
    let seeds: Vec<Vec<u8>> = vector_frames().iter().map(|f| asc::write(f).into_bytes()).collect();
    fuzz("asc", seeds, |b| {
        let _ = asc::read(b);
        let _ = log::sniff(b);
    });
}

#[test]
fn dbcs() {
    let extra = [
        common::repo("dbc/launcher.dbc"),
        common::repo("bench-configs/kestrel/kestrel.dbc"),
        common::repo("bench-configs/kestrel/kestrel-fd.dbc"),
    ];
    fuzz("dbc", corpus("dbc", &extra), |b| {
        if let Ok(codec) = Codec::from_dbc("fuzz.dbc", &text(b)) {
            // What loads decodes and encodes without a panic.
            let mut values = Vec::new();
            for m in codec.messages() {
                let zeros = vec![0.0; m.signals.len()];
                if let Some(f) = m.encode_frame(&zeros) {
                    let _ = codec.decode_frame(&f, &mut values);
                }
            }
        }
    });
}

#[test]
fn bench_configs() {
    let extra = [
        common::repo("bench-configs/reference.toml"),
        common::repo("bench-configs/kestrel/kestrel.toml"),
    ];
    let dbcs = [
        std::fs::read_to_string(common::repo("bench-configs/kestrel/kestrel.dbc")).unwrap(),
        launchbench::protocol::DBC.to_string(),
    ];
    fuzz("config", corpus("config", &extra), |b| {
        let loader = |p: &str| -> Result<(String, String), String> {
            let i = p.len() % dbcs.len();
            Ok((p.to_string(), dbcs[i].clone()))
        };
        let _ = launchbench::config::parse_with("fuzz.toml", &text(b), &[], Some(&loader));
    });
}

#[test]
fn campaign_plans() {
    let dir = common::repo("bench-configs/acceptance");
    let mut extra: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    extra.sort();
    fuzz("plan", corpus("plan", &extra), |b| {
        let _ = launchbench::campaign::parse_plan("fuzz.toml", &text(b));
    });
}

/// A short recording made now (the virtual launcher idle for 50 ms, in lock-step, recorded with
/// its config and DBC attached): a seed of today's format beside the committed ones.
fn fresh_recording() -> Vec<u8> {
    use launchbench::shell::recorder::{Recorder, RecordingInfo, SessionStats};
    let cfg = launchbench::config::reference();
    let mut ls = launchbench::lockstep::Lockstep::new(&cfg, Default::default());
    ls.run_until(50_000_000);
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-seed-{}.mcap", std::process::id()));
    let rec = Recorder::create(
        &path,
        RecordingInfo {
            config_text: cfg.text.clone(),
            dbc_text: launchbench::protocol::DBC.to_string(),
            ..Default::default()
        },
        launchbench::protocol::codec().clone(),
        1 << 20,
        Duration::from_millis(100),
    )
    .unwrap();
    for r in ls.records.drain(..) {
        rec.push(r);
    }
    rec.finish(SessionStats::default()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    bytes
}

#[test]
fn mcap_recordings() {
    let mut seeds = corpus("mcap", &[]);
    seeds.push(fresh_recording());
    fuzz("mcap", seeds, |b| {
        let _ = launchbench::shell::inspect::inspect_bytes("fuzz.mcap", b);
        if let Ok(s) = launchbench::shell::reader::read_bytes(Path::new("fuzz.mcap"), b) {
            let _ = launchbench::replay::session_config(&s, None);
        }
    });
}
