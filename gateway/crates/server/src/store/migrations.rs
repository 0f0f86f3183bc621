//! The schema: the migrations, in order, each applied once when the store opens (forward only:
//! a migration, once shipped, is never edited; a change is a new one).

/// The migrations, in order; each runs once, recorded in `schema_version`.
pub(super) const MIGRATIONS: &[&str] = &[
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
    WHEN json_extract(options_json, '$.aids.depth') = 0
         AND json_extract(options_json, '$.aids.layers_visible') = 0
         AND json_extract(options_json, '$.aids.angles') = 0
         AND json_extract(options_json, '$.aids.force_readout') = 0 THEN 'unaided'
    WHEN json_extract(options_json, '$.aids.depth') = 1
         AND json_extract(options_json, '$.aids.layers_visible') = 1
         AND json_extract(options_json, '$.aids.angles') = 1
         AND json_extract(options_json, '$.aids.force_readout') = 1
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
INSERT INTO board_bests (trainee_id, mode, difficulty, best_score, best_at_s, best_session_id,
        previous_best, attempts)
    SELECT trainee_id, mode, difficulty, score, started_at_s, id, NULL, n FROM (
        SELECT trainee_id, mode, difficulty, score, started_at_s, id,
            ROW_NUMBER() OVER (PARTITION BY trainee_id, mode, difficulty
                ORDER BY score DESC, started_at_s, id) AS k,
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
    // Issue 14: `bests` (each trainee's best per mode, from before the boards had difficulty
    // levels) goes; `board_bests` holds the same per difficulty, and the per-mode board groups it
    // through a covering index in trainee order (no table lookups, no sort to group).
    r#"
DROP TABLE bests;
CREATE INDEX board_bests_by_mode ON board_bests(mode, trainee_id, best_score, attempts);
"#,
    // Issue 17: rosters. The cohorts instructors keep (every cohort named so far joins it), and a
    // log of every change of a trainee's cohort: who made it and when.
    r#"
CREATE TABLE cohorts (
    name TEXT PRIMARY KEY,
    created_by INTEGER REFERENCES instructors(id),
    created_at_s REAL NOT NULL
);
INSERT OR IGNORE INTO cohorts (name, created_at_s) VALUES ('unassigned', 0);
INSERT OR IGNORE INTO cohorts (name, created_at_s) SELECT DISTINCT cohort, 0 FROM trainees;
INSERT OR IGNORE INTO cohorts (name, created_at_s) SELECT DISTINCT cohort, 0 FROM instructor_cohorts;
CREATE TABLE cohort_changes (
    id INTEGER PRIMARY KEY,
    trainee_id INTEGER NOT NULL REFERENCES trainees(id),
    from_cohort TEXT NOT NULL,
    to_cohort TEXT NOT NULL REFERENCES cohorts(name),
    by_instructor_id INTEGER NOT NULL REFERENCES instructors(id),
    at_s REAL NOT NULL
);
CREATE INDEX cohort_changes_by_trainee ON cohort_changes(trainee_id, at_s);
"#,
    // Issue 17: instructors' ratings of attempts, one per (session, instructor): the mode's
    // checklist as JSON (`[{"item": "reach_skin", "done": true}, ...]`), a global rating 1 to 5
    // and a free comment. Like a comment's, its instructor cannot be deleted from under it (no
    // cascade): a study's ratings are not lost with an instructor's account.
    r#"
CREATE TABLE ratings (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    instructor_id INTEGER NOT NULL REFERENCES instructors(id),
    checklist_json TEXT NOT NULL CHECK (json_valid(checklist_json)
        AND json_type(checklist_json) = 'array'),
    global INTEGER NOT NULL CHECK (global BETWEEN 1 AND 5),
    comment TEXT NOT NULL DEFAULT '',
    created_at_s REAL NOT NULL,
    updated_at_s REAL NOT NULL,
    UNIQUE (session_id, instructor_id)
);
CREATE INDEX ratings_by_session ON ratings(session_id, created_at_s, id);
"#,
    // The hub (docs/hub.md): every session gets the UUID a hub knows it by (v7 for new ones;
    // a random v4 for those from before, made here), and an outbox row when it ends, sent to
    // the hub when the station has one. Sessions already over go in the outbox too: a station
    // that joins a hub sends its history.
    r#"
ALTER TABLE sessions ADD COLUMN uuid TEXT;
UPDATE sessions SET uuid = lower(hex(randomblob(4)) || '-' || hex(randomblob(2)) || '-4' ||
    substr(hex(randomblob(2)), 2) || '-' || substr('89ab', 1 + (abs(random()) % 4), 1) ||
    substr(hex(randomblob(2)), 2) || '-' || hex(randomblob(6)));
CREATE UNIQUE INDEX sessions_by_uuid ON sessions(uuid);
CREATE TABLE hub_outbox (
    session_id INTEGER PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    queued_at_s REAL NOT NULL,
    recording_sha256 TEXT,
    recording_size INTEGER,
    sealed_at_s REAL,
    tries INTEGER NOT NULL DEFAULT 0,
    next_try_at_s REAL NOT NULL DEFAULT 0,
    last_error TEXT,
    hub_received_at_s REAL,
    done_at_s REAL
);
CREATE INDEX hub_outbox_due ON hub_outbox(done_at_s, next_try_at_s);
INSERT INTO hub_outbox (session_id, queued_at_s)
    SELECT id, COALESCE(ended_at_s, started_at_s) FROM sessions WHERE outcome != 'running';
"#,
];

#[cfg(test)]
mod tests {
    use crate::store::*;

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
            let none = concat!(
                r#"{"aids":{"depth":false,"layers_visible":false,"#,
                r#""angles":false,"force_readout":false},"false_lor":false}"#
            );
            let some = concat!(
                r#"{"aids":{"depth":true,"layers_visible":true,"#,
                r#""angles":false,"force_readout":true},"false_lor":false}"#
            );
            let all = concat!(
                r#"{"aids":{"depth":true,"layers_visible":true,"#,
                r#""angles":true,"force_readout":true},"false_lor":false}"#
            );
            for (id, options, score, at) in [
                (1, none, 700, 10.0),
                (2, some, 400, 20.0),
                (3, all, 300, 30.0),
                (4, all, 500, 40.0),
                (5, "null", 100, 50.0),
            ] {
                c.execute(
                    "INSERT INTO sessions (id, trainee_id, mode, patient_json, options_json, \
                        started_at_s, outcome, score, recording) VALUES (?1, 1, \
                        'needle_insertion', 'null', ?2, ?3, 'ended', ?4, 'r.mcap')",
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
    fn a_database_of_before_ratings_gets_the_table_and_keeps_its_sessions() {
        let dir =
            std::env::temp_dir().join(format!("tuohy-migrate-ratings-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("tuohy.db");
        // Wherever the merge numbers it: the migrations before the one that adds ratings.
        let before = MIGRATIONS
            .iter()
            .position(|m| m.contains("CREATE TABLE ratings"))
            .unwrap();
        {
            let c = Connection::open(&db).unwrap();
            c.execute_batch("CREATE TABLE schema_version (version INTEGER NOT NULL)")
                .unwrap();
            for (i, sql) in MIGRATIONS[..before].iter().enumerate() {
                c.execute_batch(sql).unwrap();
                c.execute(
                    "INSERT INTO schema_version (version) VALUES (?1)",
                    params![i as i64 + 1],
                )
                .unwrap();
            }
            c.execute_batch(
                "INSERT INTO trainees (id, name, created_at_s) VALUES (1, 'ana', 0); \
                 INSERT INTO sessions (id, trainee_id, mode, patient_json, options_json, \
                    started_at_s, outcome, score, recording) VALUES (1, 1, 'needle_insertion', \
                    'null', 'null', 10, 'ended', 500, 'r.mcap'); \
                 INSERT INTO instructors (id, name, password_phc, created_at_s) \
                    VALUES (1, 'ida', 'phc', 0);",
            )
            .unwrap();
        }
        let store = SqliteStore::open(&db).unwrap();
        let marks = RatingMarks {
            checklist: vec![ChecklistMark {
                item: "reach_skin".into(),
                done: true,
            }],
            global: 5,
            comment: String::new(),
        };
        let (rating, created) = store.put_rating(1, 1, &marks).unwrap();
        assert!(created);
        assert_eq!((rating.instructor.as_str(), rating.global), ("ida", 5));
        assert_eq!(store.session(1).unwrap().unwrap().session.score, Some(500));
        // The instructor of a rating stays: a study's ratings are not deleted with an account.
        let err = store
            .with(|c| c.execute("DELETE FROM instructors WHERE id = 1", []))
            .unwrap_err()
            .to_string();
        assert!(err.contains("FOREIGN KEY"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_database_with_bests_loses_the_table_and_keeps_its_per_mode_board() {
        let dir = std::env::temp_dir().join(format!("tuohy-migrate-bests-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("tuohy.db");
        let session = |trainee: &str, mode: &str, difficulty: &str, score: i64| FinishedSession {
            trainee: trainee.into(),
            mode: mode.into(),
            difficulty: difficulty.into(),
            started_at_s: 1.7e9,
            duration_s: 60.0,
            score,
            recording: "r.mcap".into(),
            ..FinishedSession::default()
        };
        {
            // A database as every station had it before this migration: version 5, `bests`
            // kept beside `board_bests` by every scored session.
            let mut c = Connection::open(&db).unwrap();
            c.execute_batch("CREATE TABLE schema_version (version INTEGER NOT NULL)")
                .unwrap();
            for (i, sql) in MIGRATIONS[..5].iter().enumerate() {
                c.execute_batch(sql).unwrap();
                c.execute(
                    "INSERT INTO schema_version (version) VALUES (?1)",
                    params![i as i64 + 1],
                )
                .unwrap();
            }
            let tx = c.transaction().unwrap();
            for (id, name) in [(1, "ana"), (2, "bo")] {
                tx.execute(
                    "INSERT INTO trainees (id, name, created_at_s) VALUES (?1, ?2, 0)",
                    params![id, name],
                )
                .unwrap();
            }
            for (trainee, difficulty, best, attempts) in [
                (1, "guided", 700, 2),
                (1, "unaided", 400, 1),
                (2, "reduced", 900, 1),
            ] {
                tx.execute(
                    "INSERT INTO board_bests (trainee_id, mode, difficulty, best_score, \
                        best_at_s, best_session_id, attempts) \
                        VALUES (?1, 'needle_insertion', ?2, ?3, 0, 0, ?4)",
                    params![trainee, difficulty, best, attempts],
                )
                .unwrap();
            }
            for (trainee, best, attempts) in [(1, 700, 3), (2, 900, 1)] {
                tx.execute(
                    "INSERT INTO bests (trainee_id, mode, best_score, attempts) \
                        VALUES (?1, 'needle_insertion', ?2, ?3)",
                    params![trainee, best, attempts],
                )
                .unwrap();
            }
            tx.commit().unwrap();
        }
        let store = SqliteStore::open(&db).unwrap();
        let tables: Vec<String> = store
            .with(|c| {
                c.prepare("SELECT name FROM sqlite_master WHERE name LIKE 'bests%'")?
                    .query_map([], |r| r.get(0))?
                    .collect()
            })
            .unwrap();
        assert!(tables.is_empty(), "left: {tables:?}");
        let rows = |store: &SqliteStore| -> Vec<(String, i64, i64)> {
            store
                .best_per_trainee("needle_insertion", 10)
                .unwrap()
                .into_iter()
                .map(|r| (r.trainee, r.best_score, r.attempts))
                .collect()
        };
        assert_eq!(
            rows(&store),
            [("bo".into(), 900, 1), ("ana".into(), 700, 3)]
        );
        // A session ended after the migration updates the board without `bests`.
        store
            .import_finished(&[session("ana", "needle_insertion", "reduced", 950)])
            .unwrap();
        assert_eq!(
            rows(&store),
            [("ana".into(), 950, 4), ("bo".into(), 900, 1)]
        );
        drop(store);
        // Opened again, nothing runs twice.
        let store = SqliteStore::open(&db).unwrap();
        assert_eq!(rows(&store)[0], ("ana".into(), 950, 4));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_standing_kept_by_an_older_trainer_is_recomputed_when_the_store_opens() {
        let dir = std::env::temp_dir().join(format!("tuohy-restatus-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("tuohy.db");
        {
            let store = SqliteStore::open(&db).unwrap();
            let session = FinishedSession {
                trainee: "ana".into(),
                mode: "needle_insertion".into(),
                difficulty: "guided".into(),
                started_at_s: 1.7e9,
                duration_s: 60.0,
                score: 2700,
                recording: "r.mcap".into(),
                ..FinishedSession::default()
            };
            store.import_finished(&[session]).unwrap();
            // The standing as the trainer kept it before titles followed skill: 2700 points made
            // a Resident.
            let old = r#"{"total_score":2700,"title":"Resident","next_title":["Registrar",10000],"badges":[],"clean_streak":0}"#;
            let c = Connection::open(&db).unwrap();
            let n = c
                .execute(
                    "UPDATE trainee_status SET title = 'Resident', status_json = ?1",
                    params![old],
                )
                .unwrap();
            assert_eq!(n, 1);
        }
        let store = SqliteStore::open(&db).unwrap();
        let c = Connection::open(&db).unwrap();
        let (title, json): (String, String) = c
            .query_row("SELECT title, status_json FROM trainee_status", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        let status: tuohy_trainer::Status = serde_json::from_str(&json).unwrap();
        assert_eq!((title.as_str(), status.rank), ("Novice", 0));
        // The points stay the trainee's, and rank nothing.
        assert_eq!(status.total_score, 2700);
        drop(store);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
