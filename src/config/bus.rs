//! The config's `[bus]`, `[signals.*]` and `[outputs]` tables → a checked [`BusMap`]. The
//! tables are read here with their spans; `protocol::map` checks them against the DBC, and its
//! errors (a dotted field) are located here by that field's span.
//!
//! A config without `[signals]` maps the built-in contract as the reference config does: the
//! default is the reference config's own `[signals]` tables, read by the same code. They are the
//! one source of the built-in contract's map.

use super::check::Ctx;
use super::raw::Num;
use super::ConfigError;
use crate::can::Codec;
use crate::protocol::map::{BusMap, MapSpec, Outputs, Role, SignalSpec, StateValue};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::ops::Range;
use std::sync::OnceLock;
use toml::Spanned;

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RawBus {
    pub(super) dbc: Option<Spanned<String>>,
    pub(super) fd: Option<Spanned<bool>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawOutputs {
    pub(super) status: Option<Spanned<bool>>,
    pub(super) permit: Option<Spanned<bool>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
pub(super) enum RawStateValue {
    Number(i64),
    Name(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSignal {
    message: Spanned<String>,
    signal: Spanned<String>,
    unit: Option<Spanned<String>>,
    counter: Option<Spanned<String>>,
    invert: Option<Spanned<bool>>,
    offset: Option<Num>,
    period_s: Option<Num>,
    reference: Option<Spanned<String>>,
    idle: Option<Spanned<Vec<RawStateValue>>>,
    charging: Option<Spanned<Vec<RawStateValue>>>,
    armed: Option<Spanned<Vec<RawStateValue>>>,
    firing: Option<Spanned<Vec<RawStateValue>>>,
    stopped: Option<Spanned<Vec<RawStateValue>>>,
    fault: Option<Spanned<Vec<RawStateValue>>>,
}

pub(super) type RawSignals = BTreeMap<Spanned<String>, Spanned<RawSignal>>;

/// Where the DBC named by `[bus] dbc` is read from: the shell's, given the path as written.
/// Returns the DBC's origin (its path, for messages) and its text.
pub type DbcLoader<'a> = &'a dyn Fn(&str) -> Result<(String, String), String>;

/// The map of a config's tables. `loader` reads a `[bus] dbc` file (None: only the built-in
/// contract can be used).
pub(super) fn resolve(
    ctx: &Ctx<'_>,
    bus: Option<&RawBus>,
    signals: Option<&RawSignals>,
    outputs: Option<&RawOutputs>,
    loader: Option<DbcLoader<'_>>,
) -> Result<BusMap, ConfigError> {
    let mut spans: HashMap<String, Range<usize>> = HashMap::new();
    let (codec, origin, dbc_text) = match bus.and_then(|b| b.dbc.as_ref()) {
        None => (
            crate::protocol::codec().clone(),
            crate::protocol::DBC_PATH.to_string(),
            crate::protocol::DBC.to_string(),
        ),
        Some(path) => {
            let span = path.span();
            let Some(load) = loader else {
                return Err(ctx.err(
                    "bus.dbc",
                    Some(&span),
                    "a DBC file cannot be read here (built-in config)",
                ));
            };
            let (origin, text) = load(path.get_ref()).map_err(|e| ctx.err("bus.dbc", Some(&span), e))?;
            let codec = Codec::from_dbc(&origin, &text).map_err(|e| ctx.err("bus.dbc", Some(&span), e.to_string()))?;
            (codec, origin, text)
        }
    };
    if let Some(b) = bus {
        for (k, v) in [
            ("bus.dbc", b.dbc.as_ref().map(|s| s.span())),
            ("bus.fd", b.fd.as_ref().map(|s| s.span())),
        ] {
            if let Some(s) = v {
                spans.insert(k.into(), s);
            }
        }
    }
    // Without a map of its own, the built-in contract as the reference config maps it. Those
    // tables' spans are the reference's, not this file's: an error in them (this file's own
    // DBC lacks the contract's messages) is located at its `[bus] dbc`.
    let (signals, own) = match signals {
        Some(s) => (s, true),
        None => (reference_signals(), false),
    };
    let mut spec_signals = Vec::new();
    for (key, table) in signals {
        let field = format!("signals.{}", key.get_ref());
        let Some(role) = Role::from_key(key.get_ref()) else {
            let known: Vec<&str> = Role::ALL.iter().map(|r| r.key()).collect();
            return Err(ctx.err(
                &field,
                Some(&key.span()),
                format!("unknown signal; the bench reads {}", known.join(", ")),
            ));
        };
        if own {
            spans.insert(field.clone(), key.span());
        }
        let t = table.get_ref();
        let mut note = |k: &str, s: Option<Range<usize>>| {
            if let Some(s) = s.filter(|_| own) {
                spans.insert(format!("{field}.{k}"), s);
            }
        };
        note("message", Some(t.message.span()));
        note("signal", Some(t.signal.span()));
        note("unit", t.unit.as_ref().map(|s| s.span()));
        note("counter", t.counter.as_ref().map(|s| s.span()));
        note("invert", t.invert.as_ref().map(|s| s.span()));
        note("offset", t.offset.as_ref().map(|s| s.span()));
        note("period_s", t.period_s.as_ref().map(|s| s.span()));
        note("reference", t.reference.as_ref().map(|s| s.span()));
        let mut states = Vec::new();
        for (k, v) in [
            ("idle", &t.idle),
            ("charging", &t.charging),
            ("armed", &t.armed),
            ("firing", &t.firing),
            ("stopped", &t.stopped),
            ("fault", &t.fault),
        ] {
            if let Some(v) = v {
                note(k, Some(v.span()));
                let list = v
                    .get_ref()
                    .iter()
                    .map(|x| match x {
                        RawStateValue::Number(n) => StateValue::Number(*n),
                        RawStateValue::Name(s) => StateValue::Name(s.clone()),
                    })
                    .collect();
                states.push((k.to_string(), list));
            }
        }
        spec_signals.push((
            role,
            SignalSpec {
                message: t.message.get_ref().clone(),
                signal: t.signal.get_ref().clone(),
                unit: t.unit.as_ref().map(|u| u.get_ref().clone()),
                counter: t.counter.as_ref().map(|u| u.get_ref().clone()),
                invert: t.invert.as_ref().is_some_and(|b| *b.get_ref()),
                offset: t.offset.as_ref().map_or(0.0, |o| *o.get_ref()),
                period_s: t.period_s.as_ref().map(|p| *p.get_ref()),
                reference: t.reference.as_ref().map(|u| u.get_ref().clone()),
                states,
            },
        ));
    }
    let mut out = Outputs::default();
    if let Some(o) = outputs {
        if let Some(s) = &o.status {
            out.status = *s.get_ref();
            spans.insert("outputs.status".into(), s.span());
        }
        if let Some(p) = &o.permit {
            out.permit = *p.get_ref();
            spans.insert("outputs.permit".into(), p.span());
        }
    }
    let spec = MapSpec {
        fd: bus.and_then(|b| b.fd.as_ref()).is_some_and(|f| *f.get_ref()),
        signals: spec_signals,
        outputs: out,
    };
    let mut map = BusMap::resolve(codec, &origin, &spec).map_err(|e| {
        // The field's own span, else its table's; in the built-in tables, the DBC that they do
        // not fit.
        let span = spans
            .get(&e.field)
            .or_else(|| e.field.rsplit_once('.').and_then(|(t, _)| spans.get(t)))
            .or_else(|| spans.get("bus.dbc").filter(|_| !own));
        ctx.err(&e.field, span, e.message)
    })?;
    map.dbc_text = dbc_text;
    Ok(map)
}

/// The reference config's `[signals]` tables: the built-in contract's map. Read from the whole
/// reference document (its other tables are ignored here), once.
fn reference_signals() -> &'static RawSignals {
    #[derive(Deserialize)]
    struct Signals {
        signals: RawSignals,
    }
    static SIGNALS: OnceLock<RawSignals> = OnceLock::new();
    SIGNALS.get_or_init(|| {
        toml::from_str::<Signals>(super::REFERENCE_TOML)
            .expect("the reference config maps its signals")
            .signals
    })
}

#[cfg(test)]
mod tests {
    use super::super::{parse_with, ConfigError, Location, REFERENCE_TOML};

    #[test]
    fn the_built_in_tables_over_a_dbc_without_the_contract_are_refused_at_its_line() {
        let mut text = REFERENCE_TOML[..REFERENCE_TOML.find("\n[bus]").unwrap()].to_string();
        text.push_str("\n[bus]\ndbc = \"own.dbc\"\n");
        let line = text.lines().position(|l| l.starts_with("dbc = ")).unwrap() + 1;
        let dbc = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A B\nBO_ 272 POS: 8 A\n SG_ X : 0|32@1- (1e-05,0) [0|0] \"m\" B\n";
        let loader = |_: &str| -> Result<(String, String), String> { Ok(("own.dbc".into(), dbc.into())) };
        match parse_with("own.toml", &text, &[], Some(&loader)) {
            Err(ConfigError::Invalid { location, field, .. }) => {
                assert!(field.starts_with("signals.") && field.ends_with(".message"), "{field}");
                assert_eq!(
                    location,
                    Location::Line {
                        file: "own.toml".into(),
                        line
                    }
                );
            }
            other => panic!("{other:?}"),
        }
    }
}
