//! The review routes (`docs/review.md`): boards, trainees' pages with their CUSUM, cohorts, the
//! sessions list, a session with its comments, comments and reference marks. Every handler
//! takes the [`Auth`] principal and asks the store within its [`crate::store::Scope`]; what is
//! out of reach is 404, as if it did not exist. No SQL here, and no decision about passwords or tokens.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Deserialize;

use crate::App;
use crate::auth::Auth;
use crate::http::{ApiError, Body};
use crate::params::Params;
use crate::store::{
    BoardQuery, Comment, DEFAULT_COHORT, Instructor, Period, Principal, Scope, SessionDetail,
    SessionFilter, SessionListed, StoreError, TraineeListed, now_s, week_start_s,
};
use tuohy_protocol::api::{
    Agreement, BoardBody, ChecklistItem, CohortChange, NewCohort, NewComment, NewRating, Placement,
    Rating, ReferenceMark, SessionRatings, TraineePage,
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

fn invalid(message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, message)
}

fn not_found(message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, message)
}

/// A word parameter that must be one of `allowed`: 422 with its name otherwise.
pub fn one_of(key: &str, value: String, allowed: &[&str]) -> Result<String, ApiError> {
    if allowed.contains(&value.as_str()) {
        Ok(value)
    } else {
        Err(invalid(format!(
            "{key} `{value}` is not one of {}",
            allowed.join(", ")
        )))
    }
}

/// `limit`, 1 to `max`, `default` when absent.
fn limit(asked: Option<u32>, max: u32, default: u32) -> Result<u32, ApiError> {
    match asked {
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
pub(crate) async fn visible_session(
    app: &App,
    p: &Principal,
    raw: &str,
) -> Result<SessionDetail, ApiError> {
    let id = path_id(raw, "session")?;
    let scope = p.scope();
    app.on_store(move |store| {
        let missing = || not_found(format!("no session {id}"));
        if !store
            .session_visible(id, &scope)
            .map_err(ApiError::internal)?
        {
            return Err(missing());
        }
        store
            .session(id)
            .map_err(ApiError::internal)?
            .ok_or_else(missing)
    })
    .await
}

fn instructor_only(p: &Principal, what: &str) -> Result<i64, ApiError> {
    instructor_of(p, what).map(|i| i.id)
}

/// The instructor asking, or 403 for a trainee: "only instructors {what}".
fn instructor_of<'a>(p: &'a Principal, what: &str) -> Result<&'a Instructor, ApiError> {
    match p {
        Principal::Instructor(i) => Ok(i),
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

/// A store's refusal as the HTTP answer it means: 404 for what is not there, 403 for a rule, 409
/// for a name taken; the rest is the server's fault.
fn store_answer(e: StoreError) -> ApiError {
    match e {
        StoreError::NotFound(m) => not_found(m),
        StoreError::Refused(m) => ApiError::new(StatusCode::FORBIDDEN, m),
        StoreError::Invalid(m) => invalid(m),
        StoreError::Exists(what) => {
            ApiError::new(StatusCode::CONFLICT, format!("{what} exists already"))
        }
        other => ApiError::internal(other),
    }
}

/// The largest roster body, bytes.
pub const MAX_ROSTER_BYTES: usize = 4 * 1024;

/// An instructor adds a cohort to the roster (and reviews it from then on).
#[utoipa::path(
    post,
    path = "/api/cohorts",
    request_body = NewCohort,
    responses(
        (status = 201, description = "Created; the instructor's cohorts now", body = Vec<String>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "Not an instructor", body = crate::http::ErrorBody),
        (status = 409, description = "The name is taken", body = crate::http::ErrorBody),
        (status = 422, description = "A name that is not 1 to 64 printable characters", body = crate::http::ErrorBody),
    )
)]
pub async fn create_cohort(
    State(app): State<App>,
    Auth(p): Auth,
    Body(body): Body<MAX_ROSTER_BYTES>,
) -> Result<(StatusCode, Json<Vec<String>>), ApiError> {
    let by = instructor_of(&p, "add cohorts")?.name.clone();
    let NewCohort { name } = crate::auth::json_body(&body)?;
    let cohorts = app
        .on_store(move |store| store.create_cohort(&name, &by).map_err(store_answer))
        .await?;
    // Signed-in principals carry their cohorts: they are read again from the store.
    app.tokens().clear();
    Ok((StatusCode::CREATED, Json(cohorts)))
}

/// An instructor places a trainee in a cohort of theirs: logged, with who and when.
#[utoipa::path(
    put,
    path = "/api/trainees/{id}/cohort",
    params(("id" = i64, Path, description = "The trainee's id")),
    request_body = Placement,
    responses(
        (status = 200, description = "Placed; the change logged", body = CohortChange),
        (status = 204, description = "The trainee is in that cohort already"),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "Not an instructor, or one who does not review the new cohort", body = crate::http::ErrorBody),
        (status = 404, description = "No such trainee within reach (unassigned or in a cohort of theirs), or no such cohort in the roster", body = crate::http::ErrorBody),
    )
)]
pub async fn place_trainee(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
    Body(body): Body<MAX_ROSTER_BYTES>,
) -> Result<axum::response::Response, ApiError> {
    use axum::response::IntoResponse as _;
    let by = instructor_of(&p, "place trainees in cohorts")?.name.clone();
    let id = path_id(&raw, "trainee")?;
    let Placement { cohort } = crate::auth::json_body(&body)?;
    let change = app
        .on_store(move |store| store.place_trainee(id, &cohort, &by).map_err(store_answer))
        .await?;
    app.tokens().clear();
    Ok(match change {
        Some(c) => Json(c).into_response(),
        None => StatusCode::NO_CONTENT.into_response(),
    })
}

/// `/api/board`'s parameters.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct BoardParams {
    /// tutorial, local_anaesthesia, needle_insertion or full_procedure
    pub mode: String,
    /// guided (default), reduced or unaided
    pub difficulty: Option<String>,
    /// all (default) or week
    pub period: Option<String>,
    /// A time in the week, Unix seconds (default now)
    pub week: Option<i64>,
    /// Default the trainee's, or the instructor's first
    pub cohort: Option<String>,
    /// Top rows, 1-50 (default 10)
    pub limit: Option<u32>,
}

/// A board: each trainee's best for a mode, difficulty and cohort, all time or one week.
#[utoipa::path(
    get,
    path = "/api/board",
    params(BoardParams),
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
    Params(q): Params<BoardParams>,
) -> Result<Json<BoardBody>, ApiError> {
    let mode = one_of("mode", q.mode, &MODES)?;
    let difficulty = (q.difficulty.map(|d| one_of("difficulty", d, &DIFFICULTIES)))
        .transpose()?
        .unwrap_or_else(|| "guided".into());
    let week = (q.period.map(|p| one_of("period", p, &["all", "week"])))
        .transpose()?
        .is_some_and(|p| p == "week");
    let limit = limit(q.limit, 50, 10)?;
    let cohort = cohort_of(&p, q.cohort.as_ref())?;
    let period = if week {
        let t = q.week.unwrap_or(now_s() as i64);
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
    let query = BoardQuery {
        mode: mode.clone(),
        difficulty: difficulty.clone(),
        cohort: cohort.clone(),
        period,
        limit: limit as usize,
        me,
    };
    let board = app
        .on_store(move |store| store.board(&query).map_err(ApiError::internal))
        .await?;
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

/// `/api/trainees`' parameters.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TraineesParams {
    /// One of the instructor's cohorts
    cohort: Option<String>,
}

/// The trainees within reach: an instructor's cohorts (or one of them), or the trainee themself.
#[utoipa::path(
    get,
    path = "/api/trainees",
    params(TraineesParams),
    responses(
        (status = 200, description = "The trainees, by name", body = Vec<TraineeListed>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 404, description = "A cohort out of reach", body = crate::http::ErrorBody),
    )
)]
pub async fn trainees(
    State(app): State<App>,
    Auth(p): Auth,
    Params(q): Params<TraineesParams>,
) -> Result<Json<Vec<TraineeListed>>, ApiError> {
    let cohort = match &q.cohort {
        Some(c) => Some(cohort_of(&p, Some(c))?),
        None => None,
    };
    // An instructor's list has the unassigned trainees too, whom any instructor may place.
    let scope = match p.scope() {
        Scope::Cohorts(mut cohorts) => {
            cohorts.push(DEFAULT_COHORT.to_owned());
            Scope::Cohorts(cohorts)
        }
        other => other,
    };
    app.on_store(move |store| {
        store
            .trainees(&scope, cohort.as_deref())
            .map(Json)
            .map_err(ApiError::internal)
    })
    .await
}

/// `/api/trainees/{id}`'s parameters: the CUSUM's.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct CusumParams {
    /// Acceptable failure rate (0.2)
    p0: Option<f64>,
    /// Unacceptable failure rate (0.35)
    p1: Option<f64>,
    /// Type I error (0.05)
    alpha: Option<f64>,
    /// Type II error (0.2)
    beta: Option<f64>,
}

impl CusumParams {
    /// The CUSUM's parameters asked for, the defaults for the rest: 422 when out of range.
    pub fn checked(self) -> Result<tuohy_trainer::CusumParams, ApiError> {
        let d = tuohy_trainer::CusumParams::default();
        let params = tuohy_trainer::CusumParams {
            p0: self.p0.unwrap_or(d.p0),
            p1: self.p1.unwrap_or(d.p1),
            alpha: self.alpha.unwrap_or(d.alpha),
            beta: self.beta.unwrap_or(d.beta),
        };
        params.check().map_err(|e| invalid(e.to_string()))?;
        Ok(params)
    }
}

/// A trainee's page: standing, attempts with metrics, and the learning curve's CUSUM.
#[utoipa::path(
    get,
    path = "/api/trainees/{id}",
    params(("id" = i64, Path, description = "The trainee's id"), CusumParams),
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
    Params(q): Params<CusumParams>,
) -> Result<Json<TraineePage>, ApiError> {
    let id = path_id(&raw, "trainee")?;
    let params = q.checked()?;
    app.on_store(move |store| {
        let missing = || not_found(format!("no trainee {id}"));
        let trainee = store
            .trainee(id)
            .map_err(ApiError::internal)?
            .ok_or_else(missing)?;
        let reach = match &p {
            // Every instructor reaches the unassigned, to place them (docs/review.md, "Rosters").
            Principal::Instructor(i) => {
                i.cohorts.contains(&trainee.cohort) || trainee.cohort == DEFAULT_COHORT
            }
            Principal::Trainee(t) => t.id == trainee.id,
        };
        if !reach {
            return Err(missing());
        }
        let attempts = store.attempts_of(id).map_err(ApiError::internal)?;
        // Practice attempts are listed, and no learning curve counts them.
        let successes: Vec<bool> = attempts
            .iter()
            .filter(|a| a.difficulty != crate::store::PRACTICE)
            .map(|a| a.success)
            .collect();
        let cusum = tuohy_trainer::cusum(params, &successes).map_err(|e| invalid(e.to_string()))?;
        let ids: Vec<i64> = attempts.iter().map(|a| a.session_id).collect();
        // An instructor sees the ratings of the attempts they rated themselves (each rates
        // independently); the trainee, every rating of theirs.
        let ratings = store
            .ratings_of_sessions(&ids)
            .map_err(ApiError::internal)?
            .into_values()
            .filter(|of_one| match &p {
                Principal::Instructor(i) => of_one.iter().any(|r| r.instructor_id == i.id),
                Principal::Trainee(_) => true,
            })
            .flatten()
            .collect();
        Ok(Json(TraineePage {
            ratings,
            status: store.status_of(id).map_err(ApiError::internal)?,
            cohort_changes: store.cohort_changes(id).map_err(ApiError::internal)?,
            trainee,
            attempts,
            cusum,
        }))
    })
    .await
}

/// `/api/sessions`' parameters: its filters.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SessionsParams {
    /// One trainee's
    trainee: Option<i64>,
    /// One mode's
    mode: Option<String>,
    /// success, failed, dural_puncture, running, interrupted or ended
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

/// Sessions within reach, newest first, filtered.
#[utoipa::path(
    get,
    path = "/api/sessions",
    params(SessionsParams),
    responses(
        (status = 200, description = "The sessions", body = Vec<SessionListed>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 422, description = "A bad filter", body = crate::http::ErrorBody),
    )
)]
pub async fn sessions(
    State(app): State<App>,
    Auth(p): Auth,
    Params(q): Params<SessionsParams>,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let filter = SessionFilter {
        trainee: q.trainee,
        mode: q.mode.map(|m| one_of("mode", m, &MODES)).transpose()?,
        outcome: (q.outcome.map(|o| one_of("outcome", o, &OUTCOMES))).transpose()?,
        from_s: q.from,
        to_s: q.to,
        reference_only: false,
        before: q.before,
        limit: limit(q.limit, 1000, 100)?,
    };
    find_sessions(&app, filter, &p).await
}

/// `/api/references`' parameters.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ReferencesParams {
    /// One mode's
    mode: Option<String>,
}

/// The reference attempts within reach (an instructor's cohorts; a trainee's cohort).
#[utoipa::path(
    get,
    path = "/api/references",
    params(ReferencesParams),
    responses(
        (status = 200, description = "Reference attempts, newest first", body = Vec<SessionListed>),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
    )
)]
pub async fn references(
    State(app): State<App>,
    Auth(p): Auth,
    Params(q): Params<ReferencesParams>,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let filter = SessionFilter {
        mode: q.mode.map(|m| one_of("mode", m, &MODES)).transpose()?,
        reference_only: true,
        limit: 1000,
        ..SessionFilter::default()
    };
    find_sessions(&app, filter, &p).await
}

/// The sessions `filter` wants within `p`'s reach.
async fn find_sessions(
    app: &App,
    filter: SessionFilter,
    p: &Principal,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    let scope = p.scope();
    app.on_store(move |store| {
        store
            .find_sessions(&filter, &scope)
            .map(Json)
            .map_err(ApiError::internal)
    })
    .await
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
    visible_session(&app, &p, &raw).await.map(Json)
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
    let session = visible_session(&app, &p, &raw).await?;
    let text = comment_text(&body)?;
    app.on_store(move |store| {
        store
            .add_comment(session.session.id, instructor, &text)
            .map(|c| (StatusCode::CREATED, Json(c)))
            .map_err(ApiError::internal)
    })
    .await
}

/// A comment's body read and checked: its text trimmed, 1 to [`MAX_COMMENT_CHARS`] printable
/// characters (400 for a body that is not `{"text": ...}`, 422 for the text).
pub fn comment_text(body: &[u8]) -> Result<String, ApiError> {
    let NewComment { text } = serde_json::from_slice(body).map_err(|e| {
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
    printable("a comment", text)?;
    Ok(text.to_owned())
}

/// Refuses text with control characters other than line breaks and tabs (NUL, terminal
/// escapes), and the bidirectional controls, which make text read in another order than it is
/// stored. HTML is kept as typed: it is text, and the web app shows it as text
/// (`textContent`), never as markup.
fn printable(what: &str, text: &str) -> Result<(), ApiError> {
    match text
        .chars()
        .find(|c| (c.is_control() && !matches!(c, '\n' | '\t')) || is_bidi_control(*c))
    {
        Some(c) => Err(invalid(format!(
            "{what} may not contain the control character U+{:04X}",
            u32::from(c)
        ))),
        None => Ok(()),
    }
}

/// Unicode's bidirectional controls (embeddings, overrides, isolates): invisible, and they make
/// text read in another order than it is stored.
fn is_bidi_control(c: char) -> bool {
    matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200E}' | '\u{200F}')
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
    let session = visible_session(&app, &p, &raw).await?;
    let reference = reference_mark(&body)?;
    app.on_store(move |store| {
        store
            .set_reference(session.session.id, reference)
            .map_err(ApiError::internal)
    })
    .await?;
    Ok(Json(ReferenceMark { reference }))
}

/// A reference mark's body read: 400 for one that is not `{"reference": true|false}`.
pub fn reference_mark(body: &[u8]) -> Result<bool, ApiError> {
    let ReferenceMark { reference } = serde_json::from_slice(body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!("the body must be {{\"reference\": true|false}}: {e}"),
        )
    })?;
    Ok(reference)
}

/// The most characters a rating's comment may have (ours: a comment's).
pub const MAX_RATING_COMMENT_CHARS: usize = MAX_COMMENT_CHARS;
/// The largest rating body, bytes: a comment's, and a checklist of a few dozen items.
pub const MAX_RATING_BYTES: usize = MAX_COMMENT_BYTES + 8 * 1024;

/// The rating checklist of a session's mode (`tuohy_trainer::Catalogue::checklist`); empty for
/// a mode the trainer does not have.
pub fn checklist_of(mode: &str) -> Vec<ChecklistItem> {
    static CATALOGUE: std::sync::OnceLock<tuohy_trainer::Catalogue> = std::sync::OnceLock::new();
    let catalogue = CATALOGUE.get_or_init(tuohy_trainer::Catalogue::builtin);
    let Ok(mode) = serde_json::from_value(serde_json::Value::String(mode.to_owned())) else {
        return Vec::new();
    };
    catalogue
        .checklist(mode)
        .into_iter()
        .map(|c| ChecklistItem {
            id: c.id.clone(),
            step: c.step.as_str().to_owned(),
            // The session's own interspace is in its recording; the checklist names it for any.
            name: c.name.replace("{target}", "target"),
        })
        .collect()
}

/// A rating's body checked against its mode's checklist: every item once, none other, a global
/// rating of 1 to 5 and a comment of printable text; the marks in the checklist's order.
fn checked_rating(mode: &str, body: NewRating) -> Result<crate::store::RatingMarks, ApiError> {
    let items = checklist_of(mode);
    let global = u8::try_from(body.global)
        .ok()
        .filter(|g| (1..=5).contains(g))
        .ok_or_else(|| invalid(format!("the global rating `{}` is not 1 to 5", body.global)))?;
    let mut seen = std::collections::HashSet::new();
    for mark in &body.checklist {
        if !items.iter().any(|i| i.id == mark.item) {
            return Err(invalid(format!(
                "`{}` is not an item of the {mode} checklist",
                mark.item
            )));
        }
        if !seen.insert(mark.item.as_str()) {
            return Err(invalid(format!(
                "the checklist marks `{}` twice",
                mark.item
            )));
        }
    }
    let checklist = items
        .iter()
        .map(|item| {
            body.checklist
                .iter()
                .find(|m| m.item == item.id)
                .cloned()
                .ok_or_else(|| {
                    invalid(format!(
                        "the checklist lacks `{}`: mark every item done or not",
                        item.id
                    ))
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let comment = body.comment.unwrap_or_default().trim().to_owned();
    if comment.chars().count() > MAX_RATING_COMMENT_CHARS {
        return Err(invalid(format!(
            "a rating's comment has at most {MAX_RATING_COMMENT_CHARS} characters"
        )));
    }
    printable("a rating's comment", &comment)?;
    Ok(crate::store::RatingMarks {
        checklist,
        global,
        comment,
    })
}

/// A rating's body read and checked against `mode`'s checklist: 400 for a body that is not a
/// rating, 422 for marks [`checked_rating`] refuses.
pub fn rating_marks(mode: &str, body: &[u8]) -> Result<crate::store::RatingMarks, ApiError> {
    let body: NewRating = serde_json::from_slice(body).map_err(|e| {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            format!(
                "the body must be {{\"checklist\": [{{\"item\": \"...\", \"done\": true}}, ...], \
                 \"global\": 1-5, \"comment\": \"...\"}}: {e}"
            ),
        )
    })?;
    checked_rating(mode, body)
}

/// A session's rating checklist and its ratings: for the instructors of its trainee's cohort,
/// and for the trainee, of their own attempts.
#[utoipa::path(
    get,
    path = "/api/sessions/{id}/ratings",
    params(("id" = i64, Path, description = "The session's id")),
    responses(
        (status = 200, description = "The checklist and the ratings", body = SessionRatings),
        (status = 400, description = "Not an id", body = crate::http::ErrorBody),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 404, description = "No such session within reach (a trainee: of their own)", body = crate::http::ErrorBody),
    )
)]
pub async fn ratings(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
) -> Result<Json<SessionRatings>, ApiError> {
    let detail = visible_session(&app, &p, &raw).await?;
    // A trainee sees the references of their cohort, not how others' attempts were rated.
    if let Principal::Trainee(t) = &p
        && detail.session.trainee != t.name
    {
        return Err(not_found(format!("no session {}", detail.session.id)));
    }
    let id = detail.session.id;
    let mut ratings = app
        .on_store(move |store| store.ratings_of(id).map_err(ApiError::internal))
        .await?;
    let withheld = match &p {
        Principal::Instructor(i) if !ratings.iter().any(|r| r.instructor_id == i.id) => {
            std::mem::take(&mut ratings).len()
        }
        _ => 0,
    };
    Ok(Json(SessionRatings {
        session_id: id,
        checklist: checklist_of(&detail.session.mode),
        mode: detail.session.mode,
        ratings,
        withheld,
    }))
}

/// An instructor rates an attempt of a trainee of their cohorts: the mode's checklist, a global
/// rating of 1 to 5 and a comment. Their rating replaces their own earlier one; another
/// instructor's is another rating.
#[utoipa::path(
    put,
    path = "/api/sessions/{id}/rating",
    params(("id" = i64, Path, description = "The session's id")),
    request_body = NewRating,
    responses(
        (status = 200, description = "Their earlier rating, replaced", body = Rating),
        (status = 201, description = "Their first rating of it", body = Rating),
        (status = 400, description = "Not an id, or a body that is not a rating", body = crate::http::ErrorBody),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "Not an instructor", body = crate::http::ErrorBody),
        (status = 404, description = "No such session within reach", body = crate::http::ErrorBody),
        (status = 413, description = "A body over 40 kB", body = crate::http::ErrorBody),
        (status = 422, description = "A global rating out of 1 to 5, an item not of the mode's checklist, one missing or twice, or a comment over 2,000 characters or with control characters", body = crate::http::ErrorBody),
    )
)]
pub async fn rate(
    State(app): State<App>,
    Auth(p): Auth,
    Path(raw): Path<String>,
    Body(body): Body<MAX_RATING_BYTES>,
) -> Result<(StatusCode, Json<Rating>), ApiError> {
    let instructor = instructor_only(&p, "rate attempts")?;
    let session = visible_session(&app, &p, &raw).await?;
    let marks = rating_marks(&session.session.mode, &body)?;
    let id = session.session.id;
    app.on_store(move |store| {
        let (rating, created) = store
            .put_rating(id, instructor, &marks)
            .map_err(ApiError::internal)?;
        let status = if created {
            StatusCode::CREATED
        } else {
            StatusCode::OK
        };
        Ok((status, Json(rating)))
    })
    .await
}

/// How far a cohort's instructors agree on the attempts two of them rated (`docs/review.md`).
#[utoipa::path(
    get,
    path = "/api/cohorts/{cohort}/agreement",
    params(("cohort" = String, Path, description = "One of the instructor's cohorts")),
    responses(
        (status = 200, description = "The agreement", body = Agreement),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "Not an instructor", body = crate::http::ErrorBody),
        (status = 404, description = "A cohort out of reach", body = crate::http::ErrorBody),
    )
)]
pub async fn agreement(
    State(app): State<App>,
    Auth(p): Auth,
    Path(cohort): Path<String>,
) -> Result<Json<Agreement>, ApiError> {
    instructor_only(&p, "see their agreement")?;
    let cohort = cohort_of(&p, Some(&cohort))?;
    app.on_store(move |store| {
        let ratings = store.cohort_ratings(&cohort).map_err(ApiError::internal)?;
        Ok(Json(crate::agreement::agreement(&cohort, &ratings)))
    })
    .await
}
