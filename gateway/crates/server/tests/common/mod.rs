//! A server on an ephemeral port with the simulated device, and a WebSocket client for it.
#![allow(dead_code, clippy::unwrap_used)]

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};
use tuohy_protocol::{ClientMessage, ServerMessage};
use tuohy_server::{App, Config};

pub struct Server {
    pub addr: SocketAddr,
    pub app: App,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<std::io::Result<()>>>,
}

impl Server {
    pub async fn start() -> Self {
        Self::start_with(|_| {}).await
    }

    pub async fn start_with(edit: impl FnOnce(&mut Config)) -> Self {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let mut config = Config::defaults();
        config.servo.realtime_priority = 0;
        // Each server its own data directory: its own database and recordings.
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        config.station.data_dir =
            std::env::temp_dir().join(format!("tuohy-test-{}-{n}", std::process::id()));
        edit(&mut config);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let app = App::start(
            config,
            Arc::new(tuohy_model::Params::builtin()),
            addr.port(),
        )
        .unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(tuohy_server::serve(app.clone(), listener, async move {
            let _ = rx.await;
        }));
        Self {
            addr,
            app,
            stop: Some(tx),
            task: Some(task),
        }
    }

    pub fn url(&self) -> String {
        format!("ws://{}/api/live", self.addr)
    }

    pub async fn stop(mut self) {
        let _ = self.stop.take().unwrap().send(());
        tokio::time::timeout(Duration::from_secs(5), self.task.take().unwrap())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
    }
}

pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

pub async fn connect(url: &str) -> Ws {
    tokio_tungstenite::connect_async(url).await.unwrap().0
}

pub async fn send(ws: &mut Ws, msg: &ClientMessage) {
    ws.send(Message::Text(serde_json::to_string(msg).unwrap().into()))
        .await
        .unwrap();
}

pub fn hello(role: tuohy_protocol::Role) -> ClientMessage {
    ClientMessage::Hello {
        version: tuohy_protocol::VERSION,
        role,
        rate_hz: Some(120),
    }
}

/// The next message from the server: a decoded message, or the close frame's code and reason.
#[allow(clippy::large_enum_variant)] // a test helper, one at a time
pub enum Next {
    Msg(ServerMessage),
    Closed(u16, String),
}

pub async fn next(ws: &mut Ws) -> Next {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(5), ws.next())
            .await
            .expect("a message within 5 s");
        match m {
            Some(Ok(Message::Text(t))) => {
                return Next::Msg(serde_json::from_str(&t).unwrap_or_else(|e| panic!("{e}: {t}")));
            }
            Some(Ok(Message::Close(Some(f)))) => {
                return Next::Closed(f.code.into(), f.reason.to_string());
            }
            Some(Ok(Message::Close(None))) | None => return Next::Closed(0, String::new()),
            Some(Ok(_)) => {}
            Some(Err(e)) => return Next::Closed(1, e.to_string()),
        }
    }
}

pub async fn next_msg(ws: &mut Ws) -> ServerMessage {
    match next(ws).await {
        Next::Msg(m) => m,
        Next::Closed(code, reason) => panic!("closed with {code}: {reason}"),
    }
}

/// Waits for a message satisfying `want`, up to `secs`.
pub async fn wait_for(
    ws: &mut Ws,
    secs: f64,
    mut want: impl FnMut(&ServerMessage) -> bool,
) -> ServerMessage {
    let until = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    loop {
        let left = until.saturating_duration_since(tokio::time::Instant::now());
        let m = tokio::time::timeout(left, next_msg(ws))
            .await
            .expect("the awaited message came in time");
        if want(&m) {
            return m;
        }
    }
}

/// Waits for the next event of `kind`, up to `secs`, and returns it.
pub async fn wait_event(
    ws: &mut Ws,
    secs: f64,
    kind: tuohy_protocol::EventKind,
) -> tuohy_protocol::Event {
    match wait_for(
        ws,
        secs,
        |m| matches!(m, ServerMessage::Event { event } if event.kind == kind),
    )
    .await
    {
        ServerMessage::Event { event } => event,
        _ => unreachable!("wait_for returned what it waited for"),
    }
}
