//! What a haptic device gives and takes, whatever its backend: the stylus's pose, velocity and
//! buttons in, a force out, and the device's facts from which every limit is derived.
//!
//! A [`Device`] is driven one frame at a time by the servo tick: [`Device::read`] begins the frame,
//! [`Device::write`] ends it. Neither may allocate, lock or block beyond the device call itself.

use nalgebra::{UnitQuaternion, Vector3};

/// Stylus button 1 (fits or removes the saline syringe).
pub const BUTTON_1: u8 = 1 << 0;
/// Stylus button 2 (held: presses the plunger).
pub const BUTTON_2: u8 = 1 << 1;

/// `v` rounded to a multiple of `step` (a power of ten, at most 1): the resolution the loop works,
/// records and sends at. Scaled to an integer and divided by the exact power of ten, the result
/// is the double nearest the decimal, which JSON prints as that decimal's few digits. A value
/// too large to scale is returned as it is.
pub fn round_to(v: f64, step: f64) -> f64 {
    let per_unit = (1.0 / step).round();
    let r = (v * per_unit).round() / per_unit;
    if r.is_finite() { r } else { v }
}

/// The stylus as the device reports it in one frame, in the device's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceState {
    /// The stylus tip (the needle tip), mm.
    pub position_mm: Vector3<f64>,
    /// The gimbal's orientation; the stylus points along this rotation's -Z axis.
    pub rotation: UnitQuaternion<f64>,
    /// The tip's velocity, mm/s.
    pub velocity_mm_s: Vector3<f64>,
    /// Buttons held, as [`BUTTON_1`] | [`BUTTON_2`] bits.
    pub buttons: u8,
    /// The hottest motor's temperature, 0 (cold) to 1 (the device's own limit), if reported.
    pub motor_temperature: Option<f64>,
}

impl DeviceState {
    /// The stylus's pointing direction (hub to tip), a unit vector.
    pub fn direction(&self) -> Vector3<f64> {
        self.rotation * Vector3::new(0.0, 0.0, -1.0)
    }

    /// The state at the resolution the loop works and records at: position to 0.1 um,
    /// velocity to 10 um/s, the rotation's coordinates to 1e-7 and the temperature to 1e-4.
    ///
    /// Far below what any Touch resolves (about 55 um), and it lets a recording hold every frame
    /// exactly in a few decimal digits, so that a replay is bit for bit the session it records
    /// and a minute of recording stays small. Idempotent: a quantized state quantizes to itself.
    pub fn quantized(&self) -> Self {
        let q = round_to;
        let c = self.rotation.coords;
        let quat =
            nalgebra::Quaternion::new(q(c.w, 1e-7), q(c.x, 1e-7), q(c.y, 1e-7), q(c.z, 1e-7));
        Self {
            position_mm: self.position_mm.map(|v| q(v, 1e-4)),
            // Off the unit sphere by at most 2e-7: the model normalizes the direction it is given.
            rotation: UnitQuaternion::new_unchecked(quat),
            velocity_mm_s: self.velocity_mm_s.map(|v| q(v, 1e-2)),
            buttons: self.buttons,
            motor_temperature: self.motor_temperature.map(|t| q(t, 1e-4)),
        }
    }

    /// A stylus at rest at `position_mm`, pointing along `rotation`'s -Z.
    pub fn at_rest(position_mm: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self {
            position_mm,
            rotation,
            velocity_mm_s: Vector3::zeros(),
            buttons: 0,
            motor_temperature: None,
        }
    }
}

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
    /// Whether the saline syringe was fitted.
    pub syringe_fitted: Option<bool>,
    /// Whether the plunger was pressed.
    pub plunger_pressed: Option<bool>,
    /// The sliders, when they changed at this frame.
    pub influences: Option<tuohy_model::Influences>,
    /// Whether the stylus felt the patient's surface instead of the needle model.
    pub palpating: Option<bool>,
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
