//! Every metric against a trajectory whose true value is known.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::{Rig, target_angles};
use nalgebra::Vector3;
use tuohy_model::NeedleAngles;
use tuohy_trainer::{Mode, Probing};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn the_entry_point_off_the_midline_and_off_the_interspace() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.insert(Vector3::new(5.0, 0.0, 0.0), 20.0);
    let m = rig.summary().metrics;
    assert!(close(m.entry_from_midline_mm.unwrap(), 5.0, 1e-9), "{m:?}");
    assert!(
        close(m.entry_from_interspace_mm.unwrap(), 0.0, 1e-9),
        "{m:?}"
    );

    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.insert(Vector3::new(-2.0, -3.0, 0.0), 20.0);
    let m = rig.summary().metrics;
    assert!(close(m.entry_from_midline_mm.unwrap(), 2.0, 1e-9), "{m:?}");
    assert!(
        close(m.entry_from_interspace_mm.unwrap(), 3.0, 1e-9),
        "{m:?}"
    );
    let [x, y, z] = m.entry_mm.unwrap();
    assert!(close(x, -2.0, 1e-9) && close(y, -3.0, 1e-9) && close(z, 0.0, 1e-9));
}

#[test]
fn the_angles_at_the_skin_and_their_deviation_from_the_target() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(NeedleAngles {
        vertical_deg: 12.0,
        horizontal_deg: 0.0,
    });
    rig.insert(Vector3::zeros(), 20.0);
    let m = rig.summary().metrics;
    assert!(close(m.vertical_deg.unwrap(), 12.0, 1e-9));
    assert_eq!(m.vertical_deviation_deg, Some(0.0));
    assert!(close(m.horizontal_deviation_deg.unwrap(), 0.0, 1e-9));

    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(NeedleAngles {
        vertical_deg: 5.0,
        horizontal_deg: -3.0,
    });
    rig.insert(Vector3::zeros(), 20.0);
    let m = rig.summary().metrics;
    assert!(close(m.vertical_deg.unwrap(), 5.0, 1e-9));
    assert!(close(m.vertical_deviation_deg.unwrap(), 5.0, 1e-9));
    assert!(close(m.horizontal_deg.unwrap(), -3.0, 1e-9));
    assert!(close(m.horizontal_deviation_deg.unwrap(), 3.0, 1e-9));

    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(NeedleAngles {
        vertical_deg: 18.0,
        horizontal_deg: 0.0,
    });
    rig.insert(Vector3::zeros(), 10.0);
    assert!(close(
        rig.summary().metrics.vertical_deviation_deg.unwrap(),
        3.0,
        1e-9
    ));
}

#[test]
fn withdrawing_10_mm_and_re_advancing_is_one_redirection() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let e = Rig::site();
    rig.insert(e, 30.0);
    rig.advance_to(e, 20.0, 10.0);
    rig.advance_to(e, 30.0, 10.0);
    assert_eq!(rig.summary().metrics.redirections, 1);
    // A 3 mm back-and-forth is not one; a second 10 mm one is.
    rig.advance_to(e, 27.0, 10.0);
    rig.advance_to(e, 31.0, 10.0);
    assert_eq!(rig.summary().metrics.redirections, 1);
    rig.advance_to(e, 21.0, 10.0);
    rig.advance_to(e, 35.0, 10.0);
    let m = rig.summary().metrics;
    assert_eq!(m.redirections, 2);
    assert_eq!(m.reinsertions, 0);
    // Out and in again is a re-insertion, not a redirection.
    rig.withdraw(e, 20.0);
    rig.insert(e, 10.0);
    let m = rig.summary().metrics;
    assert_eq!((m.redirections, m.reinsertions), (2, 1));
}

#[test]
fn stopping_2_mm_past_the_epidural_entry_is_an_overshoot_of_2_mm() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let e = Rig::site();
    let top = rig.top("epidural_space");
    rig.insert(e, top + 2.0);
    rig.hold(0.5);
    rig.advance_to(e, top - 5.0, 10.0);
    let m = rig.summary().metrics;
    assert!(close(m.overshoot_mm.unwrap(), 2.0, 1e-9), "{m:?}");
    // Short of the space there is no overshoot.
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.insert(e, top - 1.0);
    assert_eq!(rig.summary().metrics.overshoot_mm, None);
}

#[test]
fn the_time_to_the_epidural_space_at_a_known_speed() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let e = Rig::site();
    let top = rig.top("epidural_space");
    rig.approach(e);
    rig.advance_to(e, top + 1.0, 8.0);
    let t = rig.summary().metrics.time_to_epidural_s.unwrap();
    // From the skin to the space's top at 8 mm/s, to the tick.
    assert!(close(t, top / 8.0, 0.0015), "{t} s vs {}", top / 8.0);
}

#[test]
fn pressure_checks_are_counted_and_the_probing_pattern_told_apart() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let e = Rig::site();
    let (isl, lf) = (
        rig.mid("interspinous_ligament"),
        rig.mid("ligamentum_flavum"),
    );
    rig.insert(e, isl - 5.0);
    rig.check_pressure(0.6);
    rig.advance_to(e, isl, 10.0);
    rig.plunger_force_n = 11.5; // the ligament holds the plunger
    rig.check_pressure(0.6);
    rig.advance_to(e, lf, 10.0);
    rig.check_pressure(0.6);
    let m = rig.summary().metrics;
    assert_eq!(m.pressure_checks, 3);
    assert_eq!(m.probing, Probing::Intermittent);
    // Each check where it was, at a stop, held 0.6 s, with the plunger's force.
    let layers: Vec<_> = m.checks.iter().map(|c| c.layer.as_deref()).collect();
    assert_eq!(
        layers,
        [
            Some("interspinous_ligament"),
            Some("interspinous_ligament"),
            Some("ligamentum_flavum")
        ]
    );
    for c in &m.checks {
        assert!(
            close(c.held_s, 0.6, 0.002) && c.advanced_mm.abs() < 1e-9,
            "{c:?}"
        );
    }
    assert!(close(m.checks[1].depth_mm, isl, 0.01));
    assert_eq!(
        (m.checks[0].peak_force_n, m.checks[1].peak_force_n),
        (0.0, 11.5)
    );
    assert!(m.checks[1].t_s < m.checks[2].t_s);

    // Held all the way through the ligaments: one long check, continuous.
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let top = rig.top("interspinous_ligament");
    let es = rig.mid("epidural_space");
    rig.insert(e, top);
    rig.syringe = true;
    rig.plunger = true;
    rig.advance_to(e, es, 5.0);
    rig.plunger = false;
    let m = rig.summary().metrics;
    assert_eq!(m.pressure_checks, 1);
    assert_eq!(m.probing, Probing::Continuous);
    // The one check advanced the needle from the ligament's top to the space's middle.
    let c = &m.checks[0];
    assert_eq!(c.layer.as_deref(), Some("interspinous_ligament"));
    assert!(close(c.advanced_mm, es - top, 0.01), "{c:?}");
    assert!(c.held_s > (es - top) / 5.0 - 0.01, "{c:?}");

    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.insert(e, es);
    let m = rig.summary().metrics;
    assert_eq!((m.pressure_checks, m.probing), (0, Probing::None));
}

#[test]
fn two_strikes_on_bone_are_two_contacts() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let e = Rig::site();
    rig.aim(NeedleAngles::default());
    rig.insert(e, 40.0);
    rig.withdraw(e, 20.0);
    rig.insert(e, 40.0);
    let m = rig.summary().metrics;
    assert_eq!(m.bone_contacts, 2);
    assert_eq!(m.reinsertions, 1);
}

#[test]
fn the_peak_force_is_the_largest_model_force_and_the_duration_the_span() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(target_angles());
    let es = rig.mid("epidural_space");
    rig.insert(Rig::site(), es);
    rig.withdraw(Rig::site(), 10.0);
    let truth = rig
        .outputs
        .iter()
        .filter(|o| o.in_tissue)
        .map(|o| o.force_n.norm())
        .fold(0.0, f64::max);
    let m = rig.summary().metrics;
    assert!(truth > 5.0, "the flavum resists: {truth} N");
    assert_eq!(m.peak_force_n, truth);
    let ticks = rig.outputs.len();
    assert!(
        close(m.duration_s, (ticks - 1) as f64 * 1e-3, 1e-9),
        "{} for {ticks}",
        m.duration_s
    );
}
