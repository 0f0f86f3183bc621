//! The boards: each trainee's best per mode and difficulty as the store keeps it, the boards
//! ranked from it and cached until a write changes one. Reads only; the writes are the sessions'.

use super::*;
pub use tuohy_protocol::api::{Board, BoardEntry, BoardMe};

/// Keeps `board_bests` (each trainee's best per mode and difficulty, with when it was set and
/// the best before it) up to date with one more scored session. SQLite evaluates every `SET`
/// expression against the row as it was, so `previous_best` takes the old best.
pub(super) const UPSERT_BOARD_BEST: &str = "\
    INSERT INTO board_bests (trainee_id, mode, difficulty, best_score, best_at_s, \
    best_session_id, previous_best, attempts) \
    VALUES (?1, ?2, ?3, ?4, ?5, ?6, NULL, 1) \
    ON CONFLICT (trainee_id, mode, difficulty) DO UPDATE SET \
    previous_best = CASE WHEN excluded.best_score > best_score \
    THEN best_score ELSE previous_best END, \
    best_at_s = CASE WHEN excluded.best_score > best_score \
    THEN excluded.best_at_s ELSE best_at_s END, \
    best_session_id = CASE WHEN excluded.best_score > best_score \
    THEN excluded.best_session_id ELSE best_session_id END, \
    best_score = MAX(best_score, excluded.best_score), attempts = attempts + 1";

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

/// The most boards kept ranked at once.
const MAX_CACHED_BOARDS: usize = 512;

/// A board's key: mode, difficulty, cohort, and the week's start (none: all time).
type BoardKey = (String, String, String, Option<i64>);

/// Ranked boards, and the count of writes that cleared them.
#[derive(Default)]
pub(super) struct BoardCache {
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
    title.unwrap_or_else(|| tuohy_trainer::status::FIRST_TITLE.into())
}

fn badges_of(json: Option<&str>) -> Vec<String> {
    json.and_then(|j| serde_json::from_str(j).ok())
        .unwrap_or_default()
}

impl SqliteStore {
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
    pub(super) fn boards_changed(&self) {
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
                    "SELECT b.trainee_id, COALESCE(t.alias, t.name) AS display, b.best_score, \
                        b.best_at_s, b.best_session_id, b.previous_best, b.attempts, ts.title, \
                        ts.badges_json FROM board_bests b JOIN trainees t ON t.id = b.trainee_id \
                        LEFT JOIN trainee_status ts ON ts.trainee_id = b.trainee_id \
                        WHERE b.mode = ?1 AND b.difficulty = ?2 AND t.cohort = ?3",
                )?;
                let rows = st.query_map(params![q.mode, q.difficulty, q.cohort], |r| {
                    Ok(Best {
                        trainee_id: r.get("trainee_id")?,
                        display: r.get("display")?,
                        best: r.get("best_score")?,
                        at_s: r.get("best_at_s")?,
                        session: r.get("best_session_id")?,
                        previous: r.get("previous_best")?,
                        attempts: r.get("attempts")?,
                        title: title_or_first(r.get("title")?),
                        badges: badges_of(r.get::<_, Option<String>>("badges_json")?.as_deref()),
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
                    "SELECT t.id, COALESCE(t.alias, t.name) AS display, ts.title, ts.badges_json \
                        FROM trainees t LEFT JOIN trainee_status ts ON ts.trainee_id = t.id \
                        WHERE t.cohort = ?1",
                )?;
                let rows = st.query_map(params![q.cohort], |r| {
                    Ok((
                        r.get::<_, i64>("id")?,
                        (
                            r.get::<_, String>("display")?,
                            r.get::<_, Option<String>>("title")?,
                            r.get::<_, Option<String>>("badges_json")?,
                        ),
                    ))
                })?;
                for row in rows {
                    let (id, who) = row?;
                    people.insert(id, who);
                }
                let mut st = c.prepare_cached(
                    "SELECT trainee_id, score, started_at_s, id FROM sessions \
                        INDEXED BY sessions_for_week WHERE mode = ?1 AND difficulty = ?2 \
                        AND outcome = 'ended' AND score IS NOT NULL AND started_at_s >= ?3 \
                        AND started_at_s < ?4 ORDER BY started_at_s, id",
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
                    let trainee: i64 = r.get("trainee_id")?;
                    let Some((display, title, badges)) = people.get(&trainee) else {
                        continue;
                    };
                    let (score, at_s, session): (i64, f64, i64) =
                        (r.get("score")?, r.get("started_at_s")?, r.get("id")?);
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

    /// The board of `mode`: each trainee's best score over their ended, scored sessions, best
    /// first (ties by name), at most `limit` rows. Read from `board_bests` (each trainee's best
    /// per mode and difficulty, which every scored session updates as it is written), grouped:
    /// a few rows per trainee, the same cost over a hundred sessions or a million.
    pub(super) fn best_per_trainee(
        &self,
        mode: &str,
        limit: u32,
    ) -> Result<Vec<BoardRow>, StoreError> {
        self.with(|c| {
            let mut q = c.prepare_cached(
                "SELECT t.name, MAX(b.best_score) AS best, SUM(b.attempts) AS attempts \
                    FROM board_bests b JOIN trainees t ON t.id = b.trainee_id \
                    WHERE b.mode = ?1 GROUP BY b.trainee_id ORDER BY best DESC, t.name LIMIT ?2",
            )?;
            let rows = q.query_map(params![mode, limit], |r| {
                Ok(BoardRow {
                    trainee: r.get("name")?,
                    best_score: r.get("best")?,
                    attempts: r.get("attempts")?,
                })
            })?;
            rows.collect()
        })
    }

    pub(super) fn board(&self, q: &BoardQuery) -> Result<Board, StoreError> {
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
}

#[cfg(test)]
mod tests {
    use super::*;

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
