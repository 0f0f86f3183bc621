//! Shared by the model's integration tests: models and a scripted hand along the midline.
#![allow(dead_code, clippy::unwrap_used)]

use nalgebra::Vector3;
use tuohy_model::{
    Influences, Model, ModelConfig, ModelInput, ModelOutput, Needle, Params, Patient, ScaledStack,
    Terms, TipType,
};

pub fn params() -> Params {
    Params::builtin()
}

pub fn config(seed: u64, false_lor: bool) -> ModelConfig {
    let p = params();
    ModelConfig {
        needle: Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed,
        false_lor,
        max_stable_stiffness_n_per_mm: 0.9,
    }
}

/// The trainer's model for an average patient (70 kg, 1.70 m, 30 years).
pub fn trainer(seed: u64, false_lor: bool) -> Model {
    trainer_with(config(seed, false_lor))
}

pub fn trainer_with(config: ModelConfig) -> Model {
    let p = params();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.70, 30.0).unwrap());
    Model::training(&p, stack, config).unwrap()
}

/// The depth of the top of a stack layer.
pub fn top_of(model: &Model, layer: &str) -> f64 {
    let s = model.stack();
    s.layers[s.index_of(layer).unwrap()].top_mm
}

/// A hand on the needle: moves the tip along the midline normal (or a parallel line) at 1 kHz.
pub struct Hand {
    pub depth_mm: f64,
    pub lateral_mm: f64,
    pub syringe: bool,
    pub plunger: bool,
    pub direction: Vector3<f64>,
}

pub const DT_S: f64 = 0.001;

impl Hand {
    pub fn new() -> Self {
        Self {
            depth_mm: -2.0,
            lateral_mm: 0.0,
            syringe: false,
            plunger: false,
            direction: Vector3::new(0.0, 0.0, -1.0),
        }
    }

    fn input(&self, velocity_mm_s: f64) -> ModelInput {
        ModelInput {
            dt_s: DT_S,
            tip_mm: Vector3::new(self.lateral_mm, 0.0, -self.depth_mm),
            direction: self.direction,
            velocity_mm_s: Vector3::new(0.0, 0.0, -velocity_mm_s),
            syringe_fitted: self.syringe,
            plunger_pressed: self.plunger,
        }
    }

    /// Moves to `depth_mm` at `speed_mm_s` (positive), one output per tick.
    pub fn move_to(
        &mut self,
        model: &mut Model,
        depth_mm: f64,
        speed_mm_s: f64,
    ) -> Vec<ModelOutput> {
        let sign = if depth_mm >= self.depth_mm { 1.0 } else { -1.0 };
        let step = speed_mm_s * DT_S;
        let mut out = Vec::new();
        while (depth_mm - self.depth_mm) * sign > 1e-12 {
            let remaining = (depth_mm - self.depth_mm).abs();
            self.depth_mm += sign * step.min(remaining);
            out.push(model.step(&self.input(sign * speed_mm_s)));
        }
        out
    }

    /// Holds still for `seconds`.
    pub fn hold(&mut self, model: &mut Model, seconds: f64) -> Vec<ModelOutput> {
        let ticks = (seconds / DT_S).round() as usize;
        (0..ticks).map(|_| model.step(&self.input(0.0))).collect()
    }
}

pub fn last(out: &[ModelOutput]) -> ModelOutput {
    *out.last().unwrap()
}
