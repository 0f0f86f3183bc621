//! People: trainees (their standing, their attempts) and instructors (their cohorts and
//! password hashes); who may see what ([`Scope`]). Never a password, only its PHC hash.

use super::*;
pub use tuohy_protocol::api::{Attempt, AttemptMetrics, Instructor, Trainee, TraineeListed};

/// A trainee's row as [`SqliteStore::TRAINEE`] reads it, by column name; the API's [`Trainee`]
/// is made from it.
struct TraineeRecord {
    id: i64,
    name: String,
    alias: Option<String>,
    cohort: String,
}

impl TraineeRecord {
    fn read(r: &rusqlite::Row<'_>) -> Result<Self, rusqlite::Error> {
        Ok(Self {
            id: r.get("id")?,
            name: r.get("name")?,
            alias: r.get("alias")?,
            cohort: r.get("cohort")?,
        })
    }
}

impl From<TraineeRecord> for Trainee {
    fn from(t: TraineeRecord) -> Self {
        Self {
            id: t.id,
            display: t.alias.clone().unwrap_or_else(|| t.name.clone()),
            name: t.name,
            alias: t.alias,
            cohort: t.cohort,
        }
    }
}

/// Who is asking: an instructor, or the trainee signed in at the station.
#[derive(Debug, Clone, PartialEq)]
pub enum Principal {
    /// An instructor, signed in with a password.
    Instructor(Instructor),
    /// The trainee signed in at the station.
    Trainee(Trainee),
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

/// What a scope is asked to reach: the trainees and sessions it covers in general, or the
/// reference attempts (`s.reference`) it may see besides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Reach {
    /// A trainee: themself and their own sessions.
    Own,
    /// A trainee: their cohort (the caller asks for references only).
    Cohort,
    /// A trainee: their own sessions and their cohort's reference attempts.
    OwnAndCohortReferences,
}

/// A `WHERE` clause built of conditions, each written with `?` for its values, which are
/// numbered as they are added (`?1`, `?2`...), so every value binds to its own condition.
#[derive(Debug, Default)]
pub(super) struct Conditions {
    /// The conditions, joined with `AND`.
    sql: Vec<String>,
    /// Their values, in the order of their numbers.
    pub(super) args: Vec<rusqlite::types::Value>,
}

impl Conditions {
    /// Adds a condition with one value per `?` in it.
    pub(super) fn push(&mut self, sql: &str, values: Vec<rusqlite::types::Value>) {
        debug_assert_eq!(sql.matches('?').count(), values.len(), "{sql}");
        let mut out = String::with_capacity(sql.len() + 4);
        let mut values = values.into_iter();
        for (i, part) in sql.split('?').enumerate() {
            if i > 0 {
                self.args.extend(values.next());
                out.push_str(&format!("?{}", self.args.len()));
            }
            out.push_str(part);
        }
        self.sql.push(out);
    }

    /// Adds what `scope` may see, over `trainees t` (and `sessions s` for
    /// [`Reach::OwnAndCohortReferences`]): the one place a principal's scope becomes SQL.
    pub(super) fn scope(&mut self, scope: &Scope, reach: Reach) {
        match (scope, reach) {
            (Scope::Cohorts(cohorts), _) => self.push(
                "t.cohort IN (SELECT value FROM json_each(?))",
                vec![
                    serde_json::to_string(cohorts)
                        .unwrap_or_else(|_| "[]".into())
                        .into(),
                ],
            ),
            (Scope::Trainee { id, .. }, Reach::Own) => self.push("t.id = ?", vec![(*id).into()]),
            (Scope::Trainee { cohort, .. }, Reach::Cohort) => {
                self.push("t.cohort = ?", vec![cohort.clone().into()]);
            }
            (Scope::Trainee { id, cohort }, Reach::OwnAndCohortReferences) => self.push(
                "(t.id = ? OR (s.reference = 1 AND t.cohort = ?))",
                vec![(*id).into(), cohort.clone().into()],
            ),
        }
    }

    /// The conditions joined with `AND` (`1` when there are none).
    pub(super) fn sql(&self) -> String {
        if self.sql.is_empty() {
            "1".into()
        } else {
            self.sql.join(" AND ")
        }
    }
}

impl SqliteStore {
    pub(super) fn summaries_by_id(
        c: &Connection,
        trainee_id: i64,
    ) -> Result<Vec<tuohy_trainer::Summary>, rusqlite::Error> {
        let mut q = c.prepare_cached(
            "SELECT metrics_json FROM sessions WHERE trainee_id = ?1 \
                AND metrics_json IS NOT NULL AND difficulty != 'practice' \
                ORDER BY started_at_s, id",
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

    pub(super) fn write_status(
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
            "INSERT INTO trainee_status (trainee_id, total_score, title, badges_json, \
                status_json) VALUES (?1, ?2, ?3, ?4, ?5) ON CONFLICT (trainee_id) \
                DO UPDATE SET total_score = excluded.total_score, \
                title = excluded.title, badges_json = excluded.badges_json, \
                status_json = excluded.status_json",
        )?
        .execute(params![
            trainee_id,
            status.total_score,
            status.title,
            badges,
            json
        ])?;
        Ok(())
    }

    /// A trainee from a row with [`Self::TRAINEE`]'s columns.
    pub(super) fn trainee_row(r: &rusqlite::Row<'_>) -> Result<Trainee, rusqlite::Error> {
        TraineeRecord::read(r).map(Trainee::from)
    }

    pub(super) fn cohorts_of(
        c: &Connection,
        instructor_id: i64,
    ) -> Result<Vec<String>, rusqlite::Error> {
        let mut q = c.prepare_cached(
            "SELECT cohort FROM instructor_cohorts WHERE instructor_id = ?1 ORDER BY rowid",
        )?;
        let rows = q.query_map(params![instructor_id], |r| r.get(0))?;
        rows.collect()
    }

    /// Recomputes the standing of every trainee whose kept one is missing or was written by an
    /// older trainer (it no longer decodes): run when the store opens, so a change of the rules'
    /// shape never leaves a stale title on a board.
    pub(super) fn refresh_stale_status(c: &Connection) -> Result<usize, rusqlite::Error> {
        let stale: Vec<i64> = {
            let mut q = c.prepare(
                "SELECT t.id, ts.status_json FROM trainees t \
                    LEFT JOIN trainee_status ts ON ts.trainee_id = t.id",
            )?;
            let rows = q.query_map([], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, Option<String>>(1)?))
            })?;
            let mut stale = Vec::new();
            for row in rows {
                let (id, json) = row?;
                let fresh =
                    json.is_some_and(|j| serde_json::from_str::<tuohy_trainer::Status>(&j).is_ok());
                if !fresh {
                    stale.push(id);
                }
            }
            stale
        };
        for &id in &stale {
            let total: i64 = c.query_row(
                "SELECT COALESCE(SUM(MAX(score, 0)), 0) FROM sessions \
                    WHERE trainee_id = ?1 AND outcome = 'ended' AND score IS NOT NULL \
                    AND difficulty != 'practice'",
                params![id],
                |r| r.get(0),
            )?;
            let mut status = tuohy_trainer::status(&Self::summaries_by_id(c, id)?);
            status.total_score = total;
            Self::write_status(c, id, &status)?;
        }
        Ok(stale.len())
    }

    fn status_json(json: Option<String>) -> tuohy_trainer::Status {
        json.and_then(|j| serde_json::from_str(&j).ok())
            .unwrap_or_else(|| tuohy_trainer::status(&[]))
    }

    pub(super) const TRAINEE: &'static str =
        "SELECT t.id, t.name, t.alias, t.cohort FROM trainees t";

    /// A trainee's attempt summaries, oldest first (for titles and badges).
    pub(super) fn summaries_of(
        &self,
        trainee: &str,
    ) -> Result<Vec<tuohy_trainer::Summary>, StoreError> {
        self.with(|c| {
            let id: Option<i64> = c
                .prepare_cached("SELECT id FROM trainees WHERE name = ?1")?
                .query_row(params![trainee], |r| r.get(0))
                .optional()?;
            id.map_or(Ok(Vec::new()), |id| Self::summaries_by_id(c, id))
        })
    }

    pub(super) fn trainee(&self, id: i64) -> Result<Option<Trainee>, StoreError> {
        self.with(|c| {
            c.prepare_cached(&format!("{} WHERE t.id = ?1", Self::TRAINEE))?
                .query_row(params![id], Self::trainee_row)
                .optional()
        })
    }

    pub(super) fn all_trainees(&self) -> Result<Vec<Trainee>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(&format!("{} ORDER BY t.name", Self::TRAINEE))?;
            let rows = q.query_map([], Self::trainee_row)?;
            rows.collect()
        })
    }

    pub(super) fn trainees(
        &self,
        scope: &Scope,
        cohort: Option<&str>,
    ) -> Result<Vec<TraineeListed>, StoreError> {
        let mut wanted = Conditions::default();
        wanted.scope(scope, Reach::Own);
        if let Some(cohort) = cohort {
            wanted.push("t.cohort = ?", vec![cohort.to_owned().into()]);
        }
        self.with(|c| {
            let mut q = c.prepare_cached(&format!(
                "SELECT t.id, t.name, t.alias, t.cohort, ts.status_json, (SELECT COUNT(*) \
                    FROM sessions s WHERE s.trainee_id = t.id AND s.outcome = 'ended') \
                    AS attempts, (SELECT MAX(started_at_s) FROM sessions s \
                    WHERE s.trainee_id = t.id) AS last_at_s \
                    FROM trainees t LEFT JOIN trainee_status ts ON ts.trainee_id = t.id \
                    WHERE {} ORDER BY t.name",
                wanted.sql()
            ))?;
            let rows = q.query_map(rusqlite::params_from_iter(&wanted.args), |r| {
                Ok(TraineeListed {
                    trainee: Self::trainee_row(r)?,
                    status: Self::status_json(r.get("status_json")?),
                    attempts: r.get("attempts")?,
                    last_at_s: r.get("last_at_s")?,
                })
            })?;
            rows.collect()
        })
    }

    pub(super) fn attempts_of(&self, trainee_id: i64) -> Result<Vec<Attempt>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT id, started_at_s, mode, difficulty, score, attempt_outcome, \
                    metrics_json FROM sessions WHERE trainee_id = ?1 AND outcome = 'ended' \
                    ORDER BY started_at_s, id",
            )?;
            let rows = q.query_map(params![trainee_id], |r| {
                let outcome: Option<String> = r.get("attempt_outcome")?;
                let summary: Option<tuohy_trainer::Summary> = r
                    .get::<_, Option<String>>("metrics_json")?
                    .and_then(|j| serde_json::from_str(&j).ok());
                let metrics = AttemptMetrics::of(summary.as_ref());
                Ok(Attempt {
                    session_id: r.get("id")?,
                    started_at_s: r.get("started_at_s")?,
                    mode: r.get("mode")?,
                    difficulty: r.get("difficulty")?,
                    score: r.get("score")?,
                    success: outcome.as_deref() == Some("success"),
                    attempt_outcome: outcome,
                    metrics,
                })
            })?;
            rows.collect()
        })
    }

    pub(super) fn status_of(&self, trainee_id: i64) -> Result<tuohy_trainer::Status, StoreError> {
        self.with(|c| {
            let json: Option<String> = c
                .prepare_cached("SELECT status_json FROM trainee_status WHERE trainee_id = ?1")?
                .query_row(params![trainee_id], |r| r.get(0))
                .optional()?;
            Ok(Self::status_json(json))
        })
    }

    pub(super) fn sign_in_trainee(
        &self,
        name: &str,
        cohort: Option<&str>,
        alias: Option<&str>,
    ) -> Result<Trainee, StoreError> {
        let written = self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            // A new trainee joins a cohort of the roster (or `unassigned`); after that the
            // station signs them in and never moves them: only an instructor does
            // (`place_trainee`), so a typo at the set-up cannot take a trainee out of their
            // instructor's sight.
            let asked = cohort.unwrap_or(DEFAULT_COHORT);
            let new = tx.execute(
                "INSERT INTO trainees (name, created_at_s, cohort) VALUES (?1, ?2, ?3) \
                    ON CONFLICT(name) DO NOTHING",
                params![name, now_s(), asked],
            )? == 1;
            if new {
                let roster = Self::roster_of(&tx)?;
                if !roster.iter().any(|c| c == asked) {
                    return Ok(Err(StoreError::NotFound(format!(
                        "no cohort {asked} in the roster (it has {}): an instructor adds cohorts",
                        roster.join(", ")
                    ))));
                }
            } else if let Some(asked) = cohort {
                let now: String = tx.query_row(
                    "SELECT cohort FROM trainees WHERE name = ?1",
                    params![name],
                    |r| r.get(0),
                )?;
                if asked != now {
                    return Ok(Err(StoreError::Refused(format!(
                        "{name} is in the cohort {now}: only an instructor places a trainee in \
                            another cohort ({asked}), on the review pages or with \
                            `tuohy cohort place`"
                    ))));
                }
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
            Ok(Ok(t))
        });
        self.boards_changed();
        written?
    }

    pub(super) fn add_instructor(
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
                "INSERT OR IGNORE INTO cohorts (name, created_by, created_at_s) VALUES (?1, ?2, ?3)",
                params![cohort, id, now_s()],
            )?;
            tx.execute(
                "INSERT INTO instructor_cohorts (instructor_id, cohort) VALUES (?1, ?2) \
                    ON CONFLICT DO NOTHING",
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

    pub(super) fn instructors(&self) -> Result<Vec<Instructor>, StoreError> {
        self.with(|c| {
            let people: Vec<(i64, String)> = c
                .prepare("SELECT id, name FROM instructors ORDER BY name")?
                .query_map([], |r| Ok((r.get("id")?, r.get("name")?)))?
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

    pub(super) fn instructor_credentials(
        &self,
        name: &str,
    ) -> Result<Option<(Instructor, String)>, StoreError> {
        self.with(|c| {
            let Some((id, phc)): Option<(i64, String)> = c
                .prepare_cached("SELECT id, password_phc FROM instructors WHERE name = ?1")?
                .query_row(params![name], |r| {
                    Ok((r.get("id")?, r.get("password_phc")?))
                })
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use rusqlite::types::Value;

    #[test]
    fn conditions_number_their_values_in_the_order_they_are_added() {
        let mut wanted = Conditions::default();
        assert_eq!(wanted.sql(), "1");
        wanted.push("s.id = ?", vec![7_i64.into()]);
        let me = Scope::Trainee {
            id: 3,
            cohort: "Year 1".into(),
        };
        wanted.scope(&me, Reach::OwnAndCohortReferences);
        wanted.push("s.reference = 1", vec![]);
        assert_eq!(
            wanted.sql(),
            "s.id = ?1 AND (t.id = ?2 OR (s.reference = 1 AND t.cohort = ?3)) AND s.reference = 1"
        );
        assert_eq!(
            wanted.args,
            [
                Value::from(7_i64),
                Value::from(3_i64),
                Value::from("Year 1".to_owned())
            ]
        );
        let mut cohorts = Conditions::default();
        cohorts.scope(&Scope::Cohorts(vec!["Year 1".into()]), Reach::Own);
        assert_eq!(
            cohorts.sql(),
            "t.cohort IN (SELECT value FROM json_each(?1))"
        );
        assert_eq!(cohorts.args, [Value::from(r#"["Year 1"]"#.to_owned())]);
    }
}
