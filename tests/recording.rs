//! The recording: everything the bench received is in it, nothing dropped, and `inspect` reads
//! it back whole, or up to where a crash cut it.

mod common;

use launchbench::bench::FlagKind;
use launchbench::can::candump;
use launchbench::config;
use launchbench::replay;
use launchbench::shell::demo::{self, DemoPlan};
use launchbench::shell::reader;
use launchbench::shell::recorder::{self, Recorder, RecordingInfo, SessionStats};
use std::time::Duration;

#[test]
fn demo_recording_holds_every_frame_and_reads_back_whole_or_cut() {
    let cfg = config::reference();
    let dir = common::scratch("rec");
    let path = dir.join("demo.mcap");
    let info = RecordingInfo {
        config_name: "reference".into(),
        config_text: cfg.text.clone(),
        dbc_text: "dbc".into(),
        interface: "memory".into(),
        notes: String::new(),
        attachments: Vec::new(),
        metadata: Vec::new(),
    };
    let rec = Recorder::create(
        &path,
        info,
        launchbench::protocol::codec().clone(),
        1 << 16,
        Duration::from_millis(100),
    )
    .unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (summary, releases) = rt
        .block_on(demo::demo(&cfg, Some(&rec), None, DemoPlan::default()))
        .unwrap();
    rec.finish(SessionStats {
        frames_received: summary.frames_received,
        frames_dropped: summary.frames_dropped,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(releases.releases.len(), 2);
    assert_eq!(summary.trials.len(), 2);
    assert_eq!(summary.recorder_dropped, 0);
    assert_eq!(summary.frames_dropped, 0);

    let i = launchbench::shell::inspect::inspect(&path).unwrap();
    assert!(i.truncated.is_none(), "{:?}", i.truncated);
    assert_eq!(
        i.channels["/can/raw"], summary.frames_received,
        "every received frame recorded"
    );
    assert_eq!(i.trials.len(), 2);
    every_message_validates_against_its_channel_schema(&path);
    // The bench measured itself: a message a second, and the whole session's at the end.
    assert!(
        i.channels.get("/bench/latency").copied().unwrap_or(0) >= 2,
        "{:?}",
        i.channels
    );
    let l = i.bench_latency.expect("inspect reads /bench/latency");
    let live = summary.latency.expect("the summary has the latencies");
    assert!(l.whole_session, "{l:?}");
    assert!(
        l.frame_to_processed.count > 1000 && l.tick_lateness.count > 1000 && l.frame_to_sent.count > 100,
        "{l:?}"
    );
    assert_eq!(l.frame_to_processed.count, live.frame_to_processed.count);
    assert!(
        (l.tick_lateness.max_us - live.tick_lateness.max_us).abs() < 1e-6,
        "{l:?} vs {live:?}"
    );
    // The virtual launcher's stalls are on record as it reported them.
    assert!(
        i.launcher_stalls.iter().all(|s| releases.stalls.contains(s)),
        "{:?} vs {:?}",
        i.launcher_stalls,
        releases.stalls
    );
    assert_eq!(i.session.unwrap().frames_received, summary.frames_received);
    assert_eq!(i.session.unwrap().recorder_dropped, 0);
    for topic in [
        "/can/UPPER_ENCODER",
        "/can/CYL_PRESSURE",
        "/estimate/upper",
        "/twin",
        "/residuals",
        "/status",
        "/events",
        "/can/sent",
    ] {
        assert!(
            i.channels.get(topic).copied().unwrap_or(0) > 0,
            "{topic} missing: {:?}",
            i.channels
        );
    }
    assert_eq!(
        i.metadata.get("config_sha256").map(String::as_str),
        Some(recorder::sha256_hex(cfg.text.as_bytes()).as_str())
    );

    // A crash: the file cut at 60 %. inspect still reads the chunks before the cut.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let c = launchbench::shell::inspect::inspect(&cut).unwrap();
    assert!(c.truncated.is_some());
    assert!(
        c.messages > i.messages / 3 && c.messages < i.messages,
        "{} of {}",
        c.messages,
        i.messages
    );

    // Replay with the recorded config: every compared channel byte for byte, same verdicts.
    let session = reader::read(&path).unwrap();
    assert!(!session.synthetic_clock, "the clock is recorded");
    let again = replay::replay(&session, replay::session_config(&session, None).unwrap());
    for c in replay::compare(&session, &again) {
        assert!(c.recorded > 0 || c.topic == "/flags", "{} recorded nothing", c.topic);
        assert!(c.identical, "{c:?}");
    }
    assert_eq!(again.trials, summary.trials, "replayed trials equal the live ones");
    // Re-judged with a tube a tenth as wide, the nominal trial is flagged too.
    let strict = config::parse(
        "strict",
        &cfg.text,
        &[
            "monitor.velocity_abs_mps=0.01".parse().unwrap(),
            "monitor.velocity_rel=0.001".parse().unwrap(),
        ],
    )
    .unwrap();
    let rejudged = replay::replay(&session, strict);
    // The nominal trial raises no flag, but for sensor silences where this machine did not run
    // the launcher (it really was silent then).
    let flags = &summary.trials[0].flags;
    assert!(flags.iter().all(|f| releases.explains(f)), "{flags:?}");
    if !flags.is_empty() {
        eprintln!(
            "this machine stalled the virtual launcher {} times: {} sensor_stale flags in the nominal trial",
            releases.stalls.len(),
            flags.len()
        );
    }
    assert!(
        rejudged.trials[0].flags.iter().any(|f| f.kind == FlagKind::Velocity),
        "the strict tube flags the nominal trial's velocity: {:?}",
        rejudged.trials[0].flags
    );
    // The cut file replays up to the cut.
    let cut_session = reader::read(&cut).unwrap();
    assert!(cut_session.truncated.is_some());
    let partial = replay::replay(&cut_session, cfg.clone());
    assert!(partial.frames > 0 && partial.frames < again.frames);
    // The same frames as a candump log (the clock synthesised): the same trials and verdicts.
    let log = dir.join("demo.log");
    {
        let mut w = candump::LogWriter::new(std::io::BufWriter::new(std::fs::File::create(&log).unwrap()), "vcan0");
        for input in &session.inputs {
            if let replay::Input::Frame(f) = input {
                w.write(f).unwrap();
            }
        }
        w.flush().unwrap();
    }
    let dump = reader::read(&log).unwrap();
    assert_eq!(dump.format, "candump");
    let from_log = replay::replay(&dump, cfg.clone());
    let verdicts = |t: &[launchbench::bench::TrialSummary]| t.iter().map(|t| t.verdict).collect::<Vec<_>>();
    assert_eq!(verdicts(&from_log.trials), verdicts(&summary.trials));
    for (a, b) in from_log.trials.iter().zip(&summary.trials) {
        // candump keeps microseconds: the figures agree closely, not bit for bit.
        assert!(
            (a.launch_velocity_mps - b.launch_velocity_mps).abs() < 0.01,
            "{a:?} vs {b:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every message of a recording against its channel's JSON Schema: an object whose declared
/// fields, where present, have the declared type (a schema-validating reader such as Foxglove's
/// rejects a `null` where it says `number`).
fn every_message_validates_against_its_channel_schema(path: &std::path::Path) {
    validates_against_schemas(
        path,
        &["/twin", "/residuals", "/status", "/estimate/upper", "/trials", "/flags"],
    );
}

/// As above, with these topics required to have messages.
fn validates_against_schemas(path: &std::path::Path, required: &[&str]) {
    let buf = std::fs::read(path).unwrap();
    let mut checked = std::collections::BTreeMap::<String, u64>::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        let Some(schema) = m.channel.schema.as_ref() else {
            continue;
        };
        assert_eq!(schema.encoding, "jsonschema", "{}", m.channel.topic);
        let schema: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let topic = &m.channel.topic;
        assert_eq!(schema["type"], "object", "{topic}");
        let obj = msg
            .as_object()
            .unwrap_or_else(|| panic!("{topic}: not an object: {msg}"));
        for (field, decl) in schema["properties"].as_object().unwrap() {
            let Some(v) = obj.get(field) else { continue };
            let ok = match decl["type"].as_str().unwrap() {
                "number" => v.is_number(),
                "string" => v.is_string(),
                "boolean" => v.is_boolean(),
                "object" => v.is_object(),
                "array" => v.is_array(),
                other => panic!("{topic}.{field}: schema type {other}"),
            };
            assert!(ok, "{topic}.{field} = {v}, the schema says {}", decl["type"]);
        }
        assert!(
            !m.data.windows(4).any(|w| w == b"null"),
            "{topic}: a null in {}",
            String::from_utf8_lossy(&m.data)
        );
        *checked.entry(topic.clone()).or_default() += 1;
    }
    for &topic in required {
        assert!(
            checked.get(topic).copied().unwrap_or(0) > 0,
            "{topic} not checked: {checked:?}"
        );
    }
}

/// CAN FD frames (64 bytes, extended, bit rate switch) among a firing's classic frames: recorded
/// on `/can/raw` whole, read back as the same frames, and replayed to the same channels byte
/// for byte; written as a candump log and read back, the same frames too.
#[test]
fn fd_frames_are_recorded_read_back_and_replayed_byte_for_byte() {
    use launchbench::bench::{Bench, Record};
    use launchbench::can::{Frame, TimedFrame};
    use launchbench::launcher::LauncherOptions;
    use launchbench::lockstep::Lockstep;
    let cfg = config::reference();
    let mut s = Lockstep::new(
        &cfg,
        LauncherOptions {
            auto_fire_s: Some(0.6),
            ..Default::default()
        },
    );
    s.run_until(1_500_000_000);
    let mut inputs = Vec::new();
    let (mut next_fd_ns, mut n_fd) = (0, 0u8);
    for r in &s.records {
        match r {
            Record::Raw(f) => {
                inputs.push(replay::Input::Frame(*f));
                if f.t_ns >= next_fd_ns {
                    next_fd_ns = f.t_ns + 50_000_000;
                    n_fd += 1;
                    let mut fd = Frame::new_data(0x18DA_F110, true, true, &[n_fd; 64]).unwrap();
                    fd.brs = n_fd % 2 == 0;
                    inputs.push(replay::Input::Frame(TimedFrame {
                        t_ns: f.t_ns,
                        frame: fd,
                    }));
                }
            }
            Record::Tick(t) => inputs.push(replay::Input::Tick(*t)),
            Record::UavMass { t_ns, kg } => inputs.push(replay::Input::UavMass { t_ns: *t_ns, kg: *kg }),
            _ => {}
        }
    }
    let frames_in = |inputs: &[replay::Input]| -> Vec<TimedFrame> {
        inputs
            .iter()
            .filter_map(|i| match i {
                replay::Input::Frame(f) => Some(*f),
                _ => None,
            })
            .collect()
    };
    let sent = frames_in(&inputs);
    assert!(sent.iter().filter(|f| f.frame.fd).count() >= 20);

    // The bench over these inputs, everything it records into the recorder.
    let dir = common::scratch("rec-fd");
    let path = dir.join("fd.mcap");
    let rec = Recorder::create(
        &path,
        RecordingInfo {
            config_text: cfg.text.clone(),
            ..Default::default()
        },
        launchbench::protocol::codec().clone(),
        1 << 20,
        Duration::from_millis(100),
    )
    .unwrap();
    let mut bench = Bench::new(&cfg.launcher, &cfg.solver, &cfg.bench, cfg.bus.clone(), None);
    let (mut records, mut send) = (Vec::new(), Vec::new());
    for i in &inputs {
        match i {
            replay::Input::Frame(f) => bench.on_frame(f, &mut records, &mut send),
            replay::Input::Tick(t) => bench.tick(*t, &mut records, &mut send),
            replay::Input::UavMass { t_ns, kg } => bench.set_uav_mass(*t_ns, *kg, &mut records),
            replay::Input::Bus { .. } | replay::Input::Ticks { .. } => unreachable!(),
        }
        send.clear();
        records.drain(..).for_each(|r| rec.push(r));
    }
    assert_eq!(bench.trials().len(), 1);
    assert_eq!(rec.dropped(), 0);
    rec.finish(SessionStats::default()).unwrap();
    validates_against_schemas(&path, &["/can/raw", "/twin", "/status", "/trials"]);

    let session = reader::read(&path).unwrap();
    assert_eq!(frames_in(&session.inputs), sent, "every frame back, FD ones whole");
    let again = replay::replay(&session, replay::session_config(&session, None).unwrap());
    for c in replay::compare(&session, &again) {
        assert!(c.identical, "{c:?}");
    }
    assert_eq!(again.trials, bench.trials());

    // As a candump log: `##` lines, read back to the same frames at the same microsecond.
    let mut log = Vec::new();
    let mut w = candump::LogWriter::new(&mut log, "can0");
    sent.iter().for_each(|f| w.write(f).unwrap());
    let text = String::from_utf8(log).unwrap();
    assert!(text.contains(" 18DAF110##1"), "{}", &text[..text.len().min(400)]);
    let (back, errors) = candump::read_log(text.as_bytes()).unwrap();
    assert!(errors.is_empty(), "{errors:?}");
    let micros = |f: &TimedFrame| TimedFrame {
        t_ns: f.t_ns / 1000 * 1000,
        frame: f.frame,
    };
    assert_eq!(
        back.into_iter().map(|(f, _)| f).collect::<Vec<_>>(),
        sent.iter().map(micros).collect::<Vec<_>>()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
