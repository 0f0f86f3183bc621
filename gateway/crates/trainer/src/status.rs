//! Status titles and badges from a trainee's history of attempts: a pure function, the store
//! supplies the history (oldest first).
//!
//! Ours (the thesis names points, achievements and statuses without numbers): titles by the
//! total score, and three badges from milestones.

use serde::{Deserialize, Serialize};

use crate::catalogue::Mode;
use crate::summary::{Outcome, Summary};

/// The titles and the total score from which each begins.
pub const TITLES: [(i64, &str); 5] = [
    (0, "Novice"),
    (2_000, "Resident"),
    (10_000, "Registrar"),
    (30_000, "Consultant"),
    (75_000, "Master"),
];

/// How many clean attempts in a row earn [`Badge::TenCleanInARow`].
pub const CLEAN_STREAK: usize = 10;

/// A milestone.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
pub enum Badge {
    /// The first attempt that reached its goal.
    FirstSuccess,
    /// The first attempt that reached the epidural space without striking bone.
    FirstEpiduralWithoutBone,
    /// Ten clean attempts in a row ([`Summary::is_clean`]).
    TenCleanInARow,
}

/// A badge and the attempt that earned it.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
pub struct Earned {
    /// The badge.
    pub badge: Badge,
    /// The index in the history of the attempt that earned it.
    pub attempt: usize,
}

/// A trainee's standing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct Status {
    /// The sum of every attempt's score.
    pub total_score: i64,
    /// The title of that total.
    pub title: String,
    /// The next title and the total it needs.
    pub next_title: Option<(String, i64)>,
    /// Badges earned, in the order earned.
    pub badges: Vec<Earned>,
    /// Clean attempts at the end of the history, in a row.
    pub clean_streak: usize,
}

/// The title of a total score, and the next title with the total it needs.
pub fn title_of(total_score: i64) -> (&'static str, Option<(String, i64)>) {
    let title = TITLES
        .iter()
        .rev()
        .find(|(from, _)| total_score >= *from)
        .map_or(TITLES[0].1, |(_, t)| t);
    let next_title = TITLES
        .iter()
        .find(|(from, _)| *from > total_score)
        .map(|(from, t)| ((*t).to_owned(), *from));
    (title, next_title)
}

/// A trainee's status from the history of summaries, oldest first.
pub fn status(history: &[Summary]) -> Status {
    let total_score: i64 = history.iter().map(|s| s.score.max(0)).sum();
    let (title, next_title) = title_of(total_score);
    let mut badges: Vec<Earned> = Vec::new();
    let earn = |badge: Badge, attempt: usize, badges: &mut Vec<Earned>| {
        if !badges.iter().any(|e| e.badge == badge) {
            badges.push(Earned { badge, attempt });
        }
    };
    let mut streak = 0;
    for (i, s) in history.iter().enumerate() {
        if s.outcome == Outcome::Success {
            earn(Badge::FirstSuccess, i, &mut badges);
        }
        if s.metrics.time_to_epidural_s.is_some() && s.metrics.bone_contacts == 0 {
            earn(Badge::FirstEpiduralWithoutBone, i, &mut badges);
        }
        // Attempts without the needle (tutorial, local anaesthesia) neither extend nor break it.
        if matches!(s.mode, Mode::NeedleInsertion | Mode::FullProcedure) {
            streak = if s.is_clean() { streak + 1 } else { 0 };
        }
        if streak >= CLEAN_STREAK {
            earn(Badge::TenCleanInARow, i, &mut badges);
        }
    }
    Status {
        total_score,
        title: title.to_owned(),
        next_title,
        badges,
        clean_streak: streak,
    }
}
