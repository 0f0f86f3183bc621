//! `tuohy serve`: the trainer's server on the station.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Args;
use tuohy_model::Params;
use tuohy_server::{App, Config};

use crate::UsageError;

/// `tuohy serve` flags (each overrides the configuration file).
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The device: sim, touch, or replay:FILE.
    #[arg(long, value_name = "DEVICE")]
    device: Option<String>,
    /// A second device on the syringe's plunger: touch:NAME, a second Touch by its name in Touch
    /// Setup (with --device touch).
    #[arg(long, value_name = "DEVICE")]
    syringe: Option<String>,
    /// Where to listen (loopback unless deliberately otherwise).
    #[arg(long, value_name = "ADDR")]
    listen: Option<SocketAddr>,
    /// The data directory (sessions, recordings, database).
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// The configuration file (default: the repository's config/tuohy.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Also listen here for instructors' remote review (the web app, sign-in and the review
    /// routes only), with TLS unless --remote-plain.
    #[arg(long, value_name = "ADDR")]
    remote: Option<SocketAddr>,
    /// The remote listener's certificate chain (PEM).
    #[arg(long, value_name = "PEM")]
    tls_cert: Option<PathBuf>,
    /// The remote listener's private key (PEM).
    #[arg(long, value_name = "PEM")]
    tls_key: Option<PathBuf>,
    /// Serve the remote listener as plain HTTP, for a reverse proxy on this host that terminates
    /// TLS.
    #[arg(long)]
    remote_plain: bool,
}

/// Runs the server until Ctrl-C or SIGTERM.
pub fn run(params: Params, args: &ServeArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => Config::load(path).map_err(|e| UsageError(e.to_string()))?,
        None => Config::defaults(),
    };
    if let Some(d) = &args.device {
        config.station.device = d.clone();
    }
    if let Some(d) = &args.syringe {
        config.station.syringe = d.clone();
    }
    if let Some(l) = args.listen {
        config.server.listen = l;
    }
    if let Some(d) = &args.data {
        config.station.data_dir = d.clone();
    }
    if let Some(r) = args.remote {
        config.remote.enabled = true;
        config.remote.listen = r;
    }
    if let Some(c) = &args.tls_cert {
        config.remote.tls_cert = c.clone();
    }
    if let Some(k) = &args.tls_key {
        config.remote.tls_key = k.clone();
    }
    if args.remote_plain {
        config.remote.tls = false;
    }
    config.check().map_err(|e| UsageError(e.to_string()))?;
    init_logging();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(config.server.listen)
            .await
            .with_context(|| format!("cannot listen on {}", config.server.listen))?;
        let port = listener.local_addr()?.port();
        let remote = config.remote.clone();
        let remote = if remote.enabled {
            let l = std::net::TcpListener::bind(remote.listen)
                .with_context(|| format!("cannot listen on {} (remote)", remote.listen))?;
            let tls = if remote.tls {
                Some(
                    tuohy_server::remote_tls(&remote.tls_cert, &remote.tls_key)
                        .await
                        .map_err(|e| UsageError(e.to_string()))?,
                )
            } else {
                None
            };
            Some((l, tls))
        } else {
            None
        };
        let app = App::start(config, Arc::new(params), port).map_err(|e| anyhow::anyhow!("{e}"))?;
        tracing::info!(url = %format!("http://127.0.0.1:{port}"), "the trainer is up");
        let remote = remote.map(|(l, tls)| {
            let scheme = if tls.is_some() { "https" } else { "http" };
            if let Ok(a) = l.local_addr() {
                tracing::info!(url = %format!("{scheme}://{a}"), "remote review is up");
            }
            tokio::spawn(tuohy_server::serve_remote(app.clone(), l, tls))
        });
        let served = tuohy_server::serve(app, listener, shutdown_signal())
            .await
            .context("the server failed");
        if let Some(task) = remote {
            match tokio::time::timeout(std::time::Duration::from_secs(6), task).await {
                Ok(Ok(Err(e))) => tracing::error!(error = %e, "the remote listener failed"),
                Ok(Err(e)) => tracing::error!(error = %e, "the remote listener panicked"),
                Err(_) => tracing::warn!("the remote listener did not stop in time"),
                Ok(Ok(Ok(()))) => {}
            }
        }
        served
    })
}

/// Logs to stderr, at the level `RUST_LOG` asks (`info` by default).
pub(crate) fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_target(false)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

/// Ctrl-C or SIGTERM.
pub(crate) async fn shutdown_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}
