//! Every challenge of table 15: its points as the thesis lists them, and for each a scripted
//! trajectory on the real force model that completes it and one that fails it (or, where the rule
//! cannot fail, one that does not complete it, so that it is missed).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::{Rig, target_angles};
use nalgebra::Vector3;
use tuohy_model::{NeedleAngles, Params, Patient, ScaledStack};
use tuohy_trainer::catalogue::BUILTIN;
use tuohy_trainer::{
    Approach, Catalogue, Command, Difficulty, Mode, Outcome, ProcedureStep, Tool, Trainer,
    TrainerConfig, TrainerError, TrainerEvent, Warning,
};

// ------------------------------------------------------------------ the data file

#[test]
fn the_points_are_table_15s() {
    use ProcedureStep::*;
    // Table 15 of the thesis (Brazil 2017, section 5.3), row by row.
    let table_15: [(&str, ProcedureStep, &str, i32); 23] = [
        ("identify_l3", Tutorial, "Identify L3 vertebra", 100),
        ("identify_l4", Tutorial, "Identify L4 vertebra", 100),
        (
            "tutorial_locate_epidural_space",
            Tutorial,
            "Locate the epidural space (ES)",
            250,
        ),
        (
            "tutorial_perforate_dura",
            Tutorial,
            "Locate and perforate the dura-mater (DM)",
            100,
        ),
        (
            "locate_interspace",
            LocalAnaesthesia,
            // `{target}`: the session's interspace (L3-L4, table 15's, unless it names another).
            "Locate the {target} inter-vertebral space",
            100,
        ),
        (
            "clean_region",
            LocalAnaesthesia,
            "Clean the needle insertion region",
            50,
        ),
        (
            "insert_anaesthetic_syringe",
            LocalAnaesthesia,
            "Insert a syringe filled with anaesthetic fluid",
            100,
        ),
        (
            "apply_local_anaesthesia",
            LocalAnaesthesia,
            "Apply local anaesthesia",
            150,
        ),
        ("reach_skin", EpiduralInsertion, "Reach skin tissue", 50),
        (
            "puncture_fat",
            EpiduralInsertion,
            "Puncture subcutaneous fat",
            100,
        ),
        ("achieve_muscle", EpiduralInsertion, "Achieve muscle", 150),
        (
            "pressure_muscle",
            EpiduralInsertion,
            "Measure pressure (kPa) for muscle",
            100,
        ),
        (
            "reach_interspinous",
            EpiduralInsertion,
            "Reach interspinous ligament (ISL)",
            200,
        ),
        (
            "pressure_interspinous",
            EpiduralInsertion,
            "Measure ISL pressure (kPa)",
            200,
        ),
        (
            "pass_flavum",
            EpiduralInsertion,
            "Pass ligamentum flavum (LF)",
            200,
        ),
        (
            "pressure_flavum",
            EpiduralInsertion,
            "Measure LF pressure (kPa)",
            200,
        ),
        (
            "achieve_epidural_space",
            EpiduralInsertion,
            "Achieve epidural space (ES)",
            500,
        ),
        (
            "pressure_epidural",
            EpiduralInsertion,
            "Measure ES pressure (kPa)",
            200,
        ),
        (
            "dural_perforation",
            EpiduralInsertion,
            "Perforate dura-mater",
            -1000,
        ),
        ("reach_bone", EpiduralInsertion, "Reach bone", -250),
        (
            "insert_catheter",
            Catheter,
            "Insert catheter inside Tuohy needle",
            250,
        ),
        (
            "remove_needle",
            Catheter,
            "Remove Tuohy needle from body",
            250,
        ),
        (
            "fix_catheter",
            Catheter,
            "Fixate catheter on patient body",
            200,
        ),
    ];
    let c = Catalogue::builtin();
    assert_eq!(c.challenges.len(), 23);
    for (got, (id, step, name, points)) in c.challenges.iter().zip(table_15) {
        assert_eq!(
            (got.id.as_str(), got.step, got.name.as_str(), got.points),
            (id, step, name, points)
        );
    }
    let total: i32 = c.challenges.iter().map(|x| x.points).sum();
    assert_eq!(total, 3550 - 1250);
}

#[test]
fn each_modes_checklist_is_its_steps_challenges_in_order_without_the_penalties() {
    let c = Catalogue::builtin();
    let ids =
        |mode: Mode| -> Vec<&str> { c.checklist(mode).iter().map(|ch| ch.id.as_str()).collect() };
    let local = [
        "locate_interspace",
        "clean_region",
        "insert_anaesthetic_syringe",
        "apply_local_anaesthesia",
    ];
    let insertion = [
        "reach_skin",
        "puncture_fat",
        "achieve_muscle",
        "pressure_muscle",
        "reach_interspinous",
        "pressure_interspinous",
        "pass_flavum",
        "pressure_flavum",
        "achieve_epidural_space",
        "pressure_epidural",
    ];
    assert_eq!(ids(Mode::LocalAnaesthesia), local);
    assert_eq!(ids(Mode::NeedleInsertion), insertion);
    assert_eq!(
        ids(Mode::Tutorial),
        [
            "identify_l3",
            "identify_l4",
            "tutorial_locate_epidural_space",
            "tutorial_perforate_dura"
        ]
    );
    let full: Vec<&str> = local
        .iter()
        .chain(&insertion)
        .chain(&["insert_catheter", "remove_needle", "fix_catheter"])
        .copied()
        .collect();
    assert_eq!(ids(Mode::FullProcedure), full);
}

fn parse_with(from: &str, to: &str) -> tuohy_trainer::CatalogueError {
    let text = BUILTIN.1.replacen(from, to, 1);
    assert_ne!(text, BUILTIN.1, "the replacement applies");
    Catalogue::parse("challenges.toml", &text).unwrap_err()
}

#[test]
fn parse_errors_name_the_file_the_field_and_the_problem() {
    let e = parse_with("points = 50\n", "points = \"fifty\"\n");
    assert_eq!(e.file, "challenges.toml");
    assert_eq!(e.field, "challenges[5].points");
    assert!(e.problem.contains("expected i32"), "{e}");

    let e = parse_with("kind = \"touch_marker\"", "kind = \"teleport\"");
    assert!(e.field.starts_with("challenges[0].rule"), "{e}");
    assert!(e.problem.contains("teleport"), "{e}");

    let e = parse_with("radius_mm = 5.0 }", "radius_mm = -5.0 }");
    assert_eq!(e.field, "challenges[0].rule.radius_mm");
    assert!(e.problem.contains("above 0"), "{e}");

    let e = parse_with("id = \"identify_l4\"", "id = \"identify_l3\"");
    assert_eq!(e.field, "challenges[1].id");
    assert!(e.problem.contains("twice"), "{e}");

    let e = parse_with("goal = \"fix_catheter\"", "goal = \"reach_bone\"");
    assert_eq!(e.field, "modes[3].goal");

    let e = parse_with(
        "[[modes]]\nid = \"tutorial\"",
        "[[modes]\nid = \"tutorial\"",
    );
    assert!(e.field.starts_with("line "), "{e}");
    assert_eq!(
        e.to_string(),
        format!("challenges.toml: {}: {}", e.field, e.problem)
    );
}

#[test]
fn a_layer_the_patient_lacks_is_refused_with_its_field() {
    let text = BUILTIN.1.replacen(
        "reach_layer\", layer = \"fat\"",
        "reach_layer\", layer = \"fatt\"",
        1,
    );
    let c = Catalogue::parse("challenges.toml", &text).unwrap();
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.7, 30.0).unwrap());
    let config = TrainerConfig {
        mode: Mode::NeedleInsertion,
        difficulty: Difficulty::default(),
        seed: 0,
        patient_from_device: nalgebra::UnitQuaternion::identity(),
    };
    match Trainer::new(config, &c, &stack, None) {
        Err(TrainerError::Catalogue(e)) => {
            assert_eq!(e.field, "challenges[9].rule.layer");
            assert!(e.problem.contains("`fatt`"), "{e}");
        }
        other => panic!("{:?}", other.map(|_| "a trainer")),
    }
    // Checked in every mode, not only those whose steps use the challenge.
    let local = TrainerConfig {
        mode: Mode::LocalAnaesthesia,
        ..config
    };
    assert!(Trainer::new(local, &c, &stack, None).is_err());
    let bad = Difficulty {
        blood_probability: 1.5,
        ..Difficulty::default()
    };
    assert!(
        Trainer::new(
            TrainerConfig {
                difficulty: bad,
                ..config
            },
            &c,
            &stack,
            None
        )
        .is_err()
    );
}

// ------------------------------------------------------------------ tutorial

fn marker(rig: &Rig, v: &str) -> Vector3<f64> {
    let m = rig.trainer.anatomy().marker(v).unwrap().position_mm;
    Vector3::new(m[0], m[1], m[2])
}

#[test]
fn identify_l3_and_l4_by_touching_their_markers() {
    let mut rig = Rig::new(Mode::Tutorial);
    let l3 = marker(&rig, "L3");
    rig.move_to(l3 + Vector3::new(0.0, 0.0, 2.0), 50.0);
    assert!(rig.completed("identify_l3"));
    assert!(!rig.completed("identify_l4"));
    let l4 = marker(&rig, "L4");
    rig.move_to(l4 + Vector3::new(1.0, 1.0, 1.0), 50.0);
    assert!(rig.completed("identify_l4"));
}

#[test]
fn near_a_marker_is_not_touching_it() {
    let mut rig = Rig::new(Mode::Tutorial);
    let l3 = marker(&rig, "L3");
    let l4 = marker(&rig, "L4");
    rig.move_to(l3 + Vector3::new(0.0, 0.0, 8.0), 50.0);
    rig.move_to(l4 + Vector3::new(6.0, 0.0, 0.0), 50.0);
    assert!(rig.missed("identify_l3") && rig.missed("identify_l4"));
}

#[test]
fn the_tutorial_locates_the_epidural_space_and_perforates_the_dura() {
    let mut rig = Rig::new(Mode::Tutorial);
    let e = Rig::site();
    let es = rig.mid("epidural_space");
    rig.insert(e, es);
    assert!(rig.completed("tutorial_locate_epidural_space"));
    assert!(!rig.completed("tutorial_perforate_dura"));
    let csf = rig.mid("cerebrospinal_fluid");
    rig.advance_to(e, csf, 10.0);
    assert!(rig.completed("tutorial_perforate_dura"));
    // The model's own dural puncture: the warning sounds, and in the tutorial it is the goal.
    assert!(rig.events.iter().any(|x| matches!(
        x,
        TrainerEvent::Warning {
            warning: Warning::DuralPuncture,
            ..
        }
    )));
    let s = rig.summary();
    assert_eq!(s.outcome, Outcome::Success);
    assert_eq!(s.points, 350);
    assert_eq!(s.score, 350);
    assert!(s.metrics.dural_puncture);
}

#[test]
fn stopping_in_the_flavum_neither_locates_the_space_nor_perforates_the_dura() {
    let mut rig = Rig::new(Mode::Tutorial);
    let lf = rig.mid("ligamentum_flavum");
    rig.insert(Rig::site(), lf);
    assert!(rig.missed("tutorial_locate_epidural_space"));
    assert!(rig.missed("tutorial_perforate_dura"));
    assert_eq!(rig.summary().outcome, Outcome::Failed);
}

// ------------------------------------------------------------------ local anaesthesia

#[test]
fn marking_the_l3_l4_interspace() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    assert_eq!(rig.trainer.tool(), Tool::Palpation);
    rig.move_to(Vector3::new(1.0, 2.0, 0.5), 50.0);
    rig.command(Command::Mark);
    assert!(rig.completed("locate_interspace"));
    assert_eq!(rig.trainer.state().mark_mm, Some([1.0, 2.0]));
}

#[test]
fn marking_the_l2_l3_interspace_fails() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    // Marking with another tool is refused, not judged.
    rig.tool(Tool::Swab);
    rig.command(Command::Mark);
    assert_eq!(rig.trainer.state().mark_mm, None);
    rig.tool(Tool::Palpation);
    rig.move_to(Vector3::new(0.0, 36.0, 0.5), 50.0);
    rig.command(Command::Mark);
    let reason = rig.failed("locate_interspace").unwrap();
    assert!(reason.contains("36 mm from the L3-L4"), "{reason}");
}

#[test]
fn swabbing_around_the_mark_cleans_the_region() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    let a = rig.trainer.anatomy().clone();
    rig.move_to(Vector3::new(0.0, 0.0, 0.5), 50.0);
    rig.command(Command::Mark);
    rig.tool(Tool::Swab);
    rig.swab_raster(&a, 0.0, 0.0, 26.0, 4.0);
    assert!(rig.completed("clean_region"));
    assert!(rig.trainer.state().swab_coverage >= 0.8);
}

#[test]
fn swabbing_half_the_region_or_needling_first_does_not_clean_it() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    let a = rig.trainer.anatomy().clone();
    rig.tool(Tool::Swab);
    rig.swab_raster(&a, 0.0, -13.0, 13.0, 4.0); // the caudal half only
    let c = rig.trainer.state().swab_coverage;
    assert!(c > 0.3 && c < 0.8, "{c}");
    assert!(!rig.completed("clean_region"));
    rig.tool(Tool::AnaestheticSyringe);
    rig.aim(NeedleAngles::default());
    let fat = rig.mid("fat");
    rig.insert(Rig::site(), fat);
    assert!(
        rig.failed("clean_region")
            .unwrap()
            .contains("before the skin was clean")
    );
}

#[test]
fn the_anaesthetic_syringe_into_the_skin_at_the_mark() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    rig.move_to(Vector3::new(0.0, 0.0, 0.5), 50.0);
    rig.command(Command::Mark);
    rig.tool(Tool::AnaestheticSyringe);
    rig.aim(NeedleAngles::default());
    let fat = rig.mid("fat");
    rig.insert(Vector3::new(3.0, 0.0, 0.0), fat);
    assert!(rig.completed("insert_anaesthetic_syringe"));
}

#[test]
fn the_anaesthetic_syringe_far_from_the_mark_or_after_the_tuohy_does_not_count() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    rig.move_to(Vector3::new(0.0, 0.0, 0.5), 50.0);
    rig.command(Command::Mark);
    rig.tool(Tool::AnaestheticSyringe);
    rig.aim(NeedleAngles::default());
    let fat = rig.mid("fat");
    rig.insert(Vector3::new(0.0, -20.0, 0.0), fat);
    rig.withdraw(Vector3::new(0.0, -20.0, 0.0), 50.0);
    assert!(!rig.completed("insert_anaesthetic_syringe"));
    rig.tool(Tool::Tuohy);
    rig.insert(Rig::site(), fat);
    let reason = rig.failed("insert_anaesthetic_syringe").unwrap();
    assert!(reason.contains("before the local anaesthetic"), "{reason}");
    assert!(rig.failed("apply_local_anaesthesia").is_some());
}

#[test]
fn injecting_in_the_fat_applies_the_local_anaesthesia() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    rig.local_anaesthesia();
    for id in [
        "locate_interspace",
        "clean_region",
        "insert_anaesthetic_syringe",
        "apply_local_anaesthesia",
    ] {
        assert!(rig.completed(id), "{id}");
    }
    let s = rig.summary();
    assert_eq!(s.outcome, Outcome::Success);
    assert_eq!(s.score, 400);
    assert!(
        rig.events
            .iter()
            .any(|e| matches!(e, TrainerEvent::StepChanged { step: None, .. }))
    );
}

#[test]
fn injecting_too_briefly_or_too_deep_does_not() {
    let mut rig = Rig::new(Mode::LocalAnaesthesia);
    rig.tool(Tool::AnaestheticSyringe);
    rig.aim(NeedleAngles::default());
    let fat = rig.mid("fat");
    rig.insert(Rig::site(), fat);
    rig.plunger = true;
    rig.hold(0.5);
    rig.plunger = false;
    assert!(!rig.completed("apply_local_anaesthesia"));
    let isl = rig.mid("interspinous_ligament") - 10.0;
    rig.advance_to(Rig::site(), isl, 10.0);
    rig.plunger = true;
    rig.hold(1.5);
    rig.plunger = false;
    assert!(rig.missed("apply_local_anaesthesia"));
}

// ------------------------------------------------------------------ epidural needle insertion

const INSERTION: [&str; 10] = [
    "reach_skin",
    "puncture_fat",
    "achieve_muscle",
    "pressure_muscle",
    "reach_interspinous",
    "pressure_interspinous",
    "pass_flavum",
    "pressure_flavum",
    "achieve_epidural_space",
    "pressure_epidural",
];

#[test]
fn a_clean_insertion_completes_every_insertion_challenge() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    for id in INSERTION {
        assert!(rig.completed(id), "{id}");
    }
    assert!(!rig.completed("dural_perforation") && !rig.completed("reach_bone"));
    let s = rig.summary();
    assert_eq!(s.outcome, Outcome::Success);
    assert_eq!(s.points, 1900);
    assert_eq!(s.score, 1900);
    assert!(s.failed.is_empty() && s.missed.is_empty(), "{s:?}");
    assert_eq!(rig.trainer.state().step, None);
}

#[test]
fn a_clean_paramedian_insertion_scores_as_much_with_the_interspinous_challenges_not_applicable() {
    let difficulty = Difficulty {
        approach: Approach::Paramedian,
        ..Difficulty::default()
    };
    let mut rig = Rig::with(Mode::NeedleInsertion, difficulty, 1);
    let (e, dir) = Rig::paramedian();
    rig.tool(Tool::Tuohy);
    rig.aim_along(dir);
    rig.approach(e);
    rig.advance_to(e, 1.0, 10.0);
    for tissue in ["paraspinal_muscle", "ligamentum_flavum", "epidural_space"] {
        let d = rig.mid_on_path(tissue);
        rig.advance_to(e, d, 10.0);
        rig.check_pressure(0.6);
    }
    for id in INSERTION {
        let na = id.contains("interspinous");
        assert_eq!(rig.completed(id), !na, "{id}");
    }
    let s = rig.summary();
    assert_eq!(s.outcome, Outcome::Success);
    let na: Vec<&str> = s.not_applicable.iter().map(|c| c.id.as_str()).collect();
    assert_eq!(na, ["reach_interspinous", "pressure_interspinous"]);
    assert!(
        s.not_applicable[0]
            .reason
            .as_ref()
            .unwrap()
            .contains("paramedian")
    );
    // 1,500 points of the 1,900 a midline attempt can earn, made up by the multiplier.
    assert_eq!(s.points, 1500);
    assert!(
        (s.multiplier - 1900.0 / 1500.0).abs() < 1e-12,
        "{}",
        s.multiplier
    );
    assert_eq!(s.score, 1900);
    assert!(s.failed.is_empty() && s.missed.is_empty(), "{s:?}");
}

#[test]
fn on_the_midline_every_challenge_applies_and_the_paramedian_one_says_what_its_muscle_is() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    let s = rig.summary();
    assert!(s.not_applicable.is_empty());
    assert_eq!(s.multiplier, 1.0);
    let difficulty = Difficulty {
        approach: Approach::Paramedian,
        ..Difficulty::default()
    };
    let mut rig = Rig::with(Mode::NeedleInsertion, difficulty, 1);
    rig.tool(Tool::Tuohy);
    rig.hold(0.01);
    let next = rig.trainer.state().next_challenge.unwrap();
    assert_eq!(next.id, "reach_skin");
    rig.insert(Rig::site(), 2.0);
    rig.insert(Rig::site(), rig.top("supraspinous_ligament") - 1.0);
    let next = rig.trainer.state().next_challenge.unwrap();
    assert_eq!(next.id, "achieve_muscle");
    assert!(next.description.contains("paraspinal muscle"), "{next:?}");
}

#[test]
fn stopping_short_of_each_layer_misses_its_challenge() {
    for (id, layer) in [
        ("puncture_fat", "fat"),
        ("achieve_muscle", "supraspinous_ligament"),
        ("reach_interspinous", "interspinous_ligament"),
        ("pass_flavum", "epidural_space"),
        ("achieve_epidural_space", "epidural_space"),
    ] {
        let mut rig = Rig::new(Mode::NeedleInsertion);
        let short = rig.top(layer) - 0.5;
        rig.insert(Rig::site(), short);
        assert!(rig.missed(id), "{id}");
        assert!(rig.completed("reach_skin"), "{id}");
    }
    // Hovering over the skin does not reach it.
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.move_to(Vector3::new(0.0, 0.0, 1.0), 50.0);
    rig.hold(0.5);
    assert!(rig.missed("reach_skin"));
}

#[test]
fn advancing_past_a_layer_without_testing_its_pressure_fails_that_check() {
    let layers = [
        ("pressure_muscle", "supraspinous_ligament"),
        ("pressure_interspinous", "interspinous_ligament"),
        ("pressure_flavum", "ligamentum_flavum"),
        ("pressure_epidural", "epidural_space"),
    ];
    for (skipped, _) in layers {
        let mut rig = Rig::new(Mode::NeedleInsertion);
        let e = Rig::site();
        rig.approach(e);
        for (id, layer) in layers {
            let d = rig.mid(layer);
            rig.advance_to(e, d, 10.0);
            if id != skipped {
                rig.check_pressure(0.6);
            }
        }
        // Past the last layer tested (into the dura for the epidural space's check).
        let beyond = rig.mid("dura_mater");
        rig.advance_to(e, beyond, 10.0);
        let reason = rig.failed(skipped).unwrap_or_default();
        assert!(
            reason.contains("before the pressure was tested"),
            "{skipped}: {reason}"
        );
        for (id, _) in layers.iter().filter(|(id, _)| *id != skipped) {
            assert!(rig.completed(id), "{id} with {skipped} skipped");
        }
    }
}

#[test]
fn a_press_too_short_is_not_a_pressure_check() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let isl = rig.mid("interspinous_ligament");
    rig.insert(Rig::site(), isl);
    rig.check_pressure(0.3);
    rig.check_pressure(0.3);
    assert!(!rig.completed("pressure_interspinous"));
    // Without the syringe fitted the plunger tests nothing.
    rig.syringe = false;
    rig.plunger = true;
    rig.hold(0.8);
    rig.plunger = false;
    assert!(!rig.completed("pressure_interspinous"));
    rig.check_pressure(0.6);
    assert!(rig.completed("pressure_interspinous"));
}

#[test]
fn perforating_the_dura_costs_1000_and_zeroes_the_score() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    let csf = rig.mid("cerebrospinal_fluid");
    rig.advance_to(Rig::site(), csf, 10.0);
    assert!(rig.completed("dural_perforation"));
    assert!(rig.events.iter().any(|x| matches!(
        x,
        TrainerEvent::Warning {
            warning: Warning::DuralPuncture,
            ..
        }
    )));
    let s = rig.summary();
    assert_eq!(s.outcome, Outcome::DuralPuncture);
    assert_eq!(s.points, 1900 - 1000);
    assert_eq!(s.score, 0);
    assert!(s.metrics.dural_puncture);
    assert!(s.metrics.overshoot_mm.unwrap() > 5.0);
}

#[test]
fn stopping_in_the_epidural_space_keeps_the_dura_whole() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    rig.hold(1.0);
    rig.withdraw(Rig::site(), 20.0);
    assert!(!rig.completed("dural_perforation"));
    assert!(!rig.summary().metrics.dural_puncture);
}

#[test]
fn a_perpendicular_needle_strikes_the_l4_spinous_process() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(NeedleAngles::default());
    let lf = rig.mid("ligamentum_flavum");
    rig.insert(Rig::site(), lf);
    assert!(rig.completed("reach_bone"));
    assert!(rig.events.iter().any(|x| matches!(
        x,
        TrainerEvent::Warning {
            warning: Warning::BoneContact,
            ..
        }
    )));
    let s = rig.summary();
    assert_eq!(s.metrics.bone_contacts, 1);
    // 50 + 100 + 150 + 200 for the layers reached, -250 for the bone.
    assert_eq!(s.points, 250);
}

#[test]
fn a_needle_on_a_spinous_process_strikes_it_and_one_in_the_channel_does_not() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let tip = rig.trainer.anatomy().process("L3").unwrap().tip_depth_mm;
    rig.aim(NeedleAngles::default());
    rig.insert(Vector3::new(0.0, 18.0, 0.0), tip + 2.0);
    assert!(rig.completed("reach_bone"));

    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(target_angles());
    let es = rig.mid("epidural_space");
    rig.insert(Rig::site(), es);
    assert!(!rig.completed("reach_bone"));
    assert_eq!(rig.summary().metrics.bone_contacts, 0);
}

#[test]
fn a_lateral_miss_meets_the_lamina_felt_through_the_proxy() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    let a = rig.trainer.anatomy();
    assert!(a.has_spine());
    // Over L3's lamina, 8 mm off the midline, at the target angle: past the process, short of
    // the window.
    let y = a.process("L3").unwrap().y_mm;
    rig.aim(target_angles());
    let deep = rig.top("epidural_space") + 6.0;
    rig.insert(Vector3::new(8.0, y, 0.0), deep);
    assert!(rig.completed("reach_bone"));
    let bone_warnings = rig
        .events
        .iter()
        .filter(|x| {
            matches!(
                x,
                TrainerEvent::Warning {
                    warning: Warning::BoneContact,
                    ..
                }
            )
        })
        .count();
    assert_eq!(bone_warnings, 1);
    assert_eq!(rig.summary().metrics.bone_contacts, 1);
    // The lamina holds the needle: its tip stays on the surface while the hand goes on, and the
    // bone pushes back with the spring.
    let last = *rig.outputs.last().unwrap();
    assert!(last.bone_piece.is_some());
    let lag = (rig.tip - last.tip_mm).norm();
    assert!(lag > 3.0, "the device is {lag} mm past the surface");
    assert!(
        last.bone_n.norm() > 0.9 * 0.9 * lag,
        "{} N for {lag} mm",
        last.bone_n.norm()
    );
    assert_eq!(rig.trainer.anatomy().bone_at(&last.tip_mm), None);
}

#[test]
fn the_interspace_to_find_is_the_sessions_target() {
    // The default is table 15's: L3-L4, by name and on the skin.
    let rig = Rig::new(Mode::LocalAnaesthesia);
    let next = rig.trainer.state().next_challenge.unwrap();
    assert_eq!(next.name, "Locate the L3-L4 inter-vertebral space");
    assert_eq!(rig.trainer.anatomy().target_y_mm(), 0.0);
    // Aimed at L4-L5: named so, and a mark at L3-L4 does not find it while one at L4-L5 does.
    let difficulty = Difficulty {
        interspace: tuohy_trainer::TargetInterspace::L4L5,
        ..Difficulty::default()
    };
    let mut rig = Rig::with(Mode::LocalAnaesthesia, difficulty, 1);
    let next = rig.trainer.state().next_challenge.unwrap();
    assert_eq!(next.name, "Locate the L4-L5 inter-vertebral space");
    assert!(
        next.description.ends_with("mark the gap at L4-L5."),
        "{}",
        next.description
    );
    let y = rig.trainer.anatomy().interspace("L4-L5").unwrap().y_mm;
    assert!(
        (y - rig.trainer.anatomy().target_y_mm()).abs() < 1e-12 && y < -30.0,
        "{y}"
    );
    let mark = |rig: &mut Rig, y: f64| {
        rig.tool(Tool::Palpation);
        rig.move_to(Vector3::new(0.0, y, 0.5), 100.0);
        rig.command(Command::Mark);
    };
    mark(&mut rig, 0.0);
    // The summary says which space was meant and which was found.
    let reason = rig.failed("locate_interspace").unwrap();
    assert!(
        reason.contains("from the L4-L5 space, at L3-L4"),
        "{reason}"
    );
    let mut rig = Rig::with(Mode::LocalAnaesthesia, difficulty, 1);
    mark(&mut rig, y);
    assert!(rig.completed("locate_interspace"));
}

// ------------------------------------------------------------------ catheter placement

/// A full procedure up to the catheter step, the needle's tip in the epidural space.
fn at_the_catheter(difficulty: Difficulty) -> Rig {
    let mut rig = Rig::with(Mode::FullProcedure, difficulty, 3);
    rig.local_anaesthesia();
    rig.clean_insertion();
    assert_eq!(rig.trainer.state().step, Some(ProcedureStep::Catheter));
    rig
}

fn no_vein() -> Difficulty {
    Difficulty {
        blood_probability: 0.0,
        ..Difficulty::default()
    }
}

fn thread(rig: &mut Rig, mm: f64) {
    rig.command(Command::RotateBevel { deg: -90.0 });
    rig.tool(Tool::Catheter);
    rig.command(Command::AdvanceCatheter { mm });
}

#[test]
fn the_catheter_threaded_35_mm_with_the_bevel_to_the_head() {
    let mut rig = at_the_catheter(no_vein());
    // The stylus as aimed faces the patient's left.
    assert!((rig.trainer.state().bevel_deg - 90.0).abs() < 1.0);
    thread(&mut rig, 20.0);
    assert!(rig.trainer.state().bevel_deg.abs() < 1.0);
    assert!(!rig.completed("insert_catheter"));
    rig.command(Command::AdvanceCatheter { mm: 15.0 });
    assert!(rig.completed("insert_catheter"));
}

#[test]
fn the_catheter_threaded_with_the_bevel_sideways_fails() {
    let mut rig = at_the_catheter(no_vein());
    // Not yet: catheter commands outside the catheter tool are refused.
    rig.command(Command::AdvanceCatheter { mm: 5.0 });
    assert_eq!(rig.trainer.state().catheter.beyond_tip_mm, 0.0);
    rig.tool(Tool::Catheter);
    rig.command(Command::AdvanceCatheter { mm: 5.0 });
    let reason = rig.failed("insert_catheter").unwrap();
    assert!(reason.contains("90 degrees away from the head"), "{reason}");
}

#[test]
fn the_needle_withdrawn_slowly_leaves_the_catheter_in_the_space() {
    let mut rig = at_the_catheter(no_vein());
    thread(&mut rig, 35.0);
    rig.tool(Tool::Tuohy);
    rig.withdraw(Rig::site(), 10.0);
    assert!(rig.completed("remove_needle"));
    assert_eq!(rig.trainer.state().catheter.in_space_mm, 35.0);
    // So does the careful removal by command.
    let mut rig = at_the_catheter(no_vein());
    thread(&mut rig, 35.0);
    rig.command(Command::RemoveNeedle);
    assert!(rig.completed("remove_needle"));
}

#[test]
fn the_needle_pulled_out_fast_drags_the_catheter_or_removed_first_fails() {
    let mut rig = at_the_catheter(no_vein());
    thread(&mut rig, 35.0);
    rig.tool(Tool::Tuohy);
    rig.withdraw(Rig::site(), 60.0);
    let reason = rig.failed("remove_needle").unwrap();
    assert!(reason.contains("came out with the needle"), "{reason}");
    assert!(rig.trainer.state().catheter.in_space_mm < 1.0);

    let mut rig = at_the_catheter(no_vein());
    rig.command(Command::RemoveNeedle);
    assert!(rig.failed("remove_needle").is_some());
    assert!(rig.failed("insert_catheter").is_some());
}

#[test]
fn fixing_the_catheter_completes_the_procedure() {
    let mut rig = at_the_catheter(no_vein());
    thread(&mut rig, 35.0);
    // Fixing with the needle in is refused.
    rig.command(Command::FixCatheter);
    assert!(!rig.completed("fix_catheter") && rig.failed("fix_catheter").is_none());
    rig.command(Command::RemoveNeedle);
    rig.command(Command::FixCatheter);
    assert!(rig.completed("fix_catheter"));
    let s = rig.summary();
    assert_eq!(s.outcome, Outcome::Success);
    assert_eq!(s.points, 400 + 1900 + 700);
    assert!(s.failed.is_empty() && s.missed.is_empty(), "{s:?}");
}

#[test]
fn fixing_with_too_little_catheter_in_the_space_fails() {
    let mut rig = at_the_catheter(no_vein());
    thread(&mut rig, 35.0);
    rig.command(Command::RemoveNeedle);
    rig.command(Command::WithdrawCatheter { mm: 10.0 });
    rig.command(Command::FixCatheter);
    let reason = rig.failed("fix_catheter").unwrap();
    assert!(reason.contains("25 mm"), "{reason}");
    assert_eq!(rig.summary().outcome, Outcome::Failed);
}

#[test]
fn blood_in_the_catheter_calls_for_withdrawal_and_a_turned_reinsertion() {
    let vein = Difficulty {
        blood_probability: 1.0,
        ..Difficulty::default()
    };
    let mut rig = at_the_catheter(vein);
    assert!(rig.trainer.has_vein());
    let bloods = |rig: &Rig| {
        rig.events
            .iter()
            .filter(|e| {
                matches!(
                    e,
                    TrainerEvent::Warning {
                        warning: Warning::BloodInCatheter,
                        ..
                    }
                )
            })
            .count()
    };
    thread(&mut rig, 35.0);
    assert_eq!(bloods(&rig), 1);
    assert!(rig.trainer.state().catheter.blood);
    assert!(!rig.completed("insert_catheter"));
    // Withdrawn and threaded again the same way: the same vein.
    rig.command(Command::WithdrawCatheter { mm: 35.0 });
    assert!(!rig.trainer.state().catheter.blood);
    rig.command(Command::AdvanceCatheter { mm: 35.0 });
    assert_eq!(bloods(&rig), 2);
    assert!(!rig.completed("insert_catheter"));
    // Withdrawn, the needle turned 15 degrees, threaded again: clear.
    rig.command(Command::WithdrawCatheter { mm: 35.0 });
    rig.command(Command::RotateBevel { deg: 15.0 });
    rig.command(Command::AdvanceCatheter { mm: 35.0 });
    assert_eq!(bloods(&rig), 2);
    assert!(rig.completed("insert_catheter"));
    assert!(rig.summary().blood_in_catheter);
}

#[test]
fn without_a_vein_there_is_no_blood_and_the_draw_follows_the_seed() {
    let mut rig = at_the_catheter(no_vein());
    thread(&mut rig, 35.0);
    assert!(!rig.trainer.state().catheter.blood);
    assert!(!rig.summary().blood_in_catheter);
    // With p = 0.5 the seeds split, and each seed always draws the same.
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.7, 30.0).unwrap());
    let veins = |seed| {
        let config = TrainerConfig {
            mode: Mode::FullProcedure,
            difficulty: Difficulty {
                blood_probability: 0.5,
                ..Difficulty::default()
            },
            seed,
            patient_from_device: nalgebra::UnitQuaternion::identity(),
        };
        Trainer::new(config, &Catalogue::builtin(), &stack, None)
            .unwrap()
            .has_vein()
    };
    let draws: Vec<bool> = (0..40).map(veins).collect();
    let n = draws.iter().filter(|v| **v).count();
    assert!((10..=30).contains(&n), "{n} of 40");
    assert_eq!(draws, (0..40).map(veins).collect::<Vec<_>>());
}
