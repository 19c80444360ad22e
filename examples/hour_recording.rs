//! Writes a recording (MCAP) of `--seconds` (default one hour) of the reference launcher's bus
//! as the recorder lays it out, for timing `export` on a long recording: per millisecond the
//! pressure, both encoders and the IMU (4 000 frames/s), the launcher state every 20 ms and the
//! ambient every 100 ms (4 060 frames/s received), the bench's status and permit every 10 ms
//! (`/can/sent`), the clock's 1 ms ticks and each frame's decoded `/can/<MESSAGE>`.
//!
//! `cargo run --release --example hour_recording -- OUT.mcap [SECONDS]`

use launchbench::bench::Record;
use launchbench::can::{Codec, Frame, TimedFrame};
use launchbench::topics::{decoded, message, schema};
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;

struct Out {
    mcap: mcap::Writer<BufWriter<std::fs::File>>,
    channels: HashMap<String, u16>,
    seq: u32,
}

impl Out {
    fn write(&mut self, topic: &str, t_ns: u64, value: &serde_json::Value) {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let s = serde_json::to_vec(&schema(topic)).unwrap();
                let sid = self
                    .mcap
                    .add_schema(&format!("launchbench{}", topic.replace('/', ".")), "jsonschema", &s)
                    .unwrap();
                let id = self.mcap.add_channel(sid, topic, "json", &BTreeMap::new()).unwrap();
                self.channels.insert(topic.to_string(), id);
                id
            }
        };
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.seq,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.mcap
            .write_to_known_channel(&header, &serde_json::to_vec(value).unwrap())
            .unwrap();
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).expect("usage: hour_recording OUT.mcap [SECONDS]");
    let seconds: u64 = args.get(2).map_or(3600, |s| s.parse().expect("seconds"));
    let dbc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/launcher.dbc")).unwrap();
    let codec = Codec::from_dbc("launcher.dbc", &dbc).unwrap();
    let mcap = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!("launchbench ", env!("CARGO_PKG_VERSION")))
        .chunk_size(Some(1 << 20))
        .create(BufWriter::new(std::fs::File::create(path).unwrap()))
        .unwrap();
    let mut out = Out {
        mcap,
        channels: HashMap::new(),
        seq: 0,
    };
    let t0 = 1_767_225_600_000_000_000u64; // 2026-01-01 00:00:00 UTC
    let mut values = Vec::new();
    let mut received = 0u64;
    for ms in 0..seconds * 1000 {
        let t = t0 + ms * 1_000_000;
        let c = (ms % 16) as u8;
        let mut frames = vec![
            (0x101, [0x00, 0x40, 0x1C, 0x48, 20, c, 0, 0]),
            (0x110, [(ms & 0xFF) as u8, (ms >> 8) as u8, 0, 0, c, 0, 0, 0]),
            (0x111, [(ms & 0xFF) as u8, (ms >> 8) as u8, 0, 0, c, 0, 0, 0]),
            (0x120, [0x10, 0x00, c, 0, 0, 0, 0, 0]),
        ];
        if ms % 20 == 0 {
            frames.push((0x100, [0, (c & 0xF) << 4, 0, 0, 0, 0, 0, 0]));
        }
        if ms % 100 == 0 {
            frames.push((0x102, [0xC5, 0xD4, 20, c, 0, 0, 0, 0]));
        }
        for (i, (id, data)) in frames.into_iter().enumerate() {
            // The sensors' frames spread over the millisecond, as on the bus.
            let tf = TimedFrame {
                t_ns: t + i as u64 * 200_000,
                frame: Frame::data(id, &data).unwrap(),
            };
            let r = Record::Raw(tf);
            let (topic, t_ns, v) = message(&r);
            out.write(topic, t_ns, &v);
            if let Some((topic, t_ns, v)) = decoded(&r, &codec, &mut values) {
                out.write(&topic, t_ns, &v);
            }
            received += 1;
        }
        out.write("/bench/clock", t, &serde_json::json!({"t_ns": t}));
        if ms % 10 == 0 {
            for id in [0x200, 0x201] {
                let tf = TimedFrame {
                    t_ns: t + 100_000,
                    frame: Frame::data(id, &[1, 0, 0, 0, 0, 0, 0, c]).unwrap(),
                };
                let (topic, t_ns, v) = message(&Record::Sent(tf));
                out.write(topic, t_ns, &v);
            }
        }
    }
    let stats = serde_json::json!({"frames_received": received, "frames_dropped": 0, "recorder_dropped": 0, "messages_written": out.seq});
    out.write("/session", t0 + seconds * 1_000_000_000, &stats);
    out.mcap.finish().unwrap();
    eprintln!(
        "hour_recording: {path}: {received} frames received over {seconds} s, {} messages",
        out.seq
    );
}
