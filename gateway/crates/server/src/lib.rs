//! The trainer's server: the station (device and servo loop), the live WebSocket, the HTTP API
//! and the web app's files, on axum and tokio.
//!
//! [`router`] builds the whole `Router` (tests call it without a network); [`serve`] runs it on
//! a listener the caller binds (tests bind port 0) until the shutdown future resolves, then
//! closes every socket with a reason.

pub mod auth;
pub mod config;
mod http;
pub mod live;
pub mod recording;
mod review;
pub mod station;
pub mod store;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use tokio_util::sync::CancellationToken;
use tuohy_model::Params;

pub use config::Config;
pub use http::{remote_router, router};
pub use station::Station;

/// The application's shared state: cheap to clone.
#[derive(Clone)]
pub struct App(Arc<Inner>);

struct Inner {
    config: Config,
    station: Arc<Station>,
    cancel: CancellationToken,
    clients: AtomicUsize,
    next_client: AtomicU64,
    port: u16,
    /// Failed sign-ins per address and name.
    limiter: auth::Limiter,
    /// Tokens already checked against the store.
    tokens: auth::TokenCache,
}

impl App {
    /// Starts the station and prepares the application for a server on `port`.
    pub fn start(
        config: Config,
        params: Arc<Params>,
        port: u16,
    ) -> Result<Self, station::anyhow_like::Error> {
        let station = Station::start(params, &config)?;
        Ok(Self(Arc::new(Inner {
            config,
            station,
            cancel: CancellationToken::new(),
            clients: AtomicUsize::new(0),
            next_client: AtomicU64::new(1),
            port,
            limiter: auth::Limiter::default(),
            tokens: auth::TokenCache::default(),
        })))
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.0.config
    }

    /// The station.
    pub fn station(&self) -> &Arc<Station> {
        &self.0.station
    }

    /// The token every socket watches for shutdown.
    pub fn cancel_token(&self) -> CancellationToken {
        self.0.cancel.clone()
    }

    /// The limiter of failed sign-ins.
    pub fn limiter(&self) -> &auth::Limiter {
        &self.0.limiter
    }

    /// The tokens already checked.
    pub(crate) fn tokens(&self) -> &auth::TokenCache {
        &self.0.tokens
    }

    /// Live clients connected now.
    pub fn clients(&self) -> usize {
        self.0.clients.load(Ordering::Relaxed)
    }

    fn next_client_id(&self) -> u64 {
        self.0.next_client.fetch_add(1, Ordering::Relaxed)
    }

    /// Counts a client in; `None` when the limit is reached. The guard counts it out.
    fn admit(&self) -> Option<ClientSlot> {
        let max = self.0.config.server.max_clients;
        let admitted = self
            .0
            .clients
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| {
                (n < max).then_some(n + 1)
            })
            .is_ok();
        admitted.then(|| ClientSlot(self.clone()))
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
        matches!(name, "localhost" | "127.0.0.1" | "::1")
            || self.0.config.server.allowed_hosts.iter().any(|h| h == name)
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
/// given and plain HTTP (for a reverse proxy on the same host) when not, until the app shuts
/// down (its cancellation token: [`serve`]'s shutdown stops both listeners).
pub async fn serve_remote(
    app: App,
    listener: std::net::TcpListener,
    tls: Option<axum_server::tls_rustls::RustlsConfig>,
) -> std::io::Result<()> {
    listener.set_nonblocking(true)?;
    let local = listener.local_addr()?;
    let router = remote_router(app.clone(), tls.is_some())
        .into_make_service_with_connect_info::<SocketAddr>();
    let handle = axum_server::Handle::new();
    let cancel = app.cancel_token();
    let stopping = handle.clone();
    tokio::spawn(async move {
        cancel.cancelled().await;
        stopping.graceful_shutdown(Some(DRAIN_DEADLINE));
    });
    match tls {
        Some(tls) => {
            tracing::info!(%local, "serving remote review over TLS");
            let mut server = axum_server::from_tcp_rustls(listener, tls).handle(handle);
            time_out_headers(server.http_builder());
            server.serve(router).await
        }
        None => {
            tracing::warn!(%local, "serving remote review over plain HTTP: only behind a reverse proxy on this host that terminates TLS");
            let mut server = axum_server::from_tcp(listener).handle(handle);
            time_out_headers(server.http_builder());
            server.serve(router).await
        }
    }
}

/// How long a remote client may take to send a request's headers before its connection is
/// closed: a client that opens connections and trickles bytes must not hold them for ever.
pub const REMOTE_HEADER_READ_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Applies [`REMOTE_HEADER_READ_TIMEOUT`] (hyper needs a timer for it; without one it has none).
fn time_out_headers(
    builder: &mut hyper_util::server::conn::auto::Builder<hyper_util::rt::TokioExecutor>,
) {
    builder
        .http1()
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(REMOTE_HEADER_READ_TIMEOUT);
}

/// A Host header's name without its port (`[::1]:8080` is `::1`).
pub fn host_name(host: &str) -> &str {
    match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(n, _port)| n),
    }
}

/// A live client's place, given back when dropped.
struct ClientSlot(App);

impl Drop for ClientSlot {
    fn drop(&mut self) {
        self.0.0.clients.fetch_sub(1, Ordering::SeqCst);
    }
}

/// How long open connections may keep the server alive once it is shutting down.
const DRAIN_DEADLINE: std::time::Duration = std::time::Duration::from_secs(5);

/// Serves `app` on `listener` until `shutdown` resolves; then, in order: force to zero, the open
/// session closed, every socket closed with a reason, the listener, and the servo loop stopped.
pub async fn serve(
    app: App,
    listener: tokio::net::TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let local = listener.local_addr()?;
    if !local.ip().is_loopback() {
        tracing::warn!(%local, "listening beyond loopback: make sure this is deliberate (the control socket still accepts only the station itself)");
    }
    tracing::info!(%local, "serving");
    let router = router(app.clone()).into_make_service_with_connect_info::<SocketAddr>();
    let station = Arc::clone(app.station());
    let cancel = app.cancel_token();
    let (drain_tx, drain_rx) = tokio::sync::oneshot::channel::<()>();
    let graceful = async move {
        shutdown.await;
        tracing::info!("shutting down: force to zero first");
        let st = Arc::clone(&station);
        let _stopped = tokio::task::spawn_blocking(move || st.shutdown())
            .await
            .is_ok();
        cancel.cancel();
        let _draining = drain_tx.send(()).is_ok();
    };
    // Frames are small and latency matters: no Nagle delay (it holds frames up to 40 ms).
    let listener = axum::serve::ListenerExt::tap_io(listener, |tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::warn!(error = %e, "cannot disable Nagle's algorithm on a connection");
        }
    });
    let server = axum::serve(listener, router).with_graceful_shutdown(graceful);
    // A connection that never finishes (a half-sent request) must not keep the server alive.
    tokio::select! {
        result = server.into_future() => result,
        () = async {
            if drain_rx.await.is_ok() {
                tokio::time::sleep(DRAIN_DEADLINE).await;
            } else {
                std::future::pending::<()>().await;
            }
        } => {
            tracing::warn!("connections still open {} s after shutdown began; closing anyway", DRAIN_DEADLINE.as_secs());
            Ok(())
        }
    }
}
