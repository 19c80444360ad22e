//! FIRE_COMMAND: what the bench (a campaign, the demo's operator) asks of the launcher. Encoded
//! and decoded through the contract's DBC, so the sender and the virtual launcher cannot
//! disagree on its layout.

use super::{codec, ids};
use crate::can::{Frame, FrameKind};

/// FIRE_COMMAND.Command values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    None = 0,
    /// Charge the cylinder to the target pressure (from idle).
    Charge = 1,
    /// Fire (when armed, and only while valid permits arrive).
    Fire = 2,
    /// Vent the cylinder and return to idle (from charging or armed).
    VentAbort = 3,
}

impl Command {
    fn from_raw(v: f64) -> Option<Self> {
        Some(match v as i64 {
            0 => Self::None,
            1 => Self::Charge,
            2 => Self::Fire,
            3 => Self::VentAbort,
            _ => return None,
        })
    }
}

/// One FIRE_COMMAND.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FireCommand {
    pub command: Command,
    /// The charge target (gauge, Pa); 0 for the other commands.
    pub target_pressure_pa: f64,
    /// The payload mounted for this firing (kg; 0: unchanged).
    pub payload_mass_kg: f64,
}

impl FireCommand {
    /// Charge to `target_pressure_pa` with `payload_mass_kg` mounted (0: unchanged).
    pub fn charge(target_pressure_pa: f64, payload_mass_kg: f64) -> Self {
        FireCommand {
            command: Command::Charge,
            target_pressure_pa,
            payload_mass_kg,
        }
    }

    pub fn fire() -> Self {
        Self::bare(Command::Fire)
    }

    pub fn vent_abort() -> Self {
        Self::bare(Command::VentAbort)
    }

    fn bare(command: Command) -> Self {
        FireCommand {
            command,
            target_pressure_pa: 0.0,
            payload_mass_kg: 0.0,
        }
    }

    /// The frame on the bus (values saturate to their fields, as the DBC says).
    pub fn to_frame(&self) -> Frame {
        let m = codec()
            .message(ids::FIRE_COMMAND)
            .expect("FIRE_COMMAND in the contract");
        let data = m.encode(&[self.command as u8 as f64, self.target_pressure_pa, self.payload_mass_kg]);
        Frame::data(ids::FIRE_COMMAND, &data[..m.len as usize]).expect("8 bytes")
    }

    /// The command in a frame; None for another message, a bad length or an unknown command.
    pub fn from_frame(f: &Frame) -> Option<Self> {
        if f.kind != FrameKind::Data || f.id != ids::FIRE_COMMAND {
            return None;
        }
        let mut v = Vec::with_capacity(3);
        codec().decode_frame(f, &mut v).ok()?;
        Some(FireCommand {
            command: Command::from_raw(v[0])?,
            target_pressure_pa: v[1],
            payload_mass_kg: v[2],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn layout_is_the_dbc_one() {
        let f = FireCommand::charge(531_000.0, 20.0).to_frame();
        assert_eq!(f.id, 0x0F0);
        assert_eq!(f.data[0], 1);
        assert_eq!(
            f32::from_le_bytes([f.data[1], f.data[2], f.data[3], f.data[4]]),
            531_000.0
        );
        assert_eq!(u16::from_le_bytes([f.data[5], f.data[6]]), 2000);
        assert_eq!(FireCommand::fire().to_frame().data[0], 2);
        assert_eq!(FireCommand::vent_abort().to_frame().data[0], 3);
    }

    #[test]
    fn other_frames_are_not_commands() {
        assert_eq!(FireCommand::from_frame(&Frame::data(0x0F0, &[1, 0, 0]).unwrap()), None);
        assert_eq!(FireCommand::from_frame(&Frame::data(0x0F1, &[1; 8]).unwrap()), None);
        assert_eq!(
            FireCommand::from_frame(&Frame::data(0x0F0, &[9, 0, 0, 0, 0, 0, 0, 0]).unwrap()),
            None
        );
    }

    proptest! {
        #[test]
        fn round_trip(cmd in 0u8..4, target in 0.0f64..2.0e6, mass_centi in 0u16..u16::MAX) {
            let command = Command::from_raw(cmd as f64).unwrap();
            let c = FireCommand { command, target_pressure_pa: target, payload_mass_kg: mass_centi as f64 * 0.01 };
            let back = FireCommand::from_frame(&c.to_frame()).unwrap();
            prop_assert_eq!(back.command, command);
            prop_assert_eq!(back.target_pressure_pa, target as f32 as f64);
            prop_assert!((back.payload_mass_kg - c.payload_mass_kg).abs() < 0.005);
        }
    }
}
