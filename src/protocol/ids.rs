//! Every message ID of the built-in contract, and nowhere else in the code. The DBC carries the
//! same numbers; a unit test holds the two together.

/// LAUNCHER_STATE: state machine, safety pin, UAV released (launcher → bench, 20 ms).
pub const LAUNCHER_STATE: u32 = 0x100;
/// CYL_PRESSURE: cylinder gauge pressure, IEEE float (pressure sensor → bench, 1 ms).
pub const CYL_PRESSURE: u32 = 0x101;
/// AMBIENT: atmospheric pressure (Motorola) and air temperature (launcher → bench, 100 ms).
pub const AMBIENT: u32 = 0x102;
/// UPPER_ENCODER: the UAV carriage's position along the rail (encoder → bench, 1 ms).
pub const UPPER_ENCODER: u32 = 0x110;
/// LOWER_ENCODER: the lower slider's position (encoder → bench, 1 ms).
pub const LOWER_ENCODER: u32 = 0x111;
/// UAV_ACCEL: the UAV's IMU along the rail (IMU → bench, 1 ms).
pub const UAV_ACCEL: u32 = 0x120;
/// FIRE_COMMAND: charge, fire, vent (bench or operator → launcher, on event).
pub const FIRE_COMMAND: u32 = 0x0F0;
/// BENCH_STATUS: verdict, flags, residuals (bench → launcher, 10 ms).
pub const BENCH_STATUS: u32 = 0x200;
/// BENCH_PERMIT: the firing-permit heartbeat (bench → launcher, 10 ms).
pub const BENCH_PERMIT: u32 = 0x201;

/// The launcher's periodic messages, in the order the virtual launcher sends a tick's frames.
pub const LAUNCHER_PERIODIC: [u32; 6] = [
    LAUNCHER_STATE,
    CYL_PRESSURE,
    AMBIENT,
    UPPER_ENCODER,
    LOWER_ENCODER,
    UAV_ACCEL,
];

/// The sensors dated on a sample clock (their silences are sensor faults).
pub const CLOCKED_SENSORS: [u32; 3] = [CYL_PRESSURE, UPPER_ENCODER, LOWER_ENCODER];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dbc_names_every_id() {
        let c = super::super::codec();
        for (id, name) in [
            (LAUNCHER_STATE, "LAUNCHER_STATE"),
            (CYL_PRESSURE, "CYL_PRESSURE"),
            (AMBIENT, "AMBIENT"),
            (UPPER_ENCODER, "UPPER_ENCODER"),
            (LOWER_ENCODER, "LOWER_ENCODER"),
            (UAV_ACCEL, "UAV_ACCEL"),
            (FIRE_COMMAND, "FIRE_COMMAND"),
            (BENCH_STATUS, "BENCH_STATUS"),
            (BENCH_PERMIT, "BENCH_PERMIT"),
        ] {
            assert_eq!(c.message(id).map(|m| m.name.as_str()), Some(name), "0x{id:X}");
        }
        assert_eq!(c.messages().len(), 9, "a message of the DBC has no constant here");
    }
}
