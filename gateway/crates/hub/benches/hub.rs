//! The hub under load (`scripts/bench-hub`), on a real PostgreSQL (scripts/postgres) and a
//! folder for its recordings, the hub serving on a loopback port in this process:
//! - **ingest**: simulated stations (real SQLite stores, the station's own sender,
//!   `hub_link::run`) each with a backlog of ended attempts holding a real recording (one
//!   recorded here with the simulated device, hard-linked into every station's folder) send it
//!   all at once: `hub_ingest_attempts_per_s`;
//! - **sync lag**: the same stations then end an attempt each every `--pace` seconds; the lag is
//!   from the attempt's end at the station to its row (and board row, written in the same
//!   transaction) on the hub: `hub_sync_lag_p50_s`, `hub_sync_lag_p99_s`;
//! - **boards**: a million attempts over 20,000 trainees, 4 sites and 8 cohorts, the best-score
//!   table built from them, then concurrent clients asking `/api/hub/v1/boards` (every period,
//!   level, cohort and site): `hub_board_p50_ms`, `hub_board_p99_ms`; the baseline, the same
//!   top 20 ranked from the raw attempts in SQL: `hub_board_raw_p50_ms`, `hub_board_raw_p99_ms`;
//! - **live**: 10 stations' relays (synthetic: the relay's messages, 2 kB state frames at 30 Hz
//!   stamped with their send time) and 50 instructors watching them over the hub's WebSockets,
//!   5 a station: `hub_live_latency_p50_ms`, `hub_live_latency_p99_ms` from a frame's send to
//!   its arrival at a watcher; the baseline, the same frames through a bare broadcast relay of
//!   WebSockets in this process (no tokens, grants or caches): `hub_live_bare_*`.
//!
//! Without `--bench` (cargo test's run of every target) it is a smoke run with small numbers.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark that cannot unwrap has failed

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tuohy_hub::{Hub, HubConfig};
use tuohy_protocol as proto;
use tuohy_server::store::{SessionStore, SqliteStore};

struct Args {
    stations: usize,
    attempts: usize,
    live_attempts: usize,
    pace_s: f64,
    recording_s: f64,
    board_attempts: usize,
    clients: usize,
    seconds: f64,
    live_stations: usize,
    watchers: usize,
    live_seconds: f64,
}

fn args() -> Args {
    let bench = std::env::args().any(|a| a == "--bench");
    let mut a = if bench {
        Args {
            stations: 20,
            attempts: 500,
            live_attempts: 10,
            pace_s: 2.0,
            recording_s: 3.0,
            board_attempts: 1_000_000,
            clients: 50,
            seconds: 10.0,
            live_stations: 10,
            watchers: 50,
            live_seconds: 10.0,
        }
    } else {
        Args {
            stations: 2,
            attempts: 3,
            live_attempts: 2,
            pace_s: 0.5,
            recording_s: 1.0,
            board_attempts: 5_000,
            clients: 4,
            seconds: 0.5,
            live_stations: 2,
            watchers: 4,
            live_seconds: 1.0,
        }
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut number = |name: &str| -> f64 {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name} takes a number"))
        };
        match flag.as_str() {
            "--stations" => a.stations = number("--stations") as usize,
            "--attempts" => a.attempts = number("--attempts") as usize,
            "--live-attempts" => a.live_attempts = number("--live-attempts") as usize,
            "--pace" => a.pace_s = number("--pace"),
            "--recording-seconds" => a.recording_s = number("--recording-seconds"),
            "--board-attempts" => a.board_attempts = number("--board-attempts") as usize,
            "--clients" => a.clients = number("--clients") as usize,
            "--seconds" => a.seconds = number("--seconds"),
            "--live-stations" => a.live_stations = number("--live-stations") as usize,
            "--watchers" => a.watchers = number("--watchers") as usize,
            "--live-seconds" => a.live_seconds = number("--live-seconds"),
            "--bench" => {}
            other => panic!(
                "unknown flag {other}: --stations N --attempts N --live-attempts N --pace S \
                 --recording-seconds S --board-attempts N --clients N --seconds S \
                 --live-stations N --watchers N --live-seconds S"
            ),
        }
    }
    a
}

/// A folder of the benchmark's, removed when dropped.
struct Folder(PathBuf);

impl Folder {
    fn new(what: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("tuohy-bench-hub-{what}-{}", std::process::id()));
        let _fresh = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../scripts")
        .join(name)
}

/// A throwaway PostgreSQL cluster, stopped when dropped.
struct Postgres {
    folder: Folder,
    url: String,
}

impl Postgres {
    fn start() -> Self {
        let folder = Folder::new("pg");
        let out = std::process::Command::new(script("postgres"))
            .arg("start")
            .arg(&folder.0)
            .stderr(std::process::Stdio::inherit())
            .output()
            .unwrap();
        assert!(out.status.success(), "scripts/postgres start");
        let url = String::from_utf8(out.stdout).unwrap().trim().to_owned();
        Self { folder, url }
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        let _ = std::process::Command::new(script("postgres"))
            .arg("stop")
            .arg(&self.folder.0)
            .status();
    }
}

/// Records one real attempt with the simulated device; returns its file.
fn record(seconds: f64, dir: &Path) -> PathBuf {
    let mut config = tuohy_server::Config::defaults();
    config.station.device = "sim-demo".into();
    config.station.data_dir = dir.to_path_buf();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let _guard = rt.enter();
    let app =
        tuohy_server::App::start(config, Arc::new(tuohy_model::Params::builtin()), 0).unwrap();
    let station = app.station().expect("a station").clone();
    let start = proto::ClientMessage::StartSession {
        trainee: "bench".into(),
        patient: proto::PatientSpec {
            weight_kg: 70.0,
            height_m: 1.70,
            age_years: 30.0,
        },
        mode: "needle_insertion".into(),
        options: proto::SessionOptions::default(),
    };
    assert!(rt.block_on(station.claim_control(1)));
    let until = Instant::now() + Duration::from_secs(30);
    while rt.block_on(station.control(1, start.clone())).is_err() {
        assert!(Instant::now() < until, "the session started");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_secs_f64(seconds));
    rt.block_on(station.control(1, proto::ClientMessage::EndSession {}))
        .unwrap();
    let _ = station.shutdown(); // the file is finished
    std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap()
}

/// A simulated station: its own SQLite store and recordings, and the station's own sender.
struct Station {
    store: Arc<SqliteStore>,
    data: Folder,
    wake: Arc<tuohy_server::hub_link::Wake>,
    db: PathBuf,
    n: usize,
}

impl Station {
    fn new(i: usize) -> Self {
        let data = Folder::new(&format!("station-{i}"));
        std::fs::create_dir_all(data.0.join("recordings")).unwrap();
        let db = data.0.join("tuohy.db");
        Self {
            store: Arc::new(SqliteStore::open(&db).unwrap()),
            data,
            wake: Arc::default(),
            db,
            n: 0,
        }
    }

    /// Ends an attempt whose recording is `recording` (hard-linked), sealed as the station's
    /// recorder seals it; returns when it ended (the station's clock).
    fn end_attempt(&mut self, recording: &Path, station: usize) -> f64 {
        self.n += 1;
        let file = format!("session-{}.mcap", self.n);
        std::fs::hard_link(recording, self.data.0.join("recordings").join(&file)).unwrap();
        let view = proto::PatientView {
            patient: proto::PatientSpec {
                weight_kg: 70.0,
                height_m: 1.7,
                age_years: 30.0,
            },
            scale_factor: 1.188,
            bmi: 24.2,
            layers: vec![],
            dse_mm: 49.9,
        };
        let trainee = format!("s{station}-trainee-{}", self.n % 10);
        let id = self
            .store
            .begin_session(
                &trainee,
                "needle_insertion",
                &view,
                &proto::SessionOptions::default(),
                &file,
            )
            .unwrap();
        self.store
            .end_session(id, proto::Outcome::Ended, &[], None, 0)
            .unwrap();
        // The trainer's score, which a real attempt's summary carries (none is built here).
        let c = rusqlite::Connection::open(&self.db).unwrap();
        c.execute(
            "UPDATE sessions SET score = ?1, attempt_outcome = 'success' WHERE id = ?2",
            rusqlite::params![(id * 37 % 1900) + 100, id],
        )
        .unwrap();
        let ended: f64 = c
            .query_row("SELECT ended_at_s FROM sessions WHERE id = ?1", [id], |r| {
                r.get(0)
            })
            .unwrap();
        tuohy_server::hub_link::seal(
            self.store.as_ref(),
            id,
            &self.data.0.join("recordings").join(&file),
        )
        .unwrap();
        self.wake.ring();
        ended
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

async fn confirmed(client: &tokio_postgres::Client) -> i64 {
    client
        .query_one(
            "SELECT count(*) FROM attempts WHERE recording_confirmed_at IS NOT NULL",
            &[],
        )
        .await
        .unwrap()
        .get(0)
}

fn main() {
    let a = args();
    let pg = Postgres::start();
    let objects = Folder::new("objects");
    let scratch = Folder::new("recording");
    let recording = record(a.recording_s, &scratch.0);
    let recording_bytes = std::fs::metadata(&recording).unwrap().len();
    println!(
        "recording: {:.0} s of the simulated device, {:.2} MB; {} stations x {} attempts",
        a.recording_s,
        recording_bytes as f64 / 1e6,
        a.stations,
        a.attempts
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    #[allow(deprecated)]
    let _already = rustls::crypto::ring::default_provider()
        .install_default()
        .is_err();
    rt.block_on(async {
        let hub = Hub::open(&HubConfig {
            database: pg.url.clone(),
            store: format!("file://{}", objects.0.display()),
        })
        .await
        .unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let stop = tokio_util::sync::CancellationToken::new();
        let limits = tuohy_server::listener::Limits::from(&tuohy_hub::connection_limits());
        tokio::spawn(tuohy_hub::serve(hub.clone(), listener, None, limits, stop.clone()));
        let (mut client, connection) = tokio_postgres::connect(&pg.url, tokio_postgres::NoTls)
            .await
            .unwrap();
        tokio::spawn(connection);

        // ---- Ingest: every station's backlog at once. ----
        let mut stations = Vec::new();
        let mut tokens = Vec::new();
        for i in 0..a.stations {
            let site = format!("site-{}", i % 4);
            tokens.push(
                tuohy_hub::identity::enrol(&hub.db, &site, &format!("station-{i}"), "bench")
                    .await
                    .unwrap(),
            );
            let mut s = Station::new(i);
            for _ in 0..a.attempts {
                s.end_attempt(&recording, i);
            }
            stations.push(s);
        }
        let total = (a.stations * a.attempts) as i64;
        let t0 = Instant::now();
        for (s, token) in stations.iter().zip(&tokens) {
            let link = tuohy_server::config::HubLink {
                url: base.clone(),
                token: token.clone(),
                piece_bytes: 1 << 20,
            };
            let store: Arc<dyn SessionStore> = s.store.clone();
            tokio::spawn(tuohy_server::hub_link::run(
                store,
                s.data.0.join("recordings"),
                link,
                Arc::clone(&s.wake),
                stop.clone(),
            ));
        }
        let until = Instant::now() + Duration::from_secs(3600);
        while confirmed(&client).await < total {
            assert!(Instant::now() < until, "the backlog arrived within an hour");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let ingest_s = t0.elapsed().as_secs_f64();
        println!(
            "ingest: {total} attempts ({:.1} GB of recordings) in {ingest_s:.1} s",
            total as f64 * recording_bytes as f64 / 1e9
        );

        // ---- Sync lag: each station ends an attempt every `pace` seconds. ----
        let mut ended: Vec<(usize, i64, f64)> = Vec::new(); // station, its session id, end
        for round in 0..a.live_attempts {
            let round_start = Instant::now();
            for (i, s) in stations.iter_mut().enumerate() {
                let at = s.end_attempt(&recording, i);
                ended.push((i, i64::try_from(s.n).unwrap(), at));
                // Spread the stations' ends over the round.
                tokio::time::sleep(Duration::from_secs_f64(a.pace_s / a.stations as f64)).await;
            }
            let _ = round;
            let left = a.pace_s - round_start.elapsed().as_secs_f64();
            if left > 0.0 {
                tokio::time::sleep(Duration::from_secs_f64(left)).await;
            }
        }
        let live_total = total + (a.stations * a.live_attempts) as i64;
        let until = Instant::now() + Duration::from_secs(600);
        while confirmed(&client).await < live_total {
            assert!(Instant::now() < until, "the live attempts arrived");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let mut lags: Vec<f64> = Vec::new();
        for (i, id, at) in &ended {
            let uuid: String = rusqlite::Connection::open(&stations[*i].db)
                .unwrap()
                .query_row("SELECT uuid FROM sessions WHERE id = ?1", [id], |r| r.get(0))
                .unwrap();
            let received: f64 = client
                .query_one(
                    "SELECT extract(epoch FROM received_at)::float8 FROM attempts \
                        WHERE uuid = $1::text::uuid",
                    &[&uuid],
                )
                .await
                .unwrap()
                .get(0);
            lags.push(received - at);
        }
        lags.sort_by(f64::total_cmp);
        stop.cancel();

        // ---- Boards over a million attempts. ----
        let board_s = populate_boards(&mut client, a.board_attempts).await;
        println!(
            "boards: {} attempts over 20,000 trainees generated in {board_s:.1} s",
            a.board_attempts
        );
        let stop = tokio_util::sync::CancellationToken::new();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let base = format!("http://{}", listener.local_addr().unwrap());
        let limits = tuohy_server::listener::Limits::from(&tuohy_hub::connection_limits());
        tokio::spawn(tuohy_hub::serve(hub.clone(), listener, None, limits, stop.clone()));
        if std::env::var_os("TUOHY_BENCH_EXPLAIN").is_some() {
            for row in client
                .query(
                    "EXPLAIN ANALYZE SELECT score, attempt_uuid, started_at_s, trainee_id FROM best_scores \
                    WHERE period = 'all' AND mode = 'needle_insertion' AND level = 'guided' AND cohort = '*' \
                        AND site_id = 0 \
                    ORDER BY score DESC, started_at_s, trainee_id LIMIT 20",
                    &[],
                )
                .await
                .unwrap()
            {
                println!("{}", row.get::<_, String>(0));
            }
            let t = Instant::now();
            let r = reqwest::Client::new()
                .get(format!("{base}/api/hub/v1/boards?mode=needle_insertion&level=guided"))
                .bearer_auth(&tokens[0])
                .send()
                .await
                .unwrap();
            println!("one board: {} in {:?}", r.status(), t.elapsed());
        }
        let raw = raw_board_ms(&client, a.seconds.min(5.0)).await;
        let board = board_clients(&base, &tokens[0], a.clients, a.seconds, None).await;
        // The same with every answer from the database (as on a hub taking attempts all the
        // time, where every one changes some board).
        let fresh = board_clients(&base, &tokens[0], a.clients, a.seconds, Some(&hub.boards)).await;

        // ---- Live: stations' relays and instructors watching through the hub. ----
        let watch_token = "bench-watcher-token";
        let phc = tuohy_server::auth::hash_password("the bench's password").unwrap();
        tuohy_hub::instructors::add(&hub.db, "watcher", &phc, "bench").await.unwrap();
        let id: i64 = client
            .query_one("SELECT id FROM instructors WHERE name = 'watcher'", &[])
            .await
            .unwrap()
            .get(0);
        tuohy_hub::instructors::put_token(
            &hub.db,
            &tuohy_server::auth::token_sha256(watch_token),
            id,
            tuohy_hub::now_s() + 3600.0,
        )
        .await
        .unwrap();
        for site in 0..a.stations.min(4) {
            tuohy_hub::instructors::grant(
                &hub.db,
                "watcher",
                Some(&format!("site-{site}")),
                None,
                tuohy_hub::instructors::Role::Instructor,
                "bench",
            )
            .await
            .unwrap();
        }
        let live_stations = a.live_stations.min(tokens.len());
        let mut ids = Vec::new();
        for i in 0..live_stations {
            ids.push(
                client
                    .query_one("SELECT id FROM stations WHERE name = $1", &[&format!("station-{i}")])
                    .await
                    .unwrap()
                    .get::<_, i64>(0),
            );
        }
        let ws_base = base.replacen("http", "ws", 1);
        let stations_at: Vec<(String, Option<String>)> = tokens[..live_stations]
            .iter()
            .map(|t| (format!("{ws_base}{}", proto::hub::LIVE_PATH), Some(t.clone())))
            .collect();
        let watchers_at: Vec<(String, Option<String>)> = (0..a.watchers)
            .map(|w| {
                (
                    format!("{ws_base}/api/hub/v1/live/stations/{}", ids[w % live_stations]),
                    Some(watch_token.to_owned()),
                )
            })
            .collect();
        let live = live_latency(&stations_at, &watchers_at, a.live_seconds).await;
        stop.cancel();
        let bare = bare_relay().await;
        let stations_at: Vec<(String, Option<String>)> = (0..live_stations)
            .map(|i| (format!("ws://{bare}/station/{i}"), None))
            .collect();
        let watchers_at: Vec<(String, Option<String>)> = (0..a.watchers)
            .map(|w| (format!("ws://{bare}/watch/{}", w % live_stations), None))
            .collect();
        let base_live = live_latency(&stations_at, &watchers_at, a.live_seconds).await;

        println!("hub_ingest_attempts_per_s {:.1}", total as f64 / ingest_s);
        println!("hub_sync_lag_p50_s {:.3}", percentile(&lags, 0.5));
        println!("hub_sync_lag_p99_s {:.3}", percentile(&lags, 0.99));
        println!("hub_board_raw_p50_ms {:.2}", percentile(&raw, 0.5));
        println!("hub_board_raw_p99_ms {:.2}", percentile(&raw, 0.99));
        println!("hub_board_requests {}", board.len());
        println!("hub_board_uncached_requests {}", fresh.len());
        println!("hub_board_uncached_p50_ms {:.2}", percentile(&fresh, 0.5));
        println!("hub_board_uncached_p99_ms {:.2}", percentile(&fresh, 0.99));
        println!("hub_board_p50_ms {:.2}", percentile(&board, 0.5));
        println!("hub_board_p99_ms {:.2}", percentile(&board, 0.99));
        let expected = a.watchers as f64 * a.live_seconds * f64::from(proto::hub::LIVE_RATE_HZ);
        println!("hub_live_frames_received {} (of about {expected:.0} sent to watchers)", live.len());
        println!("hub_live_bare_p50_ms {:.2}", percentile(&base_live, 0.5));
        println!("hub_live_bare_p99_ms {:.2}", percentile(&base_live, 0.99));
        println!("hub_live_latency_p50_ms {:.2}", percentile(&live, 0.5));
        println!("hub_live_latency_p99_ms {:.2}", percentile(&live, 0.99));
    });
}

/// The size of a synthetic state frame, bytes (ours: a real one from an idle simulated station is
/// 0.8 to 1.4 kB at 30 Hz).
const FRAME_BYTES: usize = 2048;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn ws_connect(url: &str, token: Option<&str>) -> Ws {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;
    let mut request = url.into_client_request().unwrap();
    if let Some(t) = token {
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    let (ws, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    ws
}

/// Stations (each a WebSocket URL and token) relay for `seconds` while the watchers watch; every
/// state frame's latency at a watcher, ms, sorted. A station's relay first says who trains (so
/// the hub lets the watchers in) and sends a welcome and a snapshot, as a station's does.
async fn live_latency(
    stations: &[(String, Option<String>)],
    watchers: &[(String, Option<String>)],
    seconds: f64,
) -> Vec<f64> {
    use futures_util::{SinkExt as _, StreamExt as _};
    use tokio_tungstenite::tungstenite::Message;
    let origin = Instant::now();
    let stop = tokio_util::sync::CancellationToken::new();
    let mut relays = Vec::new();
    for (i, (url, token)) in stations.iter().enumerate() {
        let mut ws = ws_connect(url, token.as_deref()).await;
        let attempt = proto::hub::LiveAttempt {
            attempt: Some(proto::hub::LiveAttemptInfo {
                uuid: uuid::Uuid::now_v7().to_string(),
                trainee: format!("trainee-{i}"),
                cohort: "bench".into(),
                mode: "needle_insertion".into(),
                started_at_s: tuohy_hub::now_s(),
            }),
        };
        for m in [
            serde_json::to_string(&attempt).unwrap(),
            r#"{"type":"welcome"}"#.to_owned(),
            r#"{"type":"snapshot","session":null,"events":[]}"#.to_owned(),
        ] {
            ws.send(Message::text(m)).await.unwrap();
        }
        let stop = stop.clone();
        relays.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(
                1.0 / f64::from(proto::hub::LIVE_RATE_HZ),
            ));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            let pad = "x".repeat(FRAME_BYTES - 60);
            while !stop.is_cancelled() {
                tick.tick().await;
                let sent_ns = origin.elapsed().as_nanos();
                let frame = format!(r#"{{"type":"state","sent_ns":{sent_ns},"pad":"{pad}"}}"#);
                if ws.send(Message::text(frame)).await.is_err() {
                    break;
                }
            }
            let _ = ws.close(None).await;
        }));
    }
    // The hub has taken each relay's attempt before anyone watches.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut watching = Vec::new();
    for (url, token) in watchers {
        let mut ws = ws_connect(url, token.as_deref()).await;
        let until = Instant::now() + Duration::from_secs_f64(seconds);
        watching.push(tokio::spawn(async move {
            let mut times = Vec::new();
            while let Ok(Some(Ok(m))) = tokio::time::timeout_at(until.into(), ws.next()).await {
                let Message::Text(t) = m else { continue };
                let Some(rest) = t.strip_prefix(r#"{"type":"state","sent_ns":"#) else {
                    continue;
                };
                let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
                let sent_ns: u128 = digits.parse().unwrap();
                let at_ns = origin.elapsed().as_nanos();
                times.push((at_ns.saturating_sub(sent_ns)) as f64 / 1e6);
            }
            times
        }));
    }
    let mut all = Vec::new();
    for w in watching {
        all.extend(w.await.unwrap());
    }
    stop.cancel();
    for r in relays {
        let _ = r.await;
    }
    all.sort_by(f64::total_cmp);
    all
}

/// The baseline: a bare relay of WebSockets on a loopback port (`/station/{i}` in,
/// `/watch/{i}` out through a broadcast channel), no tokens, grants, caches or logs.
async fn bare_relay() -> std::net::SocketAddr {
    use futures_util::{SinkExt as _, StreamExt as _};
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let channels: Arc<
        std::sync::Mutex<
            std::collections::HashMap<
                String,
                tokio::sync::broadcast::Sender<tokio_tungstenite::tungstenite::Utf8Bytes>,
            >,
        >,
    > = Arc::default();
    tokio::spawn(async move {
        while let Ok((tcp, _)) = listener.accept().await {
            let _ = tcp.set_nodelay(true);
            let channels = Arc::clone(&channels);
            tokio::spawn(async move {
                let mut path = String::new();
                let callback =
                    |req: &tokio_tungstenite::tungstenite::handshake::server::Request, resp| {
                        path = req.uri().path().to_owned();
                        Ok(resp)
                    };
                let Ok(mut ws) = tokio_tungstenite::accept_hdr_async(tcp, callback).await else {
                    return;
                };
                let (kind, n) = path
                    .trim_start_matches('/')
                    .split_once('/')
                    .unwrap_or_default();
                let sender = channels
                    .lock()
                    .unwrap()
                    .entry(n.to_owned())
                    .or_insert_with(|| tokio::sync::broadcast::channel(256).0)
                    .clone();
                if kind == "station" {
                    while let Some(Ok(m)) = ws.next().await {
                        if let tokio_tungstenite::tungstenite::Message::Text(t) = m {
                            let _ = sender.send(t);
                        }
                    }
                } else {
                    let mut rx = sender.subscribe();
                    while let Ok(t) = rx.recv().await {
                        if ws
                            .send(tokio_tungstenite::tungstenite::Message::Text(t))
                            .await
                            .is_err()
                        {
                            break;
                        }
                    }
                }
            });
        }
    });
    addr
}

/// Fills the database with `n` generated attempts (20,000 trainees, 4 sites, 8 cohorts, two
/// levels, over a year) and their best-score rows, as ingest would have kept them.
async fn populate_boards(client: &mut tokio_postgres::Client, n: usize) -> f64 {
    let t = Instant::now();
    let n = i64::try_from(n).unwrap();
    client
        .batch_execute(
            "INSERT INTO sites (name) SELECT 'gen-site-' || s FROM generate_series(1, 4) s \
                ON CONFLICT DO NOTHING;
             INSERT INTO stations (site_id, name, token_sha256) \
                SELECT id, 'gen-station', sha256(name::bytea) FROM sites WHERE name LIKE 'gen-site-%';
             CREATE TEMP TABLE gen_trainees AS \
                SELECT g AS k, (SELECT id FROM sites WHERE name = 'gen-site-' || (1 + g % 4)) AS site_id \
                FROM generate_series(0, 19999) g;
             ALTER TABLE gen_trainees ADD COLUMN trainee_id BIGINT;
             UPDATE gen_trainees SET trainee_id = nextval('trainees_id_seq');
             INSERT INTO trainees (id) SELECT trainee_id FROM gen_trainees;
             INSERT INTO trainee_aliases (site_id, name, trainee_id) \
                SELECT site_id, 'gen-' || k, trainee_id FROM gen_trainees;",
        )
        .await
        .unwrap();
    client
        .execute(
            "INSERT INTO attempts (uuid, site_id, station_id, trainee_id, cohort, mode, level, \
                outcome, attempt_outcome, score, started_at_s, ended_at_s, sent_at_s, \
                clock_skew_s, content_sha256, metadata, recording_sha256, recording_size, \
                recording_key, recording_confirmed_at) \
             SELECT gen_random_uuid(), t.site_id, st.id, t.trainee_id, 'cohort-' || ((t.k / 4) % 8), \
                'needle_insertion', CASE WHEN g % 3 = 0 THEN 'unaided' ELSE 'guided' END, \
                'ended', 'success', (hashint4(g::int4) & 2047)::int8, \
                extract(epoch FROM now())::float8 - (g % 31536000), \
                extract(epoch FROM now())::float8 - (g % 31536000) + 90, \
                extract(epoch FROM now())::float8, 0, '\\x00', '{}'::jsonb, '\\x00', 0, 'none', now() \
             FROM generate_series(1, $1::int8) g \
             JOIN gen_trainees t ON t.k = g % 20000 \
             JOIN stations st ON st.site_id = t.site_id AND st.name = 'gen-station'",
            &[&n],
        )
        .await
        .unwrap();
    // The best per board, as keep_best would have kept it attempt by attempt: the rebuild that
    // retention and erasure use, for every trainee.
    let trainees: Vec<i64> = client
        .query("SELECT trainee_id FROM gen_trainees", &[])
        .await
        .unwrap()
        .iter()
        .map(|r| r.get(0))
        .collect();
    let tx = client.transaction().await.unwrap();
    tuohy_hub::retention::rebuild_bests(&tx, &trainees)
        .await
        .unwrap();
    tx.commit().await.unwrap();
    client.batch_execute("ANALYZE").await.unwrap();
    t.elapsed().as_secs_f64()
}

/// The baseline: the all-time top 20 of a cohort at a site ranked from the raw attempts, one
/// client, for `seconds`.
async fn raw_board_ms(client: &tokio_postgres::Client, seconds: f64) -> Vec<f64> {
    let sql = "SELECT trainee_id, score FROM ( \
            SELECT trainee_id, score, started_at_s, row_number() OVER \
                (PARTITION BY trainee_id ORDER BY score DESC, started_at_s) AS r \
            FROM attempts WHERE mode = 'needle_insertion' AND level = $1 AND cohort = $2) b \
        WHERE r = 1 ORDER BY score DESC, started_at_s LIMIT 20";
    let statement = client.prepare(sql).await.unwrap();
    let mut times = Vec::new();
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    let mut i = 0;
    while Instant::now() < until || times.len() < 5 {
        let level = if i % 2 == 0 { "guided" } else { "unaided" };
        let cohort = format!("cohort-{}", i % 8);
        let t = Instant::now();
        let rows = client.query(&statement, &[&level, &cohort]).await.unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(!rows.is_empty());
        i += 1;
    }
    times.sort_by(f64::total_cmp);
    times
}

/// `clients` keep-alive clients asking boards for `seconds`; every answer's time, ms, sorted.
/// With `fresh`, each request first marks the boards changed, so none is answered from the
/// hub's cache.
async fn board_clients(
    base: &str,
    token: &str,
    clients: usize,
    seconds: f64,
    fresh: Option<&Arc<tuohy_hub::boards::BoardCache>>,
) -> Vec<f64> {
    let http = reqwest::Client::builder()
        .pool_max_idle_per_host(clients)
        .build()
        .unwrap();
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    for c in 0..clients {
        let (http, base, token) = (http.clone(), base.to_owned(), token.to_owned());
        let fresh = fresh.cloned();
        tasks.push(tokio::spawn(async move {
            let mut times = Vec::new();
            let mut i = c;
            while Instant::now() < until {
                let period = if i % 4 == 0 { "week" } else { "all" };
                let level = if i % 2 == 0 { "guided" } else { "unaided" };
                let cohort = match i % 3 {
                    0 => "*".to_owned(),
                    _ => format!("cohort-{}", i % 8),
                };
                let site = match i % 5 {
                    0 | 1 => "*".to_owned(),
                    s => format!("gen-site-{s}"),
                };
                if let Some(cache) = &fresh {
                    cache.changed();
                }
                let t = Instant::now();
                let url = url::Url::parse_with_params(
                    &format!("{base}/api/hub/v1/boards"),
                    &[
                        ("mode", "needle_insertion"),
                        ("level", level),
                        ("cohort", &cohort),
                        ("site", &site),
                        ("period", period),
                    ],
                )
                .unwrap();
                let r = http.get(url).bearer_auth(&token).send().await.unwrap();
                let status = r.status();
                let body = r.bytes().await.unwrap();
                assert!(
                    status.is_success(),
                    "{status}: {}",
                    String::from_utf8_lossy(&body)
                );
                let board: tuohy_protocol::hub::HubBoard = serde_json::from_slice(&body).unwrap();
                times.push(t.elapsed().as_secs_f64() * 1e3);
                assert!(
                    period == "week" || !board.rows.is_empty(),
                    "{cohort} {site}"
                );
                i += clients;
            }
            times
        }));
    }
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await.unwrap());
    }
    all.sort_by(f64::total_cmp);
    all
}
