//! Haptic devices and the servo loop: the only part of the gateway that touches the device.
//!
//! The loop knows the model and the device; the rest of the gateway knows the loop only through
//! its queues ([`servo`]). Nothing on the servo thread allocates, locks or does I/O beyond the
//! device call.

pub mod clock;
pub mod device;
pub mod render;
pub mod replay;
pub mod rt;
pub mod servo;
pub mod sim;
pub mod stats;
pub mod syringe;
pub mod touch;

pub use device::{
    BUTTON_1, BUTTON_2, Device, DeviceCommand, DeviceError, DeviceFacts, DeviceState,
    RecordedInputs,
};
