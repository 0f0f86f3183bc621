//! The HTTP API's bodies (`docs/review.md`): what the review, sign-in and station routes answer
//! and take. The server's handlers and its store build these; the web app reads them through the
//! TypeScript generated from them ([`typescript`], `shared-schema/ts/api.ts`). No handler, no
//! SQL.

use serde::{Deserialize, Serialize};
use ts_rs::TS;

// ---- People: trainees and instructors. ------------------------------------------------------

/// A trainee as the review routes show them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Trainee {
    /// The trainee's id.
    pub id: i64,
    /// Their name (boards show `display`; only they and instructors see this).
    pub name: String,
    /// What boards show instead of the name, if they chose one.
    pub alias: Option<String>,
    /// The alias, or else the name.
    pub display: String,
    /// Their cohort (`unassigned` unless placed).
    pub cohort: String,
}

/// An instructor: who signs in remotely and sees the trainees of their cohorts.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Instructor {
    /// The instructor's id.
    pub id: i64,
    /// Their sign-in name.
    pub name: String,
    /// The cohorts they see, by name.
    pub cohorts: Vec<String>,
}

/// A trainee with their standing, as `/api/trainees` lists them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct TraineeListed {
    /// The trainee.
    #[serde(flatten)]
    pub trainee: Trainee,
    /// Their title, badges and total.
    #[schema(value_type = Object)]
    pub status: tuohy_trainer::Status,
    /// Their ended sessions.
    pub attempts: i64,
    /// Their last session's start, if any.
    pub last_at_s: Option<f64>,
}

/// One ended attempt on a trainee's page.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Attempt {
    /// The session.
    pub session_id: i64,
    /// Its start, Unix seconds.
    pub started_at_s: f64,
    /// Its mode.
    pub mode: String,
    /// Its difficulty level.
    pub difficulty: String,
    /// Its score, if the trainer summed it up.
    pub score: Option<i64>,
    /// `success`, `failed` or `dural_puncture`, if summed up.
    pub attempt_outcome: Option<String>,
    /// Whether the outcome is `success` (CUSUM counts every other attempt as a failure).
    pub success: bool,
    /// The debriefing's metrics (nulls when the attempt has no summary).
    pub metrics: AttemptMetrics,
}

/// The metrics a trainee's page shows for each attempt.
#[derive(Debug, Clone, Default, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct AttemptMetrics {
    /// From the first skin entry to the epidural space, s.
    pub time_to_epidural_s: Option<f64>,
    /// Past the epidural space's top, mm.
    pub overshoot_mm: Option<f64>,
    /// Withdraw-and-re-advance on one track.
    pub redirections: Option<u32>,
    /// How far the vertical angle was outside 10-15 degrees.
    pub vertical_deviation_deg: Option<f64>,
    /// The horizontal angle's distance from 0, degrees.
    pub horizontal_deviation_deg: Option<f64>,
    /// Plunger presses with the syringe fitted, in the tissue.
    pub pressure_checks: Option<u32>,
    /// Entries into bone.
    pub bone_contacts: Option<u32>,
    /// Whether the dura was punctured.
    pub dural_puncture: Option<bool>,
}

impl AttemptMetrics {
    /// The metrics of an attempt's summary; nulls without one.
    pub fn of(summary: Option<&tuohy_trainer::Summary>) -> Self {
        summary.map_or_else(Self::default, |s| {
            let m = &s.metrics;
            Self {
                time_to_epidural_s: m.time_to_epidural_s,
                overshoot_mm: m.overshoot_mm,
                redirections: Some(m.redirections),
                vertical_deviation_deg: m.vertical_deviation_deg,
                horizontal_deviation_deg: m.horizontal_deviation_deg,
                pressure_checks: Some(m.pressure_checks),
                bone_contacts: Some(m.bone_contacts),
                dural_puncture: Some(m.dural_puncture),
            }
        })
    }
}

// ---- Sessions, as listed and as read one at a time. -----------------------------------------

/// A session as listed.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct SessionRow {
    /// The session's id.
    pub id: i64,
    /// Trainee.
    pub trainee: String,
    /// Mode.
    pub mode: String,
    /// `running`, `ended` or `interrupted`.
    pub outcome: String,
    /// Start, seconds of wall-clock time since 1970.
    pub started_at_s: f64,
    /// End, if it ended.
    pub ended_at_s: Option<f64>,
    /// The patient, as the session had it (null for an imported session). Kept as it was
    /// written, so a row from an older server still reads.
    #[schema(value_type = Object)]
    #[ts(as = "Option<crate::PatientView>")]
    pub patient: serde_json::Value,
    /// The session's options (null for an imported session), as written.
    #[schema(value_type = Object)]
    #[ts(as = "Option<crate::SessionOptions>")]
    pub options: serde_json::Value,
    /// The recording's file name.
    pub recording: String,
    /// The attempt's score (0 after a dural puncture), once summed up by the trainer.
    pub score: Option<i64>,
    /// The attempt's outcome: `success`, `failed` or `dural_puncture`.
    pub attempt_outcome: Option<String>,
    /// Samples the recorder had no room for (0 under normal load), once the session ended.
    pub dropped_samples: Option<i64>,
}

/// A challenge's result in a session.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct ChallengeRow {
    /// The challenge's id (assets/trainer/challenges.toml).
    pub challenge: String,
    /// Its name.
    pub name: String,
    /// Its step.
    pub step: String,
    /// Its points (table 15).
    pub points: i64,
    /// `completed`, `failed` or `missed`.
    pub status: String,
    /// Why it failed.
    pub detail: Option<String>,
}

/// A session with its events.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct SessionDetail {
    /// The session.
    pub session: SessionRow,
    /// Its events in order.
    #[schema(value_type = Vec<Object>)]
    pub events: Vec<crate::Event>,
    /// Its challenges: completed, failed and missed.
    pub challenges: Vec<ChallengeRow>,
    /// The trainer's summary of the attempt (score, challenges, metrics, aids), if it has one.
    #[schema(value_type = Object)]
    #[ts(as = "Option<tuohy_trainer::Summary>")]
    pub summary: Option<serde_json::Value>,
    /// Instructors' comments, oldest first.
    pub comments: Vec<Comment>,
    /// Whether an instructor marked it as a reference attempt.
    pub reference: bool,
    /// Its difficulty level (`guided`, `reduced`, `unaided`), fixed when it started.
    pub difficulty: String,
}

/// A session as the review routes list it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct SessionListed {
    /// The session.
    #[serde(flatten)]
    pub session: SessionRow,
    /// Its trainee's id.
    pub trainee_id: i64,
    /// Its trainee's alias or name.
    pub display: String,
    /// Its difficulty level.
    pub difficulty: String,
    /// Whether an instructor marked it as a reference.
    pub reference: bool,
    /// Its instructors' comments.
    pub comments: i64,
}

/// An instructor's comment on an attempt.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Comment {
    /// The comment's id.
    pub id: i64,
    /// The instructor's name.
    pub instructor: String,
    /// What they wrote.
    pub text: String,
    /// When, Unix seconds.
    pub at_s: f64,
}

// ---- Ratings: an instructor's checklist and global rating of an attempt. --------------------

/// An item of a mode's rating checklist (`docs/review.md`): a challenge of one of its steps.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct ChecklistItem {
    /// The challenge's id (`reach_skin`), as a rating's marks name it.
    pub id: String,
    /// The procedure's step it belongs to (`local_anaesthesia`, `epidural_insertion`...).
    pub step: String,
    /// What the trainee does, as the trainer names it.
    pub name: String,
}

/// One checklist item as an instructor marked it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema, TS)]
#[serde(deny_unknown_fields)]
pub struct ChecklistMark {
    /// The item's id.
    pub item: String,
    /// Whether the trainee did it.
    pub done: bool,
}

/// An instructor's rating of an attempt.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Rating {
    /// The session rated.
    pub session_id: i64,
    /// The instructor's id.
    pub instructor_id: i64,
    /// The instructor's name.
    pub instructor: String,
    /// Every item of the mode's checklist, in its order, done or not.
    pub checklist: Vec<ChecklistMark>,
    /// The global rating, 1 (poor) to 5 (excellent).
    pub global: u8,
    /// Their free comment (may be empty).
    pub comment: String,
    /// When first saved, Unix seconds.
    pub created_at_s: f64,
    /// When last saved, Unix seconds.
    pub updated_at_s: f64,
}

/// `PUT /api/sessions/{id}/rating`'s body: the instructor's whole rating, which replaces theirs.
#[derive(Debug, Clone, Deserialize, utoipa::ToSchema, TS)]
#[serde(deny_unknown_fields)]
pub struct NewRating {
    /// Every item of the mode's checklist once, done or not.
    pub checklist: Vec<ChecklistMark>,
    /// 1 to 5.
    pub global: i64,
    /// Up to 2,000 characters (none: empty).
    #[serde(default)]
    #[ts(optional)]
    pub comment: Option<String>,
}

/// `GET /api/sessions/{id}/ratings`'s answer: the mode's checklist and the session's ratings.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct SessionRatings {
    /// The session.
    pub session_id: i64,
    /// Its mode.
    pub mode: String,
    /// The items a rating marks, in order.
    pub checklist: Vec<ChecklistItem>,
    /// Its ratings, first saved first: for an instructor who has not rated it yet, none of the
    /// others' (each rates independently, for the agreement's sake; docs/review.md).
    pub ratings: Vec<Rating>,
    /// How many ratings are withheld from this instructor until they save their own.
    pub withheld: usize,
}

/// Two instructors' agreement on one checklist item over a cohort's doubly rated attempts.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct ItemAgreement {
    /// The item's id.
    pub item: String,
    /// The attempts whose two ratings both mark it.
    pub n: usize,
    /// The fraction of those on which the two agree (null when `n` is 0).
    pub agreement: Option<f64>,
}

/// How far a cohort's instructors agree, over the attempts two of them rated (the first two
/// ratings of each by time); `docs/review.md` gives the formulas.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Agreement {
    /// The cohort.
    pub cohort: String,
    /// Attempts rated by two or more instructors.
    pub n: usize,
    /// The fraction of those whose two global ratings are equal (null when `n` is 0).
    pub exact: Option<f64>,
    /// The fraction whose two global ratings differ by at most 1 (null when `n` is 0).
    pub within_one: Option<f64>,
    /// Cohen's kappa of the global ratings with quadratic weights (null when `n` is 0, or when
    /// every rating is the same, where it is undefined).
    pub kappa_quadratic: Option<f64>,
    /// Each checklist item's percent agreement, in the order items first appear.
    pub items: Vec<ItemAgreement>,
}

// ---- Boards. --------------------------------------------------------------------------------

/// A row of a board.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct BoardEntry {
    /// Competition rank: equal best scores share it, the next skips (1, 2, 2, 4).
    pub rank: usize,
    /// The trainee.
    pub trainee_id: i64,
    /// Their alias or name.
    pub display: String,
    /// Their best score on the board.
    pub best_score: i64,
    /// Their scored attempts on the board.
    pub attempts: i64,
    /// Their title (from every attempt).
    pub title: String,
    /// Their badges, in the order earned.
    pub badges: Vec<String>,
    /// Whether this is the station trainee.
    pub is_me: bool,
    /// The session of the best score.
    pub best_session_id: i64,
}

/// The station trainee's own standing on a board.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct BoardMe {
    /// Their rank.
    pub rank: usize,
    /// Their best.
    pub best_score: i64,
    /// Their scored attempts.
    pub attempts: i64,
    /// Their best before the current one, if they had one.
    pub previous_best: Option<i64>,
    /// The best less the previous best.
    pub improvement: Option<i64>,
    /// When the current best was set (the session's start), Unix seconds.
    pub personal_best_at_s: f64,
}

/// A board: its size, top rows, the station trainee's window and standing.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema, TS)]
pub struct Board {
    /// Trainees on the board.
    pub entries: usize,
    /// The top rows.
    pub top: Vec<BoardEntry>,
    /// The station trainee's row and up to three above and three below.
    pub window: Vec<BoardEntry>,
    /// The station trainee's standing.
    pub me: Option<BoardMe>,
}

// ---- The review routes' own bodies. ---------------------------------------------------------

/// `/api/board`'s answer.
#[derive(Serialize, utoipa::ToSchema, TS)]
pub struct BoardBody {
    /// The mode.
    pub mode: String,
    /// The difficulty level.
    pub difficulty: String,
    /// `all` or `week`.
    pub period: &'static str,
    /// The cohort.
    pub cohort: String,
    /// The week's Monday 00:00 UTC, Unix seconds (null for `all`).
    pub week_start_s: Option<i64>,
    /// The ranked board.
    #[serde(flatten)]
    pub board: Board,
}

/// A trainee's page.
#[derive(Serialize, utoipa::ToSchema, TS)]
pub struct TraineePage {
    /// The trainee.
    pub trainee: Trainee,
    /// Title, badges, total.
    #[schema(value_type = Object)]
    pub status: tuohy_trainer::Status,
    /// Their ended sessions, oldest first.
    pub attempts: Vec<Attempt>,
    /// The CUSUM of their successes and failures.
    #[schema(value_type = Object)]
    pub cusum: tuohy_trainer::Cusum,
    /// Instructors' ratings of their attempts (each names its session), first saved first.
    pub ratings: Vec<Rating>,
    /// Every change of their cohort, oldest first.
    pub cohort_changes: Vec<CohortChange>,
}

/// A change of a trainee's cohort, as the roster logs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema, TS)]
pub struct CohortChange {
    /// The trainee.
    pub trainee_id: i64,
    /// The cohort they were in.
    pub from: String,
    /// The cohort they are in now.
    pub to: String,
    /// The instructor who placed them.
    pub by: String,
    /// When, Unix seconds.
    pub at_s: f64,
}

/// `POST /api/cohorts`' body.
#[derive(Deserialize, utoipa::ToSchema, TS)]
pub struct NewCohort {
    /// 1 to 64 printable characters, not taken.
    pub name: String,
}

/// `PUT /api/trainees/{id}/cohort`'s body.
#[derive(Deserialize, utoipa::ToSchema, TS)]
pub struct Placement {
    /// A cohort of the roster that the instructor reviews.
    pub cohort: String,
}

/// `POST /api/sessions/{id}/comments`'s body.
#[derive(Deserialize, utoipa::ToSchema, TS)]
pub struct NewComment {
    /// 1 to 2,000 characters.
    pub text: String,
}

/// `PUT /api/sessions/{id}/reference`'s body and answer.
#[derive(Serialize, Deserialize, utoipa::ToSchema, TS)]
pub struct ReferenceMark {
    /// Whether the attempt is a reference (a ghost to compare with).
    pub reference: bool,
}

// ---- Signing in. ----------------------------------------------------------------------------

/// `POST /api/auth/sign-in`'s body.
#[derive(Deserialize, utoipa::ToSchema, TS)]
pub struct SignIn {
    /// The instructor's name.
    pub name: String,
    /// Their password.
    pub password: String,
}

/// A successful sign-in.
#[derive(Serialize, utoipa::ToSchema, TS)]
pub struct SignedIn {
    /// The token: as `Authorization: Bearer TOKEN`, or the cookie set with it.
    pub token: String,
    /// Who signed in.
    pub instructor: Instructor,
    /// When the token expires, Unix seconds.
    pub expires_at_s: f64,
}

/// Who is signed in.
#[derive(Serialize, utoipa::ToSchema, TS)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Me {
    /// An instructor.
    Instructor {
        /// Who.
        instructor: Instructor,
        /// Whether they are signed in to the hub (docs/hub.md), not a station: the hub has no
        /// trainer, and its rosters are the stations'.
        hub: bool,
    },
    /// The station trainee.
    Trainee {
        /// Who.
        trainee: Trainee,
    },
}

/// `PUT /api/station/trainee`'s body.
#[derive(Deserialize, utoipa::ToSchema, TS)]
pub struct StationTrainee {
    /// The trainee's name (1 to 64 printable characters).
    pub name: String,
    /// Their cohort (kept as it is when absent; `unassigned` for a new trainee).
    #[ts(optional)]
    pub cohort: Option<String>,
    /// What boards show instead of the name (empty: none).
    #[ts(optional)]
    pub alias: Option<String>,
}

// ---- Errors. --------------------------------------------------------------------------------

/// The error body of every failed request.
#[derive(Serialize, utoipa::ToSchema, TS)]
pub struct ErrorBody {
    /// What went wrong, in a sentence.
    pub error: String,
    /// What went wrong, in a word (`unauthenticated`, `not_found`, `invalid`...).
    pub code: String,
}

/// `shared-schema/ts/api.ts`: these types in TypeScript, importing from `./protocol` the
/// WebSocket's types they use.
pub fn typescript(cfg: &ts_rs::Config) -> String {
    use std::any::TypeId;
    // Each with its type's id, to tell the types declared here from those imported.
    macro_rules! decls {
        ($($t:ty),* $(,)?) => {
            [$((TypeId::of::<$t>(), <$t>::decl(cfg), <$t>::dependencies(cfg))),*]
        };
    }
    let decls = decls![
        Trainee,
        Instructor,
        TraineeListed,
        Attempt,
        AttemptMetrics,
        SessionRow,
        ChallengeRow,
        SessionDetail,
        SessionListed,
        Comment,
        ChecklistItem,
        ChecklistMark,
        Rating,
        NewRating,
        SessionRatings,
        ItemAgreement,
        Agreement,
        BoardEntry,
        BoardMe,
        Board,
        BoardBody,
        tuohy_trainer::Cusum,
        TraineePage,
        CohortChange,
        NewCohort,
        Placement,
        NewComment,
        ReferenceMark,
        SignIn,
        SignedIn,
        Me,
        StationTrainee,
        ErrorBody,
    ];
    let here: Vec<TypeId> = decls.iter().map(|(id, _, _)| *id).collect();
    let mut imports: Vec<String> = decls
        .iter()
        .flat_map(|(_, _, deps)| deps)
        .filter(|d| !here.contains(&d.type_id))
        .map(|d| d.ts_name.clone())
        .collect();
    imports.sort();
    imports.dedup();
    let mut ts = String::from(crate::GENERATED);
    if !imports.is_empty() {
        ts.push_str(&format!(
            "import type {{ {} }} from \"./protocol\";\n\n",
            imports.join(", ")
        ));
    }
    for (_, decl, _) in decls {
        ts.push_str("export ");
        ts.push_str(&decl);
        ts.push_str("\n\n");
    }
    ts.truncate(ts.trim_end().len());
    ts.push('\n');
    ts
}
