//! Decoded frames as text for people and as JSON lines for machines, fast (pure: bytes into a
//! buffer). Each value is printed to its signal's resolution — a field of 0.01 kg steps gives
//! `20.00`, not `20.000000000000004` — and, in text, by its value-table name (`State=armed`).
//!
//! Everything that does not change per frame (the JSON keys, the message prefix, the decimals)
//! is prepared once per message, so the output path costs about as much as the decoding: a
//! `serde_json::Value` per frame cost several times the codec itself.

use super::codec::{Codec, MessageLayout, RawKind, SignalLayout};
use std::collections::HashMap;
use std::io::Write;

/// How one signal's physical value is printed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Digits {
    /// A scaled integer: this many decimals, from its factor and offset.
    Fixed(usize),
    /// An IEEE float of 32 bits: the shortest text that reads back as the same f32.
    F32,
    /// An IEEE float of 64 bits: the shortest that reads back as the same f64.
    F64,
}

/// The decimals that show every step of `factor` (and `offset`): 0.01 → 2, 2 → 0, 1e-5 → 5.
fn decimals(factor: f64, offset: f64) -> usize {
    let of = |x: f64| {
        (0..=12)
            .find(|&d| {
                let s = x.abs() * 10f64.powi(d as i32);
                (s - s.round()).abs() <= 1e-6 * s.max(1.0)
            })
            .unwrap_or(12)
    };
    of(factor).max(if offset == 0.0 { 0 } else { of(offset) })
}

struct SignalText {
    json_key: Vec<u8>,
    text_key: Vec<u8>,
    digits: Digits,
    unit: Vec<u8>,
    values: Vec<(i64, String)>,
}

impl SignalText {
    fn new(s: &SignalLayout) -> Self {
        let digits = match s.kind {
            RawKind::Float32 if s.factor == 1.0 && s.offset == 0.0 => Digits::F32,
            RawKind::Float32 | RawKind::Float64 => Digits::F64,
            _ => Digits::Fixed(decimals(s.factor, s.offset)),
        };
        SignalText {
            json_key: format!("{}:", serde_json::Value::from(s.name.as_str())).into_bytes(),
            text_key: format!(" {}=", s.name).into_bytes(),
            digits,
            unit: s.unit.clone().into_bytes(),
            values: s.values.clone(),
        }
    }

    fn value(&self, out: &mut Vec<u8>, v: f64) {
        // `write!` into a Vec cannot fail.
        let _ = match self.digits {
            Digits::Fixed(d) => {
                fixed(out, v, d);
                Ok(())
            }
            Digits::F32 => write!(out, "{}", v as f32),
            Digits::F64 => write!(out, "{v}"),
        };
    }
}

struct MessageText {
    json_prefix: Vec<u8>,
    text_name: Vec<u8>,
    signals: Vec<SignalText>,
}

/// Prints decoded frames of one codec.
pub struct FrameText {
    /// By identifier and format ([`key`]): a standard and an extended message of one number
    /// differ.
    messages: HashMap<u32, MessageText>,
}

impl FrameText {
    pub fn new(codec: &Codec) -> Self {
        let messages = codec
            .messages()
            .iter()
            .map(|m| {
                let name = serde_json::Value::from(m.name.as_str());
                (
                    key(m),
                    MessageText {
                        json_prefix: format!(",\"id\":{},\"name\":{name},\"signals\":{{", m.id).into_bytes(),
                        text_name: format!(" {:<14}", m.name).into_bytes(),
                        signals: m.signals.iter().map(SignalText::new).collect(),
                    },
                )
            })
            .collect();
        FrameText { messages }
    }

    /// One JSON object and newline: `{"t":s,"id":n,"name":"M","signals":{"S":v,…}}`; signals
    /// not present (multiplexed out) are left out. `values` as [`Codec::decode_into`] gave them.
    pub fn json(&self, out: &mut Vec<u8>, t_ns: u64, m: &MessageLayout, values: &[f64]) {
        let Some(mt) = self.messages.get(&key(m)) else {
            return;
        };
        out.extend_from_slice(b"{\"t\":");
        seconds(out, t_ns);
        out.extend_from_slice(&mt.json_prefix);
        let mut first = true;
        for (s, &v) in mt.signals.iter().zip(values) {
            // Not present (multiplexed out), or a float that JSON cannot hold.
            if !v.is_finite() {
                continue;
            }
            if !first {
                out.push(b',');
            }
            first = false;
            out.extend_from_slice(&s.json_key);
            s.value(out, v);
        }
        out.extend_from_slice(b"}}\n");
    }

    /// [`FrameText::json`] of a frame, a CAN FD one marked as such: `"fd":true` with its bit
    /// rate switch and error state indicator (`"brs"`, `"esi"`) after the signals; a classic
    /// frame's line is as [`FrameText::json`] writes it.
    pub fn json_frame(&self, out: &mut Vec<u8>, t_ns: u64, frame: &super::Frame, m: &MessageLayout, values: &[f64]) {
        let start = out.len();
        self.json(out, t_ns, m, values);
        if !frame.fd || out.len() == start {
            return;
        }
        // In place of the closing `}\n`.
        out.truncate(out.len() - 2);
        let b = |v: bool| if v { "true" } else { "false" };
        out.extend_from_slice(format!(",\"fd\":true,\"brs\":{},\"esi\":{}}}\n", b(frame.brs), b(frame.esi)).as_bytes());
    }

    /// One line for people: time, message, then `Signal=value` with its unit, or the name the
    /// value table gives it (`State=armed`).
    pub fn text(&self, out: &mut Vec<u8>, t_ns: u64, m: &MessageLayout, values: &[f64]) {
        let Some(mt) = self.messages.get(&key(m)) else {
            return;
        };
        seconds(out, t_ns);
        out.extend_from_slice(&mt.text_name);
        for (s, &v) in mt.signals.iter().zip(values) {
            if v.is_nan() {
                continue;
            }
            out.extend_from_slice(&s.text_key);
            match s.values.iter().find(|(raw, _)| *raw as f64 == v) {
                Some((_, name)) => out.extend_from_slice(name.as_bytes()),
                None => {
                    s.value(out, v);
                    out.extend_from_slice(&s.unit);
                }
            }
        }
        out.push(b'\n');
    }
}

/// One number per message, as the codec numbers them (bit 31 for extended): hashing one u32
/// costs less than a pair, and this runs per printed frame.
fn key(m: &MessageLayout) -> u32 {
    m.id | (m.extended as u32) << 31
}

/// Seconds with microseconds, as candump writes them.
fn seconds(out: &mut Vec<u8>, t_ns: u64) {
    let mut b = itoa::Buffer::new();
    out.extend_from_slice(b.format(t_ns / 1_000_000_000).as_bytes());
    out.push(b'.');
    pad(out, b.format(t_ns % 1_000_000_000 / 1_000), 6);
}

/// `v` with `d` decimals. Through an integer where it fits (the common case, several times
/// faster than `{:.*}`); no "-0.00" for a value that rounds to zero.
fn fixed(out: &mut Vec<u8>, v: f64, d: usize) {
    let scale = 10f64.powi(d as i32);
    let scaled = (v * scale).round();
    if scaled.abs() >= 1e15 || d > 15 {
        let r = scaled / scale;
        let _ = write!(out, "{:.*}", d, if r == 0.0 { 0.0 } else { r });
        return;
    }
    let n = scaled as i64;
    if n < 0 {
        out.push(b'-');
    }
    let (n, unit) = (n.unsigned_abs(), 10u64.pow(d as u32));
    let mut b = itoa::Buffer::new();
    out.extend_from_slice(b.format(n / unit).as_bytes());
    if d > 0 {
        out.push(b'.');
        pad(out, b.format(n % unit), d);
    }
}

/// `digits` left-padded with zeros to `width`.
fn pad(out: &mut Vec<u8>, digits: &str, width: usize) {
    out.extend(std::iter::repeat_n(b'0', width.saturating_sub(digits.len())));
    out.extend_from_slice(digits.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn fixed_decimals_match_the_standard_formatting() {
        for (v, d) in [
            (0.0, 2),
            (-0.004, 2),
            (-0.006, 2),
            (1.5, 0),
            (-12.345, 3),
            (3.0292, 4),
            (1e-5, 5),
            (123456.0, 0),
        ] {
            let mut out = Vec::new();
            fixed(&mut out, v, d);
            let r = (v * 10f64.powi(d as i32)).round() / 10f64.powi(d as i32);
            assert_eq!(
                String::from_utf8(out).unwrap(),
                format!("{:.*}", d, if r == 0.0 { 0.0 } else { r }),
                "{v} {d}"
            );
        }
    }

    #[test]
    fn decimals_follow_the_resolution() {
        assert_eq!(decimals(0.01, 0.0), 2);
        assert_eq!(decimals(2.0, 0.0), 0);
        assert_eq!(decimals(1e-5, 0.0), 5);
        assert_eq!(decimals(1.0, -40.0), 0);
        assert_eq!(decimals(0.1, 0.05), 2);
        assert_eq!(decimals(0.0001, 0.0), 4);
    }

    #[test]
    fn values_print_to_their_resolution_and_names() {
        let codec = crate::protocol::codec();
        let t = FrameText::new(codec);
        let state = codec.message(0x100).unwrap();
        let mut out = Vec::new();
        t.text(&mut out, 1_500_000_000, state, &[2.0, 1.0, 0.0, 7.0]);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "1.500000 LAUNCHER_STATE State=armed SafetyPin=inserted UavReleased=attached Counter=7\n"
        );
        let cmd = codec.message(0x0F0).unwrap();
        let mut out = Vec::new();
        t.json(&mut out, 2_000_001_000, cmd, &[1.0, 531_000.0, 20.000000000000004]);
        let line = String::from_utf8(out).unwrap();
        assert_eq!(
            line,
            "{\"t\":2.000001,\"id\":240,\"name\":\"FIRE_COMMAND\",\"signals\":{\"Command\":1,\"TargetPressure\":531000,\"PayloadMass\":20.00}}\n"
        );
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["signals"]["PayloadMass"], 20.0);
        let enc = codec.message(0x110).unwrap();
        let mut out = Vec::new();
        t.text(&mut out, 0, enc, &[-0.000001, 3.0]);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "0.000000 UPPER_ENCODER  Position=0.00000m Counter=3\n"
        );
    }

    #[test]
    fn fd_messages_and_extended_twins_print_by_their_own_layout() {
        let dbc = "VERSION \"\"\nBO_ 2147483904 EXT_FD: 64 X\n SG_ Far : 496|16@1+ (0.1,0) [0|0] \"bar\" Y\nBO_ 256 STD: 8 X\n SG_ Near : 0|8@1+ (1,0) [0|0] \"\" Y\n";
        let codec = Codec::from_dbc("fd.dbc", dbc).unwrap();
        let t = FrameText::new(&codec);
        let mut data = [0u8; 64];
        data[62..].copy_from_slice(&1234u16.to_le_bytes());
        let f = crate::can::Frame::new_data(0x100, true, true, &data).unwrap();
        let mut values = Vec::new();
        let m = codec.decode_frame(&f, &mut values).unwrap();
        let mut out = Vec::new();
        t.text(&mut out, 1_000_000, m, &values);
        t.json(&mut out, 1_000_000, m, &values);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "0.001000 EXT_FD         Far=123.4bar\n{\"t\":0.001000,\"id\":256,\"name\":\"EXT_FD\",\"signals\":{\"Far\":123.4}}\n"
        );
        let std = crate::can::Frame::data(0x100, &[7; 8]).unwrap();
        let m = codec.decode_frame(&std, &mut values).unwrap();
        let mut out = Vec::new();
        t.text(&mut out, 0, m, &values);
        assert_eq!(String::from_utf8(out).unwrap(), "0.000000 STD            Near=7\n");
        // decode --json marks an FD frame; a classic one's line is unchanged.
        let mut fd = f;
        fd.brs = true;
        let m = codec.decode_frame(&fd, &mut values).unwrap();
        let mut out = Vec::new();
        t.json_frame(&mut out, 1_000_000, &fd, m, &values);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "{\"t\":0.001000,\"id\":256,\"name\":\"EXT_FD\",\"signals\":{\"Far\":123.4},\"fd\":true,\"brs\":true,\"esi\":false}\n"
        );
        let m = codec.decode_frame(&std, &mut values).unwrap();
        let mut out = Vec::new();
        t.json_frame(&mut out, 0, &std, m, &values);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "{\"t\":0.000000,\"id\":256,\"name\":\"STD\",\"signals\":{\"Near\":7}}\n"
        );
    }

    proptest! {
        #[test]
        fn fixed_decimals_are_the_rounded_value(v in -1e12f64..1e12, d in 0usize..7) {
            let mut out = Vec::new();
            fixed(&mut out, v, d);
            let text = String::from_utf8(out).unwrap();
            let back: f64 = text.parse().unwrap();
            prop_assert!((back - v).abs() <= 0.5 * 10f64.powi(-(d as i32)) + 1e-9 * v.abs(), "{} -> {}", v, text);
            prop_assert_eq!(text.split('.').nth(1).map_or(0, str::len), d);
        }

        /// Whatever the frame, the JSON line parses and gives back each decoded value to the
        /// signal's resolution.
        #[test]
        fn json_lines_parse_and_keep_the_values(data in proptest::array::uniform8(any::<u8>()), t_ns in 0u64..u64::MAX / 2) {
            let codec = crate::protocol::codec();
            let text = FrameText::new(codec);
            let mut values = Vec::new();
            for m in codec.messages() {
                let m = codec.decode_into(m.id, &data[..m.len as usize], &mut values).unwrap();
                let mut out = Vec::new();
                text.json(&mut out, t_ns, m, &values);
                let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
                prop_assert_eq!(v["id"].as_u64(), Some(m.id as u64));
                for (s, &x) in m.signals.iter().zip(&values).filter(|(_, x)| x.is_finite()) {
                    let got = v["signals"][&s.name].as_f64().unwrap();
                    let tol = if s.kind == RawKind::Float32 || s.kind == RawKind::Float64 {
                        // The shortest text reads back as the same float: half an ulp, which
                        // for a subnormal f32 is absolute, not relative.
                        x.abs() * 1e-6 + 1e-44
                    } else {
                        s.factor.abs() * 0.5 + 1e-9 * x.abs()
                    };
                    prop_assert!((got - x).abs() <= tol, "{}: {} vs {}", s.name, got, x);
                }
            }
        }
    }
}
