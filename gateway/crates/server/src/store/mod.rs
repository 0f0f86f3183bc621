//! The session store: SQLite in the data directory (WAL, foreign keys, a busy timeout, writes in
//! `BEGIN IMMEDIATE` transactions, migrations applied on open, bound parameters only).
//!
//! The rest of the server sees only [`SessionStore`]'s methods, never SQL or the connection, so a
//! PostgreSQL backend can take its place for sites that outgrow one station. A session's row is
//! written when it starts (as `running`) and completed when it ends; a row still `running` when
//! the store opens belongs to a server that died, and is marked `interrupted` with its data.

mod boards;
mod exports;
mod migrations;
mod outbox;
mod people;
mod ratings;
mod roster;
mod sessions;
mod tokens;

pub use boards::{Board, BoardEntry, BoardMe, BoardQuery, BoardRow, Period, week_start_s};
pub use exports::ExportSession;
pub use outbox::{OutboxCounts, OutboxItem};
pub use people::{Attempt, AttemptMetrics, Instructor, Principal, Scope, Trainee, TraineeListed};
pub use ratings::{ChecklistMark, Rating, RatingMarks};
pub use sessions::{
    ChallengeRow, Comment, FinishedSession, SessionDetail, SessionFilter, SessionListed, SessionRow,
};
pub use tokens::PrincipalId;

/// The level a practice attempt is stored at: no board (they are by `guided`, `reduced` and
/// `unaided`), no title and no learning curve counts it; the trainee's attempts list it.
pub const PRACTICE: &str = "practice";

use boards::{BoardCache, UPSERT_BOARD_BEST};
use migrations::MIGRATIONS;
use people::{Conditions, Reach};

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use tuohy_protocol as proto;

/// A serde enum kept in a column by its name (`ended`, `dural_puncture`): written and read
/// through its serde names, so the database and the wire spell it alike, and a row naming what
/// the enum does not have is an error rather than a string passed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Named<T>(pub T);

impl<T: Serialize> Named<T> {
    /// Its serde name; an error for a value that serializes as anything but a string.
    fn try_name(&self) -> Result<String, Box<dyn std::error::Error + Send + Sync>> {
        match serde_json::to_value(&self.0)? {
            serde_json::Value::String(name) => Ok(name),
            other => Err(format!("{other} is not a name").into()),
        }
    }

    /// Its name, as the API's string fields carry it.
    fn name(&self) -> String {
        self.try_name().unwrap_or_default()
    }
}

impl<T: serde::de::DeserializeOwned> Named<T> {
    /// The value a name names, if the enum has it.
    pub(crate) fn parse(name: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_value(serde_json::Value::String(name.to_owned())).map(Named)
    }
}

impl<T: Serialize> rusqlite::ToSql for Named<T> {
    fn to_sql(&self) -> rusqlite::Result<rusqlite::types::ToSqlOutput<'_>> {
        self.try_name()
            .map(Into::into)
            .map_err(rusqlite::Error::ToSqlConversionFailure)
    }
}

impl<T: serde::de::DeserializeOwned> rusqlite::types::FromSql for Named<T> {
    fn column_result(value: rusqlite::types::ValueRef<'_>) -> rusqlite::types::FromSqlResult<Self> {
        Self::parse(value.as_str()?).map_err(|e| rusqlite::types::FromSqlError::Other(Box::new(e)))
    }
}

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
    /// What was asked for is not there (the sentence says what).
    #[error("{0}")]
    NotFound(String),
    /// A rule of the store refuses the change (the sentence says which).
    #[error("{0}")]
    Refused(String),
    /// A value the store does not take (the sentence says which and why).
    #[error("{0}")]
    Invalid(String),
}

/// The session store on SQLite.
pub struct SqliteStore {
    conn: Mutex<Connection>,
    /// Ranked boards already computed, until a write changes one.
    boards: Mutex<BoardCache>,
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
    /// The study export's sessions: those of `cohort` that are over (ended or interrupted)
    /// and started in `[from_s, to_s)`, either bound optional, oldest first.
    fn export_sessions(
        &self,
        cohort: &str,
        from_s: Option<f64>,
        to_s: Option<f64>,
    ) -> Result<Vec<ExportSession>, StoreError>;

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
    /// Saves an instructor's rating of a session, replacing theirs if they rated it before (it
    /// keeps its first save's time); the rating as stored, and whether it is new.
    fn put_rating(
        &self,
        session_id: i64,
        instructor_id: i64,
        marks: &RatingMarks,
    ) -> Result<(Rating, bool), StoreError>;
    /// A session's ratings, first saved first.
    fn ratings_of(&self, session_id: i64) -> Result<Vec<Rating>, StoreError>;
    /// The ratings of many sessions (the exports, a trainee's page), by session, each
    /// session's first saved first; a session without ratings has no entry.
    fn ratings_of_sessions(
        &self,
        session_ids: &[i64],
    ) -> Result<BTreeMap<i64, Vec<Rating>>, StoreError>;
    /// The ratings of the sessions of a cohort's trainees, by session, each session's first
    /// saved first (for the agreement of its instructors).
    fn cohort_ratings(&self, cohort: &str) -> Result<BTreeMap<i64, Vec<Rating>>, StoreError>;
    /// The trainee signing in at the station: created if new (cohort `unassigned` unless
    /// given); a given cohort or alias replaces theirs (an empty alias removes it).
    fn sign_in_trainee(
        &self,
        name: &str,
        cohort: Option<&str>,
        alias: Option<&str>,
    ) -> Result<Trainee, StoreError>;
    /// A new cohort of the roster, created by the instructor named `by`, who reviews it from now
    /// on: their cohorts after it; [`StoreError::Exists`] if the name is taken.
    fn create_cohort(&self, name: &str, by: &str) -> Result<Vec<String>, StoreError>;
    /// Every cohort of the roster, by name.
    fn roster_cohorts(&self) -> Result<Vec<String>, StoreError>;
    /// Places a trainee in a cohort, as the instructor named `by` (who must review both the
    /// trainee's cohort, unless it is `unassigned`, and the new one), logged; `None` if the
    /// trainee is in it already.
    fn place_trainee(
        &self,
        trainee_id: i64,
        cohort: &str,
        by: &str,
    ) -> Result<Option<proto::api::CohortChange>, StoreError>;
    /// Every change of a trainee's cohort, oldest first.
    fn cohort_changes(&self, trainee_id: i64) -> Result<Vec<proto::api::CohortChange>, StoreError>;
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

    // ---- The hub's outbox (`docs/hub.md`). ----
    /// Seals session `session_id`'s outbox row with its closed recording's SHA-256 (hex) and
    /// size: from now on it can be sent.
    fn seal_outbox(&self, session_id: i64, sha256_hex: &str, size: u64) -> Result<(), StoreError>;
    /// The outbox rows of sessions that are over whose recordings are not sealed (id and
    /// recording file).
    fn unsealed_outbox(&self) -> Result<Vec<(i64, String)>, StoreError>;
    /// The sealed row due first at `now_s`, if one is due.
    fn next_outbox(&self, now_s: f64) -> Result<Option<OutboxItem>, StoreError>;
    /// When the next sealed row is due, if any waits.
    fn next_outbox_at(&self) -> Result<Option<f64>, StoreError>;
    /// The hub has confirmed session `session_id` and its recording.
    fn outbox_done(&self, session_id: i64, hub_received_at_s: f64) -> Result<(), StoreError>;
    /// Sending session `session_id` failed (`error` says how): tried again at `retry_at_s`.
    fn outbox_failed(
        &self,
        session_id: i64,
        error: &str,
        retry_at_s: f64,
    ) -> Result<(), StoreError>;
    /// How the outbox stands.
    fn outbox_counts(&self) -> Result<OutboxCounts, StoreError>;
    /// Session `session_id` as the hub's live relay names it, while it runs.
    fn live_attempt(
        &self,
        session_id: i64,
    ) -> Result<Option<tuohy_protocol::hub::LiveAttemptInfo>, StoreError>;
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
        let refreshed = Self::refresh_stale_status(&tx)?;
        if refreshed > 0 {
            tracing::info!(
                trainees = refreshed,
                "standing recomputed under the current rules"
            );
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
}

impl SessionStore for SqliteStore {
    fn seal_outbox(&self, session_id: i64, sha256_hex: &str, size: u64) -> Result<(), StoreError> {
        SqliteStore::seal_outbox(self, session_id, sha256_hex, size)
    }
    fn unsealed_outbox(&self) -> Result<Vec<(i64, String)>, StoreError> {
        SqliteStore::unsealed_outbox(self)
    }
    fn next_outbox(&self, now_s: f64) -> Result<Option<OutboxItem>, StoreError> {
        SqliteStore::next_outbox(self, now_s)
    }
    fn next_outbox_at(&self) -> Result<Option<f64>, StoreError> {
        SqliteStore::next_outbox_at(self)
    }
    fn outbox_done(&self, session_id: i64, hub_received_at_s: f64) -> Result<(), StoreError> {
        SqliteStore::outbox_done(self, session_id, hub_received_at_s)
    }
    fn outbox_failed(
        &self,
        session_id: i64,
        error: &str,
        retry_at_s: f64,
    ) -> Result<(), StoreError> {
        SqliteStore::outbox_failed(self, session_id, error, retry_at_s)
    }
    fn outbox_counts(&self) -> Result<OutboxCounts, StoreError> {
        SqliteStore::outbox_counts(self)
    }
    fn live_attempt(
        &self,
        session_id: i64,
    ) -> Result<Option<tuohy_protocol::hub::LiveAttemptInfo>, StoreError> {
        SqliteStore::live_attempt(self, session_id)
    }
    fn interrupt_running(&self) -> Result<Vec<(i64, String)>, StoreError> {
        SqliteStore::interrupt_running(self)
    }
    fn begin_session(
        &self,
        trainee: &str,
        mode: &str,
        patient: &proto::PatientView,
        options: &proto::SessionOptions,
        recording: &str,
    ) -> Result<i64, StoreError> {
        SqliteStore::begin_session(self, trainee, mode, patient, options, recording)
    }
    fn end_session(
        &self,
        id: i64,
        outcome: proto::Outcome,
        events: &[proto::Event],
        summary: Option<&tuohy_trainer::Summary>,
        dropped_samples: u64,
    ) -> Result<(), StoreError> {
        SqliteStore::end_session(self, id, outcome, events, summary, dropped_samples)
    }
    fn summaries_of(&self, trainee: &str) -> Result<Vec<tuohy_trainer::Summary>, StoreError> {
        SqliteStore::summaries_of(self, trainee)
    }
    fn recover_session(
        &self,
        id: i64,
        duration_s: f64,
        events: &[proto::Event],
    ) -> Result<(), StoreError> {
        SqliteStore::recover_session(self, id, duration_s, events)
    }
    fn best_per_trainee(&self, mode: &str, limit: u32) -> Result<Vec<BoardRow>, StoreError> {
        SqliteStore::best_per_trainee(self, mode, limit)
    }
    fn import_finished(&self, sessions: &[FinishedSession]) -> Result<(), StoreError> {
        SqliteStore::import_finished(self, sessions)
    }
    fn list_sessions(&self, limit: u32) -> Result<Vec<SessionRow>, StoreError> {
        SqliteStore::list_sessions(self, limit)
    }
    fn session(&self, id: i64) -> Result<Option<SessionDetail>, StoreError> {
        SqliteStore::session(self, id)
    }
    fn export_sessions(
        &self,
        cohort: &str,
        from_s: Option<f64>,
        to_s: Option<f64>,
    ) -> Result<Vec<ExportSession>, StoreError> {
        SqliteStore::export_sessions(self, cohort, from_s, to_s)
    }
    fn board(&self, q: &BoardQuery) -> Result<Board, StoreError> {
        SqliteStore::board(self, q)
    }
    fn trainee(&self, id: i64) -> Result<Option<Trainee>, StoreError> {
        SqliteStore::trainee(self, id)
    }
    fn all_trainees(&self) -> Result<Vec<Trainee>, StoreError> {
        SqliteStore::all_trainees(self)
    }
    fn trainees(
        &self,
        scope: &Scope,
        cohort: Option<&str>,
    ) -> Result<Vec<TraineeListed>, StoreError> {
        SqliteStore::trainees(self, scope, cohort)
    }
    fn attempts_of(&self, trainee_id: i64) -> Result<Vec<Attempt>, StoreError> {
        SqliteStore::attempts_of(self, trainee_id)
    }
    fn status_of(&self, trainee_id: i64) -> Result<tuohy_trainer::Status, StoreError> {
        SqliteStore::status_of(self, trainee_id)
    }
    fn find_sessions(
        &self,
        filter: &SessionFilter,
        scope: &Scope,
    ) -> Result<Vec<SessionListed>, StoreError> {
        SqliteStore::find_sessions(self, filter, scope)
    }
    fn session_visible(&self, id: i64, scope: &Scope) -> Result<bool, StoreError> {
        SqliteStore::session_visible(self, id, scope)
    }
    fn add_comment(
        &self,
        session_id: i64,
        instructor_id: i64,
        text: &str,
    ) -> Result<Comment, StoreError> {
        SqliteStore::add_comment(self, session_id, instructor_id, text)
    }
    fn set_reference(&self, session_id: i64, reference: bool) -> Result<(), StoreError> {
        SqliteStore::set_reference(self, session_id, reference)
    }
    fn put_rating(
        &self,
        session_id: i64,
        instructor_id: i64,
        marks: &RatingMarks,
    ) -> Result<(Rating, bool), StoreError> {
        SqliteStore::put_rating(self, session_id, instructor_id, marks)
    }
    fn ratings_of(&self, session_id: i64) -> Result<Vec<Rating>, StoreError> {
        SqliteStore::ratings_of(self, session_id)
    }
    fn ratings_of_sessions(
        &self,
        session_ids: &[i64],
    ) -> Result<BTreeMap<i64, Vec<Rating>>, StoreError> {
        SqliteStore::ratings_of_sessions(self, session_ids)
    }
    fn cohort_ratings(&self, cohort: &str) -> Result<BTreeMap<i64, Vec<Rating>>, StoreError> {
        SqliteStore::cohort_ratings(self, cohort)
    }
    fn sign_in_trainee(
        &self,
        name: &str,
        cohort: Option<&str>,
        alias: Option<&str>,
    ) -> Result<Trainee, StoreError> {
        SqliteStore::sign_in_trainee(self, name, cohort, alias)
    }
    fn create_cohort(&self, name: &str, by: &str) -> Result<Vec<String>, StoreError> {
        SqliteStore::create_cohort(self, name, by)
    }
    fn roster_cohorts(&self) -> Result<Vec<String>, StoreError> {
        SqliteStore::roster_cohorts(self)
    }
    fn place_trainee(
        &self,
        trainee_id: i64,
        cohort: &str,
        by: &str,
    ) -> Result<Option<proto::api::CohortChange>, StoreError> {
        SqliteStore::place_trainee(self, trainee_id, cohort, by)
    }
    fn cohort_changes(&self, trainee_id: i64) -> Result<Vec<proto::api::CohortChange>, StoreError> {
        SqliteStore::cohort_changes(self, trainee_id)
    }
    fn add_instructor(
        &self,
        name: &str,
        password_phc: &str,
        cohorts: &[String],
    ) -> Result<Instructor, StoreError> {
        SqliteStore::add_instructor(self, name, password_phc, cohorts)
    }
    fn instructors(&self) -> Result<Vec<Instructor>, StoreError> {
        SqliteStore::instructors(self)
    }
    fn instructor_credentials(
        &self,
        name: &str,
    ) -> Result<Option<(Instructor, String)>, StoreError> {
        SqliteStore::instructor_credentials(self, name)
    }
    fn put_token(
        &self,
        sha256: &[u8],
        who: PrincipalId,
        expires_at_s: f64,
    ) -> Result<(), StoreError> {
        SqliteStore::put_token(self, sha256, who, expires_at_s)
    }
    fn token_principal(
        &self,
        sha256: &[u8],
        now_s: f64,
    ) -> Result<Option<(Principal, f64)>, StoreError> {
        SqliteStore::token_principal(self, sha256, now_s)
    }
    fn revoke_token(&self, sha256: &[u8]) -> Result<(), StoreError> {
        SqliteStore::revoke_token(self, sha256)
    }
}
