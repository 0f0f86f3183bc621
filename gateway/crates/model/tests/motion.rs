//! The model under a hand that advances, stops, withdraws, re-advances, leaves and re-enters;
//! the syringe's loss of resistance; events; bad input.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::{DT_S, Hand, last, top_of, trainer};
use nalgebra::Vector3;
use tuohy_model::{Events, Flags, Influences, ModelInput, Stage};

fn count(out: &[tuohy_model::ModelOutput], bit: u32) -> usize {
    out.iter().filter(|o| o.events.has(bit)).count()
}

#[test]
fn stopping_in_the_ligament_holds_the_front_force() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let mid_isl = top_of(&m, "interspinous_ligament") + 15.0;
    let advancing = last(&hand.move_to(&mut m, mid_isl, 5.0));
    let held = hand.hold(&mut m, 0.5);
    assert!(
        advancing.force.cutting_friction_n > 7.0,
        "{:?}",
        advancing.force
    );
    // Standing still at the front, the cut tissue still pushes back (eq. (4)'s value).
    let still = last(&held);
    assert!(
        (still.force.cutting_friction_n - 7.467).abs() < 1e-9,
        "{:?}",
        still.force
    );
    assert_eq!(count(&held, Events::PUNCTURE), 0);
}

#[test]
fn withdrawing_meets_friction_against_the_motion_and_punctures_nothing() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let deep = top_of(&m, "interspinous_ligament") + 15.0;
    let at_front = last(&hand.move_to(&mut m, deep, 5.0));
    let out = hand.move_to(&mut m, deep - 8.0, 5.0);
    assert_eq!(count(&out, Events::PUNCTURE), 0);
    assert!(
        out.iter()
            .all(|o| o.punctured_count == at_front.punctured_count)
    );
    let back = last(&out);
    assert!(
        back.force.axial_n < 0.0,
        "friction pulls inwards against withdrawal: {:?}",
        back.force
    );
    assert!(back.force.axial_n > -4.0);
    assert_eq!(back.force.stiffness_n + back.force.cutting_friction_n, 0.0);
    assert_eq!(back.stage, Stage::Post);
    // As a vector the force points into the body (-z), against the outward motion.
    assert!(back.force_n.z < 0.0, "{:?}", back.force_n);
}

#[test]
fn re_advancing_along_the_track_cuts_nothing_until_past_the_old_front() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let flavum = top_of(&m, "ligamentum_flavum");
    let front = flavum - 3.0;
    let first = hand.move_to(&mut m, front, 5.0);
    let punctures_first = count(&first, Events::PUNCTURE);
    assert_eq!(
        punctures_first, 3,
        "skin, supraspinous (muscle law) and interspinous"
    );
    let at_front = last(&first).force.axial_n;
    hand.move_to(&mut m, front - 12.0, 5.0);
    // Behind the relief zone (7.467 N over 2 x 0.9 N/mm: about 4 mm) only friction remains.
    let again = hand.move_to(&mut m, front - 6.0, 5.0);
    assert_eq!(count(&again, Events::PUNCTURE), 0);
    let in_track = last(&again).force.axial_n;
    assert!(
        in_track > 0.0 && in_track < 0.6 * at_front,
        "re-advancing in the cut track: {in_track} vs {at_front}"
    );
    let through = hand.move_to(&mut m, flavum + 2.0, 5.0);
    // Past the old front the ligament is cut afresh, then the flavum is punctured: one new pop.
    assert_eq!(count(&through, Events::PUNCTURE), 1);
    assert_eq!(last(&through).punctured_count, 4);
}

#[test]
fn backing_off_a_layer_not_yet_punctured_unloads_it_elastically() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    // The skin tents until its puncture at its bottom.
    let skin_bottom = top_of(&m, "fat");
    let pushing = last(&hand.move_to(&mut m, 0.8 * skin_bottom, 2.0));
    let eased = last(&hand.move_to(&mut m, 0.4 * skin_bottom, 2.0));
    let pushed_again = last(&hand.move_to(&mut m, 0.8 * skin_bottom, 2.0));
    assert_eq!(pushing.stage, Stage::Pre);
    assert!(eased.force.stiffness_n < pushing.force.stiffness_n);
    assert!(
        (pushed_again.force.stiffness_n - pushing.force.stiffness_n).abs() < 1e-9,
        "the same curve back and forth"
    );
    assert_eq!(pushed_again.punctured_count, 0);
}

#[test]
fn leaving_the_skin_and_entering_elsewhere_is_a_fresh_puncture() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let deep = top_of(&m, "interspinous_ligament") + 1.0;
    let first = hand.move_to(&mut m, deep, 5.0);
    assert_eq!(count(&first, Events::CONTACT), 1);
    assert_eq!(count(&first, Events::PUNCTURE), 2);
    let out = hand.move_to(&mut m, -1.0, 20.0);
    assert_eq!(count(&out, Events::EXIT), 1);
    assert!(!last(&out).in_tissue);
    assert_eq!(last(&out).force_n, Vector3::zeros());
    hand.lateral_mm = 6.0;
    let second = hand.move_to(&mut m, deep, 5.0);
    assert_eq!(count(&second, Events::CONTACT), 1);
    assert_eq!(
        count(&second, Events::PUNCTURE),
        2,
        "skin and supraspinous again"
    );
    let skin_pop = |o: &[tuohy_model::ModelOutput]| {
        o.iter()
            .find(|x| x.punctured_laws & 1 != 0)
            .unwrap()
            .depth_mm
    };
    assert!((skin_pop(&first) - skin_pop(&second)).abs() < 0.01);
}

#[test]
fn events_mark_the_loss_of_resistance_dura_and_bone_once() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let bone = top_of(&m, "bone");
    let out = hand.move_to(&mut m, bone + 2.0, 10.0);
    assert_eq!(count(&out, Events::LOSS_OF_RESISTANCE), 1);
    let lor = out
        .iter()
        .find(|o| o.events.has(Events::LOSS_OF_RESISTANCE))
        .unwrap();
    assert!((lor.depth_mm - m.stack().dse_mm()).abs() < 0.011);
    assert_eq!(count(&out, Events::DURAL_PUNCTURE), 1);
    let dural = out
        .iter()
        .find(|o| o.events.has(Events::DURAL_PUNCTURE))
        .unwrap();
    assert!(
        dural.depth_mm > top_of(&m, "dura_mater")
            && dural.depth_mm < top_of(&m, "cerebrospinal_fluid")
    );
    assert_eq!(count(&out, Events::BONE_CONTACT), 1);
    assert!(last(&out).force.stiffness_n > 5.0);
    // Withdrawing and coming back does not report them again on the same track.
    hand.move_to(&mut m, 30.0, 20.0);
    let again = hand.move_to(&mut m, bone + 1.0, 10.0);
    assert_eq!(
        count(&again, Events::LOSS_OF_RESISTANCE) + count(&again, Events::DURAL_PUNCTURE),
        0
    );
}

#[test]
fn the_restriction_spring_holds_the_needle_to_its_line() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let d = top_of(&m, "interspinous_ligament") + 5.0;
    hand.move_to(&mut m, d, 5.0);
    hand.lateral_mm = 2.0;
    let o = last(&hand.hold(&mut m, 0.01));
    // k = table 18's 0.8 * 0.8 of the device's 0.9 N/mm stable stiffness.
    let k = 0.8 * 0.8 * 0.9;
    assert!(
        (o.restriction_n.x + k * 2.0).abs() < 1e-9,
        "{:?}",
        o.restriction_n
    );
    assert!(k < 0.9);
    let mut weak = m.config().influences;
    weak.stiffness = 0.5;
    m.set_influences(weak).unwrap();
    let o = last(&hand.hold(&mut m, 0.01));
    assert!((o.restriction_n.x + 0.5 * k * 2.0).abs() < 1e-9);
}

#[test]
fn turning_the_needle_about_its_entry_pivots_the_track_and_its_line() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let d = top_of(&m, "interspinous_ligament") + 5.0;
    hand.move_to(&mut m, d, 5.0);
    // Turned 4 degrees about the entry, in 0.1 degree steps: the tip swings 1.9 mm sideways, on
    // the needle's new line; the tissue does not hold it to the old one.
    let mut o = None;
    for i in 1..=40 {
        let a = (f64::from(i) * 0.1).to_radians();
        hand.direction = Vector3::new(a.sin(), 0.0, -a.cos());
        let input = ModelInput {
            dt_s: DT_S,
            tip_mm: hand.direction * d,
            direction: hand.direction,
            velocity_mm_s: Vector3::zeros(),
            syringe_fitted: false,
            plunger_pressed: false,
        };
        o = Some(m.step(&input));
    }
    let o = o.unwrap();
    assert!(o.restriction_n.norm() < 1e-9, "{:?}", o.restriction_n);
    assert!((o.depth_mm - d).abs() < 1e-9, "{}", o.depth_mm);
    assert!((o.axis - hand.direction).norm() < 1e-12);
    // The same sideways displacement without turning the needle is held back.
    let input = ModelInput {
        dt_s: DT_S,
        tip_mm: hand.direction * d + Vector3::new(1.9, 0.0, 0.0),
        direction: hand.direction,
        velocity_mm_s: Vector3::zeros(),
        syringe_fitted: false,
        plunger_pressed: false,
    };
    let pushed = m.step(&input);
    assert!(pushed.restriction_n.x < -0.9, "{:?}", pushed.restriction_n);
}

#[test]
fn faster_is_harder_and_a_thicker_needle_needs_more_force() {
    let p = common::params();
    let d = 25.0;
    let force_at = |speed: f64, gauge: &str| {
        let mut cfg = common::config(1, false);
        cfg.needle =
            tuohy_model::Needle::from_gauge(&p.needles, tuohy_model::TipType::Beveled, gauge)
                .unwrap();
        let mut m = common::trainer_with(cfg);
        last(&Hand::new().move_to(&mut m, d, speed)).force.axial_n
    };
    assert!(force_at(20.0, "18G") > force_at(2.0, "18G") + 0.05);
    assert!(force_at(5.0, "16G") > force_at(5.0, "18G") + 0.3);
}

#[test]
fn true_loss_of_resistance_falls_by_70_percent_and_stays_low() {
    for seed in 0..100 {
        let mut m = trainer(seed, false);
        let mut hand = Hand::new();
        let dse = m.stack().dse_mm();
        hand.syringe = true;
        hand.move_to(&mut m, dse - 1.0, 5.0);
        hand.plunger = true;
        let in_flavum = last(&hand.hold(&mut m, 1.0)).pressure_kpa;
        hand.move_to(&mut m, dse + 1.0, 2.0);
        let after = hand.hold(&mut m, 3.0);
        let lo = after
            .iter()
            .skip(500)
            .map(|o| o.pressure_kpa)
            .fold(f64::MIN, f64::max);
        assert!(
            lo <= 0.3 * in_flavum,
            "seed {seed}: {in_flavum} kPa in the flavum, up to {lo} in the space"
        );
    }
}

#[test]
fn false_loss_of_resistance_falls_at_most_40_percent_and_recovers() {
    let mut seen = 0;
    for seed in 0..60 {
        let mut m = trainer(seed, true);
        let f = m.pressures().false_lor.unwrap();
        let mut hand = Hand::new();
        hand.syringe = true;
        hand.move_to(&mut m, f.centre_mm - f.half_width_mm - 0.5, 5.0);
        hand.plunger = true;
        let before = last(&hand.hold(&mut m, 1.0)).pressure_kpa;
        let entering = hand.move_to(&mut m, f.centre_mm, 2.0);
        assert_eq!(count(&entering, Events::FALSE_LOR), 1);
        let after = hand.hold(&mut m, 4.0);
        let low = after
            .iter()
            .map(|o| o.pressure_kpa)
            .fold(f64::MAX, f64::min);
        let fall = 1.0 - low / before;
        assert!((0.15..=0.41).contains(&fall), "seed {seed}: fell by {fall}");
        let recovered = last(&after).pressure_kpa / before;
        assert!(
            recovered > 0.95,
            "seed {seed}: back to {recovered} after 4 s"
        );
        seen += 1;
    }
    assert_eq!(seen, 60);
}

#[test]
fn without_a_syringe_the_gauge_reads_nothing() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    hand.plunger = true;
    let out = hand.move_to(&mut m, 30.0, 5.0);
    assert!(out.iter().all(|o| o.pressure_kpa == 0.0));
    assert!(last(&out).tissue_pressure_kpa > 0.0);
}

#[test]
fn bad_input_gives_zero_force_and_keeps_the_state() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    let before = last(&hand.move_to(&mut m, 20.0, 5.0));
    for bad in [
        ModelInput {
            tip_mm: Vector3::new(f64::NAN, 0.0, -20.0),
            ..good(20.0)
        },
        ModelInput {
            velocity_mm_s: Vector3::new(0.0, f64::INFINITY, 0.0),
            ..good(20.0)
        },
        ModelInput {
            direction: Vector3::zeros(),
            ..good(20.0)
        },
        ModelInput {
            dt_s: -1.0,
            ..good(20.0)
        },
    ] {
        let o = m.step(&bad);
        assert!(o.flags.has(Flags::INVALID_INPUT));
        assert_eq!(o.force_n, Vector3::zeros());
        assert_eq!(o.force.axial_n, 0.0);
    }
    let after = m.step(&good(20.0));
    assert_eq!(after.punctured_count, before.punctured_count);
    assert!(after.in_tissue && after.flags == Flags::default());
}

fn good(depth_mm: f64) -> ModelInput {
    ModelInput {
        dt_s: DT_S,
        tip_mm: Vector3::new(0.0, 0.0, -depth_mm),
        direction: Vector3::new(0.0, 0.0, -1.0),
        velocity_mm_s: Vector3::zeros(),
        syringe_fitted: false,
        plunger_pressed: false,
    }
}

#[test]
fn angles_follow_the_needle() {
    let mut m = trainer(1, false);
    let dir = tuohy_model::NeedleAngles {
        vertical_deg: 12.0,
        horizontal_deg: -3.0,
    }
    .direction();
    let o = m.step(&ModelInput {
        direction: dir,
        ..good(1.0)
    });
    let a = o.angles();
    assert!((a.vertical_deg - 12.0).abs() < 1e-9 && (a.horizontal_deg + 3.0).abs() < 1e-9);
}

#[test]
fn influences_outside_0_to_1_are_refused() {
    let mut m = trainer(1, false);
    let err = m
        .set_influences(Influences {
            damping: 1.5,
            ..Influences::default()
        })
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "influence `damping` is 1.5; it must be within 0..1"
    );
    let err = m
        .set_influences(Influences {
            bending: f64::NAN,
            ..Influences::default()
        })
        .unwrap_err();
    assert!(err.to_string().contains("`bending`"));
}

#[test]
fn no_friction_influence_means_no_withdrawal_force() {
    let mut m = trainer(1, false);
    m.set_influences(Influences {
        punctured_dynamic_friction: 0.0,
        punctured_static_friction: 0.0,
        damping: 0.0,
        ..Influences::default()
    })
    .unwrap();
    let mut hand = Hand::new();
    hand.move_to(&mut m, 30.0, 5.0);
    let back = last(&hand.move_to(&mut m, 20.0, 5.0));
    assert!(back.force.axial_n.abs() < 1e-12, "{:?}", back.force);
}

#[test]
fn holding_still_in_the_track_keeps_static_friction() {
    let mut m = trainer(1, false);
    let mut hand = Hand::new();
    hand.move_to(&mut m, 35.0, 5.0);
    let withdrawing = last(&hand.move_to(&mut m, 25.0, 5.0))
        .force
        .shaft_friction_n;
    let held = hand.hold(&mut m, 1.0);
    assert!(withdrawing < -0.5, "{withdrawing}");
    // Still, the shaft stays gripped: the friction neither vanishes nor flips.
    assert!(
        held.iter().all(|o| o.force.shaft_friction_n < -0.3),
        "{:?}",
        last(&held).force
    );
}

#[test]
fn a_jump_through_several_layers_in_one_tick_still_reports_the_loss_of_resistance() {
    let mut m = trainer(1, false);
    let dse = m.stack().dse_mm();
    m.step(&good(-1.0));
    m.step(&good(10.0));
    let o = m.step(&good(dse + 1.0));
    assert!(o.events.has(Events::LOSS_OF_RESISTANCE) && o.events.has(Events::ENTERED_LAYER));
    assert!(o.punctured_count >= 4);
}

#[test]
fn a_device_that_starts_inside_the_body_gets_no_track_until_it_enters() {
    let mut m = trainer(1, false);
    let o = m.step(&good(60.0));
    assert!(!o.in_tissue && o.events == Events::default() && o.force_n == Vector3::zeros());
    m.step(&good(-1.0));
    assert!(m.step(&good(0.5)).events.has(Events::CONTACT));
}

#[test]
fn a_needle_flat_on_the_skin_glides_over_it() {
    let mut m = trainer(1, false);
    let flat = Vector3::new(1.0, 0.0, -0.05);
    m.step(&ModelInput {
        direction: flat,
        ..good(-1.0)
    });
    let o = m.step(&ModelInput {
        direction: flat,
        ..good(1.0)
    });
    assert!(!o.in_tissue && o.force_n == Vector3::zeros());
}

#[test]
fn an_oblique_entry_engages_the_spring_without_a_jolt() {
    // 60 degrees from the normal, pushed along the skin's normal: the tip drifts off the line.
    let mut m = trainer(1, false);
    let dir = tuohy_model::NeedleAngles {
        vertical_deg: 0.0,
        horizontal_deg: 60.0,
    }
    .direction();
    let mut last_force = Vector3::zeros();
    let mut worst = 0.0f64;
    for i in 0..20_000 {
        let z = 1.0 - i as f64 * 0.001;
        let o = m.step(&ModelInput {
            direction: dir,
            tip_mm: Vector3::new(0.0, 0.0, z),
            velocity_mm_s: Vector3::new(0.0, 0.0, -1.0),
            ..good(0.0)
        });
        let jump = (o.force_n - last_force).norm();
        if o.punctured_laws == 0 {
            worst = worst.max(jump);
        }
        last_force = o.force_n;
    }
    assert!(
        worst < 0.2,
        "largest change of force in one tick, pops aside: {worst} N"
    );
}

#[test]
fn advancing_at_the_front_the_tissue_never_pulls_the_needle_in() {
    for tip in [
        tuohy_model::TipType::Triangular,
        tuohy_model::TipType::Coned,
        tuohy_model::TipType::Beveled,
    ] {
        for d in [0.4, 0.8, 1.27, 1.65, 2.8] {
            let mut cfg = common::config(1, false);
            cfg.needle = tuohy_model::Needle::new(tip, d).unwrap();
            let mut m = common::trainer_with(cfg);
            let bone = top_of(&m, "bone");
            let out = Hand::new().move_to(&mut m, bone + 3.0, 5.0);
            let worst = out
                .iter()
                .filter(|o| o.in_tissue)
                .map(|o| o.force.axial_n)
                .fold(f64::MAX, f64::min);
            assert!(worst >= 0.0, "{tip:?} {d} mm: {worst} N while advancing");
        }
    }
}
