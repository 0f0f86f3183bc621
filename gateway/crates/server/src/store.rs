//! The session store: SQLite in the data directory (WAL, foreign keys, a busy timeout, writes in
//! `BEGIN IMMEDIATE` transactions, migrations applied on open, bound parameters only).
//!
//! The rest of the server sees only [`SessionStore`]'s methods, never SQL or the connection, so a
//! PostgreSQL backend can take its place for sites that outgrow one station. A session's row is
//! written when it starts (as `running`) and completed when it ends; a row still `running` when
//! the store opens belongs to a server that died, and is marked `interrupted` with its data.

use std::path::Path;
use std::sync::{Arc, Mutex};

use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use tuohy_protocol as proto;

/// The migrations, in order; each runs once, recorded in `schema_version`.
const MIGRATIONS: &[&str] = &[
    r#"
CREATE TABLE trainees (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    created_at_s REAL NOT NULL
);
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    trainee_id INTEGER NOT NULL REFERENCES trainees(id),
    mode TEXT NOT NULL,
    patient_json TEXT NOT NULL,
    options_json TEXT NOT NULL,
    started_at_s REAL NOT NULL,
    ended_at_s REAL,
    outcome TEXT NOT NULL CHECK (outcome IN ('running', 'ended', 'interrupted')),
    score INTEGER,
    metrics_json TEXT,
    recording TEXT NOT NULL
);
CREATE INDEX sessions_by_trainee ON sessions(trainee_id, started_at_s);
CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    t_s REAL NOT NULL,
    kind TEXT NOT NULL,
    depth_mm REAL NOT NULL,
    layer TEXT,
    detail TEXT NOT NULL
);
CREATE INDEX events_by_session ON events(session_id, t_s);
"#,
    r#"
CREATE INDEX sessions_by_mode_trainee_score ON sessions(mode, outcome, trainee_id, score);
"#,
    r#"
CREATE TABLE bests (
    trainee_id INTEGER NOT NULL REFERENCES trainees(id),
    mode TEXT NOT NULL,
    best_score INTEGER NOT NULL,
    attempts INTEGER NOT NULL,
    PRIMARY KEY (trainee_id, mode)
);
CREATE INDEX bests_by_mode ON bests(mode, best_score DESC);
INSERT INTO bests (trainee_id, mode, best_score, attempts)
    SELECT trainee_id, mode, MAX(score), COUNT(*) FROM sessions
    WHERE outcome = 'ended' AND score IS NOT NULL GROUP BY trainee_id, mode;
"#,
    r#"
CREATE TABLE challenges (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    challenge TEXT NOT NULL,
    name TEXT NOT NULL,
    step TEXT NOT NULL,
    points INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('completed', 'failed', 'missed')),
    detail TEXT
);
CREATE INDEX challenges_by_session ON challenges(session_id);
ALTER TABLE sessions ADD COLUMN attempt_outcome TEXT;
ALTER TABLE sessions ADD COLUMN dropped_samples INTEGER;
"#,
    // Issue 8: cohorts and aliases, a session's difficulty level and reference mark, comments,
    // instructors and sign-in tokens; the boards per (mode, difficulty) and each trainee's status.
    r#"
ALTER TABLE trainees ADD COLUMN cohort TEXT NOT NULL DEFAULT 'unassigned';
ALTER TABLE trainees ADD COLUMN alias TEXT;
CREATE INDEX trainees_by_cohort ON trainees(cohort, name);
ALTER TABLE sessions ADD COLUMN difficulty TEXT NOT NULL DEFAULT 'guided';
ALTER TABLE sessions ADD COLUMN reference INTEGER NOT NULL DEFAULT 0;
UPDATE sessions SET difficulty = CASE
    WHEN json_valid(options_json) = 0 OR json_type(options_json, '$.aids') IS NULL THEN 'guided'
    WHEN json_extract(options_json, '$.aids.depth') = 0 AND json_extract(options_json, '$.aids.layers_visible') = 0
         AND json_extract(options_json, '$.aids.angles') = 0 AND json_extract(options_json, '$.aids.force_readout') = 0 THEN 'unaided'
    WHEN json_extract(options_json, '$.aids.depth') = 1 AND json_extract(options_json, '$.aids.layers_visible') = 1
         AND json_extract(options_json, '$.aids.angles') = 1 AND json_extract(options_json, '$.aids.force_readout') = 1
         AND COALESCE(json_extract(options_json, '$.false_lor'), 0) = 0 THEN 'guided'
    ELSE 'reduced' END;
CREATE INDEX sessions_for_week ON sessions(mode, difficulty, started_at_s, trainee_id, score)
    WHERE outcome = 'ended' AND score IS NOT NULL;
CREATE INDEX sessions_newest ON sessions(started_at_s DESC, id DESC);
CREATE TABLE board_bests (
    trainee_id INTEGER NOT NULL REFERENCES trainees(id),
    mode TEXT NOT NULL,
    difficulty TEXT NOT NULL,
    best_score INTEGER NOT NULL,
    best_at_s REAL NOT NULL,
    best_session_id INTEGER NOT NULL,
    previous_best INTEGER,
    attempts INTEGER NOT NULL,
    PRIMARY KEY (trainee_id, mode, difficulty)
);
CREATE INDEX board_bests_by_board ON board_bests(mode, difficulty, best_score DESC, best_at_s);
INSERT INTO board_bests (trainee_id, mode, difficulty, best_score, best_at_s, best_session_id, previous_best, attempts)
    SELECT trainee_id, mode, difficulty, score, started_at_s, id, NULL, n FROM (
        SELECT trainee_id, mode, difficulty, score, started_at_s, id,
            ROW_NUMBER() OVER (PARTITION BY trainee_id, mode, difficulty ORDER BY score DESC, started_at_s, id) AS k,
            COUNT(*) OVER (PARTITION BY trainee_id, mode, difficulty) AS n
        FROM sessions WHERE outcome = 'ended' AND score IS NOT NULL)
    WHERE k = 1;
CREATE TABLE trainee_status (
    trainee_id INTEGER PRIMARY KEY REFERENCES trainees(id),
    total_score INTEGER NOT NULL,
    title TEXT NOT NULL,
    badges_json TEXT NOT NULL,
    status_json TEXT NOT NULL
);
CREATE TABLE instructors (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    password_phc TEXT NOT NULL,
    created_at_s REAL NOT NULL
);
CREATE TABLE instructor_cohorts (
    instructor_id INTEGER NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
    cohort TEXT NOT NULL,
    PRIMARY KEY (instructor_id, cohort)
);
CREATE TABLE comments (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    instructor_id INTEGER NOT NULL REFERENCES instructors(id),
    text TEXT NOT NULL,
    at_s REAL NOT NULL
);
CREATE INDEX comments_by_session ON comments(session_id, at_s);
CREATE TABLE auth_tokens (
    token_sha256 BLOB PRIMARY KEY,
    instructor_id INTEGER REFERENCES instructors(id) ON DELETE CASCADE,
    trainee_id INTEGER REFERENCES trainees(id),
    expires_at_s REAL NOT NULL,
    CHECK ((instructor_id IS NULL) <> (trainee_id IS NULL))
);
"#,
];

/// Keeps `bests` (each trainee's best score per mode, the board) up to date with one more scored
/// session, in the session's own transaction.
const UPSERT_BEST: &str = "INSERT INTO bests (trainee_id, mode, best_score, attempts) VALUES (?1, ?2, ?3, 1) \
    ON CONFLICT (trainee_id, mode) DO UPDATE SET best_score = MAX(best_score, excluded.best_score), attempts = attempts + 1";

/// Keeps `board_bests` (each trainee's best per mode and difficulty, with when it was set and
/// the best before it) up to date with one more scored session. SQLite evaluates every `SET`
/// expression against the row as it was, so `previous_best` takes the old best.
const UPSERT_BOARD_BEST: &str = "INSERT INTO board_bests (trainee_id, mode, difficulty, best_score, best_at_s, best_session_id, previous_best, attempts) \
    VALUES (?1, ?2, ?3, ?4, ?5, ?6, NULL, 1) ON CONFLICT (trainee_id, mode, difficulty) DO UPDATE SET \
    previous_best = CASE WHEN excluded.best_score > best_score THEN best_score ELSE previous_best END, \
    best_at_s = CASE WHEN excluded.best_score > best_score THEN excluded.best_at_s ELSE best_at_s END, \
    best_session_id = CASE WHEN excluded.best_score > best_score THEN excluded.best_session_id ELSE best_session_id END, \
    best_score = MAX(best_score, excluded.best_score), attempts = attempts + 1";

/// The cohort of a trainee nobody placed.
pub const DEFAULT_COHORT: &str = "unassigned";

/// A store that cannot do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database failed.
    #[error("session store: {0}")]
    Db(#[from] rusqlite::Error),
    /// The store's lock was poisoned by a panic.
    #[error("session store: unavailable after a panic")]
    Poisoned,
    /// A name that must be unique is taken.
    #[error("{0} exists already")]
    Exists(String),
}

/// A session as listed.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
    /// The patient, as the session had it.
    #[schema(value_type = Object)]
    pub patient: serde_json::Value,
    /// The session's options.
    #[schema(value_type = Object)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SessionDetail {
    /// The session.
    pub session: SessionRow,
    /// Its events in order.
    #[schema(value_type = Vec<Object>)]
    pub events: Vec<proto::Event>,
    /// Its challenges: completed, failed and missed.
    pub challenges: Vec<ChallengeRow>,
    /// The trainer's summary of the attempt (score, challenges, metrics, aids), if it has one.
    #[schema(value_type = Object)]
    pub summary: Option<serde_json::Value>,
    /// Instructors' comments, oldest first.
    pub comments: Vec<Comment>,
    /// Whether an instructor marked it as a reference attempt.
    pub reference: bool,
    /// Its difficulty level (`guided`, `reduced`, `unaided`), fixed when it started.
    pub difficulty: String,
}

/// A trainee's best attempt in a mode, for a board.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BoardRow {
    /// The trainee.
    pub trainee: String,
    /// Their best score in the mode.
    pub best_score: i64,
    /// How many scored attempts they made in it.
    pub attempts: i64,
}

/// A trainee as the review routes show them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Instructor {
    /// The instructor's id.
    pub id: i64,
    /// Their sign-in name.
    pub name: String,
    /// The cohorts they see, by name.
    pub cohorts: Vec<String>,
}

/// Who is asking: an instructor, or the trainee signed in at the station.
#[derive(Debug, Clone, PartialEq)]
pub enum Principal {
    /// An instructor, signed in with a password.
    Instructor(Instructor),
    /// The trainee signed in at the station.
    Trainee(Trainee),
}

/// Whose sign-in a token is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PrincipalId {
    /// An instructor's id.
    Instructor(i64),
    /// A trainee's id.
    Trainee(i64),
}

/// What a principal may see: the store applies it in its queries.
#[derive(Debug, Clone, PartialEq)]
pub enum Scope {
    /// An instructor: the trainees of these cohorts and their sessions.
    Cohorts(Vec<String>),
    /// A station trainee: themself and their sessions (and the reference attempts of their
    /// cohort, where a route says so).
    Trainee {
        /// The trainee's id.
        id: i64,
        /// Their cohort.
        cohort: String,
    },
}

impl Principal {
    /// What this principal may see.
    pub fn scope(&self) -> Scope {
        match self {
            Self::Instructor(i) => Scope::Cohorts(i.cohorts.clone()),
            Self::Trainee(t) => Scope::Trainee {
                id: t.id,
                cohort: t.cohort.clone(),
            },
        }
    }
}

/// A board's period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Period {
    /// Every attempt ever.
    All,
    /// The attempts started in the week from `start_s` (a Monday 00:00 UTC) for seven days.
    Week {
        /// The week's start, Unix seconds.
        start_s: i64,
    },
}

/// The Monday 00:00 UTC that starts the ISO week containing `t_s` (Unix seconds).
pub fn week_start_s(t_s: i64) -> i64 {
    let day = t_s.div_euclid(86_400);
    // 1970-01-01 was a Thursday: Monday is 3 days before it, so a day's weekday from Monday is
    // (day + 3) mod 7.
    (day - (day + 3).rem_euclid(7)) * 86_400
}

/// What a board is of.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardQuery {
    /// The trainer's mode.
    pub mode: String,
    /// `guided`, `reduced` or `unaided`.
    pub difficulty: String,
    /// The cohort.
    pub cohort: String,
    /// All time or one week.
    pub period: Period,
    /// The top rows wanted.
    pub limit: usize,
    /// The station trainee, for `is_me`, the window and `me`.
    pub me: Option<i64>,
}

/// A row of a board.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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

/// A trainee with their standing, as `/api/trainees` lists them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, Default, PartialEq, Serialize, utoipa::ToSchema)]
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

/// Which sessions a list wants (every field optional).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionFilter {
    /// One trainee's.
    pub trainee: Option<i64>,
    /// One mode's.
    pub mode: Option<String>,
    /// An attempt's outcome (`success`, `failed`, `dural_puncture`) or a session's (`running`,
    /// `interrupted`, `ended`).
    pub outcome: Option<String>,
    /// Started at or after, Unix seconds.
    pub from_s: Option<f64>,
    /// Started before, Unix seconds.
    pub to_s: Option<f64>,
    /// Only reference attempts.
    pub reference_only: bool,
    /// Older than this session (paging: the last id of the previous page).
    pub before: Option<i64>,
    /// At most this many.
    pub limit: u32,
}

/// A session as the review routes list it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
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

/// A finished session written in one go (imports, and the benchmark's generated store).
#[derive(Debug, Clone, PartialEq)]
pub struct FinishedSession {
    /// Trainee.
    pub trainee: String,
    /// The trainee's cohort, if the trainee is new.
    pub cohort: String,
    /// Mode.
    pub mode: String,
    /// Difficulty level.
    pub difficulty: String,
    /// The attempt's outcome (`success`, `failed`, `dural_puncture`), if any.
    pub attempt_outcome: Option<String>,
    /// Interrupted (its score is not kept and it is not on a board) rather than ended.
    pub interrupted: bool,
    /// Start, wall-clock seconds since 1970.
    pub started_at_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Its score.
    pub score: i64,
    /// Recording file.
    pub recording: String,
}

impl Default for FinishedSession {
    fn default() -> Self {
        Self {
            trainee: String::new(),
            cohort: DEFAULT_COHORT.into(),
            mode: "needle_insertion".into(),
            difficulty: "guided".into(),
            attempt_outcome: None,
            interrupted: false,
            started_at_s: 0.0,
            duration_s: 0.0,
            score: 0,
            recording: String::new(),
        }
    }
}

/// The session store on SQLite.
pub struct SqliteStore {
    conn: Mutex<Connection>,
    /// Ranked boards already computed, until a write changes one.
    boards: Mutex<BoardCache>,
}

/// The most boards kept ranked at once.
const MAX_CACHED_BOARDS: usize = 512;

/// A board's key: mode, difficulty, cohort, and the week's start (none: all time).
type BoardKey = (String, String, String, Option<i64>);

/// Ranked boards, and the count of writes that cleared them.
#[derive(Default)]
struct BoardCache {
    generation: u64,
    boards: std::collections::HashMap<BoardKey, Arc<Vec<Best>>>,
}

/// One trainee's best on a board.
struct Best {
    trainee_id: i64,
    display: String,
    best: i64,
    at_s: f64,
    session: i64,
    previous: Option<i64>,
    attempts: i64,
    title: String,
    badges: Vec<String>,
    rank: usize,
}

fn title_or_first(title: Option<String>) -> String {
    title.unwrap_or_else(|| tuohy_trainer::status::TITLES[0].1.into())
}

fn badges_of(json: Option<&str>) -> Vec<String> {
    json.and_then(|j| serde_json::from_str(j).ok())
        .unwrap_or_default()
}

fn outcome_name(o: proto::Outcome) -> &'static str {
    match o {
        proto::Outcome::Running => "running",
        proto::Outcome::Ended => "ended",
        proto::Outcome::Interrupted => "interrupted",
    }
}

/// Wall-clock seconds now.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// What the server needs of a session store, whatever the database: SQLite here
/// ([`SqliteStore`]); a PostgreSQL backend for sites that outgrow one station implements the same
/// trait, and nothing outside this module knows which it is.
pub trait SessionStore: Send + Sync {
    /// Marks every session still `running` as `interrupted` (the station's server at its start:
    /// a running session can only be one whose server died) and returns them (id and recording
    /// file), whose recordings the caller repairs and whose events it adds with
    /// [`SessionStore::recover_session`].
    fn interrupt_running(&self) -> Result<Vec<(i64, String)>, StoreError>;
    /// Writes a starting session (outcome `running`) and returns its id.
    fn begin_session(
        &self,
        trainee: &str,
        mode: &str,
        patient: &proto::PatientView,
        options: &proto::SessionOptions,
        recording: &str,
    ) -> Result<i64, StoreError>;
    /// Completes a session: its outcome, end, events, and the trainer's summary if it has one.
    fn end_session(
        &self,
        id: i64,
        outcome: proto::Outcome,
        events: &[proto::Event],
        summary: Option<&tuohy_trainer::Summary>,
        dropped_samples: u64,
    ) -> Result<(), StoreError>;
    /// A trainee's attempt summaries, oldest first.
    fn summaries_of(&self, trainee: &str) -> Result<Vec<tuohy_trainer::Summary>, StoreError>;
    /// Completes a session recovered after a crash from its recording.
    fn recover_session(
        &self,
        id: i64,
        duration_s: f64,
        events: &[proto::Event],
    ) -> Result<(), StoreError>;
    /// The board of `mode`: each trainee's best score, best first, ties by name.
    fn best_per_trainee(&self, mode: &str, limit: u32) -> Result<Vec<BoardRow>, StoreError>;
    /// Writes finished sessions in one transaction.
    fn import_finished(&self, sessions: &[FinishedSession]) -> Result<(), StoreError>;
    /// The most recent sessions first, at most `limit`.
    fn list_sessions(&self, limit: u32) -> Result<Vec<SessionRow>, StoreError>;
    /// One session with its events, challenges, summary and comments.
    fn session(&self, id: i64) -> Result<Option<SessionDetail>, StoreError>;

    /// A board: each trainee's best for a mode, difficulty, cohort and period, ranked.
    fn board(&self, q: &BoardQuery) -> Result<Board, StoreError>;
    /// A trainee by id.
    fn trainee(&self, id: i64) -> Result<Option<Trainee>, StoreError>;
    /// Every trainee, by name (the station's picker; no principal's scope applies there).
    fn all_trainees(&self) -> Result<Vec<Trainee>, StoreError>;
    /// The trainees within `scope` (of one cohort if given), by name, with their standing.
    fn trainees(
        &self,
        scope: &Scope,
        cohort: Option<&str>,
    ) -> Result<Vec<TraineeListed>, StoreError>;
    /// A trainee's ended sessions, oldest first.
    fn attempts_of(&self, trainee_id: i64) -> Result<Vec<Attempt>, StoreError>;
    /// A trainee's status (title, badges, total), as kept when their last session ended.
    fn status_of(&self, trainee_id: i64) -> Result<tuohy_trainer::Status, StoreError>;
    /// Sessions within `scope` matching `filter`, newest first.
    fn find_sessions(
        &self,
        filter: &SessionFilter,
        scope: &Scope,
    ) -> Result<Vec<SessionListed>, StoreError>;
    /// Whether `scope` reaches session `id` (a trainee: their own, and their cohort's
    /// references).
    fn session_visible(&self, id: i64, scope: &Scope) -> Result<bool, StoreError>;
    /// Adds an instructor's comment to a session.
    fn add_comment(
        &self,
        session_id: i64,
        instructor_id: i64,
        text: &str,
    ) -> Result<Comment, StoreError>;
    /// Marks a session as a reference attempt, or unmarks it.
    fn set_reference(&self, session_id: i64, reference: bool) -> Result<(), StoreError>;
    /// The trainee signing in at the station: created if new (cohort `unassigned` unless
    /// given); a given cohort or alias replaces theirs (an empty alias removes it).
    fn sign_in_trainee(
        &self,
        name: &str,
        cohort: Option<&str>,
        alias: Option<&str>,
    ) -> Result<Trainee, StoreError>;
    /// Adds an instructor with a PHC-format password hash; [`StoreError::Exists`] if the name is
    /// taken.
    fn add_instructor(
        &self,
        name: &str,
        password_phc: &str,
        cohorts: &[String],
    ) -> Result<Instructor, StoreError>;
    /// Every instructor, by name.
    fn instructors(&self) -> Result<Vec<Instructor>, StoreError>;
    /// An instructor and their password's PHC hash, by name.
    fn instructor_credentials(
        &self,
        name: &str,
    ) -> Result<Option<(Instructor, String)>, StoreError>;
    /// Keeps a sign-in token's SHA-256 (never the token) until `expires_at_s`; drops expired
    /// ones.
    fn put_token(
        &self,
        sha256: &[u8],
        who: PrincipalId,
        expires_at_s: f64,
    ) -> Result<(), StoreError>;
    /// Whose unexpired token this is, and when it expires.
    fn token_principal(
        &self,
        sha256: &[u8],
        now_s: f64,
    ) -> Result<Option<(Principal, f64)>, StoreError>;
    /// Revokes a token.
    fn revoke_token(&self, sha256: &[u8]) -> Result<(), StoreError>;
}

impl SqliteStore {
    /// Opens (or creates) the database at `path` and applies the migrations.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let conn = Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        // One immediate transaction: two servers opening the same file at once migrate it once.
        let mut conn = conn;
        let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
        tx.execute_batch("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")?;
        let version: i64 = tx.query_row(
            "SELECT COALESCE(MAX(version), 0) FROM schema_version",
            [],
            |r| r.get(0),
        )?;
        for (i, sql) in MIGRATIONS
            .iter()
            .enumerate()
            .skip(usize::try_from(version).unwrap_or(0))
        {
            tx.execute_batch(sql)?;
            tx.execute(
                "INSERT INTO schema_version (version) VALUES (?1)",
                params![i as i64 + 1],
            )?;
        }
        tx.commit()?;
        Ok(Self {
            conn: Mutex::new(conn),
            boards: Mutex::new(BoardCache::default()),
        })
    }

    fn with<T>(
        &self,
        f: impl FnOnce(&mut Connection) -> Result<T, rusqlite::Error>,
    ) -> Result<T, StoreError> {
        let mut conn = self.conn.lock().map_err(|_| StoreError::Poisoned)?;
        Ok(f(&mut conn)?)
    }

    fn insert_events(
        tx: &rusqlite::Transaction<'_>,
        id: i64,
        events: &[proto::Event],
    ) -> Result<(), rusqlite::Error> {
        let mut insert = tx.prepare("INSERT INTO events (session_id, t_s, kind, depth_mm, layer, detail) VALUES (?1, ?2, ?3, ?4, ?5, ?6)")?;
        for e in events {
            let kind = serde_json::to_value(e.kind)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default();
            insert.execute(params![
                id,
                e.time.as_secs_f64(),
                kind,
                e.depth_mm,
                e.layer,
                e.detail
            ])?;
        }
        Ok(())
    }

    fn row(r: &rusqlite::Row<'_>) -> Result<SessionRow, rusqlite::Error> {
        let json = |s: String| serde_json::from_str(&s).unwrap_or(serde_json::Value::Null);
        Ok(SessionRow {
            id: r.get(0)?,
            trainee: r.get(1)?,
            mode: r.get(2)?,
            outcome: r.get(3)?,
            started_at_s: r.get(4)?,
            ended_at_s: r.get(5)?,
            patient: json(r.get(6)?),
            options: json(r.get(7)?),
            recording: r.get(8)?,
            score: r.get(9)?,
            attempt_outcome: r.get(10)?,
            dropped_samples: r.get(11)?,
        })
    }

    /// A board's rows, ranked: from the cache, or computed and cached. Every write that can
    /// change a board clears the cache ([`Self::boards_changed`]); a board computed while a write
    /// happened is not kept (the generation moved on).
    fn ranked(&self, q: &BoardQuery) -> Result<Arc<Vec<Best>>, StoreError> {
        let key = (
            q.mode.clone(),
            q.difficulty.clone(),
            q.cohort.clone(),
            match q.period {
                Period::All => None,
                Period::Week { start_s } => Some(start_s),
            },
        );
        let generation = {
            let cache = self.boards.lock().map_err(|_| StoreError::Poisoned)?;
            if let Some(b) = cache.boards.get(&key) {
                return Ok(Arc::clone(b));
            }
            cache.generation
        };
        let mut bests = self.with(|c| Self::compute_board(c, q))?;
        bests.sort_by(|a, b| {
            b.best
                .cmp(&a.best)
                .then(a.at_s.total_cmp(&b.at_s))
                .then_with(|| a.display.cmp(&b.display))
        });
        // Competition ranks: equal bests share one, the next skips (1, 2, 2, 4).
        for i in 0..bests.len() {
            bests[i].rank = if i > 0 && bests[i - 1].best == bests[i].best {
                bests[i - 1].rank
            } else {
                i + 1
            };
        }
        let bests = Arc::new(bests);
        let mut cache = self.boards.lock().map_err(|_| StoreError::Poisoned)?;
        if cache.generation == generation {
            // Any week can be asked for: the cache cannot grow without bound.
            if cache.boards.len() >= MAX_CACHED_BOARDS {
                cache.boards.clear();
            }
            cache.boards.insert(key, Arc::clone(&bests));
        }
        Ok(bests)
    }

    /// Forgets every cached board: after a write that can change one.
    fn boards_changed(&self) {
        if let Ok(mut cache) = self.boards.lock() {
            cache.generation += 1;
            cache.boards.clear();
        }
    }

    /// A board's rows from the database, unranked.
    fn compute_board(c: &Connection, q: &BoardQuery) -> Result<Vec<Best>, rusqlite::Error> {
        match q.period {
            Period::All => {
                let mut st = c.prepare_cached(
                    "SELECT b.trainee_id, COALESCE(t.alias, t.name), b.best_score, b.best_at_s, b.best_session_id, b.previous_best, b.attempts, ts.title, ts.badges_json \
                     FROM board_bests b JOIN trainees t ON t.id = b.trainee_id LEFT JOIN trainee_status ts ON ts.trainee_id = b.trainee_id \
                     WHERE b.mode = ?1 AND b.difficulty = ?2 AND t.cohort = ?3",
                )?;
                let rows = st.query_map(params![q.mode, q.difficulty, q.cohort], |r| {
                    Ok(Best {
                        trainee_id: r.get(0)?,
                        display: r.get(1)?,
                        best: r.get(2)?,
                        at_s: r.get(3)?,
                        session: r.get(4)?,
                        previous: r.get(5)?,
                        attempts: r.get(6)?,
                        title: title_or_first(r.get(7)?),
                        badges: badges_of(r.get::<_, Option<String>>(8)?.as_deref()),
                        rank: 0,
                    })
                })?;
                rows.collect()
            }
            Period::Week { start_s } => {
                // The cohort's trainees first (tens of rows), then the week's scored sessions of
                // the board through `sessions_for_week`, in time order.
                let mut people = std::collections::HashMap::new();
                let mut st = c.prepare_cached(
                    "SELECT t.id, COALESCE(t.alias, t.name), ts.title, ts.badges_json FROM trainees t \
                     LEFT JOIN trainee_status ts ON ts.trainee_id = t.id WHERE t.cohort = ?1",
                )?;
                let rows = st.query_map(params![q.cohort], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        (
                            r.get::<_, String>(1)?,
                            r.get::<_, Option<String>>(2)?,
                            r.get::<_, Option<String>>(3)?,
                        ),
                    ))
                })?;
                for row in rows {
                    let (id, who) = row?;
                    people.insert(id, who);
                }
                let mut st = c.prepare_cached(
                    "SELECT trainee_id, score, started_at_s, id FROM sessions INDEXED BY sessions_for_week \
                     WHERE mode = ?1 AND difficulty = ?2 AND outcome = 'ended' AND score IS NOT NULL \
                     AND started_at_s >= ?3 AND started_at_s < ?4 ORDER BY started_at_s, id",
                )?;
                let mut rows = st.query(params![
                    q.mode,
                    q.difficulty,
                    start_s as f64,
                    (start_s + 7 * 86_400) as f64
                ])?;
                let mut by: std::collections::HashMap<i64, usize> =
                    std::collections::HashMap::new();
                let mut out: Vec<Best> = Vec::new();
                while let Some(r) = rows.next()? {
                    let trainee: i64 = r.get(0)?;
                    let Some((display, title, badges)) = people.get(&trainee) else {
                        continue;
                    };
                    let (score, at_s, session): (i64, f64, i64) = (r.get(1)?, r.get(2)?, r.get(3)?);
                    match by.get(&trainee) {
                        Some(&i) => {
                            let b = &mut out[i];
                            b.attempts += 1;
                            if score > b.best {
                                b.previous = Some(b.best);
                                b.best = score;
                                b.at_s = at_s;
                                b.session = session;
                            }
                        }
                        None => {
                            by.insert(trainee, out.len());
                            out.push(Best {
                                trainee_id: trainee,
                                display: display.clone(),
                                best: score,
                                at_s,
                                session,
                                previous: None,
                                attempts: 1,
                                title: title_or_first(title.clone()),
                                badges: badges_of(badges.as_deref()),
                                rank: 0,
                            });
                        }
                    }
                }
                Ok(out)
            }
        }
    }

    fn summaries_by_id(
        c: &Connection,
        trainee_id: i64,
    ) -> Result<Vec<tuohy_trainer::Summary>, rusqlite::Error> {
        let mut q = c.prepare_cached(
            "SELECT metrics_json FROM sessions WHERE trainee_id = ?1 AND metrics_json IS NOT NULL ORDER BY started_at_s, id",
        )?;
        let rows = q.query_map(params![trainee_id], |r| r.get::<_, String>(0))?;
        let mut out = Vec::new();
        for json in rows {
            // A row written by an older trainer that no longer decodes is left out.
            if let Ok(s) = serde_json::from_str(&json?) {
                out.push(s);
            }
        }
        Ok(out)
    }

    fn write_status(
        c: &Connection,
        trainee_id: i64,
        status: &tuohy_trainer::Status,
    ) -> Result<(), rusqlite::Error> {
        let badges: Vec<serde_json::Value> = status
            .badges
            .iter()
            .filter_map(|e| serde_json::to_value(e.badge).ok())
            .collect();
        let badges = serde_json::to_string(&badges).unwrap_or_else(|_| "[]".into());
        let json = serde_json::to_string(status).unwrap_or_default();
        c.prepare_cached(
            "INSERT INTO trainee_status (trainee_id, total_score, title, badges_json, status_json) VALUES (?1, ?2, ?3, ?4, ?5) \
             ON CONFLICT (trainee_id) DO UPDATE SET total_score = excluded.total_score, title = excluded.title, \
             badges_json = excluded.badges_json, status_json = excluded.status_json",
        )?
        .execute(params![trainee_id, status.total_score, status.title, badges, json])?;
        Ok(())
    }

    fn trainee_row(r: &rusqlite::Row<'_>) -> Result<Trainee, rusqlite::Error> {
        let name: String = r.get(1)?;
        let alias: Option<String> = r.get(2)?;
        Ok(Trainee {
            id: r.get(0)?,
            display: alias.clone().unwrap_or_else(|| name.clone()),
            name,
            alias,
            cohort: r.get(3)?,
        })
    }

    fn cohorts_of(c: &Connection, instructor_id: i64) -> Result<Vec<String>, rusqlite::Error> {
        let mut q = c.prepare_cached(
            "SELECT cohort FROM instructor_cohorts WHERE instructor_id = ?1 ORDER BY rowid",
        )?;
        let rows = q.query_map(params![instructor_id], |r| r.get(0))?;
        rows.collect()
    }

    fn status_json(json: Option<String>) -> tuohy_trainer::Status {
        json.and_then(|j| serde_json::from_str(&j).ok())
            .unwrap_or_else(|| tuohy_trainer::status(&[]))
    }

    const TRAINEE: &'static str = "SELECT t.id, t.name, t.alias, t.cohort FROM trainees t";

    const SELECT_COLUMNS: &'static str = "SELECT s.id, t.name, s.mode, s.outcome, s.started_at_s, s.ended_at_s, s.patient_json, s.options_json, s.recording, s.score, s.attempt_outcome, s.dropped_samples";

    const SELECT: &'static str = "SELECT s.id, t.name, s.mode, s.outcome, s.started_at_s, s.ended_at_s, s.patient_json, s.options_json, s.recording, s.score, s.attempt_outcome, s.dropped_samples FROM sessions s JOIN trainees t ON t.id = s.trainee_id";
}

impl SessionStore for SqliteStore {
    /// Marks every session still `running` as `interrupted`: for the station's server at its
    /// start, when a running session can only be one whose server died (never for a tool that
    /// opens the store beside a live server). Returns them (id and recording file), whose
    /// recordings the caller repairs and whose events it adds with [`SessionStore::recover_session`].
    fn interrupt_running(&self) -> Result<Vec<(i64, String)>, StoreError> {
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let running = {
                let mut q =
                    tx.prepare("SELECT id, recording FROM sessions WHERE outcome = 'running'")?;
                let rows = q.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
                rows.collect::<Result<Vec<(i64, String)>, _>>()?
            };
            tx.execute(
                "UPDATE sessions SET outcome = 'interrupted' WHERE outcome = 'running'",
                [],
            )?;
            tx.commit()?;
            Ok(running)
        })
    }

    /// Writes a starting session (outcome `running`) and returns its id.
    fn begin_session(
        &self,
        trainee: &str,
        mode: &str,
        patient: &proto::PatientView,
        options: &proto::SessionOptions,
        recording: &str,
    ) -> Result<i64, StoreError> {
        let difficulty = tuohy_trainer::Difficulty {
            aids: options.aids,
            false_lor: options.false_lor,
            ..tuohy_trainer::Difficulty::default()
        }
        .level();
        let patient = serde_json::to_string(patient).unwrap_or_default();
        let options = serde_json::to_string(options).unwrap_or_default();
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute("INSERT INTO trainees (name, created_at_s) VALUES (?1, ?2) ON CONFLICT(name) DO NOTHING", params![trainee, now_s()])?;
            let trainee_id: i64 = tx.query_row("SELECT id FROM trainees WHERE name = ?1", params![trainee], |r| r.get(0))?;
            tx.execute(
                "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, started_at_s, outcome, recording, difficulty) VALUES (?1, ?2, ?3, ?4, ?5, 'running', ?6, ?7)",
                params![trainee_id, mode, patient, options, now_s(), recording, difficulty],
            )?;
            let id = tx.last_insert_rowid();
            tx.commit()?;
            Ok(id)
        })
    }

    /// Completes a session: its outcome, its end, its events, and the trainer's summary of the
    /// attempt (score, metrics, challenges) when it has one. An ended session's score goes on
    /// the board; an interrupted one's does not.
    fn end_session(
        &self,
        id: i64,
        outcome: proto::Outcome,
        events: &[proto::Event],
        summary: Option<&tuohy_trainer::Summary>,
        dropped_samples: u64,
    ) -> Result<(), StoreError> {
        let written = self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let dropped = i64::try_from(dropped_samples).unwrap_or(i64::MAX);
            tx.execute("UPDATE sessions SET outcome = ?1, ended_at_s = ?2, dropped_samples = ?3 WHERE id = ?4", params![outcome_name(outcome), now_s(), dropped, id])?;
            Self::insert_events(&tx, id, events)?;
            if let Some(s) = summary {
                let json = serde_json::to_string(s).unwrap_or_default();
                let attempt = serde_json::to_value(s.outcome).ok().and_then(|v| v.as_str().map(str::to_owned));
                tx.execute("UPDATE sessions SET score = ?1, metrics_json = ?2, attempt_outcome = ?3 WHERE id = ?4", params![s.score, json, attempt, id])?;
                let mut insert = tx.prepare("INSERT INTO challenges (session_id, challenge, name, step, points, status, detail) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)")?;
                for (status, list) in [("completed", &s.completed), ("failed", &s.failed), ("missed", &s.missed)] {
                    for ch in list {
                        let step = serde_json::to_value(ch.step).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default();
                        insert.execute(params![id, ch.id, ch.name, step, ch.points, status, ch.reason])?;
                    }
                }
                let (trainee, mode, difficulty, started): (i64, String, String, f64) = tx.query_row("SELECT trainee_id, mode, difficulty, started_at_s FROM sessions WHERE id = ?1", params![id], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))?;
                if outcome == proto::Outcome::Ended {
                    tx.execute(UPSERT_BEST, params![trainee, mode, s.score])?;
                    tx.execute(UPSERT_BOARD_BEST, params![trainee, mode, difficulty, s.score, started, id])?;
                }
                drop(insert);
                // The standing, kept here so that a board never recomputes a history.
                let history = Self::summaries_by_id(&tx, trainee)?;
                Self::write_status(&tx, trainee, &tuohy_trainer::status(&history))?;
            }
            tx.commit()
        });
        self.boards_changed();
        written
    }

    /// A trainee's attempt summaries, oldest first (for titles and badges).
    fn summaries_of(&self, trainee: &str) -> Result<Vec<tuohy_trainer::Summary>, StoreError> {
        self.with(|c| {
            let id: Option<i64> = c
                .prepare_cached("SELECT id FROM trainees WHERE name = ?1")?
                .query_row(params![trainee], |r| r.get(0))
                .optional()?;
            id.map_or(Ok(Vec::new()), |id| Self::summaries_by_id(c, id))
        })
    }

    /// Completes a session recovered after a crash from its recording: the events it holds, and
    /// its end `duration_s` after its start. Its outcome stays `interrupted`.
    fn recover_session(
        &self,
        id: i64,
        duration_s: f64,
        events: &[proto::Event],
    ) -> Result<(), StoreError> {
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute("UPDATE sessions SET ended_at_s = started_at_s + ?1 WHERE id = ?2 AND outcome = 'interrupted'", params![duration_s, id])?;
            tx.execute("DELETE FROM events WHERE session_id = ?1", params![id])?;
            Self::insert_events(&tx, id, events)?;
            tx.commit()
        })
    }

    /// The board of `mode`: each trainee's best score over their ended, scored sessions, best
    /// first (ties by name), at most `limit` rows. Read from `bests`, which every scored session
    /// updates as it is written: the board costs the same over a hundred sessions or a million.
    fn best_per_trainee(&self, mode: &str, limit: u32) -> Result<Vec<BoardRow>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT t.name, b.best_score, b.attempts FROM bests b JOIN trainees t ON t.id = b.trainee_id \
                 WHERE b.mode = ?1 ORDER BY b.best_score DESC, t.name LIMIT ?2",
            )?;
            let rows = q.query_map(params![mode, limit], |r| {
                Ok(BoardRow {
                    trainee: r.get(0)?,
                    best_score: r.get(1)?,
                    attempts: r.get(2)?,
                })
            })?;
            rows.collect()
        })
    }

    /// Writes finished sessions (outcome `ended`) in one transaction.
    fn import_finished(&self, sessions: &[FinishedSession]) -> Result<(), StoreError> {
        let written = self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            {
                let mut trainee = tx.prepare_cached("INSERT INTO trainees (name, created_at_s, cohort) VALUES (?1, ?2, ?3) ON CONFLICT(name) DO NOTHING")?;
                let mut id_of = tx.prepare_cached("SELECT id FROM trainees WHERE name = ?1")?;
                let mut insert = tx.prepare_cached(
                    "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, started_at_s, ended_at_s, outcome, score, recording, difficulty, attempt_outcome) \
                     VALUES (?1, ?2, 'null', 'null', ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                )?;
                let mut best = tx.prepare_cached(UPSERT_BEST)?;
                let mut board_best = tx.prepare_cached(UPSERT_BOARD_BEST)?;
                let mut totals: std::collections::HashMap<i64, i64> = std::collections::HashMap::new();
                for s in sessions {
                    trainee.execute(params![s.trainee, s.started_at_s, s.cohort])?;
                    let id: i64 = id_of.query_row(params![s.trainee], |r| r.get(0))?;
                    let (outcome, score) = if s.interrupted { ("interrupted", None) } else { ("ended", Some(s.score)) };
                    insert.execute(params![id, s.mode, s.started_at_s, s.started_at_s + s.duration_s, outcome, score, s.recording, s.difficulty, s.attempt_outcome])?;
                    let session = tx.last_insert_rowid();
                    if let Some(score) = score {
                        best.execute(params![id, s.mode, score])?;
                        board_best.execute(params![id, s.mode, s.difficulty, score, s.started_at_s, session])?;
                        *totals.entry(id).or_default() += score.max(0);
                    }
                }
                // Imported sessions carry no summaries: their standing is their total and its
                // title (badges come from summaries).
                for (id, add) in totals {
                    let before: Option<i64> = tx.query_row("SELECT total_score FROM trainee_status WHERE trainee_id = ?1", params![id], |r| r.get(0)).optional()?;
                    let total = before.unwrap_or(0) + add;
                    let (title, next_title) = tuohy_trainer::status::title_of(total);
                    let status = tuohy_trainer::Status { total_score: total, title: title.into(), next_title, badges: Vec::new(), clean_streak: 0 };
                    Self::write_status(&tx, id, &status)?;
                }
            }
            tx.commit()
        });
        self.boards_changed();
        written
    }

    /// The most recent sessions first, at most `limit`.
    fn list_sessions(&self, limit: u32) -> Result<Vec<SessionRow>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare(&format!(
                "{} ORDER BY s.started_at_s DESC, s.id DESC LIMIT ?1",
                Self::SELECT
            ))?;
            let rows = q.query_map(params![limit], Self::row)?;
            rows.collect()
        })
    }

    /// One session and its events.
    fn session(&self, id: i64) -> Result<Option<SessionDetail>, StoreError> {
        self.with(|c| {
            let Some(session) = c.query_row(&format!("{} WHERE s.id = ?1", Self::SELECT), params![id], Self::row).optional()? else {
                return Ok(None);
            };
            let mut q = c.prepare("SELECT t_s, kind, depth_mm, layer, detail FROM events WHERE session_id = ?1 ORDER BY t_s, id")?;
            let events = q
                .query_map(params![id], |r| {
                    let kind: String = r.get(1)?;
                    Ok(proto::Event {
                        time: proto::Time::from_ns((r.get::<_, f64>(0)? * 1e9) as u64),
                        kind: serde_json::from_value(serde_json::Value::String(kind)).unwrap_or(proto::EventKind::Contact),
                        depth_mm: r.get(2)?,
                        layer: r.get(3)?,
                        detail: r.get(4)?,
                    })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            let mut q = c.prepare("SELECT challenge, name, step, points, status, detail FROM challenges WHERE session_id = ?1 ORDER BY id")?;
            let challenges = q
                .query_map(params![id], |r| {
                    Ok(ChallengeRow {
                        challenge: r.get(0)?,
                        name: r.get(1)?,
                        step: r.get(2)?,
                        points: r.get(3)?,
                        status: r.get(4)?,
                        detail: r.get(5)?,
                    })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            let summary: Option<String> = c.query_row("SELECT metrics_json FROM sessions WHERE id = ?1", params![id], |r| r.get(0))?;
            let summary = summary.and_then(|j| serde_json::from_str(&j).ok());
            let (reference, difficulty): (bool, String) = c.query_row("SELECT reference, difficulty FROM sessions WHERE id = ?1", params![id], |r| Ok((r.get(0)?, r.get(1)?)))?;
            let mut q = c.prepare_cached("SELECT c.id, i.name, c.text, c.at_s FROM comments c JOIN instructors i ON i.id = c.instructor_id WHERE c.session_id = ?1 ORDER BY c.at_s, c.id")?;
            let comments = q
                .query_map(params![id], |r| Ok(Comment { id: r.get(0)?, instructor: r.get(1)?, text: r.get(2)?, at_s: r.get(3)? }))?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Some(SessionDetail { session, events, challenges, summary, comments, reference, difficulty }))
        })
    }

    fn board(&self, q: &BoardQuery) -> Result<Board, StoreError> {
        let bests = self.ranked(q)?;
        let entry = |i: usize| {
            let b = &bests[i];
            BoardEntry {
                rank: b.rank,
                trainee_id: b.trainee_id,
                display: b.display.clone(),
                best_score: b.best,
                attempts: b.attempts,
                title: b.title.clone(),
                badges: b.badges.clone(),
                is_me: Some(b.trainee_id) == q.me,
                best_session_id: b.session,
            }
        };
        let top = (0..bests.len().min(q.limit)).map(entry).collect();
        let mine =
            q.me.and_then(|me| bests.iter().position(|b| b.trainee_id == me));
        let (window, me) = match mine {
            Some(i) => {
                let b = &bests[i];
                let window = (i.saturating_sub(3)..(i + 4).min(bests.len()))
                    .map(entry)
                    .collect();
                let me = BoardMe {
                    rank: b.rank,
                    best_score: b.best,
                    attempts: b.attempts,
                    previous_best: b.previous,
                    improvement: b.previous.map(|p| b.best - p),
                    personal_best_at_s: b.at_s,
                };
                (window, Some(me))
            }
            None => (Vec::new(), None),
        };
        Ok(Board {
            entries: bests.len(),
            top,
            window,
            me,
        })
    }

    fn trainee(&self, id: i64) -> Result<Option<Trainee>, StoreError> {
        self.with(|c| {
            c.prepare_cached(&format!("{} WHERE t.id = ?1", Self::TRAINEE))?
                .query_row(params![id], Self::trainee_row)
                .optional()
        })
    }

    fn all_trainees(&self) -> Result<Vec<Trainee>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(&format!("{} ORDER BY t.name", Self::TRAINEE))?;
            let rows = q.query_map([], Self::trainee_row)?;
            rows.collect()
        })
    }

    fn trainees(
        &self,
        scope: &Scope,
        cohort: Option<&str>,
    ) -> Result<Vec<TraineeListed>, StoreError> {
        let (clause, arg): (&str, rusqlite::types::Value) = match scope {
            Scope::Cohorts(cohorts) => (
                "t.cohort IN (SELECT value FROM json_each(?1))",
                serde_json::to_string(cohorts)
                    .unwrap_or_else(|_| "[]".into())
                    .into(),
            ),
            Scope::Trainee { id, .. } => ("t.id = ?1", (*id).into()),
        };
        self.with(|c| {
            let mut q = c.prepare_cached(&format!(
                "SELECT t.id, t.name, t.alias, t.cohort, ts.status_json, \
                 (SELECT COUNT(*) FROM sessions s WHERE s.trainee_id = t.id AND s.outcome = 'ended'), \
                 (SELECT MAX(started_at_s) FROM sessions s WHERE s.trainee_id = t.id) \
                 FROM trainees t LEFT JOIN trainee_status ts ON ts.trainee_id = t.id \
                 WHERE {clause} AND (?2 IS NULL OR t.cohort = ?2) ORDER BY t.name"
            ))?;
            let rows = q.query_map(params![arg, cohort], |r| {
                Ok(TraineeListed {
                    trainee: Self::trainee_row(r)?,
                    status: Self::status_json(r.get(4)?),
                    attempts: r.get(5)?,
                    last_at_s: r.get(6)?,
                })
            })?;
            rows.collect()
        })
    }

    fn attempts_of(&self, trainee_id: i64) -> Result<Vec<Attempt>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT id, started_at_s, mode, difficulty, score, attempt_outcome, metrics_json FROM sessions \
                 WHERE trainee_id = ?1 AND outcome = 'ended' ORDER BY started_at_s, id",
            )?;
            let rows = q.query_map(params![trainee_id], |r| {
                let outcome: Option<String> = r.get(5)?;
                let summary: Option<tuohy_trainer::Summary> = r
                    .get::<_, Option<String>>(6)?
                    .and_then(|j| serde_json::from_str(&j).ok());
                let metrics = summary.map_or_else(AttemptMetrics::default, |s| {
                    let m = s.metrics;
                    AttemptMetrics {
                        time_to_epidural_s: m.time_to_epidural_s,
                        overshoot_mm: m.overshoot_mm,
                        redirections: Some(m.redirections),
                        vertical_deviation_deg: m.vertical_deviation_deg,
                        horizontal_deviation_deg: m.horizontal_deviation_deg,
                        pressure_checks: Some(m.pressure_checks),
                        bone_contacts: Some(m.bone_contacts),
                        dural_puncture: Some(m.dural_puncture),
                    }
                });
                Ok(Attempt {
                    session_id: r.get(0)?,
                    started_at_s: r.get(1)?,
                    mode: r.get(2)?,
                    difficulty: r.get(3)?,
                    score: r.get(4)?,
                    success: outcome.as_deref() == Some("success"),
                    attempt_outcome: outcome,
                    metrics,
                })
            })?;
            rows.collect()
        })
    }

    fn status_of(&self, trainee_id: i64) -> Result<tuohy_trainer::Status, StoreError> {
        self.with(|c| {
            let json: Option<String> = c
                .prepare_cached("SELECT status_json FROM trainee_status WHERE trainee_id = ?1")?
                .query_row(params![trainee_id], |r| r.get(0))
                .optional()?;
            Ok(Self::status_json(json))
        })
    }

    fn find_sessions(
        &self,
        filter: &SessionFilter,
        scope: &Scope,
    ) -> Result<Vec<SessionListed>, StoreError> {
        use rusqlite::types::Value;
        let mut clauses: Vec<String> = Vec::new();
        let mut args: Vec<Value> = Vec::new();
        let mut arg = |clauses: &mut Vec<String>, sql: &str, v: Value| {
            args.push(v);
            clauses.push(sql.replace('?', &format!("?{}", args.len())));
        };
        match scope {
            Scope::Cohorts(cohorts) => arg(
                &mut clauses,
                "t.cohort IN (SELECT value FROM json_each(?))",
                serde_json::to_string(cohorts)
                    .unwrap_or_else(|_| "[]".into())
                    .into(),
            ),
            // A trainee lists their own sessions; the references of their cohort when asking
            // for references.
            Scope::Trainee { cohort, .. } if filter.reference_only => {
                arg(&mut clauses, "t.cohort = ?", cohort.clone().into());
            }
            Scope::Trainee { id, .. } => arg(&mut clauses, "s.trainee_id = ?", (*id).into()),
        }
        if filter.reference_only {
            clauses.push("s.reference = 1".into());
        }
        if let Some(t) = filter.trainee {
            arg(&mut clauses, "s.trainee_id = ?", t.into());
        }
        if let Some(m) = &filter.mode {
            arg(&mut clauses, "s.mode = ?", m.clone().into());
        }
        if let Some(o) = &filter.outcome {
            let sql = if matches!(o.as_str(), "running" | "interrupted" | "ended") {
                "s.outcome = ?"
            } else {
                "s.attempt_outcome = ?"
            };
            arg(&mut clauses, sql, o.clone().into());
        }
        if let Some(f) = filter.from_s {
            arg(&mut clauses, "s.started_at_s >= ?", f.into());
        }
        if let Some(t) = filter.to_s {
            arg(&mut clauses, "s.started_at_s < ?", t.into());
        }
        if let Some(b) = filter.before {
            arg(
                &mut clauses,
                "(s.started_at_s, s.id) < (SELECT started_at_s, id FROM sessions WHERE id = ?)",
                b.into(),
            );
        }
        args.push(i64::from(filter.limit).into());
        let limit = format!("LIMIT ?{}", args.len());
        let sql = format!(
            "{}, s.trainee_id, COALESCE(t.alias, t.name), s.difficulty, s.reference, \
             (SELECT COUNT(*) FROM comments c WHERE c.session_id = s.id) \
             FROM sessions s JOIN trainees t ON t.id = s.trainee_id WHERE {} \
             ORDER BY s.started_at_s DESC, s.id DESC {}",
            Self::SELECT_COLUMNS,
            clauses.join(" AND "),
            limit,
        );
        self.with(|c| {
            let mut q = c.prepare_cached(&sql)?;
            let rows = q.query_map(rusqlite::params_from_iter(args.iter()), |r| {
                Ok(SessionListed {
                    session: Self::row(r)?,
                    trainee_id: r.get(12)?,
                    display: r.get(13)?,
                    difficulty: r.get(14)?,
                    reference: r.get(15)?,
                    comments: r.get(16)?,
                })
            })?;
            rows.collect()
        })
    }

    fn session_visible(&self, id: i64, scope: &Scope) -> Result<bool, StoreError> {
        self.with(|c| {
            let found = match scope {
                Scope::Cohorts(cohorts) => c
                    .prepare_cached(
                        "SELECT 1 FROM sessions s JOIN trainees t ON t.id = s.trainee_id \
                         WHERE s.id = ?1 AND t.cohort IN (SELECT value FROM json_each(?2))",
                    )?
                    .query_row(
                        params![id, serde_json::to_string(cohorts).unwrap_or_default()],
                        |_| Ok(()),
                    )
                    .optional()?,
                Scope::Trainee { id: me, cohort } => c
                    .prepare_cached(
                        "SELECT 1 FROM sessions s JOIN trainees t ON t.id = s.trainee_id \
                         WHERE s.id = ?1 AND (s.trainee_id = ?2 OR (s.reference = 1 AND t.cohort = ?3))",
                    )?
                    .query_row(params![id, me, cohort], |_| Ok(()))
                    .optional()?,
            };
            Ok(found.is_some())
        })
    }

    fn add_comment(
        &self,
        session_id: i64,
        instructor_id: i64,
        text: &str,
    ) -> Result<Comment, StoreError> {
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let at_s = now_s();
            tx.execute(
                "INSERT INTO comments (session_id, instructor_id, text, at_s) VALUES (?1, ?2, ?3, ?4)",
                params![session_id, instructor_id, text, at_s],
            )?;
            let id = tx.last_insert_rowid();
            let instructor: String = tx.query_row(
                "SELECT name FROM instructors WHERE id = ?1",
                params![instructor_id],
                |r| r.get(0),
            )?;
            tx.commit()?;
            Ok(Comment {
                id,
                instructor,
                text: text.to_owned(),
                at_s,
            })
        })
    }

    fn set_reference(&self, session_id: i64, reference: bool) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE sessions SET reference = ?1 WHERE id = ?2",
                params![reference, session_id],
            )?;
            Ok(())
        })
    }

    fn sign_in_trainee(
        &self,
        name: &str,
        cohort: Option<&str>,
        alias: Option<&str>,
    ) -> Result<Trainee, StoreError> {
        let written = self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute(
                "INSERT INTO trainees (name, created_at_s, cohort) VALUES (?1, ?2, ?3) ON CONFLICT(name) DO NOTHING",
                params![name, now_s(), cohort.unwrap_or(DEFAULT_COHORT)],
            )?;
            if let Some(cohort) = cohort {
                tx.execute(
                    "UPDATE trainees SET cohort = ?1 WHERE name = ?2",
                    params![cohort, name],
                )?;
            }
            if let Some(alias) = alias {
                let alias = Some(alias.trim()).filter(|a| !a.is_empty());
                tx.execute(
                    "UPDATE trainees SET alias = ?1 WHERE name = ?2",
                    params![alias, name],
                )?;
            }
            let t = tx.query_row(
                &format!("{} WHERE t.name = ?1", Self::TRAINEE),
                params![name],
                Self::trainee_row,
            )?;
            tx.commit()?;
            Ok(t)
        });
        self.boards_changed();
        written
    }

    fn add_instructor(
        &self,
        name: &str,
        password_phc: &str,
        cohorts: &[String],
    ) -> Result<Instructor, StoreError> {
        let mut conn = self.conn.lock().map_err(|_| StoreError::Poisoned)?;
        let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
        let taken: Option<i64> = tx
            .query_row(
                "SELECT id FROM instructors WHERE name = ?1",
                params![name],
                |r| r.get(0),
            )
            .optional()?;
        if taken.is_some() {
            return Err(StoreError::Exists(format!("instructor `{name}`")));
        }
        tx.execute(
            "INSERT INTO instructors (name, password_phc, created_at_s) VALUES (?1, ?2, ?3)",
            params![name, password_phc, now_s()],
        )?;
        let id = tx.last_insert_rowid();
        for cohort in cohorts {
            tx.execute(
                "INSERT INTO instructor_cohorts (instructor_id, cohort) VALUES (?1, ?2) ON CONFLICT DO NOTHING",
                params![id, cohort],
            )?;
        }
        let cohorts = Self::cohorts_of(&tx, id)?;
        tx.commit()?;
        Ok(Instructor {
            id,
            name: name.to_owned(),
            cohorts,
        })
    }

    fn instructors(&self) -> Result<Vec<Instructor>, StoreError> {
        self.with(|c| {
            let people: Vec<(i64, String)> = c
                .prepare("SELECT id, name FROM instructors ORDER BY name")?
                .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect::<Result<_, _>>()?;
            people
                .into_iter()
                .map(|(id, name)| {
                    Ok(Instructor {
                        id,
                        name,
                        cohorts: Self::cohorts_of(c, id)?,
                    })
                })
                .collect()
        })
    }

    fn instructor_credentials(
        &self,
        name: &str,
    ) -> Result<Option<(Instructor, String)>, StoreError> {
        self.with(|c| {
            let Some((id, phc)): Option<(i64, String)> = c
                .prepare_cached("SELECT id, password_phc FROM instructors WHERE name = ?1")?
                .query_row(params![name], |r| Ok((r.get(0)?, r.get(1)?)))
                .optional()?
            else {
                return Ok(None);
            };
            let cohorts = Self::cohorts_of(c, id)?;
            Ok(Some((
                Instructor {
                    id,
                    name: name.to_owned(),
                    cohorts,
                },
                phc,
            )))
        })
    }

    fn put_token(
        &self,
        sha256: &[u8],
        who: PrincipalId,
        expires_at_s: f64,
    ) -> Result<(), StoreError> {
        let (instructor, trainee) = match who {
            PrincipalId::Instructor(i) => (Some(i), None),
            PrincipalId::Trainee(t) => (None, Some(t)),
        };
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute(
                "DELETE FROM auth_tokens WHERE expires_at_s < ?1",
                params![now_s()],
            )?;
            tx.execute(
                "INSERT INTO auth_tokens (token_sha256, instructor_id, trainee_id, expires_at_s) VALUES (?1, ?2, ?3, ?4)",
                params![sha256, instructor, trainee, expires_at_s],
            )?;
            tx.commit()
        })
    }

    fn token_principal(
        &self,
        sha256: &[u8],
        now_s: f64,
    ) -> Result<Option<(Principal, f64)>, StoreError> {
        self.with(|c| {
            let Some((instructor, trainee, expires)): Option<(Option<i64>, Option<i64>, f64)> = c
                .prepare_cached(
                    "SELECT instructor_id, trainee_id, expires_at_s FROM auth_tokens WHERE token_sha256 = ?1 AND expires_at_s > ?2",
                )?
                .query_row(params![sha256, now_s], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
                .optional()?
            else {
                return Ok(None);
            };
            let principal = match (instructor, trainee) {
                (Some(id), _) => c
                    .prepare_cached("SELECT name FROM instructors WHERE id = ?1")?
                    .query_row(params![id], |r| r.get::<_, String>(0))
                    .optional()?
                    .map(|name| {
                        Ok::<_, rusqlite::Error>(Principal::Instructor(Instructor {
                            id,
                            name,
                            cohorts: Self::cohorts_of(c, id)?,
                        }))
                    })
                    .transpose()?,
                (None, Some(id)) => c
                    .prepare_cached(&format!("{} WHERE t.id = ?1", Self::TRAINEE))?
                    .query_row(params![id], Self::trainee_row)
                    .optional()?
                    .map(Principal::Trainee),
                (None, None) => None,
            };
            Ok(principal.map(|p| (p, expires)))
        })
    }

    fn revoke_token(&self, sha256: &[u8]) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "DELETE FROM auth_tokens WHERE token_sha256 = ?1",
                params![sha256],
            )?;
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> proto::PatientView {
        proto::PatientView {
            patient: proto::PatientSpec {
                weight_kg: 70.0,
                height_m: 1.7,
                age_years: 30.0,
            },
            scale_factor: 1.188,
            bmi: 24.2,
            layers: vec![],
            dse_mm: 49.9,
        }
    }

    fn event(kind: proto::EventKind, t: u64) -> proto::Event {
        proto::Event {
            kind,
            time: proto::Time::from_ns(t),
            depth_mm: 49.9,
            layer: Some("epidural_space".into()),
            detail: "x".into(),
        }
    }

    #[test]
    fn a_session_round_trips_and_a_dead_servers_session_is_recovered() {
        let dir = std::env::temp_dir().join(format!("tuohy-store-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("tuohy.db");
        let store = SqliteStore::open(&db).unwrap();
        assert!(store.interrupt_running().unwrap().is_empty());
        let a = store
            .begin_session(
                "resident-07",
                "needle_insertion",
                &view(),
                &proto::SessionOptions::default(),
                "session-1.mcap",
            )
            .unwrap();
        store
            .end_session(
                a,
                proto::Outcome::Ended,
                &[
                    event(proto::EventKind::Contact, 1_000_000_000),
                    event(proto::EventKind::LossOfResistance, 9_000_000_000),
                ],
                None,
                0,
            )
            .unwrap();
        let b = store
            .begin_session(
                "resident-07",
                "needle_insertion",
                &view(),
                &proto::SessionOptions::default(),
                "session-2.mcap",
            )
            .unwrap();
        drop(store); // the server dies with session b running
        let store = SqliteStore::open(&db).unwrap();
        let recovered = store.interrupt_running().unwrap();
        assert_eq!(
            recovered.len(),
            1,
            "migrations ran once; the running session is recovered"
        );
        let list = store.list_sessions(10).unwrap();
        assert_eq!(
            list.iter()
                .map(|s| (s.id, s.outcome.as_str()))
                .collect::<Vec<_>>(),
            [(b, "interrupted"), (a, "ended")]
        );
        let detail = store.session(a).unwrap().unwrap();
        assert_eq!(detail.session.trainee, "resident-07");
        assert_eq!(detail.session.patient["dse_mm"], 49.9);
        assert_eq!(
            detail.events.iter().map(|e| e.kind).collect::<Vec<_>>(),
            [
                proto::EventKind::Contact,
                proto::EventKind::LossOfResistance
            ]
        );
        assert!((detail.events[1].time.as_secs_f64() - 9.0).abs() < 1e-6);
        assert!(store.session(999).unwrap().is_none());
        // A trainee's name with SQL in it is only a name.
        let evil = "x'); DROP TABLE sessions; --";
        let c = store
            .begin_session(
                evil,
                "needle_insertion",
                &view(),
                &proto::SessionOptions::default(),
                "s.mcap",
            )
            .unwrap();
        assert_eq!(store.session(c).unwrap().unwrap().session.trainee, evil);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_database_of_before_issue_8_is_migrated_with_its_levels_and_bests() {
        let dir = std::env::temp_dir().join(format!("tuohy-migrate-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("tuohy.db");
        {
            let c = Connection::open(&db).unwrap();
            c.execute_batch("CREATE TABLE schema_version (version INTEGER NOT NULL)")
                .unwrap();
            for (i, sql) in MIGRATIONS[..4].iter().enumerate() {
                c.execute_batch(sql).unwrap();
                c.execute(
                    "INSERT INTO schema_version (version) VALUES (?1)",
                    params![i as i64 + 1],
                )
                .unwrap();
            }
            c.execute(
                "INSERT INTO trainees (id, name, created_at_s) VALUES (1, 'ana', 0)",
                [],
            )
            .unwrap();
            let none = r#"{"aids":{"depth":false,"layers_visible":false,"angles":false,"force_readout":false},"false_lor":false}"#;
            let some = r#"{"aids":{"depth":true,"layers_visible":true,"angles":false,"force_readout":true},"false_lor":false}"#;
            let all = r#"{"aids":{"depth":true,"layers_visible":true,"angles":true,"force_readout":true},"false_lor":false}"#;
            for (id, options, score, at) in [
                (1, none, 700, 10.0),
                (2, some, 400, 20.0),
                (3, all, 300, 30.0),
                (4, all, 500, 40.0),
                (5, "null", 100, 50.0),
            ] {
                c.execute(
                    "INSERT INTO sessions (id, trainee_id, mode, patient_json, options_json, started_at_s, outcome, score, recording) \
                     VALUES (?1, 1, 'needle_insertion', 'null', ?2, ?3, 'ended', ?4, 'r.mcap')",
                    params![id, options, at, score],
                )
                .unwrap();
            }
        }
        let store = SqliteStore::open(&db).unwrap();
        let level = |id: i64| store.session(id).unwrap().unwrap().difficulty;
        assert_eq!(
            [level(1), level(2), level(3), level(5)],
            ["unaided", "reduced", "guided", "guided"]
        );
        let board = |difficulty: &str| {
            store
                .board(&BoardQuery {
                    mode: "needle_insertion".into(),
                    difficulty: difficulty.into(),
                    cohort: DEFAULT_COHORT.into(),
                    period: Period::All,
                    limit: 10,
                    me: Some(1),
                })
                .unwrap()
        };
        let guided = board("guided");
        assert_eq!(guided.entries, 1);
        let row = &guided.top[0];
        assert_eq!(
            (row.best_score, row.attempts, row.best_session_id),
            (500, 3, 4)
        );
        assert_eq!(guided.me.as_ref().unwrap().personal_best_at_s, 40.0);
        assert_eq!(board("unaided").top[0].best_score, 700);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_board_keeps_each_trainees_best_per_mode_ties_by_name() {
        let dir = std::env::temp_dir().join(format!("tuohy-board-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
        let s = |trainee: &str, mode: &str, score: i64| FinishedSession {
            trainee: trainee.into(),
            mode: mode.into(),
            started_at_s: 1.7e9,
            duration_s: 60.0,
            score,
            recording: "r.mcap".into(),
            ..FinishedSession::default()
        };
        store
            .import_finished(&[
                s("ana", "needle_insertion", 700),
                s("ana", "needle_insertion", 0), // a dural puncture scores zero
                s("bo", "needle_insertion", 900),
                s("cy", "needle_insertion", 700),
                s("cy", "tutorial", 1500),
            ])
            .unwrap();
        store
            .import_finished(&[s("ana", "needle_insertion", 650)])
            .unwrap();
        let board = store.best_per_trainee("needle_insertion", 10).unwrap();
        let rows: Vec<(&str, i64, i64)> = board
            .iter()
            .map(|r| (r.trainee.as_str(), r.best_score, r.attempts))
            .collect();
        assert_eq!(rows, [("bo", 900, 1), ("ana", 700, 3), ("cy", 700, 1)]);
        assert_eq!(
            store.best_per_trainee("needle_insertion", 1).unwrap().len(),
            1
        );
        assert_eq!(
            store.best_per_trainee("tutorial", 10).unwrap()[0].best_score,
            1500
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
