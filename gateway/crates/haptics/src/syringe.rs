//! The loss-of-resistance syringe as the servo tick drives it: the model crate's physical syringe
//! ([`tuohy_model::syringe`]), fitted and refilled when the trainee fits it, its plunger pressed
//! by the simulated thumb (a key, a stylus button or a gamepad's trigger held), emptying into the
//! tissue the needle's tip is in. The barrel's pressure is what the gauge shows.
//!
//! Everything is built with the loop; a tick builds a full syringe from the file's numbers when
//! one is fitted and looks up fixed tables: no allocation, no lock.

use nalgebra::Vector3;
use tuohy_model::syringe::{
    Contents, Drive, Resistances, Syringe, SyringeError, SyringeFile, SyringeInput, SyringeOutput,
    TipTissue,
};
use tuohy_model::{Model, ModelOutput};

use crate::device::DeviceState;

/// The fraction of a syringe device's stable stiffness its coupling to the plunger uses (ours: the
/// margin the needle's restriction spring keeps too, so that a hand's own stiffness in series
/// never makes it ring).
pub const COUPLING_STIFFNESS_FRACTION: f64 = 0.9;
/// The coupling's damping over its stiffness, s (ours: a 2 ms time constant settles the stopper on
/// saline without the device feeling sticky; from the stiffness alone, so that a recording's
/// device view is enough to rebuild it).
pub const COUPLING_DAMPING_S: f64 = 0.002;
/// The coupling's force above which a syringe device counts as pressing the plunger, N (ours: well
/// above a hand resting on it, well below any press that tests a tissue).
pub const DEVICE_PRESS_N: f64 = 1.0;

/// How a second device holds the plunger: the coupling from its facts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coupling {
    /// N/mm.
    pub stiffness_n_per_mm: f64,
    /// N s/mm.
    pub damping_n_s_per_mm: f64,
}

impl Coupling {
    /// The coupling for a device that renders `max_stiffness_n_per_mm` stably.
    pub fn for_stiffness(max_stiffness_n_per_mm: f64) -> Self {
        let k = if max_stiffness_n_per_mm.is_finite() {
            COUPLING_STIFFNESS_FRACTION * max_stiffness_n_per_mm.max(0.0)
        } else {
            0.0
        };
        Self {
            stiffness_n_per_mm: k,
            damping_n_s_per_mm: k * COUPLING_DAMPING_S,
        }
    }
}

/// Where the syringe device's stylus was when the syringe was fitted: the plunger's travel is
/// measured from there along the stylus's direction then (the printed barrel lies still in its
/// cradle; the stylus carries the stopper).
#[derive(Debug, Clone, Copy, PartialEq)]
struct DeviceOrigin {
    position_mm: Vector3<f64>,
    axis: Vector3<f64>,
}

/// The syringe in the trainee's other hand, for one loop.
pub(crate) struct SyringeHand {
    /// The syringe file: each syringe fitted, and each new model's resistance table.
    file: SyringeFile,
    /// What the next syringe fitted holds.
    contents: Contents,
    /// The fitted syringe, when one is.
    fitted: Option<Syringe>,
    /// The model's tissues' resistances.
    resistances: Resistances,
    /// The tissue at the tip, followed tick by tick.
    tip: TipTissue,
    /// The syringe device's stylus at the fit, while a syringe held by one is fitted.
    origin: Option<DeviceOrigin>,
}

impl SyringeHand {
    /// A hand with no syringe fitted yet, for `model`'s tissues.
    pub(crate) fn new(file: SyringeFile, model: &Model) -> Result<Self, SyringeError> {
        Ok(Self {
            resistances: Resistances::for_model(&file, model)?,
            file,
            contents: Contents::Saline,
            fitted: None,
            tip: TipTissue::default(),
            origin: None,
        })
    }

    /// A new model's tissues. A model the file does not cover keeps the old table (the gateway
    /// checks every model with [`check_model`] before it sends one, so this does not happen).
    pub(crate) fn take_model(&mut self, model: &Model) -> bool {
        match Resistances::for_model(&self.file, model) {
            Ok(r) => {
                self.resistances = r;
                self.tip = TipTissue::default();
                true
            }
            Err(_) => false,
        }
    }

    /// What the next syringe fitted holds; the fitted one keeps its contents.
    pub(crate) fn set_contents(&mut self, contents: Contents) {
        self.contents = contents;
    }

    /// What the fitted syringe holds, or the next one will.
    pub(crate) fn contents(&self) -> Contents {
        self.fitted
            .as_ref()
            .map_or(self.contents, Syringe::contents)
    }

    /// Fits a full syringe (`true`), or takes the syringe off.
    pub(crate) fn fit(&mut self, on: bool) {
        if on == self.fitted.is_some() {
            return;
        }
        self.fitted = on.then(|| Syringe::new(&self.file, self.contents));
        self.origin = None;
    }

    /// Whether a syringe is fitted.
    pub(crate) fn is_fitted(&self) -> bool {
        self.fitted.is_some()
    }

    /// One tick: the thumb presses with `press` (0..1) while the model's tip is where `out`
    /// says. Without a syringe, nothing (all zero).
    pub(crate) fn step(&mut self, dt_s: f64, out: &ModelOutput, press: f64) -> SyringeOutput {
        self.step_with(dt_s, out, Drive::Thumb { press })
    }

    /// One tick with a second device holding the plunger through `coupling`: the syringe, and
    /// the force for that device (its own frame). Without a syringe, nothing and no force.
    pub(crate) fn step_device(
        &mut self,
        dt_s: f64,
        out: &ModelOutput,
        device: &DeviceState,
        coupling: Coupling,
    ) -> (SyringeOutput, Vector3<f64>) {
        if self.fitted.is_none() {
            // Nothing to push: the tissue at the tip is still followed.
            let y = self.step_with(dt_s, out, Drive::Thumb { press: 0.0 });
            return (y, Vector3::zeros());
        }
        let origin = *self.origin.get_or_insert_with(|| DeviceOrigin {
            position_mm: device.position_mm,
            axis: device.direction(),
        });
        let y = self.step_with(
            dt_s,
            out,
            Drive::Coupled {
                position_mm: (device.position_mm - origin.position_mm).dot(&origin.axis),
                velocity_mm_s: device.velocity_mm_s.dot(&origin.axis),
                stiffness_n_per_mm: coupling.stiffness_n_per_mm,
                damping_n_s_per_mm: coupling.damping_n_s_per_mm,
            },
        );
        // Outwards: back along the stylus, towards the thumb.
        (y, -origin.axis * y.device_force_n)
    }

    /// One tick of `drive` on the fitted syringe (all zero without one), the tissue at the tip
    /// followed either way.
    fn step_with(&mut self, dt_s: f64, out: &ModelOutput, drive: Drive) -> SyringeOutput {
        let (tissue_kpa, r) = self.tip.update(out, &self.resistances);
        let Some(syringe) = self.fitted.as_mut() else {
            return SyringeOutput::default();
        };
        syringe.step(&SyringeInput {
            dt_s,
            drive,
            tissue_kpa,
            tissue_resistance_kpa_s_per_ml: r,
        })
    }
}

/// Whether the built-in syringe file has a resistance for every tissue `model` can report at
/// the tip: the gateway asks before it sends a model to the loop.
pub fn check_model(model: &Model) -> Result<(), SyringeError> {
    Resistances::for_model(&SyringeFile::builtin(), model).map(|_| ())
}
