//! A trainee's standing from their history of attempts: a pure function, the store supplies the
//! history (oldest first, practice attempts left out).
//!
//! The title says how well the trainee places the needle now, at a level, not how much they have
//! played: each title asks for a record over the trainee's latest needle attempts at some levels
//! (a success rate, dural punctures and bone contacts per attempt, and for the higher titles the
//! CUSUM's competence crossing), and the title is the highest whose record holds. Many poor
//! attempts earn nothing; a few good ones at the unaided level earn much. The points every
//! attempt scores are still summed (`total_score`), for the trainee's interest, and rank nothing.
//!
//! Every threshold is ours (the thesis names titles without rules); `docs/trainer.md` gives each
//! with its reason. The CUSUM is the learning curve's (Kestin 1995; Bolsin and Colson 2000) with
//! the review pages' defaults ([`CusumParams::default`]).

use serde::{Deserialize, Serialize};

use crate::catalogue::Mode;
use crate::cusum::{CusumParams, cusum};
use crate::summary::{Outcome, Summary};

/// The board's levels, easiest first ([`crate::Difficulty::level`]).
pub const LEVELS: [&str; 3] = ["guided", "reduced", "unaided"];

/// What a title asks of the trainee's latest needle attempts at some levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TitleRule {
    /// The title.
    pub title: &'static str,
    /// The levels whose attempts count (pooled, in the order they were made).
    pub levels: &'static [&'static str],
    /// How many of the latest attempts at those levels are judged; fewer judge nothing.
    pub window: usize,
    /// The least share of those attempts that reached their goal.
    pub min_success_rate: f64,
    /// The most dural punctures per attempt among them.
    pub max_dural_punctures_per_attempt: f64,
    /// The most bone contacts per attempt among them.
    pub max_bone_contacts_per_attempt: f64,
    /// Whether the CUSUM over every attempt at those levels must have crossed its competence line.
    pub cusum_competent: bool,
}

/// The titles above the first, lowest first (ours; `docs/trainer.md` gives the reasons).
pub const TITLE_RULES: [TitleRule; 4] = [
    TitleRule {
        title: "Resident",
        levels: &LEVELS,
        window: 5,
        min_success_rate: 0.6,
        max_dural_punctures_per_attempt: 0.2,
        max_bone_contacts_per_attempt: 3.0,
        cusum_competent: false,
    },
    TitleRule {
        title: "Registrar",
        levels: &["reduced", "unaided"],
        window: 10,
        min_success_rate: 0.7,
        max_dural_punctures_per_attempt: 0.1,
        max_bone_contacts_per_attempt: 2.0,
        cusum_competent: true,
    },
    TitleRule {
        title: "Consultant",
        levels: &["unaided"],
        window: 10,
        min_success_rate: 0.8,
        max_dural_punctures_per_attempt: 0.0,
        max_bone_contacts_per_attempt: 1.0,
        cusum_competent: true,
    },
    TitleRule {
        title: "Master",
        levels: &["unaided"],
        window: 20,
        min_success_rate: 0.9,
        max_dural_punctures_per_attempt: 0.0,
        max_bone_contacts_per_attempt: 0.5,
        cusum_competent: true,
    },
];

/// The title of a trainee whose record meets no rule.
pub const FIRST_TITLE: &str = "Novice";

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
    /// The CUSUM of the guided attempts crossed its competence line.
    CompetentGuided,
    /// The CUSUM of the reduced attempts crossed its competence line.
    CompetentReduced,
    /// The CUSUM of the unaided attempts crossed its competence line.
    CompetentUnaided,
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

/// A record over some needle attempts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct Record {
    /// The level (`guided`, `reduced`, `unaided`), or the levels joined by `+`.
    pub level: String,
    /// Needle attempts at it, in all.
    pub attempts: usize,
    /// The 1-based attempt (at this level) at which its CUSUM crossed the competence line.
    pub competent_at: Option<usize>,
    /// How many of the latest attempts the rates below are over (at most the window asked).
    pub recent: usize,
    /// The share of those that reached their goal; null without any.
    pub success_rate: Option<f64>,
    /// Dural punctures per attempt among them.
    pub dural_punctures_per_attempt: Option<f64>,
    /// Bone contacts per attempt among them.
    pub bone_contacts_per_attempt: Option<f64>,
}

/// The next title and what the record still lacks for it, a sentence each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct NextTitle {
    /// The title.
    pub title: String,
    /// What is missing, such as "a success rate of 80 % over the last 10 unaided attempts (now 60 %)".
    pub needs: Vec<String>,
}

/// A trainee's standing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct Status {
    /// The title the record earns now.
    pub title: String,
    /// Its place among the titles, 0 for the first: what orders trainees by standing.
    pub rank: usize,
    /// The next title and what it needs; null at the last.
    pub next_title: Option<NextTitle>,
    /// The record at each level, easiest first, over the last 10 attempts at it.
    pub records: Vec<Record>,
    /// Badges earned, in the order earned.
    pub badges: Vec<Earned>,
    /// Clean attempts at the end of the history, in a row.
    pub clean_streak: usize,
    /// The sum of every attempt's score: shown, never ranked.
    pub total_score: i64,
}

/// How many attempts the per-level records shown are over.
pub const RECORD_WINDOW: usize = 10;

/// One needle attempt as the rules see it.
#[derive(Debug, Clone, Copy)]
struct Attempt {
    index: usize,
    level: &'static str,
    success: bool,
    dural_puncture: bool,
    bone_contacts: u32,
}

fn needle_attempts(history: &[Summary]) -> Vec<Attempt> {
    history
        .iter()
        .enumerate()
        .filter(|(_, s)| matches!(s.mode, Mode::NeedleInsertion | Mode::FullProcedure))
        .map(|(index, s)| Attempt {
            index,
            level: s.difficulty.level(),
            success: s.outcome == Outcome::Success,
            dural_puncture: s.outcome == Outcome::DuralPuncture || s.metrics.dural_puncture,
            bone_contacts: s.metrics.bone_contacts,
        })
        .collect()
}

/// The record of the attempts at `levels`, its rates over the latest `window`.
fn record(attempts: &[Attempt], levels: &[&str], window: usize) -> (Record, Option<usize>) {
    let at: Vec<&Attempt> = attempts
        .iter()
        .filter(|a| levels.contains(&a.level))
        .collect();
    let successes: Vec<bool> = at.iter().map(|a| a.success).collect();
    let competent_at = cusum(CusumParams::default(), &successes)
        .ok()
        .and_then(|c| c.competent_at);
    let recent = &at[at.len().saturating_sub(window)..];
    let n = recent.len();
    let per = |count: f64| (n > 0).then(|| count / n as f64);
    let record = Record {
        level: levels.join("+"),
        attempts: at.len(),
        competent_at,
        recent: n,
        success_rate: per(recent.iter().filter(|a| a.success).count() as f64),
        dural_punctures_per_attempt: per(recent.iter().filter(|a| a.dural_puncture).count() as f64),
        bone_contacts_per_attempt: per(recent.iter().map(|a| f64::from(a.bone_contacts)).sum()),
    };
    // The history's index of the attempt at which the CUSUM crossed.
    let crossed = competent_at.map(|k| at[k - 1].index);
    (record, crossed)
}

fn percent(x: f64) -> String {
    format!("{:.0} %", x * 100.0)
}

/// What `rule` still needs of the trainee's attempts (empty: the title is earned).
fn needs(rule: &TitleRule, attempts: &[Attempt]) -> Vec<String> {
    let (r, _) = record(attempts, rule.levels, rule.window);
    // "unaided attempts", "reduced or unaided attempts", "attempts at any level".
    let attempts = if rule.levels.len() == LEVELS.len() {
        "attempts at any level".to_owned()
    } else {
        format!("{} attempts", rule.levels.join(" or "))
    };
    let mut needs = Vec::new();
    if r.recent < rule.window {
        needs.push(format!("{} {attempts} (now {})", rule.window, r.attempts));
    }
    let last = format!("over the last {} {attempts}", rule.window);
    if let Some(rate) = r.success_rate.filter(|&x| x < rule.min_success_rate) {
        needs.push(format!(
            "a success rate of {} {last} (now {})",
            percent(rule.min_success_rate),
            percent(rate)
        ));
    }
    if let Some(d) = r
        .dural_punctures_per_attempt
        .filter(|&x| x > rule.max_dural_punctures_per_attempt)
    {
        needs.push(if rule.max_dural_punctures_per_attempt == 0.0 {
            format!("no dural puncture {last} (now {:.2} per attempt)", d)
        } else {
            format!(
                "at most {:.2} dural punctures per attempt {last} (now {d:.2})",
                rule.max_dural_punctures_per_attempt
            )
        });
    }
    if let Some(b) = r
        .bone_contacts_per_attempt
        .filter(|&x| x > rule.max_bone_contacts_per_attempt)
    {
        needs.push(format!(
            "at most {:.1} bone contacts per attempt {last} (now {b:.1})",
            rule.max_bone_contacts_per_attempt
        ));
    }
    if rule.cusum_competent && r.competent_at.is_none() {
        needs.push(format!(
            "the CUSUM of the {attempts} to cross its competence line"
        ));
    }
    needs
}

/// A trainee's status from the history of summaries, oldest first.
pub fn status(history: &[Summary]) -> Status {
    let attempts = needle_attempts(history);
    let unmet: Vec<Vec<String>> = TITLE_RULES
        .iter()
        .map(|rule| needs(rule, &attempts))
        .collect();
    let rank = unmet.iter().rposition(Vec::is_empty).map_or(0, |i| i + 1);
    let title = if rank == 0 {
        FIRST_TITLE
    } else {
        TITLE_RULES[rank - 1].title
    };
    let next_title = TITLE_RULES.get(rank).map(|rule| NextTitle {
        title: rule.title.to_owned(),
        needs: unmet[rank].clone(),
    });

    let mut badges: Vec<Earned> = Vec::new();
    let mut records = Vec::new();
    for (level, badge) in LEVELS.iter().zip([
        Badge::CompetentGuided,
        Badge::CompetentReduced,
        Badge::CompetentUnaided,
    ]) {
        let (r, crossed) = record(&attempts, &[level], RECORD_WINDOW);
        if let Some(attempt) = crossed {
            badges.push(Earned { badge, attempt });
        }
        records.push(r);
    }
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
    badges.sort_by_key(|e| e.attempt);
    Status {
        title: title.to_owned(),
        rank,
        next_title,
        records,
        badges,
        clean_streak: streak,
        total_score: history.iter().map(|s| s.score.max(0)).sum(),
    }
}
