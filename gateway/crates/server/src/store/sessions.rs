//! Sessions: written as they start and end (or are imported, or recovered after a crash), with
//! their events, challenges, comments and reference marks; listed and read within a scope.

use super::*;
pub use tuohy_protocol::api::{ChallengeRow, Comment, SessionDetail, SessionListed, SessionRow};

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

/// A session's row as [`SqliteStore::SELECT_COLUMNS`] reads it, by column name; the API's
/// [`SessionRow`] is made from it.
struct SessionRecord {
    id: i64,
    trainee: String,
    mode: String,
    outcome: Named<proto::Outcome>,
    started_at_s: f64,
    ended_at_s: Option<f64>,
    patient_json: String,
    options_json: String,
    recording: String,
    score: Option<i64>,
    attempt_outcome: Option<Named<tuohy_trainer::Outcome>>,
    dropped_samples: Option<i64>,
}

impl SessionRecord {
    fn read(r: &rusqlite::Row<'_>) -> Result<Self, rusqlite::Error> {
        Ok(Self {
            id: r.get("id")?,
            trainee: r.get("trainee")?,
            mode: r.get("mode")?,
            outcome: r.get("outcome")?,
            started_at_s: r.get("started_at_s")?,
            ended_at_s: r.get("ended_at_s")?,
            patient_json: r.get("patient_json")?,
            options_json: r.get("options_json")?,
            recording: r.get("recording")?,
            score: r.get("score")?,
            attempt_outcome: r.get("attempt_outcome")?,
            dropped_samples: r.get("dropped_samples")?,
        })
    }
}

impl From<SessionRecord> for SessionRow {
    fn from(s: SessionRecord) -> Self {
        let json = |s: &str| serde_json::from_str(s).unwrap_or(serde_json::Value::Null);
        Self {
            id: s.id,
            trainee: s.trainee,
            mode: s.mode,
            outcome: s.outcome.name(),
            started_at_s: s.started_at_s,
            ended_at_s: s.ended_at_s,
            patient: json(&s.patient_json),
            options: json(&s.options_json),
            recording: s.recording,
            score: s.score,
            attempt_outcome: s.attempt_outcome.as_ref().map(Named::name),
            dropped_samples: s.dropped_samples,
        }
    }
}

impl SqliteStore {
    fn insert_events(
        tx: &rusqlite::Transaction<'_>,
        id: i64,
        events: &[proto::Event],
    ) -> Result<(), rusqlite::Error> {
        let mut insert = tx.prepare(
            "INSERT INTO events (session_id, t_s, kind, depth_mm, layer, detail) \
                VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        )?;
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
        SessionRecord::read(r).map(SessionRow::from)
    }

    /// The columns [`SessionRecord`] reads.
    const SELECT_COLUMNS: &'static str = "\
        SELECT s.id, t.name AS trainee, s.mode, s.outcome, s.started_at_s, s.ended_at_s, \
        s.patient_json, s.options_json, s.recording, s.score, s.attempt_outcome, \
        s.dropped_samples";

    /// [`Self::SELECT_COLUMNS`] from a session and its trainee.
    const SELECT: &'static str = "\
        SELECT s.id, t.name AS trainee, s.mode, s.outcome, s.started_at_s, s.ended_at_s, \
        s.patient_json, s.options_json, s.recording, s.score, s.attempt_outcome, \
        s.dropped_samples FROM sessions s JOIN trainees t ON t.id = s.trainee_id";

    /// Marks every session still `running` as `interrupted`: for the station's server at its
    /// start, when a running session can only be one whose server died (never for a tool that
    /// opens the store beside a live server). Returns them (id and recording file), whose
    /// recordings the caller repairs and whose events it adds with
    /// [`SessionStore::recover_session`].
    pub(super) fn interrupt_running(&self) -> Result<Vec<(i64, String)>, StoreError> {
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let running = {
                let mut q =
                    tx.prepare("SELECT id, recording FROM sessions WHERE outcome = 'running'")?;
                let rows = q.query_map([], |r| Ok((r.get("id")?, r.get("recording")?)))?;
                rows.collect::<Result<Vec<(i64, String)>, _>>()?
            };
            tx.execute(
                "UPDATE sessions SET outcome = 'interrupted' WHERE outcome = 'running'",
                [],
            )?;
            for (id, _) in &running {
                Self::queue_for_hub(&tx, *id)?;
            }
            tx.commit()?;
            Ok(running)
        })
    }

    /// Writes a starting session (outcome `running`) and returns its id.
    pub(super) fn begin_session(
        &self,
        trainee: &str,
        mode: &str,
        patient: &proto::PatientView,
        options: &proto::SessionOptions,
        recording: &str,
    ) -> Result<i64, StoreError> {
        let difficulty = if options.practice {
            PRACTICE
        } else {
            tuohy_trainer::Difficulty {
                aids: options.aids,
                false_lor: options.false_lor,
                ..tuohy_trainer::Difficulty::default()
            }
            .level()
        };
        let patient = serde_json::to_string(patient).unwrap_or_default();
        let options = serde_json::to_string(options).unwrap_or_default();
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute(
                "INSERT INTO trainees (name, created_at_s) VALUES (?1, ?2) \
                    ON CONFLICT(name) DO NOTHING",
                params![trainee, now_s()],
            )?;
            let trainee_id: i64 = tx.query_row(
                "SELECT id FROM trainees WHERE name = ?1",
                params![trainee],
                |r| r.get(0),
            )?;
            tx.execute(
                "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, \
                    started_at_s, outcome, recording, difficulty, uuid) VALUES (?1, ?2, ?3, ?4, \
                    ?5, 'running', ?6, ?7, ?8)",
                params![
                    trainee_id,
                    mode,
                    patient,
                    options,
                    now_s(),
                    recording,
                    difficulty,
                    uuid::Uuid::now_v7().to_string()
                ],
            )?;
            let id = tx.last_insert_rowid();
            tx.commit()?;
            Ok(id)
        })
    }

    /// Completes a session: its outcome, its end, its events, and the trainer's summary of the
    /// attempt (score, metrics, challenges) when it has one. An ended session's score goes on
    /// the board; an interrupted one's does not.
    pub(super) fn end_session(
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
            tx.execute(
                "UPDATE sessions SET outcome = ?1, ended_at_s = ?2, dropped_samples = ?3 \
                    WHERE id = ?4",
                params![Named(outcome), now_s(), dropped, id],
            )?;
            Self::queue_for_hub(&tx, id)?;
            Self::insert_events(&tx, id, events)?;
            if let Some(s) = summary {
                let json = serde_json::to_string(s).unwrap_or_default();
                tx.execute(
                    "UPDATE sessions SET score = ?1, metrics_json = ?2, attempt_outcome = ?3 \
                        WHERE id = ?4",
                    params![s.score, json, Named(s.outcome), id],
                )?;
                let mut insert = tx.prepare(
                    "INSERT INTO challenges (session_id, challenge, name, step, points, \
                        status, detail) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                )?;
                for (status, list) in [
                    ("completed", &s.completed),
                    ("failed", &s.failed),
                    ("missed", &s.missed),
                ] {
                    for ch in list {
                        insert.execute(params![
                            id,
                            ch.id,
                            ch.name,
                            Named(ch.step),
                            ch.points,
                            status,
                            ch.reason
                        ])?;
                    }
                }
                let (trainee, mode, difficulty, started): (i64, String, String, f64) = tx
                    .query_row(
                        "SELECT trainee_id, mode, difficulty, started_at_s FROM sessions \
                            WHERE id = ?1",
                        params![id],
                        |r| {
                            Ok((
                                r.get("trainee_id")?,
                                r.get("mode")?,
                                r.get("difficulty")?,
                                r.get("started_at_s")?,
                            ))
                        },
                    )?;
                if outcome == proto::Outcome::Ended && difficulty != PRACTICE {
                    tx.execute(
                        UPSERT_BOARD_BEST,
                        params![trainee, mode, difficulty, s.score, started, id],
                    )?;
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

    /// Completes a session recovered after a crash from its recording: the events it holds, and
    /// its end `duration_s` after its start. Its outcome stays `interrupted`.
    pub(super) fn recover_session(
        &self,
        id: i64,
        duration_s: f64,
        events: &[proto::Event],
    ) -> Result<(), StoreError> {
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            tx.execute(
                "UPDATE sessions SET ended_at_s = started_at_s + ?1 WHERE id = ?2 \
                    AND outcome = 'interrupted'",
                params![duration_s, id],
            )?;
            tx.execute("DELETE FROM events WHERE session_id = ?1", params![id])?;
            Self::insert_events(&tx, id, events)?;
            tx.commit()
        })
    }

    /// Writes finished sessions (outcome `ended`) in one transaction.
    pub(super) fn import_finished(&self, sessions: &[FinishedSession]) -> Result<(), StoreError> {
        let written = self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            {
                let mut trainee = tx.prepare_cached(
                    "INSERT INTO trainees (name, created_at_s, cohort) VALUES (?1, ?2, ?3) \
                        ON CONFLICT(name) DO NOTHING",
                )?;
                let mut id_of = tx.prepare_cached("SELECT id FROM trainees WHERE name = ?1")?;
                let mut insert = tx.prepare_cached(
                    "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, \
                        started_at_s, ended_at_s, outcome, score, recording, difficulty, \
                        attempt_outcome, uuid) VALUES (?1, ?2, 'null', 'null', ?3, ?4, ?5, ?6, ?7, \
                        ?8, ?9, ?10)",
                )?;
                let mut board_best = tx.prepare_cached(UPSERT_BOARD_BEST)?;
                let mut totals: std::collections::HashMap<i64, i64> =
                    std::collections::HashMap::new();
                for s in sessions {
                    trainee.execute(params![s.trainee, s.started_at_s, s.cohort])?;
                    let id: i64 = id_of.query_row(params![s.trainee], |r| r.get(0))?;
                    let (outcome, score) = if s.interrupted {
                        (proto::Outcome::Interrupted, None)
                    } else {
                        (proto::Outcome::Ended, Some(s.score))
                    };
                    insert.execute(params![
                        id,
                        s.mode,
                        s.started_at_s,
                        s.started_at_s + s.duration_s,
                        Named(outcome),
                        score,
                        s.recording,
                        s.difficulty,
                        s.attempt_outcome,
                        uuid::Uuid::now_v7().to_string()
                    ])?;
                    let session = tx.last_insert_rowid();
                    if let Some(score) = score {
                        board_best.execute(params![
                            id,
                            s.mode,
                            s.difficulty,
                            score,
                            s.started_at_s,
                            session
                        ])?;
                        *totals.entry(id).or_default() += score.max(0);
                    }
                }
                // Imported sessions carry no summaries: they add to the total, and the title and
                // badges stay those of the summaries the trainee has.
                for (id, add) in totals {
                    let before: Option<i64> = tx
                        .query_row(
                            "SELECT total_score FROM trainee_status WHERE trainee_id = ?1",
                            params![id],
                            |r| r.get(0),
                        )
                        .optional()?;
                    let mut status = tuohy_trainer::status(&Self::summaries_by_id(&tx, id)?);
                    status.total_score = before.unwrap_or(0) + add;
                    Self::write_status(&tx, id, &status)?;
                }
            }
            tx.commit()
        });
        self.boards_changed();
        written
    }

    /// The most recent sessions first, at most `limit`.
    pub(super) fn list_sessions(&self, limit: u32) -> Result<Vec<SessionRow>, StoreError> {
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
    pub(super) fn session(&self, id: i64) -> Result<Option<SessionDetail>, StoreError> {
        self.with(|c| {
            let Some(session) = c
                .query_row(
                    &format!("{} WHERE s.id = ?1", Self::SELECT),
                    params![id],
                    Self::row,
                )
                .optional()?
            else {
                return Ok(None);
            };
            let mut q = c.prepare(
                "SELECT t_s, kind, depth_mm, layer, detail FROM events \
                    WHERE session_id = ?1 ORDER BY t_s, id",
            )?;
            let events = q
                .query_map(params![id], |r| {
                    let kind: String = r.get("kind")?;
                    Ok(proto::Event {
                        time: proto::Time::from_ns((r.get::<_, f64>("t_s")? * 1e9) as u64),
                        kind: serde_json::from_value(serde_json::Value::String(kind))
                            .unwrap_or(proto::EventKind::Contact),
                        depth_mm: r.get("depth_mm")?,
                        layer: r.get("layer")?,
                        detail: r.get("detail")?,
                    })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            let mut q = c.prepare(
                "SELECT challenge, name, step, points, status, detail FROM challenges \
                    WHERE session_id = ?1 ORDER BY id",
            )?;
            let challenges = q
                .query_map(params![id], |r| {
                    Ok(ChallengeRow {
                        challenge: r.get("challenge")?,
                        name: r.get("name")?,
                        step: r.get("step")?,
                        points: r.get("points")?,
                        status: r.get("status")?,
                        detail: r.get("detail")?,
                    })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            let summary: Option<String> = c.query_row(
                "SELECT metrics_json FROM sessions WHERE id = ?1",
                params![id],
                |r| r.get(0),
            )?;
            let summary = summary.and_then(|j| serde_json::from_str(&j).ok());
            let (reference, difficulty): (bool, String) = c.query_row(
                "SELECT reference, difficulty FROM sessions WHERE id = ?1",
                params![id],
                |r| Ok((r.get("reference")?, r.get("difficulty")?)),
            )?;
            let mut q = c.prepare_cached(
                "SELECT c.id, i.name, c.text, c.at_s FROM comments c JOIN instructors i \
                    ON i.id = c.instructor_id WHERE c.session_id = ?1 ORDER BY c.at_s, c.id",
            )?;
            let comments = q
                .query_map(params![id], |r| {
                    Ok(Comment {
                        id: r.get("id")?,
                        instructor: r.get("name")?,
                        text: r.get("text")?,
                        at_s: r.get("at_s")?,
                    })
                })?
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Some(SessionDetail {
                session,
                events,
                challenges,
                summary,
                comments,
                reference,
                difficulty,
            }))
        })
    }

    pub(super) fn find_sessions(
        &self,
        filter: &SessionFilter,
        scope: &Scope,
    ) -> Result<Vec<SessionListed>, StoreError> {
        let mut wanted = Conditions::default();
        // A trainee lists their own sessions; the references of their cohort when asking for
        // references.
        let reach = if filter.reference_only {
            Reach::Cohort
        } else {
            Reach::Own
        };
        wanted.scope(scope, reach);
        if filter.reference_only {
            wanted.push("s.reference = 1", vec![]);
        }
        if let Some(t) = filter.trainee {
            wanted.push("s.trainee_id = ?", vec![t.into()]);
        }
        if let Some(m) = &filter.mode {
            wanted.push("s.mode = ?", vec![m.clone().into()]);
        }
        if let Some(o) = &filter.outcome {
            // A session's outcome by its own name; anything else is an attempt's.
            let sql = if Named::<proto::Outcome>::parse(o).is_ok() {
                "s.outcome = ?"
            } else {
                "s.attempt_outcome = ?"
            };
            wanted.push(sql, vec![o.clone().into()]);
        }
        if let Some(f) = filter.from_s {
            wanted.push("s.started_at_s >= ?", vec![f.into()]);
        }
        if let Some(t) = filter.to_s {
            wanted.push("s.started_at_s < ?", vec![t.into()]);
        }
        if let Some(b) = filter.before {
            wanted.push(
                "(s.started_at_s, s.id) < (SELECT started_at_s, id FROM sessions WHERE id = ?)",
                vec![b.into()],
            );
        }
        wanted.args.push(i64::from(filter.limit).into());
        let limit = format!("LIMIT ?{}", wanted.args.len());
        let sql = format!(
            "{}, s.trainee_id, COALESCE(t.alias, t.name) AS display, s.difficulty, \
                s.reference, (SELECT COUNT(*) FROM comments c WHERE c.session_id = s.id) \
                AS comments \
                FROM sessions s JOIN trainees t ON t.id = s.trainee_id WHERE {} \
                ORDER BY s.started_at_s DESC, s.id DESC {}",
            Self::SELECT_COLUMNS,
            wanted.sql(),
            limit,
        );
        self.with(|c| {
            let mut q = c.prepare_cached(&sql)?;
            let rows = q.query_map(rusqlite::params_from_iter(&wanted.args), |r| {
                Ok(SessionListed {
                    session: Self::row(r)?,
                    trainee_id: r.get("trainee_id")?,
                    display: r.get("display")?,
                    difficulty: r.get("difficulty")?,
                    reference: r.get("reference")?,
                    comments: r.get("comments")?,
                })
            })?;
            rows.collect()
        })
    }

    pub(super) fn session_visible(&self, id: i64, scope: &Scope) -> Result<bool, StoreError> {
        self.with(|c| {
            let mut wanted = Conditions::default();
            wanted.push("s.id = ?", vec![id.into()]);
            wanted.scope(scope, Reach::OwnAndCohortReferences);
            let found = c
                .prepare_cached(&format!(
                    "SELECT 1 FROM sessions s JOIN trainees t ON t.id = s.trainee_id WHERE {}",
                    wanted.sql()
                ))?
                .query_row(rusqlite::params_from_iter(&wanted.args), |_| Ok(()))
                .optional()?;
            Ok(found.is_some())
        })
    }

    pub(super) fn add_comment(
        &self,
        session_id: i64,
        instructor_id: i64,
        text: &str,
    ) -> Result<Comment, StoreError> {
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let at_s = now_s();
            tx.execute(
                "INSERT INTO comments (session_id, instructor_id, text, at_s) VALUES (?1, \
                    ?2, ?3, ?4)",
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

    pub(super) fn set_reference(&self, session_id: i64, reference: bool) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE sessions SET reference = ?1 WHERE id = ?2",
                params![reference, session_id],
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
    fn outcomes_are_kept_by_their_names_and_a_name_the_enum_lacks_is_an_error() {
        let dir = std::env::temp_dir().join(format!("tuohy-store-named-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
        let id = store
            .begin_session(
                "resident-08",
                "needle_insertion",
                &view(),
                &proto::SessionOptions::default(),
                "s.mcap",
            )
            .unwrap();
        store
            .end_session(id, proto::Outcome::Interrupted, &[], None, 0)
            .unwrap();
        let (outcome, named): (String, Named<proto::Outcome>) = store
            .with(|c| {
                c.query_row(
                    "SELECT outcome, outcome FROM sessions WHERE id = ?1",
                    params![id],
                    |r| Ok((r.get(0)?, r.get(1)?)),
                )
            })
            .unwrap();
        assert_eq!(
            (outcome.as_str(), named),
            ("interrupted", Named(proto::Outcome::Interrupted))
        );
        // The attempt's outcome has no CHECK of its own: a name the trainer does not have is
        // refused when the row is read, not passed on to the API.
        store
            .with(|c| {
                c.execute(
                    "UPDATE sessions SET attempt_outcome = 'exploded' WHERE id = ?1",
                    params![id],
                )
            })
            .unwrap();
        let err = store.session(id).unwrap_err().to_string();
        assert!(err.contains("exploded"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
