//! Issue 13 against a real server: what an attacker or a careless client does must not take the
//! station down, race the sign-in limit, hold memory, lock the controller out or leave force on.
//! Bounded loads (hundreds of connections, each test under a minute); figures are printed as
//! `name: value` lines (`scripts/bench-abuse` runs the ignored variants and collects them).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::net::{Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{Next, Server, connect, hello, next, next_msg, send};
use futures_util::{SinkExt, StreamExt};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tuohy_protocol::{ClientMessage, Role, ServerMessage, close};

/// A TCP connection from `source` (any 127.0.0.0/8 address is this machine's): a test can be a
/// hundred clients.
async fn tcp_from(source: Ipv4Addr, addr: SocketAddr) -> TcpStream {
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.bind((source, 0).into()).unwrap();
    socket.connect(addr).await.unwrap()
}

/// One HTTP/1.1 request from `source`, read to its end.
async fn http_from(
    source: Ipv4Addr,
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&str>,
) -> common::Resp {
    let mut s = tcp_from(source, addr).await;
    let host = format!("127.0.0.1:{}", addr.port());
    s.write_all(&common::request_bytes(method, path, &host, &[], body))
        .await
        .unwrap();
    let mut bytes = Vec::new();
    tokio::time::timeout(Duration::from_secs(30), s.read_to_end(&mut bytes))
        .await
        .expect("an answer within 30 s")
        .unwrap();
    common::parse_response(&bytes)
}

fn percentile(values: &mut [f64], p: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    let i = ((values.len() as f64 - 1.0) * p).round() as usize;
    values[i.min(values.len() - 1)]
}

fn sign_in_body(name: &str, password: &str) -> String {
    serde_json::json!({"name": name, "password": password}).to_string()
}

/// 100 guesses at once from one address for one name, then for one name from 100 addresses:
/// each time exactly five passwords are checked, the rest are 429 before argon2, and the right
/// password is refused after the fifth failure.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hundred_concurrent_guesses_check_at_most_five_passwords() {
    let server = Server::start().await;
    let addr = server.addr;
    let phc = tuohy_server::auth::hash_password("the right password").unwrap();
    let store = server.app.store();
    for name in ["ida", "ivo"] {
        store
            .add_instructor(name, &phc, &["Year 1".into()])
            .unwrap();
    }
    let mut max_checked = 0;
    for (round, name) in ["ida", "ivo"].into_iter().enumerate() {
        let before = server.app.verifier().checked();
        let mut guesses = tokio::task::JoinSet::new();
        for i in 0..100u8 {
            // Round 0: all from 127.0.0.1; round 1: from 127.0.1.0-99.
            let source = if round == 0 {
                Ipv4Addr::LOCALHOST
            } else {
                Ipv4Addr::new(127, 0, 1, i)
            };
            let body = sign_in_body(name, &format!("guess {i}"));
            guesses.spawn(async move {
                http_from(source, addr, "POST", "/api/auth/sign-in", Some(&body))
                    .await
                    .status
            });
        }
        let statuses = guesses.join_all().await;
        let checked = server.app.verifier().checked() - before;
        let count = |s: u16| statuses.iter().filter(|x| **x == s).count();
        assert_eq!(
            (count(401), count(429)),
            (5, 95),
            "round {round}: {statuses:?}"
        );
        assert_eq!(checked, 5, "round {round}: passwords checked");
        max_checked = max_checked.max(checked);
        let source = if round == 0 {
            Ipv4Addr::LOCALHOST
        } else {
            Ipv4Addr::new(127, 0, 1, 7)
        };
        let right = sign_in_body(name, "the right password");
        let r = http_from(source, addr, "POST", "/api/auth/sign-in", Some(&right)).await;
        assert_eq!(r.status, 429, "round {round}: the right password, too late");
        assert_eq!(r.json()["code"], "rate_limited");
    }
    println!("signin_passwords_checked_max: {max_checked}");
    server.stop().await;
}

/// The resident set size of this process (the server runs in it), MB.
fn rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .unwrap()
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .unwrap();
    kb / 1024.0
}

/// 500 sign-ins with 2 MB names are refused at the door (the API's JSON 413, nothing kept);
/// 500 failures from 100 addresses with the longest names a body can carry add a few kilobytes
/// to the limiter, not 900 MB. The limiter's own count of its memory is what is asserted: the
/// process's RSS, printed beside it, is this whole test process's (the clients', and under
/// `cargo test` the other tests' running beside it); `scripts/bench-abuse` runs this test alone,
/// after a warm-up that gives argon2's 19 MiB buffers their place, for `limiter_rss_growth_mb`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn five_hundred_failures_with_huge_names_add_little_memory() {
    let server = Server::start().await;
    let addr = server.addr;
    let limiter = server.app.limiter();
    // Warm-up: argon2's buffers and the blocking threads exist before the measure starts.
    for i in 0..10u8 {
        let body = sign_in_body(&format!("warm-up {i}"), "wrong password");
        let source = Ipv4Addr::new(127, 0, 6, i);
        let r = http_from(source, addr, "POST", "/api/auth/sign-in", Some(&body)).await;
        assert_eq!(r.status, 401);
    }
    let (mem0, keys0, rss0) = (limiter.memory_bytes(), limiter.keys(), rss_mb());
    let length = sign_in_body(&"n".repeat(2 << 20), "wrong password").len();
    let mut refused = tokio::task::JoinSet::new();
    for i in 0..500u32 {
        let source = Ipv4Addr::new(127, 0, 2, (i % 100) as u8);
        refused.spawn(async move {
            // The head only: the declared length is refused before a byte of the body is read.
            let mut s = tcp_from(source, addr).await;
            let head = format!(
                "POST /api/auth/sign-in HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {length}\r\n\r\n"
            );
            s.write_all(head.as_bytes()).await.unwrap();
            let mut bytes = Vec::new();
            s.read_to_end(&mut bytes).await.unwrap();
            common::parse_response(&bytes)
        });
        if refused.len() >= 50 {
            let r = refused.join_next().await.unwrap().unwrap();
            assert_eq!(r.status, 413);
            assert_eq!(r.json()["code"], "too_large");
        }
    }
    for r in refused.join_all().await {
        assert_eq!(
            (r.status, r.json()["code"].clone()),
            (413, "too_large".into())
        );
    }
    assert_eq!(limiter.keys(), keys0, "nothing kept for a refused body");

    // The longest name a 4 kB body carries, 500 failures: five from each of 100 addresses.
    let long = "n".repeat(4000);
    let mut failures = tokio::task::JoinSet::new();
    for i in 0..500u32 {
        let source = Ipv4Addr::new(127, 0, 3, (i % 100) as u8);
        let body = sign_in_body(&format!("{long}{i}"), "wrong password");
        failures.spawn(async move {
            http_from(source, addr, "POST", "/api/auth/sign-in", Some(&body))
                .await
                .status
        });
        while failures.len() >= 20 {
            assert_eq!(failures.join_next().await.unwrap().unwrap(), 401);
        }
    }
    for status in failures.join_all().await {
        assert_eq!(status, 401);
    }
    assert_eq!(limiter.keys(), keys0 + 600, "100 addresses and 500 names");
    let grown_mb = limiter.memory_bytes().saturating_sub(mem0) as f64 / 1e6;
    let rss_grown = rss_mb() - rss0;
    println!("limiter_key_mb: {grown_mb:.3}");
    println!("limiter_rss_growth_mb: {rss_grown:.1}");
    assert!(grown_mb < 50.0, "{grown_mb} MB");
    assert!(grown_mb < 1.0, "{grown_mb} MB: a key is 16 bytes");
    server.stop().await;
}

/// Sockets that never say hello have a budget of their own; 300 watchers get 255 places and a
/// reason each for the rest; the station's controller still gets its place.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_hundred_watchers_leave_the_controller_its_place() {
    let server = Server::start().await;
    let config = server.app.config().server.clone();
    assert_eq!((config.max_clients, config.max_pending_clients), (256, 16));

    let mut silent = Vec::new();
    for _ in 0..config.max_pending_clients {
        silent.push(connect(&server.url()).await);
    }
    match tokio_tungstenite::connect_async(server.url()).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
            assert_eq!(r.status(), 503);
            let body: serde_json::Value =
                serde_json::from_slice(r.body().as_deref().unwrap()).unwrap();
            assert_eq!(body["code"], "unavailable");
        }
        other => panic!("the 17th silent socket: {:?}", other.map(|_| ())),
    }
    drop(silent);

    let watch = ClientMessage::Hello {
        version: tuohy_protocol::VERSION,
        role: Role::Watch,
        rate_hz: Some(30),
    };
    let mut watchers = Vec::new();
    let mut refused = Vec::new();
    for _ in 0..300 {
        let mut ws = loop {
            // The silent sockets' places come back as the server sees them close.
            match tokio_tungstenite::connect_async(server.url()).await {
                Ok((ws, _)) => break ws,
                Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        };
        send(&mut ws, &watch).await;
        match next(&mut ws).await {
            Next::Msg(ServerMessage::Welcome { .. }) => watchers.push(ws),
            Next::Closed(code, reason) => refused.push((code, reason)),
            Next::Msg(m) => panic!("{m:?}"),
        }
    }
    assert_eq!(watchers.len(), 255);
    assert_eq!(refused.len(), 45);
    assert!(
        refused.iter().all(|(code, reason)| *code == close::LIMIT
            && reason == "the station has its 255 watchers; try again later"),
        "{:?}",
        refused[0]
    );
    let mut ctl = connect(&server.url()).await;
    send(&mut ctl, &hello(Role::Control)).await;
    assert!(matches!(
        next_msg(&mut ctl).await,
        ServerMessage::Welcome {
            role: Role::Control,
            ..
        }
    ));
    assert_eq!(server.app.clients(), 256);
    drop(watchers);
    server.stop().await;
}

/// The rendered force's size in a sample.
fn gain(m: &ServerMessage) -> Option<f64> {
    match m {
        ServerMessage::State { sample, .. } => Some(sample.safety_gain),
        _ => None,
    }
}

/// A WebSocket client by hand, over raw TCP, so that it can go truly silent (tungstenite
/// answers pings whenever it is polled, and writes its pongs before it reads): the handshake
/// and a hello, then nothing; whatever the server sent waits in the socket, in order.
async fn raw_controller(addr: SocketAddr) -> TcpStream {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "GET /api/live HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
        addr.port()
    );
    s.write_all(req.as_bytes()).await.unwrap();
    let mut head = Vec::new();
    while !head.ends_with(b"\r\n\r\n") {
        let mut b = [0u8; 1];
        s.read_exact(&mut b).await.unwrap();
        head.push(b[0]);
    }
    assert!(
        head.starts_with(b"HTTP/1.1 101"),
        "{}",
        String::from_utf8_lossy(&head)
    );
    let hello = br#"{"type":"hello","version":1,"role":"control","rate_hz":30}"#;
    let mask = [1u8, 2, 3, 4];
    let mut frame = vec![0x81, 0x80 | hello.len() as u8];
    frame.extend_from_slice(&mask);
    frame.extend(hello.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
    s.write_all(&frame).await.unwrap();
    s
}

/// Reads the server's frames from a raw socket until its close frame: its code and reason.
async fn raw_close(s: &mut TcpStream) -> (u16, String) {
    loop {
        let mut h = [0u8; 2];
        s.read_exact(&mut h).await.unwrap();
        let len = match h[1] & 0x7f {
            126 => {
                let mut l = [0u8; 2];
                s.read_exact(&mut l).await.unwrap();
                u64::from(u16::from_be_bytes(l))
            }
            127 => {
                let mut l = [0u8; 8];
                s.read_exact(&mut l).await.unwrap();
                u64::from_be_bytes(l)
            }
            n => u64::from(n),
        };
        let mut payload = vec![0u8; usize::try_from(len).unwrap()];
        s.read_exact(&mut payload).await.unwrap();
        if h[0] & 0x0f == 0x8 {
            let code = u16::from_be_bytes([payload[0], payload[1]]);
            return (code, String::from_utf8(payload[2..].to_vec()).unwrap());
        }
    }
}

/// A controller that answers the server's pings keeps control while sending nothing; one that
/// sends nothing at all (a stopped process) loses it within about 2 s, with force off and a
/// reason, and the next controller gets in.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controller_silent_for_two_seconds_loses_control_and_the_force() {
    let server = Server::start().await;
    let station = server.app.station().unwrap();
    let mut watch = connect(&server.url()).await;
    send(&mut watch, &hello(Role::Watch)).await;
    let mut ctl = connect(&server.url()).await;
    send(&mut ctl, &hello(Role::Control)).await;
    assert!(matches!(
        next_msg(&mut ctl).await,
        ServerMessage::Welcome { .. }
    ));
    // Reading (tungstenite answers each ping with a pong) but sending nothing: 3 s, control kept.
    let reading = tokio::spawn(async move {
        let until = tokio::time::Instant::now() + Duration::from_secs(3);
        while let Ok(Some(m)) = tokio::time::timeout_at(until, ctl.next()).await {
            if let Message::Close(f) = m.unwrap() {
                panic!("closed while answering pings: {f:?}");
            }
        }
        ctl
    });
    while !reading.is_finished() {
        assert!(
            station.controlled(),
            "control lost while the controller answered"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let ctl = reading.await.unwrap();
    drop(ctl);
    while station.controlled() {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    // Now a controller that says hello and then nothing at all, not even a pong.
    let mut raw = raw_controller(server.addr).await;
    let since = Instant::now();
    while !station.controlled() {
        assert!(
            since.elapsed() < Duration::from_secs(2),
            "never took control"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    common::wait_for(&mut watch, 3.0, |m| gain(m) == Some(1.0)).await;
    let silent_from = Instant::now();
    while station.controlled() {
        assert!(
            silent_from.elapsed() < Duration::from_secs(3),
            "still in control 3 s after the controller went silent"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let released = silent_from.elapsed();
    println!(
        "silent_controller_released_s: {:.2}",
        released.as_secs_f64()
    );
    // 2 s after its hello (checked at each ping, every 0.5 s), never sooner.
    assert!(released + silent_from.duration_since(since) >= Duration::from_secs(2));
    // Released: the force is off from then on, and the controller was told why.
    common::wait_for(&mut watch, 1.0, |m| gain(m) == Some(0.0)).await;
    assert_eq!(
        raw_close(&mut raw).await,
        (
            close::SILENT,
            "nothing from the controlling client for 2 s: control released, force off".into()
        )
    );
    let mut next_ctl = connect(&server.url()).await;
    send(&mut next_ctl, &hello(Role::Control)).await;
    assert!(matches!(
        next_msg(&mut next_ctl).await,
        ServerMessage::Welcome {
            role: Role::Control,
            ..
        }
    ));
    server.stop().await;
}

/// At five times the message rate a socket is closed after about a second, with a reason.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_five_times_over_the_rate_is_closed_after_a_second() {
    let server = Server::start_with(|c| c.server.max_messages_per_second = 100).await;
    let mut ws = connect(&server.url()).await;
    send(&mut ws, &hello(Role::Watch)).await;
    let (mut tx, mut rx) = ws.split();
    let t0 = Instant::now();
    let reader = tokio::spawn(async move {
        while let Some(m) = rx.next().await {
            if let Ok(Message::Close(Some(f))) = m {
                return Some((u16::from(f.code), f.reason.to_string(), t0.elapsed()));
            }
        }
        None
    });
    let mut every = tokio::time::interval(Duration::from_millis(2));
    let message = Message::Text(r#"{"type":"end_session"}"#.into());
    while t0.elapsed() < Duration::from_secs(4) && !reader.is_finished() {
        every.tick().await;
        if tx.send(message.clone()).await.is_err() {
            break;
        }
    }
    let (code, reason, at) = reader.await.unwrap().expect("a close frame");
    assert_eq!(code, close::LIMIT);
    assert_eq!(
        reason,
        "over the message rate for a second: at most 100 messages a second"
    );
    // The burst of 100 lasts about 250 ms at 500 a second; then a second over the rate.
    assert!(
        at >= Duration::from_millis(1000) && at <= Duration::from_millis(2500),
        "closed after {at:?}"
    );
    server.stop().await;
}

/// A finished attempt of amy's, in Year 1, recorded in `amy.mcap`.
fn amys_attempt() -> tuohy_server::store::FinishedSession {
    tuohy_server::store::FinishedSession {
        trainee: "amy".into(),
        cohort: "Year 1".into(),
        mode: "needle_insertion".into(),
        started_at_s: 1_796_601_600.0,
        duration_s: 60.0,
        score: 500,
        attempt_outcome: Some("success".into()),
        recording: "amy.mcap".into(),
        ..Default::default()
    }
}

/// A TLS client that trusts `cert`, offering `alpn`.
fn tls_connector(cert: &rcgen::Certificate, alpn: &[u8]) -> tokio_rustls::TlsConnector {
    let mut roots = rustls::RootCertStore::empty();
    roots.add(cert.der().clone()).unwrap();
    #[allow(deprecated)] // ring, as the server (see tuohy_server::remote_tls)
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let mut config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    config.alpn_protocols = vec![alpn.to_vec()];
    tokio_rustls::TlsConnector::from(Arc::new(config))
}

/// How a flooding connection misbehaves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stall {
    /// TCP only: never starts the TLS handshake.
    Handshake,
    /// Headers sent a byte every 2 s.
    Headers,
    /// A request whose body never comes (`Content-Length: 1000`, one byte sent).
    Body,
    /// One request answered, then the connection kept open and silent.
    KeepAlive,
    /// HTTP/2: the preface and settings, then nothing.
    Http2,
}

/// Opens one stalling connection of `kind` and returns how long after it was set up the
/// server closed it (and the answer it got first, if any).
async fn stall(
    kind: Stall,
    source: Ipv4Addr,
    addr: SocketAddr,
    tls: Option<(tokio_rustls::TlsConnector, tokio_rustls::TlsConnector)>,
) -> (Stall, Duration, Vec<u8>) {
    let tcp = tcp_from(source, addr).await;
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let io: Box<dyn AsyncStream> = match (kind, tls) {
        (Stall::Handshake, _) | (_, None) => Box::new(tcp),
        (Stall::Http2, Some((_, h2))) => Box::new(h2.connect(name, tcp).await.unwrap()),
        (_, Some((h1, _))) => Box::new(h1.connect(name, tcp).await.unwrap()),
    };
    let (mut rd, mut wr) = tokio::io::split(io);
    let t0 = Instant::now();
    let writer = tokio::spawn(async move {
        match kind {
            Stall::Handshake => {}
            Stall::Headers => {
                let head = b"GET /api/health HTTP/1.1\r\nHost: localhost\r\nX-Slow: ";
                for b in head.iter().chain(std::iter::repeat(&b'a')) {
                    if wr.write_all(&[*b]).await.is_err() {
                        break;
                    }
                    tokio::time::sleep(Duration::from_secs(2)).await;
                }
            }
            Stall::Body => {
                let head = "POST /api/auth/sign-in HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n{";
                let _sent = wr.write_all(head.as_bytes()).await.is_ok();
            }
            Stall::KeepAlive => {
                let req = "GET /api/health HTTP/1.1\r\nHost: localhost\r\n\r\n";
                let _sent = wr.write_all(req.as_bytes()).await.is_ok();
            }
            Stall::Http2 => {
                let mut hello = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n".to_vec();
                hello.extend_from_slice(&[0, 0, 0, 4, 0, 0, 0, 0, 0]); // SETTINGS, empty
                let _sent = wr.write_all(&hello).await.is_ok();
            }
        }
        // Keep the write half open: dropping it would close the connection from this side.
        std::future::pending::<()>().await;
    });
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout(Duration::from_secs(30), rd.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => panic!("{kind:?} from {source} still open after 30 s"),
        }
    }
    writer.abort();
    (kind, t0.elapsed(), got)
}

trait AsyncStream: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> AsyncStream for T {}

/// The remote TLS listener flooded with 450 connections that stall every way there is (and 84
/// more over the per-address limit), the station's listener with 20 that trickle headers: each
/// is closed within 15 s, and the station's health, page and a recording answer within 1 s
/// throughout, as does the remote listener's health for a client of its own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stalled_connections_are_closed_and_the_station_answers_throughout() {
    let dir = std::env::temp_dir().join(format!("tuohy-abuse-tls-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cert = common::self_signed(&dir);
    let server = Server::start().await;
    let station = server.addr;
    let tls = tuohy_server::remote_tls(&dir.join("cert.pem"), &dir.join("key.pem"))
        .await
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let remote = listener.local_addr().unwrap();
    let served = tokio::spawn(tuohy_server::serve_remote(
        server.app.clone(),
        listener,
        Some(tls),
    ));
    let connectors = (
        tls_connector(&cert, b"http/1.1"),
        tls_connector(&cert, b"h2"),
    );

    // A recorded attempt of the station's trainee, to fetch while the flood lasts.
    let cookie = server.station_cookie("amy", None).await;
    let recordings = server.app.recordings_dir().to_path_buf();
    std::fs::create_dir_all(&recordings).unwrap();
    std::fs::write(recordings.join("amy.mcap"), vec![7u8; 100_000]).unwrap();
    server
        .app
        .store()
        .import_finished(&[amys_attempt()])
        .unwrap();
    let listed = common::http(
        station,
        "GET",
        "/api/sessions",
        &[("Cookie", &cookie)],
        None,
    )
    .await;
    let recording = format!("/api/sessions/{}/recording", listed.json()[0]["id"]);

    // The station's health, page and that recording, and the remote's health for a
    // well-behaved client, every 100 ms while the flood lasts.
    let flooding = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let poll = {
        let flooding = Arc::clone(&flooding);
        let h1 = connectors.0.clone();
        tokio::spawn(async move {
            let mut station_ms = Vec::new();
            let mut remote_ms = Vec::new();
            while flooding.load(std::sync::atomic::Ordering::Relaxed) {
                for path in ["/api/health", "/", recording.as_str()] {
                    let t = Instant::now();
                    let r = tokio::time::timeout(
                        Duration::from_secs(1),
                        common::http(station, "GET", path, &[("Cookie", &cookie)], None),
                    )
                    .await
                    .unwrap_or_else(|_| panic!("the station's {path} took over 1 s"));
                    assert!(
                        r.status == 200 || (path == "/" && r.status == 404),
                        "{path}"
                    );
                    if path == recording {
                        assert_eq!(r.body.len(), 100_000);
                    }
                    station_ms.push(t.elapsed().as_secs_f64() * 1e3);
                }
                let t = Instant::now();
                let r = tokio::time::timeout(Duration::from_secs(1), async {
                    let tcp = tcp_from(Ipv4Addr::new(127, 0, 9, 9), remote).await;
                    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
                    let mut s = h1.connect(name, tcp).await.unwrap();
                    let req = common::request_bytes("GET", "/api/health", "localhost", &[], None);
                    s.write_all(&req).await.unwrap();
                    let mut bytes = Vec::new();
                    let _eof = s.read_to_end(&mut bytes).await;
                    common::parse_response(&bytes).status
                })
                .await
                .expect("the remote health within 1 s");
                assert_eq!(r, 200);
                remote_ms.push(t.elapsed().as_secs_f64() * 1e3);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            (station_ms, remote_ms)
        })
    };

    let kinds = [
        Stall::Handshake,
        Stall::Headers,
        Stall::Body,
        Stall::KeepAlive,
        Stall::Http2,
    ];
    let mut flood = tokio::task::JoinSet::new();
    for i in 0..450usize {
        // 45 addresses with 10 connections each: within the per-address limit of 16.
        let source = Ipv4Addr::new(127, 0, 4, (i % 45) as u8 + 1);
        let kind = kinds[i % kinds.len()];
        flood.spawn(stall(kind, source, remote, Some(connectors.clone())));
        // A flood at 200 connections a second: the test's clients share the server's two
        // cores (and its debug build), which a burst of 450 TLS handshakes would saturate.
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    for _ in 0..20 {
        flood.spawn(stall(Stall::Headers, Ipv4Addr::LOCALHOST, station, None));
    }
    // One address over its limit: 100 connections, 16 held (stalled), the rest closed at once.
    // Those over the limit are closed at once; the 16 held wait for the handshake's 10 s.
    let mut reads = tokio::task::JoinSet::new();
    for _ in 0..100 {
        let mut s = tcp_from(Ipv4Addr::new(127, 0, 5, 1), remote).await;
        let opened = tokio::time::Instant::now();
        reads.spawn(async move {
            let mut b = [0u8; 1];
            let until = opened + Duration::from_secs(5);
            matches!(
                tokio::time::timeout_at(until, s.read(&mut b)).await,
                Ok(Ok(0) | Err(_))
            )
        });
    }
    let closed_at_once = reads.join_all().await.into_iter().filter(|c| *c).count();
    assert_eq!(closed_at_once, 84, "over the per-address limit of 16");

    let mut closed_s = Vec::new();
    while let Some(done) = flood.join_next().await {
        let (kind, after, got) = done.unwrap();
        assert!(
            after <= Duration::from_secs(15),
            "{kind:?} closed after {after:?}"
        );
        let text = String::from_utf8_lossy(&got);
        match kind {
            Stall::Body => assert!(
                text.starts_with("HTTP/1.1 408") && text.contains(r#""code":"timeout""#),
                "{text}"
            ),
            Stall::KeepAlive => assert!(text.starts_with("HTTP/1.1 200"), "{text}"),
            _ => {}
        }
        closed_s.push(after.as_secs_f64());
    }
    flooding.store(false, std::sync::atomic::Ordering::Relaxed);
    let (mut station_ms, mut remote_ms) = poll.await.unwrap();
    let closed_p99 = percentile(&mut closed_s, 0.99);
    let health_p99 = percentile(&mut station_ms, 0.99);
    println!("stalled_conns: {}", closed_s.len());
    println!("stalled_conns_closed_s_p99: {closed_p99:.2}");
    println!("health_under_flood_p99_ms: {health_p99:.2}");
    println!(
        "remote_health_under_flood_p99_ms: {:.2}",
        percentile(&mut remote_ms, 0.99)
    );
    assert!(station_ms.len() > 50, "polled throughout");
    server.stop().await;
    tokio::time::timeout(Duration::from_secs(10), served)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}

/// Smaller findings, each against the real server.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_long_close_reason_arrives_cut_to_a_valid_close_frame() {
    let server = Server::start().await;
    let mut ws = connect(&server.url()).await;
    let role = "x".repeat(300);
    ws.send(Message::Text(
        format!(r#"{{"type":"hello","version":1,"role":"{role}"}}"#).into(),
    ))
    .await
    .unwrap();
    let Next::Closed(code, reason) = next(&mut ws).await else {
        panic!("not closed")
    };
    assert_eq!(code, close::HELLO_EXPECTED, "{reason}");
    assert!(reason.len() <= 123, "{}", reason.len());
    assert!(
        reason.starts_with("not a valid message: unknown variant `xxx"),
        "{reason}"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dual_stack_listener_takes_the_local_controller() {
    let server = Server::start_on("[::]:0", |_| {}).await;
    let mut ws = connect(&server.url()).await; // to 127.0.0.1: seen as ::ffff:127.0.0.1
    send(&mut ws, &hello(Role::Control)).await;
    assert!(matches!(
        next_msg(&mut ws).await,
        ServerMessage::Welcome {
            role: Role::Control,
            ..
        }
    ));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_bmis_comments_and_remote_tokens_are_refused_with_a_sentence() {
    use tower::ServiceExt as _;
    let server = Server::start().await;
    let addr = server.addr;
    // A sign-in body over 4 kB: the API's JSON 413.
    let big = sign_in_body(&"n".repeat(5000), "x");
    let r = common::http(addr, "POST", "/api/auth/sign-in", &[], Some(&big)).await;
    assert_eq!(r.status, 413);
    assert_eq!(
        r.json(),
        serde_json::json!({"error": "the body is larger than this route's 4096 bytes", "code": "too_large"})
    );
    // A BMI of 6 and one of 174, each measure within its own range.
    for (w, h, bmi) in [(30, "2.2", "6.2"), (250, "1.2", "173.6")] {
        let r = common::http(
            addr,
            "GET",
            &format!("/api/patient?weight_kg={w}&height_m={h}&age_years=30"),
            &[],
            None,
        )
        .await;
        assert_eq!(r.status, 422);
        assert_eq!(
            r.json()["error"],
            format!("a BMI of {bmi} ({w} kg at {h} m) is outside the plausible range 15-60 kg/m^2")
        );
    }
    // Comments: control characters refused; HTML kept as the text it is.
    let token = server.instructor_token("ida", &["Year 1"]).await;
    let bearer = format!("Bearer {token}");
    let store = server.app.store();
    store.import_finished(&[amys_attempt()]).unwrap();
    let sessions = common::http(
        addr,
        "GET",
        "/api/sessions",
        &[("Authorization", &bearer)],
        None,
    )
    .await
    .json();
    let id = sessions[0]["id"].as_i64().unwrap();
    let path = format!("/api/sessions/{id}/comments");
    let post = |text: &str| serde_json::json!({ "text": text }).to_string();
    for bad in ["red \u{1b}[31malert", "nul\u{0}", "rtl \u{202E}txt.exe"] {
        let r = common::http(
            addr,
            "POST",
            &path,
            &[("Authorization", &bearer)],
            Some(&post(bad)),
        )
        .await;
        assert_eq!(r.status, 422, "{bad:?}");
        assert!(
            r.json()["error"]
                .as_str()
                .unwrap()
                .starts_with("a comment may not contain the control character U+"),
        );
    }
    let html = "<script>alert(1)</script>\n\tSee the second pass.";
    let r = common::http(
        addr,
        "POST",
        &path,
        &[("Authorization", &bearer)],
        Some(&post(html)),
    )
    .await;
    assert_eq!(r.status, 201);
    assert_eq!(
        r.json()["text"],
        html,
        "kept as typed; the page shows it as text"
    );
    let huge = post(&"a".repeat(40_000));
    let r = common::http(
        addr,
        "POST",
        &path,
        &[("Authorization", &bearer)],
        Some(&huge),
    )
    .await;
    assert_eq!(
        (r.status, r.json()["code"].clone()),
        (413, "too_large".into())
    );

    // The station trainee's token, as a Bearer token on the remote listener: nobody.
    let cookie = server.station_cookie("amy", Some("Year 1")).await;
    let station_token = cookie.strip_prefix("tuohy_station=").unwrap();
    let me = |router: axum::Router| async move {
        let req = axum::http::Request::get("/api/auth/me")
            .header("Host", "localhost")
            .header("Authorization", format!("Bearer {station_token}"))
            .extension(axum::extract::ConnectInfo(SocketAddr::from((
                [10, 0, 0, 1],
                9,
            ))))
            .body(axum::body::Body::empty())
            .unwrap();
        router.oneshot(req).await.unwrap().status()
    };
    assert_eq!(
        me(tuohy_server::router(server.app.clone())).await,
        200,
        "at the station"
    );
    assert_eq!(
        me(tuohy_server::remote_router(server.app.clone(), true)).await,
        401,
        "remotely"
    );
    server.stop().await;
}
