//! Review on the hub (`docs/hub.md`, "Review on the hub"): the routes the web app's review pages
//! call on a station, with the same paths and bodies, answered from every station and site within
//! the signed-in instructor's grants. A session's id here is the attempt's sequence number on the
//! hub. Every list, view and download of a recording is written to the audit log in the
//! transaction that reads it. An attempt outside the instructor's grants is 404, as one that does
//! not exist: the hub does not say which attempts it holds. An admin erases a trainee here.

use std::net::SocketAddr;

use axum::Json;
use axum::Router;
use axum::extract::{ConnectInfo, FromRequestParts, Path, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{any, delete, get, post, put};
use serde::Deserialize;
use tuohy_protocol::api::{
    ChallengeRow, Me, SessionDetail, SessionListed, SessionRow, SignIn, SignedIn,
};
use tuohy_server::auth::{
    MAX_SIGN_IN_BYTES, SESSION_COOKIE, TOKEN_LIFETIME_S, bearer, check_password, cookie, new_token,
    set_cookie, token_sha256,
};
use tuohy_server::{ApiError, Body, QueryParams};

use crate::instructors::{self, Instructor, within_grants};
use crate::{Failure, Hub, marks, trainees};

/// Whether the hub's listener speaks TLS (its cookies are `Secure` then): an extension.
#[derive(Debug, Clone, Copy)]
pub struct Tls(pub bool);

impl From<Failure> for ApiError {
    fn from(f: Failure) -> Self {
        let status = match &f {
            Failure::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            Failure::Invalid(_) | Failure::HashMismatch(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Failure::NotFound(_) => StatusCode::NOT_FOUND,
            Failure::Conflict(_) | Failure::OffsetMismatch { .. } => {
                return ApiError::new(StatusCode::CONFLICT, f.to_string()).code("conflict");
            }
            Failure::Db(_) | Failure::Pool(_) | Failure::Objects(_) | Failure::Config(_) => {
                tracing::error!(error = %f, "a review request failed");
                StatusCode::SERVICE_UNAVAILABLE
            }
        };
        ApiError::new(status, f.to_string())
    }
}

pub(crate) fn db(e: impl Into<Failure>) -> ApiError {
    ApiError::from(e.into())
}

/// The routes of the review pages.
pub fn routes() -> Router<Hub> {
    Router::new()
        .route("/api/auth/sign-in", post(sign_in))
        .route("/api/auth/sign-out", post(sign_out))
        .route("/api/auth/me", get(me))
        .route("/api/cohorts", get(cohorts).post(rosters_at_stations))
        .route("/api/sessions", get(sessions))
        .route("/api/sessions/{id}", get(session))
        .route("/api/sessions/{id}/recording", get(recording))
        .route("/api/sessions/{id}/comments", post(marks::comment))
        .route("/api/sessions/{id}/reference", put(marks::reference))
        .route("/api/references", get(marks::references))
        .route("/api/sessions/{id}/ratings", get(marks::ratings))
        .route("/api/sessions/{id}/rating", put(marks::rate))
        .route("/api/cohorts/{cohort}/agreement", get(marks::agreement))
        .route("/api/trainees", get(trainees::list))
        .route("/api/trainees/{id}", delete(erase).get(trainees::page))
        .route("/api/board", get(crate::boards::review_board))
        .route("/api/exports", get(crate::exports::export))
        .route("/api/trainees/{id}/cohort", any(rosters_at_stations))
}

/// The roster's routes: rosters are the stations' (the hub takes each attempt's cohort as its
/// station sent it), so 501 with a sentence saying where to place a trainee.
async fn rosters_at_stations() -> ApiError {
    ApiError::new(
        StatusCode::NOT_IMPLEMENTED,
        "rosters are kept by each station: add the cohort or place the trainee there, and \
            their next attempts reach the hub in it",
    )
    .code("not_on_hub")
}

/// The signed-in instructor of a request (a Bearer token or the `tuohy_session` cookie); 401
/// without one.
#[derive(Debug, Clone)]
pub struct Signed(pub Instructor);

impl FromRequestParts<Hub> for Signed {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, hub: &Hub) -> Result<Self, Self::Rejection> {
        let tokens = bearer(&parts.headers)
            .into_iter()
            .chain(cookie(&parts.headers, SESSION_COOKIE));
        for t in tokens {
            if let Some(i) = instructors::by_token(&hub.db, &token_sha256(t)).await? {
                return Ok(Self(i));
            }
        }
        Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "sign in first: the hub's review routes need an instructor's sign-in",
        ))
    }
}

/// The station's view of an instructor: their name and the cohorts they were granted by name.
fn shown(i: &Instructor) -> tuohy_protocol::api::Instructor {
    let mut cohorts: Vec<String> = i.grants.iter().filter_map(|g| g.cohort.clone()).collect();
    cohorts.sort();
    cohorts.dedup();
    tuohy_protocol::api::Instructor {
        id: i.id,
        name: i.name.clone(),
        cohorts,
    }
}

/// An instructor signs in: the station's limits on failures (per address, per name), the
/// password checked on the bounded pool, a 12-hour token in the cookie and the answer.
async fn sign_in(
    State(hub): State<Hub>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    tls: Option<axum::Extension<Tls>>,
    Body(body): Body<MAX_SIGN_IN_BYTES>,
) -> Result<Response, ApiError> {
    let SignIn { name, password } = serde_json::from_slice(&body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!("the body is not the JSON this route takes: {e}"),
        )
    })?;
    let find = async {
        instructors::credentials(&hub.db, &name)
            .await
            .map_err(ApiError::from)
    };
    let id = check_password(
        &hub.limiter,
        &hub.verifier,
        peer.ip(),
        &name,
        password,
        find,
    )
    .await?;
    let token = new_token().map_err(ApiError::internal)?;
    let sha = token_sha256(&token);
    let expires_at_s = crate::now_s() + TOKEN_LIFETIME_S;
    instructors::put_token(&hub.db, &sha, id, expires_at_s).await?;
    let instructor = instructors::by_token(&hub.db, &sha)
        .await?
        .ok_or_else(|| ApiError::internal("the token just kept is not there"))?;
    tracing::info!(instructor = %instructor.name, "instructor signed in to the hub");
    let secure = tls.is_some_and(|t| t.0.0);
    Ok((
        [(
            header::SET_COOKIE,
            set_cookie(SESSION_COOKIE, &token, TOKEN_LIFETIME_S as u64, secure),
        )],
        Json(SignedIn {
            token,
            instructor: shown(&instructor),
            expires_at_s,
        }),
    )
        .into_response())
}

/// Signs out: the request's tokens are forgotten and the cookie cleared.
async fn sign_out(
    State(hub): State<Hub>,
    tls: Option<axum::Extension<Tls>>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    for t in bearer(&headers)
        .into_iter()
        .chain(cookie(&headers, SESSION_COOKIE))
    {
        instructors::revoke_token(&hub.db, &token_sha256(t)).await?;
    }
    let secure = tls.is_some_and(|t| t.0.0);
    Ok((
        StatusCode::NO_CONTENT,
        [(
            header::SET_COOKIE,
            set_cookie(SESSION_COOKIE, "", 0, secure),
        )],
    )
        .into_response())
}

async fn me(Signed(i): Signed) -> Json<Me> {
    Json(Me::Instructor {
        instructor: shown(&i),
        hub: true,
    })
}

/// The cohorts of the attempts within the instructor's grants, by name.
async fn cohorts(State(hub): State<Hub>, Signed(i): Signed) -> Result<Json<Vec<String>>, ApiError> {
    let client = hub.db.get().await.map_err(db)?;
    let rows = client
        .query(
            &format!(
                "SELECT DISTINCT a.cohort FROM attempts a WHERE {} ORDER BY a.cohort",
                within_grants("$1", false)
            ),
            &[&i.id],
        )
        .await
        .map_err(db)?;
    Ok(Json(rows.iter().map(|r| r.get(0)).collect()))
}

/// `/api/sessions`' filters, as on a station.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SessionsParams {
    /// One trainee's (the hub's id)
    trainee: Option<i64>,
    /// One mode's
    mode: Option<String>,
    /// success, failed, dural_puncture, running, ended or interrupted
    outcome: Option<String>,
    /// Started at or after, Unix seconds
    from: Option<f64>,
    /// Started before, Unix seconds
    to: Option<f64>,
    /// Older than this session (paging)
    before: Option<i64>,
    /// At most this many (1-1000, default 100)
    limit: Option<u32>,
    /// Only the attempts marked as references (`/api/references` asks for these)
    #[serde(skip)]
    #[param(ignore)]
    reference_only: bool,
}

impl SessionsParams {
    /// The references (of one mode), as many as a station lists.
    pub(crate) fn references(mode: Option<String>) -> Self {
        Self {
            mode,
            limit: Some(1000),
            reference_only: true,
            ..Self::default()
        }
    }
}

/// A mode the trainer has: 422 with the modes otherwise.
fn known_mode(mode: &str) -> Result<(), ApiError> {
    use tuohy_server::MODES;
    if MODES.contains(&mode) {
        Ok(())
    } else {
        Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!("mode `{mode}` is not one of {}", MODES.join(", ")),
        ))
    }
}

const ATTEMPT_OUTCOMES: [&str; 3] = ["success", "failed", "dural_puncture"];
/// A session's outcomes, as a station's list filters them. `running` is one: the hub holds no
/// running attempt (a station sends an attempt once it is over), so it lists none.
const SESSION_OUTCOMES: [&str; 3] = ["ended", "interrupted", "running"];

/// The columns of an attempt as the review routes read it.
pub(crate) const COLUMNS: &str = "a.seq, a.uuid, a.metadata->>'trainee' AS trainee, a.trainee_id, \
    a.mode, a.level, a.outcome, a.attempt_outcome, a.score, a.started_at_s, a.ended_at_s, \
    a.recording_confirmed_at IS NOT NULL AS confirmed, a.reference, \
    (SELECT count(*) FROM comments c WHERE c.attempt_uuid = a.uuid) AS comments, \
    a.metadata->'patient' AS patient, a.metadata->'options' AS options";

fn row_of(r: &tokio_postgres::Row) -> SessionRow {
    let uuid: uuid::Uuid = r.get("uuid");
    SessionRow {
        id: r.get("seq"),
        trainee: r.get("trainee"),
        mode: r.get("mode"),
        outcome: r.get("outcome"),
        started_at_s: r.get("started_at_s"),
        ended_at_s: Some(r.get("ended_at_s")),
        // As the station sent them; null from a station older than that, as for an imported
        // session.
        patient: r
            .get::<_, Option<serde_json::Value>>("patient")
            .unwrap_or_default(),
        options: r
            .get::<_, Option<serde_json::Value>>("options")
            .unwrap_or_default(),
        recording: format!("{uuid}.mcap"),
        score: r.get("score"),
        attempt_outcome: r.get("attempt_outcome"),
        dropped_samples: None,
    }
}

fn listed(r: &tokio_postgres::Row) -> SessionListed {
    let session = row_of(r);
    SessionListed {
        trainee_id: r.get("trainee_id"),
        display: session.trainee.clone(),
        difficulty: r.get("level"),
        reference: r.get("reference"),
        comments: r.get("comments"),
        session,
    }
}

/// The attempts within the instructor's grants, newest start first, filtered.
async fn sessions(
    State(hub): State<Hub>,
    Signed(i): Signed,
    QueryParams(q): QueryParams<SessionsParams>,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    find(&hub, &i, q).await
}

/// The attempts within the instructor's grants that `q` asks for, newest start first; the
/// listing audited.
pub(crate) async fn find(
    hub: &Hub,
    i: &Instructor,
    q: SessionsParams,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let limit = i64::from(q.limit.unwrap_or(100));
    if !(1..=1000).contains(&limit) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "limit must be 1 to 1000",
        ));
    }
    if let Some(m) = &q.mode {
        known_mode(m)?;
    }
    let (attempt_outcome, outcome) = match q.outcome.as_deref() {
        None => (None, None),
        Some(o) if ATTEMPT_OUTCOMES.contains(&o) => (Some(o), None),
        Some(o) if SESSION_OUTCOMES.contains(&o) => (None, Some(o)),
        Some(o) => {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!(
                    "outcome `{o}` is not one of {}",
                    [ATTEMPT_OUTCOMES.as_slice(), SESSION_OUTCOMES.as_slice()]
                        .concat()
                        .join(", ")
                ),
            ));
        }
    };
    let sql = format!(
        "SELECT {COLUMNS} FROM attempts a WHERE {} \
            AND ($2::bigint IS NULL OR a.trainee_id = $2) \
            AND ($3::text IS NULL OR a.mode = $3) \
            AND ($4::text IS NULL OR a.attempt_outcome = $4) \
            AND ($5::text IS NULL OR a.outcome = $5) \
            AND ($6::float8 IS NULL OR a.started_at_s >= $6) \
            AND ($7::float8 IS NULL OR a.started_at_s < $7) \
            AND ($8::bigint IS NULL OR (a.started_at_s, a.seq) < \
                (SELECT b.started_at_s, b.seq FROM attempts b WHERE b.seq = $8 AND {})) \
            AND (NOT $10 OR a.reference) \
            ORDER BY a.started_at_s DESC, a.seq DESC LIMIT $9",
        within_grants("$1", false),
        crate::instructors::within_grants_of("b", "$1", false)
    );
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let rows = tx
        .query(
            &sql,
            &[
                &i.id,
                &q.trainee,
                &q.mode,
                &attempt_outcome,
                &outcome,
                &q.from,
                &q.to,
                &q.before,
                &limit,
                &q.reference_only,
            ],
        )
        .await
        .map_err(db)?;
    crate::identity::audit(
        &tx,
        &i.actor(),
        "attempts.list",
        "attempts",
        serde_json::json!({
            "shown": rows.len(), "trainee": q.trainee, "mode": q.mode, "outcome": q.outcome,
            "from": q.from, "to": q.to, "before": q.before, "references": q.reference_only,
        }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(Json(rows.iter().map(listed).collect()))
}

fn session_id(id: &str) -> Result<i64, ApiError> {
    id.parse::<i64>().ok().filter(|n| *n > 0).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no session {id:?}: a session's id is a whole number"),
        )
    })
}

/// What an instructor does with an attempt, as the audit log says it.
#[derive(Debug, Clone, Copy)]
enum Look {
    /// Its page (`attempt.view`), audited each time.
    View,
    /// Its recording (`attempt.recording`). The player reads it in many ranges, so a reading is
    /// audited once per instructor and attempt within [`READING_S`].
    Reading,
}

/// How long one audited reading of a recording covers the same instructor's further ranges of
/// it, s. Ours: a player reads a recording within seconds; a later reading is audited again.
pub const READING_S: f64 = 600.0;

/// Reads `columns` of session `id` (as the route's path has it) where it is within the
/// instructor's grants (404 otherwise, as for one that does not exist), and writes the look to
/// the audit log in the same transaction.
async fn look(
    hub: &Hub,
    i: &Instructor,
    id: &str,
    columns: &str,
    what: Look,
) -> Result<tokio_postgres::Row, ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let row = within(&tx, i, id, columns).await?;
    let uuid: uuid::Uuid = row.get("uuid");
    let (actor, target) = (i.actor(), format!("attempt:{uuid}"));
    match what {
        Look::View => {
            crate::identity::audit(&tx, &actor, "attempt.view", &target, serde_json::json!({}))
                .await?;
        }
        Look::Reading => {
            tx.execute(
                "INSERT INTO audit_events (actor, action, target) \
                    SELECT $1, 'attempt.recording', $2 WHERE NOT EXISTS ( \
                        SELECT 1 FROM audit_events WHERE target = $2 AND actor = $1 \
                        AND action = 'attempt.recording' \
                        AND at > now() - make_interval(secs => $3))",
                &[&actor, &target, &READING_S],
            )
            .await
            .map_err(db)?;
        }
    }
    tx.commit().await.map_err(db)?;
    Ok(row)
}

/// Reads `columns` (an `uuid` among them) of session `id`, as the route's path has it, in `tx`
/// where it is within the instructor's grants: 404 otherwise, as for one that does not exist.
pub(crate) async fn within(
    tx: &tokio_postgres::Transaction<'_>,
    i: &Instructor,
    id: &str,
    columns: &str,
) -> Result<tokio_postgres::Row, ApiError> {
    let id = session_id(id)?;
    tx.query_opt(
        &format!(
            "SELECT {columns} FROM attempts a WHERE a.seq = $2 AND {}",
            within_grants("$1", false)
        ),
        &[&i.id, &id],
    )
    .await
    .map_err(db)?
    .ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no session {id} within your grants"),
        )
    })
}

/// The challenges of a summary as a station lists them: completed, failed, then missed.
fn challenges(summary: Option<&serde_json::Value>) -> Vec<ChallengeRow> {
    let Some(summary) = summary else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for status in ["completed", "failed", "missed"] {
        let Some(list) = summary.get(status).and_then(|l| l.as_array()) else {
            continue;
        };
        for c in list {
            let text = |k: &str| c.get(k).and_then(|v| v.as_str()).map(str::to_owned);
            out.push(ChallengeRow {
                challenge: text("id").unwrap_or_default(),
                name: text("name").unwrap_or_default(),
                step: text("step").unwrap_or_default(),
                points: c
                    .get("points")
                    .and_then(serde_json::Value::as_i64)
                    .unwrap_or(0),
                status: status.to_owned(),
                detail: text("reason"),
            });
        }
    }
    out
}

/// One attempt within the instructor's grants, with its summary and challenges (its events are
/// in its recording, which the player reads).
async fn session(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
) -> Result<Json<SessionDetail>, ApiError> {
    let row = look(
        &hub,
        &i,
        &id,
        &format!("{COLUMNS}, a.metadata->'summary' AS summary"),
        Look::View,
    )
    .await?;
    let summary: Option<serde_json::Value> = row
        .get::<_, Option<serde_json::Value>>("summary")
        .filter(|s| !s.is_null());
    let client = hub.db.get().await.map_err(db)?;
    let comments = marks::comments_of(&client, row.get("uuid")).await?;
    Ok(Json(SessionDetail {
        session: row_of(&row),
        events: Vec::new(),
        challenges: challenges(summary.as_ref()),
        summary,
        comments,
        reference: row.get("reference"),
        difficulty: row.get("level"),
    }))
}

/// An attempt's recording, from the object store, once the hub has it whole.
async fn recording(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let row = look(
        &hub,
        &i,
        &id,
        "a.uuid, a.recording_key, a.recording_size, a.recording_sha256",
        Look::Reading,
    )
    .await?;
    let Some(key) = row.get::<_, Option<String>>("recording_key") else {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("session {id}'s recording is not on the hub yet (its station is sending it)"),
        ));
    };
    let size = u64::try_from(row.get::<_, i64>("recording_size")).unwrap_or(0);
    let sha: Vec<u8> = row.get("recording_sha256");
    let range = match byte_range(headers.get(header::RANGE), size) {
        Ok(r) => r,
        Err(()) => {
            let mut r = ApiError::new(
                StatusCode::RANGE_NOT_SATISFIABLE,
                format!("the range is not within the recording's {size} bytes"),
            )
            .code("invalid")
            .into_response();
            if let Ok(v) = header::HeaderValue::from_str(&format!("bytes */{size}")) {
                r.headers_mut().insert(header::CONTENT_RANGE, v);
            }
            return Ok(r);
        }
    };
    let options = object_store::GetOptions {
        range: range.clone().map(object_store::GetRange::Bounded),
        ..Default::default()
    };
    let got = hub
        .objects
        .get_opts(&object_store::path::Path::from(key), options)
        .await
        .map_err(db)?;
    let mut headers = vec![
        (header::CONTENT_TYPE, "application/octet-stream".to_owned()),
        (header::ACCEPT_RANGES, "bytes".to_owned()),
        (
            header::HeaderName::from_static(tuohy_protocol::hub::RECORDING_SHA256),
            crate::hex(&sha),
        ),
        (
            header::HeaderName::from_static("x-tuohy-recording"),
            "finished".to_owned(),
        ),
    ];
    let status = match &range {
        Some(r) => {
            headers.push((header::CONTENT_LENGTH, (r.end - r.start).to_string()));
            headers.push((
                header::CONTENT_RANGE,
                format!("bytes {}-{}/{size}", r.start, r.end - 1),
            ));
            StatusCode::PARTIAL_CONTENT
        }
        None => {
            headers.push((header::CONTENT_LENGTH, size.to_string()));
            StatusCode::OK
        }
    };
    let mut response = (status, axum::body::Body::from_stream(got.into_stream())).into_response();
    for (name, value) in headers {
        if let Ok(v) = header::HeaderValue::from_str(&value) {
            response.headers_mut().insert(name, v);
        }
    }
    Ok(response)
}

/// The bytes a `Range` header asks for within `size` (one range: `a-b`, `a-` or `-n`), `None`
/// for the whole (no header, or a form this route does not serve in part, such as several
/// ranges: answered whole, as HTTP allows); `Err` when it is not within the recording (416).
fn byte_range(
    header: Option<&header::HeaderValue>,
    size: u64,
) -> Result<Option<std::ops::Range<u64>>, ()> {
    let Some(spec) = header
        .and_then(|h| h.to_str().ok())
        .and_then(|h| h.trim().strip_prefix("bytes="))
    else {
        return Ok(None);
    };
    let Some((first, last)) = spec.trim().split_once('-') else {
        return Ok(None);
    };
    if spec.contains(',') {
        return Ok(None);
    }
    let number = |s: &str| s.trim().parse::<u64>().ok();
    let range = match (first.trim().is_empty(), last.trim().is_empty()) {
        // The last n bytes.
        (true, false) => match number(last) {
            Some(n) if n > 0 && size > 0 => size.saturating_sub(n)..size,
            Some(_) => return Err(()),
            None => return Ok(None),
        },
        (false, _) => {
            let (Some(a), b) = (number(first), number(last)) else {
                return Ok(None);
            };
            let end = match b {
                Some(b) if b < a => return Ok(None),
                Some(b) => b.saturating_add(1).min(size),
                None if last.trim().is_empty() => size,
                None => return Ok(None),
            };
            if a >= size {
                return Err(());
            }
            a..end
        }
        (true, true) => return Ok(None),
    };
    Ok(Some(range))
}

/// An admin erases a trainee (the hub's id): every attempt, recording and name, as `tuohy hub
/// erase` does, and audited the same way. Only where every attempt of the trainee is within the
/// admin's admin grants (403 otherwise, saying so); 404 where none is within any of their grants.
async fn erase(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let trainee = id.parse::<i64>().map_err(|_| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no trainee {id:?}: a trainee's id is a whole number"),
        )
    })?;
    let client = hub.db.get().await.map_err(db)?;
    let counts = client
        .query_one(
            &format!(
                "SELECT count(*), count(*) FILTER (WHERE {}), count(*) FILTER (WHERE {}) \
                    FROM attempts a WHERE a.trainee_id = $2",
                within_grants("$1", false),
                within_grants("$1", true)
            ),
            &[&i.id, &trainee],
        )
        .await
        .map_err(db)?;
    let (all, seen, erasable): (i64, i64, i64) = (counts.get(0), counts.get(1), counts.get(2));
    if seen == 0 {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no trainee {trainee} within your grants"),
        ));
    }
    if erasable < all {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            format!(
                "trainee {trainee} has {} of {all} attempts outside your admin grants: an admin of \
                    every site and cohort they trained in erases them, or `tuohy hub erase`",
                all - erasable
            ),
        ));
    }
    drop(client);
    let d = crate::retention::erase_trainee_id(&hub, trainee, &i.actor()).await?;
    tracing::info!(trainee, by = %i.name, attempts = d.attempts, "a trainee was erased");
    Ok(Json(serde_json::json!({
        "attempts": d.attempts, "recordings": d.recordings,
    })))
}

#[cfg(test)]
mod tests {
    use super::byte_range;
    use axum::http::HeaderValue;

    fn range(h: &str, size: u64) -> Result<Option<std::ops::Range<u64>>, ()> {
        byte_range(Some(&HeaderValue::from_str(h).unwrap()), size)
    }

    #[test]
    fn a_range_header_is_read_as_the_player_sends_it() {
        assert_eq!(byte_range(None, 100), Ok(None));
        assert_eq!(range("bytes=0-0", 100), Ok(Some(0..1)));
        assert_eq!(range("bytes=10-19", 100), Ok(Some(10..20)));
        // Past the end: what there is.
        assert_eq!(range("bytes=90-200", 100), Ok(Some(90..100)));
        assert_eq!(range("bytes=90-", 100), Ok(Some(90..100)));
        assert_eq!(range("bytes=-10", 100), Ok(Some(90..100)));
        assert_eq!(range("bytes=-500", 100), Ok(Some(0..100)));
        // Not within the recording: 416.
        assert_eq!(range("bytes=100-", 100), Err(()));
        assert_eq!(range("bytes=-0", 100), Err(()));
        assert_eq!(range("bytes=0-0", 0), Err(()));
        // Forms answered whole.
        assert_eq!(range("bytes=0-1,5-9", 100), Ok(None));
        assert_eq!(range("bytes=9-5", 100), Ok(None));
        assert_eq!(range("lines=1-2", 100), Ok(None));
        assert_eq!(range("bytes=x-2", 100), Ok(None));
    }
}
