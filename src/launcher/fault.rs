//! The virtual launcher's faults: what each does, and the `--fault SPEC` syntax that names one
//! (parsed here, refused with a message saying what is allowed).

use std::fmt;
use std::str::FromStr;

/// A fault of the virtual launcher, active in `[start_s, end_s)` of launcher time, or (with
/// `firing`) from the N-th charge command to the next one only.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    pub start_s: f64,
    pub end_s: f64,
    /// Only during the N-th firing (1-based, counted by charge commands): for campaigns.
    pub firing: Option<u32>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Cylinder leak: the charge decays by `rate_per_s` (fraction per second).
    Leak { rate_per_s: f64 },
    /// Extra Coulomb friction on the upper slider.
    Friction { extra_n: f64 },
    /// Piston efficiency multiplied by `factor`.
    Efficiency { factor: f64 },
    /// Drive cable slipping through its clamp at `rate_mps`.
    CableSlip { rate_mps: f64 },
    /// The encoder sends nothing.
    EncoderDropout { upper: bool },
    /// The encoder repeats its last value.
    EncoderStuck { upper: bool },
    /// The pressure sensor reads `bias_pa` high.
    PressureBias { bias_pa: f64 },
    /// Every `every`-th sensor frame skips a counter value.
    CounterSkip { every: u32 },
    /// Frames of UPPER_ENCODER's id with 3 data bytes, at `rate_hz`.
    WrongLength { rate_hz: f64 },
    /// Frames of an id no DBC defines (0x3AB), at `rate_hz`.
    UnknownId { rate_hz: f64 },
    /// Controller error frames (RX warning), at `rate_hz`.
    ErrorFrames { rate_hz: f64 },
    /// Nothing at all is sent.
    Silence,
}

/// The `--fault` syntax, for `--help`.
pub const FAULT_HELP: &str = "\
Faults (--fault KIND[:key=value,...]); every fault takes start=S and end=S (launcher seconds, default 0 and forever),
or firing=N: only from the N-th charge command to the next (a campaign's N-th trial).
  leak:rate=0.5            cylinder leak, charge fraction lost per second
  friction:n=300           extra friction on the upper slider, N
  efficiency:factor=0.8    piston efficiency multiplied by factor
  cable-slip:rate=0.2      drive cable slips through its clamp, m/s
  encoder-dropout:which=upper|lower   the encoder goes silent
  encoder-stuck:which=upper|lower     the encoder repeats its last value
  pressure-bias:pa=20000   the pressure sensor reads high by pa
  counter-skip:every=50    every N-th sensor frame skips a counter value
  wrong-length:rate=100    frames of 0x110 with 3 bytes, per second
  unknown-id:rate=100      frames of id 0x3AB, per second
  error-frames:rate=10     controller error frames, per second
  silence                  nothing is sent";

impl FromStr for Fault {
    type Err = String;
    fn from_str(spec: &str) -> Result<Self, String> {
        let (kind, args) = spec.split_once(':').unwrap_or((spec, ""));
        let mut params = std::collections::BTreeMap::new();
        for kv in args.split(',').filter(|s| !s.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("fault `{spec}`: `{kv}` is not key=value"))?;
            params.insert(k.trim().to_string(), v.trim().to_string());
        }
        let firing = match params.remove("firing") {
            None => None,
            Some(v) => Some(
                v.parse::<u32>()
                    .ok()
                    .filter(|&n| n >= 1)
                    .ok_or_else(|| format!("fault `{spec}`: firing={v} is not a firing number (1, 2, …)"))?,
            ),
        };
        let mut take_num = |key: &str, default: Option<f64>| -> Result<f64, String> {
            match params.remove(key) {
                Some(v) => v
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("fault `{spec}`: {key}={v} is not a number")),
                None => default.ok_or_else(|| format!("fault `{spec}`: needs {key}=...")),
            }
        };
        let start_s = take_num("start", Some(if firing.is_some() { f64::INFINITY } else { 0.0 }))?;
        let end_s = take_num("end", Some(f64::INFINITY))?;
        let positive = |x: f64, what: &str| {
            if x > 0.0 {
                Ok(x)
            } else {
                Err(format!("fault `{spec}`: {what} must be > 0"))
            }
        };
        let kind = match kind {
            "leak" => FaultKind::Leak {
                rate_per_s: positive(take_num("rate", None)?, "rate")?,
            },
            "friction" => FaultKind::Friction {
                extra_n: positive(take_num("n", None)?, "n")?,
            },
            "efficiency" => {
                let f = take_num("factor", None)?;
                if !(0.0..=1.0).contains(&f) {
                    return Err(format!("fault `{spec}`: factor must be in [0, 1]"));
                }
                FaultKind::Efficiency { factor: f }
            }
            "cable-slip" => FaultKind::CableSlip {
                rate_mps: positive(take_num("rate", None)?, "rate")?,
            },
            "encoder-dropout" | "encoder-stuck" => {
                let upper = match params.remove("which").as_deref() {
                    Some("upper") | None => true,
                    Some("lower") => false,
                    Some(w) => return Err(format!("fault `{spec}`: which={w}: upper or lower")),
                };
                if kind == "encoder-dropout" {
                    FaultKind::EncoderDropout { upper }
                } else {
                    FaultKind::EncoderStuck { upper }
                }
            }
            "pressure-bias" => FaultKind::PressureBias {
                bias_pa: take_num("pa", None)?,
            },
            "counter-skip" => FaultKind::CounterSkip {
                every: positive(take_num("every", None)?, "every")?.round() as u32,
            },
            "wrong-length" => FaultKind::WrongLength {
                rate_hz: positive(take_num("rate", None)?, "rate")?,
            },
            "unknown-id" => FaultKind::UnknownId {
                rate_hz: positive(take_num("rate", None)?, "rate")?,
            },
            "error-frames" => FaultKind::ErrorFrames {
                rate_hz: positive(take_num("rate", None)?, "rate")?,
            },
            "silence" => FaultKind::Silence,
            other => return Err(format!("unknown fault `{other}`; kinds:\n{FAULT_HELP}")),
        };
        if let Some(k) = params.keys().next() {
            return Err(format!("fault `{spec}`: unknown parameter `{k}`"));
        }
        if firing.is_some() && (start_s.is_finite() || end_s.is_finite()) {
            return Err(format!("fault `{spec}`: firing=N and start/end exclude each other"));
        }
        if firing.is_none() && end_s <= start_s {
            return Err(format!("fault `{spec}`: end must be after start"));
        }
        Ok(Fault {
            kind,
            start_s,
            end_s,
            firing,
        })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.firing {
            Some(n) => write!(f, "{:?} in firing {n}", self.kind),
            None => write!(f, "{:?} in [{}, {}) s", self.kind, self.start_s, self.end_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse_and_refuse_nonsense() {
        let f: Fault = "leak:rate=0.5,start=0.7,end=1.2".parse().unwrap();
        assert_eq!(
            f,
            Fault {
                kind: FaultKind::Leak { rate_per_s: 0.5 },
                start_s: 0.7,
                end_s: 1.2,
                firing: None,
            }
        );
        let f: Fault = "friction:n=400,firing=2".parse().unwrap();
        assert_eq!(f.firing, Some(2));
        assert!("friction:n=400,firing=2,start=1".parse::<Fault>().is_err());
        assert!("friction:n=400,firing=0".parse::<Fault>().is_err());
        assert!("encoder-stuck:which=lower".parse::<Fault>().is_ok());
        assert!("silence".parse::<Fault>().is_ok());
        for bad in [
            "leak",
            "leak:rate=-1",
            "nope",
            "leak:rate=1,colour=red",
            "friction:n=10,start=2,end=1",
            "encoder-dropout:which=middle",
        ] {
            assert!(bad.parse::<Fault>().is_err(), "{bad}");
        }
    }
}
