//! Ratings: an instructor's checklist, global rating (1 to 5) and comment on an attempt, one per
//! (session, instructor); a second instructor adds a second. The store keeps what it is given:
//! which items a mode's checklist has, and what a body may say, the review routes check.

use super::*;
use std::collections::BTreeMap;
pub use tuohy_protocol::api::{ChecklistMark, Rating};

/// What an instructor gives for a rating, checked by the caller.
#[derive(Debug, Clone, PartialEq)]
pub struct RatingMarks {
    /// Every item of the mode's checklist, in its order.
    pub checklist: Vec<ChecklistMark>,
    /// The global rating, 1 to 5 (the table's CHECK refuses any other).
    pub global: u8,
    /// The free comment (may be empty).
    pub comment: String,
}

/// The columns [`SqliteStore::rating_row`] reads.
const SELECT_RATING: &str = "\
    SELECT r.session_id, r.instructor_id, i.name AS instructor, r.checklist_json, r.global, \
    r.comment, r.created_at_s, r.updated_at_s FROM ratings r \
    JOIN instructors i ON i.id = r.instructor_id";

impl SqliteStore {
    fn rating_row(r: &rusqlite::Row<'_>) -> Result<Rating, rusqlite::Error> {
        let json: String = r.get("checklist_json")?;
        let checklist = serde_json::from_str(&json).map_err(|e| {
            rusqlite::Error::FromSqlConversionFailure(3, rusqlite::types::Type::Text, Box::new(e))
        })?;
        Ok(Rating {
            session_id: r.get("session_id")?,
            instructor_id: r.get("instructor_id")?,
            instructor: r.get("instructor")?,
            checklist,
            global: r.get("global")?,
            comment: r.get("comment")?,
            created_at_s: r.get("created_at_s")?,
            updated_at_s: r.get("updated_at_s")?,
        })
    }

    pub(super) fn put_rating(
        &self,
        session_id: i64,
        instructor_id: i64,
        marks: &RatingMarks,
    ) -> Result<(Rating, bool), StoreError> {
        let json = serde_json::to_string(&marks.checklist)
            .map_err(|e| rusqlite::Error::ToSqlConversionFailure(Box::new(e)))?;
        self.with(|c| {
            let tx = c.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let existed: bool = tx.query_row(
                "SELECT EXISTS (SELECT 1 FROM ratings WHERE session_id = ?1 \
                    AND instructor_id = ?2)",
                params![session_id, instructor_id],
                |r| r.get(0),
            )?;
            let at_s = now_s();
            tx.execute(
                "INSERT INTO ratings (session_id, instructor_id, checklist_json, global, \
                    comment, created_at_s, updated_at_s) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?6) \
                    ON CONFLICT (session_id, instructor_id) DO UPDATE SET \
                    checklist_json = excluded.checklist_json, global = excluded.global, \
                    comment = excluded.comment, updated_at_s = excluded.updated_at_s",
                params![
                    session_id,
                    instructor_id,
                    json,
                    marks.global,
                    marks.comment,
                    at_s
                ],
            )?;
            let rating = tx.query_row(
                &format!("{SELECT_RATING} WHERE r.session_id = ?1 AND r.instructor_id = ?2"),
                params![session_id, instructor_id],
                Self::rating_row,
            )?;
            tx.commit()?;
            Ok((rating, !existed))
        })
    }

    pub(super) fn ratings_of(&self, session_id: i64) -> Result<Vec<Rating>, StoreError> {
        Ok(self
            .ratings_of_sessions(&[session_id])?
            .remove(&session_id)
            .unwrap_or_default())
    }

    pub(super) fn ratings_of_sessions(
        &self,
        session_ids: &[i64],
    ) -> Result<BTreeMap<i64, Vec<Rating>>, StoreError> {
        let ids = serde_json::to_string(session_ids).unwrap_or_else(|_| "[]".into());
        self.with(|c| {
            let mut q = c.prepare_cached(&format!(
                "{SELECT_RATING} WHERE r.session_id IN (SELECT value FROM json_each(?1)) \
                    ORDER BY r.session_id, r.created_at_s, r.id"
            ))?;
            Self::grouped(q.query_map(params![ids], Self::rating_row)?)
        })
    }

    pub(super) fn cohort_ratings(
        &self,
        cohort: &str,
    ) -> Result<BTreeMap<i64, Vec<Rating>>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(&format!(
                "{SELECT_RATING} JOIN sessions s ON s.id = r.session_id \
                    JOIN trainees t ON t.id = s.trainee_id WHERE t.cohort = ?1 \
                    ORDER BY r.session_id, r.created_at_s, r.id"
            ))?;
            Self::grouped(q.query_map(params![cohort], Self::rating_row)?)
        })
    }

    /// Ratings in session order, grouped by session.
    fn grouped(
        rows: impl Iterator<Item = Result<Rating, rusqlite::Error>>,
    ) -> Result<BTreeMap<i64, Vec<Rating>>, rusqlite::Error> {
        let mut out: BTreeMap<i64, Vec<Rating>> = BTreeMap::new();
        for r in rows {
            let r = r?;
            out.entry(r.session_id).or_default().push(r);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn marks(done: &[(&str, bool)], global: u8, comment: &str) -> RatingMarks {
        RatingMarks {
            checklist: done
                .iter()
                .map(|(item, done)| ChecklistMark {
                    item: (*item).into(),
                    done: *done,
                })
                .collect(),
            global,
            comment: comment.into(),
        }
    }

    fn store(name: &str) -> (SqliteStore, std::path::PathBuf) {
        let dir = std::env::temp_dir().join(format!("tuohy-ratings-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        (SqliteStore::open(&dir.join("tuohy.db")).unwrap(), dir)
    }

    fn finished(trainee: &str, cohort: &str, at: f64) -> FinishedSession {
        FinishedSession {
            trainee: trainee.into(),
            cohort: cohort.into(),
            started_at_s: at,
            duration_s: 60.0,
            score: 500,
            recording: "r.mcap".into(),
            ..FinishedSession::default()
        }
    }

    #[test]
    fn a_rating_is_one_per_instructor_replaced_by_its_author_and_read_in_order() {
        let (store, dir) = store("put");
        store
            .import_finished(&[
                finished("amy", "Year 1", 10.0),
                finished("ben", "Year 2", 20.0),
            ])
            .unwrap();
        let ida = store
            .add_instructor("ida", "phc", &["Year 1".into()])
            .unwrap();
        let jo = store
            .add_instructor("jo", "phc", &["Year 1".into()])
            .unwrap();
        let all = Scope::Cohorts(vec!["Year 1".into(), "Year 2".into()]);
        let sessions = store
            .find_sessions(
                &SessionFilter {
                    limit: 10,
                    ..Default::default()
                },
                &all,
            )
            .unwrap();
        let (ben_s, amy_s) = (sessions[0].session.id, sessions[1].session.id);

        let (first, created) = store
            .put_rating(amy_s, ida.id, &marks(&[("reach_skin", true)], 3, "slow"))
            .unwrap();
        assert!(created);
        assert_eq!(
            (
                first.instructor.as_str(),
                first.global,
                first.comment.as_str()
            ),
            ("ida", 3, "slow")
        );
        assert_eq!(first.created_at_s, first.updated_at_s);
        // Her second save replaces her first and keeps when it was first saved.
        let (again, created) = store
            .put_rating(amy_s, ida.id, &marks(&[("reach_skin", false)], 4, ""))
            .unwrap();
        assert!(!created);
        assert_eq!(again.created_at_s, first.created_at_s);
        assert!(again.updated_at_s >= first.updated_at_s);
        assert_eq!(
            again.checklist,
            marks(&[("reach_skin", false)], 4, "").checklist
        );
        // A second instructor adds a second.
        store
            .put_rating(amy_s, jo.id, &marks(&[("reach_skin", true)], 5, "good"))
            .unwrap();
        store
            .put_rating(ben_s, jo.id, &marks(&[("reach_skin", true)], 2, ""))
            .unwrap();
        let amy = store.ratings_of(amy_s).unwrap();
        assert_eq!(
            amy.iter()
                .map(|r| (r.instructor.as_str(), r.global))
                .collect::<Vec<_>>(),
            [("ida", 4), ("jo", 5)]
        );
        assert!(store.ratings_of(999).unwrap().is_empty());
        let many = store.ratings_of_sessions(&[amy_s, ben_s, 999]).unwrap();
        assert_eq!(
            many.keys().copied().collect::<Vec<_>>(),
            [amy_s.min(ben_s), amy_s.max(ben_s)]
        );
        assert_eq!(many[&ben_s][0].global, 2);
        let year_1 = store.cohort_ratings("Year 1").unwrap();
        assert_eq!(year_1.keys().copied().collect::<Vec<_>>(), [amy_s]);
        assert_eq!(year_1[&amy_s].len(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_table_refuses_a_global_rating_out_of_1_to_5_and_a_session_that_does_not_exist() {
        let (store, dir) = store("check");
        store
            .import_finished(&[finished("amy", "Year 1", 10.0)])
            .unwrap();
        let ida = store
            .add_instructor("ida", "phc", &["Year 1".into()])
            .unwrap();
        let id = store.list_sessions(1).unwrap()[0].id;
        for global in [0, 6] {
            let err = store
                .put_rating(id, ida.id, &marks(&[], global, ""))
                .unwrap_err()
                .to_string();
            assert!(err.contains("CHECK"), "{err}");
        }
        let err = store
            .put_rating(id + 1, ida.id, &marks(&[], 3, ""))
            .unwrap_err()
            .to_string();
        assert!(err.contains("FOREIGN KEY"), "{err}");
        assert!(store.ratings_of(id).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
