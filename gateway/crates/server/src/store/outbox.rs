//! The hub's outbox (`docs/hub.md`): a row for every session that ends, written in the
//! transaction that ends it; sealed with its recording's SHA-256 and size once the recorder has
//! closed the file; sent by the station's sender, at least once, and marked done only when the
//! hub has confirmed the recording's hash.

use super::*;
use tuohy_protocol::hub::AttemptUpload;

/// A sealed outbox row due to be sent.
#[derive(Debug, Clone, PartialEq)]
pub struct OutboxItem {
    /// The session's id at the station.
    pub session_id: i64,
    /// The UUID the hub knows it by.
    pub uuid: String,
    /// Its recording's file, in the recordings folder.
    pub recording: String,
    /// What the hub is sent (its `sent_at_s` is the sender's to set).
    pub upload: AttemptUpload,
    /// How many times it was tried before.
    pub tries: u32,
}

/// How the outbox stands (the station's health and its tests).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OutboxCounts {
    /// Rows not yet confirmed by the hub (sealed or not).
    pub waiting: u64,
    /// Rows whose recording is not sealed yet.
    pub unsealed: u64,
    /// Rows the hub has confirmed.
    pub done: u64,
    /// The last refusal or failure of a waiting row, if any.
    pub last_error: Option<String>,
}

impl SqliteStore {
    /// Queues session `id` for the hub, inside the transaction that ends it.
    pub(super) fn queue_for_hub(tx: &rusqlite::Transaction<'_>, id: i64) -> rusqlite::Result<()> {
        tx.execute(
            "INSERT INTO hub_outbox (session_id, queued_at_s) VALUES (?1, ?2) \
                ON CONFLICT(session_id) DO NOTHING",
            params![id, now_s()],
        )?;
        Ok(())
    }

    pub(super) fn seal_outbox(
        &self,
        session_id: i64,
        sha256_hex: &str,
        size: u64,
    ) -> Result<(), StoreError> {
        let size = i64::try_from(size)
            .map_err(|_| StoreError::Invalid("a recording over 8 EiB".into()))?;
        self.with(|c| {
            c.execute(
                "UPDATE hub_outbox SET recording_sha256 = ?2, recording_size = ?3, \
                    sealed_at_s = ?4 WHERE session_id = ?1 AND done_at_s IS NULL",
                params![session_id, sha256_hex, size, now_s()],
            )?;
            Ok(())
        })
    }

    pub(super) fn unsealed_outbox(&self) -> Result<Vec<(i64, String)>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare(
                "SELECT s.id, s.recording FROM hub_outbox o JOIN sessions s ON s.id = o.session_id \
                    WHERE o.sealed_at_s IS NULL AND s.outcome != 'running' ORDER BY s.id",
            )?;
            let rows = q.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect()
        })
    }

    pub(super) fn next_outbox(&self, now_s: f64) -> Result<Option<OutboxItem>, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT s.id, s.uuid, s.recording, t.name AS trainee, t.cohort, s.mode, \
                    s.difficulty, s.outcome, s.attempt_outcome, s.score, s.started_at_s, \
                    COALESCE(s.ended_at_s, s.started_at_s) AS ended_at_s, s.metrics_json, \
                    s.patient_json, s.options_json, \
                    o.recording_sha256, o.recording_size, o.tries \
                    FROM hub_outbox o JOIN sessions s ON s.id = o.session_id \
                    JOIN trainees t ON t.id = s.trainee_id \
                    WHERE o.done_at_s IS NULL AND o.sealed_at_s IS NOT NULL \
                        AND o.next_try_at_s <= ?1 \
                    ORDER BY o.next_try_at_s, s.id LIMIT 1",
                params![now_s],
                |r| {
                    let summary: Option<String> = r.get("metrics_json")?;
                    let json =
                        |column: &str| -> Result<Option<serde_json::Value>, rusqlite::Error> {
                            Ok(r.get::<_, Option<String>>(column)?
                                .and_then(|s| serde_json::from_str(&s).ok()))
                        };
                    let size: i64 = r.get("recording_size")?;
                    Ok(OutboxItem {
                        session_id: r.get("id")?,
                        uuid: r.get("uuid")?,
                        recording: r.get("recording")?,
                        tries: r.get("tries")?,
                        upload: AttemptUpload {
                            trainee: r.get("trainee")?,
                            cohort: r.get("cohort")?,
                            mode: r.get("mode")?,
                            level: r.get("difficulty")?,
                            outcome: r.get("outcome")?,
                            attempt_outcome: r.get("attempt_outcome")?,
                            score: r.get("score")?,
                            started_at_s: r.get("started_at_s")?,
                            ended_at_s: r.get("ended_at_s")?,
                            summary: summary.and_then(|s| serde_json::from_str(&s).ok()),
                            patient: json("patient_json")?,
                            options: json("options_json")?,
                            recording_sha256: r.get("recording_sha256")?,
                            recording_size: u64::try_from(size).unwrap_or(0),
                            sent_at_s: 0.0,
                        },
                    })
                },
            )
            .optional()
        })
    }

    pub(super) fn live_attempt(
        &self,
        session_id: i64,
    ) -> Result<Option<tuohy_protocol::hub::LiveAttemptInfo>, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT s.uuid, t.name, t.cohort, s.mode, s.started_at_s FROM sessions s \
                    JOIN trainees t ON t.id = s.trainee_id \
                    WHERE s.id = ?1 AND s.outcome = 'running'",
                params![session_id],
                |r| {
                    Ok(tuohy_protocol::hub::LiveAttemptInfo {
                        uuid: r.get(0)?,
                        trainee: r.get(1)?,
                        cohort: r.get(2)?,
                        mode: r.get(3)?,
                        started_at_s: r.get(4)?,
                    })
                },
            )
            .optional()
        })
    }

    pub(super) fn next_outbox_at(&self) -> Result<Option<f64>, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT MIN(next_try_at_s) FROM hub_outbox \
                    WHERE done_at_s IS NULL AND sealed_at_s IS NOT NULL",
                [],
                |r| r.get(0),
            )
        })
    }

    pub(super) fn outbox_done(
        &self,
        session_id: i64,
        hub_received_at_s: f64,
    ) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE hub_outbox SET done_at_s = ?2, hub_received_at_s = ?3, last_error = NULL, \
                    tries = tries + 1 WHERE session_id = ?1",
                params![session_id, now_s(), hub_received_at_s],
            )?;
            Ok(())
        })
    }

    pub(super) fn outbox_failed(
        &self,
        session_id: i64,
        error: &str,
        retry_at_s: f64,
    ) -> Result<(), StoreError> {
        self.with(|c| {
            c.execute(
                "UPDATE hub_outbox SET tries = tries + 1, last_error = ?2, next_try_at_s = ?3 \
                    WHERE session_id = ?1",
                params![session_id, error, retry_at_s],
            )?;
            Ok(())
        })
    }

    pub(super) fn outbox_counts(&self) -> Result<OutboxCounts, StoreError> {
        self.with(|c| {
            c.query_row(
                "SELECT COUNT(*) FILTER (WHERE done_at_s IS NULL), \
                    COUNT(*) FILTER (WHERE done_at_s IS NULL AND sealed_at_s IS NULL), \
                    COUNT(*) FILTER (WHERE done_at_s IS NOT NULL), \
                    (SELECT last_error FROM hub_outbox WHERE done_at_s IS NULL \
                        AND last_error IS NOT NULL ORDER BY next_try_at_s DESC LIMIT 1) \
                    FROM hub_outbox",
                [],
                |r| {
                    Ok(OutboxCounts {
                        waiting: r.get::<_, i64>(0)?.unsigned_abs(),
                        unsealed: r.get::<_, i64>(1)?.unsigned_abs(),
                        done: r.get::<_, i64>(2)?.unsigned_abs(),
                        last_error: r.get(3)?,
                    })
                },
            )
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

    fn begin(store: &SqliteStore, trainee: &str, file: &str) -> i64 {
        store
            .begin_session(
                trainee,
                "needle_insertion",
                &view(),
                &proto::SessionOptions::default(),
                file,
            )
            .unwrap()
    }

    #[test]
    fn an_ended_session_waits_in_the_outbox_until_sealed_and_until_the_hub_confirms_it() {
        let dir = std::env::temp_dir().join(format!("tuohy-outbox-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
        let a = begin(&store, "ana", "a.mcap");
        // Running: not in the outbox.
        assert_eq!(store.outbox_counts().unwrap().waiting, 0);
        store
            .end_session(a, proto::Outcome::Ended, &[], None, 0)
            .unwrap();
        let b = begin(&store, "ben", "b.mcap");
        drop(store); // the station dies with b running
        let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
        store.interrupt_running().unwrap();
        // Both wait, neither is sealed, so nothing is due.
        let counts = store.outbox_counts().unwrap();
        assert_eq!((counts.waiting, counts.unsealed, counts.done), (2, 2, 0));
        assert_eq!(
            store.unsealed_outbox().unwrap(),
            [(a, "a.mcap".to_owned()), (b, "b.mcap".to_owned())]
        );
        assert!(store.next_outbox(now_s() + 1e6).unwrap().is_none());
        store.seal_outbox(b, &"ab".repeat(32), 1234).unwrap();
        let due = store.next_outbox(now_s()).unwrap().unwrap();
        assert_eq!(due.session_id, b);
        assert_eq!(due.upload.trainee, "ben");
        assert_eq!(due.upload.outcome, "interrupted");
        assert_eq!(due.upload.recording_size, 1234);
        assert_eq!(
            uuid::Uuid::parse_str(&due.uuid).unwrap().get_version_num(),
            7
        );
        // A failure puts it off; a success takes it out.
        store
            .outbox_failed(b, "the hub is away", now_s() + 60.0)
            .unwrap();
        assert!(store.next_outbox(now_s()).unwrap().is_none());
        assert!(store.next_outbox_at().unwrap().unwrap() > now_s() + 50.0);
        let due = store.next_outbox(now_s() + 61.0).unwrap().unwrap();
        assert_eq!(due.tries, 1);
        store.outbox_done(b, 1.7e9).unwrap();
        let counts = store.outbox_counts().unwrap();
        assert_eq!((counts.waiting, counts.unsealed, counts.done), (1, 1, 1));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_migration_gives_old_sessions_distinct_uuids_and_queues_those_that_are_over() {
        let dir = std::env::temp_dir().join(format!("tuohy-outbox-old-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let db = dir.join("tuohy.db");
        {
            // A store from before the hub: every migration but the outbox's.
            let mut c = Connection::open(&db).unwrap();
            let tx = c.transaction().unwrap();
            tx.execute_batch("CREATE TABLE schema_version (version INTEGER NOT NULL)")
                .unwrap();
            let before = super::super::migrations::MIGRATIONS.len() - 1;
            for (i, m) in super::super::migrations::MIGRATIONS[..before]
                .iter()
                .enumerate()
            {
                tx.execute_batch(m).unwrap();
                tx.execute("INSERT INTO schema_version VALUES (?1)", params![i + 1])
                    .unwrap();
            }
            tx.execute(
                "INSERT INTO trainees (name, created_at_s) VALUES ('ana', 1)",
                [],
            )
            .unwrap();
            for (outcome, file) in [
                ("ended", "1.mcap"),
                ("interrupted", "2.mcap"),
                ("ended", "3.mcap"),
            ] {
                tx.execute(
                    "INSERT INTO sessions (trainee_id, mode, patient_json, options_json, \
                        started_at_s, ended_at_s, outcome, recording) \
                        VALUES (1, 'needle_insertion', 'null', 'null', 10, 20, ?1, ?2)",
                    params![outcome, file],
                )
                .unwrap();
            }
            tx.commit().unwrap();
        }
        let store = SqliteStore::open(&db).unwrap();
        let uuids: Vec<String> = store
            .with(|c| {
                let mut q = c.prepare("SELECT uuid FROM sessions ORDER BY id")?;
                let rows = q.query_map([], |r| r.get(0))?;
                rows.collect()
            })
            .unwrap();
        assert_eq!(uuids.len(), 3);
        let parsed: Vec<uuid::Uuid> = uuids
            .iter()
            .map(|u| uuid::Uuid::parse_str(u).unwrap())
            .collect();
        assert!(parsed.iter().all(|u| u.get_version_num() == 4), "{uuids:?}");
        assert_ne!(parsed[0], parsed[1]);
        assert_ne!(parsed[1], parsed[2]);
        assert_eq!(store.outbox_counts().unwrap().waiting, 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
