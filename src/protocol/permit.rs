//! BENCH_PERMIT: the firing-permit heartbeat.
//!
//! Byte 0 bit 0 is the permit, byte 1 low nibble a rolling counter, byte 7 a CRC-8/SAE-J1850
//! (polynomial 0x1D, init 0xFF, final xor 0xFF) over bytes 0–6. The launcher may fire only while
//! valid permits keep coming: a missing (timed out), repeated (counter did not advance) or
//! corrupt (bad CRC) permit means inhibit.

use crate::can::frame::Frame;

use super::ids::BENCH_PERMIT as PERMIT_ID;

/// CRC-8/SAE-J1850 (check value over "123456789": 0x4B).
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x1D } else { crc << 1 };
        }
    }
    crc ^ 0xFF
}

/// The permit frame with `permit` and rolling `counter` (mod 16).
pub fn permit_frame(permit: bool, counter: u8) -> Frame {
    let mut d = [0u8; 8];
    d[0] = permit as u8;
    d[1] = counter & 0x0F;
    d[7] = crc8_sae_j1850(&d[..7]);
    Frame::data(PERMIT_ID, &d).expect("8 bytes")
}

/// What one received permit frame means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PermitCheck {
    Valid,
    /// Valid frame whose permit bit says inhibit.
    Inhibit,
    BadCrc,
    Repeated,
    BadLength,
}

/// The launcher's side: is firing permitted right now?
#[derive(Debug, Clone)]
pub struct PermitWatch {
    timeout_ns: u64,
    last_counter: Option<u8>,
    last_valid_ns: Option<u64>,
}

impl PermitWatch {
    /// `timeout_ns`: how long one valid permit lasts (e.g. 3 periods = 30 ms).
    pub fn new(timeout_ns: u64) -> Self {
        PermitWatch {
            timeout_ns,
            last_counter: None,
            last_valid_ns: None,
        }
    }

    pub fn on_frame(&mut self, t_ns: u64, f: &Frame) -> PermitCheck {
        if f.len != 8 {
            return PermitCheck::BadLength;
        }
        let d = &f.data;
        if crc8_sae_j1850(&d[..7]) != d[7] {
            self.last_valid_ns = None;
            return PermitCheck::BadCrc;
        }
        let counter = d[1] & 0x0F;
        if self.last_counter == Some(counter) {
            self.last_valid_ns = None;
            return PermitCheck::Repeated;
        }
        self.last_counter = Some(counter);
        if d[0] & 1 == 1 {
            self.last_valid_ns = Some(t_ns);
            PermitCheck::Valid
        } else {
            self.last_valid_ns = None;
            PermitCheck::Inhibit
        }
    }

    pub fn permitted(&self, now_ns: u64) -> bool {
        self.last_valid_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.timeout_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
    }

    #[test]
    fn permit_frame_matches_the_dbc_layout() {
        let f = permit_frame(true, 7);
        let codec = crate::protocol::codec().clone();
        let mut out = Vec::new();
        codec.decode_into(PERMIT_ID, f.payload(), &mut out).unwrap();
        assert_eq!(&out[..2], &[1.0, 7.0]);
        assert_eq!(out[2], crc8_sae_j1850(&f.data[..7]) as f64);
    }

    #[test]
    fn missing_repeated_or_corrupt_permits_inhibit() {
        let mut w = PermitWatch::new(30_000_000);
        assert!(!w.permitted(0));
        assert_eq!(w.on_frame(0, &permit_frame(true, 1)), PermitCheck::Valid);
        assert!(w.permitted(20_000_000));
        assert!(!w.permitted(40_000_000), "timed out");
        assert_eq!(w.on_frame(40_000_000, &permit_frame(true, 1)), PermitCheck::Repeated);
        assert!(!w.permitted(40_000_000));
        let mut bad = permit_frame(true, 2);
        bad.data[7] ^= 1;
        assert_eq!(w.on_frame(50_000_000, &bad), PermitCheck::BadCrc);
        assert!(!w.permitted(50_000_000));
        assert_eq!(w.on_frame(60_000_000, &permit_frame(false, 3)), PermitCheck::Inhibit);
        assert!(!w.permitted(60_000_000));
        assert_eq!(w.on_frame(70_000_000, &permit_frame(true, 4)), PermitCheck::Valid);
        assert!(w.permitted(70_000_000));
    }
}
