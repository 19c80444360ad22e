//! Classification of SocketCAN error frames (`linux/can/error.h`).
//!
//! The kernel reports bus problems as frames with `CAN_ERR_FLAG` set: the error *class* bits
//! are in the identifier, the details in the data bytes (controller status in byte 1, protocol
//! violation in bytes 2–3, transceiver in byte 4, error counters in bytes 6–7). One frame may
//! carry several classes at once (e.g. controller problem + bus error), so every class bit is
//! decoded; reading the frame as one single error kind loses the rest.

use super::frame::Frame;

/// Error class bits of the identifier.
pub mod class {
    pub const TX_TIMEOUT: u32 = 0x001;
    pub const LOST_ARBITRATION: u32 = 0x002;
    pub const CONTROLLER: u32 = 0x004;
    pub const PROTOCOL: u32 = 0x008;
    pub const TRANSCEIVER: u32 = 0x010;
    pub const NO_ACK: u32 = 0x020;
    pub const BUS_OFF: u32 = 0x040;
    pub const BUS_ERROR: u32 = 0x080;
    pub const RESTARTED: u32 = 0x100;
    pub const COUNTERS: u32 = 0x200;
}

/// Controller status bits (data byte 1).
pub mod controller {
    pub const RX_OVERFLOW: u8 = 0x01;
    pub const TX_OVERFLOW: u8 = 0x02;
    pub const RX_WARNING: u8 = 0x04;
    pub const TX_WARNING: u8 = 0x08;
    pub const RX_PASSIVE: u8 = 0x10;
    pub const TX_PASSIVE: u8 = 0x20;
    pub const ACTIVE: u8 = 0x40;
}

/// What one error frame says.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct BusError {
    pub classes: Vec<&'static str>,
    pub controller: Vec<&'static str>,
    pub bus_off: bool,
    pub error_passive: bool,
    pub protocol_type: u8,
    pub protocol_location: u8,
    pub transceiver: u8,
    pub tx_error_count: u8,
    pub rx_error_count: u8,
}

const CLASS_NAMES: [(u32, &str); 10] = [
    (class::TX_TIMEOUT, "tx_timeout"),
    (class::LOST_ARBITRATION, "lost_arbitration"),
    (class::CONTROLLER, "controller"),
    (class::PROTOCOL, "protocol"),
    (class::TRANSCEIVER, "transceiver"),
    (class::NO_ACK, "no_ack"),
    (class::BUS_OFF, "bus_off"),
    (class::BUS_ERROR, "bus_error"),
    (class::RESTARTED, "restarted"),
    (class::COUNTERS, "counters"),
];

const CONTROLLER_NAMES: [(u8, &str); 7] = [
    (controller::RX_OVERFLOW, "rx_overflow"),
    (controller::TX_OVERFLOW, "tx_overflow"),
    (controller::RX_WARNING, "rx_warning"),
    (controller::TX_WARNING, "tx_warning"),
    (controller::RX_PASSIVE, "rx_passive"),
    (controller::TX_PASSIVE, "tx_passive"),
    (controller::ACTIVE, "active"),
];

/// Decodes an error frame (its id holds the class bits, without `CAN_ERR_FLAG`).
pub fn classify(f: &Frame) -> BusError {
    let d = &f.data;
    let classes = CLASS_NAMES
        .iter()
        .filter(|(b, _)| f.id & b != 0)
        .map(|(_, n)| *n)
        .collect();
    let ctrl = if f.id & class::CONTROLLER != 0 { d[1] } else { 0 };
    BusError {
        classes,
        controller: CONTROLLER_NAMES
            .iter()
            .filter(|(b, _)| ctrl & b != 0)
            .map(|(_, n)| *n)
            .collect(),
        bus_off: f.id & class::BUS_OFF != 0,
        error_passive: ctrl & (controller::RX_PASSIVE | controller::TX_PASSIVE) != 0,
        protocol_type: if f.id & class::PROTOCOL != 0 { d[2] } else { 0 },
        protocol_location: if f.id & class::PROTOCOL != 0 { d[3] } else { 0 },
        transceiver: if f.id & class::TRANSCEIVER != 0 { d[4] } else { 0 },
        tx_error_count: if f.id & class::COUNTERS != 0 || ctrl != 0 {
            d[6]
        } else {
            0
        },
        rx_error_count: if f.id & class::COUNTERS != 0 || ctrl != 0 {
            d[7]
        } else {
            0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(id: u32, data: [u8; 8]) -> Frame {
        Frame::error(id, data)
    }

    #[test]
    fn combined_classes_are_all_kept() {
        // Controller problem (TX passive) + bus error + protocol violation in one frame.
        let e = classify(&err(
            class::CONTROLLER | class::BUS_ERROR | class::PROTOCOL,
            [0, controller::TX_PASSIVE, 0x08, 0x0A, 0, 0, 130, 5],
        ));
        assert_eq!(e.classes, vec!["controller", "protocol", "bus_error"]);
        assert_eq!(e.controller, vec!["tx_passive"]);
        assert!(e.error_passive && !e.bus_off);
        assert_eq!(
            (e.protocol_type, e.protocol_location, e.tx_error_count, e.rx_error_count),
            (0x08, 0x0A, 130, 5)
        );
    }

    #[test]
    fn bus_off_alone() {
        let e = classify(&err(class::BUS_OFF, [0; 8]));
        assert!(e.bus_off && !e.error_passive);
        assert_eq!(e.classes, vec!["bus_off"]);
    }
}
