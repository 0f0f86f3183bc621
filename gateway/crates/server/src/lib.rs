//! The trainer's server: the station (device and servo loop), the live WebSocket, the HTTP API
//! and the web app's files, on axum and tokio.
//!
//! [`router`] builds the whole `Router` (tests call it without a network); [`serve`] runs it on
//! a listener the caller binds (tests bind port 0) until the shutdown future resolves, then
//! closes every socket with a reason.

pub mod agreement;
pub mod auth;
pub mod config;
pub mod export;
mod export_route;
mod http;
pub mod hub_link;
pub mod hub_live;
pub mod listener;
pub mod live;
mod params;
pub mod recording;
mod review;
pub mod station;
pub mod store;
pub mod tissue_path;

use std::future::Future;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use tokio_util::sync::CancellationToken;
use tuohy_model::Params;

pub use config::Config;
pub use export_route::{ExportParams, download};
pub use http::{ApiError, Body, remote_router, router, with_web};
pub use params::Params as QueryParams;
pub use review::{
    BoardParams, CusumParams, DIFFICULTIES, MODES, checklist_of, comment_text, one_of,
    rating_marks, reference_mark,
};
use station::StartError;
pub use station::StationHandle;
use store::SessionStore;

/// The application's shared state: cheap to clone.
#[derive(Clone)]
pub struct App(Arc<Inner>);

struct Inner {
    config: Config,
    /// The sessions, trainees, instructors and boards, for the review routes and the station.
    store: Arc<dyn SessionStore>,
    /// The device and its loop; none on a review-only server.
    station: Option<StationHandle>,
    cancel: CancellationToken,
    /// Live sockets that have not said hello yet (`server.max_pending_clients`).
    pending: AtomicUsize,
    /// Watching sockets (at most `server.max_clients - 1`: the controller's place is kept).
    watchers: AtomicUsize,
    /// The controlling socket (0 or 1; the station decides who controls).
    controllers: AtomicUsize,
    next_client: AtomicU64,
    port: u16,
    started: tokio::time::Instant,
    /// Failed sign-ins per address and name.
    limiter: auth::Limiter,
    /// The bounded pool passwords are verified on.
    verifier: auth::Verifier,
    /// Tokens already checked against the store.
    tokens: auth::TokenCache,
}

impl App {
    /// Opens the store, starts the station on it and prepares the application for a server on
    /// `port`.
    pub fn start(config: Config, params: Arc<Params>, port: u16) -> Result<Self, StartError> {
        let store = open_store(&config)?;
        let station = StationHandle::start(params, &config, Arc::clone(&store))?;
        let wake = station.hub_wake();
        let app = Self::new(config, store, Some(station), port);
        if !app.config().hub.url.is_empty() {
            match tokio::runtime::Handle::try_current() {
                Ok(runtime) => {
                    runtime.spawn(hub_live::run(app.clone()));
                    runtime.spawn(hub_link::run(
                        Arc::clone(&app.0.store),
                        app.recordings_dir(),
                        app.config().hub.clone(),
                        wake,
                        app.cancel_token(),
                    ));
                }
                Err(_) => tracing::error!("no async runtime: the hub's sender does not run"),
            }
        }
        Ok(app)
    }

    /// The review routes alone on the configured data directory's sessions: no device, no loop,
    /// no live socket (those routes answer 503).
    pub fn without_station(config: Config, port: u16) -> Result<Self, StartError> {
        let store = open_store(&config)?;
        Ok(Self::new(config, store, None, port))
    }

    fn new(
        config: Config,
        store: Arc<dyn SessionStore>,
        station: Option<StationHandle>,
        port: u16,
    ) -> Self {
        Self(Arc::new(Inner {
            config,
            store,
            station,
            cancel: CancellationToken::new(),
            pending: AtomicUsize::new(0),
            watchers: AtomicUsize::new(0),
            controllers: AtomicUsize::new(0),
            next_client: AtomicU64::new(1),
            port,
            started: tokio::time::Instant::now(),
            limiter: auth::Limiter::default(),
            verifier: auth::Verifier::default(),
            tokens: auth::TokenCache::default(),
        }))
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.0.config
    }

    /// The station; none on a review-only server.
    pub fn station(&self) -> Option<&StationHandle> {
        self.0.station.as_ref()
    }

    /// The station, or the 503 a review-only server answers for the routes that need one.
    pub(crate) fn station_or_unavailable(&self) -> Result<&StationHandle, http::ApiError> {
        self.station().ok_or_else(|| {
            http::ApiError::new(
                axum::http::StatusCode::SERVICE_UNAVAILABLE,
                "this server runs no station: it serves the review routes only",
            )
        })
    }

    /// Seconds since the application started.
    pub fn uptime_s(&self) -> f64 {
        self.0.started.elapsed().as_secs_f64()
    }

    /// The session store.
    pub fn store(&self) -> &dyn SessionStore {
        self.0.store.as_ref()
    }

    /// Runs `work` on the session store on tokio's blocking pool (SQLite's calls block, and a
    /// board or a trainee's history can take milliseconds), never on an async worker.
    pub(crate) async fn on_store<T: Send + 'static>(
        &self,
        work: impl FnOnce(&dyn SessionStore) -> Result<T, http::ApiError> + Send + 'static,
    ) -> Result<T, http::ApiError> {
        let store = Arc::clone(&self.0.store);
        tokio::task::spawn_blocking(move || work(store.as_ref()))
            .await
            .map_err(http::ApiError::internal)?
    }

    /// Where the sessions' recordings are.
    pub fn recordings_dir(&self) -> std::path::PathBuf {
        self.0.config.station.recordings()
    }

    /// The token every socket watches for shutdown.
    pub fn cancel_token(&self) -> CancellationToken {
        self.0.cancel.clone()
    }

    /// The limiter of failed sign-ins.
    pub fn limiter(&self) -> &auth::Limiter {
        &self.0.limiter
    }

    /// The pool passwords are verified on, and its count of passwords checked.
    pub fn verifier(&self) -> &auth::Verifier {
        &self.0.verifier
    }

    /// The tokens already checked.
    pub(crate) fn tokens(&self) -> &auth::TokenCache {
        &self.0.tokens
    }

    /// Live sockets open now: waiting to say hello, watching and controlling.
    pub fn clients(&self) -> usize {
        self.0.pending.load(Ordering::Relaxed)
            + self.0.watchers.load(Ordering::Relaxed)
            + self.0.controllers.load(Ordering::Relaxed)
    }

    fn next_client_id(&self) -> u64 {
        self.0.next_client.fetch_add(1, Ordering::Relaxed)
    }

    fn counter(&self, kind: SlotKind) -> &AtomicUsize {
        match kind {
            SlotKind::Pending => &self.0.pending,
            SlotKind::Watcher => &self.0.watchers,
            SlotKind::Controller => &self.0.controllers,
        }
    }

    /// Counts a socket of `kind` in; `None` when its budget is spent. The guard counts it out.
    pub(crate) fn admit(&self, kind: SlotKind) -> Option<ClientSlot> {
        let s = &self.0.config.server;
        let max = match kind {
            SlotKind::Pending => s.max_pending_clients,
            SlotKind::Watcher => s.max_clients - 1,
            SlotKind::Controller => 1,
        };
        let admitted = self
            .counter(kind)
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                (n < max).then_some(n + 1)
            })
            .is_ok();
        admitted.then(|| ClientSlot(self.clone(), kind))
    }

    /// Whether a browser page from `origin` may open the live socket.
    pub fn origin_allowed(&self, origin: &str) -> bool {
        let port = self.0.port;
        let own = [
            format!("http://127.0.0.1:{port}"),
            format!("http://localhost:{port}"),
            format!("http://[::1]:{port}"),
        ];
        own.iter().any(|o| o == origin)
            || self
                .0
                .config
                .server
                .allowed_origins
                .iter()
                .any(|o| o == origin)
    }

    /// Whether a request's Host names this station (loopback names, or configured ones).
    pub fn host_allowed(&self, host: &str) -> bool {
        let name = host_name(host);
        matches!(name, "localhost" | "127.0.0.1" | "::1" | "::ffff:127.0.0.1")
            || self.0.config.server.allowed_hosts.iter().any(|h| h == name)
    }
}

/// The session store in the configured data directory (made if new).
fn open_store(config: &Config) -> Result<Arc<dyn SessionStore>, StartError> {
    let dir = &config.station.data_dir;
    std::fs::create_dir_all(dir).map_err(|source| StartError::DataDir {
        path: dir.clone(),
        source,
    })?;
    let db = config.station.database();
    match store::SqliteStore::open(&db) {
        Ok(store) => Ok(Arc::new(store)),
        Err(source) => Err(StartError::Store { path: db, source }),
    }
}

/// The remote listener's TLS: rustls with the ring provider, from PEM files (the chain, then
/// the private key).
pub async fn remote_tls(
    cert: &std::path::Path,
    key: &std::path::Path,
) -> std::io::Result<axum_server::tls_rustls::RustlsConfig> {
    // The process's one provider; installing it twice is harmless (the second call says so).
    // ring, not aws-lc-rs: aws-lc-rs needs cmake and a C toolchain to build. rustls 0.23.48
    // deprecates ring's provider only because it lacks post-quantum key exchange.
    #[allow(deprecated)]
    let _already = rustls::crypto::ring::default_provider()
        .install_default()
        .is_err();
    axum_server::tls_rustls::RustlsConfig::from_pem_file(cert, key)
        .await
        .map_err(|e| {
            std::io::Error::new(
                e.kind(),
                format!(
                    "TLS certificate {} or key {}: {e}",
                    cert.display(),
                    key.display()
                ),
            )
        })
}

/// Serves the remote review listener ([`remote_router`]) on `listener`, with TLS when `tls` is
/// given and plain HTTP (for a reverse proxy on the same host) when not, within
/// `remote.connections`' limits, until the app shuts down (its cancellation token: [`serve`]'s
/// shutdown stops both listeners).
pub async fn serve_remote(
    app: App,
    listener: std::net::TcpListener,
    tls: Option<axum_server::tls_rustls::RustlsConfig>,
) -> std::io::Result<()> {
    listener.set_nonblocking(true)?;
    let listener = tokio::net::TcpListener::from_std(listener)?;
    let local = listener.local_addr()?;
    let router = remote_router(app.clone(), tls.is_some());
    let acceptor = tls.map(|t| tokio_rustls::TlsAcceptor::from(t.get_inner()));
    if acceptor.is_some() {
        tracing::info!(%local, "serving remote review over TLS");
    } else {
        tracing::warn!(%local, "serving remote review over plain HTTP: only behind a reverse proxy on this host that terminates TLS");
    }
    let limits = listener::Limits::from(&app.config().remote.connections);
    listener::serve(listener, router, acceptor, limits, app.cancel_token()).await
}

/// Whether `ip` is this machine's: a loopback address, also written as an IPv4-mapped IPv6
/// address (`::ffff:127.0.0.1`, what a dual-stack `[::]` listener sees from 127.0.0.1).
pub fn is_loopback(ip: std::net::IpAddr) -> bool {
    ip.to_canonical().is_loopback()
}

/// A Host header's name without its port (`[::1]:8080` is `::1`).
pub fn host_name(host: &str) -> &str {
    match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(n, _port)| n),
    }
}

/// The budgets a live socket counts against: before its hello, then as what it said it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SlotKind {
    Pending,
    Watcher,
    Controller,
}

/// A live socket's place, given back when dropped.
pub(crate) struct ClientSlot(App, SlotKind);

impl Drop for ClientSlot {
    fn drop(&mut self) {
        self.0.counter(self.1).fetch_sub(1, Ordering::SeqCst);
    }
}

/// Serves `app` on `listener` within `server.connections`' limits until `shutdown` resolves;
/// then, in order: force to zero, the open session closed, every socket closed with a reason,
/// the listener (its connections have [`listener::DRAIN_DEADLINE`] to finish), and the servo
/// loop stopped.
pub async fn serve(
    app: App,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let local = listener.local_addr()?;
    if !is_loopback(local.ip()) {
        tracing::warn!(%local, "listening beyond loopback: make sure this is deliberate (the control socket still accepts only the station itself)");
    }
    tracing::info!(%local, "serving");
    let station = app.station().cloned();
    let cancel = app.cancel_token();
    let stopping = cancel.clone();
    tokio::spawn(async move {
        tokio::select! {
            () = shutdown => {}
            () = stopping.cancelled() => {}
        }
        if let Some(station) = station {
            tracing::info!("shutting down: force to zero first");
            let _stopped = tokio::task::spawn_blocking(move || station.shutdown())
                .await
                .is_ok();
        }
        stopping.cancel();
    });
    let limits = listener::Limits::from(&app.config().server.connections);
    listener::serve(listener, router(app.clone()), None, limits, cancel).await
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a runtime of one worker, a slow store call leaves the worker free: another task keeps
    /// its 10 ms beat all through a 300 ms call.
    #[tokio::test(flavor = "current_thread")]
    async fn a_store_call_runs_off_the_async_worker() {
        // The folder goes however the test ends.
        struct Folder(std::path::PathBuf);
        impl Drop for Folder {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
        let dir =
            Folder(std::env::temp_dir().join(format!("tuohy-on-store-{}", std::process::id())));
        let mut config = Config::defaults();
        config.station.data_dir = dir.0.clone();
        let app = App::without_station(config, 0).unwrap();
        let beats = Arc::new(AtomicUsize::new(0));
        let ticker = {
            let beats = Arc::clone(&beats);
            tokio::spawn(async move {
                let mut every = tokio::time::interval(std::time::Duration::from_millis(10));
                loop {
                    every.tick().await;
                    beats.fetch_add(1, Ordering::Relaxed);
                }
            })
        };
        let trainees = app
            .on_store(|store| {
                std::thread::sleep(std::time::Duration::from_millis(300));
                store.all_trainees().map_err(http::ApiError::internal)
            })
            .await
            .unwrap();
        ticker.abort();
        assert!(trainees.is_empty());
        let n = beats.load(Ordering::Relaxed);
        assert!(n >= 15, "the other task beat {n} times in 300 ms");
    }
}
