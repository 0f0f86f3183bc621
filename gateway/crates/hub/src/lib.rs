//! The hub (`docs/hub.md`): one service for many stations. Stations dial out and push their
//! ended attempts (metadata, then the recording by a resumable upload); the hub keeps them in
//! PostgreSQL and an object store, and ranks them on boards across stations and sites.
//!
//! The pieces: [`db`] (the pool and the migrations), [`identity`] (sites, station tokens, the
//! audit log), [`objects`] (where recordings go), [`ingest`] (the stations' routes), [`boards`],
//! [`instructors`] and [`review`] (the review pages' routes, across stations and sites), [`live`]
//! (watching a station's running attempt).

pub mod boards;
pub mod db;
pub mod exports;
pub mod identity;
pub mod ingest;
pub mod instructors;
pub mod live;
pub mod marks;
pub mod objects;
pub mod retention;
pub mod review;
pub mod trainees;

use std::sync::Arc;

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
pub use tuohy_protocol::hub::HubError;

/// What a running hub shares between its handlers.
#[derive(Clone)]
pub struct Hub {
    /// PostgreSQL.
    pub db: deadpool_postgres::Pool,
    /// Where recordings and the pieces of their uploads go.
    pub objects: Arc<dyn object_store::ObjectStore>,
    /// Station tokens checked lately.
    pub tokens: Arc<identity::TokenCache>,
    /// Boards answered lately.
    pub boards: Arc<boards::BoardCache>,
    /// Failed sign-ins, per address and per name (the station's limiter).
    pub limiter: Arc<tuohy_server::auth::Limiter>,
    /// The stations' live feeds.
    pub live: Arc<live::Feeds>,
    /// Where instructors' passwords are checked (the station's bounded pool).
    pub verifier: Arc<tuohy_server::auth::Verifier>,
    /// The web app's folder (relative to the repository's root; the app built into the binary
    /// when it has no `index.html`).
    pub web: std::path::PathBuf,
}

/// A hub's configuration (`tuohy hub`'s options).
#[derive(Debug, Clone)]
pub struct HubConfig {
    /// PostgreSQL's URL (`postgres://user@host:port/db`).
    pub database: String,
    /// Where recordings go: `file:///path` or `s3://bucket/prefix`.
    pub store: String,
}

impl Hub {
    /// Connects to the database, applies its migrations, and opens the object store.
    pub async fn open(config: &HubConfig) -> Result<Self, Failure> {
        let db = db::pool(&config.database)?;
        db::migrate(&db).await?;
        let objects = objects::open(&config.store)?;
        Ok(Self {
            db,
            objects,
            tokens: Arc::default(),
            boards: Arc::default(),
            limiter: Arc::default(),
            live: Arc::default(),
            verifier: Arc::default(),
            web: "web/dist".into(),
        })
    }

    /// The routes stations call, the hub's health, the review pages' routes and the web app.
    pub fn router(&self) -> axum::Router {
        let api = ingest::routes()
            .merge(boards::routes())
            .merge(review::routes())
            .merge(live::routes())
            .route("/api/hub/v1/health", axum::routing::get(health))
            // The hub has no trainer: its web app starts at the review pages.
            .route(
                "/",
                axum::routing::get(|| async { axum::response::Redirect::to("/review/sessions") }),
            );
        tuohy_server::with_web(api, &self.web).with_state(self.clone())
    }
}

/// `GET /api/hub/v1/health` (no token: for a load balancer or a container's check): 200 when
/// the database answers and the object store can be read, else 503 saying which fails.
async fn health(axum::extract::State(hub): axum::extract::State<Hub>) -> Response {
    use object_store::ObjectStoreExt as _;
    let database = match hub.db.get().await {
        Ok(client) => match client.query_one("SELECT 1", &[]).await {
            Ok(_) => "ok".to_owned(),
            Err(e) => Failure::from(e).to_string(),
        },
        Err(e) => Failure::from(e).to_string(),
    };
    // A key that is never written: "not found" is an answer, so the store is there.
    let store = match hub
        .objects
        .head(&object_store::path::Path::from("health/never-written"))
        .await
    {
        Ok(_) | Err(object_store::Error::NotFound { .. }) => "ok".to_owned(),
        Err(e) => Failure::from(e).to_string(),
    };
    let status = if database == "ok" && store == "ok" {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (
        status,
        axum::Json(serde_json::json!({ "database": database, "store": store })),
    )
        .into_response()
}

/// Why the hub cannot do what was asked: the status and body every route answers with.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// No token, or one the hub does not know (or revoked).
    #[error("{0}")]
    Unauthorized(String),
    /// What was sent is not what the hub takes (the sentence says why).
    #[error("{0}")]
    Invalid(String),
    /// What was asked for is not there.
    #[error("{0}")]
    NotFound(String),
    /// The attempt exists with other content.
    #[error("{0}")]
    Conflict(String),
    /// An upload's piece does not start where the hub's copy ends.
    #[error("{message}")]
    OffsetMismatch {
        /// The sentence.
        message: String,
        /// Where the hub's copy ends.
        offset: u64,
    },
    /// The whole recording's SHA-256 is not the one its attempt names: refused, to be sent again.
    #[error("{0}")]
    HashMismatch(String),
    /// The database failed.
    #[error("the hub's database: {}", db_message(.0))]
    Db(#[from] tokio_postgres::Error),
    /// No connection to the database could be had.
    #[error("the hub's database is unavailable: {0}")]
    Pool(#[from] deadpool_postgres::PoolError),
    /// The object store failed.
    #[error("the hub's object store: {0}")]
    Objects(#[from] object_store::Error),
    /// The hub's configuration is wrong (at its start).
    #[error("{0}")]
    Config(String),
}

impl Failure {
    fn parts(&self) -> (StatusCode, &'static str) {
        match self {
            Self::Unauthorized(_) => (StatusCode::UNAUTHORIZED, "unauthorized"),
            Self::Invalid(_) => (StatusCode::UNPROCESSABLE_ENTITY, "invalid"),
            Self::NotFound(_) => (StatusCode::NOT_FOUND, "not_found"),
            Self::Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            Self::OffsetMismatch { .. } => (StatusCode::CONFLICT, "offset_mismatch"),
            Self::HashMismatch(_) => (StatusCode::UNPROCESSABLE_ENTITY, "hash_mismatch"),
            Self::Db(_) | Self::Pool(_) | Self::Objects(_) | Self::Config(_) => {
                (StatusCode::SERVICE_UNAVAILABLE, "unavailable")
            }
        }
    }
}

impl IntoResponse for Failure {
    fn into_response(self) -> Response {
        let (status, code) = self.parts();
        if status == StatusCode::SERVICE_UNAVAILABLE {
            tracing::error!(error = %self, "a hub request failed");
        }
        let offset = match &self {
            Self::OffsetMismatch { offset, .. } => Some(*offset),
            _ => None,
        };
        let body = HubError {
            code: code.into(),
            message: self.to_string(),
            offset,
        };
        (status, axum::Json(body)).into_response()
    }
}

/// What PostgreSQL said, where it said something (tokio-postgres' own text is only "db error").
fn db_message(e: &tokio_postgres::Error) -> String {
    match e.as_db_error() {
        Some(db) => format!("{} ({})", db.message(), db.code().code()),
        None => e.to_string(),
    }
}

/// Wall-clock seconds now.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

pub use tuohy_protocol::hub::hex;

/// The bytes of lowercase or uppercase hex; `None` if it is not hex of even length.
pub fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Serves the hub's routes on `listener` (over TLS when `tls` is given, plain HTTP for a reverse
/// proxy on the same host when not) until `stop` is cancelled, within the remote listener's
/// connection limits.
pub async fn serve(
    hub: Hub,
    listener: tokio::net::TcpListener,
    tls: Option<axum_server::tls_rustls::RustlsConfig>,
    limits: tuohy_server::listener::Limits,
    stop: tokio_util::sync::CancellationToken,
) -> std::io::Result<()> {
    let router = hub
        .router()
        .layer(axum::Extension(review::Tls(tls.is_some())));
    let acceptor = tls.map(|t| tokio_rustls::TlsAcceptor::from(t.get_inner()));
    tuohy_server::listener::serve(listener, router, acceptor, limits, stop).await
}

/// The hub's connection limits: the remote listener's, with room for many stations behind one
/// address (a centre's NAT) and a minute for an upload's piece.
pub fn connection_limits() -> tuohy_server::config::Connections {
    tuohy_server::config::Connections {
        max: 2048,
        max_per_address: 512,
        request_timeout_s: 60.0,
        ..tuohy_server::config::Connections::remote_defaults()
    }
}
