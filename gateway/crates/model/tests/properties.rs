//! Properties that hold for any input: finite forces, monotone scaling, withdrawal never cuts.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use nalgebra::Vector3;
use proptest::prelude::*;
use tuohy_model::{Influences, ModelInput, Patient};

/// One tick of an arbitrary hand: depth along the midline, lateral offsets, velocity, tilt.
fn tick() -> impl Strategy<Value = (f64, f64, f64, f64, f64, bool)> {
    (
        -20.0..160.0f64,
        -15.0..15.0f64,
        -15.0..15.0f64,
        -2000.0..2000.0f64,
        -0.6..0.6f64,
        any::<bool>(),
    )
}

fn input((depth, x, y, v, tilt, plunger): (f64, f64, f64, f64, f64, bool)) -> ModelInput {
    ModelInput {
        dt_s: 0.001,
        tip_mm: Vector3::new(x, y, -depth),
        direction: Vector3::new(tilt, 0.3 * tilt, -1.0),
        velocity_mm_s: Vector3::new(0.1 * v, -0.05 * v, -v),
        syringe_fitted: true,
        plunger_pressed: plunger,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn forces_are_finite_for_any_motion(ticks in prop::collection::vec(tick(), 1..400), seed in any::<u64>(), lor in any::<bool>()) {
        let mut m = common::trainer(seed, lor);
        for t in ticks {
            let o = m.step(&input(t));
            prop_assert!(o.force_n.iter().all(|f| f.is_finite()), "{:?}", o);
            prop_assert!(o.force.axial_n.is_finite() && o.pressure_kpa.is_finite() && o.depth_mm.is_finite());
            // Bone's 50 N plus damping at up to 2 m/s (0.02 N s/mm at most) and a little friction.
            prop_assert!(o.force.axial_n.abs() <= 100.0, "{:?}", o.force);
        }
    }

    #[test]
    fn forces_are_finite_with_any_influences(ticks in prop::collection::vec(tick(), 1..200), inf in prop::array::uniform8(0.0..=1.0f64)) {
        let mut m = common::trainer(7, true);
        let influences = Influences {
            stiffness: inf[0], damping: inf[1], static_friction: inf[2], dynamic_friction: inf[3],
            pop_through: inf[4], punctured_static_friction: inf[5], punctured_dynamic_friction: inf[6], bending: inf[7],
        };
        m.set_influences(influences).unwrap();
        for t in ticks {
            let o = m.step(&input(t));
            prop_assert!(o.force_n.iter().all(|f| f.is_finite()));
        }
    }

    #[test]
    fn withdrawal_never_adds_a_punctured_layer(steps in prop::collection::vec(-3.0..4.0f64, 1..600)) {
        let mut m = common::trainer(1, false);
        let mut depth = 0.0f64;
        let mut last = 0;
        for step in steps {
            let before = depth;
            depth = (depth + step).min(150.0);
            let o = m.step(&input((depth, 0.0, 0.0, step * 1000.0, 0.0, false)));
            if depth <= before {
                prop_assert!(o.punctured_count <= last, "withdrawing from {before} to {depth} punctured: {} -> {}", last, o.punctured_count);
            }
            last = o.punctured_count;
        }
    }

    #[test]
    fn the_scale_factor_grows_with_weight_and_falls_with_age(w in 30.0..249.0f64, dw in 0.01..1.0f64, h in 1.2..2.2f64, a in 14.0..99.0f64, da in 0.01..1.0f64) {
        let stack = &common::params().stack;
        let s = |w, h, a| Patient::new(w, h, a).unwrap().scale_factor(stack);
        prop_assert!(s(w + dw, h, a) > s(w, h, a));
        prop_assert!(s(w, h, a + da) < s(w, h, a));
    }
}
