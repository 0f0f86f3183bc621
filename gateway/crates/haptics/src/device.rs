//! What a haptic device gives and takes, whatever its backend: the stylus's pose, velocity and
//! buttons in, a force out, and the device's facts from which every limit is derived.
//!
//! A [`Device`] is driven one frame at a time by the servo tick: [`Device::read`] begins the frame,
//! [`Device::write`] ends it. Neither may allocate, lock or block beyond the device call itself.

use nalgebra::{UnitQuaternion, Vector3};

pub use tuohy_tick::device::{BUTTON_1, BUTTON_2, DeviceState, round_to};

/// A device's facts, read once when it is opened. Every force and stiffness limit comes from here.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceFacts {
    /// The backend: `sim`, `touch` or `replay`.
    pub backend: &'static str,
    /// The model name the device reports.
    pub model: String,
    /// The serial number the device reports.
    pub serial: String,
    /// The peak force the device can render, N.
    pub nominal_max_force_n: f64,
    /// The force it can render indefinitely, N.
    pub max_continuous_force_n: f64,
    /// The highest stiffness it renders stably, N/mm.
    pub max_stiffness_n_per_mm: f64,
    /// The highest damping it renders stably, N s/mm.
    pub max_damping_n_s_per_mm: f64,
    /// The usable workspace's corners, mm, in the device frame.
    pub workspace_min_mm: Vector3<f64>,
    /// See `workspace_min_mm`.
    pub workspace_max_mm: Vector3<f64>,
    /// Input and output degrees of freedom.
    pub dof_in: u8,
    /// See `dof_in`.
    pub dof_out: u8,
    /// Whether the device's own clock drives the servo loop (OpenHaptics' scheduler) rather than
    /// ours.
    pub owns_clock: bool,
}

/// A device failure, by class: each class is handled differently by the servo loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// The force could not be rendered (too large, or the device's safety tripped): zero force,
    /// re-engage once the user has let the force fall.
    #[error("force error: {0}")]
    /// The payload is static (the error's name): a force error can repeat every frame while
    /// it lasts, and the servo thread must not allocate for it.
    Force(&'static str),
    /// Communication or scheduler failure: stop and report.
    #[error("device failure: {0}")]
    Fatal(String),
    /// A recording or script has ended: stop cleanly.
    #[error("end of input")]
    Ended,
}

/// A haptic device, one frame at a time.
pub trait Device: Send {
    /// The device's facts.
    fn facts(&self) -> &DeviceFacts;

    /// Begins a frame at `t_ns` (the loop's clock) and reads the stylus.
    fn read(&mut self, t_ns: u64) -> Result<DeviceState, DeviceError>;

    /// Ends the frame, rendering `force_n` (device frame). Called once after every successful
    /// read, with zero force when the loop has nothing to render.
    fn write(&mut self, force_n: Vector3<f64>) -> Result<(), DeviceError>;

    /// A command for the device itself (the simulated hand's target); others ignore it.
    fn command(&mut self, _command: &DeviceCommand) {}

    /// For a recording played back: the loop's own state as it was at the frame just read
    /// (syringe, plunger, sliders), which the loop takes instead of its own. Live devices have
    /// none.
    fn recorded_inputs(&self) -> RecordedInputs {
        RecordedInputs::default()
    }
}

/// The loop's state at a recorded frame, as [`Device::recorded_inputs`] gives it back.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RecordedInputs {
    /// Whether the syringe was fitted.
    pub syringe_fitted: Option<bool>,
    /// What it held (recordings before the physical syringe have none: saline).
    pub syringe_contents: Option<tuohy_model::syringe::Contents>,
    /// Whether the plunger was pressed.
    pub plunger_pressed: Option<bool>,
    /// The sliders, when they changed at this frame.
    pub influences: Option<tuohy_model::Influences>,
    /// Whether the stylus felt the patient's surface instead of the needle model.
    pub palpating: Option<bool>,
    /// The syringe's device at this frame, where a second device held the plunger.
    pub syringe_device: Option<DeviceState>,
    /// How hard the simulated thumb pressed, where the recording says (a full press otherwise).
    pub thumb_press: Option<f64>,
}

/// Commands that only some backends act on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DeviceCommand {
    /// Where the simulated hand wants the needle tip (patient frame) and which way it points,
    /// with its buttons (keyboard, mouse or gamepad from the browser).
    HandTarget {
        /// Target tip position, mm.
        position_mm: Vector3<f64>,
        /// Target orientation.
        rotation: UnitQuaternion<f64>,
        /// Buttons held.
        buttons: u8,
    },
}
