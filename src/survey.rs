//! A survey of a launcher's bus, for onboarding it (pure: frames in, a report out). Per
//! identifier: how many frames, at what rate and with what timing jitter, which lengths, CAN FD
//! or classic, which DBC message it is and whether its rolling counter (if it has one) steps by
//! one; then which
//! signals look like the ones the bench needs — a pressure that moves while charging, a
//! position that moves while firing, a state with named values — and a `[signals]` skeleton of
//! the bench config to start from.

use crate::can::{Codec, FrameKind, TimedFrame};
use crate::protocol::map::{BusMap, Role as MapRole};
use crate::protocol::units::{to_si, Dimension};
use std::collections::BTreeMap;

/// One identifier seen on the bus.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IdSurvey {
    pub id: u32,
    pub extended: bool,
    pub frames: u64,
    /// Frames per second over the span between its first and last frame.
    pub rate_hz: f64,
    /// Median spacing and the spread around it (p99 − p50), in ms.
    pub period_ms: f64,
    pub jitter_ms: f64,
    /// Data lengths seen.
    pub lengths: Vec<u8>,
    /// Some of its frames came as CAN FD.
    pub fd: bool,
    /// The DBC message of this identifier, if the DBC has one.
    pub message: Option<String>,
    /// Frames whose length the DBC does not allow.
    pub wrong_length: u64,
    /// With a signal named like a counter: the share of steps of exactly +1 (mod its range).
    pub counter_steps_ok: Option<f64>,
    pub signals: Vec<SignalSurvey>,
}

/// What one decoded signal did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SignalSurvey {
    pub name: String,
    pub unit: String,
    pub min: f64,
    pub max: f64,
    /// Value-table names, if the signal has a table.
    pub value_names: Vec<String>,
}

/// The survey of a stretch of bus traffic.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Survey {
    pub frames: u64,
    pub span_s: f64,
    pub error_frames: u64,
    pub remote_frames: u64,
    pub ids: Vec<IdSurvey>,
    /// Which signal would serve each bench role, and why; None where nothing fits.
    pub roles: Vec<Role>,
}

/// A bench signal role and the best candidate for it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Role {
    pub role: &'static str,
    pub candidate: Option<(String, String)>,
    pub why: String,
}

fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn is_counter(name: &str) -> bool {
    let n = name.to_ascii_lowercase();
    n.contains("counter") || n.ends_with("cnt") || n == "alive" || n.contains("rolling")
}

/// Surveys `frames` (in arrival order) against `codec`.
pub fn survey(frames: &[TimedFrame], codec: &Codec) -> Survey {
    struct Acc {
        times: Vec<u64>,
        lengths: Vec<u8>,
        fd: bool,
        wrong_length: u64,
        mins: Vec<f64>,
        maxs: Vec<f64>,
        counter: Option<(usize, u64, u64, u64)>,
    }
    let mut by_id: BTreeMap<(u32, bool), Acc> = BTreeMap::new();
    let (mut errors, mut remote) = (0, 0);
    let mut values = Vec::new();
    for f in frames {
        match f.frame.kind {
            FrameKind::Error => {
                errors += 1;
                continue;
            }
            FrameKind::Remote => {
                remote += 1;
                continue;
            }
            FrameKind::Data => {}
        }
        let acc = by_id.entry((f.frame.id, f.frame.extended)).or_insert_with(|| Acc {
            times: Vec::new(),
            lengths: Vec::new(),
            fd: false,
            wrong_length: 0,
            mins: Vec::new(),
            maxs: Vec::new(),
            counter: None,
        });
        acc.times.push(f.t_ns);
        acc.fd |= f.frame.fd;
        if !acc.lengths.contains(&f.frame.len) {
            acc.lengths.push(f.frame.len);
        }
        match codec.decode_frame(&f.frame, &mut values) {
            Ok(m) => {
                if acc.mins.is_empty() {
                    acc.mins = vec![f64::INFINITY; values.len()];
                    acc.maxs = vec![f64::NEG_INFINITY; values.len()];
                    acc.counter = m
                        .signals
                        .iter()
                        .position(|s| is_counter(&s.name) && s.size <= 16)
                        .map(|i| (i, 1u64 << m.signals[i].size, 0, 0));
                }
                for (i, &v) in values.iter().enumerate().filter(|(_, v)| v.is_finite()) {
                    acc.mins[i] = acc.mins[i].min(v);
                    acc.maxs[i] = acc.maxs[i].max(v);
                }
                if let Some((i, modulus, last, ok)) = acc.counter.as_mut() {
                    let raw = m.signals[*i].decode_raw(f.frame.payload()) as u64 % *modulus;
                    if acc.times.len() > 1 && (*last + 1) % *modulus == raw {
                        *ok += 1;
                    }
                    *last = raw;
                }
            }
            Err(crate::can::DecodeError::WrongLength { .. }) => acc.wrong_length += 1,
            Err(_) => {}
        }
    }
    let mut ids = Vec::new();
    for ((id, extended), acc) in by_id {
        let n = acc.times.len() as u64;
        let mut gaps: Vec<u64> = acc.times.windows(2).map(|w| w[1].saturating_sub(w[0])).collect();
        gaps.sort_unstable();
        let span_ns = acc.times.last().unwrap_or(&0) - acc.times.first().unwrap_or(&0);
        let m = codec.message_of(id, extended);
        let signals = m
            .map(|m| {
                m.signals
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| acc.mins.get(*i).is_some_and(|v| v.is_finite()))
                    .map(|(i, s)| SignalSurvey {
                        name: s.name.clone(),
                        unit: s.unit.clone(),
                        min: acc.mins[i],
                        max: acc.maxs[i],
                        value_names: s.values.iter().map(|(_, n)| n.clone()).collect(),
                    })
                    .collect()
            })
            .unwrap_or_default();
        ids.push(IdSurvey {
            id,
            extended,
            frames: n,
            rate_hz: if span_ns > 0 {
                (n - 1) as f64 / (span_ns as f64 * 1e-9)
            } else {
                0.0
            },
            period_ms: percentile(&gaps, 0.5) as f64 * 1e-6,
            jitter_ms: (percentile(&gaps, 0.99).saturating_sub(percentile(&gaps, 0.5))) as f64 * 1e-6,
            lengths: acc.lengths,
            fd: acc.fd,
            message: m.map(|m| m.name.clone()),
            wrong_length: acc.wrong_length,
            counter_steps_ok: acc.counter.filter(|_| n > 1).map(|(.., ok)| ok as f64 / (n - 1) as f64),
            signals,
        });
    }
    let span_s = match (frames.first(), frames.last()) {
        (Some(a), Some(b)) => b.t_ns.saturating_sub(a.t_ns) as f64 * 1e-9,
        _ => 0.0,
    };
    let roles = roles(&ids);
    Survey {
        frames: frames.len() as u64,
        span_s,
        error_frames: errors,
        remote_frames: remote,
        ids,
        roles,
    }
}

/// The signal of a dimension that moved the most (in SI), with its message.
fn most_moving(ids: &[IdSurvey], dim: Dimension) -> Vec<(&IdSurvey, &SignalSurvey, f64)> {
    let mut c: Vec<_> = ids
        .iter()
        .flat_map(|i| i.signals.iter().map(move |s| (i, s)))
        .filter_map(|(i, s)| {
            let (d, k) = to_si(&s.unit)?;
            (d == dim).then_some((i, s, (s.max - s.min) * k))
        })
        .collect();
    c.sort_by(|a, b| b.2.total_cmp(&a.2));
    c
}

fn roles(ids: &[IdSurvey]) -> Vec<Role> {
    let named = |i: &IdSurvey, s: &SignalSurvey| (i.message.clone().unwrap_or_default(), s.name.clone());
    let mut out = Vec::new();
    let pressures = most_moving(ids, Dimension::Pressure);
    out.push(match pressures.first() {
        Some((i, s, range)) if *range > 1e3 => Role {
            role: "pressure",
            candidate: Some(named(i, s)),
            why: format!("moved {:.0} kPa (the largest pressure change)", range / 1e3),
        },
        _ => Role {
            role: "pressure",
            candidate: None,
            why: "no pressure signal moved by 1 kPa or more: charge the cylinder while surveying".into(),
        },
    });
    let positions = most_moving(ids, Dimension::Length);
    for (k, role) in ["upper_position", "lower_position"].into_iter().enumerate() {
        out.push(match positions.get(k) {
            Some((i, s, range)) if *range > 0.05 => Role {
                role,
                candidate: Some(named(i, s)),
                why: format!(
                    "moved {range:.3} m, the {} range of the position signals: check which one is the UAV carriage",
                    if k == 0 { "largest" } else { "second largest" }
                ),
            },
            _ => Role {
                role,
                candidate: None,
                why: "no position signal moved 5 cm or more: fire while surveying".into(),
            },
        });
    }
    let accel = most_moving(ids, Dimension::Acceleration);
    out.push(Role {
        role: "uav_acceleration",
        candidate: accel.first().map(|(i, s, _)| named(i, s)),
        why: accel.first().map_or("no acceleration signal".into(), |(_, _, r)| {
            format!("ranged {r:.1} m/s²")
        }),
    });
    let state = ids
        .iter()
        .flat_map(|i| i.signals.iter().map(move |s| (i, s)))
        .find(|(_, s)| s.value_names.len() >= 3);
    out.push(Role {
        role: "launcher_state",
        candidate: state.map(|(i, s)| named(i, s)),
        why: state.map_or(
            "no signal with a value table of three or more names: release will be detected by motion".into(),
            |(_, s)| format!("values {}", s.value_names.join(", ")),
        ),
    });
    out
}

impl Survey {
    /// A `[signals]` skeleton of the bench config for the candidates found.
    pub fn skeleton(&self) -> String {
        let mut t = String::from("# From launchbench survey: check every line against the launcher's documentation.\n");
        for r in &self.roles {
            match &r.candidate {
                Some((message, signal)) => {
                    let id = self.ids.iter().find(|i| i.message.as_deref() == Some(message.as_str()));
                    let sig = id.and_then(|i| i.signals.iter().find(|s| &s.name == signal));
                    t.push_str(&format!(
                        "\n[signals.{}]   # {}\nmessage = \"{message}\"\nsignal = \"{signal}\"\n",
                        r.role, r.why
                    ));
                    if let Some(s) = sig.filter(|s| !s.unit.is_empty()) {
                        t.push_str(&format!("unit = \"{}\"\n", s.unit));
                    }
                    if let Some(i) = id {
                        if let Some(c) = i.signals.iter().find(|s| is_counter(&s.name)) {
                            t.push_str(&format!("counter = \"{}\"\n", c.name));
                        }
                        if i.period_ms > 0.0 {
                            t.push_str(&format!("period_s = {}\n", (i.period_ms * 1e-3 * 1e6).round() / 1e6));
                        }
                    }
                    if r.role == "launcher_state" {
                        if let Some(s) = sig {
                            t.push_str(&format!(
                                "# its values: {}; map them:\nfiring = []\narmed = []\ncharging = []\nidle = []\n",
                                s.value_names.join(", ")
                            ));
                        }
                    }
                }
                None => t.push_str(&format!("\n# [signals.{}]: {}\n", r.role, r.why)),
            }
        }
        t
    }
}

/// A signal a config maps, as the survey found it (`survey --config`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MappedSignal {
    /// The `[signals]` key.
    pub role: &'static str,
    pub message: String,
    pub signal: String,
    pub frames: u64,
    /// The period the map expects and the median seen (ms; None: nothing seen, or not given).
    pub expected_period_ms: Option<f64>,
    pub period_ms: Option<f64>,
    /// The quantity's range in SI (gauge pressure as the config's atmosphere makes it).
    pub min_si: Option<f64>,
    pub max_si: Option<f64>,
    /// Present and plausible; else what is wrong or unproven.
    pub plausible: bool,
    pub why: String,
}

/// Whether each signal `map` names is on the bus in `frames`, at its period, and plausible: a
/// pressure that moved (a charge), a position that moved (a firing), a state whose values the map
/// lists. `atmospheric_pa` makes an absolute pressure gauge.
pub fn check_map(frames: &[TimedFrame], map: &BusMap, atmospheric_pa: f64) -> Vec<MappedSignal> {
    let codec = map.codec();
    let mut out = Vec::new();
    let mut values = Vec::new();
    for role in MapRole::ALL {
        let Some(b) = map.binding(role) else { continue };
        let m = &codec.messages()[b.message];
        let (mut times, mut lo, mut hi, mut unlisted) = (Vec::new(), f64::INFINITY, f64::NEG_INFINITY, 0u64);
        values.resize(m.signals.len(), 0.0);
        for f in frames.iter().filter(|f| f.frame.kind == FrameKind::Data) {
            let mine = f.frame.id == m.id && f.frame.extended == m.extended;
            if !mine || m.decode_into(f.frame.payload(), &mut values).is_err() {
                continue;
            }
            times.push(f.t_ns);
            if role == MapRole::LauncherState {
                unlisted += map.state_of(&values).is_none() as u64;
                continue;
            }
            let v = b.si(&values)
                - if b.absolute && role == MapRole::Pressure {
                    atmospheric_pa
                } else {
                    0.0
                };
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        let mut gaps: Vec<u64> = times.windows(2).map(|w| w[1].saturating_sub(w[0])).collect();
        gaps.sort_unstable();
        let period_ms = (!gaps.is_empty()).then(|| percentile(&gaps, 0.5) as f64 * 1e-6);
        let expected_period_ms = b.period_ns.map(|p| p as f64 * 1e-6);
        let span = hi - lo;
        let (plausible, why) = if times.is_empty() {
            (false, format!("no {} frame on the bus", m.name))
        } else if let (Some(e), Some(p)) = (expected_period_ms, period_ms) {
            if role != MapRole::LauncherState && (p - e).abs() > 0.25 * e {
                (false, format!("every {p:.3} ms, the map expects {e:.3} ms (period_s)"))
            } else {
                plausibility(role, span, unlisted)
            }
        } else {
            plausibility(role, span, unlisted)
        };
        out.push(MappedSignal {
            role: role.key(),
            message: m.name.clone(),
            signal: m.signals[b.signal].name.clone(),
            frames: times.len() as u64,
            expected_period_ms,
            period_ms,
            min_si: lo.is_finite().then_some(lo),
            max_si: hi.is_finite().then_some(hi),
            plausible,
            why,
        });
    }
    out
}

fn plausibility(role: MapRole, span_si: f64, unlisted: u64) -> (bool, String) {
    match role {
        MapRole::LauncherState if unlisted > 0 => {
            (false, format!("{unlisted} frames with a value the map does not list"))
        }
        MapRole::LauncherState => (true, "every value seen is listed".into()),
        MapRole::Pressure if span_si < 20_000.0 => (
            false,
            format!(
                "moved {:.1} kPa only: charge the cylinder while surveying",
                span_si * 1e-3
            ),
        ),
        MapRole::UpperPosition | MapRole::LowerPosition if span_si < 0.1 => (
            false,
            format!("moved {:.1} mm only: fire while surveying", span_si * 1e3),
        ),
        MapRole::Pressure => (true, format!("moved {:.0} kPa", span_si * 1e-3)),
        MapRole::UpperPosition | MapRole::LowerPosition => (true, format!("moved {:.3} m", span_si)),
        MapRole::AmbientPressure | MapRole::UavAcceleration => (true, "present".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lockstep::Lockstep;

    #[test]
    fn a_firing_of_the_virtual_launcher_is_surveyed_as_the_contract() {
        let cfg = crate::config::reference();
        let opts = crate::launcher::LauncherOptions {
            auto_fire_s: Some(0.6),
            ..Default::default()
        };
        let mut s = Lockstep::new(&cfg, opts);
        s.run_until(1_500_000_000);
        let frames: Vec<TimedFrame> = s
            .records
            .iter()
            .filter_map(|r| match r {
                crate::bench::Record::Raw(f) => Some(*f),
                _ => None,
            })
            .collect();
        let sv = survey(&frames, crate::protocol::codec());
        let enc = sv
            .ids
            .iter()
            .find(|i| i.message.as_deref() == Some("UPPER_ENCODER"))
            .unwrap();
        assert!((enc.rate_hz - 1000.0).abs() < 5.0, "{}", enc.rate_hz);
        assert!((enc.period_ms - 1.0).abs() < 0.01);
        assert!(enc.counter_steps_ok.unwrap() > 0.99, "{:?}", enc.counter_steps_ok);
        let role = |r: &str| sv.roles.iter().find(|x| x.role == r).unwrap().candidate.clone();
        assert_eq!(role("pressure"), Some(("CYL_PRESSURE".into(), "PressureGauge".into())));
        // Which encoder is the carriage cannot be told from ranges alone (the survey says so):
        // both are found, one per role.
        let mut positions = vec![role("upper_position").unwrap().0, role("lower_position").unwrap().0];
        positions.sort();
        assert_eq!(positions, ["LOWER_ENCODER", "UPPER_ENCODER"]);
        assert_eq!(role("launcher_state"), Some(("LAUNCHER_STATE".into(), "State".into())));
        let sk = sv.skeleton();
        assert!(
            sk.contains("[signals.upper_position]") && sk.contains("counter = \"Counter\""),
            "{sk}"
        );
        let parsed: toml::Table = toml::from_str(&sk).unwrap();
        assert!(parsed["signals"]["pressure"]["message"].as_str() == Some("CYL_PRESSURE"));
    }

    #[test]
    fn an_empty_or_unknown_bus_gives_no_candidates_and_says_why() {
        let sv = survey(&[], crate::protocol::codec());
        assert!(sv.ids.is_empty());
        assert!(sv.roles.iter().all(|r| r.candidate.is_none() && !r.why.is_empty()));
        let f = TimedFrame {
            t_ns: 0,
            frame: crate::can::Frame::data(0x1234567, &[1, 2]).unwrap(),
        };
        let sv = survey(&[f, f], crate::protocol::codec());
        assert_eq!(sv.ids.len(), 1);
        assert_eq!(sv.ids[0].message, None);
        assert!(sv.ids[0].extended);
    }

    #[test]
    fn fd_frames_are_said_per_identifier() {
        let frames: Vec<TimedFrame> = (0..10u64)
            .flat_map(|k| {
                [
                    TimedFrame {
                        t_ns: k * 1_000_000,
                        frame: crate::can::Frame::new_data(0x1AB, true, true, &[k as u8; 24]).unwrap(),
                    },
                    TimedFrame {
                        t_ns: k * 1_000_000 + 1,
                        frame: crate::can::Frame::data(0x1AB, &[k as u8; 8]).unwrap(),
                    },
                ]
            })
            .collect();
        let sv = survey(&frames, crate::protocol::codec());
        let fd = sv.ids.iter().find(|i| i.extended).unwrap();
        assert!(fd.fd && fd.lengths == [24] && fd.frames == 10);
        let classic = sv.ids.iter().find(|i| !i.extended).unwrap();
        assert!(!classic.fd);
    }
}
