//! The MCU side of the smagrip host ↔ MCU link, `no_std`: the code the host tests is the code
//! the board runs (Klipper's rule).
//!
//! - [`frame`]: COBS + CRC-16 framing with resynchronisation on the next delimiter — the one
//!   implementation, used by the host's serial backend and emulator as well;
//! - [`pb`]: the protobuf messages generated from `proto/mcu.proto`;
//! - [`firmware`]: the firmware's behaviour (commands, dead-man, cutoff, thermistor faults,
//!   samples) behind a small [`firmware::Board`] trait — run by the board crate on the chip and
//!   by `smagrip mcu-emulator` on the host;
//! - [`thermistor`]: ADC counts → °C (divider + Beta), shared with the host's plant model.
//!
//! Needs `alloc` (prost's messages own their bytes); the board gives it a small heap. The `std`
//! feature (the host's) only swaps libm for the platform's float functions.

#![no_std]

extern crate alloc;

pub mod firmware;
pub mod frame;
pub mod thermistor;

#[cfg(feature = "std")]
extern crate std;

/// The float functions `core` lacks: the platform's with `std` (the host: bit-identical to its
/// plant model before this crate existed), libm's on the chip.
#[cfg(feature = "std")]
mod float {
    pub fn ln(x: f64) -> f64 {
        x.ln()
    }
    pub fn exp(x: f64) -> f64 {
        x.exp()
    }
    pub fn round(x: f64) -> f64 {
        x.round()
    }
}
#[cfg(not(feature = "std"))]
mod float {
    pub use libm::{exp, log as ln, round};
}

/// Messages generated from `proto/mcu.proto`.
#[allow(clippy::all, missing_docs)]
pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/smagrip.mcu.v1.rs"));
}

/// The protocol version this code speaks.
pub const PROTOCOL_VERSION: u32 = 2;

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
