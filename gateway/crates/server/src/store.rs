//! The session store: SQLite in the data directory (WAL, foreign keys, a busy timeout, writes in
//! `BEGIN IMMEDIATE` transactions, migrations applied on open, bound parameters only).
//!
//! The rest of the server sees only [`SessionStore`]'s methods, never SQL or the connection, so a
//! PostgreSQL backend can take its place for sites that outgrow one station. A session's row is
//! written when it starts (as `running`) and completed when it ends; a row still `running` when
//! the store opens belongs to a server that died, and is marked `interrupted` with its data.

use std::path::Path;
use std::sync::Mutex;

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
];

/// Keeps `bests` (each trainee's best score per mode, the board) up to date with one more scored
/// session, in the session's own transaction.
const UPSERT_BEST: &str = "INSERT INTO bests (trainee_id, mode, best_score, attempts) VALUES (?1, ?2, ?3, 1) \
    ON CONFLICT (trainee_id, mode) DO UPDATE SET best_score = MAX(best_score, excluded.best_score), attempts = attempts + 1";

/// A store that cannot do what was asked.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database failed.
    #[error("session store: {0}")]
    Db(#[from] rusqlite::Error),
    /// The store's lock was poisoned by a panic.
    #[error("session store: unavailable after a panic")]
    Poisoned,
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

/// A finished session written in one go (imports, and the benchmark's generated store).
#[derive(Debug, Clone, PartialEq)]
pub struct FinishedSession {
    /// Trainee.
    pub trainee: String,
    /// Mode.
    pub mode: String,
    /// Start, wall-clock seconds since 1970.
    pub started_at_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Its score.
    pub score: i64,
    /// Recording file.
    pub recording: String,
}

/// The session store on SQLite.
pub struct SqliteStore {
    conn: Mutex<Connection>,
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
    /// One session with its events, challenges and summary.
    fn session(&self, id: i64) -> Result<Option<SessionDetail>, StoreError>;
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
        let patient = serde_json::to_string(patient).unwrap_or_default();
        let options = serde_json::to_string(options).unwrap_or_default();
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute("INSERT INTO trainees (name, created_at_s) VALUES (?1, ?2) ON CONFLICT(name) DO NOTHING", params![trainee, now_s()])?;
            let trainee_id: i64 = tx.query_row("SELECT id FROM trainees WHERE name = ?1", params![trainee], |r| r.get(0))?;
            tx.execute(
                "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, started_at_s, outcome, recording) VALUES (?1, ?2, ?3, ?4, ?5, 'running', ?6)",
                params![trainee_id, mode, patient, options, now_s(), recording],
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
        self.with(|c| {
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
                if outcome == proto::Outcome::Ended {
                    let (trainee, mode): (i64, String) = tx.query_row("SELECT trainee_id, mode FROM sessions WHERE id = ?1", params![id], |r| Ok((r.get(0)?, r.get(1)?)))?;
                    tx.execute(UPSERT_BEST, params![trainee, mode, s.score])?;
                }
            }
            tx.commit()
        })
    }

    /// A trainee's attempt summaries, oldest first (for titles and badges).
    fn summaries_of(&self, trainee: &str) -> Result<Vec<tuohy_trainer::Summary>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT s.metrics_json FROM sessions s JOIN trainees t ON t.id = s.trainee_id \
                 WHERE t.name = ?1 AND s.metrics_json IS NOT NULL ORDER BY s.started_at_s, s.id",
            )?;
            let rows = q.query_map(params![trainee], |r| r.get::<_, String>(0))?;
            let mut out = Vec::new();
            for json in rows {
                // A row written by an older trainer that no longer decodes is left out.
                if let Ok(s) = serde_json::from_str(&json?) {
                    out.push(s);
                }
            }
            Ok(out)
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
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            {
                let mut trainee = tx.prepare_cached("INSERT INTO trainees (name, created_at_s) VALUES (?1, ?2) ON CONFLICT(name) DO NOTHING")?;
                let mut id_of = tx.prepare_cached("SELECT id FROM trainees WHERE name = ?1")?;
                let mut insert = tx.prepare_cached(
                    "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, started_at_s, ended_at_s, outcome, score, recording) \
                     VALUES (?1, ?2, 'null', 'null', ?3, ?4, 'ended', ?5, ?6)",
                )?;
                let mut best = tx.prepare_cached(UPSERT_BEST)?;
                for s in sessions {
                    trainee.execute(params![s.trainee, s.started_at_s])?;
                    let id: i64 = id_of.query_row(params![s.trainee], |r| r.get(0))?;
                    insert.execute(params![id, s.mode, s.started_at_s, s.started_at_s + s.duration_s, s.score, s.recording])?;
                    best.execute(params![id, s.mode, s.score])?;
                }
            }
            tx.commit()
        })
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
            Ok(Some(SessionDetail { session, events, challenges, summary }))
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
