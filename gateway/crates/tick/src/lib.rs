//! What one servo tick records and feels, as types alone: the stylus's state
//! ([`device::DeviceState`]), the tick's record ([`Sample`]) and a surface the stylus can feel
//! ([`Surface`]). The device crate (`tuohy-haptics`, with its FFI) fills them; the trainer and
//! the wire contract read them without compiling it.

pub mod device;

use nalgebra::Vector3;
use tuohy_model::syringe::{Contents, SyringeOutput};
use tuohy_model::{Influences, ModelOutput};

use crate::device::DeviceState;

/// One tick's record: everything the HUD, the recorder and the trainer need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The tick's number since the loop started.
    pub tick: u64,
    /// When the tick started, ns (the loop's clock).
    pub t_ns: u64,
    /// The time since the previous tick that the model was stepped by, ns.
    pub dt_ns: u64,
    /// Which model stepped: 0 for the one the loop started with, then one more for every model
    /// swapped in (so a session's samples are told from the previous patient's).
    pub model_generation: u32,
    /// The sliders in force.
    pub influences: Influences,
    /// The stylus as the device reported it (device frame), at the loop's resolution
    /// ([`DeviceState::quantized`]).
    pub device: DeviceState,
    /// The needle tip as drawn, patient frame, mm: the device's tip, or where the spine's bone
    /// stopped it (the model's proxy); the device's own position is in [`Sample::device`].
    pub tip_mm: Vector3<f64>,
    /// The model's output: depth, layer, stage, forces and their parts, pressure, events, flags.
    pub model: ModelOutput,
    /// The force sent to the device, device frame, N.
    pub rendered_force_n: Vector3<f64>,
    /// Whether the saline syringe is fitted.
    pub syringe_fitted: bool,
    /// Whether the plunger is pressed.
    pub plunger_pressed: bool,
    /// The fitted syringe: the barrel's pressure (the gauge), the plunger's travel and force, what
    /// has been injected; all zero with no syringe fitted.
    pub syringe: SyringeOutput,
    /// What the fitted syringe holds (or the next one fitted will).
    pub syringe_contents: Contents,
    /// The second device holding the syringe's plunger, as it reported itself (device frame), when
    /// there is one.
    pub syringe_device: Option<DeviceState>,
    /// How hard the simulated thumb presses while the plunger is pressed, 0..1.
    pub thumb_press: f64,
    /// Whether the stylus felt the patient's surface (palpation) instead of the needle model.
    pub palpating: bool,
    /// The safety layer's gain this tick (0 to 1).
    pub safety_gain: f64,
    /// Whether the safety layer is holding the force at zero.
    pub force_cut: bool,
    /// Whether the device's limit cut the force.
    pub clamped: bool,
}

/// A surface the stylus can feel instead of the needle model (the back's skin, with its spinous
/// processes, under the palpating finger). Called on the servo thread: it must not allocate,
/// lock or block.
pub trait Surface: Send + Sync {
    /// The surface's force on a stylus tip at `tip_mm` (patient frame), N.
    fn force_n(&self, tip_mm: &Vector3<f64>) -> Vector3<f64>;
}
