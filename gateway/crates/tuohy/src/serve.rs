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
    /// Where to listen (loopback unless deliberately otherwise).
    #[arg(long, value_name = "ADDR")]
    listen: Option<SocketAddr>,
    /// The data directory (sessions, recordings, database).
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// The configuration file (default: the repository's config/tuohy.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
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
    if let Some(l) = args.listen {
        config.server.listen = l;
    }
    if let Some(d) = &args.data {
        config.station.data_dir = d.clone();
    }
    config.check().map_err(|e| UsageError(e.to_string()))?;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_target(false)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(config.server.listen)
            .await
            .with_context(|| format!("cannot listen on {}", config.server.listen))?;
        let port = listener.local_addr()?.port();
        let app = App::start(config, Arc::new(params), port).map_err(|e| anyhow::anyhow!("{e}"))?;
        tracing::info!(url = %format!("http://127.0.0.1:{port}"), "the trainer is up");
        tuohy_server::serve(app, listener, shutdown_signal())
            .await
            .context("the server failed")
    })
}

async fn shutdown_signal() {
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
