//! Boards across stations and sites: each trainee's best score per board, kept by upsert as
//! attempts arrive (in the transaction that takes the attempt), so that reading a board reads
//! its top rows from an index and never ranks the attempts themselves.

use axum::Router;
use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::routing::get;
use serde::Deserialize;
use tuohy_protocol::hub::{HubBoard, HubBoardRow};

use crate::{Failure, Hub, identity};

/// An attempt's score, for the boards it belongs to.
pub struct Best<'a> {
    /// Mode.
    pub mode: &'a str,
    /// Level.
    pub level: &'a str,
    /// The trainee's cohort.
    pub cohort: &'a str,
    /// The station's site.
    pub site_id: i64,
    /// The global trainee.
    pub trainee_id: i64,
    /// The score.
    pub score: i64,
    /// The attempt.
    pub attempt: uuid::Uuid,
    /// Its start, station's clock.
    pub started_at_s: f64,
}

/// The week an attempt started in, as the boards name it: `week:` and its Monday (UTC).
const WEEK_OF: &str = "'week:' || to_char(date_trunc('week', to_timestamp($9::float8) AT TIME ZONE 'UTC'), 'YYYY-MM-DD')";

/// How long a board's answer is kept when nothing this hub took has changed a board: what
/// another hub process (on the same database) ingests shows within this long. Ours.
pub const BOARD_CACHE: std::time::Duration = std::time::Duration::from_secs(1);
const BOARD_CACHE_MAX: usize = 10_000;

type BoardKey = (String, String, String, String, String, i64);
type Answers =
    std::collections::HashMap<BoardKey, (u64, std::time::Instant, std::sync::Arc<HubBoard>)>;

/// Boards already answered, until an attempt this hub takes changes a board (or
/// [`BOARD_CACHE`] passes): a board read by many does not query the database for each.
#[derive(Debug, Default)]
pub struct BoardCache {
    generation: std::sync::atomic::AtomicU64,
    answers: std::sync::Mutex<Answers>,
}

impl BoardCache {
    /// A board changed (called after the change is committed).
    pub fn changed(&self) {
        self.generation
            .fetch_add(1, std::sync::atomic::Ordering::AcqRel);
    }

    fn generation(&self) -> u64 {
        self.generation.load(std::sync::atomic::Ordering::Acquire)
    }

    fn get(&self, key: &BoardKey) -> Option<std::sync::Arc<HubBoard>> {
        let now = self.generation();
        let answers = self.answers.lock().ok()?;
        answers
            .get(key)
            .filter(|(g, at, _)| *g == now && at.elapsed() < BOARD_CACHE)
            .map(|(_, _, b)| std::sync::Arc::clone(b))
    }

    /// Keeps `board`, read from the database after generation `generation` was current.
    fn put(&self, key: BoardKey, generation: u64, board: std::sync::Arc<HubBoard>) {
        if let Ok(mut answers) = self.answers.lock() {
            if answers.len() >= BOARD_CACHE_MAX {
                answers.clear();
            }
            answers.insert(key, (generation, std::time::Instant::now(), board));
        }
    }
}

/// Keeps `best` on every board it is on (all time and its week; its cohort and every cohort;
/// its site and every site) where it beats the trainee's best so far; whether a board changed.
pub async fn keep_best(
    tx: &tokio_postgres::Transaction<'_>,
    best: &Best<'_>,
) -> Result<bool, Failure> {
    let sql = format!(
        "INSERT INTO best_scores (period, mode, level, cohort, site_id, trainee_id, score, \
            attempt_uuid, started_at_s) \
            SELECT p, $1::text, $2::text, c, s, $5::int8, $6::int8, $7::uuid, $9::float8 FROM \
            unnest(ARRAY['all', {WEEK_OF}]) AS p, unnest(ARRAY[$3::text, '*']) AS c, \
            unnest(ARRAY[$4::int8, $8::int8]) AS s \
            ON CONFLICT (period, mode, level, cohort, site_id, trainee_id) DO UPDATE \
            SET score = EXCLUDED.score, attempt_uuid = EXCLUDED.attempt_uuid, \
                started_at_s = EXCLUDED.started_at_s \
            WHERE EXCLUDED.score > best_scores.score"
    );
    let changed = tx
        .execute(
            &sql,
            &[
                &best.mode,
                &best.level,
                &best.cohort,
                &best.site_id,
                &best.trainee_id,
                &best.score,
                &best.attempt,
                &ANY_SITE,
                &best.started_at_s,
            ],
        )
        .await?;
    Ok(changed > 0)
}

/// The site id of the boards across sites.
pub const ANY_SITE: i64 = 0;

/// The hub's boards route.
pub fn routes() -> Router<Hub> {
    Router::new().route("/api/hub/v1/boards", get(board))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoardParams {
    mode: String,
    level: String,
    cohort: Option<String>,
    site: Option<String>,
    period: Option<String>,
    limit: Option<u32>,
}

async fn board(
    State(hub): State<Hub>,
    headers: HeaderMap,
    params: Result<Query<BoardParams>, axum::extract::rejection::QueryRejection>,
) -> Result<axum::Json<HubBoard>, Failure> {
    let _station = identity::station(&hub, &headers).await?;
    let Query(p) = params.map_err(|e| Failure::Invalid(format!("the board's query: {e}")))?;
    let period = p.period.as_deref().unwrap_or("all");
    if !matches!(period, "all" | "week") {
        return Err(Failure::Invalid(format!(
            "a board's period is all or week, not {period:?}"
        )));
    }
    let limit = i64::from(p.limit.unwrap_or(20));
    if !(1..=100).contains(&limit) {
        return Err(Failure::Invalid("a board has 1 to 100 rows".into()));
    }
    let cohort = p.cohort.unwrap_or_else(|| "*".into());
    let site = p.site.unwrap_or_else(|| "*".into());
    let key: BoardKey = (
        period.to_owned(),
        p.mode.clone(),
        p.level.clone(),
        cohort.clone(),
        site.clone(),
        limit,
    );
    if let Some(board) = hub.boards.get(&key) {
        return Ok(axum::Json(HubBoard::clone(&board)));
    }
    // Read before the database: an answer read after a change committed but cached under the
    // generation before it would otherwise outlive the change.
    let generation = hub.boards.generation();
    let client = hub.db.get().await?;
    let site_id = if site == "*" {
        ANY_SITE
    } else {
        let statement = client
            .prepare_cached("SELECT id FROM sites WHERE name = $1")
            .await?;
        client
            .query_opt(&statement, &[&site])
            .await?
            .ok_or_else(|| Failure::NotFound(format!("no site {site:?}")))?
            .get(0)
    };
    // The top rows first, from the index in its order (this week's key is a stable expression
    // the index takes); the names for those rows only.
    let statement = client
        .prepare_cached(
            "WITH top AS (SELECT score, attempt_uuid, started_at_s, trainee_id FROM best_scores \
                    WHERE period = CASE WHEN $1::text = 'week' THEN 'week:' || \
                            to_char(date_trunc('week', now() AT TIME ZONE 'UTC'), 'YYYY-MM-DD') \
                            ELSE 'all' END \
                        AND mode = $2 AND level = $3 AND cohort = $4 AND site_id = $6 \
                    ORDER BY score DESC, started_at_s, trainee_id LIMIT $5) \
                SELECT b.score, b.attempt_uuid, b.started_at_s, si.name AS site, b.trainee_id, \
                CASE WHEN $6::int8 = 0 AND si.pseudonymous THEN 'trainee-' || b.trainee_id \
                    ELSE al.name END AS trainee \
                FROM top b \
                JOIN attempts a ON a.uuid = b.attempt_uuid \
                JOIN sites si ON si.id = a.site_id \
                JOIN LATERAL (SELECT name FROM trainee_aliases x WHERE x.trainee_id = b.trainee_id \
                    AND x.site_id = a.site_id ORDER BY name LIMIT 1) al ON TRUE \
                ORDER BY b.score DESC, b.started_at_s, b.trainee_id",
        )
        .await?;
    let rows = client
        .query(
            &statement,
            &[&period, &p.mode, &p.level, &cohort, &limit, &site_id],
        )
        .await?;
    let rows = rows
        .iter()
        .enumerate()
        .map(|(i, r)| HubBoardRow {
            rank: u32::try_from(i + 1).unwrap_or(u32::MAX),
            trainee: r.get("trainee"),
            site: r.get("site"),
            score: r.get("score"),
            attempt: r.get::<_, uuid::Uuid>("attempt_uuid").to_string(),
            started_at_s: r.get("started_at_s"),
        })
        .collect();
    let board = HubBoard {
        period: period.into(),
        mode: p.mode,
        level: p.level,
        cohort,
        site,
        rows,
    };
    hub.boards
        .put(key, generation, std::sync::Arc::new(board.clone()));
    Ok(axum::Json(board))
}

fn unprocessable(message: String) -> tuohy_server::ApiError {
    tuohy_server::ApiError::new(axum::http::StatusCode::UNPROCESSABLE_ENTITY, message)
}

/// A cohort's board for an instructor, in the station's form (`/api/board`): each trainee's best
/// at the sites the instructor's grants reach for that cohort (every site where a grant names the
/// cohort alone), read from the best scores kept on ingest; the top rows with their titles and
/// badges, worked out from the attempts within reach. An instructor is not on a board: no
/// window, no `me`.
pub(crate) async fn review_board(
    State(hub): State<Hub>,
    crate::review::Signed(i): crate::review::Signed,
    tuohy_server::QueryParams(q): tuohy_server::QueryParams<tuohy_server::BoardParams>,
) -> Result<axum::Json<tuohy_protocol::api::BoardBody>, tuohy_server::ApiError> {
    use crate::review::db;
    use tuohy_protocol::api::{Board, BoardBody, BoardEntry};
    use tuohy_server::{ApiError, one_of};
    let mode = one_of("mode", q.mode, &tuohy_server::MODES)?;
    let difficulty = one_of(
        "difficulty",
        q.difficulty.unwrap_or_else(|| "guided".into()),
        &tuohy_server::DIFFICULTIES,
    )?;
    let week = one_of(
        "period",
        q.period.unwrap_or_else(|| "all".into()),
        &["all", "week"],
    )? == "week";
    let limit = q.limit.unwrap_or(10);
    if !(1..=50).contains(&limit) {
        return Err(unprocessable(format!("limit `{limit}` must be 1 to 50")));
    }
    let week_start_s = week.then(|| {
        tuohy_server::store::week_start_s(q.week.unwrap_or(tuohy_server::store::now_s() as i64))
    });
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let cohort = match q.cohort {
        Some(c) => c,
        None => tx
            .query_opt(
                &format!(
                    "SELECT DISTINCT a.cohort FROM attempts a WHERE {} ORDER BY 1 LIMIT 1",
                    crate::instructors::within_grants("$1", false)
                ),
                &[&i.id],
            )
            .await
            .map_err(db)?
            .map(|r| r.get(0))
            .ok_or_else(|| {
                ApiError::new(
                    axum::http::StatusCode::NOT_FOUND,
                    "no attempt is within your grants yet: a board needs a cohort",
                )
            })?,
    };
    // The sites the grants reach for this cohort: every one (the boards across sites) when a
    // grant names the cohort alone.
    let sites: Option<Vec<i64>> = tx
        .query_one(
            "SELECT CASE WHEN bool_or(g.site_id IS NULL) THEN ARRAY[0::int8] \
                ELSE array_agg(DISTINCT g.site_id) END FROM instructor_grants g \
                WHERE g.instructor_id = $1 AND (g.cohort IS NULL OR g.cohort = $2)",
            &[&i.id, &cohort],
        )
        .await
        .map_err(db)?
        .get(0);
    let Some(sites) = sites else {
        return Err(ApiError::new(
            axum::http::StatusCode::NOT_FOUND,
            format!("no cohort `{cohort}` within your grants"),
        ));
    };
    let week_start = week_start_s.map(|s| s as f64);
    let rows = tx
        .query(
            "WITH b AS (SELECT DISTINCT ON (trainee_id) trainee_id, score, attempt_uuid, \
                    started_at_s FROM best_scores WHERE period = CASE WHEN $1::float8 IS NULL \
                        THEN 'all' ELSE 'week:' || \
                        to_char(to_timestamp($1::float8) AT TIME ZONE 'UTC', 'YYYY-MM-DD') END \
                    AND mode = $2 AND level = $3 AND cohort = $4 AND site_id = ANY($5) \
                    ORDER BY trainee_id, score DESC, started_at_s) \
                SELECT b.trainee_id, b.score, b.started_at_s, a.seq FROM b \
                JOIN attempts a ON a.uuid = b.attempt_uuid \
                ORDER BY b.score DESC, b.started_at_s, b.trainee_id",
            &[&week_start, &mode, &difficulty, &cohort, &sites],
        )
        .await
        .map_err(db)?;
    let top: Vec<&tokio_postgres::Row> = rows.iter().take(limit as usize).collect();
    let ids: Vec<i64> = top.iter().map(|r| r.get("trainee_id")).collect();
    let records = crate::trainees::records(&tx, &i, Some(&ids)).await?;
    let counted = tx
        .query(
            &format!(
                "SELECT a.trainee_id, count(*) FROM attempts a WHERE a.trainee_id = ANY($2) \
                    AND a.mode = $3 AND a.level = $4 AND a.cohort = $5 AND a.outcome = 'ended' \
                    AND a.score IS NOT NULL AND ($6 = ARRAY[0::int8] OR a.site_id = ANY($6)) \
                    AND ($7::float8 IS NULL OR (a.started_at_s >= $7 \
                        AND a.started_at_s < $7 + 604800)) AND {} GROUP BY a.trainee_id",
                crate::instructors::within_grants("$1", false)
            ),
            &[
                &i.id,
                &ids,
                &mode,
                &difficulty,
                &cohort,
                &sites,
                &week_start,
            ],
        )
        .await
        .map_err(db)?;
    let attempts: std::collections::HashMap<i64, i64> =
        counted.iter().map(|r| (r.get(0), r.get(1))).collect();
    let mut entries = Vec::with_capacity(top.len());
    for (n, r) in top.iter().enumerate() {
        let trainee_id: i64 = r.get("trainee_id");
        let best_score: i64 = r.get("score");
        // Competition rank: equal bests share one, the next skips.
        let rank = match entries.last() {
            Some(BoardEntry {
                rank,
                best_score: above,
                ..
            }) if *above == best_score => *rank,
            _ => n + 1,
        };
        let record = records.get(&trainee_id);
        let status = record.map(crate::trainees::Record::status);
        entries.push(BoardEntry {
            rank,
            trainee_id,
            display: record.map_or_else(
                || format!("trainee-{trainee_id}"),
                |r| r.trainee.display.clone(),
            ),
            best_score,
            attempts: attempts.get(&trainee_id).copied().unwrap_or(0),
            title: status.as_ref().map_or_else(
                || tuohy_trainer::status::FIRST_TITLE.into(),
                |s| s.title.clone(),
            ),
            badges: status
                .iter()
                .flat_map(|s| &s.badges)
                .filter_map(|e| serde_json::to_value(e.badge).ok())
                .filter_map(|v| v.as_str().map(str::to_owned))
                .collect(),
            is_me: false,
            best_session_id: r.get("seq"),
        });
    }
    identity::audit(
        &tx,
        &i.actor(),
        "board.view",
        &format!("cohort:{cohort}"),
        serde_json::json!({
            "mode": mode, "difficulty": difficulty, "week_start_s": week_start_s,
            "shown": entries.len(),
        }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(axum::Json(BoardBody {
        mode,
        difficulty,
        period: if week { "week" } else { "all" },
        cohort,
        week_start_s,
        board: Board {
            entries: rows.len(),
            top: entries,
            window: Vec::new(),
            me: None,
        },
    }))
}
