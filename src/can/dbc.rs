//! Loading a DBC: the text parsed by `can-dbc`, every message compiled into bit layouts
//! ([`Codec`]). Refusals name the file and, for syntax, the line and column; layouts that
//! overlap or leave the frame name the message and signals.

use super::codec::{BitField, Codec, LayoutError, MessageLayout, Mux, RawKind, SignalLayout};
use super::frame::is_fd_len;
#[cfg(test)]
use super::frame::Frame;
use can_dbc::{
    AttributeDefinition, AttributeValue, AttributeValueType, ByteOrder, Dbc, MultiplexIndicator,
    SignalExtendedValueType, ValueType,
};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DbcError {
    #[error("{path}: not a DBC: {why}")]
    NotADbc { path: String, why: &'static str },
    #[error("{path}: cannot parse the DBC: {message}")]
    Parse { path: String, message: String },
    #[error("message {message}: signals {a} and {b} overlap")]
    Overlap { message: String, a: String, b: String },
    #[error("message {message}: signal {signal}: {source}")]
    Layout {
        message: String,
        signal: String,
        source: LayoutError,
    },
    #[error("message {message}: signal {signal}: multiplexed on a switch the message does not have")]
    NoSwitch { message: String, signal: String },
    #[error("message {message}: length {len} bytes: CAN allows 0..=8, CAN FD also 12, 16, 20, 24, 32, 48, 64")]
    Length { message: String, len: u64 },
    #[error("message id 0x{id:X} is defined twice ({a}, {b})")]
    DuplicateId { id: u32, a: String, b: String },
    #[error("{path}:{line}: message {message}: id {raw}: {why}")]
    IdRange {
        path: String,
        line: usize,
        message: String,
        raw: u64,
        why: &'static str,
    },
    #[error("{path}: {what} {name} is defined twice")]
    DuplicateName { path: String, what: String, name: String },
    #[error("{path}: message {message}: signal {signal}: its {what} has a control character (`{shown}`): printed, it would drive the terminal")]
    ControlCharacter {
        path: String,
        message: String,
        signal: String,
        what: &'static str,
        shown: String,
    },
    #[error("{path}: message {message}: two multiplexer switches ({a}, {b}): a message has at most one")]
    TwoSwitches {
        path: String,
        message: String,
        a: String,
        b: String,
    },
}

/// A DBC syntax error as a person reads it: line, column, what was expected, the line's text.
fn parse_message(e: &can_dbc::DbcError) -> String {
    match e {
        can_dbc::DbcError::Pest(p) => {
            let (line, col) = match p.line_col {
                pest::error::LineColLocation::Pos(lc) => lc,
                pest::error::LineColLocation::Span(lc, _) => lc,
            };
            format!(
                "line {line}, column {col}: {} (`{}`)",
                p.variant.message(),
                crate::excerpt::excerpt(p.line().trim_end())
            )
        }
        other => other.to_string(),
    }
}

/// A message's `VFrameFormat` (Vector's attribute: `StandardCAN`, `ExtendedCAN`,
/// `StandardCAN_FD`, `ExtendedCAN_FD`, …): its own value or the default, an enum index read
/// through the attribute's definition, or the name itself.
fn frame_format(dbc: &Dbc, id: can_dbc::MessageId) -> Option<String> {
    const NAME: &str = "VFrameFormat";
    let value = dbc
        .attribute_values_message
        .iter()
        .find(|a| a.name == NAME && a.message_id == id)
        .map(|a| &a.value)
        .or_else(|| dbc.attribute_defaults.iter().find(|d| d.name == NAME).map(|d| &d.value))?;
    let names = dbc.attribute_definitions.iter().find_map(|d| match d {
        AttributeDefinition::Message(n, AttributeValueType::Enum(names)) if n == NAME => Some(names),
        _ => None,
    });
    let index = match value {
        AttributeValue::String(s) => return Some(s.clone()),
        AttributeValue::Uint(v) => usize::try_from(*v).ok()?,
        AttributeValue::Int(v) => usize::try_from(*v).ok()?,
        AttributeValue::Double(v) if *v >= 0.0 && v.fract() == 0.0 => *v as usize,
        AttributeValue::Double(_) => return None,
    };
    names?.get(index).cloned()
}

/// Why `text` does not start like a DBC, if it does not: its first word must be one of the
/// format's keywords (`VERSION`, `NS_`, `BU_`, `BO_`, …). Nothing of it is quoted, so a path
/// to another file does not print that file.
fn not_a_dbc(text: &str) -> Option<&'static str> {
    let Some(word) = text
        .split(|c: char| c.is_whitespace() || c == ':')
        .find(|w| !w.is_empty())
    else {
        return Some("the file is empty");
    };
    let keyword = word == "VERSION"
        || (word.len() > 1 && word.ends_with('_') && word.bytes().all(|b| b.is_ascii_uppercase() || b == b'_'));
    (!keyword).then_some("it does not start with VERSION or another DBC keyword")
}

/// The identifiers of the text's `BO_` lines as written, with their line numbers, by message
/// name: the parser masks an identifier to its format's width, which would make `BO_ 65808`
/// the standard 0x110, so the range is checked on the number itself.
fn written_ids(text: &str) -> Vec<(&str, u64, usize)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let Some(rest) = line.trim_start().strip_prefix("BO_") else {
            continue;
        };
        if !rest.starts_with(|c: char| c.is_whitespace()) {
            continue;
        }
        let mut words = rest.split_whitespace();
        let (Some(id), Some(name)) = (words.next(), words.next()) else {
            continue;
        };
        if let Ok(raw) = id.parse::<u64>() {
            let name = name.split(':').next().unwrap_or(name);
            out.push((name, raw, i + 1));
        }
    }
    out
}

/// Why a `BO_` identifier is out of range for its format: standard up to 0x7FF, extended (bit
/// 31 set) up to 29 bits.
fn id_out_of_range(raw: u64) -> Option<&'static str> {
    const EXTENDED: u64 = 1 << 31;
    if raw & EXTENDED != 0 {
        (raw & !EXTENDED > 0x1FFF_FFFF)
            .then_some("an extended id (bit 31 set) has 29 bits: at most 0x9FFFFFFF as written")
    } else {
        (raw > 0x7FF).then_some("a standard id is at most 0x7FF (2047); an extended one is written with bit 31 set")
    }
}

/// The pseudo-message Vector's tools hold signals of no message in (id 0xC0000000): not a frame.
const INDEPENDENT_SIGNALS: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// Definitions that would load but be misread: ids out of their format's range, names defined
/// twice, two multiplexer switches in one message.
fn check_definitions(path: &str, text: &str, dbc: &Dbc) -> Result<(), DbcError> {
    for (name, raw, line) in written_ids(text) {
        if name == INDEPENDENT_SIGNALS {
            continue;
        }
        if let Some(why) = id_out_of_range(raw) {
            return Err(DbcError::IdRange {
                path: path.to_string(),
                line,
                message: name.to_string(),
                raw,
                why,
            });
        }
    }
    let twice = |what: String, name: &str| DbcError::DuplicateName {
        path: path.to_string(),
        what,
        name: name.to_string(),
    };
    let mut seen = std::collections::HashSet::new();
    for m in &dbc.messages {
        if !seen.insert(m.name.as_str()) {
            return Err(twice("message".into(), &m.name));
        }
        let mut signals = std::collections::HashSet::new();
        for sg in &m.signals {
            if !signals.insert(sg.name.as_str()) {
                return Err(twice(format!("message {}: signal", m.name), &sg.name));
            }
        }
        // Units and value names are printed by `decode` and the reports.
        for sg in &m.signals {
            let names = dbc
                .value_descriptions_for_signal(m.id, &sg.name)
                .into_iter()
                .flatten()
                .map(|v| ("value name", v.description.as_str()));
            for (what, text) in std::iter::once(("unit", sg.unit.as_str())).chain(names) {
                if text.chars().any(char::is_control) {
                    return Err(DbcError::ControlCharacter {
                        path: path.to_string(),
                        message: m.name.clone(),
                        signal: sg.name.clone(),
                        what,
                        shown: crate::excerpt::excerpt(text),
                    });
                }
            }
        }
        let mut switches = m.signals.iter().filter(|sg| {
            matches!(
                sg.multiplexer_indicator,
                MultiplexIndicator::Multiplexor | MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
            )
        });
        if let (Some(a), Some(b)) = (switches.next(), switches.next()) {
            return Err(DbcError::TwoSwitches {
                path: path.to_string(),
                message: m.name.clone(),
                a: a.name.clone(),
                b: b.name.clone(),
            });
        }
    }
    Ok(())
}

impl Codec {
    /// Parses and compiles DBC text; `path` names it in errors.
    pub fn from_dbc(path: &str, text: &str) -> Result<Self, DbcError> {
        if let Some(why) = not_a_dbc(text) {
            return Err(DbcError::NotADbc {
                path: path.to_string(),
                why,
            });
        }
        let dbc = Dbc::try_from(text).map_err(|e| DbcError::Parse {
            path: path.to_string(),
            message: parse_message(&e),
        })?;
        check_definitions(path, text, &dbc)?;
        let cycle = |id: can_dbc::MessageId| {
            dbc.attribute_values_message
                .iter()
                .find(|a| a.name == "GenMsgCycleTime" && a.message_id == id)
                .and_then(|a| match &a.value {
                    can_dbc::AttributeValue::Uint(v) => Some(*v as u32),
                    can_dbc::AttributeValue::Int(v) => u32::try_from(*v).ok(),
                    can_dbc::AttributeValue::Double(v) => Some(*v as u32),
                    _ => None,
                })
        };
        let fd_format = |id: can_dbc::MessageId| frame_format(&dbc, id).is_some_and(|f| f.ends_with("CAN_FD"));
        let mut messages = Vec::new();
        for m in &dbc.messages {
            if !is_fd_len(usize::try_from(m.size).unwrap_or(usize::MAX)) {
                return Err(DbcError::Length {
                    message: m.name.clone(),
                    len: m.size,
                });
            }
            let mut signals = Vec::new();
            for s in &m.signals {
                let ext = dbc.extended_value_type_for_signal(m.id, &s.name);
                let kind = match (ext, s.value_type) {
                    (Some(SignalExtendedValueType::IEEEfloat32Bit), _) => RawKind::Float32,
                    (Some(SignalExtendedValueType::IEEEdouble64bit), _) => RawKind::Float64,
                    (_, ValueType::Signed) => RawKind::Signed,
                    (_, ValueType::Unsigned) => RawKind::Unsigned,
                };
                let field = BitField {
                    start_bit: s.start_bit as u32,
                    size: s.size as u32,
                    big_endian: s.byte_order == ByteOrder::BigEndian,
                    kind,
                };
                let mut layout =
                    SignalLayout::new(&s.name, field, s.factor, s.offset, m.size as u32).map_err(|source| {
                        DbcError::Layout {
                            message: m.name.clone(),
                            signal: s.name.clone(),
                            source,
                        }
                    })?;
                layout.unit = s.unit.clone();
                layout.mux = match s.multiplexer_indicator {
                    MultiplexIndicator::Plain => Mux::Plain,
                    MultiplexIndicator::Multiplexor => Mux::Switch,
                    MultiplexIndicator::MultiplexedSignal(v)
                    | MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => Mux::When(v),
                };
                if let Some(vals) = dbc.value_descriptions_for_signal(m.id, &s.name) {
                    layout.values = vals.iter().map(|v| (v.id, v.description.clone())).collect();
                }
                signals.push(layout);
            }
            let has_switch = signals.iter().any(|s| s.mux == Mux::Switch);
            if let Some(s) = signals.iter().find(|s| matches!(s.mux, Mux::When(_)) && !has_switch) {
                return Err(DbcError::NoSwitch {
                    message: m.name.clone(),
                    signal: s.name.clone(),
                });
            }
            let (id, extended) = match m.id {
                can_dbc::MessageId::Standard(id) => (id as u32, false),
                can_dbc::MessageId::Extended(id) => (id, true),
            };
            let mut layout = MessageLayout::new(id, &m.name, m.size as u8, signals)?;
            layout.extended = extended;
            layout.fd = m.size > 8 || fd_format(m.id);
            layout.sender = m.transmitter.clone().unwrap_or_default();
            layout.cycle_time_ms = cycle(m.id);
            messages.push(layout);
        }
        Self::from_messages(messages)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\n";
    const FORMAT: &str = "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";\nBA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";\n";

    #[test]
    fn fd_messages_load_by_length_and_frame_format() {
        let text = format!(
            "{HEADER}BO_ 2147484000 LONG: 64 A\n SG_ Tail : 504|8@1+ (1,0) [0|0] \"\" A\n SG_ Moto : 487|16@0+ (0.5,0) [0|0] \"\" A\n\n\
             BO_ 291 SHORT_FD: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n\n\
             BO_ 292 CLASSIC: 8 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" A\n\n\
             {FORMAT}BA_ \"VFrameFormat\" BO_ 291 14;\nBA_ \"VFrameFormat\" BO_ 2147484000 15;\n"
        );
        let c = Codec::from_dbc("fd.dbc", &text).unwrap();
        let long = c.message_by_name("LONG").unwrap();
        assert!(long.fd && long.extended && long.len == 64);
        assert!(c.message_by_name("SHORT_FD").unwrap().fd, "VFrameFormat StandardCAN_FD");
        assert!(!c.message_by_name("CLASSIC").unwrap().fd, "the default, StandardCAN");
        // Bytes 60..62 big-endian (Motorola MSB at bit 487 = byte 60, bit 7), byte 63 Intel.
        let mut data = [0u8; 64];
        data[60] = 0x12;
        data[61] = 0x34;
        data[63] = 0xAB;
        let mut out = vec![0.0; 2];
        long.decode_into(&data, &mut out).unwrap();
        assert_eq!(out, vec![171.0, 0x1234 as f64 * 0.5]);
        let f = long.encode_frame(&out).unwrap();
        assert!(f.fd && f.extended && f.payload() == data);
        let mut values = Vec::new();
        assert_eq!(c.decode_frame(&f, &mut values).unwrap().name, "LONG");
        // A wrong length is an error value.
        let short = Frame::new_data(f.id, true, true, &data[..48]).unwrap();
        assert!(matches!(
            c.decode_frame(&short, &mut values),
            Err(crate::can::DecodeError::WrongLength {
                expected: 64,
                got: 48,
                ..
            })
        ));
    }

    #[test]
    fn lengths_fd_does_not_have_are_refused() {
        let text = format!("{HEADER}BO_ 16 M: 10 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n\n");
        assert_eq!(
            Codec::from_dbc("x.dbc", &text).unwrap_err().to_string(),
            "message M: length 10 bytes: CAN allows 0..=8, CAN FD also 12, 16, 20, 24, 32, 48, 64"
        );
        let text = format!("{HEADER}BO_ 16 M: 12 A\n SG_ X : 90|8@1+ (1,0) [0|0] \"\" A\n\n");
        assert_eq!(
            Codec::from_dbc("x.dbc", &text).unwrap_err().to_string(),
            "message M: signal X: bits outside the 96-bit frame"
        );
        for sg in ["4|64@1+", "3|64@0+", "7|58@1-"] {
            let text = format!("{HEADER}BO_ 16 M: 16 A\n SG_ X : {sg} (1,0) [0|0] \"\" A\n\n");
            let e = Codec::from_dbc("x.dbc", &text).unwrap_err();
            assert!(
                matches!(
                    &e,
                    DbcError::Layout {
                        source: LayoutError::SpansNineBytes,
                        ..
                    }
                ),
                "{sg}: {e}"
            );
        }
    }

    #[test]
    fn what_does_not_start_like_a_dbc_is_named_not_quoted() {
        for (text, why) in [
            ("", "the file is empty"),
            ("  \n\t", "the file is empty"),
            ("root:$6$SECRET:19000::\n", "it does not start with VERSION"),
            ("SECRET_TOKEN=abc\n", "it does not start with VERSION"),
            ("\u{1b}[2J", "it does not start with VERSION"),
        ] {
            let e = Codec::from_dbc("x.dbc", text).unwrap_err().to_string();
            assert!(e.starts_with("x.dbc: not a DBC: ") && e.contains(why), "{text:?}: {e}");
            assert!(!e.contains("SECRET") && !e.contains('\u{1b}'), "{e}");
        }
        // A syntax error further in quotes its line, escaped and cut short.
        let text = format!(
            "{HEADER}BO_ 16 M: 8 A\n SG_ \u{1b}{} : 0|8@1+ (1,0) [0|0] \"\" A\n",
            "x".repeat(500)
        );
        let e = Codec::from_dbc("x.dbc", &text).unwrap_err().to_string();
        assert!(
            e.contains("line 10, column 6") && !e.contains('\u{1b}') && e.len() < 300,
            "{e}"
        );
        assert_eq!(not_a_dbc("NS_ :\n"), None);
        assert_eq!(not_a_dbc("\nBO_ 1 X: 8 A"), None);
        assert!(Codec::from_dbc("x.dbc", HEADER).is_ok());
    }

    #[test]
    fn ids_out_of_their_formats_range_names_twice_and_two_switches_are_refused() {
        let one = |id: &str| format!("{HEADER}BO_ {id} M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n\n");
        // 65808 = 0x10110: masked to 16 bits it would be the standard 0x110.
        for (id, why) in [
            ("65808", "a standard id is at most 0x7FF"),
            ("2048", "a standard id is at most 0x7FF"),
            ("3221225472", "an extended id (bit 31 set) has 29 bits"),
            ("4294967295", "an extended id (bit 31 set) has 29 bits"),
        ] {
            let e = Codec::from_dbc("x.dbc", &one(id)).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("x.dbc:9: message M: id {id}: ")) && e.contains(why),
                "{id}: {e}"
            );
        }
        for id in ["2047", "0", "2147483648", "2684354559"] {
            Codec::from_dbc("x.dbc", &one(id)).unwrap_or_else(|e| panic!("{id}: {e}"));
        }
        let twice = format!(
            "{HEADER}BO_ 16 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n\nBO_ 17 M: 8 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" A\n\n"
        );
        assert_eq!(
            Codec::from_dbc("x.dbc", &twice).unwrap_err().to_string(),
            "x.dbc: message M is defined twice"
        );
        let twice = format!(
            "{HEADER}BO_ 16 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ X : 8|8@1+ (1,0) [0|0] \"\" A\n\n"
        );
        assert_eq!(
            Codec::from_dbc("x.dbc", &twice).unwrap_err().to_string(),
            "x.dbc: message M: signal X is defined twice"
        );
        let switches = format!(
            "{HEADER}BO_ 16 M: 8 A\n SG_ S1 M : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ S2 M : 8|8@1+ (1,0) [0|0] \"\" A\n SG_ V m1 : 16|8@1+ (1,0) [0|0] \"\" A\n\n"
        );
        assert_eq!(
            Codec::from_dbc("x.dbc", &switches).unwrap_err().to_string(),
            "x.dbc: message M: two multiplexer switches (S1, S2): a message has at most one"
        );
    }

    #[test]
    fn control_characters_in_units_and_value_names_are_refused_escaped() {
        for (unit, val) in [("m\u{1b}[2J", "ok"), ("m", "armed\u{7}")] {
            let text =
                format!("{HEADER}BO_ 16 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"{unit}\" A\n\nVAL_ 16 X 1 \"{val}\" ;\n");
            let e = Codec::from_dbc("x.dbc", &text).unwrap_err().to_string();
            assert!(e.starts_with("x.dbc: message M: signal X: its "), "{e}");
            assert!(
                e.contains("has a control character") && !e.chars().any(char::is_control),
                "{e}"
            );
        }
    }

    #[test]
    fn signals_overlapping_beyond_byte_8_are_refused() {
        let text = format!(
            "{HEADER}BO_ 16 M: 32 A\n SG_ One : 200|12@1+ (1,0) [0|0] \"\" A\n SG_ Two : 208|8@1+ (1,0) [0|0] \"\" A\n\n"
        );
        assert_eq!(
            Codec::from_dbc("x.dbc", &text).unwrap_err().to_string(),
            "message M: signals One and Two overlap"
        );
    }
}
