//! `kill -9` of a real `tuohy serve` process in the middle of a session: at most the last second
//! of samples is lost, the torn recording reads, and the next start recovers it (a finished,
//! indexed file) and lists the session as interrupted, with its events.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tuohy_protocol::{ClientMessage, EventKind, PatientSpec, Role, ServerMessage, SessionOptions};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A `tuohy serve` process, killed when dropped: a failing assertion leaves no server running.
struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill(); // already gone after the test's own kill: nothing to do
        let _ = self.0.wait();
    }
}

/// The test's data folder, removed when dropped, whether the test passed or not.
struct DataDir(std::path::PathBuf);

impl Drop for DataDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn serve(port: u16, data: &std::path::Path) -> Server {
    let child = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args(["serve", "--device", "sim", "--listen"])
        .arg(format!("127.0.0.1:{port}"))
        .arg("--data")
        .arg(data)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let child = Server(child);
    let until = Instant::now() + Duration::from_secs(20);
    while get(port, "/api/health").is_none() {
        assert!(Instant::now() < until, "the server came up");
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

/// A GET's status and body, or `None` if nothing listens.
fn get(port: u16, path: &str) -> Option<(u16, String)> {
    get_as(port, path, "")
}

/// A GET with a `Cookie` header (empty: none).
fn get_as(port: u16, path: &str, cookie: &str) -> Option<(u16, String)> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    let cookie = if cookie.is_empty() {
        String::new()
    } else {
        format!("Cookie: {cookie}\r\n")
    };
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n{cookie}Connection: close\r\n\r\n"
    )
    .ok()?;
    let mut bytes = Vec::new();
    s.read_to_end(&mut bytes).ok()?;
    let text = String::from_utf8_lossy(&bytes); // a recording's body is binary
    let status = text.split(' ').nth(1)?.parse().ok()?;
    let body = text.split_once("\r\n\r\n")?.1.to_owned();
    Some((status, body))
}

/// Signs `name` in at the station; returns the cookie (`tuohy_station=...`).
fn sign_in(port: u16, name: &str) -> String {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    let body = format!("{{\"name\":\"{name}\"}}");
    write!(
        s,
        "PUT /api/station/trainee HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    text.lines()
        .find_map(|l| l.strip_prefix("set-cookie: "))
        .and_then(|c| c.split(';').next())
        .unwrap()
        .to_owned()
}

fn json(port: u16, path: &str, cookie: &str) -> serde_json::Value {
    let (status, body) = get_as(port, path, cookie).unwrap();
    assert_eq!(status, 200, "{path}: {body}");
    serde_json::from_str(&body).unwrap()
}

/// Drives a session for `ms` milliseconds, then returns how long it had been running when
/// this returned (the kill follows at once).
async fn drive_session(port: u16, ms: u64) -> Duration {
    let url = format!("ws://127.0.0.1:{port}/api/live");
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let send = |m: ClientMessage| Message::Text(serde_json::to_string(&m).unwrap().into());
    ws.send(send(ClientMessage::Hello {
        version: tuohy_protocol::VERSION,
        role: Role::Control,
        rate_hz: Some(30),
    }))
    .await
    .unwrap();
    ws.send(send(ClientMessage::StartSession {
        trainee: "resident-03".into(),
        patient: PatientSpec {
            weight_kg: 70.0,
            height_m: 1.70,
            age_years: 30.0,
        },
        mode: "needle_insertion".into(),
        options: SessionOptions::default(),
    }))
    .await
    .unwrap();
    // Wait for the session's start, then push the needle in.
    let started = loop {
        // The controlling client is pinged from the start: a ping may come first.
        let t = match ws.next().await {
            Some(Ok(Message::Text(t))) => t,
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            other => panic!("the socket closed before the session started: {other:?}"),
        };
        if let Ok(ServerMessage::Event { event }) = serde_json::from_str(&t)
            && event.kind == EventKind::SessionStarted
        {
            break Instant::now();
        }
    };
    let mut i = 0.0;
    while started.elapsed() < Duration::from_millis(ms) {
        ws.send(send(ClientMessage::HandTarget {
            position_mm: [0.0, 0.0, 3.0 - i * 0.1],
            vertical_deg: 10.0,
            horizontal_deg: 0.0,
            buttons: 0,
        }))
        .await
        .unwrap();
        i += 1.0;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    started.elapsed()
}

#[test]
fn kill_9_mid_session_loses_at_most_a_second_and_the_session_is_recovered() {
    let dir = DataDir(std::env::temp_dir().join(format!("tuohy-crash-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.0);
    let data = dir.0.clone();
    let port = free_port();
    let mut server = serve(port, &data);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let ran = rt.block_on(drive_session(port, 3500));
    server.0.kill().unwrap(); // SIGKILL: no shutdown, no flush, no finish
    server.0.wait().unwrap();

    let dir = data.join("recordings");
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let torn = tuohy_server::recording::read(&files[0]).unwrap();
    assert!(
        !torn.finished,
        "the killed server could not finish its file"
    );
    let kept_ms = torn.inputs.len() as f64; // one tick a millisecond
    let ran_ms = ran.as_secs_f64() * 1e3;
    eprintln!("{kept_ms} ms of the session's {ran_ms:.0} ms survived the kill");
    assert!(
        kept_ms >= ran_ms - 1000.0 - 50.0,
        "{kept_ms} ms of {ran_ms:.0} ms survived"
    );
    // A chunk may end between a tick's sample and its input.
    assert!(torn.samples.len().abs_diff(torn.inputs.len()) <= 1);

    // The next start recovers it.
    let port = free_port();
    let mut server = serve(port, &data);
    // The sessions are the trainee's: signed in at the station, they see them.
    let cookie = sign_in(port, "resident-03");
    assert_eq!(
        get(port, "/api/sessions").unwrap().0,
        401,
        "no principal, no sessions"
    );
    let list = json(port, "/api/sessions", &cookie);
    assert_eq!(list[0]["outcome"], "interrupted", "{list}");
    let id = list[0]["id"].as_i64().unwrap();
    let detail = json(port, &format!("/api/sessions/{id}"), &cookie);
    let kinds: Vec<&str> = detail["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds.first(), Some(&"session_started"), "{kinds:?}");
    assert!(kinds.contains(&"puncture"), "{kinds:?}");
    assert!(detail["session"]["ended_at_s"].as_f64().is_some());
    let repaired = tuohy_server::recording::read(&files[0]).unwrap();
    assert!(repaired.finished, "recovered as a finished, indexed file");
    assert_eq!(repaired.inputs.len(), torn.inputs.len());
    let (status, _) = get_as(port, &format!("/api/sessions/{id}/recording"), &cookie).unwrap();
    assert_eq!(status, 200);
    let _ = Command::new("kill").arg(server.0.id().to_string()).status();
    server.0.wait().unwrap();
}
