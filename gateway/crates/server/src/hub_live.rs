//! The station's live relay to its hub (`docs/hub.md`, "Live watching"): a WebSocket the
//! station dials out to, carrying what the live socket sends a watcher, at 30 Hz, and who is
//! training ([`LiveAttempt`]), so that instructors signed in to the hub can watch. Lossy and apart
//! from the recording: a frame the hub is slow to take is skipped, a broken relay is dialled
//! again after 1, 2, 4 ... 60 s. Nothing the hub sends reaches the station: the relay reads only
//! to see the socket close.

use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio::sync::broadcast::error::RecvError;
use tokio_tungstenite::tungstenite::{self, Message};
use tuohy_protocol::hub::{LIVE_PATH, LIVE_RATE_HZ, LiveAttempt};
use tuohy_protocol::{self as proto, Outcome, Role, ServerMessage};

use crate::App;

/// How long one frame may take to leave before the relay is dropped and dialled again.
const SEND_DEADLINE: Duration = Duration::from_secs(2);
/// How often the relay sends a fresh snapshot (ours): a watcher who joins at the hub gets the
/// last one and what followed it, and the hub keeps only what follows the last.
const SNAPSHOT_EVERY: Duration = Duration::from_secs(10);
/// The longest wait between two tries.
const MAX_BACKOFF: Duration = Duration::from_secs(60);

/// The hub's live URL from its HTTP URL (`http` to `ws`, `https` to `wss`).
pub fn live_url(hub_url: &str) -> Result<url::Url, String> {
    let mut u = url::Url::parse(hub_url).map_err(|e| format!("the hub's URL {hub_url:?}: {e}"))?;
    let scheme = match u.scheme() {
        "http" => "ws",
        "https" => "wss",
        other => {
            return Err(format!(
                "the hub's URL has scheme {other:?}, not http or https"
            ));
        }
    };
    u.set_scheme(scheme)
        .map_err(|()| format!("cannot make {hub_url:?} a WebSocket URL"))?;
    u.set_path(LIVE_PATH);
    Ok(u)
}

/// Relays the station to the hub until the server stops.
pub async fn run(app: App) {
    let config = app.config().hub.clone();
    let url = match live_url(&config.url) {
        Ok(u) => u,
        Err(e) => {
            tracing::error!(error = %e, "the live relay to the hub does not run");
            return;
        }
    };
    let stop = app.cancel_token();
    let token = config.token();
    let mut backoff = Duration::from_secs(1);
    loop {
        let started = tokio::time::Instant::now();
        let why = tokio::select! {
            r = relay(&app, &url, &token) => r,
            () = stop.cancelled() => return,
        };
        tracing::warn!(error = %why, "the live relay to the hub broke; dialling again in {} s", backoff.as_secs());
        if started.elapsed() > MAX_BACKOFF {
            backoff = Duration::from_secs(1);
        }
        tokio::select! {
            () = tokio::time::sleep(backoff) => {}
            () = stop.cancelled() => return,
        }
        backoff = (backoff * 2).min(MAX_BACKOFF);
    }
}

/// A byte stream the relay speaks over: TCP, or TLS over TCP.
trait Io: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> Io for T {}

type Socket = tokio_tungstenite::WebSocketStream<Box<dyn Io>>;

/// Dials the hub: TCP, then TLS for `wss` (the platform's roots, as the sender's), then the
/// WebSocket with the station's token.
async fn dial(url: &url::Url, token: &str) -> Result<Socket, String> {
    use tungstenite::client::IntoClientRequest as _;
    let mut request = url
        .as_str()
        .into_client_request()
        .map_err(|e| format!("the live URL {url}: {e}"))?;
    let bearer = format!("Bearer {token}")
        .parse()
        .map_err(|_| "the station's token is not a header value".to_owned())?;
    request
        .headers_mut()
        .insert(tungstenite::http::header::AUTHORIZATION, bearer);
    let host = url.host_str().unwrap_or_default().to_owned();
    let port = url.port_or_known_default().unwrap_or(443);
    let tcp = tokio::time::timeout(
        Duration::from_secs(10),
        tokio::net::TcpStream::connect((host.as_str(), port)),
    )
    .await
    .map_err(|_| format!("the hub at {host}:{port} does not answer"))?
    .map_err(|e| format!("the hub at {host}:{port} is unreachable: {e}"))?;
    let _nodelay = tcp.set_nodelay(true);
    let stream = if url.scheme() == "wss" {
        use rustls_platform_verifier::ConfigVerifierExt as _;
        let tls = rustls::ClientConfig::with_platform_verifier()
            .map_err(|e| format!("no TLS roots for the hub: {e}"))?;
        let name = rustls::pki_types::ServerName::try_from(host.clone())
            .map_err(|e| format!("the hub's name {host:?}: {e}"))?;
        let tls = tokio_rustls::TlsConnector::from(std::sync::Arc::new(tls))
            .connect(name, tcp)
            .await
            .map_err(|e| format!("TLS with the hub: {e}"))?;
        Box::new(tls) as Box<dyn Io>
    } else {
        Box::new(tcp)
    };
    let (socket, _) = tokio::time::timeout(
        Duration::from_secs(10),
        tokio_tungstenite::client_async(request, stream),
    )
    .await
    .map_err(|_| "the hub did not take the live socket in 10 s".to_owned())?
    .map_err(|e| match e {
        tungstenite::Error::Http(r) => format!(
            "the hub refused the live socket: {} {}",
            r.status(),
            r.body()
                .as_ref()
                .map(|b| String::from_utf8_lossy(b).into_owned())
                .unwrap_or_default()
        ),
        other => format!("the live socket: {other}"),
    })?;
    Ok(socket)
}

async fn put(socket: &mut Socket, text: String) -> Result<(), String> {
    match tokio::time::timeout(SEND_DEADLINE, socket.send(Message::text(text))).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(format!("the hub's socket: {e}")),
        Err(_) => Err(format!(
            "the hub took no frame for {} s",
            SEND_DEADLINE.as_secs()
        )),
    }
}

fn encode(m: &ServerMessage) -> String {
    serde_json::to_string(m).unwrap_or_default()
}

/// The running attempt of `session`, from the store.
async fn attempt_of(app: &App, session: Option<&proto::SessionView>) -> String {
    let running = session
        .filter(|s| s.outcome == Outcome::Running)
        .map(|s| i64::from(s.id));
    let attempt = match running {
        Some(id) => app
            .on_store(move |store| {
                store
                    .live_attempt(id)
                    .map_err(crate::http::ApiError::internal)
            })
            .await
            .unwrap_or_else(|e| {
                tracing::warn!(error = ?e, "the live relay cannot name the running attempt");
                None
            }),
        None => None,
    };
    serde_json::to_string(&LiveAttempt { attempt }).unwrap_or_default()
}

/// The station's snapshot (and its last tissue path), and the attempt it names.
async fn snapshot(
    app: &App,
    station: &crate::StationHandle,
    socket: &mut Socket,
) -> Result<(), String> {
    let snap = station.snapshot().await;
    let session = match &snap.message {
        ServerMessage::Snapshot { session, .. } => session.clone(),
        _ => None,
    };
    put(socket, attempt_of(app, session.as_ref()).await).await?;
    put(socket, encode(&snap.message)).await?;
    if let Some(path) = snap.tissue_path {
        put(socket, path.as_ref().to_owned()).await?;
    }
    Ok(())
}

/// One relay, until it breaks (the reason).
async fn relay(app: &App, url: &url::Url, token: &str) -> String {
    let Some(station) = app.station().cloned() else {
        return "no station runs here".into();
    };
    let mut socket = match dial(url, token).await {
        Ok(s) => s,
        Err(e) => return e,
    };
    tracing::info!(%url, "the live relay to the hub is up");
    let welcome = ServerMessage::Welcome {
        version: proto::VERSION,
        role: Role::Watch,
        rate_hz: LIVE_RATE_HZ,
        device: station.device_view(),
    };
    let mut events = station.events();
    let mut notices = station.notices();
    let mut latest = station.latest();
    if let Err(e) = put(&mut socket, encode(&welcome)).await {
        return e;
    }
    if let Err(e) = snapshot(app, &station, &mut socket).await {
        return e;
    }
    let mut frames = tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(LIVE_RATE_HZ)));
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut snapshots = tokio::time::interval(SNAPSHOT_EVERY);
    snapshots.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    snapshots.reset();
    let mut last_seq = latest.borrow().as_ref().map_or(0, |l| l.seq);
    let mut last_tick = None;
    loop {
        let sent = tokio::select! {
            _ = frames.tick() => {
                let sample = latest.borrow_and_update().clone();
                match sample {
                    // A stopped loop's last sample goes once, not 30 times a second.
                    Some(sample) if last_tick != Some(sample.tick) => {
                        last_tick = Some(sample.tick);
                        let (recent, seq) = sample.recent_since(last_seq);
                        last_seq = seq;
                        let frame = crate::live::state_frame(&sample.json, &recent, &station.health(0));
                        put(&mut socket, frame).await
                    }
                    _ => Ok(()),
                }
            }
            _ = snapshots.tick() => snapshot(app, &station, &mut socket).await,
            notice = notices.recv() => match notice {
                Ok(json) => {
                    let session = match serde_json::from_str::<ServerMessage>(&json) {
                        Ok(ServerMessage::Session { session, .. }) => Some(session),
                        _ => None,
                    };
                    let header = match &session {
                        Some(s) => put(&mut socket, attempt_of(app, Some(s)).await).await,
                        None => Ok(()),
                    };
                    match header {
                        // A new attempt starts the hub's log of what a joining watcher is sent.
                        Ok(()) if session.is_some() => match put(&mut socket, json.as_ref().to_owned()).await {
                            Ok(()) => snapshot(app, &station, &mut socket).await,
                            Err(e) => Err(e),
                        },
                        Ok(()) => put(&mut socket, json.as_ref().to_owned()).await,
                        Err(e) => Err(e),
                    }
                }
                Err(RecvError::Lagged(_)) => snapshot(app, &station, &mut socket).await,
                Err(RecvError::Closed) => return "the station stopped".into(),
            },
            event = events.recv() => match event {
                Ok(event) => put(&mut socket, encode(&ServerMessage::Event { event })).await,
                Err(RecvError::Lagged(_)) => snapshot(app, &station, &mut socket).await,
                Err(RecvError::Closed) => return "the station stopped".into(),
            },
            incoming = socket.next() => match incoming {
                // The hub's words are never acted on; only its close is heard.
                Some(Ok(Message::Close(frame))) => {
                    return format!("the hub closed the live socket: {}", frame.map(|f| f.reason.to_string()).unwrap_or_default());
                }
                Some(Ok(_)) => Ok(()),
                Some(Err(e)) => Err(format!("the hub's socket: {e}")),
                None => return "the hub closed the live socket".into(),
            },
        };
        if let Err(e) = sent {
            return e;
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_live_url_is_the_hubs_with_a_websocket_scheme() {
        assert_eq!(
            super::live_url("https://hub.example:8443").map(|u| u.to_string()),
            Ok("wss://hub.example:8443/api/hub/v1/live".to_owned())
        );
        assert_eq!(
            super::live_url("http://127.0.0.1:9/x").map(|u| u.to_string()),
            Ok("ws://127.0.0.1:9/api/hub/v1/live".to_owned())
        );
        assert!(super::live_url("ftp://x").is_err());
    }
}
