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
    /// The data directory this helper made for the server, removed when it is dropped (one a
    /// test chose itself is the test's to remove).
    own_dir: Option<std::path::PathBuf>,
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(d) = self.own_dir.take() {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

impl Server {
    pub async fn start() -> Self {
        Self::start_with(|_| {}).await
    }

    pub async fn start_with(edit: impl FnOnce(&mut Config)) -> Self {
        Self::start_on("127.0.0.1:0", edit).await
    }

    /// A server listening on `bind` (`[::]:0`: dual-stack).
    pub async fn start_on(bind: &str, edit: impl FnOnce(&mut Config)) -> Self {
        Self::start_app(bind, edit, true).await
    }

    /// A review-only server: the store and the review routes, no device and no servo loop.
    pub async fn review_only() -> Self {
        Self::review_only_with(|_| {}).await
    }

    /// A review-only server with its configuration edited.
    pub async fn review_only_with(edit: impl FnOnce(&mut Config)) -> Self {
        Self::start_app("127.0.0.1:0", edit, false).await
    }

    async fn start_app(bind: &str, edit: impl FnOnce(&mut Config), station: bool) -> Self {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let mut config = Config::defaults();
        config.servo.realtime_priority = 0;
        // Each server its own data directory: its own database and recordings.
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let own = std::env::temp_dir().join(format!("tuohy-test-{}-{n}", std::process::id()));
        config.station.data_dir = own.clone();
        edit(&mut config);
        let own_dir = (config.station.data_dir == own).then_some(own);
        let listener = tokio::net::TcpListener::bind(bind).await.unwrap();
        let mut addr = listener.local_addr().unwrap();
        if addr.ip().is_unspecified() {
            addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
        }
        let app = if station {
            App::start(
                config,
                Arc::new(tuohy_model::Params::builtin()),
                addr.port(),
            )
        } else {
            App::without_station(config, addr.port())
        }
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
            own_dir,
        }
    }

    pub fn url(&self) -> String {
        format!("ws://{}/api/live", self.addr)
    }

    /// Stops the server and waits for it. Its own deadlines are the drain's 6 s after the open
    /// session is finished; finishing a session syncs the recording and the database to disk,
    /// which a loaded shared disk can hold for seconds, so the wait allows 30 s and says which
    /// step failed.
    pub async fn stop(mut self) {
        let _ = self.stop.take().unwrap().send(());
        let started = std::time::Instant::now();
        let joined = tokio::time::timeout(Duration::from_secs(30), self.task.take().unwrap())
            .await
            .expect("the server stops within 30 s");
        let served = joined.expect("the server's task ends without a panic");
        served.expect("the server's serve returns without an I/O error");
        let took = started.elapsed();
        if took > Duration::from_secs(10) {
            eprintln!("the server took {took:?} to stop");
        }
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

/// Waits for a session to start and returns where its target interspace lies on the skin, `y`,
/// mm: each session's spine lies where its seed draws it, so a script finds the level as a
/// trainee does, from the anatomy the server sends.
pub async fn session_target_y(ws: &mut Ws, secs: f64) -> f64 {
    match wait_for(ws, secs, |m| {
        matches!(
            m,
            ServerMessage::Session {
                anatomy: Some(_),
                ..
            }
        )
    })
    .await
    {
        ServerMessage::Session {
            anatomy: Some(a), ..
        } => a.target_y_mm(),
        _ => unreachable!("wait_for returned what it waited for"),
    }
}

/// The next `count` state samples later than `after_ns` render nothing: no safety gain, no force.
pub async fn expect_no_force_after(ws: &mut Ws, after_ns: u64, count: usize) {
    let mut seen = 0;
    while seen < count {
        if let ServerMessage::State { sample, .. } = next_msg(ws).await
            && sample.time.as_ns() > after_ns
        {
            assert_eq!(sample.safety_gain, 0.0);
            assert_eq!(sample.rendered_force_n, [0.0; 3]);
            seen += 1;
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

/// An HTTP answer.
pub struct Resp {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Resp {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }

    /// The `name=value` of a cookie the answer sets.
    pub fn cookie(&self, name: &str) -> String {
        self.headers
            .iter()
            .filter(|(k, _)| k.eq_ignore_ascii_case("set-cookie"))
            .map(|(_, v)| v.split(';').next().unwrap().to_owned())
            .find(|kv| kv.starts_with(&format!("{name}=")))
            .unwrap_or_else(|| panic!("no cookie {name} in {:?}", self.headers))
    }
}

/// Parses an HTTP/1.1 answer read to its end (`Connection: close`; bodies with a length).
pub fn parse_response(bytes: &[u8]) -> Resp {
    let split = bytes
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a complete head");
    let head = std::str::from_utf8(&bytes[..split]).unwrap();
    let mut lines = head.split("\r\n");
    let status = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_owned(), v.trim().to_owned()))
        .collect();
    assert!(
        !headers
            .iter()
            .any(|(k, v)| k.eq_ignore_ascii_case("transfer-encoding") && v.contains("chunked")),
        "this little client reads bodies with a length"
    );
    Resp {
        status,
        headers,
        body: bytes[split + 4..].to_vec(),
    }
}

/// The request's bytes.
pub fn request_bytes(
    method: &str,
    path: &str,
    host: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> Vec<u8> {
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    req.push_str(body.unwrap_or(""));
    req.into_bytes()
}

/// One real HTTP/1.1 request over TCP.
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> Resp {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(&request_bytes(
        method,
        path,
        &format!("127.0.0.1:{}", addr.port()),
        headers,
        body,
    ))
    .await
    .unwrap();
    let mut bytes = Vec::new();
    tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut bytes))
        .await
        .expect("an answer within 10 s")
        .unwrap();
    parse_response(&bytes)
}

impl Server {
    /// Signs `name` in at the station (creating them, in `cohort` if given) and returns the
    /// `Cookie` header's value.
    pub async fn station_cookie(&self, name: &str, cohort: Option<&str>) -> String {
        let body = match cohort {
            Some(c) => serde_json::json!({"name": name, "cohort": c}),
            None => serde_json::json!({"name": name}),
        };
        let r = http(
            self.addr,
            "PUT",
            "/api/station/trainee",
            &[],
            Some(&body.to_string()),
        )
        .await;
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        r.cookie("tuohy_station")
    }

    /// Adds an instructor to this server's store and signs them in; returns the token.
    pub async fn instructor_token(&self, name: &str, cohorts: &[&str]) -> String {
        let phc = tuohy_server::auth::hash_password("a long enough password").unwrap();
        let cohorts: Vec<String> = cohorts.iter().map(|c| (*c).to_owned()).collect();
        self.app
            .store()
            .add_instructor(name, &phc, &cohorts)
            .unwrap();
        let body = serde_json::json!({"name": name, "password": "a long enough password"});
        let r = http(
            self.addr,
            "POST",
            "/api/auth/sign-in",
            &[],
            Some(&body.to_string()),
        )
        .await;
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        r.json()["token"].as_str().unwrap().to_owned()
    }
}

/// A self-signed certificate for `localhost`, written to `dir` as `cert.pem` and `key.pem` (for
/// the remote listener's TLS); the certificate, for a client to trust.
pub fn self_signed(dir: &std::path::Path) -> rcgen::Certificate {
    let key = rcgen::KeyPair::generate().unwrap();
    let cert = rcgen::CertificateParams::new(vec!["localhost".to_string()])
        .unwrap()
        .self_signed(&key)
        .unwrap();
    std::fs::write(dir.join("cert.pem"), cert.pem()).unwrap();
    std::fs::write(dir.join("key.pem"), key.serialize_pem()).unwrap();
    cert
}
