//! The host ↔ MCU link (proto/mcu.proto, specified in proto/README.md).
//!
//! Split as Klipper splits host and MCU duties: the host (this daemon) runs
//! the policy, the supervisor and everything networked; the MCU does PWM, the
//! fan pin, the thermistor ADC, its own over-temperature cutoff and a dead-man
//! timer that turns the heater off and the fan on if the host goes quiet.
//!
//! - [`frame`]: COBS + CRC-16 framing with resynchronisation on the next delimiter;
//! - [`pb`]: the protobuf messages generated from `proto/mcu.proto` (prost, via protox).
//!
//! Both come from `firmware/core` (`smagrip-mcu-core`, `no_std`): one implementation for the
//! host and the board, not a copy.

pub mod emulator;
pub mod link;
pub mod pty;

pub use smagrip_mcu_core::{PROTOCOL_VERSION, capabilities, fault_flags, frame, pb};
