//! A store of sessions with known values for the study export's tests (the server's, the
//! command's, and the pyarrow round trip of scripts/test), written through the store's own
//! methods as the station writes them.

#![allow(dead_code)] // each test uses part of it

use tuohy_protocol as proto;
use tuohy_server::store::{FinishedSession, SessionStore, SqliteStore};

/// Monday 7 December 2026, 00:00:00 UTC.
pub const MONDAY: i64 = 1_796_601_600;

/// The thin patient (section 4.1) as the session showed it.
pub fn thin() -> proto::PatientView {
    proto::PatientView {
        patient: proto::PatientSpec {
            weight_kg: 58.2,
            height_m: 1.72,
            age_years: 19.0,
        },
        scale_factor: 1.095,
        bmi: 19.67,
        layers: vec![],
        dse_mm: 46.3,
    }
}

/// A custom patient.
pub fn custom() -> proto::PatientView {
    proto::PatientView {
        patient: proto::PatientSpec {
            weight_kg: 81.5,
            height_m: 1.8,
            age_years: 44.0,
        },
        scale_factor: 1.2,
        bmi: 25.15,
        layers: vec![],
        dse_mm: 52.75,
    }
}

/// The first attempt's options: none of them the default.
pub fn options_a() -> proto::SessionOptions {
    proto::SessionOptions {
        false_lor: true,
        gauge: "17G".into(),
        tip: proto::Tip::Coned,
        seed: Some(42),
        aids: tuohy_trainer::VisualAids {
            depth: false,
            layers_visible: true,
            angles: false,
            force_readout: true,
        },
        spine_flexion: 0.75,
        interspace: tuohy_trainer::TargetInterspace::L2L3,
        approach: tuohy_trainer::Approach::Paramedian,
        sex: Some(tuohy_trainer::Sex::Female),
        blood_probability: 0.25,
        practice: false,
    }
}

/// The first attempt's metrics: every value present, none round.
pub fn metrics_a() -> tuohy_trainer::Metrics {
    tuohy_trainer::Metrics {
        time_to_epidural_s: Some(41.125),
        pressure_checks: 7,
        probing: tuohy_trainer::Probing::Intermittent,
        overshoot_mm: Some(1.3),
        bone_contacts: 1,
        redirections: 2,
        reinsertions: 3,
        dural_puncture: false,
        entry_mm: Some([0.7, -12.25, 0.1]),
        entry_from_midline_mm: Some(0.7),
        entry_from_interspace_mm: Some(2.35),
        vertical_deg: Some(16.5),
        horizontal_deg: Some(-3.25),
        vertical_deviation_deg: Some(1.5),
        horizontal_deviation_deg: Some(3.25),
        peak_force_n: 6.875,
        duration_s: 83.5,
        checks: vec![tuohy_trainer::PressureCheck {
            t_s: 10.5,
            held_s: 1.25,
            layer: Some("ligamentum_flavum".into()),
            depth_mm: 40.5,
            advanced_mm: 0.0,
            peak_force_n: 9.5,
            end_force_n: 1.0,
        }],
    }
}

/// A second attempt's metrics: the optional ones absent (the epidural space never reached).
pub fn metrics_b() -> tuohy_trainer::Metrics {
    tuohy_trainer::Metrics {
        time_to_epidural_s: None,
        pressure_checks: 0,
        probing: tuohy_trainer::Probing::None,
        overshoot_mm: None,
        bone_contacts: 4,
        redirections: 0,
        reinsertions: 0,
        dural_puncture: true,
        entry_mm: None,
        entry_from_midline_mm: None,
        entry_from_interspace_mm: None,
        vertical_deg: None,
        horizontal_deg: None,
        vertical_deviation_deg: None,
        horizontal_deviation_deg: None,
        peak_force_n: 12.0,
        duration_s: 20.25,
        checks: vec![],
    }
}

fn challenge(id: &str, points: i32) -> tuohy_trainer::ChallengeResult {
    tuohy_trainer::ChallengeResult {
        id: id.into(),
        name: id.replace('_', " "),
        step: tuohy_trainer::ProcedureStep::EpiduralInsertion,
        points,
        t_s: Some(5.0),
        reason: None,
    }
}

/// A summary of an attempt with these options.
pub fn summary(
    outcome: tuohy_trainer::Outcome,
    options: &proto::SessionOptions,
    metrics: tuohy_trainer::Metrics,
    points: i32,
    multiplier: f64,
    score: i64,
) -> tuohy_trainer::Summary {
    tuohy_trainer::Summary {
        mode: tuohy_trainer::Mode::NeedleInsertion,
        outcome,
        points,
        multiplier,
        score,
        completed: vec![challenge("reach_space", 50), challenge("aspirate", 10)],
        failed: vec![challenge("no_bone", 20)],
        missed: vec![],
        not_applicable: vec![],
        aids: options.aids,
        difficulty: tuohy_trainer::Difficulty {
            aids: options.aids,
            false_lor: options.false_lor,
            ..tuohy_trainer::Difficulty::default()
        },
        blood_in_catheter: true,
        metrics,
    }
}

/// The ids of the fixture's sessions of cohort `Year 1`, in the export's order (oldest first).
#[derive(Debug)]
pub struct Fixture {
    /// Imported: resident-02, started 2026-12-07 23:59:59 UTC, `success`, score 120.
    pub imported_monday: i64,
    /// Imported: resident-02, started 2026-12-08 00:00:00 UTC, interrupted.
    pub imported_tuesday: i64,
    /// resident-01 (alias R1), thin patient, options A, metrics A: success, 140 * 1.5 = 210.
    pub a: i64,
    /// resident-01, custom patient, default options, metrics B: dural puncture, score 0.
    pub b: i64,
    /// resident-03, thin patient: ended without a summary (no attempt).
    pub c: i64,
    /// resident-03: interrupted (the station lost the controller), no summary.
    pub d: i64,
}

/// Writes the fixture into `data/tuohy.db`: the sessions above in `Year 1`, and, left out of
/// its export, a running session of `Year 1` and an ended one of `Year 2`.
pub fn write(data: &std::path::Path) -> Fixture {
    let _ = std::fs::remove_dir_all(data);
    std::fs::create_dir_all(data).unwrap();
    let store = SqliteStore::open(&data.join("tuohy.db")).unwrap();
    // The instructors, whose cohorts make the roster the station's trainees join, and who rate.
    let ida = store
        .add_instructor(
            "ida",
            "$argon2id$unused",
            &["Year 1".into(), "Year 2".into()],
        )
        .unwrap();
    let una = store
        .add_instructor("una", "$argon2id$unused", &["Year 1".into()])
        .unwrap();
    store
        .sign_in_trainee("resident-01", Some("Year 1"), Some("R1"))
        .unwrap();
    store
        .sign_in_trainee("resident-03", Some("Year 1"), None)
        .unwrap();
    store
        .sign_in_trainee("resident-09", Some("Year 2"), None)
        .unwrap();
    let imported =
        |name: &str, at: i64, outcome: Option<&str>, interrupted: bool| FinishedSession {
            trainee: name.into(),
            cohort: "Year 1".into(),
            mode: "needle_insertion".into(),
            difficulty: "guided".into(),
            attempt_outcome: outcome.map(Into::into),
            interrupted,
            started_at_s: at as f64,
            duration_s: 60.5,
            score: if interrupted { 0 } else { 120 },
            recording: format!("{name}-{at}.mcap"),
        };
    store
        .import_finished(&[
            imported("resident-02", MONDAY + 86_399, Some("success"), false),
            imported("resident-02", MONDAY + 86_400, None, true),
        ])
        .unwrap();
    let ids: Vec<i64> = store
        .export_sessions("Year 1", None, None)
        .unwrap()
        .iter()
        .map(|s| s.id)
        .collect();
    let [imported_monday, imported_tuesday] = ids[..] else {
        panic!("two imported sessions: {ids:?}")
    };

    let a_options = options_a();
    let a = store
        .begin_session(
            "resident-01",
            "needle_insertion",
            &thin(),
            &a_options,
            "session-a.mcap",
        )
        .unwrap();
    let a_summary = summary(
        tuohy_trainer::Outcome::Success,
        &a_options,
        metrics_a(),
        140,
        1.5,
        210,
    );
    store
        .end_session(a, proto::Outcome::Ended, &[], Some(&a_summary), 3)
        .unwrap();
    // Rated by two: ida (4, the first three steps done), then una (3, none, no comment).
    let catalogue = tuohy_trainer::Catalogue::builtin();
    let marks = |done: usize, global: u8, comment: &str| tuohy_server::store::RatingMarks {
        checklist: catalogue
            .checklist(tuohy_trainer::Mode::NeedleInsertion)
            .iter()
            .enumerate()
            .map(|(i, c)| tuohy_server::store::ChecklistMark {
                item: c.id.clone(),
                done: i < done,
            })
            .collect(),
        global,
        comment: comment.into(),
    };
    store
        .put_rating(a, ida.id, &marks(3, 4, "Steady, \"slow\" in the flavum."))
        .unwrap();
    store.put_rating(a, una.id, &marks(0, 3, "")).unwrap();

    let b_options = proto::SessionOptions::default();
    let b = store
        .begin_session(
            "resident-01",
            "needle_insertion",
            &custom(),
            &b_options,
            "session-b.mcap",
        )
        .unwrap();
    let b_summary = summary(
        tuohy_trainer::Outcome::DuralPuncture,
        &b_options,
        metrics_b(),
        -15,
        1.0,
        0,
    );
    store
        .end_session(b, proto::Outcome::Ended, &[], Some(&b_summary), 0)
        .unwrap();

    let c = store
        .begin_session(
            "resident-03",
            "tutorial",
            &thin(),
            &proto::SessionOptions::default(),
            "session-c.mcap",
        )
        .unwrap();
    store
        .end_session(c, proto::Outcome::Ended, &[], None, 0)
        .unwrap();
    let d = store
        .begin_session(
            "resident-03",
            "needle_insertion",
            &thin(),
            &proto::SessionOptions::default(),
            "session-d.mcap",
        )
        .unwrap();
    store
        .end_session(d, proto::Outcome::Interrupted, &[], None, 0)
        .unwrap();

    // Left out: still running, and another cohort's.
    store
        .begin_session(
            "resident-03",
            "needle_insertion",
            &thin(),
            &proto::SessionOptions::default(),
            "session-running.mcap",
        )
        .unwrap();
    let other = store
        .begin_session(
            "resident-09",
            "needle_insertion",
            &thin(),
            &proto::SessionOptions::default(),
            "session-other.mcap",
        )
        .unwrap();
    store
        .end_session(other, proto::Outcome::Ended, &[], None, 0)
        .unwrap();
    Fixture {
        imported_monday,
        imported_tuesday,
        a,
        b,
        c,
        d,
    }
}
