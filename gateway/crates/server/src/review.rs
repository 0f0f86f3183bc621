//! The review routes (`docs/review.md`): boards, trainees' pages with their CUSUM, cohorts, the
//! sessions list, a session with its comments, comments and reference marks. Every handler
//! takes the [`Auth`] principal and asks the store within its [`crate::store::Scope`]; what is
//! out of reach is 404, as if it did not exist. No SQL here, and no decision about passwords or tokens.

use std::collections::HashMap;
use std::str::FromStr;

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

use crate::App;
use crate::auth::Auth;
use crate::http::{ApiError, Body};
use crate::store::{
    Attempt, Board, BoardQuery, Comment, Period, Principal, SessionDetail, SessionFilter,
    SessionListed, Trainee, TraineeListed, now_s, week_start_s,
};

/// The trainer's modes, as boards name them.
pub const MODES: [&str; 4] = [
    "tutorial",
    "local_anaesthesia",
    "needle_insertion",
    "full_procedure",
];
/// The difficulty levels (`tuohy_trainer::Difficulty::level`).
pub const DIFFICULTIES: [&str; 3] = ["guided", "reduced", "unaided"];
/// The outcomes `/api/sessions?outcome=` takes: an attempt's, or a session's.
pub const OUTCOMES: [&str; 6] = [
    "success",
    "failed",
    "dural_puncture",
    "running",
    "interrupted",
    "ended",
];

type Q = Query<HashMap<String, String>>;

fn invalid(message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, message)
}

fn not_found(message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, message)
}

/// A query parameter parsed, if given; 422 with its name when it does not parse.
fn param<T: FromStr>(
    q: &HashMap<String, String>,
    key: &str,
    what: &str,
) -> Result<Option<T>, ApiError> {
    q.get(key)
        .map(|raw| {
            raw.parse::<T>()
                .map_err(|_| invalid(format!("{key} `{raw}` is not {what}")))
        })
        .transpose()
}

fn one_of(
    q: &HashMap<String, String>,
    key: &str,
    allowed: &[&str],
) -> Result<Option<String>, ApiError> {
    match q.get(key) {
        None => Ok(None),
        Some(v) if allowed.contains(&v.as_str()) => Ok(Some(v.clone())),
        Some(v) => Err(invalid(format!(
            "{key} `{v}` is not one of {}",
            allowed.join(", ")
        ))),
    }
}

fn limit(q: &HashMap<String, String>, max: u32, default: u32) -> Result<u32, ApiError> {
    match param::<u32>(q, "limit", "a whole number")? {
        None => Ok(default),
        Some(l) if (1..=max).contains(&l) => Ok(l),
        Some(l) => Err(invalid(format!("limit `{l}` must be 1 to {max}"))),
    }
}

/// A path's id: 400 when it is not a positive whole number.
pub(crate) fn path_id(raw: &str, what: &str) -> Result<i64, ApiError> {
    raw.parse::<i64>().ok().filter(|id| *id > 0).ok_or_else(|| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!("{what} id `{raw}` is not a positive whole number"),
        )
    })
}

/// The session `raw` names, if the principal may see it: 404 otherwise, whether or not it
/// exists.
pub(crate) fn visible_session(
    app: &App,
    p: &Principal,
    raw: &str,
) -> Result<SessionDetail, ApiError> {
    let id = path_id(raw, "session")?;
    let store = app.station().store();
    let missing = || not_found(format!("no session {id}"));
    if !store
        .session_visible(id, &p.scope())
        .map_err(ApiError::internal)?
    {
        return Err(missing());
    }
    store
        .session(id)
        .map_err(ApiError::internal)?
        .ok_or_else(missing)
}

fn instructor_only(p: &Principal, what: &str) -> Result<i64, ApiError> {
    match p {
        Principal::Instructor(i) => Ok(i.id),
        Principal::Trainee(_) => Err(ApiError::new(
            StatusCode::FORBIDDEN,
            format!("only instructors {what}"),
        )),
    }
}

/// The cohort a principal asks about: their own (a trainee) or one of theirs (an instructor,
/// their first by default); any other is 404.
fn cohort_of(p: &Principal, asked: Option<&String>) -> Result<String, ApiError> {
    match (p, asked) {
        (Principal::Trainee(t), None) => Ok(t.cohort.clone()),
        (Principal::Trainee(t), Some(c)) if *c == t.cohort => Ok(c.clone()),
        (Principal::Instructor(i), None) => {
            i.cohorts.first().cloned().ok_or_else(|| {
                not_found("you have no cohorts: ask for one with tuohy instructor add")
            })
        }
        (Principal::Instructor(i), Some(c)) if i.cohorts.contains(c) => Ok(c.clone()),
        (_, Some(c)) => Err(not_found(format!("no cohort `{c}`"))),
    }
}

/// The cohorts the principal may see.
#[utoipa::path(
    get,
    path = "/api/cohorts",
    responses(
        (status = 200, description = "Cohort names", body = Vec<String>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
    )
)]
pub async fn cohorts(Auth(p): Auth) -> Json<Vec<String>> {
    Json(match p {
        Principal::Instructor(i) => i.cohorts,
        Principal::Trainee(t) => vec![t.cohort],
    })
}

/// `/api/board`'s answer.
#[derive(Serialize, utoipa::ToSchema)]
pub struct BoardBody {
    /// The mode.
    mode: String,
    /// The difficulty level.
    difficulty: String,
    /// `all` or `week`.
    period: &'static str,
    /// The cohort.
    cohort: String,
    /// The week's Monday 00:00 UTC, Unix seconds (null for `all`).
    week_start_s: Option<i64>,
    /// The ranked board.
    #[serde(flatten)]
    board: Board,
}

/// A board: each trainee's best for a mode, difficulty and cohort, all time or one week.
#[utoipa::path(
    get,
    path = "/api/board",
    params(
        ("mode" = String, Query, description = "tutorial, local_anaesthesia, needle_insertion or full_procedure"),
        ("difficulty" = Option<String>, Query, description = "guided (default), reduced or unaided"),
        ("period" = Option<String>, Query, description = "all (default) or week"),
        ("week" = Option<i64>, Query, description = "A time in the week, Unix seconds (default now)"),
        ("cohort" = Option<String>, Query, description = "Default the trainee's, or the instructor's first"),
        ("limit" = Option<u32>, Query, description = "Top rows, 1-50 (default 10)"),
    ),
    responses(
        (status = 200, description = "The board", body = BoardBody),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 404, description = "A cohort out of reach", body = crate::http::ErrorBody),
        (status = 422, description = "A bad parameter", body = crate::http::ErrorBody),
    )
)]
pub async fn board(
    State(app): State<App>,
    Auth(p): Auth,
    Query(q): Q,
) -> Result<Json<BoardBody>, ApiError> {
    let mode = one_of(&q, "mode", &MODES)?.ok_or_else(|| invalid("mode is required"))?;
    let difficulty = one_of(&q, "difficulty", &DIFFICULTIES)?.unwrap_or_else(|| "guided".into());
    let week = one_of(&q, "period", &["all", "week"])?.is_some_and(|p| p == "week");
    let limit = limit(&q, 50, 10)?;
    let cohort = cohort_of(&p, q.get("cohort"))?;
    let period = if week {
        let t = param::<i64>(&q, "week", "a whole number of seconds")?.unwrap_or(now_s() as i64);
        Period::Week {
            start_s: week_start_s(t),
        }
    } else {
        Period::All
    };
    let me = match &p {
        Principal::Trainee(t) => Some(t.id),
        Principal::Instructor(_) => None,
    };
    let board = app
        .station()
        .store()
        .board(&BoardQuery {
            mode: mode.clone(),
            difficulty: difficulty.clone(),
            cohort: cohort.clone(),
            period,
            limit: limit as usize,
            me,
        })
        .map_err(ApiError::internal)?;
    Ok(Json(BoardBody {
        mode,
        difficulty,
        period: if week { "week" } else { "all" },
        cohort,
        week_start_s: match period {
            Period::Week { start_s } => Some(start_s),
            Period::All => None,
        },
        board,
    }))
}

/// The trainees within reach: an instructor's cohorts (or one of them), or the trainee themself.
#[utoipa::path(
    get,
    path = "/api/trainees",
    params(("cohort" = Option<String>, Query, description = "One of the instructor's cohorts")),
    responses(
        (status = 200, description = "The trainees, by name", body = Vec<TraineeListed>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 404, description = "A cohort out of reach", body = crate::http::ErrorBody),
    )
)]
pub async fn trainees(
    State(app): State<App>,
    Auth(p): Auth,
    Query(q): Q,
) -> Result<Json<Vec<TraineeListed>>, ApiError> {
    let cohort = match q.get("cohort") {
        Some(c) => Some(cohort_of(&p, Some(c))?),
        None => None,
    };
    app.station()
        .store()
        .trainees(&p.scope(), cohort.as_deref())
        .map(Json)
        .map_err(ApiError::internal)
}

/// A trainee's page.
#[derive(Serialize, utoipa::ToSchema)]
pub struct TraineePage {
    /// The trainee.
    trainee: Trainee,
    /// Title, badges, total.
    #[schema(value_type = Object)]
    status: tuohy_trainer::Status,
    /// Their ended sessions, oldest first.
    attempts: Vec<Attempt>,
    /// The CUSUM of their successes and failures.
    #[schema(value_type = Object)]
    cusum: tuohy_trainer::Cusum,
}

/// A trainee's page: standing, attempts with metrics, and the learning curve's CUSUM.
#[utoipa::path(
    get,
    path = "/api/trainees/{id}",
    params(
        ("id" = i64, Path, description = "The trainee's id"),
        ("p0" = Option<f64>, Query, description = "Acceptable failure rate (0.2)"),
        ("p1" = Option<f64>, Query, description = "Unacceptable failure rate (0.35)"),
        ("alpha" = Option<f64>, Query, description = "Type I error (0.05)"),
        ("beta" = Option<f64>, Query, description = "Type II error (0.2)"),
    ),
    responses(
        (status = 200, description = "The page", body = TraineePage),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 404, description = "No such trainee within reach", body = crate::http::ErrorBody),
        (status = 422, description = "CUSUM parameters out of range", body = crate::http::ErrorBody),
    )
)]
pub async fn trainee(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
    Query(q): Q,
) -> Result<Json<TraineePage>, ApiError> {
    let id = path_id(&raw, "trainee")?;
    let d = tuohy_trainer::CusumParams::default();
    let params = tuohy_trainer::CusumParams {
        p0: param(&q, "p0", "a number")?.unwrap_or(d.p0),
        p1: param(&q, "p1", "a number")?.unwrap_or(d.p1),
        alpha: param(&q, "alpha", "a number")?.unwrap_or(d.alpha),
        beta: param(&q, "beta", "a number")?.unwrap_or(d.beta),
    };
    params.check().map_err(|e| invalid(e.to_string()))?;
    let store = app.station().store();
    let missing = || not_found(format!("no trainee {id}"));
    let trainee = store
        .trainee(id)
        .map_err(ApiError::internal)?
        .ok_or_else(missing)?;
    let reach = match &p {
        Principal::Instructor(i) => i.cohorts.contains(&trainee.cohort),
        Principal::Trainee(t) => t.id == trainee.id,
    };
    if !reach {
        return Err(missing());
    }
    let attempts = store.attempts_of(id).map_err(ApiError::internal)?;
    let successes: Vec<bool> = attempts.iter().map(|a| a.success).collect();
    let cusum = tuohy_trainer::cusum(params, &successes).map_err(|e| invalid(e.to_string()))?;
    Ok(Json(TraineePage {
        status: store.status_of(id).map_err(ApiError::internal)?,
        trainee,
        attempts,
        cusum,
    }))
}

/// Sessions within reach, newest first, filtered.
#[utoipa::path(
    get,
    path = "/api/sessions",
    params(
        ("trainee" = Option<i64>, Query, description = "One trainee's"),
        ("mode" = Option<String>, Query, description = "One mode's"),
        ("outcome" = Option<String>, Query, description = "success, failed, dural_puncture, running, interrupted or ended"),
        ("from" = Option<f64>, Query, description = "Started at or after, Unix seconds"),
        ("to" = Option<f64>, Query, description = "Started before, Unix seconds"),
        ("before" = Option<i64>, Query, description = "Older than this session (paging)"),
        ("limit" = Option<u32>, Query, description = "At most this many (1-1000, default 100)"),
    ),
    responses(
        (status = 200, description = "The sessions", body = Vec<SessionListed>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 422, description = "A bad filter", body = crate::http::ErrorBody),
    )
)]
pub async fn sessions(
    State(app): State<App>,
    Auth(p): Auth,
    Query(q): Q,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let filter = SessionFilter {
        trainee: param(&q, "trainee", "a trainee's id")?,
        mode: one_of(&q, "mode", &MODES)?,
        outcome: one_of(&q, "outcome", &OUTCOMES)?,
        from_s: param(&q, "from", "a number of seconds")?,
        to_s: param(&q, "to", "a number of seconds")?,
        reference_only: false,
        before: param(&q, "before", "a session's id")?,
        limit: limit(&q, 1000, 100)?,
    };
    app.station()
        .store()
        .find_sessions(&filter, &p.scope())
        .map(Json)
        .map_err(ApiError::internal)
}

/// The reference attempts within reach (an instructor's cohorts; a trainee's cohort).
#[utoipa::path(
    get,
    path = "/api/references",
    params(("mode" = Option<String>, Query, description = "One mode's")),
    responses(
        (status = 200, description = "Reference attempts, newest first", body = Vec<SessionListed>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
    )
)]
pub async fn references(
    State(app): State<App>,
    Auth(p): Auth,
    Query(q): Q,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let filter = SessionFilter {
        mode: one_of(&q, "mode", &MODES)?,
        reference_only: true,
        limit: 1000,
        ..SessionFilter::default()
    };
    app.station()
        .store()
        .find_sessions(&filter, &p.scope())
        .map(Json)
        .map_err(ApiError::internal)
}

/// One session with its events, challenges, summary, comments and reference mark.
#[utoipa::path(
    get,
    path = "/api/sessions/{id}",
    params(("id" = i64, Path, description = "The session's id")),
    responses(
        (status = 200, description = "The session", body = SessionDetail),
        (status = 400, description = "Not an id", body = crate::http::ErrorBody),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 404, description = "No such session within reach", body = crate::http::ErrorBody),
    )
)]
pub async fn session(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
) -> Result<Json<SessionDetail>, ApiError> {
    visible_session(&app, &p, &raw).map(Json)
}

/// `POST /api/sessions/{id}/comments`'s body.
#[derive(Deserialize, utoipa::ToSchema)]
pub struct NewComment {
    /// 1 to 2,000 characters.
    text: String,
}

/// The most characters a comment may have.
pub const MAX_COMMENT_CHARS: usize = 2000;
/// The largest comment body, bytes: 2,000 characters, each escaped in JSON, fit.
pub const MAX_COMMENT_BYTES: usize = 32 * 1024;

/// An instructor comments on an attempt.
#[utoipa::path(
    post,
    path = "/api/sessions/{id}/comments",
    params(("id" = i64, Path, description = "The session's id")),
    request_body = NewComment,
    responses(
        (status = 201, description = "The comment", body = Comment),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "Not an instructor", body = crate::http::ErrorBody),
        (status = 404, description = "No such session within reach", body = crate::http::ErrorBody),
        (status = 413, description = "A body over 32 kB", body = crate::http::ErrorBody),
        (status = 422, description = "Empty, longer than 2,000 characters, or with control characters other than line breaks and tabs", body = crate::http::ErrorBody),
    )
)]
pub async fn comment(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
    Body(body): Body<MAX_COMMENT_BYTES>,
) -> Result<(StatusCode, Json<Comment>), ApiError> {
    let instructor = instructor_only(&p, "comment")?;
    let session = visible_session(&app, &p, &raw)?;
    let NewComment { text } = serde_json::from_slice(&body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!("the body must be {{\"text\": \"...\"}}: {e}"),
        )
    })?;
    let text = text.trim();
    if text.is_empty() || text.chars().count() > MAX_COMMENT_CHARS {
        return Err(invalid(format!(
            "a comment has 1 to {MAX_COMMENT_CHARS} characters"
        )));
    }
    // Line breaks and tabs are text; other control characters (NUL, terminal escapes) are
    // refused, and so are the bidirectional controls, which make text read in another order
    // than it is stored. HTML is kept as typed: it is text, and the web app shows it as text
    // (`textContent`), never as markup.
    if let Some(c) = text
        .chars()
        .find(|c| (c.is_control() && !matches!(c, '\n' | '\t')) || is_bidi_control(*c))
    {
        return Err(invalid(format!(
            "a comment may not contain the control character U+{:04X}",
            u32::from(c)
        )));
    }
    app.station()
        .store()
        .add_comment(session.session.id, instructor, text)
        .map(|c| (StatusCode::CREATED, Json(c)))
        .map_err(ApiError::internal)
}

/// Unicode's bidirectional controls (embeddings, overrides, isolates): invisible, and they make
/// text read in another order than it is stored.
fn is_bidi_control(c: char) -> bool {
    matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200E}' | '\u{200F}')
}

/// `PUT /api/sessions/{id}/reference`'s body and answer.
#[derive(Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReferenceMark {
    /// Whether the attempt is a reference (a ghost to compare with).
    reference: bool,
}

/// An instructor marks an attempt as a reference, or unmarks it.
#[utoipa::path(
    put,
    path = "/api/sessions/{id}/reference",
    params(("id" = i64, Path, description = "The session's id")),
    request_body = ReferenceMark,
    responses(
        (status = 200, description = "Marked", body = ReferenceMark),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "Not an instructor", body = crate::http::ErrorBody),
        (status = 404, description = "No such session within reach", body = crate::http::ErrorBody),
    )
)]
pub async fn reference(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
    Body(body): Body<1024>,
) -> Result<Json<ReferenceMark>, ApiError> {
    instructor_only(&p, "mark references")?;
    let session = visible_session(&app, &p, &raw)?;
    let ReferenceMark { reference } = serde_json::from_slice(&body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!("the body must be {{\"reference\": true|false}}: {e}"),
        )
    })?;
    app.station()
        .store()
        .set_reference(session.session.id, reference)
        .map_err(ApiError::internal)?;
    Ok(Json(ReferenceMark { reference }))
}
