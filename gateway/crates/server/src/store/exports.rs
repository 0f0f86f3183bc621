//! The study export's reading of the store: every session of one cohort that is over (ended or
//! interrupted, not running), with what it was run with and the trainer's summary, oldest first.
//! The table is made of these in [`crate::export`].

use super::*;

/// One session as the study export reads it: its row, its trainee, and the JSON the store keeps
/// for it decoded (`None` where the store holds none, as for imported sessions).
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSession {
    /// The session's id.
    pub id: i64,
    /// The trainee's id.
    pub trainee_id: i64,
    /// The trainee's name.
    pub trainee_name: String,
    /// Their alias, if any.
    pub trainee_alias: Option<String>,
    /// Their cohort now (the roster's log, `cohort_changes`, has the moves).
    pub cohort: String,
    /// The mode.
    pub mode: String,
    /// The difficulty level (`tuohy_trainer::Difficulty::level`), as stored when it began.
    pub level: String,
    /// `ended` or `interrupted`.
    pub session_outcome: String,
    /// Start, Unix seconds.
    pub started_at_s: f64,
    /// End, Unix seconds (absent for an interrupted session never recovered).
    pub ended_at_s: Option<f64>,
    /// The patient as the session showed it.
    pub patient: Option<proto::PatientView>,
    /// The session's options.
    pub options: Option<proto::SessionOptions>,
    /// The attempt's outcome (`success`, `failed`, `dural_puncture`), if it had one.
    pub attempt_outcome: Option<String>,
    /// Its score, if it had one.
    pub score: Option<i64>,
    /// The trainer's summary of the attempt, if it made one.
    pub summary: Option<tuohy_trainer::Summary>,
    /// Its recording's file name in the recordings directory.
    pub recording: String,
    /// Samples the recorder dropped, if counted.
    pub dropped_samples: Option<i64>,
    /// Marked as a reference attempt.
    pub reference: bool,
    /// Instructors' ratings of it, first saved first.
    pub ratings: Vec<proto::api::Rating>,
}

/// A JSON column decoded; `None` for SQL NULL, JSON `null` or JSON that is not a `T`.
fn json<T: serde::de::DeserializeOwned>(s: Option<String>) -> Option<T> {
    s.and_then(|s| serde_json::from_str(&s).ok())
}

impl SqliteStore {
    /// The sessions of `cohort` that are over and started in `[from_s, to_s)` (either bound
    /// optional), oldest first.
    pub(super) fn export_sessions(
        &self,
        cohort: &str,
        from_s: Option<f64>,
        to_s: Option<f64>,
    ) -> Result<Vec<ExportSession>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare(
                "SELECT s.id, s.trainee_id, t.name, t.alias, t.cohort, s.mode, s.difficulty, \
                    s.outcome, s.started_at_s, s.ended_at_s, s.patient_json, s.options_json, \
                    s.attempt_outcome, s.score, s.metrics_json, s.recording, s.dropped_samples, s.reference \
                    FROM sessions s JOIN trainees t ON t.id = s.trainee_id \
                    WHERE t.cohort = ?1 AND s.outcome != 'running' \
                    AND (?2 IS NULL OR s.started_at_s >= ?2) \
                    AND (?3 IS NULL OR s.started_at_s < ?3) \
                    ORDER BY s.started_at_s, s.id",
            )?;
            let rows = q.query_map(params![cohort, from_s, to_s], |r| {
                Ok(ExportSession {
                    id: r.get("id")?,
                    trainee_id: r.get("trainee_id")?,
                    trainee_name: r.get("name")?,
                    trainee_alias: r.get("alias")?,
                    cohort: r.get("cohort")?,
                    mode: r.get("mode")?,
                    level: r.get("difficulty")?,
                    session_outcome: r.get("outcome")?,
                    started_at_s: r.get("started_at_s")?,
                    ended_at_s: r.get("ended_at_s")?,
                    patient: json(r.get("patient_json")?),
                    options: json(r.get("options_json")?),
                    attempt_outcome: r.get("attempt_outcome")?,
                    score: r.get("score")?,
                    summary: json(r.get("metrics_json")?),
                    recording: r.get("recording")?,
                    dropped_samples: r.get("dropped_samples")?,
                    reference: r.get("reference")?,
                    ratings: Vec::new(),
                })
            })?;
            rows.collect::<Result<Vec<_>, _>>()
        })
        .and_then(|mut sessions| {
            let ids: Vec<i64> = sessions.iter().map(|s| s.id).collect();
            let mut ratings = self.ratings_of_sessions(&ids)?;
            for s in &mut sessions {
                s.ratings = ratings.remove(&s.id).unwrap_or_default();
            }
            Ok(sessions)
        })
    }
}
