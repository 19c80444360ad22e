//! The codec against golden vectors made by cantools (scripts/make-golden.py), and property
//! tests: encode → decode round trips over random layouts and values.

use launchbench::can::codec::{BitField, MessageLayout, RawKind, SignalLayout};
use proptest::prelude::*;

/// A signal's bits.
fn field(start_bit: u32, size: u32, big_endian: bool, kind: RawKind) -> BitField {
    BitField {
        start_bit,
        size,
        big_endian,
        kind,
    }
}

#[test]
fn launcher_frames_match_cantools() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/launcher_golden.json"
    ))
    .unwrap();
    let golden: serde_json::Value = serde_json::from_str(&text).unwrap();
    let codec = launchbench::protocol::codec().clone();
    let vectors = golden["vectors"].as_array().unwrap();
    assert!(vectors.len() >= 50);
    let mut out = Vec::new();
    for v in vectors {
        let id = v["id"].as_u64().unwrap() as u32;
        let hex = v["data"].as_str().unwrap();
        let data: Vec<u8> = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
            .collect();
        let m = codec.decode_into(id, &data, &mut out).unwrap();
        assert_eq!(m.name, v["name"].as_str().unwrap());
        let mut values = Vec::new();
        for (s, got) in m.signals.iter().zip(&out) {
            let want = v["signals"][&s.name].as_f64().unwrap();
            let tol = 1e-9 * want.abs().max(1.0);
            assert!(
                (got - want).abs() <= tol,
                "{}.{}: {got} vs cantools {want} ({hex})",
                m.name,
                s.name
            );
            values.push(want);
        }
        assert_eq!(
            m.encode(&values)[..data.len()],
            data[..],
            "{}: encode of cantools' values",
            m.name
        );
    }
}

/// A random signal that fits a 64-bit frame, with a value in its raw range.
fn signal() -> impl Strategy<Value = (SignalLayout, i64)> {
    (
        1u32..=64,
        any::<bool>(),
        0u32..64,
        prop_oneof![Just(RawKind::Unsigned), Just(RawKind::Signed)],
        any::<u64>(),
    )
        .prop_filter_map("fits", |(size, big, start, kind, seed)| {
            let s = SignalLayout::new("S", field(start, size, big, kind), 1.0, 0.0, 8).ok()?;
            let raw = match kind {
                RawKind::Signed if size == 64 => seed as i64,
                RawKind::Signed => ((seed << (64 - size)) as i64) >> (64 - size),
                _ if size == 64 => (seed >> 11) as i64, // keep within f64's exact integers
                _ => (seed & ((1u64 << size) - 1)) as i64,
            };
            let raw = if size > 53 { raw >> (size - 53) } else { raw };
            Some((s, raw))
        })
}

proptest! {
    #[test]
    fn integer_round_trip(( s, raw) in signal(), factor in prop_oneof![Just(1.0), Just(0.5), Just(1e-5), Just(2.0)], offset in -100.0f64..100.0) {
        // Physical values are f64: with a factor or an offset, raw values beyond about 2^40
        // cannot come back exactly, so wide signals are tested with their top 40 bits there.
        let raw = if s.size > 40 && (factor != 1.0 || offset != 0.0) { raw >> (s.size - 40) } else { raw };
        let s = SignalLayout::new("S", s.field(), factor, offset, 8).unwrap();
        let m = MessageLayout::new(1, "M", 8, vec![s]).unwrap();
        let physical = raw as f64 * factor + offset;
        let mut out = [0.0];
        m.decode_into(&m.encode(&[physical]), &mut out).unwrap();
        let decoded_raw = ((out[0] - offset) / factor).round();
        prop_assert_eq!(decoded_raw, raw as f64);
    }

    #[test]
    fn float_round_trip(v in any::<f32>().prop_filter("finite", |v| v.is_finite()), start in 0u32..=32, big in any::<bool>(), d in any::<f64>().prop_filter("finite", |v| v.is_finite())) {
        let start = if big { [7u32, 15, 23, 31, 39][start as usize % 5] } else { start };
        let s = SignalLayout::new("F", field(start, 32, big, RawKind::Float32), 1.0, 0.0, 8).unwrap();
        let m = MessageLayout::new(1, "M", 8, vec![s]).unwrap();
        let mut out = [0.0];
        m.decode_into(&m.encode(&[v as f64]), &mut out).unwrap();
        prop_assert_eq!(out[0], v as f64);
        let s = SignalLayout::new("D", field(if big { 7 } else { 0 }, 64, big, RawKind::Float64), 1.0, 0.0, 8).unwrap();
        let m = MessageLayout::new(1, "M", 8, vec![s]).unwrap();
        m.decode_into(&m.encode(&[d]), &mut out).unwrap();
        prop_assert_eq!(out[0], d);
    }

    #[test]
    fn two_signals_do_not_disturb_each_other(a in signal(), b in signal()) {
        let ((sa, ra), (mut sb, rb)) = (a, b);
        sb.name = "T".into();
        let Ok(m) = MessageLayout::new(1, "M", 8, vec![sa, sb]) else { return Ok(()) }; // overlapping: refused
        let mut out = [0.0; 2];
        m.decode_into(&m.encode(&[ra as f64, rb as f64]), &mut out).unwrap();
        prop_assert_eq!(out, [ra as f64, rb as f64]);
    }

    #[test]
    fn random_bytes_never_panic(id in prop_oneof![Just(0x100u32), Just(0x101), Just(0x102), Just(0x110), Just(0x200), Just(0x201), Just(0x555)], data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let codec = launchbench::protocol::codec().clone();
        let mut out = Vec::new();
        let _ = codec.decode_into(id, &data, &mut out);
    }

    /// A signal of a CAN FD frame, k bytes in, reads as the same signal of a classic frame of
    /// those 8 bytes, whatever the rest of the frame holds; and encodes back into them.
    #[test]
    fn fd_signals_read_as_classic_ones_shifted((s, _) in signal(), k in 0u32..=56, window in proptest::array::uniform8(any::<u8>()),
                                               rest in proptest::collection::vec(any::<u8>(), 64)) {
        let classic = MessageLayout::new(1, "M", 8, vec![s.clone()]).unwrap();
        let Ok(wide) = SignalLayout::new("S", BitField { start_bit: s.start_bit + 8 * k, ..s.field() }, 1.0, 0.0, 64) else {
            // Only a field of over 57 bits off a byte boundary spans 9 bytes.
            prop_assert!(s.size > 57);
            return Ok(());
        };
        let fd = MessageLayout::new(1, "M", 64, vec![wide]).unwrap();
        prop_assert!(fd.fd);
        let mut data = rest.clone();
        data[k as usize..k as usize + 8].copy_from_slice(&window);
        let (mut a, mut b) = ([0.0], [0.0]);
        classic.decode_into(&window, &mut a).unwrap();
        fd.decode_into(&data, &mut b).unwrap();
        prop_assert_eq!(a[0].to_bits(), b[0].to_bits());
        let mut enc = [0u8; 64];
        fd.encode_into(&b, &mut enc);
        let mut back = [0.0];
        fd.decode_into(&enc, &mut back).unwrap();
        prop_assert_eq!(back[0].to_bits(), b[0].to_bits());
        let f = fd.encode_frame(&b).unwrap();
        prop_assert!(f.fd && f.payload() == enc);
    }

    /// Two signals anywhere in a 64-byte frame: refused if they overlap, else both come back.
    #[test]
    fn two_fd_signals_do_not_disturb_each_other(a in signal(), b in signal(), ka in 0u32..=56, kb in 0u32..=56) {
        let ((sa, ra), (sb, rb)) = (a, b);
        let place = |s: &SignalLayout, k: u32, name: &str| SignalLayout::new(name, BitField { start_bit: s.start_bit + 8 * k, ..s.field() }, 1.0, 0.0, 64).ok();
        let (Some(sa), Some(sb)) = (place(&sa, ka, "S"), place(&sb, kb, "T")) else { return Ok(()) };
        let Ok(m) = MessageLayout::new(1, "M", 64, vec![sa, sb]) else { return Ok(()) };
        let mut data = [0u8; 64];
        m.encode_into(&[ra as f64, rb as f64], &mut data);
        let mut out = [0.0; 2];
        m.decode_into(&data, &mut out).unwrap();
        prop_assert_eq!(out, [ra as f64, rb as f64]);
    }

    #[test]
    fn random_fd_bytes_never_panic(len in 0usize..=64, data in proptest::collection::vec(any::<u8>(), 64), msg_len in prop_oneof![Just(12u8), Just(32), Just(64)]) {
        let s = SignalLayout::new("S", field((msg_len as u32 - 1) * 8, 8, false, RawKind::Unsigned), 1.0, 0.0, msg_len as u32).unwrap();
        let m = MessageLayout::new(0x18DA_F110, "M", msg_len, vec![s]).unwrap();
        let mut out = [0.0];
        let r = m.decode_into(&data[..len], &mut out);
        prop_assert_eq!(r.is_ok(), len == msg_len as usize);
    }
}
