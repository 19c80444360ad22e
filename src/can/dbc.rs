//! Loading a DBC: the text parsed by `can-dbc`, every message compiled into bit layouts
//! ([`Codec`]). Refusals name the file and, for syntax, the line and column; layouts that
//! overlap or leave the frame name the message and signals.

use super::codec::{Codec, LayoutError, MessageLayout, Mux, RawKind, SignalLayout};
use can_dbc::{ByteOrder, Dbc, MultiplexIndicator, SignalExtendedValueType, ValueType};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DbcError {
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
    #[error("message {message}: length {len} bytes: classic CAN allows 0..=8")]
    Length { message: String, len: u64 },
    #[error("message id 0x{id:X} is defined twice ({a}, {b})")]
    DuplicateId { id: u32, a: String, b: String },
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
                p.line().trim_end()
            )
        }
        other => other.to_string(),
    }
}

impl Codec {
    /// Parses and compiles DBC text; `path` names it in errors.
    pub fn from_dbc(path: &str, text: &str) -> Result<Self, DbcError> {
        let dbc = Dbc::try_from(text).map_err(|e| DbcError::Parse {
            path: path.to_string(),
            message: parse_message(&e),
        })?;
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
        let mut messages = Vec::new();
        for m in &dbc.messages {
            if m.size > 8 {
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
                let big = s.byte_order == ByteOrder::BigEndian;
                let mut layout = SignalLayout::new(
                    &s.name,
                    s.start_bit as u32,
                    s.size as u32,
                    big,
                    kind,
                    s.factor,
                    s.offset,
                    m.size as u32,
                )
                .map_err(|source| DbcError::Layout {
                    message: m.name.clone(),
                    signal: s.name.clone(),
                    source,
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
            layout.sender = m.transmitter.clone().unwrap_or_default();
            layout.cycle_time_ms = cycle(m.id);
            messages.push(layout);
        }
        Self::from_messages(messages)
    }
}
