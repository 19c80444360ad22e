//! BENCH_STATUS: the bench's verdict, flag bits and residuals, sent every 10 ms.

use super::{codec, ids};
use crate::can::Frame;

/// A verdict: BENCH_STATUS.Verdict values 0–3, and `Invalid`, a trial's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Idle = 0,
    Ok = 1,
    Warn = 2,
    Abort = 3,
    /// Not judged: the sensors could not support the trial's figures (a `measurement_invalid`
    /// flag). Above every other: an abort raised on such a stretch is no judgement either.
    /// A trial's verdict only; the bus has no value for it and carries warn
    /// ([`Verdict::wire_value`]), so the DBC, its golden fixture and every receiver stay as they are.
    Invalid = 4,
}

impl Verdict {
    /// The BENCH_STATUS.Verdict value (the DBC's 0–3): `Invalid` goes out as warn.
    pub fn wire_value(self) -> u8 {
        match self {
            Verdict::Invalid => Verdict::Warn as u8,
            v => v as u8,
        }
    }
}

/// The bench's period for BENCH_STATUS and BENCH_PERMIT (the DBC's `GenMsgCycleTime`, 10 ms).
pub const STATUS_PERIOD_NS: u64 = 10_000_000;

/// One BENCH_STATUS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchStatus {
    pub verdict: Verdict,
    /// `flag_bits` of the monitor, session and trial together.
    pub flags: u16,
    pub velocity_residual_mps: f64,
    pub acceleration_residual_mps2: f64,
    /// Rolling counter, 0–15.
    pub counter: u8,
}

impl BenchStatus {
    /// The frame on the bus (residuals saturate to their fields; NaN sends 0).
    pub fn to_frame(&self) -> Frame {
        let m = codec()
            .message(ids::BENCH_STATUS)
            .expect("BENCH_STATUS in the contract");
        let data = m.encode(&[
            self.verdict.wire_value() as f64,
            self.flags as f64,
            self.velocity_residual_mps,
            self.acceleration_residual_mps2,
            self.counter as f64,
        ]);
        Frame::data(ids::BENCH_STATUS, &data[..m.len as usize]).expect("8 bytes")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_decodes_through_the_dbc() {
        let f = BenchStatus {
            verdict: Verdict::Warn,
            flags: 0x0104,
            velocity_residual_mps: -1.25,
            acceleration_residual_mps2: 12.3,
            counter: 7,
        }
        .to_frame();
        let mut v = Vec::new();
        codec().decode_into(f.id, f.payload(), &mut v).unwrap();
        assert_eq!(v, vec![2.0, 260.0, -1.25, 12.3, 7.0]);
    }

    #[test]
    fn invalid_goes_out_as_warn_inside_the_dbc_range() {
        let f = BenchStatus {
            verdict: Verdict::Invalid,
            flags: 0,
            velocity_residual_mps: 0.0,
            acceleration_residual_mps2: 0.0,
            counter: 0,
        }
        .to_frame();
        let mut v = Vec::new();
        codec().decode_into(f.id, f.payload(), &mut v).unwrap();
        assert_eq!(v[0], Verdict::Warn as u8 as f64);
    }
}
