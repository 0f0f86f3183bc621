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
use axum::routing::{delete, get, post};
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
use crate::{Failure, Hub};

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

fn db(e: impl Into<Failure>) -> ApiError {
    ApiError::from(e.into())
}

/// The routes of the review pages.
pub fn routes() -> Router<Hub> {
    Router::new()
        .route("/api/auth/sign-in", post(sign_in))
        .route("/api/auth/sign-out", post(sign_out))
        .route("/api/auth/me", get(me))
        .route("/api/cohorts", get(cohorts))
        .route("/api/sessions", get(sessions))
        .route("/api/sessions/{id}", get(session))
        .route("/api/sessions/{id}/recording", get(recording))
        .route("/api/trainees/{id}", delete(erase))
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
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SessionsParams {
    /// One trainee's (the hub's id)
    trainee: Option<i64>,
    /// One mode's
    mode: Option<String>,
    /// success, failed, dural_puncture, ended or interrupted
    outcome: Option<String>,
    /// Started at or after, Unix seconds
    from: Option<f64>,
    /// Started before, Unix seconds
    to: Option<f64>,
    /// Older than this session (paging)
    before: Option<i64>,
    /// At most this many (1-1000, default 100)
    limit: Option<u32>,
}

const ATTEMPT_OUTCOMES: [&str; 3] = ["success", "failed", "dural_puncture"];
const SESSION_OUTCOMES: [&str; 2] = ["ended", "interrupted"];

/// The columns of an attempt as the review routes read it.
const COLUMNS: &str = "a.seq, a.uuid, a.metadata->>'trainee' AS trainee, a.trainee_id, a.mode, \
    a.level, a.outcome, a.attempt_outcome, a.score, a.started_at_s, a.ended_at_s, \
    a.recording_confirmed_at IS NOT NULL AS confirmed";

fn row_of(r: &tokio_postgres::Row) -> SessionRow {
    let uuid: uuid::Uuid = r.get("uuid");
    SessionRow {
        id: r.get("seq"),
        trainee: r.get("trainee"),
        mode: r.get("mode"),
        outcome: r.get("outcome"),
        started_at_s: r.get("started_at_s"),
        ended_at_s: Some(r.get("ended_at_s")),
        // A station does not send the patient or the options: as for an imported session.
        patient: serde_json::Value::Null,
        options: serde_json::Value::Null,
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
        reference: false,
        comments: 0,
        session,
    }
}

/// The attempts within the instructor's grants, newest start first, filtered.
async fn sessions(
    State(hub): State<Hub>,
    Signed(i): Signed,
    QueryParams(q): QueryParams<SessionsParams>,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let limit = i64::from(q.limit.unwrap_or(100));
    if !(1..=1000).contains(&limit) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "limit must be 1 to 1000",
        ));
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
                (SELECT b.started_at_s, b.seq FROM attempts b WHERE b.seq = $8)) \
            ORDER BY a.started_at_s DESC, a.seq DESC LIMIT $9",
        within_grants("$1", false)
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
            "from": q.from, "to": q.to, "before": q.before,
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

/// Reads `columns` of session `id` (as the route's path has it) where it is within the
/// instructor's grants (404 otherwise, as for one that does not exist), and writes `action` on it
/// to the audit log in the same transaction.
async fn look(
    hub: &Hub,
    i: &Instructor,
    id: &str,
    columns: &str,
    action: &str,
) -> Result<tokio_postgres::Row, ApiError> {
    let id = session_id(id)?;
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let row = tx
        .query_opt(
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
        })?;
    let uuid: uuid::Uuid = row.get("uuid");
    crate::identity::audit(
        &tx,
        &i.actor(),
        action,
        &format!("attempt:{uuid}"),
        serde_json::json!({}),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(row)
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
        "attempt.view",
    )
    .await?;
    let summary: Option<serde_json::Value> = row
        .get::<_, Option<serde_json::Value>>("summary")
        .filter(|s| !s.is_null());
    Ok(Json(SessionDetail {
        session: row_of(&row),
        events: Vec::new(),
        challenges: challenges(summary.as_ref()),
        summary,
        comments: Vec::new(),
        reference: false,
        difficulty: row.get("level"),
    }))
}

/// An attempt's recording, from the object store, once the hub has it whole.
async fn recording(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    use object_store::ObjectStoreExt as _;
    let row = look(
        &hub,
        &i,
        &id,
        "a.uuid, a.recording_key, a.recording_size, a.recording_sha256",
        "attempt.recording",
    )
    .await?;
    let Some(key) = row.get::<_, Option<String>>("recording_key") else {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("session {id}'s recording is not on the hub yet (its station is sending it)"),
        ));
    };
    let got = hub
        .objects
        .get(&object_store::path::Path::from(key))
        .await
        .map_err(db)?;
    let size: i64 = row.get("recording_size");
    let sha: Vec<u8> = row.get("recording_sha256");
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_owned()),
            (header::CONTENT_LENGTH, size.to_string()),
            (
                header::HeaderName::from_static(tuohy_protocol::hub::RECORDING_SHA256),
                crate::hex(&sha),
            ),
            (
                header::HeaderName::from_static("x-tuohy-recording"),
                "finished".to_owned(),
            ),
        ],
        axum::body::Body::from_stream(got.into_stream()),
    )
        .into_response())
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
