//! What the bench's records become on the recording's and the live view's channels (pure): the
//! topic of each record, its JSON message and the channel's JSON Schema. One place, shared by
//! the recorder, the live view and `replay` (which compares what it produces with what was
//! recorded).

use crate::bench::{Record, Slider};
use crate::can::{Codec, FrameKind, TimedFrame};
use serde_json::json;

/// Every topic a [`Record`] becomes ([`message`]); the DBC's messages add `/can/<MESSAGE>`.
pub const TOPICS: [&str; 17] = [
    "/can/raw",
    "/can/sent",
    "/estimate/upper",
    "/estimate/lower",
    "/twin",
    "/tube",
    "/residuals",
    "/flags",
    "/events",
    "/status",
    "/trials",
    "/bench/clock",
    "/bench/uav_mass",
    "/bench/bus",
    "/launcher/stall",
    "/bench/latency",
    "/bench/detectors",
];

/// The JSON Schema of a topic's messages (Foxglove plots every numeric field).
pub fn schema(topic: &str) -> serde_json::Value {
    let num = json!({"type": "number"});
    let props = match topic {
        "/can/raw" | "/can/sent" => {
            json!({"t_ns": num, "id": num, "kind": {"type": "string"}, "len": num, "data": {"type": "string"}, "extended": {"type": "boolean"}, "fd": {"type": "boolean"}, "brs": {"type": "boolean"}, "esi": {"type": "boolean"}})
        }
        "/estimate/upper" | "/estimate/lower" => json!({"x_m": num, "v_mps": num, "a_mps2": num}),
        "/twin" => json!({"x_m": num, "v_mps": num, "a_mps2": num, "pressure_pa": num, "pressure_fed_v_mps": num}),
        "/residuals" => {
            json!({"velocity_mps": num, "acceleration_mps2": num, "pressure_pa": num, "mechanical_mps": num, "uav_accel_mps2": num})
        }
        "/status" => {
            json!({"verdict": {"type": "string"}, "verdict_code": num, "flags": num, "permit": {"type": "boolean"}})
        }
        "/bench/clock" => json!({"t_ns": num}),
        "/tube" => {
            json!({"v_lo_mps": num, "v_hi_mps": num, "a_lo_mps2": num, "a_hi_mps2": num, "p_lo_pa": num, "p_hi_pa": num})
        }
        "/bench/uav_mass" => json!({"uav_mass_kg": num}),
        "/bench/bus" => json!({"t_ns": num, "up": {"type": "boolean"}, "detail": {"type": "string"}}),
        "/launcher/stall" => json!({"start_ns": num, "duration_ns": num, "duration_ms": num}),
        "/bench/latency" => {
            let pct = json!({"type": "object", "properties": {
                "count": num, "p50_us": num, "p99_us": num, "p999_us": num, "max_us": num
            }});
            json!({
                "t_ns": num,
                "whole_session": {"type": "boolean"},
                "window_ns": num,
                "frame_to_processed": pct,
                "tick_lateness": pct,
                "frame_to_sent": pct,
                "sent_while_silent": num,
                "longest_silence_us": num
            })
        }
        "/bench/detectors" => {
            let reading = json!({"type": "object", "properties": {
                "detector": {"type": "string"}, "channel": {"type": "string"}, "phase": {"type": "string"},
                "statistic": num, "threshold": num, "ratio": num
            }});
            let mut props = json!({"t_ns": num, "trial": num, "readings": {"type": "array", "items": reading}});
            // And flat, for a plot: `<detector>_<channel>` = statistic/threshold (alarm at 1).
            for d in ["tube", "cusum"] {
                for q in crate::bench::monitor::Quantity::ALL {
                    props[format!("{d}_{}", q.name())] = num.clone();
                }
            }
            props
        }
        "/session" => {
            json!({"frames_received": num, "frames_dropped": num, "recorder_dropped": num, "messages_written": num})
        }
        _ => json!({}),
    };
    json!({"type": "object", "properties": props})
}

/// A frame on `/can/raw` and `/can/sent`: `fd` always (recordings from before it have none:
/// read as classic), the FD flags `brs` and `esi` on FD frames only.
fn frame_json(f: &TimedFrame) -> serde_json::Value {
    let hex: String = f.frame.payload().iter().map(|b| format!("{b:02X}")).collect();
    let mut v = json!({"t_ns": f.t_ns, "id": f.frame.id, "kind": f.frame.kind, "len": f.frame.len, "data": hex, "extended": f.frame.extended, "fd": f.frame.fd});
    if f.frame.fd {
        v["brs"] = json!(f.frame.brs);
        v["esi"] = json!(f.frame.esi);
    }
    v
}

/// The message a record becomes: topic, log time, JSON payload. One place, shared by the
/// writer and by `replay`, which compares what it produces with what was recorded.
///
/// A value that is not available (NaN: not compared, not measured) is left out of the message
/// rather than written as `null`: the channel's schema says `number`, and Foxglove's schema
/// reader takes no union types; an absent field is a gap in its plots.
pub fn message(r: &Record) -> (&'static str, u64, serde_json::Value) {
    let (topic, t_ns, mut value) = message_with_nulls(r);
    strip_nulls(&mut value);
    (topic, t_ns, value)
}

/// Removes every `null` member of the objects in `v`, at any depth.
pub fn strip_nulls(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|_, x| !x.is_null());
            m.values_mut().for_each(strip_nulls);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip_nulls),
        _ => {}
    }
}

fn message_with_nulls(r: &Record) -> (&'static str, u64, serde_json::Value) {
    match r {
        Record::Raw(f) => ("/can/raw", f.t_ns, frame_json(f)),
        Record::Sent(f) => ("/can/sent", f.t_ns, frame_json(f)),
        Record::Estimate { t_ns, slider, estimate } => (
            if *slider == Slider::Upper {
                "/estimate/upper"
            } else {
                "/estimate/lower"
            },
            *t_ns,
            json!({"x_m": estimate.x_m, "v_mps": estimate.v_mps, "a_mps2": estimate.a_mps2}),
        ),
        Record::Twin {
            t_ns,
            x_m,
            v_mps,
            a_mps2,
            pressure_pa,
            pressure_fed_v_mps,
        } => (
            "/twin",
            *t_ns,
            json!({"x_m": x_m, "v_mps": v_mps, "a_mps2": a_mps2, "pressure_pa": pressure_pa, "pressure_fed_v_mps": pressure_fed_v_mps}),
        ),
        Record::Tube {
            t_ns,
            v_mps,
            a_mps2,
            pressure_pa,
        } => (
            "/tube",
            *t_ns,
            json!({"v_lo_mps": v_mps[0], "v_hi_mps": v_mps[1], "a_lo_mps2": a_mps2[0], "a_hi_mps2": a_mps2[1], "p_lo_pa": pressure_pa[0], "p_hi_pa": pressure_pa[1]}),
        ),
        Record::Residuals { t_ns, residuals } => {
            ("/residuals", *t_ns, serde_json::to_value(residuals).expect("residuals"))
        }
        Record::Flag(f) => ("/flags", f.t_ns, serde_json::to_value(f).expect("flag")),
        Record::Event { t_ns, kind, detail } => ("/events", *t_ns, json!({"kind": kind, "detail": detail})),
        Record::Status {
            t_ns,
            verdict,
            flags,
            permit,
        } => (
            "/status",
            *t_ns,
            json!({"verdict": verdict, "verdict_code": verdict.wire_value(), "flags": flags, "permit": permit}),
        ),
        Record::Trial(t) => ("/trials", t.release_t_ns, serde_json::to_value(t).expect("trial")),
        Record::Tick(t_ns) => ("/bench/clock", *t_ns, json!({"t_ns": t_ns})),
        Record::UavMass { t_ns, kg } => ("/bench/uav_mass", *t_ns, json!({"uav_mass_kg": kg})),
        Record::Bus { t_ns, up, detail } => ("/bench/bus", *t_ns, json!({"t_ns": t_ns, "up": up, "detail": detail})),
        // Logged when it was known: when the launcher's loop ran again.
        Record::LauncherStall(s) => (
            "/launcher/stall",
            s.to_ns,
            json!({"start_ns": s.from_ns, "duration_ns": s.duration_ns(), "duration_ms": s.duration_ns() as f64 * 1e-6}),
        ),
        Record::Detectors { t_ns, trial, readings } => {
            // Each reading also as statistic/threshold, one scale for every detector's plot.
            let mut m = json!({"t_ns": t_ns, "trial": trial});
            let mut list = Vec::with_capacity(readings.len());
            for r in readings {
                let ratio = r.statistic / r.threshold;
                let mut v = serde_json::to_value(r).expect("reading");
                v["ratio"] = json!(ratio);
                // And flat, for a plot: `<detector>_<channel>` = statistic/threshold.
                if let (Some(d), Some(q)) = (v["detector"].as_str(), r.channel) {
                    m[format!("{d}_{}", q.name())] = json!(ratio);
                }
                list.push(v);
            }
            m["readings"] = serde_json::Value::Array(list);
            ("/bench/detectors", *t_ns, m)
        }
        Record::Latency(l) => ("/bench/latency", l.t_ns, serde_json::to_value(l).expect("latency")),
    }
}

/// The decoded signals of a raw data frame the DBC knows: `/can/<MESSAGE>`.
pub fn decoded(r: &Record, codec: &Codec, values: &mut Vec<f64>) -> Option<(String, u64, serde_json::Value)> {
    let Record::Raw(f) = r else { return None };
    if f.frame.kind != FrameKind::Data {
        return None;
    }
    let m = codec.decode_frame(&f.frame, values).ok()?;
    let signals: serde_json::Map<String, serde_json::Value> = m
        .signals
        .iter()
        .zip(values.iter())
        .filter(|(_, v)| !v.is_nan())
        .map(|(s, v)| (s.name.clone(), json!(v)))
        .collect();
    Some((format!("/can/{}", m.name), f.t_ns, serde_json::Value::Object(signals)))
}
