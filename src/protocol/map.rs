//! The signal map: which signal of a launcher's DBC carries each quantity the bench needs, in
//! which unit, with which counter and period, and what the bench sends back. The config's
//! `[bus]`, `[signals.*]` and `[outputs]` tables say it ([`MapSpec`]); [`BusMap::resolve`]
//! checks it against the DBC and compiles it, one part of a table at a time where the roles
//! differ (the unit by the quantity's dimension, the reference for pressures, the state values
//! for the launcher state). The built-in contract is one such map, with no special path: the
//! reference config's tables (`bench-configs/reference.toml`), which `config` also gives a
//! config without `[signals]`. The bench and the virtual launcher read every sensor through a
//! [`BusMap`].
//!
//! Conversions, for a signal's decoded (physical, DBC-unit) value `v`:
//! `si = sign × (v − offset) × factor`, with `factor` the unit's factor to SI, `sign` −1 when
//! inverted, and `offset` the zero in the signal's unit. An absolute pressure becomes gauge
//! by subtracting the ambient pressure the bench holds (its sensor, else the config's).

use super::units::{to_si, Dimension};
use super::LauncherState;
use crate::can::codec::{Codec, MessageLayout, RawKind, SignalLayout};

/// A quantity the bench reads off the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    LauncherState,
    Pressure,
    AmbientPressure,
    UpperPosition,
    LowerPosition,
    UavAcceleration,
}

impl Role {
    /// In the order a tick's frames go out at the same due time (the state first).
    pub const ALL: [Role; 6] = [
        Role::LauncherState,
        Role::Pressure,
        Role::AmbientPressure,
        Role::UpperPosition,
        Role::LowerPosition,
        Role::UavAcceleration,
    ];

    /// The key under `[signals]`.
    pub fn key(self) -> &'static str {
        match self {
            Role::LauncherState => "launcher_state",
            Role::Pressure => "pressure",
            Role::AmbientPressure => "ambient_pressure",
            Role::UpperPosition => "upper_position",
            Role::LowerPosition => "lower_position",
            Role::UavAcceleration => "uav_acceleration",
        }
    }

    pub fn from_key(key: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.key() == key)
    }

    /// Required in every map: without them there is nothing to compare.
    pub fn required(self) -> bool {
        matches!(self, Role::UpperPosition | Role::Pressure)
    }

    fn dimension(self) -> Option<Dimension> {
        match self {
            Role::Pressure | Role::AmbientPressure => Some(Dimension::Pressure),
            Role::UpperPosition | Role::LowerPosition => Some(Dimension::Length),
            Role::UavAcceleration => Some(Dimension::Acceleration),
            Role::LauncherState => None,
        }
    }

    fn si_unit(self) -> &'static str {
        match self.dimension() {
            Some(Dimension::Pressure) => "Pa",
            Some(Dimension::Length) => "m",
            Some(Dimension::Acceleration) => "m/s²",
            None => "",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// The bench states a launcher state signal's values are sorted into (`[signals.launcher_state]`
/// keys), and the [`LauncherState`] each stands for.
pub const STATE_KEYS: [(&str, LauncherState); 6] = [
    ("idle", LauncherState::Idle),
    ("charging", LauncherState::Charging),
    ("armed", LauncherState::Armed),
    ("firing", LauncherState::Firing),
    ("stopped", LauncherState::Stopped),
    ("fault", LauncherState::Fault),
];

/// A value of a state list: a DBC value name or a number.
#[derive(Debug, Clone, PartialEq)]
pub enum StateValue {
    Name(String),
    Number(i64),
}

/// One `[signals.<role>]` table as written.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SignalSpec {
    pub message: String,
    pub signal: String,
    pub unit: Option<String>,
    pub counter: Option<String>,
    pub invert: bool,
    pub offset: f64,
    pub period_s: Option<f64>,
    /// "gauge" or "absolute" (pressures only).
    pub reference: Option<String>,
    /// Per [`STATE_KEYS`] key, its values (launcher state only).
    pub states: Vec<(String, Vec<StateValue>)>,
}

/// The map as a config writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSpec {
    pub fd: bool,
    pub signals: Vec<(Role, SignalSpec)>,
    pub outputs: Outputs,
}

/// What the bench sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outputs {
    /// BENCH_STATUS of the built-in contract.
    pub status: bool,
    /// BENCH_PERMIT; a launcher that does not read permits: false.
    pub permit: bool,
}

impl Default for Outputs {
    fn default() -> Self {
        Outputs {
            status: true,
            permit: true,
        }
    }
}

/// A map that does not fit its DBC: the dotted field (`signals.pressure.unit`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct MapError {
    pub field: String,
    pub message: String,
}

fn err(field: impl Into<String>, message: impl Into<String>) -> MapError {
    MapError {
        field: field.into(),
        message: message.into(),
    }
}

/// A rolling counter: its signal and how many values it counts through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Counter {
    pub signal: usize,
    pub modulus: u32,
}

/// One mapped quantity, compiled against the DBC.
#[derive(Debug, Clone, PartialEq)]
pub struct Binding {
    pub role: Role,
    /// Index of the message in the codec's messages.
    pub message: usize,
    /// Index of the signal in the message.
    pub signal: usize,
    pub counter: Option<Counter>,
    /// The unit's factor to SI.
    pub factor: f64,
    pub invert: bool,
    /// The zero, in the signal's unit.
    pub offset: f64,
    /// The sample period: the map's, else the DBC's cycle time; None: learned from the stream.
    pub period_ns: Option<u64>,
    /// An absolute pressure (gauge = absolute − ambient).
    pub absolute: bool,
    /// The unit as written (for messages and the survey's skeleton).
    pub unit: String,
}

impl Binding {
    /// The quantity in SI from the message's decoded values.
    #[inline]
    pub fn si(&self, values: &[f64]) -> f64 {
        let v = (values[self.signal] - self.offset) * self.factor;
        if self.invert {
            -v
        } else {
            v
        }
    }

    /// The signal's physical value (DBC unit) for an SI quantity: [`Binding::si`] reversed.
    pub fn physical(&self, si: f64) -> f64 {
        let v = if self.invert { -si } else { si };
        v / self.factor + self.offset
    }

    /// The rolling counter's value, if the message has one mapped.
    #[inline]
    pub fn counter_value(&self, values: &[f64]) -> Option<u32> {
        let c = self.counter?;
        let v = values[c.signal];
        (v.is_finite() && v >= 0.0).then(|| (v as u64 % c.modulus as u64) as u32)
    }
}

/// The compiled map: the DBC's codec and every binding.
#[derive(Debug, Clone)]
pub struct BusMap {
    codec: Codec,
    /// Where the DBC came from (a path, or the built-in contract's).
    pub dbc_origin: String,
    /// The DBC's text (recorded beside the config, so a replay reads the same bus).
    pub dbc_text: String,
    pub fd: bool,
    bindings: [Option<Binding>; 6],
    /// The launcher state's physical values and what each means to the bench.
    states: Vec<(f64, LauncherState)>,
    pub outputs: Outputs,
    /// Per codec message, the roles it carries (bit per [`Role`]).
    carried: Vec<u8>,
}

impl PartialEq for BusMap {
    fn eq(&self, other: &Self) -> bool {
        self.dbc_origin == other.dbc_origin
            && self.fd == other.fd
            && self.bindings == other.bindings
            && self.states == other.states
            && self.outputs == other.outputs
    }
}

impl BusMap {
    /// Checks `spec` against `codec` and compiles it. Errors name the field.
    pub fn resolve(codec: Codec, dbc_origin: &str, spec: &MapSpec) -> Result<BusMap, MapError> {
        let mut bindings: [Option<Binding>; 6] = Default::default();
        let mut states = Vec::new();
        let mut used: Vec<((usize, usize), Role)> = Vec::new();
        for (role, s) in &spec.signals {
            if bindings[role.index()].is_some() {
                return Err(err(format!("signals.{}", role.key()), "mapped twice"));
            }
            let at = Located::find(&codec, dbc_origin, *role, s)?;
            if let Some((_, other)) = used.iter().find(|(k, _)| *k == (at.mi, at.si)) {
                return Err(err(
                    at.field("signal"),
                    format!(
                        "{}.{} is already mapped as signals.{}",
                        at.m.name,
                        s.signal,
                        other.key()
                    ),
                ));
            }
            used.push(((at.mi, at.si), *role));
            let counter = at.counter()?;
            let (factor, unit) = at.conversion()?;
            if !s.offset.is_finite() {
                return Err(err(at.field("offset"), "must be a finite number"));
            }
            let period_ns = at.period_ns()?;
            let absolute = at.absolute()?;
            if *role == Role::LauncherState {
                // A state is read by its listed values: a sign or a zero would change nothing
                // the bench uses, so either one given is a mistake, said.
                if s.invert {
                    return Err(err(
                        at.field("invert"),
                        "the state signal is read by its values: no invert",
                    ));
                }
                if s.offset != 0.0 {
                    return Err(err(
                        at.field("offset"),
                        "the state signal is read by its values: no offset",
                    ));
                }
                states = at.launcher_states()?;
            } else if let Some((key, _)) = s.states.first() {
                return Err(err(at.field(key), "state lists belong to signals.launcher_state"));
            }
            bindings[role.index()] = Some(Binding {
                role: *role,
                message: at.mi,
                signal: at.si,
                counter,
                factor,
                invert: s.invert,
                offset: s.offset,
                period_ns,
                absolute,
                unit,
            });
        }
        for role in Role::ALL.into_iter().filter(|r| r.required()) {
            if bindings[role.index()].is_none() {
                return Err(err(
                    format!("signals.{}", role.key()),
                    "required: the bench cannot compare without it",
                ));
            }
        }
        check_fd(&codec, spec.fd)?;
        check_bench_messages(&codec, dbc_origin)?;
        check_outputs(&codec, dbc_origin, spec.outputs)?;
        let mut carried = vec![0u8; codec.messages().len()];
        for b in bindings.iter().flatten() {
            carried[b.message] |= 1 << b.role.index();
        }
        Ok(BusMap {
            codec,
            dbc_origin: dbc_origin.to_string(),
            dbc_text: String::new(),
            fd: spec.fd,
            bindings,
            states,
            outputs: spec.outputs,
            carried,
        })
    }

    pub fn codec(&self) -> &Codec {
        &self.codec
    }

    /// The codec a recording decodes with: the bus's messages and the built-in contract's
    /// bench messages the bus does not have (what the bench and an operator send).
    pub fn recording_codec(&self) -> Codec {
        let mut messages = self.codec.messages().to_vec();
        for id in [
            super::ids::FIRE_COMMAND,
            super::ids::BENCH_STATUS,
            super::ids::BENCH_PERMIT,
        ] {
            let m = super::codec().message_of(id, false).expect("contract message");
            if self.codec.message_of(id, false).is_none() && self.codec.message_by_name(&m.name).is_none() {
                messages.push(m.clone());
            }
        }
        Codec::from_messages(messages).unwrap_or_else(|_| self.codec.clone())
    }

    pub fn binding(&self, role: Role) -> Option<&Binding> {
        self.bindings[role.index()].as_ref()
    }

    /// The roles the codec's message `index` carries, ambient pressure before the cylinder's
    /// (an absolute pressure is made gauge with it).
    #[inline]
    pub fn roles_in(&self, index: usize) -> impl Iterator<Item = Role> {
        let bits = self.carried.get(index).copied().unwrap_or(0);
        const ORDER: [Role; 6] = [
            Role::LauncherState,
            Role::AmbientPressure,
            Role::Pressure,
            Role::UpperPosition,
            Role::LowerPosition,
            Role::UavAcceleration,
        ];
        ORDER.into_iter().filter(move |r| bits & (1 << r.index()) != 0)
    }

    /// The message a role is in.
    pub fn message_of(&self, role: Role) -> Option<&MessageLayout> {
        self.binding(role).map(|b| &self.codec.messages()[b.message])
    }

    /// What a launcher state signal's decoded value means (None: a value the map does not list).
    #[inline]
    pub fn state_of(&self, values: &[f64]) -> Option<LauncherState> {
        let b = self.binding(Role::LauncherState)?;
        let v = values[b.signal];
        self.states.iter().find(|(p, _)| *p == v).map(|(_, s)| *s)
    }

    /// The physical value a launcher sends for `state`: the first listed; None if unlisted.
    pub fn state_value(&self, state: LauncherState) -> Option<f64> {
        self.states.iter().find(|(_, s)| *s == state).map(|(p, _)| *p)
    }

    /// The state of a frame, if it is the mapped launcher state message.
    pub fn state_of_frame(&self, f: &crate::can::Frame) -> Option<LauncherState> {
        let b = self.binding(Role::LauncherState)?;
        let m = &self.codec.messages()[b.message];
        if f.kind != crate::can::FrameKind::Data || f.id != m.id || f.extended != m.extended {
            return None;
        }
        let mut v = vec![0.0; m.signals.len()];
        m.decode_into(f.payload(), &mut v).ok()?;
        self.state_of(&v)
    }
}

/// One `[signals.<role>]` table found in the DBC: its message and signal, from which the rest
/// of its binding is resolved, each part where the roles differ.
struct Located<'a> {
    role: Role,
    spec: &'a SignalSpec,
    /// The message's index in the codec, and the message.
    mi: usize,
    m: &'a MessageLayout,
    /// The signal's index in the message, and the signal.
    si: usize,
    sl: &'a SignalLayout,
}

impl<'a> Located<'a> {
    fn find(codec: &'a Codec, dbc_origin: &str, role: Role, spec: &'a SignalSpec) -> Result<Self, MapError> {
        let field = |k: &str| format!("signals.{}.{k}", role.key());
        let (mi, m) = codec
            .messages()
            .iter()
            .enumerate()
            .find(|(_, m)| m.name == spec.message)
            .ok_or_else(|| {
                err(
                    field("message"),
                    format!(
                        "no message `{}` in {dbc_origin} (it has: {})",
                        spec.message,
                        names(codec)
                    ),
                )
            })?;
        let (si, sl) = m.signal(&spec.signal).ok_or_else(|| {
            err(
                field("signal"),
                format!(
                    "message {} has no signal `{}` (it has: {})",
                    m.name,
                    spec.signal,
                    signal_names(m)
                ),
            )
        })?;
        Ok(Located {
            role,
            spec,
            mi,
            m,
            si,
            sl,
        })
    }

    /// The dotted field of a key of this table.
    fn field(&self, k: &str) -> String {
        format!("signals.{}.{k}", self.role.key())
    }

    /// The rolling counter: another signal of the same message, 2 to 16 plain bits.
    fn counter(&self) -> Result<Option<Counter>, MapError> {
        let Some(c) = &self.spec.counter else {
            return Ok(None);
        };
        let m = self.m;
        let (ci, cl) = m.signal(c).ok_or_else(|| {
            err(
                self.field("counter"),
                format!("message {} has no signal `{c}` (it has: {})", m.name, signal_names(m)),
            )
        })?;
        if ci == self.si {
            return Err(err(self.field("counter"), "the counter cannot be the signal itself"));
        }
        if cl.factor != 1.0 || cl.offset != 0.0 || !(2..=16).contains(&cl.size) {
            return Err(err(
                self.field("counter"),
                format!(
                    "{}.{c} is not a rolling counter: it needs 2 to 16 bits, factor 1 and offset 0",
                    m.name
                ),
            ));
        }
        Ok(Some(Counter {
            signal: ci,
            modulus: 1 << cl.size,
        }))
    }

    /// The unit's factor to SI and the unit as written (the map's, else the DBC's): a quantity
    /// converts to its role's dimension; the launcher state has no unit.
    fn conversion(&self) -> Result<(f64, String), MapError> {
        let Some(dim) = self.role.dimension() else {
            if self.spec.unit.is_some() {
                return Err(err(self.field("unit"), "the launcher state has no unit"));
            }
            return Ok((1.0, String::new()));
        };
        let unit = self.spec.unit.clone().unwrap_or_else(|| self.sl.unit.clone());
        let from = if self.spec.unit.is_some() {
            ""
        } else {
            " (the DBC's unit; say `unit = …`)"
        };
        match to_si(&unit) {
            Some((d, f)) if d == dim => Ok((f, unit)),
            _ => Err(err(
                self.field("unit"),
                format!(
                    "`{unit}`{from} does not convert to {}; one of {}",
                    self.role.si_unit(),
                    units_of(dim)
                ),
            )),
        }
    }

    /// The sample period: the map's, else the DBC's cycle time; None: learned from the stream.
    fn period_ns(&self) -> Result<Option<u64>, MapError> {
        match self.spec.period_s {
            // Not faster than a CAN frame can come (100 µs at 1 Mbit/s): a shorter period is
            // a mistake, and one that rounds to 0 ns breaks every judgement on time.
            Some(p) if !(p.is_finite() && (MIN_PERIOD_S..=10.0).contains(&p)) => Err(err(
                self.field("period_s"),
                format!("{p} s: must be in [{MIN_PERIOD_S}, 10] s"),
            )),
            Some(p) => Ok(Some((p * 1e9).round() as u64)),
            None => Ok(self
                .m
                .cycle_time_ms
                .filter(|&ms| ms > 0)
                .map(|ms| ms as u64 * 1_000_000)),
        }
    }

    /// Whether a pressure is absolute: the cylinder's gauge unless said, the ambient always;
    /// no other quantity has a reference.
    fn absolute(&self) -> Result<bool, MapError> {
        match (self.spec.reference.as_deref(), self.role) {
            (None, Role::AmbientPressure) | (Some("absolute"), Role::Pressure | Role::AmbientPressure) => Ok(true),
            (None | Some("gauge"), Role::Pressure) => Ok(false),
            (Some("gauge"), Role::AmbientPressure) => {
                Err(err(self.field("reference"), "the ambient pressure is absolute"))
            }
            (Some(r), Role::Pressure | Role::AmbientPressure) => Err(err(
                self.field("reference"),
                format!("`{r}`: \"gauge\" or \"absolute\""),
            )),
            (Some(_), _) => Err(err(self.field("reference"), "only pressures have a reference")),
            (None, _) => Ok(false),
        }
    }

    /// The launcher state's values (DBC value names or numbers) sorted into the bench's states:
    /// each value once, firing required.
    fn launcher_states(&self) -> Result<Vec<(f64, LauncherState)>, MapError> {
        let (m, sl) = (self.m, self.sl);
        let mut states: Vec<(f64, LauncherState)> = Vec::new();
        for (key, list) in &self.spec.states {
            let Some((_, st)) = STATE_KEYS.iter().find(|(k, _)| k == key) else {
                return Err(err(
                    self.field(key),
                    format!(
                        "unknown key; the bench states are {}",
                        STATE_KEYS.map(|(k, _)| k).join(", ")
                    ),
                ));
            };
            for v in list {
                let raw = match v {
                    StateValue::Number(n) => *n,
                    StateValue::Name(name) => sl
                        .values
                        .iter()
                        .find(|(_, n)| n == name)
                        .map(|(raw, _)| *raw)
                        .ok_or_else(|| {
                            let known: Vec<String> = sl.values.iter().map(|(r, n)| format!("{n} ({r})")).collect();
                            err(
                                self.field(key),
                                format!(
                                    "`{name}` is not a value of {}.{} (it has: {})",
                                    m.name,
                                    self.spec.signal,
                                    if known.is_empty() {
                                        "no value names; give numbers".into()
                                    } else {
                                        known.join(", ")
                                    }
                                ),
                            )
                        })?,
                };
                if !fits(sl, raw) {
                    return Err(err(
                        self.field(key),
                        format!(
                            "value {raw} does not fit {}.{} ({} bits, {}): the launcher cannot send it",
                            m.name,
                            self.spec.signal,
                            sl.size,
                            if sl.kind == RawKind::Signed {
                                "signed"
                            } else {
                                "unsigned"
                            }
                        ),
                    ));
                }
                let physical = raw as f64 * sl.factor + sl.offset;
                if let Some((_, other)) = states.iter().find(|(p, _)| *p == physical) {
                    return Err(err(
                        self.field(key),
                        format!("value {raw} is already listed as {other:?}"),
                    ));
                }
                states.push((physical, *st));
            }
        }
        if !states.iter().any(|(_, s)| *s == LauncherState::Firing) {
            return Err(err(self.field("firing"), "the values that mean firing are required"));
        }
        Ok(states)
    }
}

/// The shortest sample period a map may give (a CAN frame takes about 100 µs at 1 Mbit/s).
pub const MIN_PERIOD_S: f64 = 1e-4;

/// Whether a raw value fits a signal's bits (any value does, for a float signal).
fn fits(sl: &SignalLayout, raw: i64) -> bool {
    let bits = sl.size.min(64);
    match sl.kind {
        RawKind::Float32 | RawKind::Float64 => true,
        RawKind::Unsigned => raw >= 0 && (bits >= 63 || raw < 1i64 << bits),
        RawKind::Signed => bits >= 64 || (-(1i64 << (bits - 1))..1i64 << (bits - 1)).contains(&raw),
    }
}

/// A launcher DBC may carry the bench's own messages (FIRE_COMMAND, BENCH_STATUS,
/// BENCH_PERMIT), but only as the contract defines them: a recording decodes the bench's
/// frames with the bus's definition, and a different one would misread them.
fn check_bench_messages(codec: &Codec, dbc_origin: &str) -> Result<(), MapError> {
    let contract = super::codec();
    for id in [
        super::ids::FIRE_COMMAND,
        super::ids::BENCH_STATUS,
        super::ids::BENCH_PERMIT,
    ] {
        let ours = contract.message_of(id, false).expect("contract message");
        let Some(theirs) = codec.message_by_name(&ours.name) else {
            continue;
        };
        let same_signals = theirs.signals.len() == ours.signals.len()
            && theirs.signals.iter().zip(&ours.signals).all(|(a, b)| {
                (a.name.as_str(), a.start_bit, a.size, a.big_endian, a.kind, a.mux)
                    == (b.name.as_str(), b.start_bit, b.size, b.big_endian, b.kind, b.mux)
                    && a.factor == b.factor
                    && a.offset == b.offset
            });
        if (theirs.id, theirs.extended, theirs.len) != (ours.id, ours.extended, ours.len) || !same_signals {
            return Err(err(
                "bus.dbc",
                format!(
                    "{dbc_origin} defines the bench's own {} otherwise than the contract ({}, 0x{:X}, {} bytes): \
                     define it as dbc/launcher.dbc does, or leave it out",
                    ours.name,
                    crate::protocol::DBC_PATH,
                    ours.id,
                    ours.len
                ),
            ));
        }
    }
    Ok(())
}

/// A bus not said to be FD has no message longer than 8 bytes.
fn check_fd(codec: &Codec, fd: bool) -> Result<(), MapError> {
    match codec.messages().iter().find(|m| m.len > 8) {
        Some(m) if !fd => Err(err(
            "bus.fd",
            format!("message {} has {} bytes: a CAN FD bus (`fd = true`)", m.name, m.len),
        )),
        _ => Ok(()),
    }
}

/// What the bench sends must not be another message of the launcher's DBC.
fn check_outputs(codec: &Codec, dbc_origin: &str, outputs: Outputs) -> Result<(), MapError> {
    for (on, id, what) in [
        (outputs.status, super::ids::BENCH_STATUS, "status"),
        (outputs.permit, super::ids::BENCH_PERMIT, "permit"),
    ] {
        if let Some(m) = codec.message_of(id, false).filter(|_| on) {
            let ours = super::codec().message_of(id, false).is_some_and(|c| c.name == m.name);
            if !ours {
                return Err(err(
                    format!("outputs.{what}"),
                    format!(
                        "the bench sends 0x{id:X}, which is {}'s {} on this bus",
                        dbc_origin, m.name
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn names(c: &Codec) -> String {
    let n: Vec<&str> = c.messages().iter().map(|m| m.name.as_str()).collect();
    n.join(", ")
}

fn signal_names(m: &MessageLayout) -> String {
    let n: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
    n.join(", ")
}

fn units_of(dim: Dimension) -> &'static str {
    match dim {
        Dimension::Pressure => "Pa, kPa, MPa, bar, mbar, psi",
        Dimension::Length => "m, mm, um",
        Dimension::Acceleration => "m/s^2, g",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(signals: Vec<(Role, SignalSpec)>) -> MapSpec {
        MapSpec {
            fd: false,
            signals,
            outputs: Outputs::default(),
        }
    }

    fn sig(message: &str, signal: &str) -> SignalSpec {
        SignalSpec {
            message: message.into(),
            signal: signal.into(),
            ..Default::default()
        }
    }

    fn minimal() -> Vec<(Role, SignalSpec)> {
        vec![
            (Role::UpperPosition, sig("UPPER_ENCODER", "Position")),
            (Role::Pressure, sig("CYL_PRESSURE", "PressureGauge")),
        ]
    }

    /// The launcher state mapped with firing = 3 (and 15, the largest 4-bit value), edited.
    fn state_with(edit: impl Fn(&mut SignalSpec)) -> SignalSpec {
        let mut st = sig("LAUNCHER_STATE", "State");
        st.states = vec![("firing".into(), vec![StateValue::Number(3), StateValue::Number(15)])];
        edit(&mut st);
        st
    }

    fn resolve(s: Vec<(Role, SignalSpec)>) -> Result<BusMap, MapError> {
        BusMap::resolve(super::super::codec().clone(), "test.dbc", &spec(s))
    }

    #[test]
    fn a_minimal_map_resolves_with_the_dbc_units_and_periods() {
        let m = resolve(minimal()).unwrap();
        let b = m.binding(Role::UpperPosition).unwrap();
        assert_eq!((b.factor, b.period_ns, b.counter), (1.0, Some(1_000_000), None));
        assert!(m.binding(Role::LowerPosition).is_none());
        assert_eq!(m.roles_in(b.message).collect::<Vec<_>>(), vec![Role::UpperPosition]);
    }

    #[test]
    fn conversions_round_trip_with_unit_offset_and_invert() {
        let mut s = minimal();
        s[0].1.unit = Some("mm".into());
        s[0].1.invert = true;
        s[0].1.offset = 12.5;
        let m = resolve(s).unwrap();
        let b = m.binding(Role::UpperPosition).unwrap();
        let mut v = vec![0.0; 2];
        v[b.signal] = 1012.5;
        assert!((b.si(&v) + 1.0).abs() < 1e-12, "1000 mm past the zero, inverted");
        assert!((b.physical(b.si(&v)) - 1012.5).abs() < 1e-9);
    }

    #[test]
    fn bad_maps_name_their_field() {
        type Edit = Box<dyn Fn(&mut Vec<(Role, SignalSpec)>)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|s| s[0].1.message = "NOPE".into()),
                "signals.upper_position.message",
            ),
            (Box::new(|s| s[1].1.signal = "Nope".into()), "signals.pressure.signal"),
            (Box::new(|s| s[1].1.unit = Some("mm".into())), "signals.pressure.unit"),
            (
                Box::new(|s| s[0].1.counter = Some("Position".into())),
                "signals.upper_position.counter",
            ),
            (
                Box::new(|s| s[1].1.counter = Some("SensorTemp".into())),
                "signals.pressure.counter",
            ),
            (
                Box::new(|s| s[1].1.reference = Some("sealed".into())),
                "signals.pressure.reference",
            ),
            (
                Box::new(|s| s[0].1.period_s = Some(-1.0)),
                "signals.upper_position.period_s",
            ),
            (
                Box::new(|s| {
                    s.remove(1);
                }),
                "signals.pressure",
            ),
            (
                Box::new(|s| s.push((Role::LowerPosition, sig("UPPER_ENCODER", "Position")))),
                "signals.lower_position.signal",
            ),
            (
                Box::new(|s| s.push((Role::UpperPosition, sig("LOWER_ENCODER", "Position")))),
                "signals.upper_position",
            ),
            (Box::new(|s| s[0].1.offset = f64::NAN), "signals.upper_position.offset"),
            (
                Box::new(|s| s[0].1.reference = Some("gauge".into())),
                "signals.upper_position.reference",
            ),
            (
                Box::new(|s| s[0].1.states = vec![("firing".into(), vec![StateValue::Number(3)])]),
                "signals.upper_position.firing",
            ),
            (
                Box::new(|s| {
                    let mut a = sig("AMBIENT", "AmbientPressure");
                    a.reference = Some("gauge".into());
                    s.push((Role::AmbientPressure, a));
                }),
                "signals.ambient_pressure.reference",
            ),
            (
                Box::new(|s| {
                    let mut st = sig("LAUNCHER_STATE", "State");
                    st.unit = Some("m".into());
                    st.states = vec![("firing".into(), vec![StateValue::Number(3)])];
                    s.push((Role::LauncherState, st));
                }),
                "signals.launcher_state.unit",
            ),
            (
                Box::new(|s| s.push((Role::LauncherState, sig("LAUNCHER_STATE", "State")))),
                "signals.launcher_state.firing",
            ),
            // 1e-12 s would round to 0 ns.
            (
                Box::new(|s| s[0].1.period_s = Some(1e-12)),
                "signals.upper_position.period_s",
            ),
            (
                Box::new(|s| s.push((Role::LauncherState, state_with(|st| st.invert = true)))),
                "signals.launcher_state.invert",
            ),
            (
                Box::new(|s| s.push((Role::LauncherState, state_with(|st| st.offset = 1.0)))),
                "signals.launcher_state.offset",
            ),
            // State is 4 bits unsigned: 16 and -1 cannot be sent.
            (
                Box::new(|s| {
                    s.push((
                        Role::LauncherState,
                        state_with(|st| st.states.push(("fault".into(), vec![StateValue::Number(16)]))),
                    ))
                }),
                "signals.launcher_state.fault",
            ),
            (
                Box::new(|s| {
                    s.push((
                        Role::LauncherState,
                        state_with(|st| st.states.push(("idle".into(), vec![StateValue::Number(-1)]))),
                    ))
                }),
                "signals.launcher_state.idle",
            ),
        ];
        let ok = resolve(vec![
            minimal().remove(0),
            minimal().remove(1),
            (Role::LauncherState, state_with(|st| st.period_s = Some(MIN_PERIOD_S))),
        ]);
        assert!(ok.is_ok(), "{ok:?}");
        for (i, (edit, field)) in cases.iter().enumerate() {
            let mut s = minimal();
            edit(&mut s);
            let e = resolve(s).expect_err(field);
            assert_eq!(e.field, *field, "case {i}: {e}");
        }
    }

    #[test]
    fn a_launcher_dbc_may_carry_the_bench_messages_only_as_the_contract_does() {
        let head = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A B\n\
                    BO_ 272 POS: 8 A\n SG_ X : 0|32@1- (1e-05,0) [0|0] \"m\" B\n\
                    BO_ 257 PRESS: 8 A\n SG_ P : 0|32@1+ (1,0) [0|0] \"Pa\" B\n";
        let spec = spec(vec![
            (Role::UpperPosition, sig("POS", "X")),
            (Role::Pressure, sig("PRESS", "P")),
        ]);
        let with = |extra: &str| {
            let codec = Codec::from_dbc("own.dbc", &format!("{head}{extra}")).unwrap();
            BusMap::resolve(codec, "own.dbc", &spec)
        };
        with("").unwrap();
        // The contract's own definition, copied: accepted.
        let contract = crate::protocol::DBC;
        let start = contract.find("BO_ 512 BENCH_STATUS").unwrap();
        let end = start + contract[start..].find("\n\n").unwrap();
        with(&contract[start..end]).unwrap();
        // Another layout, or another id, of the same name: refused at the DBC.
        for other in [
            "BO_ 512 BENCH_STATUS: 8 B\n SG_ Verdict : 0|8@1+ (1,0) [0|3] \"\" A\n",
            &contract[start..end].replace("BO_ 512 ", "BO_ 513 "),
        ] {
            let e = with(other).unwrap_err();
            assert_eq!(e.field, "bus.dbc", "{e}");
            assert!(
                e.message.contains("defines the bench's own BENCH_STATUS otherwise"),
                "{e}"
            );
        }
    }

    #[test]
    fn an_fd_message_needs_an_fd_bus_and_the_bench_does_not_send_over_a_launcher_message() {
        let dbc = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A B\n\
                   BO_ 272 POS: 8 A\n SG_ X : 0|32@1- (1e-05,0) [0|0] \"m\" B\n\
                   BO_ 257 PRESS: 8 A\n SG_ P : 0|32@1+ (1,0) [0|0] \"Pa\" B\n\
                   BO_ 512 OTHER: 8 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" B\n\
                   BO_ 300 WIDE: 12 A\n SG_ Z : 64|8@1+ (1,0) [0|0] \"\" B\n";
        let codec = Codec::from_dbc("own.dbc", dbc).unwrap();
        let mut spec = spec(vec![
            (Role::UpperPosition, sig("POS", "X")),
            (Role::Pressure, sig("PRESS", "P")),
        ]);
        let e = BusMap::resolve(codec.clone(), "own.dbc", &spec).unwrap_err();
        assert_eq!(e.field, "bus.fd", "{e}");
        spec.fd = true;
        let e = BusMap::resolve(codec.clone(), "own.dbc", &spec).unwrap_err();
        assert_eq!(e.field, "outputs.status", "{e}");
        assert!(e.message.contains("OTHER"), "{e}");
        spec.outputs.status = false;
        BusMap::resolve(codec, "own.dbc", &spec).unwrap();
    }

    #[test]
    fn launcher_states_by_name_or_number_and_their_errors() {
        let mut st = sig("LAUNCHER_STATE", "State");
        st.states = vec![
            ("firing".into(), vec![StateValue::Name("firing".into())]),
            (
                "idle".into(),
                vec![StateValue::Number(0), StateValue::Name("stopped".into())],
            ),
        ];
        let mut s = minimal();
        s.push((Role::LauncherState, st.clone()));
        let m = resolve(s).unwrap();
        assert_eq!(m.state_of(&[3.0, 0.0, 0.0, 0.0]), Some(LauncherState::Firing));
        assert_eq!(m.state_of(&[4.0, 0.0, 0.0, 0.0]), Some(LauncherState::Idle));
        assert_eq!(m.state_of(&[2.0, 0.0, 0.0, 0.0]), None, "unlisted");
        assert_eq!(m.state_value(LauncherState::Idle), Some(0.0));
        for (edit, field) in [
            (
                ("firing", StateValue::Name("launch".into())),
                "signals.launcher_state.firing",
            ),
            (("armed", StateValue::Number(3)), "signals.launcher_state.armed"),
            (("landed", StateValue::Number(9)), "signals.launcher_state.landed"),
        ] {
            let mut st = st.clone();
            st.states.push((edit.0.into(), vec![edit.1]));
            let mut s = minimal();
            s.push((Role::LauncherState, st));
            assert_eq!(resolve(s).unwrap_err().field, field);
        }
    }
}
