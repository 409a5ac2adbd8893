//! The host ↔ MCU link (proto/mcu.proto, specified in proto/README.md).
//!
//! Split as Klipper splits host and MCU duties: the host (this daemon) runs
//! the policy, the supervisor and everything networked; the MCU does PWM, the
//! fan pin, the thermistor ADC, its own over-temperature cutoff and a dead-man
//! timer that turns the heater off and the fan on if the host goes quiet.
//!
//! - [`frame`]: COBS + CRC-16 framing with resynchronisation on the next delimiter;
//! - [`pb`]: the protobuf messages generated from `proto/mcu.proto` (prost, via protox).

pub mod emulator;
pub mod frame;
pub mod link;
pub mod pty;

/// Messages generated from `proto/mcu.proto`.
#[allow(clippy::all, missing_docs)]
pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/smagrip.mcu.v1.rs"));
}

/// The protocol version this host speaks.
pub const PROTOCOL_VERSION: u32 = 1;

/// `fault_flags` bits.
pub mod fault_flags {
    pub const DEADMAN: u32 = 1 << 0;
    pub const OVER_TEMPERATURE: u32 = 1 << 1;
    pub const SENSOR_OPEN: u32 = 1 << 2;
    pub const SENSOR_SHORT: u32 = 1 << 3;
}

/// `capabilities` bits.
pub mod capabilities {
    pub const DUTY_FAN: u32 = 1 << 0;
    pub const FAN: u32 = 1 << 1;
}
