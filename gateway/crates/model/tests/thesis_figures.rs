//! Golden values from the thesis: figure 34 (tables 12/13), figure 61 (tables 16/17), and the
//! trainer's profile keeping the loss of resistance while losing table 12's false one.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use tuohy_model::curve::StraightInsertion;
use tuohy_model::{Model, ModelOutput, Patient, Profile, ScaledStack, Stage, Terms};

fn reference_curve(
    set: &tuohy_model::params::ForceLawSet,
    max_depth_mm: f64,
) -> (Model, Vec<ModelOutput>) {
    let p = common::params();
    let config = tuohy_model::ModelConfig {
        terms: Terms::NONE,
        ..common::config(1, false)
    };
    let mut model = Model::new(
        &p,
        Profile::reference(set),
        ScaledStack::new(&p.stack, 1.0),
        config,
    )
    .unwrap();
    // A high speed and the coarse default step must not matter: the reference has no damping.
    let rows = StraightInsertion {
        speed_mm_s: 50.0,
        step_mm: 0.01,
        max_depth_mm,
    }
    .run(&mut model);
    (model, rows)
}

fn in_layer<'a>(model: &Model, rows: &'a [ModelOutput], name: &str) -> Vec<&'a ModelOutput> {
    rows.iter()
        .filter(|r| r.layer.is_some_and(|l| model.layer_name(l) == name))
        .collect()
}

fn first_post(rows: &[&ModelOutput]) -> f64 {
    rows.iter()
        .find(|r| r.stage == Stage::Post)
        .unwrap()
        .depth_mm
}

fn max_force(rows: &[&ModelOutput]) -> f64 {
    rows.iter()
        .map(|r| r.force.axial_n)
        .fold(f64::MIN, f64::max)
}

#[test]
fn figure_34_skin_punctures_near_13_9_mm_at_6_04_n() {
    let p = common::params();
    let (model, rows) = reference_curve(&p.holton, 70.0);
    let skin = in_layer(&model, &rows, "skin");
    let at = first_post(&skin);
    assert!((13.85..=13.97).contains(&at), "skin puncture at {at} mm");
    let peak = skin
        .iter()
        .filter(|r| r.stage == Stage::Pre)
        .map(|r| r.force.axial_n)
        .fold(0.0, f64::max);
    assert!((peak - 6.04).abs() < 0.01, "skin peak {peak} N");
}

#[test]
fn figure_34_muscle_punctures_near_19_2_to_19_4_mm() {
    let p = common::params();
    let (model, rows) = reference_curve(&p.holton, 70.0);
    let at = first_post(&in_layer(&model, &rows, "muscle"));
    assert!((19.2..=19.4).contains(&at), "muscle puncture at {at} mm");
}

#[test]
fn figure_34_flavum_peak_then_loss_of_resistance() {
    let p = common::params();
    let (model, rows) = reference_curve(&p.holton, 70.0);
    let lf = in_layer(&model, &rows, "ligamentum_flavum");
    let peak = max_force(&lf);
    assert!((peak - 12.133).abs() < 0.005, "flavum peak {peak} N");
    let last_lf = lf.last().unwrap();
    let first_es = in_layer(&model, &rows, "epidural_space")[0];
    assert!(
        (first_es.force.axial_n - 2.437).abs() < 1e-9,
        "{}",
        first_es.force.axial_n
    );
    assert!(
        last_lf.force.axial_n > 4.4,
        "the flavum ends at {} N",
        last_lf.force.axial_n
    );
    assert!(
        (first_es.depth_mm - last_lf.depth_mm) < 0.011,
        "the drop is immediate"
    );
    // Read literally, table 12 starts the flavum 2.9 N below where the interspinous ends.
    let isl_end = in_layer(&model, &rows, "interspinous_ligament")
        .last()
        .unwrap()
        .force
        .axial_n;
    assert!((isl_end - 7.467).abs() < 1e-9 && (lf[0].force.axial_n - 4.533).abs() < 0.02);
}

#[test]
fn figure_34_bone_reaches_50_n_and_stays() {
    let p = common::params();
    let (model, rows) = reference_curve(&p.holton, 75.0);
    let bone = in_layer(&model, &rows, "bone");
    assert!(
        bone.iter().all(|r| r.stage == Stage::Pre),
        "bone is never punctured"
    );
    assert_eq!(max_force(&bone), 50.0);
    assert_eq!(bone.last().unwrap().force.axial_n, 50.0);
}

#[test]
fn figure_61_bovine_liver_punctures_at_2_24_n() {
    let p = common::params();
    let (_, rows) = reference_curve(&p.okamura, 40.0);
    let refs: Vec<&ModelOutput> = rows.iter().collect();
    let at = first_post(&refs);
    assert!((16.6..=16.7).contains(&at), "liver puncture at {at} mm");
    let peak = max_force(&refs);
    assert!((peak - 2.241).abs() < 0.01, "{peak}");
    let after = rows
        .iter()
        .find(|r| r.stage == Stage::Post)
        .unwrap()
        .force
        .axial_n;
    assert!((after - 0.94).abs() < 0.01, "{after}");
    // Friction then grows slowly with depth, as in Okamura's data.
    assert!(rows.last().unwrap().force.axial_n > after + 0.2);
}

#[test]
fn trainer_keeps_the_true_loss_of_resistance_and_drops_the_false_one() {
    let p = common::params();
    for (w, h, a) in [(58.2, 1.72, 19.0), (70.0, 1.70, 30.0), (119.5, 1.56, 34.0)] {
        let stack = ScaledStack::for_patient(&p.stack, &Patient::new(w, h, a).unwrap());
        let dse = stack.dse_mm();
        let mut model = Model::training(&p, stack, common::config(1, false)).unwrap();
        let rows = StraightInsertion {
            speed_mm_s: 3.0,
            step_mm: 0.01,
            max_depth_mm: dse + 3.0,
        }
        .run(&mut model);
        let before = rows.iter().rfind(|r| r.depth_mm < dse).unwrap();
        let after = rows.iter().find(|r| r.depth_mm >= dse).unwrap();
        assert_eq!(model.layer_name(after.layer.unwrap()), "epidural_space");
        assert!(
            before.force.axial_n - after.force.axial_n > 1.5,
            "LOR at {dse}: {} -> {}",
            before.force.axial_n,
            after.force.axial_n
        );
        let lf_peak = rows
            .iter()
            .filter(|r| r.depth_mm < dse)
            .map(|r| r.force.axial_n)
            .fold(0.0, f64::max);
        assert!((lf_peak - 12.133).abs() < 0.1, "flavum peak {lf_peak}");
        // No drop of more than 0.3 N between two samples from the interspinous ligament's
        // puncture to the flavum's.
        let isl = rows
            .iter()
            .position(|r| {
                model.layer_name(r.layer.unwrap()) == "interspinous_ligament"
                    && r.stage == Stage::Post
            })
            .unwrap();
        let lf_pop = rows
            .iter()
            .position(|r| {
                model.layer_name(r.layer.unwrap()) == "ligamentum_flavum" && r.stage == Stage::Post
            })
            .unwrap();
        for pair in rows[isl..lf_pop].windows(2) {
            assert!(
                pair[1].force.axial_n > pair[0].force.axial_n - 0.3,
                "false drop at {} mm",
                pair[1].depth_mm
            );
        }
    }
}
