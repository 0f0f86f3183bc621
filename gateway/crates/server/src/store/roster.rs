//! Rosters: the cohorts instructors keep and the trainees placed in them. Only an instructor
//! places a trainee (the station signs trainees in and never moves them), only into a cohort
//! they review and out of one they review (or out of `unassigned`), and every change is logged
//! with who made it and when, in the transaction that makes it.

use super::*;
use tuohy_protocol::api::CohortChange;

/// A cohort's name: 1 to 64 printable characters after trimming.
pub fn check_cohort_name(name: &str) -> Result<&str, StoreError> {
    let name = name.trim();
    if name.is_empty() || name.chars().count() > 64 || name.chars().any(char::is_control) {
        return Err(StoreError::Invalid(
            "a cohort's name must be 1 to 64 printable characters".into(),
        ));
    }
    Ok(name)
}

fn instructor_id(c: &Connection, name: &str) -> Result<Result<i64, StoreError>, rusqlite::Error> {
    let id: Option<i64> = c
        .query_row(
            "SELECT id FROM instructors WHERE name = ?1",
            params![name],
            |r| r.get(0),
        )
        .optional()?;
    Ok(id.ok_or_else(|| StoreError::NotFound(format!("no instructor {name}"))))
}

impl SqliteStore {
    /// A new cohort of the roster, created by the instructor `by`, who reviews it from now on:
    /// their cohorts after it.
    pub(super) fn create_cohort(&self, name: &str, by: &str) -> Result<Vec<String>, StoreError> {
        let name = check_cohort_name(name)?;
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let by = match instructor_id(&tx, by)? {
                Ok(id) => id,
                Err(e) => return Ok(Err(e)),
            };
            let added = tx.execute(
                "INSERT OR IGNORE INTO cohorts (name, created_by, created_at_s) VALUES (?1, ?2, ?3)",
                params![name, by, now_s()],
            )?;
            if added == 0 {
                return Ok(Err(StoreError::Exists(format!("the cohort {name}"))));
            }
            tx.execute(
                "INSERT INTO instructor_cohorts (instructor_id, cohort) VALUES (?1, ?2) \
                    ON CONFLICT DO NOTHING",
                params![by, name],
            )?;
            let theirs = Self::cohorts_of(&tx, by)?;
            tx.commit()?;
            Ok(Ok(theirs))
        })?
    }

    /// Every cohort of the roster, by name, within `c` (a transaction's too).
    pub(super) fn roster_of(c: &Connection) -> Result<Vec<String>, rusqlite::Error> {
        c.prepare_cached("SELECT name FROM cohorts ORDER BY name")?
            .query_map([], |r| r.get(0))?
            .collect()
    }

    /// Every cohort of the roster, by name.
    pub(super) fn roster_cohorts(&self) -> Result<Vec<String>, StoreError> {
        self.with(|c| Self::roster_of(c))
    }

    /// Places a trainee in `cohort`, as the instructor `by`: the change logged, or `None` when
    /// they are in it already.
    pub(super) fn place_trainee(
        &self,
        trainee_id: i64,
        cohort: &str,
        by: &str,
    ) -> Result<Option<CohortChange>, StoreError> {
        let cohort = cohort.trim();
        let placed = self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let refuse = |e: StoreError| Ok(Err(e));
            let by_id = match instructor_id(&tx, by)? {
                Ok(id) => id,
                Err(e) => return refuse(e),
            };
            let Some(from): Option<String> = tx
                .query_row(
                    "SELECT cohort FROM trainees WHERE id = ?1",
                    params![trainee_id],
                    |r| r.get(0),
                )
                .optional()?
            else {
                return refuse(StoreError::NotFound(format!("no trainee {trainee_id}")));
            };
            // A trainee of a cohort the instructor does not review is not within their reach:
            // 404, as any route answers, so the roster tells them nobody's name or cohort.
            let reviews = Self::cohorts_of(&tx, by_id)?;
            if from != DEFAULT_COHORT && !reviews.contains(&from) {
                return refuse(StoreError::NotFound(format!("no trainee {trainee_id}")));
            }
            let known: Option<String> = tx
                .query_row(
                    "SELECT name FROM cohorts WHERE name = ?1",
                    params![cohort],
                    |r| r.get(0),
                )
                .optional()?;
            if known.is_none() {
                return refuse(StoreError::NotFound(format!(
                    "no cohort {cohort} in the roster: create it first"
                )));
            }
            if !reviews.iter().any(|c| c == cohort) {
                return refuse(StoreError::Refused(format!(
                    "{by} does not review the cohort {cohort}"
                )));
            }
            if from == cohort {
                return Ok(Ok(None));
            }
            let at_s = now_s();
            tx.execute(
                "UPDATE trainees SET cohort = ?1 WHERE id = ?2",
                params![cohort, trainee_id],
            )?;
            tx.execute(
                "INSERT INTO cohort_changes (trainee_id, from_cohort, to_cohort, \
                    by_instructor_id, at_s) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![trainee_id, from, cohort, by_id, at_s],
            )?;
            tx.commit()?;
            Ok(Ok(Some(CohortChange {
                trainee_id,
                from,
                to: cohort.to_owned(),
                by: by.to_owned(),
                at_s,
            })))
        })?;
        // A board by cohort lists whom the cohort holds now.
        self.boards_changed();
        placed
    }

    /// Every change of a trainee's cohort, oldest first.
    pub(super) fn cohort_changes(&self, trainee_id: i64) -> Result<Vec<CohortChange>, StoreError> {
        self.with(|c| {
            c.prepare_cached(
                "SELECT ch.trainee_id, ch.from_cohort, ch.to_cohort, i.name, ch.at_s \
                    FROM cohort_changes ch JOIN instructors i ON i.id = ch.by_instructor_id \
                    WHERE ch.trainee_id = ?1 ORDER BY ch.at_s, ch.id",
            )?
            .query_map(params![trainee_id], |r| {
                Ok(CohortChange {
                    trainee_id: r.get(0)?,
                    from: r.get(1)?,
                    to: r.get(2)?,
                    by: r.get(3)?,
                    at_s: r.get(4)?,
                })
            })?
            .collect()
        })
    }
}
