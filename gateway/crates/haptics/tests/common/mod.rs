//! What the servo loop's tests share: the patient they insert into.
#![allow(dead_code, clippy::unwrap_used)]

use tuohy_haptics::sim::SimDevice;
use tuohy_model::{Influences, Model, ModelConfig, Params, Patient, ScaledStack, Terms, TipType};

/// A 70 kg, 1.70 m, 30-year-old patient (seed 5, no false loss of resistance), an 18 G bevelled
/// needle, every term on, within a Touch's stable stiffness.
pub fn model() -> Model {
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.70, 30.0).unwrap());
    let config = ModelConfig {
        needle: tuohy_model::Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 5,
        false_lor: false,
        max_stable_stiffness_n_per_mm: SimDevice::touch_like_facts().max_stiffness_n_per_mm,
    };
    Model::training(&p, stack, config).unwrap()
}
