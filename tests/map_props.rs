//! Property tests of the signal map: any map over any DBC round-trips a quantity from the
//! launcher's side (SI → the signal's unit → bits) to the bench's (bits → SI) within the
//! signal's resolution; and any map a user might write, over any DBC, either validates or is
//! refused with a named field at a line of the config file.

use launchbench::can::Codec;
use launchbench::config::{self, ConfigError, Location};
use launchbench::protocol::map::{BusMap, MapSpec, Outputs, Role, SignalSpec};
use proptest::prelude::*;

/// A one-message DBC: the signal under test (byte-aligned, either byte order, signed or not),
/// a counter byte, an 8-byte frame. Returns the text.
fn dbc(size_bytes: u32, motorola: bool, signed: bool, factor: f64, offset: f64, unit: &str, extended: bool) -> String {
    let size = size_bytes * 8;
    let start = if motorola { 7 } else { 0 };
    let order = if motorola { 0 } else { 1 };
    let sign = if signed { '-' } else { '+' };
    let id: u32 = if extended { 0x18DA_F110 | 0x8000_0000 } else { 0x321 };
    format!(
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A B\nBO_ {id} SENSOR: 8 A\n SG_ Value : {start}|{size}@{order}{sign} ({factor},{offset}) [0|0] \"{unit}\" B\n SG_ Seq : 40|8@1+ (1,0) [0|255] \"\" B\n SG_ Spare : 48|8@1+ (1,0) [0|255] \"\" B\n SG_ Spare2 : 56|8@1+ (1,0) [0|255] \"\" B\nBO_ 1 STATE: 1 A\n SG_ Mode : 0|3@1+ (1,0) [0|7] \"\" B\nVAL_ 1 Mode 0 \"safe\" 1 \"go\" ;\n"
    )
}

fn unit_of(role: Role) -> &'static [&'static str] {
    match role {
        Role::Pressure | Role::AmbientPressure => &["Pa", "kPa", "MPa", "bar", "mbar", "psi"],
        Role::UpperPosition | Role::LowerPosition => &["m", "mm", "um"],
        _ => &["m/s^2", "g"],
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn a_quantity_round_trips_through_any_map(
        size_bytes in 2u32..=4,
        motorola in any::<bool>(),
        signed in any::<bool>(),
        factor_exp in -3i32..=1,
        offset_raw in -100i32..=100,
        role_i in 1usize..6,
        unit_i in 0usize..6,
        invert in any::<bool>(),
        zero in -50.0f64..50.0,
        extended in any::<bool>(),
        frac in 0.05f64..0.95,
    ) {
        let role = Role::ALL[role_i];
        let units = unit_of(role);
        let unit = units[unit_i % units.len()];
        let factor = 10f64.powi(factor_exp);
        let offset = offset_raw as f64 * factor;
        let text = dbc(size_bytes, motorola, signed, factor, offset, unit, extended);
        let codec = Codec::from_dbc("prop.dbc", &text).unwrap();
        let mut signals = vec![(role, SignalSpec {
            message: "SENSOR".into(),
            signal: "Value".into(),
            counter: Some("Seq".into()),
            invert,
            offset: zero,
            ..Default::default()
        })];
        // The two required roles, where the role under test is not one, on the spare bytes.
        for (r, spare) in [(Role::UpperPosition, "Spare"), (Role::Pressure, "Spare2")] {
            if r != role {
                signals.push((r, SignalSpec { message: "SENSOR".into(), signal: spare.into(), unit: Some(unit_of(r)[0].into()), ..Default::default() }));
            }
        }
        let map = BusMap::resolve(codec, "prop.dbc", &MapSpec { fd: false, signals, outputs: Outputs::default() }).unwrap();
        let b = map.binding(role).unwrap();
        let m = map.message_of(role).unwrap();
        // A physical value inside the field's range, as SI.
        let bits = size_bytes * 8;
        let (lo, hi) = if signed { (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1) } else { (0, (1i64 << bits) - 1) };
        let raw = lo as f64 + frac * (hi - lo) as f64;
        let physical = raw * factor + offset;
        let si = b.si(&{
            let mut v = vec![0.0; m.signals.len()];
            v[b.signal] = physical;
            v
        });
        // Launcher side: SI → physical → bits; bench side: bits → SI.
        let mut v = vec![f64::NAN; m.signals.len()];
        v[b.signal] = b.physical(si);
        v[b.counter.unwrap().signal] = 7.0;
        let frame = m.encode_frame(&v).unwrap();
        let mut out = Vec::new();
        let index = map.codec().decode_indexed(&frame, &mut out).unwrap();
        prop_assert_eq!(map.roles_in(index).any(|r| r == role), true);
        let back = b.si(&out);
        let resolution_si = factor * b.factor;
        prop_assert!((back - si).abs() <= resolution_si * 0.5 + si.abs() * 1e-12 + 1e-12,
            "{si} → {back} (resolution {resolution_si})");
        prop_assert_eq!(b.counter_value(&out), Some(7));
    }

    #[test]
    fn any_map_over_any_dbc_validates_or_names_its_field_and_line(
        picks in proptest::collection::vec((0usize..8, 0usize..5, 0usize..5, 0usize..9, any::<bool>()), 0..6),
        status in any::<bool>(),
        fd in any::<bool>(),
    ) {
        let roles = ["upper_position", "pressure", "lower_position", "ambient_pressure", "uav_acceleration", "launcher_state", "lower_positon", "upper_position"];
        let messages = ["SENSOR", "STATE", "SENSOR", "NOPE", "SENSOR"];
        let signals = ["Value", "Spare", "Mode", "Seq", "Missing"];
        let units = ["", "bar", "mm", "g", "degC", "psi", "um", "kPa", "m"];
        let mut toml = config::REFERENCE_TOML[..config::REFERENCE_TOML.find("\n[bus]").unwrap()].to_string();
        toml.push_str(&format!("\n[bus]\ndbc = \"prop.dbc\"\nfd = {fd}\n"));
        let mut seen = std::collections::HashSet::new();
        for (r, m, s, u, counter) in &picks {
            if !seen.insert(*r) {
                continue; // TOML itself refuses a table twice; that is toml's error, tested elsewhere
            }
            toml.push_str(&format!("\n[signals.{}]\nmessage = \"{}\"\nsignal = \"{}\"\n", roles[*r], messages[*m], signals[*s]));
            if !units[*u].is_empty() {
                toml.push_str(&format!("unit = \"{}\"\n", units[*u]));
            }
            if *counter {
                toml.push_str("counter = \"Seq\"\n");
            }
            if roles[*r] == "launcher_state" {
                toml.push_str("firing = [\"go\"]\nidle = [\"safe\"]\n");
            }
        }
        toml.push_str(&format!("\n[outputs]\nstatus = {status}\npermit = false\n"));
        let text = dbc(2, false, false, 0.01, 0.0, "bar", false);
        let loader = move |_: &str| -> Result<(String, String), String> { Ok(("prop.dbc".into(), text.clone())) };
        match config::parse_with("prop.toml", &toml, &[], Some(&loader)) {
            Ok(c) => {
                prop_assert!(c.bus.binding(Role::UpperPosition).is_some());
                prop_assert!(c.bus.binding(Role::Pressure).is_some());
            }
            Err(ConfigError::Invalid { location, field, message }) => {
                let top = field.split('.').next().unwrap_or("");
                prop_assert!(["signals", "bus", "outputs"].contains(&top), "{field}: {message}");
                prop_assert!(matches!(location, Location::Line { .. } | Location::File(_)), "{location}");
                if field.matches('.').count() >= 2 {
                    // A field inside a table is at a line of this file.
                    prop_assert!(matches!(&location, Location::Line { file, .. } if file == "prop.toml"), "{location} {field}");
                }
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
    }
}
