//! The loss-of-resistance syringe as the servo tick drives it: the model crate's physical syringe
//! ([`tuohy_model::syringe`]), fitted and refilled when the trainee fits it, its plunger pressed
//! by the simulated thumb (a key, a stylus button or a gamepad's trigger held), emptying into the
//! tissue the needle's tip is in. The barrel's pressure is what the gauge shows.
//!
//! Everything is built with the loop; a tick copies a fresh syringe when one is fitted and looks
//! up fixed tables: no allocation, no lock.

use tuohy_model::syringe::{
    Contents, Drive, Resistances, Syringe, SyringeError, SyringeFile, SyringeInput, SyringeOutput,
    TipTissue,
};
use tuohy_model::{Model, ModelOutput};

/// The syringe in the trainee's other hand, for one loop.
pub(crate) struct SyringeHand {
    /// The syringe file, for each new model's resistance table.
    file: SyringeFile,
    /// A full syringe of saline, copied each time one is fitted.
    full_saline: Syringe,
    /// A full syringe of air, likewise.
    full_air: Syringe,
    /// What the next syringe fitted holds.
    contents: Contents,
    /// The fitted syringe, when one is.
    fitted: Option<Syringe>,
    /// The model's tissues' resistances.
    resistances: Resistances,
    /// The tissue at the tip, followed tick by tick.
    tip: TipTissue,
}

impl SyringeHand {
    /// A hand with no syringe fitted yet, for `model`'s tissues.
    pub(crate) fn new(file: SyringeFile, model: &Model) -> Result<Self, SyringeError> {
        Ok(Self {
            resistances: Resistances::for_model(&file, model)?,
            full_saline: Syringe::new(&file, Contents::Saline),
            full_air: Syringe::new(&file, Contents::Air),
            file,
            contents: Contents::Saline,
            fitted: None,
            tip: TipTissue::default(),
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
        self.fitted = on.then(|| match self.contents {
            Contents::Saline => self.full_saline.clone(),
            Contents::Air => self.full_air.clone(),
        });
    }

    /// Whether a syringe is fitted.
    pub(crate) fn is_fitted(&self) -> bool {
        self.fitted.is_some()
    }

    /// One tick: the thumb presses with `press` (0..1) while the model's tip is where `out`
    /// says. Without a syringe, nothing (all zero).
    pub(crate) fn step(&mut self, dt_s: f64, out: &ModelOutput, press: f64) -> SyringeOutput {
        let (tissue_kpa, r) = self.tip.update(out, &self.resistances);
        let Some(syringe) = self.fitted.as_mut() else {
            return SyringeOutput::default();
        };
        syringe.step(&SyringeInput {
            dt_s,
            drive: Drive::Thumb { press },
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
