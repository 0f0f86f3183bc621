//! `scripts/bench-board`: the review board under load, over real HTTP.
//!
//! Seeds a store with 100,000 sessions (one transaction, `import_finished`) over 200 trainees in
//! four cohorts, the four modes and the three difficulty levels, the newest in this week; adds an
//! instructor of every cohort; starts the real server (`tuohy_server::serve`, the station with the
//! simulated device) on a loopback port; signs the instructor in; then 50 clients, each on one
//! keep-alive HTTP/1.1 connection, ask `/api/board` with the bearer token (a mix of all-time and
//! this week's boards over modes, difficulties and cohorts) for a few seconds. Then, from one
//! client, each board once right after a write (one more session: every board ranked afresh from
//! the database, the cost a board pays once per ended session). Prints the cold boards' p50 and
//! maximum, the loaded p50 and p99 and, last, `board_p99_ms VALUE` (target: under 20).
//!
//! `--sessions N`, `--seconds S`, `--clients C` change the load. Without `--bench` (as
//! `cargo test --all-targets` runs it) it is a short smoke run: 2,000 sessions, 8 clients, half a
//! second.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark that cannot unwrap has failed

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tuohy_server::store::{FinishedSession, SessionStore, SqliteStore};
use tuohy_server::{App, Config};

struct Args {
    sessions: usize,
    seconds: f64,
    clients: usize,
}

fn args() -> Args {
    let benchmarking = std::env::args().any(|a| a == "--bench");
    let mut a = Args {
        sessions: if benchmarking { 100_000 } else { 2_000 },
        seconds: if benchmarking { 5.0 } else { 0.5 },
        clients: if benchmarking { 50 } else { 8 },
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().expect("a value after the flag");
        match arg.as_str() {
            "--sessions" => a.sessions = value().parse().expect("--sessions N"),
            "--seconds" => a.seconds = value().parse().expect("--seconds S"),
            "--clients" => a.clients = value().parse().expect("--clients C"),
            _ => {} // --bench, and what cargo passes
        }
    }
    a
}

const MODES: [&str; 4] = [
    "tutorial",
    "local_anaesthesia",
    "needle_insertion",
    "full_procedure",
];
const LEVELS: [&str; 3] = ["guided", "reduced", "unaided"];
const COHORTS: [&str; 4] = ["Year 1", "Year 2", "Year 3", "Fellows"];

fn seed(db: &std::path::Path, n: usize) {
    let store = SqliteStore::open(db).unwrap();
    // A fixed pseudo-random sequence (xorshift): the same store every run.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let now = tuohy_server::store::now_s();
    let sessions: Vec<FinishedSession> = (0..n)
        .map(|i| {
            let r = next();
            let trainee = r % 200;
            let dural = r % 20 == 0;
            FinishedSession {
                trainee: format!("trainee-{trainee:03}"),
                cohort: COHORTS[trainee as usize % COHORTS.len()].into(),
                mode: MODES[(r >> 8) as usize % MODES.len()].into(),
                difficulty: LEVELS[(r >> 12) as usize % LEVELS.len()].into(),
                // One a minute, the newest a minute ago: the last ten thousand are this week's.
                started_at_s: now - (n - i) as f64 * 60.0,
                duration_s: 60.0 + (r >> 16) as f64 % 600.0,
                score: if dural { 0 } else { ((r >> 24) % 2500) as i64 },
                attempt_outcome: Some(
                    if dural {
                        "dural_puncture"
                    } else if r % 3 == 0 {
                        "failed"
                    } else {
                        "success"
                    }
                    .into(),
                ),
                interrupted: r % 50 == 1,
                recording: format!("session-{i}.mcap"),
            }
        })
        .collect();
    let t = Instant::now();
    store.import_finished(&sessions).unwrap();
    println!(
        "store: {n} sessions written in one transaction in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    let phc = tuohy_server::auth::hash_password("benchmark password").unwrap();
    let cohorts: Vec<String> = COHORTS.iter().map(|c| (*c).to_owned()).collect();
    store.add_instructor("bench", &phc, &cohorts).unwrap();
}

/// One request on a keep-alive connection: the status and the body's length.
async fn request(conn: &mut BufReader<TcpStream>, req: &[u8]) -> (u16, Vec<u8>) {
    conn.get_mut().write_all(req).await.unwrap();
    let mut line = String::new();
    conn.read_line(&mut line).await.unwrap();
    let status: u16 = line.split(' ').nth(1).unwrap().parse().unwrap();
    let mut length = 0;
    loop {
        line.clear();
        conn.read_line(&mut line).await.unwrap();
        let l = line.trim_end();
        if l.is_empty() {
            break;
        }
        if let Some((k, v)) = l.split_once(':')
            && k.eq_ignore_ascii_case("content-length")
        {
            length = v.trim().parse().unwrap();
        }
    }
    let mut body = vec![0; length];
    conn.read_exact(&mut body).await.unwrap();
    (status, body)
}

async fn connect(addr: SocketAddr) -> BufReader<TcpStream> {
    let s = TcpStream::connect(addr).await.unwrap();
    s.set_nodelay(true).unwrap();
    BufReader::new(s)
}

fn main() {
    let a = args();
    let dir = std::env::temp_dir().join(format!("tuohy-bench-board-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    seed(&dir.join("tuohy.db"), a.sessions);

    // The server in its own runtime, as `tuohy serve` runs it.
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let (addr, stop, served, app) = server_rt.block_on(async {
        let mut config = Config::defaults();
        config.servo.realtime_priority = 0;
        config.station.data_dir = dir.clone();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let app = App::start(
            config,
            Arc::new(tuohy_model::Params::builtin()),
            addr.port(),
        )
        .unwrap();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let served = tokio::spawn(tuohy_server::serve(app.clone(), listener, async move {
            let _stopped = rx.await.is_ok();
        }));
        (addr, tx, served, app)
    });

    let clients_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (mut times, errors, mut cold) = clients_rt.block_on(async {
        let body = r#"{"name":"bench","password":"benchmark password"}"#;
        let req = format!(
            "POST /api/auth/sign-in HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        );
        let (status, answer) = request(&mut connect(addr).await, req.as_bytes()).await;
        assert_eq!(status, 200, "{}", String::from_utf8_lossy(&answer));
        let answer: serde_json::Value = serde_json::from_slice(&answer).unwrap();
        let token = answer["token"].as_str().unwrap().to_owned();
        // Every board a client may ask for: all time and this week, each mode, level, cohort.
        let mut queries = Vec::new();
        for period in ["all", "week"] {
            for mode in MODES {
                for level in LEVELS {
                    for cohort in COHORTS {
                        let cohort = cohort.replace(' ', "%20");
                        queries.push(format!(
                            "GET /api/board?mode={mode}&difficulty={level}&period={period}&cohort={cohort}&limit=10 HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {token}\r\n\r\n"
                        ));
                    }
                }
            }
        }
        let queries = Arc::new(queries);
        let until = Instant::now() + Duration::from_secs_f64(a.seconds);
        let mut tasks = Vec::new();
        for c in 0..a.clients {
            let queries = Arc::clone(&queries);
            tasks.push(tokio::spawn(async move {
                let mut conn = connect(addr).await;
                let mut times = Vec::new();
                let mut errors = 0usize;
                let mut i = c * 7;
                while Instant::now() < until {
                    let q = &queries[i % queries.len()];
                    i += 1;
                    let t = Instant::now();
                    let (status, body) = request(&mut conn, q.as_bytes()).await;
                    times.push(t.elapsed().as_secs_f64() * 1e3);
                    if status != 200 || body.is_empty() {
                        errors += 1;
                    }
                }
                (times, errors)
            }));
        }
        let mut times = Vec::new();
        let mut errors = 0;
        for t in tasks {
            let (t, e) = t.await.unwrap();
            times.extend(t);
            errors += e;
        }
        // Cold boards: after a write (one more ended session) every board is ranked afresh
        // from the database; one client, each board once.
        let mut cold = Vec::new();
        let mut conn = connect(addr).await;
        for (i, q) in queries.iter().enumerate() {
            app.store()
                .import_finished(&[FinishedSession {
                    trainee: "trainee-000".into(),
                    cohort: COHORTS[0].into(),
                    started_at_s: tuohy_server::store::now_s(),
                    duration_s: 60.0,
                    score: 100,
                    recording: format!("cold-{i}.mcap"),
                    ..FinishedSession::default()
                }])
                .unwrap();
            let t = Instant::now();
            let (status, _) = request(&mut conn, q.as_bytes()).await;
            cold.push(t.elapsed().as_secs_f64() * 1e3);
            assert_eq!(status, 200);
        }
        (times, errors, cold)
    });
    let _stopping = stop.send(()).is_ok();
    server_rt.block_on(served).unwrap().unwrap();
    drop(server_rt);
    std::fs::remove_dir_all(&dir).unwrap();

    assert_eq!(errors, 0, "every board answered 200");
    assert!(!times.is_empty());
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    println!(
        "{} requests from {} clients in {:.1} s: {:.0} per second",
        times.len(),
        a.clients,
        a.seconds,
        times.len() as f64 / a.seconds
    );
    cold.sort_by(f64::total_cmp);
    let c = |p: f64| cold[((cold.len() - 1) as f64 * p).round() as usize];
    println!(
        "board_cold_p50_ms {:.3} (each board ranked from the database after a write, {} boards)",
        c(0.5),
        cold.len()
    );
    println!("board_cold_max_ms {:.3}", c(1.0));
    println!("board_p50_ms {:.3}", q(0.5));
    println!("board_p99_ms {:.3}", q(0.99));
}
