//! The recording: everything the bench received is in it, nothing dropped, and `inspect` reads
//! it back whole, or up to where a crash cut it.

use launchbench::can::Codec;
use launchbench::config;
use launchbench::live::{self, DemoPlan};
use launchbench::recorder::{self, Recorder, RecordingInfo, SessionStats};
use std::time::Duration;

#[test]
fn demo_recording_holds_every_frame_and_reads_back_whole_or_cut() {
    let cfg = config::reference();
    let dir = std::env::temp_dir().join(format!("launchbench-rec-{}", std::process::id()));
    let path = dir.join("demo.mcap");
    let info = RecordingInfo {
        config_name: "reference".into(),
        config_text: cfg.text.clone(),
        dbc_text: "dbc".into(),
        interface: "memory".into(),
        notes: String::new(),
    };
    let rec = Recorder::create(&path, info, Codec::launcher(), 1 << 16, Duration::from_millis(100)).unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (summary, releases) = rt.block_on(live::demo(&cfg, Some(&rec), DemoPlan::default())).unwrap();
    rec.finish(SessionStats {
        frames_received: summary.frames_received,
        frames_dropped: summary.frames_dropped,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(releases.len(), 2);
    assert_eq!(summary.trials.len(), 2);
    assert_eq!(summary.recorder_dropped, 0);
    assert_eq!(summary.frames_dropped, 0);

    let i = recorder::inspect(&path).unwrap();
    assert!(i.truncated.is_none(), "{:?}", i.truncated);
    assert_eq!(
        i.channels["/can/raw"], summary.frames_received,
        "every received frame recorded"
    );
    assert_eq!(i.trials.len(), 2);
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
    let c = recorder::inspect(&cut).unwrap();
    assert!(c.truncated.is_some());
    assert!(
        c.messages > i.messages / 3 && c.messages < i.messages,
        "{} of {}",
        c.messages,
        i.messages
    );
    let _ = std::fs::remove_dir_all(&dir);
}
