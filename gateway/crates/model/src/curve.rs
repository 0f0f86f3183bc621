//! Straight insertions at constant speed: the force-depth curves of figures 34 and 61, and the
//! scripted input the tests and benchmarks drive the model with.

use nalgebra::Vector3;

use crate::model::{Model, ModelInput, ModelOutput};

/// A straight insertion along the skin's normal at the patient frame's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StraightInsertion {
    /// Constant insertion speed, mm/s.
    pub speed_mm_s: f64,
    /// Depth between samples, mm.
    pub step_mm: f64,
    /// The last depth, mm.
    pub max_depth_mm: f64,
}

/// The input that puts the tip at `depth_mm` on the normal through the origin, moving inwards at
/// `speed_mm_s` (negative: withdrawing).
pub fn input_at(depth_mm: f64, speed_mm_s: f64, dt_s: f64) -> ModelInput {
    ModelInput {
        dt_s,
        tip_mm: Vector3::new(0.0, 0.0, -depth_mm),
        direction: Vector3::new(0.0, 0.0, -1.0),
        velocity_mm_s: Vector3::new(0.0, 0.0, -speed_mm_s),
        syringe_fitted: false,
        plunger_pressed: false,
    }
}

/// A straight insertion from `entry_mm` on the skin along `direction` (unit, into the body), the
/// tip moving at constant speed: the same sweep anywhere on the back, at any angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AimedInsertion {
    /// Where the line meets the skin, mm.
    pub entry_mm: Vector3<f64>,
    /// The needle's direction, unit, into the body.
    pub direction: Vector3<f64>,
    /// The sweep: speed, step, last depth along the needle.
    pub sweep: StraightInsertion,
}

impl AimedInsertion {
    /// Runs the insertion through `model` from one step before the skin to `max_depth_mm` along
    /// the needle, one output per step.
    pub fn run(&self, model: &mut Model) -> Vec<ModelOutput> {
        let s = &self.sweep;
        let steps = (s.max_depth_mm / s.step_mm).round() as usize;
        let dt_s = s.step_mm / s.speed_mm_s;
        let at = |along: f64| ModelInput {
            dt_s,
            tip_mm: self.entry_mm + self.direction * along,
            direction: self.direction,
            velocity_mm_s: self.direction * s.speed_mm_s,
            syringe_fitted: false,
            plunger_pressed: false,
        };
        model.step(&at(-s.step_mm));
        (0..=steps)
            .map(|i| model.step(&at(i as f64 * s.step_mm)))
            .collect()
    }
}

impl StraightInsertion {
    /// Runs the insertion through `model` from the skin (depth 0) to `max_depth_mm`, one output
    /// per step. The tip starts one step above the skin, so that it crosses in.
    pub fn run(&self, model: &mut Model) -> Vec<ModelOutput> {
        let steps = (self.max_depth_mm / self.step_mm).round() as usize;
        let dt_s = self.step_mm / self.speed_mm_s;
        model.step(&input_at(-self.step_mm, self.speed_mm_s, dt_s));
        (0..=steps)
            .map(|i| model.step(&input_at(i as f64 * self.step_mm, self.speed_mm_s, dt_s)))
            .collect()
    }
}
