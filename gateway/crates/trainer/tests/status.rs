//! Standing (titles, badges) from a history of attempts, the summaries being real ones; the
//! histories are constructed (copies of real summaries at chosen levels).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::Rig;
use nalgebra::Vector3;
use tuohy_model::NeedleAngles;
use tuohy_trainer::{Badge, Mode, Outcome, Summary, VisualAids, status};

fn clean() -> Summary {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    rig.summary()
}

fn on_bone() -> Summary {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(NeedleAngles::default());
    // Straight down at the interspace towards the flavum: L4's spinous process stops the needle.
    let bone = rig.top("ligamentum_flavum");
    rig.insert(Vector3::zeros(), bone);
    // Withdrawn out of the skin and redirected along the channel, into the space.
    rig.withdraw(Vector3::zeros(), 20.0);
    rig.aim(common::target_angles());
    let es = rig.mid("epidural_space");
    rig.insert(Vector3::zeros(), es);
    rig.summary()
}

/// Into the interspinous ligament and no further: the space was not reached.
fn short() -> Summary {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.aim(common::target_angles());
    let isl = rig.mid("interspinous_ligament");
    rig.insert(Vector3::zeros(), isl);
    rig.summary()
}

fn dural_puncture() -> Summary {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    let csf = rig.mid("cerebrospinal_fluid");
    rig.advance_to(Vector3::zeros(), csf, 10.0);
    rig.summary()
}

/// The same attempt made with every aid off.
fn unaided(mut s: Summary) -> Summary {
    s.difficulty.aids = VisualAids::NONE;
    s.aids = VisualAids::NONE;
    s
}

#[test]
fn badges_come_from_milestones_and_the_clean_streak() {
    let clean = clean();
    let bone = on_bone();
    assert!(clean.is_clean());
    // Reached the space, but through bone: not the milestone, and not clean.
    assert!(bone.metrics.time_to_epidural_s.is_some() && bone.metrics.bone_contacts > 0);
    assert!(!bone.is_clean());

    let empty = status(&[]);
    assert_eq!((empty.title.as_str(), empty.rank), ("Novice", 0));
    assert!(empty.badges.is_empty());
    assert_eq!(
        empty.next_title.unwrap().needs,
        ["5 attempts at any level (now 0)"]
    );

    let mut history = vec![bone.clone(), clean.clone()];
    let s = status(&history);
    let badges: Vec<(Badge, usize)> = s.badges.iter().map(|e| (e.badge, e.attempt)).collect();
    assert_eq!(
        badges,
        vec![
            (Badge::FirstSuccess, 0),
            (Badge::FirstEpiduralWithoutBone, 1)
        ]
    );
    assert_eq!(s.total_score, bone.score + 1900);

    // Nine clean in a row is not ten; a bone strike breaks the streak.
    history.extend(std::iter::repeat_n(clean.clone(), 8));
    history.push(bone.clone());
    history.extend(std::iter::repeat_n(clean.clone(), 9));
    let s = status(&history);
    assert_eq!(s.clean_streak, 9);
    assert!(!s.badges.iter().any(|e| e.badge == Badge::TenCleanInARow));
    // A tutorial in between neither breaks nor extends it.
    let mut tutorial = clean.clone();
    tutorial.mode = Mode::Tutorial;
    history.push(tutorial);
    history.push(clean.clone());
    let s = status(&history);
    assert_eq!(s.clean_streak, 10);
    let ten = s
        .badges
        .iter()
        .find(|e| e.badge == Badge::TenCleanInARow)
        .unwrap();
    assert_eq!(ten.attempt, history.len() - 1);
    // Every attempt here reached its goal (the strikes too): the guided CUSUM crosses at the
    // eighth.
    let competent = s
        .badges
        .iter()
        .find(|e| e.badge == Badge::CompetentGuided)
        .unwrap();
    assert_eq!(competent.attempt, 7);
    // Twenty guided attempts, all successes: a guided record earns Resident and no more.
    assert_eq!(s.title, "Resident");
    assert_eq!(s.records[0].level, "guided");
    assert_eq!(s.records[0].competent_at, Some(8));
    assert_eq!(s.records[2].attempts, 0);
}

#[test]
fn many_poor_attempts_do_not_outrank_a_few_good_ones() {
    let (clean, bone, short) = (clean(), on_bone(), short());
    assert_eq!(short.outcome, Outcome::Failed);
    // A: three hundred guided attempts, two of three through bone, one of three short.
    let many: Vec<Summary> = (0..300)
        .map(|i| {
            if i % 3 == 2 {
                short.clone()
            } else {
                bone.clone()
            }
        })
        .collect();
    // B: ten clean unaided attempts.
    let few: Vec<Summary> = (0..10).map(|_| unaided(clean.clone())).collect();
    let (a, b) = (status(&many), status(&few));
    assert!(
        a.total_score > 10 * b.total_score,
        "{} vs {}",
        a.total_score,
        b.total_score
    );
    assert_eq!((a.title.as_str(), a.rank), ("Resident", 1));
    assert_eq!((b.title.as_str(), b.rank), ("Consultant", 3));
    assert!(b.rank > a.rank);
    // What A lacks for the next title: the harder levels, and a competence the guided CUSUM of
    // a one-in-three failure rate never shows.
    let next = a.next_title.unwrap();
    assert_eq!(next.title, "Registrar");
    assert!(
        next.needs
            .contains(&"10 reduced or unaided attempts (now 0)".to_owned()),
        "{:?}",
        next.needs
    );
    assert_eq!(a.records[0].attempts, 300);
    assert_eq!(a.records[0].competent_at, None);
    let rate = a.records[0].success_rate.unwrap();
    assert!((rate - 0.6).abs() < 1e-9, "{rate}"); // the last 10 (290 to 299): 4 short
    assert_eq!(b.records[2].competent_at, Some(8));
    assert!(
        b.badges
            .iter()
            .any(|e| e.badge == Badge::CompetentUnaided && e.attempt == 7)
    );
}

#[test]
fn each_title_asks_for_its_window_and_its_rates() {
    let (clean, bone, dural) = (clean(), on_bone(), dural_puncture());
    assert_eq!(dural.outcome, Outcome::DuralPuncture);
    let mut history: Vec<Summary> = (0..9).map(|_| unaided(clean.clone())).collect();
    // Nine: the window of ten is not full.
    let s = status(&history);
    assert_eq!(s.title, "Resident");
    assert_eq!(
        s.next_title.unwrap().needs,
        ["10 reduced or unaided attempts (now 9)"]
    );
    history.push(unaided(clean.clone()));
    assert_eq!(status(&history).title, "Consultant");
    // Twenty clean unaided: Master.
    history.extend((0..10).map(|_| unaided(clean.clone())));
    assert_eq!(status(&history).title, "Master");
    // One dural puncture in the last twenty takes Master away, and the last ten, Consultant.
    history.push(unaided(dural.clone()));
    let s = status(&history);
    assert_eq!(s.title, "Registrar");
    let needs = s.next_title.unwrap().needs;
    assert!(
        needs.contains(
            &"no dural puncture over the last 10 unaided attempts (now 0.10 per attempt)"
                .to_owned()
        ),
        "{needs:?}"
    );
    // Ten clean attempts later it is out of the last ten, still within the last twenty.
    history.extend((0..10).map(|_| unaided(clean.clone())));
    assert_eq!(status(&history).title, "Consultant");
    history.extend((0..10).map(|_| unaided(clean.clone())));
    assert_eq!(status(&history).title, "Master");
    // Bone at each of the last eleven (one contact each): 0.55 an attempt over twenty is not
    // Master; one over ten is still Consultant (at most one).
    assert_eq!(bone.metrics.bone_contacts, 1);
    history.extend((0..11).map(|_| unaided(bone.clone())));
    let s = status(&history);
    assert_eq!(s.title, "Consultant", "{:?}", s.next_title);
    assert_eq!(s.records[2].bone_contacts_per_attempt, Some(1.0));
    assert_eq!(
        s.next_title.unwrap().needs,
        ["at most 0.5 bone contacts per attempt over the last 20 unaided attempts (now 0.6)"]
    );
}

#[test]
fn a_dural_puncture_scores_nothing_and_counts_against_the_record() {
    let s = dural_puncture();
    assert_eq!(s.outcome, Outcome::DuralPuncture);
    let st = status(&[s.clone(), s]);
    assert_eq!(st.total_score, 0);
    assert!(st.badges.iter().all(|e| e.badge != Badge::FirstSuccess));
    // The space was reached without bone, so that milestone is earned nonetheless.
    assert!(
        st.badges
            .iter()
            .any(|e| e.badge == Badge::FirstEpiduralWithoutBone)
    );
    assert_eq!(st.records[0].dural_punctures_per_attempt, Some(1.0));
    assert_eq!(st.records[0].success_rate, Some(0.0));
}
