//! The HTTP side: the router, its handlers, one error type that renders as a status with a
//! message, and the checks every request passes (a Host that names this station).

use std::fmt::Write as _;
use std::net::SocketAddr;

use axum::Json;
use axum::Router;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use serde::{Deserialize, Serialize};
use tower_http::services::{ServeDir, ServeFile};

use crate::params::Params;
use crate::station::patient_view;
use crate::{App, StationHandle};
use tuohy_protocol::api;
pub use tuohy_protocol::api::ErrorBody;

/// An API error: a status, a sentence and a word, as JSON `{"error": "...", "code": "..."}`
/// (and `Retry-After` when rate-limited).
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
    retry_after_s: Option<u64>,
}

impl ApiError {
    /// An error with the status's usual code (`docs/review.md`).
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        let code = match status {
            StatusCode::BAD_REQUEST => "malformed",
            StatusCode::UNAUTHORIZED => "unauthenticated",
            StatusCode::FORBIDDEN => "forbidden",
            StatusCode::NOT_FOUND => "not_found",
            StatusCode::REQUEST_TIMEOUT => "timeout",
            StatusCode::PAYLOAD_TOO_LARGE => "too_large",
            StatusCode::UNPROCESSABLE_ENTITY => "invalid",
            StatusCode::TOO_MANY_REQUESTS => "rate_limited",
            StatusCode::SERVICE_UNAVAILABLE => "unavailable",
            _ => "internal",
        };
        Self {
            status,
            code,
            message: message.into(),
            retry_after_s: None,
        }
    }

    /// A failure of the server's own (500), with its sentence.
    pub fn internal(e: impl std::fmt::Display) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string())
    }

    /// Another code than the status's usual one.
    pub fn code(mut self, code: &'static str) -> Self {
        self.code = code;
        self
    }

    /// Says when to try again.
    pub fn retry_after(mut self, s: u64) -> Self {
        self.retry_after_s = Some(s);
        self
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut r = (
            self.status,
            Json(ErrorBody {
                error: self.message,
                code: self.code.to_owned(),
            }),
        )
            .into_response();
        if let Some(s) = self.retry_after_s {
            r.headers_mut().insert(header::RETRY_AFTER, s.into());
        }
        r
    }
}

/// A request's body, read whole, of at most `MAX` bytes. Larger is 413 and a body that breaks
/// off (or is cut by the listener's request timeout) is 400, both with the API's JSON error:
/// axum's own `Bytes` extractor answers them in plain text.
pub struct Body<const MAX: usize>(pub axum::body::Bytes);

impl<S: Send + Sync, const MAX: usize> axum::extract::FromRequest<S> for Body<MAX> {
    type Rejection = ApiError;

    async fn from_request(request: Request, _state: &S) -> Result<Self, Self::Rejection> {
        use http_body_util::BodyExt as _;
        let too_large = || {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!("the body is larger than this route's {MAX} bytes"),
            )
        };
        let declared = request
            .headers()
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.parse::<u64>().ok());
        if declared.is_some_and(|n| n > MAX as u64) {
            return Err(too_large());
        }
        match http_body_util::Limited::new(request.into_body(), MAX)
            .collect()
            .await
        {
            Ok(collected) => Ok(Self(collected.to_bytes())),
            Err(e) if e.is::<http_body_util::LengthLimitError>() => Err(too_large()),
            Err(e) => Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                format!("the body did not arrive: {e}"),
            )),
        }
    }
}

/// The routes both listeners serve: health, sign-in and the review routes (each needs a
/// principal).
fn review_routes() -> Router<App> {
    use crate::{auth, review};
    Router::new()
        .route("/api/health", get(health))
        .route("/api/auth/sign-in", post(auth::sign_in))
        .route("/api/auth/sign-out", post(auth::sign_out))
        .route("/api/auth/me", get(auth::me))
        .route(
            "/api/cohorts",
            get(review::cohorts).post(review::create_cohort),
        )
        .route("/api/trainees/{id}/cohort", put(review::place_trainee))
        .route("/api/board", get(review::board))
        .route("/api/trainees", get(review::trainees))
        .route("/api/trainees/{id}", get(review::trainee))
        .route("/api/sessions", get(review::sessions))
        .route("/api/sessions/{id}", get(review::session))
        .route("/api/sessions/{id}/recording", get(recording))
        .route("/api/sessions/{id}/comments", post(review::comment))
        .route("/api/sessions/{id}/reference", put(review::reference))
        .route("/api/sessions/{id}/ratings", get(review::ratings))
        .route("/api/sessions/{id}/rating", put(review::rate))
        .route("/api/cohorts/{cohort}/agreement", get(review::agreement))
        .route("/api/references", get(review::references))
        .route("/api/exports", get(crate::export_route::export))
}

/// Every route of the station's own (loopback) listener: the review routes, the station's
/// (device, patient, live socket, metrics, the station trainee's sign-in) and the web app.
pub fn router(app: App) -> Router {
    let api = review_routes()
        .route("/api/device", get(device))
        .route("/api/patient", get(patient))
        .route("/api/live", get(live))
        .route("/metrics", get(metrics))
        .route("/api/openapi.json", get(openapi))
        .route(
            "/api/station/trainee",
            put(crate::auth::station_sign_in).delete(crate::auth::station_sign_out),
        )
        .route("/api/station/trainees", get(crate::auth::station_trainees));
    with_web(api, &app.config().server.web_dir)
        .layer(middleware::from_fn_with_state(app.clone(), check_host))
        .with_state(app)
}

/// The remote listener's routes: the web app, `/api/health`, `/api/auth/*` and the review
/// routes only. Nothing that drives or watches the station (`/api/live`, `/api/station/*`,
/// `/api/device`, `/metrics`) exists here: 404. Its Host check is `remote.allowed_hosts`'s.
pub fn remote_router(app: App, tls: bool) -> Router {
    let api = review_routes().route(
        "/metrics",
        axum::routing::any(|| async {
            ApiError::new(StatusCode::NOT_FOUND, "/metrics is the station's own")
        }),
    );
    with_web(api, &app.config().server.web_dir)
        .layer(axum::Extension(crate::auth::Remote { tls }))
        .layer(middleware::from_fn_with_state(
            app.clone(),
            check_remote_host,
        ))
        .with_state(app)
}

/// The web app's files behind `api` (its own routes get `index.html`), from `web` (relative to
/// the repository's root), else as built into the binary. The hub serves it the same way.
pub fn with_web<S: Clone + Send + Sync + 'static>(
    api: Router<S>,
    web: &std::path::Path,
) -> Router<S> {
    let web = if web.is_relative() {
        repo_root().join(web)
    } else {
        web.to_owned()
    };
    let index = web.join("index.html");
    // An unknown API path is a 404 with a sentence, never the web app's page (on the remote
    // listener, /api/live and /api/station/* are such paths).
    let api = api.route(
        "/api/{*rest}",
        axum::routing::any(|uri: axum::http::Uri| async move {
            ApiError::new(StatusCode::NOT_FOUND, format!("no route {}", uri.path()))
        }),
    );
    if index.is_file() {
        api.fallback_service(ServeDir::new(&web).fallback(ServeFile::new(&index)))
    } else if WebApp::get("index.html").is_some() {
        api.fallback(embedded)
    } else {
        api.fallback(move || async move {
            ApiError::new(StatusCode::NOT_FOUND, format!("no such route; the web app is not built ({} is missing), the API is under /api", index.display()))
        })
    }
}

/// The web app built into the binary: a release build embeds `web/dist` as it was when the binary
/// was built (`scripts/run` builds the web app first); a debug build reads the folder at run time.
#[derive(rust_embed::RustEmbed)]
#[folder = "../../../web/dist"]
#[allow_missing = true]
struct WebApp;

/// Serves the embedded web app; unknown paths get `index.html` (the app routes them itself).
async fn embedded(uri: axum::http::Uri) -> Response {
    let path = uri.path().trim_start_matches('/');
    let file = WebApp::get(if path.is_empty() { "index.html" } else { path })
        .or_else(|| WebApp::get("index.html"));
    match file {
        Some(f) => (
            [(header::CONTENT_TYPE, f.metadata.mimetype().to_owned())],
            f.data,
        )
            .into_response(),
        None => {
            ApiError::new(StatusCode::NOT_FOUND, "the web app is not in this build").into_response()
        }
    }
}

/// The repository's root (where relative paths in the configuration start).
pub fn repo_root() -> std::path::PathBuf {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../..");
    root.canonicalize().unwrap_or(root)
}

/// Refuses a request whose Host is not this station's (a DNS-rebinding page).
async fn check_host(State(app): State<App>, request: Request, next: Next) -> Response {
    let host = request
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .or_else(|| request.uri().authority().map(|a| a.as_str()));
    match host {
        Some(h) if app.host_allowed(h) => next.run(request).await,
        Some(h) => ApiError::new(
            StatusCode::FORBIDDEN,
            format!("Host `{h}` is not this station; add it to server.allowed_hosts to serve it"),
        )
        .into_response(),
        None => ApiError::new(StatusCode::BAD_REQUEST, "a Host header is required").into_response(),
    }
}

/// Refuses a request to the remote listener whose Host is not one of `remote.allowed_hosts`;
/// with none configured any Host is served (sign-in guards every review route, and the remote
/// listener has nothing that drives the station).
async fn check_remote_host(State(app): State<App>, request: Request, next: Next) -> Response {
    let allowed = &app.config().remote.allowed_hosts;
    if allowed.is_empty() {
        return next.run(request).await;
    }
    let host = request
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .or_else(|| request.uri().authority().map(|a| a.as_str()))
        .unwrap_or("");
    let name = crate::host_name(host);
    if allowed.iter().any(|h| h == name) {
        next.run(request).await
    } else {
        ApiError::new(
            StatusCode::FORBIDDEN,
            format!("Host `{host}` is not served here; add it to remote.allowed_hosts"),
        )
        .into_response()
    }
}

/// `/api/health`'s answer.
#[derive(Serialize, utoipa::ToSchema)]
struct HealthBody {
    /// `ok`, or `degraded` with the reason in `problem` (a recording could not be written).
    status: &'static str,
    /// Why the station is degraded.
    #[serde(skip_serializing_if = "Option::is_none")]
    problem: Option<String>,
    version: &'static str,
    protocol: u32,
    device: &'static str,
    uptime_s: f64,
    clients: usize,
    /// The hub's outbox, when the station sends to a hub (`[hub] url`).
    #[serde(skip_serializing_if = "Option::is_none")]
    hub: Option<HubOutbox>,
}

/// How the station's sending to its hub stands.
#[derive(Serialize, utoipa::ToSchema)]
struct HubOutbox {
    /// The hub.
    url: String,
    /// Ended sessions not yet confirmed by the hub.
    waiting: u64,
    /// Of those, the ones whose recording is not closed yet.
    unsealed: u64,
    /// Sessions the hub has, recordings confirmed.
    sent: u64,
    /// The last failure or refusal of a waiting session, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    last_error: Option<String>,
}

/// The server is up.
#[utoipa::path(get, path = "/api/health", responses((status = 200, description = "The server is up", body = HealthBody)))]
async fn health(State(app): State<App>) -> Json<HealthBody> {
    let url = app.config().hub.url.clone();
    let hub = if url.is_empty() {
        None
    } else {
        app.on_store(|store| store.outbox_counts().map_err(ApiError::internal))
            .await
            .ok()
            .map(|c| HubOutbox {
                url,
                waiting: c.waiting,
                unsealed: c.unsealed,
                sent: c.done,
                last_error: c.last_error,
            })
    };
    let s = app.station();
    let problem = s.and_then(StationHandle::problem);
    Json(HealthBody {
        status: if problem.is_some() { "degraded" } else { "ok" },
        problem,
        version: env!("CARGO_PKG_VERSION"),
        protocol: tuohy_protocol::VERSION,
        // A review-only server has none.
        device: s.map_or("none", |s| s.facts().backend),
        uptime_s: app.uptime_s(),
        clients: app.clients(),
        hub,
    })
}

/// `/api/device`'s answer: the device's facts and the loop's statistics.
#[derive(Serialize, utoipa::ToSchema)]
struct DeviceBody {
    device: tuohy_protocol::DeviceView,
    workspace_min_mm: [f64; 3],
    workspace_max_mm: [f64; 3],
    owns_clock: bool,
    ticks: u64,
    period_p50_us: f64,
    period_p99_us: f64,
    period_p999_us: f64,
    period_max_us: f64,
    compute_p99_us: f64,
    late_ticks: u64,
    dropped_samples: u64,
    faults: u64,
    /// Samples the session recorder had no room for since the server started (must stay 0).
    recorder_dropped_samples: u64,
    /// With `--device replay:FILE`: the replay's progress and its tick-by-tick agreement with
    /// the recording.
    replay: Option<crate::station::ReplayStatus>,
}

/// The device's facts and the servo loop's statistics.
#[utoipa::path(get, path = "/api/device", responses((status = 200, description = "Facts and statistics", body = DeviceBody)))]
async fn device(State(app): State<App>) -> Result<Json<DeviceBody>, ApiError> {
    let s = app.station_or_unavailable()?;
    let f = s.facts();
    let st = s.stats().snapshot();
    Ok(Json(DeviceBody {
        device: s.device_view(),
        workspace_min_mm: f.workspace_min_mm.into(),
        workspace_max_mm: f.workspace_max_mm.into(),
        owns_clock: f.owns_clock,
        ticks: st.ticks,
        period_p50_us: st.period_p50_us,
        period_p99_us: st.period_p99_us,
        period_p999_us: st.period_p999_us,
        period_max_us: st.period_max_us,
        compute_p99_us: st.compute_p99_us,
        late_ticks: st.late_ticks,
        dropped_samples: st.dropped_samples,
        faults: st.faults,
        recorder_dropped_samples: s.recorder_dropped(),
        replay: s.replay_status(),
    }))
}

/// `/api/patient`'s parameters: the body's measures.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct PatientParams {
    /// Weight, kg (30-250)
    weight_kg: f64,
    /// Height, m (1.2-2.2)
    height_m: f64,
    /// Age, years (14-100)
    age_years: f64,
}

/// The model's view of a patient: scale factor, BMI, layers, skin-to-epidural distance.
#[utoipa::path(
    get,
    path = "/api/patient",
    params(PatientParams),
    responses(
        (status = 200, description = "The patient as the model sees it", body = tuohy_protocol::PatientView),
        (status = 422, description = "A measure is missing, not a number, or out of range, or the BMI is outside 15-60", body = ErrorBody),
    )
)]
async fn patient(
    State(app): State<App>,
    Params(q): Params<PatientParams>,
) -> Result<Json<tuohy_protocol::PatientView>, ApiError> {
    let p = crate::station::plausible_patient(q.weight_kg, q.height_m, q.age_years)
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, e))?;
    Ok(Json(patient_view(
        app.station_or_unavailable()?.params(),
        &p,
    )))
}

async fn live(
    ws: WebSocketUpgrade,
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    headers: HeaderMap,
) -> Response {
    let station = match app.station_or_unavailable() {
        Ok(s) => s.clone(),
        Err(e) => return e.into_response(),
    };
    match headers
        .get(header::ORIGIN)
        .map(|o| o.to_str().unwrap_or(""))
    {
        Some(origin) if !app.origin_allowed(origin) => {
            return ApiError::new(StatusCode::FORBIDDEN, format!("origin `{origin}` may not open the live socket; add it to server.allowed_origins if it should")).into_response();
        }
        None if !crate::is_loopback(peer.ip()) => {
            return ApiError::new(
                StatusCode::FORBIDDEN,
                "an Origin header is required from another machine",
            )
            .into_response();
        }
        _ => {}
    }
    // Until its hello a socket counts against a small budget of its own: sockets that never
    // say what they are cannot take the watchers' places or the controller's.
    let Some(slot) = app.admit(crate::SlotKind::Pending) else {
        return ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            format!(
                "{} live sockets are already waiting to say hello; try again in a few seconds",
                app.config().server.max_pending_clients
            ),
        )
        .into_response();
    };
    let max = app.config().server.max_message_bytes;
    ws.max_message_size(max)
        .max_frame_size(max)
        .on_upgrade(move |socket| async move {
            crate::live::client(app, station, socket, peer, slot).await;
        })
}

/// A session's MCAP recording (HTTP Range requests work, for the browser's player).
#[utoipa::path(
    get,
    path = "/api/sessions/{id}/recording",
    params(("id" = i64, Path, description = "The session's id")),
    responses(
        (status = 200, description = "The MCAP file", content_type = "application/octet-stream"),
        (status = 401, description = "Nobody signed in", body = ErrorBody),
        (status = 404, description = "No such session within reach, or its file is gone", body = ErrorBody),
    )
)]
async fn recording(
    State(app): State<App>,
    crate::auth::Auth(principal): crate::auth::Auth,
    axum::extract::Path(id): axum::extract::Path<String>,
    request: Request,
) -> Response {
    let detail = match crate::review::visible_session(&app, &principal, &id).await {
        Ok(d) => d,
        Err(e) => return e.into_response(),
    };
    let path = app.recordings_dir().join(&detail.session.recording);
    if !path.is_file() {
        return ApiError::new(
            StatusCode::NOT_FOUND,
            format!(
                "session {id}'s recording {} is missing",
                detail.session.recording
            ),
        )
        .into_response();
    }
    // A session still being recorded is served as far as it is written (its chunks reach the
    // disk about once a second; MCAP's streaming reader reads such a file), and says so.
    let running = detail.session.outcome == "running";
    match tower::ServiceExt::oneshot(ServeFile::new(path), request).await {
        Ok(r) => {
            let mut r = r.into_response();
            let h = r.headers_mut();
            h.insert(
                "x-tuohy-recording",
                header::HeaderValue::from_static(if running { "in-progress" } else { "finished" }),
            );
            if running {
                h.insert(
                    header::CACHE_CONTROL,
                    header::HeaderValue::from_static("no-store"),
                );
            }
            r
        }
        Err(e) => ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

/// Prometheus' text format.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "Prometheus text exposition", content_type = "text/plain", body = String)))]
async fn metrics(State(app): State<App>) -> Result<impl IntoResponse, ApiError> {
    let s = app.station_or_unavailable()?;
    let st = s.stats();
    let mut out = String::new();
    let p = &st.period;
    out.push_str("# HELP tuohy_servo_period_seconds Time between consecutive servo ticks.\n# TYPE tuohy_servo_period_seconds histogram\n");
    for le_us in [
        900u64, 950, 990, 1000, 1010, 1050, 1100, 1200, 1500, 2000, 5000,
    ] {
        let _ = writeln!(
            out,
            "tuohy_servo_period_seconds_bucket{{le=\"{}\"}} {}",
            le_us as f64 * 1e-6,
            p.count_at_most(le_us * 1000)
        );
    }
    let _ = writeln!(
        out,
        "tuohy_servo_period_seconds_bucket{{le=\"+Inf\"}} {}",
        p.count()
    );
    let _ = writeln!(
        out,
        "tuohy_servo_period_seconds_sum {}",
        p.sum_ns() as f64 * 1e-9
    );
    let _ = writeln!(out, "tuohy_servo_period_seconds_count {}", p.count());
    let snap = st.snapshot();
    for (name, help, value) in [
        ("tuohy_servo_ticks_total", "Servo ticks run.", snap.ticks),
        (
            "tuohy_servo_late_ticks_total",
            "Servo ticks later than 1.5 ms.",
            snap.late_ticks,
        ),
        (
            "tuohy_servo_dropped_samples_total",
            "Samples the server had no room for.",
            snap.dropped_samples,
        ),
        (
            "tuohy_servo_faults_total",
            "Times the safety layer cut the force.",
            snap.faults,
        ),
        (
            "tuohy_sessions_started_total",
            "Sessions started.",
            u64::from(s.sessions_started()),
        ),
        (
            "tuohy_signin_passwords_checked_total",
            "Passwords argon2 has verified (sign-ins past the limiter).",
            app.verifier().checked(),
        ),
    ] {
        let _ = writeln!(
            out,
            "# HELP {name} {help}\n# TYPE {name} counter\n{name} {value}"
        );
    }
    let _ = writeln!(
        out,
        "# HELP tuohy_live_clients Live WebSocket clients.\n# TYPE tuohy_live_clients gauge\ntuohy_live_clients {}",
        app.clients()
    );
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out))
}

/// The HTTP API's OpenAPI document, generated from the handlers and their types. (The live
/// socket's messages are described by shared-schema/.)
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "Tuohy epidural trainer",
        description = "The station's HTTP API. The live WebSocket at /api/live speaks the messages of shared-schema/."
    ),
    paths(
        health,
        device,
        patient,
        metrics,
        recording,
        crate::auth::sign_in,
        crate::auth::sign_out,
        crate::auth::me,
        crate::auth::station_sign_in,
        crate::auth::station_sign_out,
        crate::auth::station_trainees,
        crate::review::cohorts,
        crate::review::create_cohort,
        crate::review::place_trainee,
        crate::review::board,
        crate::review::trainees,
        crate::review::trainee,
        crate::review::sessions,
        crate::review::session,
        crate::review::comment,
        crate::review::reference,
        crate::review::references,
        crate::review::ratings,
        crate::review::rate,
        crate::review::agreement,
        crate::export_route::export
    ),
    components(schemas(
        HealthBody,
        DeviceBody,
        ErrorBody,
        tuohy_protocol::PatientView,
        tuohy_protocol::DeviceView,
        api::SessionRow,
        api::SessionDetail,
        api::ChallengeRow,
        api::Trainee,
        api::Instructor,
        api::Board,
        api::BoardEntry,
        api::BoardMe,
        api::Comment,
        api::SessionListed,
        api::TraineeListed,
        api::Attempt,
        api::AttemptMetrics,
        api::SignIn,
        api::SignedIn,
        api::Me,
        api::StationTrainee,
        api::BoardBody,
        api::TraineePage,
        api::NewComment,
        api::ReferenceMark,
        api::ChecklistItem,
        api::ChecklistMark,
        api::Rating,
        api::NewRating,
        api::SessionRatings,
        api::ItemAgreement,
        api::Agreement
    ))
)]
struct ApiDoc;

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(<ApiDoc as utoipa::OpenApi>::openapi())
}
