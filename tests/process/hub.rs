//! The hub with real parts (`docs/hub.md`): Debian's PostgreSQL in a temporary folder
//! (`scripts/postgres`), `tuohy hub` and `tuohy serve --device sim` as processes, the recordings
//! in a folder (`file://`) or, where `$TUOHY_TEST_S3` names one, an S3 API (scripts/test starts
//! moto's). Faults: the same attempt twice, a corrupt upload (by hand, and a piece corrupted on
//! the way from a station), a station clock an hour off, the hub killed with SIGKILL in the middle
//! of an upload, the hub away while a station records, a station killed with SIGKILL with attempts
//! not yet sent, and one killed in the middle of an upload. After each, every attempt is on the
//! hub once, with a recording whose SHA-256 is the station's.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use sha2::{Digest, Sha256};
use tokio_tungstenite::tungstenite::Message;
use tuohy_protocol::hub::{AttemptReceipt, AttemptUpload, HubError, UPLOAD_OFFSET, hex};
use tuohy_protocol::{ClientMessage, EventKind, PatientSpec, Role, ServerMessage, SessionOptions};

const TUOHY: &str = env!("CARGO_BIN_EXE_tuohy");

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A folder of the test's, removed when dropped.
struct Folder(PathBuf);

impl Folder {
    fn new(what: &str) -> Self {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("tuohy-hub-{what}-{}-{n}", std::process::id()));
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

/// A throwaway PostgreSQL cluster (scripts/postgres), stopped and removed when dropped.
struct Postgres {
    folder: Folder,
    url: String,
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../scripts")
        .join(name)
}

impl Postgres {
    fn start() -> Self {
        let folder = Folder::new("pg");
        let out = Command::new(script("postgres"))
            .arg("start")
            .arg(&folder.0)
            .stderr(Stdio::inherit())
            .output()
            .unwrap();
        assert!(out.status.success(), "scripts/postgres start failed");
        let url = String::from_utf8(out.stdout).unwrap().trim().to_owned();
        Self { folder, url }
    }

    async fn client(&self) -> tokio_postgres::Client {
        let (client, connection) = tokio_postgres::connect(&self.url, tokio_postgres::NoTls)
            .await
            .unwrap();
        tokio::spawn(connection);
        client
    }
}

impl Postgres {
    /// Stops the cluster (its folder stays until dropped).
    fn stop(&self) {
        let _ = Command::new(script("postgres"))
            .arg("stop")
            .arg(&self.folder.0)
            .status();
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The processes' logs: shown with `TUOHY_TEST_LOGS=1`, else dropped.
fn logs() -> Stdio {
    if std::env::var_os("TUOHY_TEST_LOGS").is_some() {
        Stdio::inherit()
    } else {
        Stdio::null()
    }
}

/// A child process, killed when dropped.
struct Proc(Child);

impl Proc {
    fn kill_9(&mut self) {
        let _ = self.0.kill(); // SIGKILL
        let _ = self.0.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill_9();
    }
}

/// Where the hub keeps recordings in a test: a folder, or an S3 bucket of `$TUOHY_TEST_S3`.
enum Objects {
    Folder(Folder),
    S3 { bucket: String },
}

impl Objects {
    fn url(&self) -> String {
        match self {
            Self::Folder(f) => format!("file://{}", f.0.display()),
            Self::S3 { bucket } => format!("s3://{bucket}/hub"),
        }
    }
}

fn s3_env(cmd: &mut Command) {
    let endpoint = std::env::var("TUOHY_TEST_S3").unwrap();
    cmd.env("AWS_ENDPOINT", endpoint)
        .env("AWS_ALLOW_HTTP", "true")
        .env("AWS_ACCESS_KEY_ID", "test")
        .env("AWS_SECRET_ACCESS_KEY", "test")
        .env("AWS_REGION", "us-east-1")
        .env("AWS_VIRTUAL_HOSTED_STYLE_REQUEST", "false");
}

struct Hub {
    port: u16,
    proc: Proc,
    database: String,
    objects_url: String,
    s3: bool,
}

impl Hub {
    fn start(pg: &Postgres, objects: &Objects, port: u16) -> Self {
        let mut hub = Self {
            port,
            proc: Proc(Command::new("true").spawn().unwrap()),
            database: pg.url.clone(),
            objects_url: objects.url(),
            s3: matches!(objects, Objects::S3 { .. }),
        };
        hub.restart();
        hub
    }

    fn restart(&mut self) {
        let mut cmd = Command::new(TUOHY);
        cmd.args([
            "hub",
            "--plain",
            "--database",
            &self.database,
            "--store",
            &self.objects_url,
        ])
        .arg("--listen")
        .arg(format!("127.0.0.1:{}", self.port))
        .stdout(Stdio::null())
        .stderr(logs());
        if self.s3 {
            s3_env(&mut cmd);
        }
        self.proc = Proc(cmd.spawn().unwrap());
        let until = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < until, "the hub came up");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }
}

fn enrol(pg: &Postgres, site: &str, station: &str) -> String {
    let out = Command::new(TUOHY)
        .args([
            "hub",
            "enrol",
            "--database",
            &pg.url,
            "--site",
            site,
            "--station",
            station,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_owned()
}

/// A station (`tuohy serve --device sim`) sending to a hub.
struct Station {
    port: u16,
    data: Folder,
    proc: Proc,
}

impl Station {
    fn start(hub_url: &str, token: &str) -> Self {
        let data = Folder::new("station");
        std::fs::write(
            data.0.join("tuohy.toml"),
            format!("[hub]\nurl = \"{hub_url}\"\ntoken = \"{token}\"\npiece_bytes = 65536\n"),
        )
        .unwrap();
        let mut s = Self {
            port: free_port(),
            data,
            proc: Proc(Command::new("true").spawn().unwrap()),
        };
        s.restart();
        s
    }

    fn restart(&mut self) {
        self.proc = Proc(
            Command::new(TUOHY)
                .args(["serve", "--device", "sim", "--listen"])
                .arg(format!("127.0.0.1:{}", self.port))
                .arg("--data")
                .arg(&self.data.0)
                .arg("--config")
                .arg(self.data.0.join("tuohy.toml"))
                .stdout(Stdio::null())
                .stderr(logs())
                .spawn()
                .unwrap(),
        );
        let until = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(Instant::now() < until, "the station came up");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Each session's UUID and its recording's SHA-256, from the station's own store and files.
    fn attempts(&self) -> Vec<(String, String)> {
        let db = rusqlite::Connection::open(self.data.0.join("tuohy.db")).unwrap();
        let mut q = db
            .prepare("SELECT uuid, recording FROM sessions WHERE outcome != 'running' ORDER BY id")
            .unwrap();
        let rows = q
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))
            .unwrap();
        rows.map(|r| {
            let (uuid, file) = r.unwrap();
            let bytes = std::fs::read(self.data.0.join("recordings").join(file)).unwrap();
            (uuid, hex(&Sha256::digest(&bytes)))
        })
        .collect()
    }

    /// The station's `/api/health`.
    async fn health(&self) -> serde_json::Value {
        http()
            .get(format!("http://127.0.0.1:{}/api/health", self.port))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    /// Takes control of the station and starts an attempt of `trainee`: the controlling socket.
    async fn start_attempt(
        &self,
        trainee: &str,
    ) -> tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>
    {
        let url = format!("ws://127.0.0.1:{}/api/live", self.port);
        let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
        ws.send(send(ClientMessage::Hello {
            version: tuohy_protocol::VERSION,
            role: Role::Control,
            rate_hz: Some(30),
        }))
        .await
        .unwrap();
        ws.send(send(ClientMessage::StartSession {
            trainee: trainee.into(),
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
        wait_for(&mut ws, EventKind::SessionStarted).await;
        ws
    }

    /// Records one attempt: starts it, pushes the needle in for `ms`, ends it.
    async fn record(&self, trainee: &str, ms: u64) {
        let mut ws = self.start_attempt(trainee).await;
        let started = Instant::now();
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
        // Out of the patient, so that the next attempt can load its own.
        for _ in 0..25 {
            ws.send(send(ClientMessage::HandTarget {
                position_mm: [0.0, 0.0, 30.0],
                vertical_deg: 10.0,
                horizontal_deg: 0.0,
                buttons: 0,
            }))
            .await
            .unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        ws.send(send(ClientMessage::EndSession {})).await.unwrap();
        wait_for(&mut ws, EventKind::SessionEnded).await;
        let _ = ws.close(None).await;
    }
}

/// A message of the live protocol as a WebSocket frame.
fn send(m: ClientMessage) -> Message {
    Message::Text(serde_json::to_string(&m).unwrap().into())
}

async fn wait_for<S>(ws: &mut S, kind: EventKind)
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        assert!(Instant::now() < until, "no {kind:?} came");
        let t = match tokio::time::timeout(Duration::from_secs(20), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => t,
            Ok(Some(Ok(_))) => continue,
            other => panic!("the socket closed before {kind:?}: {other:?}"),
        };
        if let Ok(ServerMessage::Event { event }) = serde_json::from_str(&t)
            && event.kind == kind
        {
            return;
        }
        if std::env::var_os("TUOHY_TEST_LOGS").is_some() && !t.contains("\"sample\"") {
            eprintln!(
                "waiting for {kind:?}: {}",
                t.chars().take(300).collect::<String>()
            );
        }
    }
}

/// What the hub holds: each attempt's UUID, how many rows it has, and the SHA-256 of the
/// recording it keeps (read back from the store), for confirmed attempts.
async fn hub_attempts(pg: &Postgres, hub: &Hub) -> Vec<(String, i64, String)> {
    let client = pg.client().await;
    let rows = client
        .query(
            "SELECT uuid::text, count(*) OVER (PARTITION BY uuid), recording_key FROM attempts \
                WHERE recording_confirmed_at IS NOT NULL ORDER BY seq",
            &[],
        )
        .await
        .unwrap();
    let store = object_store(hub);
    let mut out = Vec::new();
    for r in rows {
        let key: String = r.get(2);
        let bytes = read_object(&*store, &key).await;
        out.push((r.get(0), r.get(1), hex(&Sha256::digest(&bytes))));
    }
    out
}

fn object_store(hub: &Hub) -> Arc<dyn object_store::ObjectStore> {
    if hub.s3 {
        // What the hub was given.
        let endpoint = std::env::var("TUOHY_TEST_S3").unwrap();
        let bucket = hub
            .objects_url
            .trim_start_matches("s3://")
            .split('/')
            .next()
            .unwrap();
        let s3 = object_store::aws::AmazonS3Builder::new()
            .with_endpoint(endpoint)
            .with_allow_http(true)
            .with_access_key_id("test")
            .with_secret_access_key("test")
            .with_region("us-east-1")
            .with_bucket_name(bucket)
            .build()
            .unwrap();
        Arc::new(object_store::prefix::PrefixStore::new(s3, "hub"))
    } else {
        let dir = hub.objects_url.trim_start_matches("file://");
        Arc::new(object_store::local::LocalFileSystem::new_with_prefix(dir).unwrap())
    }
}

async fn read_object(store: &dyn object_store::ObjectStore, key: &str) -> Vec<u8> {
    use object_store::ObjectStoreExt as _;
    store
        .get(&object_store::path::Path::from(key))
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap()
        .to_vec()
}

/// Waits until the hub has `n` confirmed attempts, and returns them.
async fn until_hub_has(
    pg: &Postgres,
    hub: &Hub,
    n: usize,
    within: Duration,
) -> Vec<(String, i64, String)> {
    let until = Instant::now() + within;
    loop {
        let held = hub_attempts(pg, hub).await;
        if held.len() >= n || Instant::now() > until {
            return held;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Every attempt of `station` is on the hub once, with the station's SHA-256.
fn assert_all_once(station: &[(String, String)], hub: &[(String, i64, String)]) {
    assert_eq!(
        hub.len(),
        station.len(),
        "the hub holds every attempt: {hub:?} vs {station:?}"
    );
    for (uuid, sha) in station {
        let on_hub: Vec<_> = hub.iter().filter(|(u, _, _)| u == uuid).collect();
        assert_eq!(on_hub.len(), 1, "attempt {uuid} is on the hub once");
        assert_eq!(on_hub[0].1, 1, "attempt {uuid} has one row");
        assert_eq!(
            &on_hub[0].2, sha,
            "attempt {uuid}'s recording is the station's"
        );
    }
}

/// An HTTP client; reqwest's rustls takes the process's provider (ring's, as the station's and
/// the hub's do), installed first.
fn http() -> reqwest::Client {
    #[allow(deprecated)]
    let _already = rustls::crypto::ring::default_provider()
        .install_default()
        .is_err();
    reqwest::Client::new()
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

fn stations_send_their_attempts(objects: Objects) {
    let pg = Postgres::start();
    let hub = Hub::start(&pg, &objects, free_port());
    let token = enrol(&pg, "St Elsewhere", "sim-1");
    let station = Station::start(&hub.url(), &token);
    rt().block_on(async {
        station.record("ana", 1500).await;
        station.record("ben", 800).await;
        let started = Instant::now();
        let held = until_hub_has(&pg, &hub, 2, Duration::from_secs(30)).await;
        assert_all_once(&station.attempts(), &held);
        // The sync lag with the hub reachable: well under the issue's 5 s.
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{:?}",
            started.elapsed()
        );
        // Both are on the site's board and on the board across sites.
        let client = pg.client().await;
        // Each with the patient the station showed and the options it ran with.
        let sent: Vec<(f64, Option<String>)> = client
            .query(
                "SELECT (metadata->'patient'->'patient'->>'weight_kg')::float8, \
                    metadata->'options'->>'gauge' FROM attempts ORDER BY seq",
                &[],
            )
            .await
            .unwrap()
            .iter()
            .map(|r| (r.get(0), r.get(1)))
            .collect();
        assert_eq!(sent.len(), 2);
        for (weight_kg, gauge) in sent {
            assert_eq!(weight_kg, 70.0);
            assert!(gauge.is_some_and(|g| !g.is_empty()));
        }
        for site in ["site_id = 0", "site_id <> 0"] {
            let n: i64 = client
                .query_one(
                    &format!(
                        "SELECT count(*) FROM best_scores WHERE period = 'all' AND cohort = '*' \
                            AND {site}"
                    ),
                    &[],
                )
                .await
                .unwrap()
                .get(0);
            assert_eq!(n, 2, "{site}");
        }
        // The board a station reads: both trainees, by their names at the site; across sites,
        // by a pseudonym once the site asks for one.
        let board = |site: &'static str| {
            let (url, token) = (hub.url(), token.clone());
            async move {
                let r = http()
                    .get(format!(
                        "{url}/api/hub/v1/boards?mode=needle_insertion&level=guided&site={site}"
                    ))
                    .bearer_auth(token)
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status().as_u16(), 200);
                r.json::<tuohy_protocol::hub::HubBoard>().await.unwrap()
            }
        };
        let mut names: Vec<String> = board("St%20Elsewhere")
            .await
            .rows
            .into_iter()
            .map(|r| r.trainee)
            .collect();
        names.sort();
        assert_eq!(names, ["ana", "ben"]);
        client
            .execute("UPDATE sites SET pseudonymous = TRUE", &[])
            .await
            .unwrap();
        // The hub's cached answer lasts a second.
        tokio::time::sleep(Duration::from_millis(1100)).await;
        let across = board("*").await;
        assert_eq!(across.rows.len(), 2);
        assert!(
            across
                .rows
                .iter()
                .all(|r| r.trainee.starts_with("trainee-")),
            "{across:?}"
        );
        assert!(across.rows[0].score >= across.rows[1].score);
        // The station's health says so too.
        let health = station.health().await;
        assert_eq!(health["hub"]["url"], hub.url());
        assert_eq!(
            (&health["hub"]["sent"], &health["hub"]["waiting"]),
            (&serde_json::json!(2), &serde_json::json!(0)),
            "{health}"
        );
        // The station's outbox says done for both.
        let db = rusqlite::Connection::open(station.data.0.join("tuohy.db")).unwrap();
        let done: i64 = db
            .query_row(
                "SELECT count(*) FROM hub_outbox WHERE done_at_s IS NOT NULL",
                [],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(done, 2);
    });
}

#[test]
fn a_station_sends_its_attempts_to_the_hub_with_their_recordings_in_a_folder() {
    stations_send_their_attempts(Objects::Folder(Folder::new("objects")));
}

#[test]
#[ignore = "needs an S3 API in $TUOHY_TEST_S3: scripts/test starts moto's and runs it"]
fn a_station_sends_its_attempts_to_the_hub_with_their_recordings_in_s3() {
    let endpoint = std::env::var("TUOHY_TEST_S3").expect("$TUOHY_TEST_S3: an S3 API's URL");
    let bucket = format!("tuohy-test-{}", std::process::id());
    // S3's CreateBucket: a PUT of its name (moto takes it unsigned).
    let made = rt().block_on(async {
        http()
            .put(format!("{endpoint}/{bucket}"))
            .send()
            .await
            .unwrap()
            .status()
    });
    assert!(made.is_success(), "the S3 API made bucket {bucket}: {made}");
    stations_send_their_attempts(Objects::S3 { bucket });
}

#[test]
fn the_hub_away_while_a_station_records_and_a_station_killed_lose_nothing() {
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let port = free_port();
    let mut hub = Hub::start(&pg, &objects, port);
    let token = enrol(&pg, "St Elsewhere", "sim-2");
    hub.proc.kill_9();
    let mut station = Station::start(&hub.url(), &token);
    rt().block_on(async {
        // The hub is away: the station records as ever.
        station.record("ana", 600).await;
        station.record("ana", 600).await;
        // Killed with attempts not sent; started again, it still holds them.
        station.proc.kill_9();
        station.restart();
        station.record("ben", 600).await;
        tokio::time::sleep(Duration::from_secs(3)).await;
        // The station's health tells what waits, and why.
        let health = station.health().await;
        assert_eq!(health["hub"]["waiting"], 3, "{health}");
        assert!(
            health["hub"]["last_error"]
                .as_str()
                .is_some_and(|e| e.contains("unreachable")),
            "{health}"
        );
        hub.restart();
        // Backoff is at most a minute; the station catches up after its next try.
        let held = until_hub_has(&pg, &hub, 3, Duration::from_secs(90)).await;
        assert_all_once(&station.attempts(), &held);
    });
}

/// A station speaking to the hub by hand, to cause what a good station never does.
struct RawStation {
    http: reqwest::Client,
    base: String,
    token: String,
}

impl RawStation {
    async fn put(&self, uuid: &str, upload: &AttemptUpload) -> (u16, String) {
        let r = self
            .http
            .put(format!("{}/api/hub/v1/attempts/{uuid}", self.base))
            .bearer_auth(&self.token)
            .json(upload)
            .send()
            .await
            .unwrap();
        (r.status().as_u16(), r.text().await.unwrap())
    }

    async fn patch(&self, uuid: &str, offset: u64, bytes: &[u8]) -> (u16, String) {
        let r = self
            .http
            .patch(format!(
                "{}/api/hub/v1/attempts/{uuid}/recording",
                self.base
            ))
            .bearer_auth(&self.token)
            .header(UPLOAD_OFFSET, offset)
            .body(bytes.to_vec())
            .send()
            .await
            .unwrap();
        (r.status().as_u16(), r.text().await.unwrap())
    }

    async fn offset(&self, uuid: &str) -> u64 {
        let r = self
            .http
            .head(format!(
                "{}/api/hub/v1/attempts/{uuid}/recording",
                self.base
            ))
            .bearer_auth(&self.token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        r.headers()[UPLOAD_OFFSET]
            .to_str()
            .unwrap()
            .parse()
            .unwrap()
    }
}

fn upload_of(bytes: &[u8], sent_at_s: f64) -> AttemptUpload {
    AttemptUpload {
        trainee: "cara".into(),
        cohort: "Year 1".into(),
        mode: "needle_insertion".into(),
        level: "guided".into(),
        outcome: "ended".into(),
        attempt_outcome: Some("success".into()),
        score: Some(1500),
        started_at_s: 1.766e9,
        ended_at_s: 1.766e9 + 90.0,
        summary: None,
        patient: None,
        options: None,
        recording_sha256: hex(&Sha256::digest(bytes)),
        recording_size: bytes.len() as u64,
        sent_at_s,
    }
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

#[test]
fn twice_corrupt_skewed_and_killed_mid_upload_the_hub_keeps_each_attempt_once() {
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let mut hub = Hub::start(&pg, &objects, free_port());
    let raw = RawStation {
        http: http(),
        base: hub.url(),
        token: enrol(&pg, "St Elsewhere", "by-hand"),
    };
    let recording: Vec<u8> = (0..300_000u32).map(|i| (i * 7 % 251) as u8).collect();
    rt().block_on(async {
        // No token, a wrong one: 401 with a sentence.
        let stranger = RawStation {
            token: "tuohy-station-nope".into(),
            ..RawStation {
                http: raw.http.clone(),
                base: raw.base.clone(),
                token: String::new(),
            }
        };
        let uuid = uuid::Uuid::now_v7().to_string();
        let (status, body) = stranger.put(&uuid, &upload_of(&recording, now_s())).await;
        assert_eq!(status, 401, "{body}");
        let e: HubError = serde_json::from_str(&body).unwrap();
        assert_eq!(e.code, "unauthorized");

        // A station clock an hour behind: taken, both times kept, the skew logged.
        let upload = upload_of(&recording, now_s() - 3600.0);
        let (status, body) = raw.put(&uuid, &upload).await;
        assert_eq!(status, 201, "{body}");
        let receipt: AttemptReceipt = serde_json::from_str(&body).unwrap();
        assert_eq!(receipt.recording_offset, 0);
        assert!(
            (receipt.received_at_s - now_s()).abs() < 30.0,
            "the hub's own receipt time"
        );
        let client = pg.client().await;
        let skew: f64 = client
            .query_one(
                "SELECT clock_skew_s FROM attempts WHERE uuid = $1::text::uuid",
                &[&uuid],
            )
            .await
            .unwrap()
            .get(0);
        assert!((skew - 3600.0).abs() < 30.0, "{skew}");

        // The same attempt again (sent later): 200; other content: 409.
        let (status, _) = raw.put(&uuid, &upload_of(&recording, now_s())).await;
        assert_eq!(status, 200);
        let mut other = upload_of(&recording, now_s());
        other.score = Some(9999);
        let (status, body) = raw.put(&uuid, &other).await;
        assert_eq!(status, 409, "{body}");
        // Sent again by the station once upgraded, with the patient and options it now sends:
        // the same attempt (200), whose fuller metadata the hub keeps; with other content still
        // a conflict.
        let mut fuller = upload_of(&recording, now_s());
        fuller.patient = Some(serde_json::json!({ "patient": { "weight_kg": 70.0 } }));
        fuller.options = Some(serde_json::json!({ "gauge": "18G" }));
        let (status, body) = raw.put(&uuid, &fuller).await;
        assert_eq!(status, 200, "{body}");
        let gauge: Option<String> = client
            .query_one(
                "SELECT metadata->'options'->>'gauge' FROM attempts WHERE uuid = $1::text::uuid",
                &[&uuid],
            )
            .await
            .unwrap()
            .get(0);
        assert_eq!(gauge.as_deref(), Some("18G"));
        assert_eq!(raw.put(&uuid, &fuller).await.0, 200);
        let mut fuller_other = fuller.clone();
        fuller_other.score = Some(9999);
        assert_eq!(raw.put(&uuid, &fuller_other).await.0, 409);

        // A corrupt upload: the hash does not match, the hub drops it and says so.
        let mut corrupt = recording.clone();
        corrupt[123_456] ^= 0x40;
        let (status, _) = raw.patch(&uuid, 0, &corrupt[..100_000]).await;
        assert_eq!(status, 204);
        let (status, body) = raw.patch(&uuid, 100_000, &corrupt[100_000..]).await;
        assert_eq!(status, 422, "{body}");
        let e: HubError = serde_json::from_str(&body).unwrap();
        assert_eq!(e.code, "hash_mismatch");
        assert_eq!(raw.offset(&uuid).await, 0, "sent again from byte 0");

        // Killed mid-upload: the pieces it holds survive; the upload resumes where it stopped.
        let (status, _) = raw.patch(&uuid, 0, &recording[..120_000]).await;
        assert_eq!(status, 204);
        let (status, body) = raw.patch(&uuid, 0, &recording[..1000]).await;
        assert_eq!(
            status, 409,
            "a piece that does not start at the hub's offset: {body}"
        );
        hub.proc.kill_9();
        hub.restart();
        assert_eq!(raw.offset(&uuid).await, 120_000);
        let (status, body) = raw.patch(&uuid, 120_000, &recording[120_000..]).await;
        assert_eq!(status, 200, "{body}");
        let receipt: AttemptReceipt = serde_json::from_str(&body).unwrap();
        assert!(receipt.recording_confirmed);
        // Delivered once more after all that: 200, and nothing changes.
        let (status, _) = raw.put(&uuid, &fuller).await;
        assert_eq!(status, 200);
        let held = hub_attempts(&pg, &hub).await;
        assert_eq!(
            held,
            vec![(uuid.clone(), 1, hex(&Sha256::digest(&recording)))]
        );
        // No piece is left behind.
        let left: i64 = client
            .query_one("SELECT count(*) FROM upload_parts", &[])
            .await
            .unwrap()
            .get(0);
        assert_eq!(left, 0);
        // Healthy, without a token; with its database gone, unhealthy and saying so (and still
        // answering).
        let health = |base: String| async move {
            let r = http()
                .get(format!("{base}/api/hub/v1/health"))
                .send()
                .await
                .unwrap();
            (
                r.status().as_u16(),
                r.json::<serde_json::Value>().await.unwrap(),
            )
        };
        let ok = serde_json::json!("ok");
        let (status, body) = health(hub.url()).await;
        assert_eq!(
            (status, &body["database"], &body["store"]),
            (200, &ok, &ok),
            "{body}"
        );
        drop(client);
        pg.stop();
        let (status, body) = health(hub.url()).await;
        assert_eq!((status, &body["store"]), (503, &ok), "{body}");
        assert!(
            body["database"]
                .as_str()
                .unwrap()
                .contains("the hub's database"),
            "{body}"
        );
    });
}

#[test]
fn the_hub_command_refuses_what_it_cannot_run_with_a_sentence() {
    let run = |args: &[&str]| {
        let out = Command::new(TUOHY)
            .args(args)
            .env_remove("TUOHY_HUB_DATABASE")
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["hub", "--plain"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("the hub needs its database"), "{err}");
    let (code, err) = run(&["hub", "--database", "postgres://x@127.0.0.1:1/x"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--tls-cert and --tls-key, or --plain"),
        "{err}"
    );
    let (code, err) = run(&[
        "hub",
        "--plain",
        "--database",
        "postgres://x@127.0.0.1:1/x",
        "--store",
        "ftp://x",
    ]);
    assert_eq!(
        code,
        Some(1),
        "a database that cannot be reached comes first: {err}"
    );
    assert!(err.starts_with("tuohy: "), "{err}");
    let (code, err) = run(&[
        "hub",
        "enrol",
        "--database",
        "not a url",
        "--site",
        "S",
        "--station",
        "N",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("the database URL"), "{err}");
}

#[test]
fn retention_and_erasure_delete_rows_and_recordings_rebuild_boards_and_are_audited() {
    let pg = Postgres::start();
    let objects = Folder::new("objects");
    let store = format!("file://{}", objects.0.display());
    let mut hub = Hub {
        port: free_port(),
        proc: Proc(Command::new("true").spawn().unwrap()),
        database: pg.url.clone(),
        objects_url: store.clone(),
        s3: false,
    };
    hub.restart();
    let raw = RawStation {
        http: http(),
        base: hub.url(),
        token: enrol(&pg, "Old Town", "by-hand"),
    };
    let cli = |args: &[&str]| {
        let mut all = vec!["hub"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--database", &pg.url]);
        let out = Command::new(TUOHY).args(&all).output().unwrap();
        assert!(
            out.status.success(),
            "{all:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    rt().block_on(async {
        let day = 86_400.0;
        let mut sent = Vec::new();
        for (trainee, score, age_days) in
            [("cara", 1800, 40.0), ("cara", 900, 0.0), ("dan", 1200, 0.0)]
        {
            let bytes: Vec<u8> = format!("{trainee}{score}").repeat(500).into_bytes();
            let mut upload = upload_of(&bytes, now_s());
            upload.trainee = trainee.into();
            upload.score = Some(score);
            upload.started_at_s = now_s() - age_days * day - 90.0;
            upload.ended_at_s = now_s() - age_days * day;
            let uuid = uuid::Uuid::now_v7().to_string();
            assert_eq!(raw.put(&uuid, &upload).await.0, 201);
            assert_eq!(raw.patch(&uuid, 0, &bytes).await.0, 200);
            sent.push(uuid);
        }
        let client = pg.client().await;
        let best = |trainee: &'static str| {
            let client = &client;
            async move {
                client
                    .query_opt(
                        "SELECT b.score FROM best_scores b JOIN trainee_aliases a \
                            ON a.trainee_id = b.trainee_id WHERE a.name = $1 \
                            AND b.period = 'all' AND b.cohort = '*' AND b.site_id = 0",
                        &[&trainee],
                    )
                    .await
                    .unwrap()
                    .map(|r| r.get::<_, i64>(0))
            }
        };
        assert_eq!(best("cara").await, Some(1800));
        let key_of = |uuid: String| {
            let client = &client;
            async move {
                client
                    .query_one(
                        "SELECT recording_key FROM attempts WHERE uuid = $1::text::uuid",
                        &[&uuid],
                    )
                    .await
                    .unwrap()
                    .get::<_, String>(0)
            }
        };
        let old_key = key_of(sent[0].clone()).await;
        let newer_key = key_of(sent[1].clone()).await;
        assert!(objects.0.join(&old_key).is_file());

        // Retention at 30 days: the 40-day-old attempt goes, rows and recording; cara's best
        // falls back to her remaining attempt.
        cli(&["site", "--site", "Old Town", "--retention-days", "30"]);
        let said = cli(&["sweep", "--store", &store]);
        assert_eq!(said.trim(), "retention deleted 1 attempts and 1 recordings");
        assert!(!objects.0.join(&old_key).exists());
        assert!(objects.0.join(&newer_key).is_file());
        assert_eq!(best("cara").await, Some(900));
        let left: i64 = client
            .query_one("SELECT count(*) FROM attempts", &[])
            .await
            .unwrap()
            .get(0);
        assert_eq!(left, 2);

        // Erasure: cara is gone from the hub, names and all; dan stays.
        let said = cli(&[
            "erase",
            "--site",
            "Old Town",
            "--trainee",
            "cara",
            "--store",
            &store,
        ]);
        assert!(said.contains("1 attempts, 1 recordings"), "{said}");
        assert!(!objects.0.join(&newer_key).exists());
        assert_eq!(best("cara").await, None);
        assert_eq!(best("dan").await, Some(1200));
        let aliases: Vec<String> = client
            .query("SELECT name FROM trainee_aliases ORDER BY name", &[])
            .await
            .unwrap()
            .iter()
            .map(|r| r.get(0))
            .collect();
        assert_eq!(aliases, ["dan"]);

        // Audited, without the erased name; and the audit log cannot be changed.
        let audit: Vec<(String, String, String)> = client
            .query(
                "SELECT action, target, detail::text FROM audit_events ORDER BY id",
                &[],
            )
            .await
            .unwrap()
            .iter()
            .map(|r| (r.get(0), r.get(1), r.get(2)))
            .collect();
        let actions: Vec<&str> = audit.iter().map(|(a, _, _)| a.as_str()).collect();
        assert_eq!(
            actions,
            [
                "station.enrol",
                "site.settings",
                "retention.delete",
                "trainee.erase"
            ]
        );
        assert!(
            audit
                .iter()
                .all(|(_, t, d)| !t.contains("cara") && !d.contains("cara")),
            "{audit:?}"
        );
        assert!(audit[2].2.contains("\"attempts\": 1"), "{audit:?}");
        let refused = client
            .execute("DELETE FROM audit_events", &[])
            .await
            .unwrap_err();
        let message = refused.as_db_error().map(|e| e.message().to_owned());
        assert_eq!(message.as_deref(), Some("audit_events is append-only"));
    });
}

/// A TCP proxy between a station and its hub that harms what the station sends. It finds the
/// bodies of the station's `PATCH` requests (a recording's pieces) in the stream and can flip one
/// bit of the first (`corrupt`), or stop passing the station's bytes once `hold_after` bytes of
/// pieces have passed, until `release` cuts every connection it holds.
struct Meddler {
    port: u16,
    corrupt: Arc<AtomicBool>,
    corrupted: Arc<AtomicBool>,
    hold_after: Arc<AtomicU64>,
    released: Arc<tokio::sync::Notify>,
}

impl Meddler {
    async fn start(hub_port: u16) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let m = Self {
            port: listener.local_addr().unwrap().port(),
            corrupt: Arc::default(),
            corrupted: Arc::default(),
            hold_after: Arc::new(AtomicU64::new(u64::MAX)),
            released: Arc::default(),
        };
        let passed = Arc::new(AtomicU64::new(0));
        let (corrupt, corrupted, hold_after, released) = (
            Arc::clone(&m.corrupt),
            Arc::clone(&m.corrupted),
            Arc::clone(&m.hold_after),
            Arc::clone(&m.released),
        );
        tokio::spawn(async move {
            while let Ok((station, _)) = listener.accept().await {
                let Ok(hub) = tokio::net::TcpStream::connect(("127.0.0.1", hub_port)).await else {
                    continue;
                };
                let (corrupt, corrupted, hold_after, released, passed) = (
                    Arc::clone(&corrupt),
                    Arc::clone(&corrupted),
                    Arc::clone(&hold_after),
                    Arc::clone(&released),
                    Arc::clone(&passed),
                );
                tokio::spawn(async move {
                    let (mut from_station, mut to_station) = station.into_split();
                    let (mut from_hub, mut to_hub) = hub.into_split();
                    let back = tokio::spawn(async move {
                        let _ = tokio::io::copy(&mut from_hub, &mut to_station).await;
                    });
                    let forth = async {
                        use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
                        let mut head: Vec<u8> = Vec::new();
                        let (mut body_left, mut is_piece, mut body_at) = (0usize, false, 0usize);
                        let mut buf = vec![0u8; 16 * 1024];
                        loop {
                            let n = from_station.read(&mut buf).await.ok().filter(|&n| n > 0)?;
                            let mut out = Vec::with_capacity(n);
                            for &byte in &buf[..n] {
                                if body_left == 0 {
                                    head.push(byte);
                                    out.push(byte);
                                    if head.ends_with(b"\r\n\r\n") {
                                        let text = String::from_utf8_lossy(&head).to_lowercase();
                                        is_piece = text.starts_with("patch ");
                                        body_left = text
                                            .lines()
                                            .find_map(|l| l.strip_prefix("content-length:"))
                                            .and_then(|v| v.trim().parse().ok())
                                            .unwrap_or(0);
                                        body_at = 0;
                                        head.clear();
                                    }
                                    continue;
                                }
                                let mut b = byte;
                                if is_piece {
                                    if body_at == 1000 && corrupt.swap(false, Ordering::SeqCst) {
                                        b ^= 0x10;
                                        corrupted.store(true, Ordering::SeqCst);
                                    }
                                    let total = passed.fetch_add(1, Ordering::SeqCst) + 1;
                                    if total > hold_after.load(Ordering::SeqCst) {
                                        to_hub.write_all(&out).await.ok()?;
                                        // Hold: nothing more passes; the release cuts it.
                                        released.notified().await;
                                        return None;
                                    }
                                }
                                body_at += 1;
                                body_left -= 1;
                                out.push(b);
                            }
                            to_hub.write_all(&out).await.ok()?;
                        }
                    };
                    let _: Option<()> = forth.await;
                    back.abort();
                });
            }
        });
        m
    }

    fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// Cuts every connection held, and holds no more.
    fn release(&self) {
        self.hold_after.store(u64::MAX, Ordering::SeqCst);
        self.released.notify_waiters();
    }
}

/// How many bytes of attempt `uuid`'s recording the hub holds, and whether it is confirmed.
async fn held_on_hub(pg: &Postgres, uuid: &str) -> Option<(i64, bool)> {
    pg.client()
        .await
        .query_opt(
            "SELECT COALESCE((SELECT sum(size) FROM upload_parts p WHERE p.uuid = a.uuid), 0)::int8, \
                recording_confirmed_at IS NOT NULL FROM attempts a WHERE uuid = $1::text::uuid",
            &[&uuid],
        )
        .await
        .unwrap()
        .map(|r| (r.get(0), r.get(1)))
}

#[test]
fn a_piece_corrupted_in_transit_is_refused_and_the_station_sends_the_recording_again() {
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let hub = Hub::start(&pg, &objects, free_port());
    let token = enrol(&pg, "St Elsewhere", "sim-noisy-line");
    let rt = rt();
    let meddler = rt.block_on(Meddler::start(hub.port));
    meddler.corrupt.store(true, Ordering::SeqCst);
    let station = Station::start(&meddler.url(), &token);
    rt.block_on(async {
        station.record("ana", 3000).await;
        let held = until_hub_has(&pg, &hub, 1, Duration::from_secs(30)).await;
        assert!(
            meddler.corrupted.load(Ordering::SeqCst),
            "a piece was corrupted on the way"
        );
        assert_all_once(&station.attempts(), &held);
        // Refused once as corrupt, then sent again whole: two tries.
        let db = rusqlite::Connection::open(station.data.0.join("tuohy.db")).unwrap();
        let (tries, error): (i64, Option<String>) = db
            .query_row("SELECT tries, last_error FROM hub_outbox", [], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .unwrap();
        assert_eq!((tries, error), (2, None));
    });
}

#[test]
fn a_station_killed_in_the_middle_of_an_upload_resumes_where_the_hub_stopped() {
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let hub = Hub::start(&pg, &objects, free_port());
    let token = enrol(&pg, "St Elsewhere", "sim-unplugged");
    let rt = rt();
    let meddler = rt.block_on(Meddler::start(hub.port));
    // A piece and a half of 64 KiB, then the line goes quiet.
    meddler.hold_after.store(100_000, Ordering::SeqCst);
    let mut station = Station::start(&meddler.url(), &token);
    rt.block_on(async {
        station.record("ana", 3000).await;
        let (uuid, _) = station.attempts().pop().unwrap();
        let until = Instant::now() + Duration::from_secs(30);
        let held = loop {
            if let Some((held, false)) = held_on_hub(&pg, &uuid).await
                && held > 0
            {
                break held;
            }
            assert!(Instant::now() < until, "the upload began");
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        let size = std::fs::metadata(
            std::fs::read_dir(station.data.0.join("recordings"))
                .unwrap()
                .map(|e| e.unwrap().path())
                .find(|p| p.extension().is_some_and(|x| x == "mcap"))
                .unwrap(),
        )
        .unwrap()
        .len();
        assert!(
            held < i64::try_from(size).unwrap(),
            "mid-upload: {held} of {size} bytes"
        );
        station.proc.kill_9();
        meddler.release();
        station.restart();
        let on_hub = until_hub_has(&pg, &hub, 1, Duration::from_secs(60)).await;
        assert_all_once(&station.attempts(), &on_hub);
    });
}

/// `tuohy hub ARGS --database URL`, with `stdin` on its standard input: its exit code, stdout
/// and stderr.
fn hub_cli(pg: &Postgres, args: &[&str], stdin: &str) -> (Option<i32>, String, String) {
    use std::io::Write as _;
    let mut child = Command::new(TUOHY)
        .arg("hub")
        .args(args)
        .args(["--database", &pg.url])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// Three attempts with their recordings, 100 s apart: cara's (Year 1, with `cara_summary`) and
/// dan's (Year 2) at St Elsewhere, then eve's (Year 1) at Old Town. Each trainee's recording.
async fn three_attempts(
    elsewhere: &RawStation,
    old_town: &RawStation,
    cara_summary: Option<&serde_json::Value>,
) -> std::collections::HashMap<&'static str, Vec<u8>> {
    let mut recordings = std::collections::HashMap::new();
    for (n, (station, trainee, cohort)) in [
        (elsewhere, "cara", "Year 1"),
        (elsewhere, "dan", "Year 2"),
        (old_town, "eve", "Year 1"),
    ]
    .into_iter()
    .enumerate()
    {
        let bytes: Vec<u8> = format!("{trainee} {cohort} ").repeat(4000).into_bytes();
        let mut upload = upload_of(&bytes, now_s());
        upload.trainee = trainee.into();
        upload.cohort = cohort.into();
        upload.started_at_s = 1.766e9 + 100.0 * n as f64;
        upload.ended_at_s = upload.started_at_s + 90.0;
        upload.summary = (trainee == "cara").then(|| cara_summary.cloned()).flatten();
        let uuid = uuid::Uuid::now_v7().to_string();
        assert_eq!(station.put(&uuid, &upload).await.0, 201);
        assert_eq!(station.patch(&uuid, 0, &bytes).await.0, 200);
        recordings.insert(trainee, bytes);
    }
    recordings
}

/// Two sites' stations speaking the hub's protocol themselves: St Elsewhere's sim-1 and Old
/// Town's sim-2, enrolled.
fn two_sites(pg: &Postgres, hub: &Hub) -> (RawStation, RawStation) {
    let station = |site: &str, name: &str| RawStation {
        http: http(),
        base: hub.url(),
        token: enrol(pg, site, name),
    };
    (
        station("St Elsewhere", "sim-1"),
        station("Old Town", "sim-2"),
    )
}

/// Instructors added by the command line, each with the password "NAME's long password" and
/// one grant: their name, then `tuohy hub grant`'s arguments after `--instructor NAME`.
fn instructors(pg: &Postgres, grants: &[&[&str]]) {
    for grant in grants {
        let (name, what) = grant.split_first().unwrap();
        let (code, _, err) = hub_cli(
            pg,
            &["instructor", "--name", name],
            &format!("{name}'s long password\n"),
        );
        assert_eq!(code, Some(0), "{err}");
        let (code, _, err) = hub_cli(pg, &[&["grant", "--instructor", name], what].concat(), "");
        assert_eq!(code, Some(0), "{err}");
    }
}

/// An instructor on the hub, speaking to its review routes with their token.
struct Reviewer {
    http: reqwest::Client,
    base: String,
    token: String,
}

impl Reviewer {
    async fn get(&self, path: &str) -> (u16, serde_json::Value) {
        let r = self
            .http
            .get(format!("{}{path}", self.base))
            .bearer_auth(&self.token)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(serde_json::Value::Null))
    }

    /// The trainees of the sessions listed, in the list's order.
    async fn trainees(&self) -> Vec<String> {
        let (status, list) = self.get("/api/sessions").await;
        assert_eq!(status, 200, "{list}");
        list.as_array()
            .unwrap()
            .iter()
            .map(|s| s["trainee"].as_str().unwrap().to_owned())
            .collect()
    }
}

async fn sign_in(base: &str, name: &str, password: &str) -> reqwest::Response {
    http()
        .post(format!("{base}/api/auth/sign-in"))
        .json(&serde_json::json!({ "name": name, "password": password }))
        .send()
        .await
        .unwrap()
}

#[test]
fn instructors_review_the_attempts_of_their_grants_across_stations_and_every_look_is_audited() {
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let hub = Hub::start(&pg, &objects, free_port());
    let (elsewhere, old_town) = two_sites(&pg, &hub);
    let summary = serde_json::json!({
        "score": 1500,
        "completed": [{ "id": "skin", "name": "Skin puncture", "step": "needle_insertion", "points": 100, "t_s": 3.0, "reason": null }],
        "failed": [{ "id": "slow", "name": "Steady advance", "step": "needle_insertion", "points": 50, "t_s": 9.0, "reason": "advanced too fast" }],
        "missed": [],
    });
    let recordings = rt().block_on(three_attempts(&elsewhere, &old_town, Some(&summary)));

    // Instructors, from the command line: a short password and an unknown site are refused
    // with a sentence; ines sees Year 1 at every site, olga all of Old Town.
    let (code, _, err) = hub_cli(&pg, &["instructor", "--name", "ines"], "short\n");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("at least 10 characters"), "{err}");
    for name in ["ines", "olga"] {
        let (code, out, err) = hub_cli(
            &pg,
            &["instructor", "--name", name],
            &format!("{name}'s long password\n"),
        );
        assert_eq!(code, Some(0), "{err}");
        assert!(out.contains("tuohy hub grant"), "{out}");
    }
    let (code, _, err) = hub_cli(&pg, &["instructor", "--name", "ines"], "another password\n");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("exists already"), "{err}");
    let (code, _, err) = hub_cli(
        &pg,
        &["grant", "--instructor", "olga", "--site", "Nowhere"],
        "",
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no site \"Nowhere\""), "{err}");
    let (code, out, err) = hub_cli(
        &pg,
        &["grant", "--instructor", "ines", "--cohort", "Year 1"],
        "",
    );
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        out.trim(),
        "granted \"ines\" cohort \"Year 1\" at every site"
    );
    let olga_admin = || {
        hub_cli(
            &pg,
            &[
                "grant",
                "--instructor",
                "olga",
                "--site",
                "Old Town",
                "--role",
                "admin",
            ],
            "",
        )
    };
    let (code, _, err) = olga_admin();
    assert_eq!(code, Some(0), "{err}");

    rt().block_on(async {
        let base = hub.url();
        // Nobody signed in: 401 with the station's error body.
        let r = http()
            .get(format!("{base}/api/sessions"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 401);
        let e: serde_json::Value = r.json().await.unwrap();
        assert_eq!(e["code"], "unauthenticated", "{e}");
        // A wrong password: 401, bad_credentials.
        let r = sign_in(&base, "ines", "not her password").await;
        assert_eq!(r.status().as_u16(), 401);
        let e: serde_json::Value = r.json().await.unwrap();
        assert_eq!(e["code"], "bad_credentials", "{e}");

        let r = sign_in(&base, "ines", "ines's long password").await;
        assert_eq!(r.status().as_u16(), 200);
        let cookie = r.headers()["set-cookie"].to_str().unwrap().to_owned();
        assert!(
            cookie.starts_with("tuohy_session=") && cookie.contains("HttpOnly"),
            "{cookie}"
        );
        let signed: serde_json::Value = r.json().await.unwrap();
        assert_eq!(
            signed["instructor"]["cohorts"],
            serde_json::json!(["Year 1"])
        );
        let ines = Reviewer {
            http: http(),
            base: base.clone(),
            token: signed["token"].as_str().unwrap().to_owned(),
        };
        let (status, me) = ines.get("/api/auth/me").await;
        assert_eq!(
            (status, &me["kind"], &me["instructor"]["name"]),
            (200, &"instructor".into(), &"ines".into())
        );

        // Year 1 across both sites, newest start first; dan (Year 2) is not hers.
        assert_eq!(ines.trainees().await, ["eve", "cara"]);
        let (_, cohorts) = ines.get("/api/cohorts").await;
        assert_eq!(cohorts, serde_json::json!(["Year 1"]));
        let (_, list) = ines
            .get("/api/sessions?mode=needle_insertion&outcome=success&limit=1")
            .await;
        let list = list.as_array().unwrap().clone();
        assert_eq!(list.len(), 1);
        assert_eq!(
            (
                &list[0]["trainee"],
                &list[0]["difficulty"],
                &list[0]["score"]
            ),
            (&"eve".into(), &"guided".into(), &1500.into())
        );
        let eve_id = list[0]["id"].as_i64().unwrap();
        let (_, older) = ines.get(&format!("/api/sessions?before={eve_id}")).await;
        assert_eq!(older.as_array().unwrap().len(), 1, "{older}");
        assert_eq!(older[0]["trainee"], "cara");
        let cara_id = older[0]["id"].as_i64().unwrap();
        // The station's outcomes, running among them: the hub holds no running attempt.
        let (status, running) = ines.get("/api/sessions?outcome=running").await;
        assert_eq!((status, running), (200, serde_json::json!([])));
        for bad in [
            "/api/sessions?outcome=bogus",
            "/api/sessions?limit=0",
            "/api/sessions?limit=ten",
        ] {
            let (status, e) = ines.get(bad).await;
            assert_eq!(status, 422, "{bad}: {e}");
            assert!(e["error"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
        }

        // cara's attempt: its challenges from the station's summary, and its recording as sent.
        let (status, detail) = ines.get(&format!("/api/sessions/{cara_id}")).await;
        assert_eq!(status, 200, "{detail}");
        assert_eq!(detail["session"]["trainee"], "cara");
        assert_eq!(detail["difficulty"], "guided");
        let challenges: Vec<(String, String)> = detail["challenges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["challenge"].as_str().unwrap().to_owned(),
                    c["status"].as_str().unwrap().to_owned(),
                )
            })
            .collect();
        assert_eq!(
            challenges,
            [
                ("skin".into(), "completed".into()),
                ("slow".into(), "failed".into())
            ]
        );
        assert_eq!(detail["challenges"][1]["detail"], "advanced too fast");
        let r = ines
            .http
            .get(format!("{base}/api/sessions/{cara_id}/recording"))
            .bearer_auth(&ines.token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        let sha = r.headers()["recording-sha256"].to_str().unwrap().to_owned();
        let bytes = r.bytes().await.unwrap();
        assert_eq!(bytes.as_ref(), recordings["cara"].as_slice());
        assert_eq!(sha, hex(&Sha256::digest(&bytes)));
        // As the player reads it: by ranges, 206 with the whole size; a range past the end is
        // 416. Four requests, one reading in the audit log.
        let whole = &recordings["cara"];
        let ranged = |range: String| {
            let r = ines
                .http
                .get(format!("{base}/api/sessions/{cara_id}/recording"))
                .bearer_auth(&ines.token)
                .header("range", range)
                .send();
            async move {
                let r = r.await.unwrap();
                let status = r.status().as_u16();
                let content_range = r
                    .headers()
                    .get("content-range")
                    .map(|v| v.to_str().unwrap().to_owned());
                (status, content_range, r.bytes().await.unwrap())
            }
        };
        let n = whole.len();
        let (status, content_range, head) = ranged("bytes=0-99".into()).await;
        assert_eq!(
            (status, content_range.as_deref()),
            (206, Some(format!("bytes 0-99/{n}").as_str()))
        );
        assert_eq!(head.as_ref(), &whole[..100]);
        let (status, content_range, tail) = ranged("bytes=-50".into()).await;
        assert_eq!(
            (status, content_range),
            (206, Some(format!("bytes {}-{}/{n}", n - 50, n - 1)))
        );
        assert_eq!(tail.as_ref(), &whole[n - 50..]);
        let (status, content_range, _) = ranged(format!("bytes={n}-")).await;
        assert_eq!((status, content_range), (416, Some(format!("bytes */{n}"))));

        // dan's attempt is not within her grants: 404, as a session that does not exist.
        let client = pg.client().await;
        let dan_id: i64 = client
            .query_one(
                "SELECT seq FROM attempts WHERE metadata->>'trainee' = 'dan'",
                &[],
            )
            .await
            .unwrap()
            .get(0);
        // Nor does paging from it say when it started.
        let (status, paged) = ines.get(&format!("/api/sessions?before={dan_id}")).await;
        assert_eq!((status, paged), (200, serde_json::json!([])));
        for path in [
            format!("/api/sessions/{dan_id}"),
            format!("/api/sessions/{dan_id}/recording"),
            "/api/sessions/999999".into(),
            "/api/sessions/x".into(),
        ] {
            let (status, e) = ines.get(&path).await;
            assert_eq!(
                (status, &e["code"]),
                (404, &"not_found".into()),
                "{path}: {e}"
            );
        }

        // olga (all of Old Town) sees eve only.
        let r = sign_in(&base, "olga", "olga's long password").await;
        let signed: serde_json::Value = r.json().await.unwrap();
        let olga = Reviewer {
            http: http(),
            base: base.clone(),
            token: signed["token"].as_str().unwrap().to_owned(),
        };
        assert_eq!(olga.trainees().await, ["eve"]);

        // Every look is audited, by whom; the grants too.
        let audit: Vec<(String, String, String)> = client
            .query(
                "SELECT actor, action, target FROM audit_events \
                    WHERE action LIKE 'instructor.%' OR action LIKE 'attempt%' ORDER BY id",
                &[],
            )
            .await
            .unwrap()
            .iter()
            .map(|r| (r.get(0), r.get(1), r.get(2)))
            .collect();
        let cara_uuid: String = client
            .query_one(
                "SELECT uuid::text FROM attempts WHERE seq = $1",
                &[&cara_id],
            )
            .await
            .unwrap()
            .get(0);
        let by_ines: Vec<(&str, &str)> = audit
            .iter()
            .filter(|(actor, _, _)| actor == "instructor:ines")
            .map(|(_, a, t)| (a.as_str(), t.as_str()))
            .collect();
        let cara_target = format!("attempt:{cara_uuid}");
        assert_eq!(
            by_ines,
            [
                ("attempts.list", "attempts"),
                ("attempts.list", "attempts"),
                ("attempts.list", "attempts"),
                ("attempts.list", "attempts"),
                ("attempt.view", cara_target.as_str()),
                ("attempt.recording", cara_target.as_str()),
                ("attempts.list", "attempts"),
            ]
        );
        let changes: Vec<&str> = audit
            .iter()
            .filter(|(actor, _, _)| actor.starts_with("cli:"))
            .map(|(_, a, _)| a.as_str())
            .collect();
        assert_eq!(
            changes,
            [
                "instructor.add",
                "instructor.add",
                "instructor.grant",
                "instructor.grant"
            ]
        );

        // ines (no admin) may not erase eve; nobody erases one out of reach.
        let eve_trainee = list[0]["trainee_id"].as_i64().unwrap();
        let erase = |who: &Reviewer, trainee: i64| {
            let r = who
                .http
                .delete(format!("{}/api/trainees/{trainee}", who.base))
                .bearer_auth(&who.token)
                .send();
            async move {
                let r = r.await.unwrap();
                (
                    r.status().as_u16(),
                    r.json::<serde_json::Value>().await.unwrap(),
                )
            }
        };
        let (status, e) = erase(&ines, eve_trainee).await;
        assert_eq!(status, 403, "{e}");
        assert!(
            e["error"]
                .as_str()
                .unwrap()
                .contains("outside your admin grants"),
            "{e}"
        );
        let dan_trainee: i64 = client
            .query_one("SELECT trainee_id FROM attempts WHERE seq = $1", &[&dan_id])
            .await
            .unwrap()
            .get(0);
        assert_eq!(erase(&olga, dan_trainee).await.0, 404);

        // Signed out, her token is refused; without her grant, she sees nothing.
        let r = ines
            .http
            .post(format!("{base}/api/auth/sign-out"))
            .bearer_auth(&ines.token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 204);
        assert_eq!(ines.get("/api/auth/me").await.0, 401);
        let (code, _, err) = hub_cli(
            &pg,
            &["ungrant", "--instructor", "olga", "--site", "Old Town"],
            "",
        );
        assert_eq!(code, Some(0), "{err}");
        assert!(olga.trainees().await.is_empty());

        // Granted again as Old Town's admin, olga erases eve: rows, recording, name; audited.
        let (code, _, err) = olga_admin();
        assert_eq!(code, Some(0), "{err}");
        let (status, d) = erase(&olga, eve_trainee).await;
        assert_eq!(
            (status, d),
            (200, serde_json::json!({ "attempts": 1, "recordings": 1 }))
        );
        let names: Vec<String> = client
            .query(
                "SELECT metadata->>'trainee' FROM attempts ORDER BY seq",
                &[],
            )
            .await
            .unwrap()
            .iter()
            .map(|r| r.get(0))
            .collect();
        assert_eq!(names, ["cara", "dan"]);
        let erased: i64 = client
            .query_one(
                "SELECT count(*) FROM audit_events WHERE action = 'trainee.erase' \
                    AND actor = 'instructor:olga' AND target = $1",
                &[&format!("trainee {eve_trainee}")],
            )
            .await
            .unwrap()
            .get(0);
        assert_eq!(erased, 1);
        assert!(olga.trainees().await.is_empty());
    });
}

impl Reviewer {
    /// `method path` with a JSON body (a string is sent as it is): the status and the answer.
    fn send(
        &self,
        method: reqwest::Method,
        path: &str,
        body: &serde_json::Value,
    ) -> impl std::future::Future<Output = (u16, serde_json::Value)> + use<> {
        let body = match body {
            serde_json::Value::String(raw) => raw.clone(),
            json => json.to_string(),
        };
        let sent = self
            .http
            .request(method, format!("{}{path}", self.base))
            .bearer_auth(&self.token)
            .header("content-type", "application/json")
            .body(body)
            .send();
        async move {
            let r = sent.await.unwrap();
            let status = r.status().as_u16();
            (status, r.json().await.unwrap_or(serde_json::Value::Null))
        }
    }

    async fn signed_in(base: &str, name: &str) -> Self {
        let r = sign_in(base, name, &format!("{name}'s long password")).await;
        assert_eq!(r.status().as_u16(), 200);
        let signed: serde_json::Value = r.json().await.unwrap();
        Self {
            http: http(),
            base: base.to_owned(),
            token: signed["token"].as_str().unwrap().to_owned(),
        }
    }
}

#[test]
fn instructors_comment_mark_references_and_rate_attempts_on_the_hub_within_their_grants() {
    use reqwest::Method;
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let hub = Hub::start(&pg, &objects, free_port());
    let (elsewhere, old_town) = two_sites(&pg, &hub);
    rt().block_on(three_attempts(&elsewhere, &old_town, None));
    // ines and ivan review Year 1 at every site; olga administers Old Town.
    instructors(
        &pg,
        &[
            &["ines", "--cohort", "Year 1"],
            &["ivan", "--cohort", "Year 1"],
            &["olga", "--site", "Old Town", "--role", "admin"],
        ],
    );

    rt().block_on(async {
        let base = hub.url();
        let ines = Reviewer::signed_in(&base, "ines").await;
        let ivan = Reviewer::signed_in(&base, "ivan").await;
        let olga = Reviewer::signed_in(&base, "olga").await;
        let client = pg.client().await;
        let seq_of = |trainee: &'static str| {
            let client = &client;
            async move {
                let r = client
                    .query_one(
                        "SELECT seq, uuid::text FROM attempts WHERE metadata->>'trainee' = $1",
                        &[&trainee],
                    )
                    .await
                    .unwrap();
                (r.get::<_, i64>(0), r.get::<_, String>(1))
            }
        };
        let (cara, _) = seq_of("cara").await;
        let (dan, _) = seq_of("dan").await;
        let (eve, eve_uuid) = seq_of("eve").await;

        // A comment, trimmed, on the attempt's page and counted in the list.
        let (status, c) = ines
            .send(
                Method::POST,
                &format!("/api/sessions/{cara}/comments"),
                &serde_json::json!({ "text": "  Slow down past the ligament.\n" }),
            )
            .await;
        assert_eq!(status, 201, "{c}");
        assert_eq!(
            (&c["instructor"], &c["text"]),
            (&"ines".into(), &"Slow down past the ligament.".into())
        );
        let (_, detail) = ivan.get(&format!("/api/sessions/{cara}")).await;
        assert_eq!(detail["comments"].as_array().unwrap().len(), 1, "{detail}");
        assert_eq!(detail["comments"][0]["instructor"], "ines");
        assert_eq!(detail["comments"][0]["id"], c["id"]);
        let (_, list) = ivan.get("/api/sessions").await;
        let counts: Vec<(&str, i64)> = list
            .as_array()
            .unwrap()
            .iter()
            .map(|s| (s["trainee"].as_str().unwrap(), s["comments"].as_i64().unwrap()))
            .collect();
        assert_eq!(counts, [("eve", 0), ("cara", 1)]);
        // The station's rules and words: empty, control characters, not JSON.
        for (body, want, says) in [
            (serde_json::json!({ "text": "   " }), 422, "1 to 2000 characters"),
            (serde_json::json!({ "text": "a\u{1b}[2J" }), 422, "U+001B"),
            (serde_json::json!({ "text": "\u{202e}evil" }), 422, "U+202E"),
            ("{\"text\": ".into(), 400, "the body must be"),
        ] {
            let (status, e) = ines
                .send(Method::POST, &format!("/api/sessions/{cara}/comments"), &body)
                .await;
            assert_eq!(status, want, "{body}: {e}");
            assert!(e["error"].as_str().unwrap().contains(says), "{e}");
        }
        // Out of the grants (dan is Year 2), or not there: 404, and nothing written.
        for path in [format!("/api/sessions/{dan}/comments"), "/api/sessions/999999/comments".into()] {
            let (status, e) = ines
                .send(Method::POST, &path, &serde_json::json!({ "text": "hello" }))
                .await;
            assert_eq!((status, &e["code"]), (404, &"not_found".into()), "{e}");
        }
        let comments: i64 = client
            .query_one("SELECT count(*) FROM comments", &[])
            .await
            .unwrap()
            .get(0);
        assert_eq!(comments, 1);

        // A reference: marked, listed, on its page; unmarked by another body.
        let (status, m) = ines
            .send(
                Method::PUT,
                &format!("/api/sessions/{eve}/reference"),
                &serde_json::json!({ "reference": true }),
            )
            .await;
        assert_eq!((status, m), (200, serde_json::json!({ "reference": true })));
        let (status, e) = ines
            .send(
                Method::PUT,
                &format!("/api/sessions/{eve}/reference"),
                &serde_json::json!({ "reference": "yes" }),
            )
            .await;
        assert_eq!(status, 400, "{e}");
        let references = |who: &'static str, query: &'static str| {
            let r = match who {
                "ivan" => &ivan,
                _ => &olga,
            };
            async move {
                let (status, list) = r.get(&format!("/api/references{query}")).await;
                assert_eq!(status, 200, "{list}");
                list.as_array()
                    .unwrap()
                    .iter()
                    .map(|s| (s["id"].as_i64().unwrap(), s["reference"].as_bool().unwrap()))
                    .collect::<Vec<_>>()
            }
        };
        assert_eq!(references("ivan", "").await, [(eve, true)]);
        assert_eq!(references("olga", "?mode=needle_insertion").await, [(eve, true)]);
        assert!(references("ivan", "?mode=tutorial").await.is_empty());
        assert_eq!(ivan.get("/api/references?mode=bogus").await.0, 422);
        let (_, detail) = olga.get(&format!("/api/sessions/{eve}")).await;
        assert_eq!(detail["reference"], true);

        // Ratings: the mode's checklist; each instructor's own, withheld from one who has not
        // rated yet.
        let (status, r) = ines.get(&format!("/api/sessions/{cara}/ratings")).await;
        assert_eq!(status, 200, "{r}");
        assert_eq!((&r["mode"], &r["withheld"]), (&"needle_insertion".into(), &0.into()));
        let items: Vec<String> = r["checklist"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["id"].as_str().unwrap().to_owned())
            .collect();
        assert!(items.len() >= 3, "{r}");
        let marks = |done_first: bool| -> Vec<serde_json::Value> {
            items
                .iter()
                .enumerate()
                .map(|(n, id)| serde_json::json!({ "item": id, "done": n > 0 || done_first }))
                .collect()
        };
        let rate = |who: &Reviewer, session: i64, global: i64, done_first: bool| {
            let body = serde_json::json!({
                "checklist": marks(done_first), "global": global, "comment": "steady hands",
            });
            who.send(Method::PUT, &format!("/api/sessions/{session}/rating"), &body)
        };
        let (status, first) = rate(&ines, cara, 3, true).await;
        assert_eq!(status, 201, "{first}");
        let (status, again) = rate(&ines, cara, 4, false).await;
        assert_eq!(status, 200, "{again}");
        assert_eq!(
            (&again["global"], &again["created_at_s"], &again["checklist"][0]["done"]),
            (&4.into(), &first["created_at_s"], &false.into())
        );
        let (_, r) = ivan.get(&format!("/api/sessions/{cara}/ratings")).await;
        assert_eq!((r["ratings"].as_array().unwrap().len(), &r["withheld"]), (0, &1.into()));
        assert_eq!(rate(&ivan, cara, 4, true).await.0, 201);
        let (_, r) = ivan.get(&format!("/api/sessions/{cara}/ratings")).await;
        let by: Vec<(&str, i64)> = r["ratings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| (r["instructor"].as_str().unwrap(), r["global"].as_i64().unwrap()))
            .collect();
        assert_eq!(by, [("ines", 4), ("ivan", 4)]);
        assert_eq!(r["ratings"][0]["session_id"], cara);
        // A rating the station would refuse, refused with its words.
        let mut missing = marks(true);
        missing.pop();
        let mut twice = marks(true);
        twice.push(twice[0].clone());
        for (body, want, says) in [
            (serde_json::json!({ "checklist": marks(true), "global": 6 }), 422, "not 1 to 5"),
            (serde_json::json!({ "checklist": missing, "global": 3 }), 422, "lacks"),
            (serde_json::json!({ "checklist": twice, "global": 3 }), 422, "twice"),
            (
                serde_json::json!({ "checklist": [{ "item": "juggling", "done": true }], "global": 3 }),
                422,
                "`juggling` is not an item",
            ),
            (serde_json::json!({ "global": 3 }), 400, "the body must be"),
        ] {
            let (status, e) = ivan
                .send(Method::PUT, &format!("/api/sessions/{cara}/rating"), &body)
                .await;
            assert_eq!(status, want, "{body}: {e}");
            assert!(e["error"].as_str().unwrap().contains(says), "{e}");
        }
        assert_eq!(rate(&ines, dan, 4, true).await.0, 404);

        // Agreement over Year 1 at both sites: cara 4 and 4, eve 3 and 5.
        assert_eq!(rate(&ines, eve, 3, false).await.0, 201);
        assert_eq!(rate(&ivan, eve, 5, false).await.0, 201);
        let (status, a) = ines.get("/api/cohorts/Year%201/agreement").await;
        assert_eq!(status, 200, "{a}");
        let kappa = tuohy_server::agreement::quadratic_kappa(&[(4, 4), (3, 5)]);
        assert_eq!(
            (&a["cohort"], &a["n"], &a["exact"], &a["within_one"]),
            (&"Year 1".into(), &2.into(), &0.5.into(), &0.5.into())
        );
        assert!(kappa.is_some());
        assert_eq!(a["kappa_quadratic"].as_f64(), kappa);
        let first_item = a["items"]
            .as_array()
            .unwrap()
            .iter()
            .find(|i| i["item"] == items[0])
            .unwrap()
            .clone();
        // The first item: not done and done on cara, not done by either on eve.
        assert_eq!((&first_item["n"], &first_item["agreement"]), (&2.into(), &0.5.into()));
        // olga sees Old Town's attempts only: eve's two ratings, which she has not joined.
        let (_, a) = olga.get("/api/cohorts/Year%201/agreement").await;
        assert_eq!((&a["n"], &a["exact"]), (&1.into(), &0.0.into()), "{a}");
        let (_, r) = olga.get(&format!("/api/sessions/{eve}/ratings")).await;
        assert_eq!(r["withheld"], 2);
        for path in ["/api/cohorts/Year%202/agreement", "/api/cohorts/Nobody/agreement"] {
            let (status, e) = ines.get(path).await;
            assert_eq!((status, &e["code"]), (404, &"not_found".into()), "{path}: {e}");
        }

        // The cohort's study export from the hub: the station's columns, its attempts at both
        // sites within the grants with their marks and ratings; by the station's rules.
        let download = |who: &Reviewer, query: &str| {
            let sent = who
                .http
                .get(format!("{}/api/exports?{query}", who.base))
                .bearer_auth(&who.token)
                .send();
            async move {
                let r = sent.await.unwrap();
                let status = r.status().as_u16();
                let header = |name: &str| {
                    r.headers()
                        .get(name)
                        .map(|v| v.to_str().unwrap().to_owned())
                        .unwrap_or_default()
                };
                let (kind, disposition) = (header("content-type"), header("content-disposition"));
                (status, kind, disposition, r.bytes().await.unwrap().to_vec())
            }
        };
        let (status, kind, disposition, csv) = download(&ines, "cohort=Year%201").await;
        assert_eq!(status, 200, "{}", String::from_utf8_lossy(&csv));
        assert!(kind.starts_with("text/csv"), "{kind}");
        assert_eq!(disposition, "attachment; filename=\"tuohy-Year_1.csv\"");
        let table = csv_records(&String::from_utf8(csv).unwrap());
        let header: Vec<&str> = table[0].iter().map(String::as_str).collect();
        let names: Vec<&str> = tuohy_server::export::columns().iter().map(|c| c.name).collect();
        assert_eq!(header, names);
        let rows: Vec<std::collections::HashMap<&str, &str>> = table[1..]
            .iter()
            .map(|r| {
                assert_eq!(r.len(), header.len());
                header.iter().copied().zip(r.iter().map(String::as_str)).collect()
            })
            .collect();
        let picked: Vec<[&str; 5]> = rows
            .iter()
            .map(|r| {
                [
                    r["trainee_name"],
                    r["reference"],
                    r["ratings"],
                    r["rating_global_mean"],
                    r["session_id"],
                ]
            })
            .collect();
        let (cara_id, eve_id) = (cara.to_string(), eve.to_string());
        assert_eq!(
            picked,
            [
                ["cara", "false", "2", "4", cara_id.as_str()],
                ["eve", "true", "2", "4", eve_id.as_str()],
            ]
        );
        assert_eq!(rows[1]["recording"], format!("{eve_uuid}.mcap"));
        assert_eq!(rows[0]["rating_1_instructor"], "ines");
        let ratings: serde_json::Value = serde_json::from_str(rows[1]["ratings_json"]).unwrap();
        assert_eq!(ratings[1]["instructor"], "ivan");
        // olga's share: Old Town's attempts only.
        let (status, _, _, csv) = download(&olga, "cohort=Year%201").await;
        assert_eq!(status, 200);
        assert_eq!(csv_records(&String::from_utf8(csv).unwrap()).len(), 2);
        // Parquet, a day without attempts, and what is refused.
        let (status, kind, _, parquet) = download(&ines, "cohort=Year%201&format=parquet").await;
        assert_eq!((status, kind.as_str()), (200, "application/vnd.apache.parquet"));
        assert!(parquet.starts_with(b"PAR1") && parquet.ends_with(b"PAR1"));
        let (_, _, disposition, csv) = download(&ines, "cohort=Year%201&from=2025-12-18").await;
        assert_eq!(csv_records(&String::from_utf8(csv).unwrap()).len(), 1);
        assert!(disposition.contains("tuohy-Year_1-2025-12-18.csv"), "{disposition}");
        for (query, want) in [
            ("cohort=Year%202", 403),
            ("cohort=Year%201&from=2025-13-01", 400),
            ("cohort=Year%201&from=2025-12-18&to=2025-12-17", 400),
            ("cohort=Year%201&format=xls", 400),
            ("from=2025-12-18", 422),
        ] {
            let (status, _, _, body) = download(&ines, query).await;
            assert_eq!(status, want, "{query}: {}", String::from_utf8_lossy(&body));
            let e: serde_json::Value = serde_json::from_slice(&body).unwrap();
            assert!(e["error"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
        }

        // Every mark and every reading of ratings is in the audit log, by whom.
        let audit: Vec<(String, String, i64)> = client
            .query(
                "SELECT actor, action, count(*) FROM audit_events \
                    WHERE action IN ('attempt.comment', 'attempt.reference', 'attempt.rate', \
                        'attempt.ratings', 'cohort.agreement', 'cohort.export') \
                    GROUP BY actor, action ORDER BY actor, action",
                &[],
            )
            .await
            .unwrap()
            .iter()
            .map(|r| (r.get(0), r.get(1), r.get(2)))
            .collect();
        let audit: Vec<(&str, &str, i64)> = audit
            .iter()
            .map(|(who, what, n)| (who.as_str(), what.as_str(), *n))
            .collect();
        assert_eq!(
            audit,
            [
                ("instructor:ines", "attempt.comment", 1),
                ("instructor:ines", "attempt.rate", 3),
                ("instructor:ines", "attempt.ratings", 1),
                ("instructor:ines", "attempt.reference", 1),
                ("instructor:ines", "cohort.agreement", 1),
                ("instructor:ines", "cohort.export", 3),
                ("instructor:ivan", "attempt.rate", 2),
                ("instructor:ivan", "attempt.ratings", 2),
                ("instructor:olga", "attempt.ratings", 1),
                ("instructor:olga", "cohort.agreement", 1),
                ("instructor:olga", "cohort.export", 1),
            ]
        );

        // An erasure takes the trainee's comments and ratings with their attempts.
        let eve_trainee: i64 = client
            .query_one("SELECT trainee_id FROM attempts WHERE seq = $1", &[&eve])
            .await
            .unwrap()
            .get(0);
        let r = olga
            .http
            .delete(format!("{base}/api/trainees/{eve_trainee}"))
            .bearer_auth(&olga.token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        let eve_uuid = uuid::Uuid::parse_str(&eve_uuid).unwrap();
        let left: i64 = client
            .query_one(
                "SELECT count(*) FROM ratings WHERE attempt_uuid = $1",
                &[&eve_uuid],
            )
            .await
            .unwrap()
            .get(0);
        assert_eq!(left, 0);
        assert!(references("ivan", "").await.is_empty());
        let (_, a) = ines.get("/api/cohorts/Year%201/agreement").await;
        assert_eq!((&a["n"], &a["exact"]), (&1.into(), &1.0.into()), "{a}");
    });
}

/// The records of RFC 4180 CSV text, as the export writes it: fields split by commas, quoted
/// ones with their doubled quotes undone, records by CRLF.
fn csv_records(text: &str) -> Vec<Vec<String>> {
    let (mut records, mut record, mut field) = (Vec::new(), Vec::new(), String::new());
    let (mut quoted, mut chars) = (false, text.chars().peekable());
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => field.push(c),
            (false, '"') => quoted = true,
            (false, ',') => record.push(std::mem::take(&mut field)),
            (false, '\r') => {}
            (false, '\n') => {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
            }
            (false, c) => field.push(c),
        }
    }
    records
}

/// The trainer's own summary of a clean needle insertion (`shared-schema/examples`), with the
/// bone contacts and outcome an attempt had.
fn summary_of(bone_contacts: u32, outcome: &str) -> serde_json::Value {
    let example: serde_json::Value = serde_json::from_str(include_str!(
        "../../shared-schema/examples/server-summary.json"
    ))
    .unwrap();
    let mut summary = example["summary"].clone();
    summary["metrics"]["bone_contacts"] = bone_contacts.into();
    summary["outcome"] = outcome.into();
    summary
}

/// A board as an instructor reads it: the body, and its top rows as (rank, name, best,
/// attempts).
async fn board_rows(
    who: &Reviewer,
    query: &str,
) -> (serde_json::Value, Vec<(i64, String, i64, i64)>) {
    let (status_code, b) = who.get(&format!("/api/board?{query}")).await;
    assert_eq!(status_code, 200, "{b}");
    let rows = b["top"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["rank"].as_i64().unwrap(),
                r["display"].as_str().unwrap().to_owned(),
                r["best_score"].as_i64().unwrap(),
                r["attempts"].as_i64().unwrap(),
            )
        })
        .collect();
    (b, rows)
}

#[test]
fn trainees_pages_on_the_hub_show_standing_and_learning_curve_over_the_attempts_within_reach() {
    use reqwest::Method;
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let hub = Hub::start(&pg, &objects, free_port());
    let (elsewhere, old_town) = two_sites(&pg, &hub);
    // cara's three attempts at St Elsewhere (a success, a failure, a practice), dan's one at Old
    // Town in the same cohort, eve's in another.
    let attempts = [
        (
            &elsewhere,
            "cara",
            "Year 1",
            "guided",
            Some("success"),
            1900,
            Some(summary_of(0, "success")),
        ),
        (
            &elsewhere,
            "cara",
            "Year 1",
            "reduced",
            Some("failed"),
            300,
            Some(summary_of(2, "failed")),
        ),
        (
            &elsewhere,
            "cara",
            "Year 1",
            "practice",
            Some("success"),
            0,
            Some(summary_of(0, "success")),
        ),
        (
            &old_town,
            "dan",
            "Year 1",
            "guided",
            Some("success"),
            1200,
            None,
        ),
        (
            &old_town,
            "eve",
            "Year 2",
            "guided",
            Some("failed"),
            100,
            Some(summary_of(1, "failed")),
        ),
    ];
    rt().block_on(async {
        for (n, (station, trainee, cohort, level, outcome, score, summary)) in
            attempts.iter().enumerate()
        {
            let bytes: Vec<u8> = format!("{trainee} {n} ").repeat(500).into_bytes();
            let mut upload = upload_of(&bytes, now_s());
            upload.trainee = (*trainee).into();
            upload.cohort = (*cohort).into();
            upload.level = (*level).into();
            upload.attempt_outcome = outcome.map(str::to_owned);
            upload.score = Some(*score);
            upload.summary = summary.clone();
            upload.started_at_s = 1.766e9 + 100.0 * n as f64;
            upload.ended_at_s = upload.started_at_s + 60.0;
            let uuid = uuid::Uuid::now_v7().to_string();
            assert_eq!(station.put(&uuid, &upload).await.0, 201);
        }
    });
    instructors(
        &pg,
        &[
            &["ines", "--cohort", "Year 1"],
            &["olga", "--site", "Old Town"],
        ],
    );
    // What the trainer makes of cara's summaries and outcomes, practice left out.
    let summaries: Vec<tuohy_trainer::Summary> =
        [summary_of(0, "success"), summary_of(2, "failed")]
            .into_iter()
            .map(|s| serde_json::from_value(s).unwrap())
            .collect();
    let mut status = tuohy_trainer::status(&summaries);
    status.total_score = 1900 + 300;
    let status = serde_json::to_value(&status).unwrap();
    let cusum = |params: tuohy_trainer::CusumParams| {
        serde_json::to_value(tuohy_trainer::cusum(params, &[true, false]).unwrap()).unwrap()
    };

    rt().block_on(async {
        let base = hub.url();
        let ines = Reviewer::signed_in(&base, "ines").await;
        let olga = Reviewer::signed_in(&base, "olga").await;
        let names = |list: &serde_json::Value| -> Vec<(String, i64)> {
            list.as_array()
                .unwrap()
                .iter()
                .map(|t| {
                    (
                        t["name"].as_str().unwrap().to_owned(),
                        t["attempts"].as_i64().unwrap(),
                    )
                })
                .collect()
        };
        // The list: by name, within the grants, by cohort.
        let (status_code, list) = ines.get("/api/trainees").await;
        assert_eq!(status_code, 200, "{list}");
        assert_eq!(names(&list), [("cara".into(), 3), ("dan".into(), 1)]);
        assert_eq!(list[0]["status"], status);
        assert_eq!(list[0]["cohort"], "Year 1");
        assert_eq!(list[0]["last_at_s"], 1.766e9 + 200.0);
        // A cohort out of reach is not found, as on a station.
        assert_eq!(ines.get("/api/trainees?cohort=Year%202").await.0, 404);
        assert_eq!(
            names(&olga.get("/api/trainees").await.1),
            [("dan".into(), 1), ("eve".into(), 1)]
        );
        assert_eq!(
            names(&olga.get("/api/trainees?cohort=Year%202").await.1),
            [("eve".into(), 1)]
        );

        // cara's page: every attempt oldest first with its summary's metrics, the standing
        // and the CUSUM the trainer works out (practice not counted).
        let cara = list[0]["id"].as_i64().unwrap();
        let (status_code, page) = ines.get(&format!("/api/trainees/{cara}")).await;
        assert_eq!(status_code, 200, "{page}");
        assert_eq!(page["trainee"]["name"], "cara");
        assert_eq!(page["status"], status);
        assert_eq!(page["cusum"], cusum(tuohy_trainer::CusumParams::default()));
        let rows: Vec<(String, bool, i64)> = page["attempts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| {
                (
                    a["difficulty"].as_str().unwrap().to_owned(),
                    a["success"].as_bool().unwrap(),
                    a["metrics"]["bone_contacts"].as_i64().unwrap(),
                )
            })
            .collect();
        assert_eq!(
            rows,
            [
                ("guided".into(), true, 0),
                ("reduced".into(), false, 2),
                ("practice".into(), true, 0)
            ]
        );
        assert_eq!(page["attempts"][0]["metrics"]["time_to_epidural_s"], 7.091);
        assert_eq!(page["cohort_changes"], serde_json::json!([]));
        // The CUSUM's parameters, as on a station; out of range is 422.
        let (_, tuned) = ines
            .get(&format!("/api/trainees/{cara}?p0=0.1&p1=0.3"))
            .await;
        assert_eq!(
            tuned["cusum"],
            cusum(tuohy_trainer::CusumParams {
                p0: 0.1,
                p1: 0.3,
                ..Default::default()
            })
        );
        let (status_code, e) = ines
            .get(&format!("/api/trainees/{cara}?p0=0.5&p1=0.4"))
            .await;
        assert_eq!(status_code, 422, "{e}");
        // Her ratings are on the page once she rated; dan's attempt has no summary: nulls.
        let first = page["attempts"][0]["session_id"].as_i64().unwrap();
        let (_, r) = ines.get(&format!("/api/sessions/{first}/ratings")).await;
        let marks: Vec<serde_json::Value> = r["checklist"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| serde_json::json!({ "item": i["id"], "done": true }))
            .collect();
        let (status_code, _) = ines
            .send(
                Method::PUT,
                &format!("/api/sessions/{first}/rating"),
                &serde_json::json!({ "checklist": marks, "global": 5 }),
            )
            .await;
        assert_eq!(status_code, 201);
        let (_, page) = ines.get(&format!("/api/trainees/{cara}")).await;
        let rated: Vec<(i64, i64)> = page["ratings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r["session_id"].as_i64().unwrap(),
                    r["global"].as_i64().unwrap(),
                )
            })
            .collect();
        assert_eq!(rated, [(first, 5)]);
        let dan = list[1]["id"].as_i64().unwrap();
        let (_, page) = olga.get(&format!("/api/trainees/{dan}")).await;
        assert_eq!(
            page["attempts"][0]["metrics"]["bone_contacts"],
            serde_json::Value::Null
        );

        // Out of reach, or not an id: 404. Rosters are the stations': 501, saying where.
        let eve = olga.get("/api/trainees?cohort=Year%202").await.1[0]["id"]
            .as_i64()
            .unwrap();
        for path in [
            format!("/api/trainees/{eve}"),
            "/api/trainees/0".into(),
            "/api/trainees/x".into(),
        ] {
            let (status_code, e) = ines.get(&path).await;
            assert_eq!(
                (status_code, &e["code"]),
                (404, &"not_found".into()),
                "{path}: {e}"
            );
        }
        let (status_code, e) = ines
            .send(
                Method::PUT,
                &format!("/api/trainees/{cara}/cohort"),
                &serde_json::json!({ "cohort": "Year 2" }),
            )
            .await;
        assert_eq!(
            (status_code, &e["code"]),
            (501, &"not_on_hub".into()),
            "{e}"
        );
        assert!(
            e["error"]
                .as_str()
                .unwrap()
                .contains("kept by each station"),
            "{e}"
        );

        // Boards in the station's form: each trainee's best within reach, with their title and
        // badges; ines's grant of Year 1 reaches every site, olga's of Old Town that site only.
        let (b, rows) = board_rows(&ines, "mode=needle_insertion").await;
        assert_eq!(
            rows,
            [(1, "cara".into(), 1900, 1), (1 + 1, "dan".into(), 1200, 1)]
        );
        assert_eq!(
            (
                &b["cohort"],
                &b["difficulty"],
                &b["period"],
                &b["entries"],
                &b["week_start_s"]
            ),
            (
                &"Year 1".into(),
                &"guided".into(),
                &"all".into(),
                &2.into(),
                &serde_json::Value::Null
            )
        );
        assert_eq!(b["top"][0]["title"], status["title"]);
        let badges: Vec<serde_json::Value> = status["badges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["badge"].clone())
            .collect();
        assert_eq!(b["top"][0]["badges"], serde_json::Value::Array(badges));
        assert_eq!(b["top"][0]["best_session_id"], first);
        assert_eq!(
            (&b["top"][0]["is_me"], &b["me"]),
            (&false.into(), &serde_json::Value::Null)
        );
        assert_eq!(
            board_rows(&ines, "mode=needle_insertion&difficulty=reduced")
                .await
                .1,
            [(1, "cara".into(), 300, 1)]
        );
        assert_eq!(
            board_rows(&ines, "mode=needle_insertion&limit=1").await.0["entries"],
            2
        );
        assert_eq!(
            board_rows(&olga, "mode=needle_insertion&cohort=Year%201")
                .await
                .1,
            [(1, "dan".into(), 1200, 1)]
        );
        assert_eq!(
            board_rows(&olga, "mode=needle_insertion").await.0["cohort"],
            "Year 1"
        );
        // This week's board, and one of a week without attempts.
        let (b, rows) =
            board_rows(&ines, "mode=needle_insertion&period=week&week=1766000100").await;
        assert_eq!(rows.len(), 2, "{b}");
        assert_eq!(
            b["week_start_s"],
            tuohy_server::store::week_start_s(1_766_000_100)
        );
        let (b, rows) =
            board_rows(&ines, "mode=needle_insertion&period=week&week=1760000000").await;
        assert!(rows.is_empty(), "{b}");
        assert_eq!(b["entries"], 0);
        for (query, want) in [
            ("mode=bogus", 422),
            ("mode=needle_insertion&limit=0", 422),
            ("mode=needle_insertion&period=month", 422),
            ("mode=needle_insertion&difficulty=hard", 422),
            ("mode=needle_insertion&cohort=Year%202", 404),
        ] {
            let (status_code, e) = ines.get(&format!("/api/board?{query}")).await;
            assert_eq!(status_code, want, "{query}: {e}");
            assert!(e["error"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
        }

        // Each list and page is audited by whom.
        let client = pg.client().await;
        let audit: Vec<(String, String, String)> = client
            .query(
                "SELECT actor, action, target FROM audit_events \
                    WHERE action IN ('trainees.list', 'trainee.view') ORDER BY id",
                &[],
            )
            .await
            .unwrap()
            .iter()
            .map(|r| (r.get(0), r.get(1), r.get(2)))
            .collect();
        let ines_views = audit
            .iter()
            .filter(|(who, what, target)| {
                who == "instructor:ines"
                    && what == "trainee.view"
                    && *target == format!("trainee {cara}")
            })
            .count();
        assert_eq!(ines_views, 3);
        let lists = audit
            .iter()
            .filter(|(_, what, _)| what == "trainees.list")
            .count();
        assert_eq!(lists, 4);

        // cara trains at Old Town too, where its station knows her by the same name: two
        // trainees until the command line links the names; then one, with every attempt, on
        // the board once with her best.
        let bytes = b"cara at Old Town ".repeat(100);
        let mut upload = upload_of(&bytes, now_s());
        upload.cohort = "Year 1".into();
        upload.score = Some(2500);
        upload.summary = Some(summary_of(0, "success"));
        upload.started_at_s = 1.766e9 + 1000.0;
        upload.ended_at_s = upload.started_at_s + 60.0;
        assert_eq!(old_town.put(&uuid::Uuid::now_v7().to_string(), &upload).await.0, 201);
        let (_, list) = ines.get("/api/trainees").await;
        assert_eq!(
            names(&list),
            [("cara".into(), 3), ("cara".into(), 1), ("dan".into(), 1)]
        );
        let link = |other: &str| {
            hub_cli(
                &pg,
                &[
                    "link", "--site", "St Elsewhere", "--trainee", "cara", "--with-site",
                    "Old Town", "--with-trainee", other,
                ],
                "",
            )
        };
        let (code, _, err) = link("carla");
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("no trainee \"carla\" at site \"Old Town\""), "{err}");
        let (code, out, err) = link("cara");
        assert_eq!(code, Some(0), "{err}");
        assert_eq!(
            out.trim(),
            "linked \"cara\" of site \"Old Town\" to \"cara\" of site \"St Elsewhere\": 1 attempts moved"
        );
        let (_, list) = ines.get("/api/trainees").await;
        assert_eq!(names(&list), [("cara".into(), 4), ("dan".into(), 1)]);
        assert_eq!(list[0]["id"], cara);
        let (_, rows) = board_rows(&ines, "mode=needle_insertion").await;
        assert_eq!(rows, [(1, "cara".into(), 2500, 2), (1 + 1, "dan".into(), 1200, 1)]);
        let (code, out, _) = link("cara");
        assert_eq!(code, Some(0));
        assert!(out.contains("one trainee already"), "{out}");
        // An instructor of St Elsewhere alone sees the linked trainee's attempts there only:
        // her best there, and the count and page of that site.
        instructors(&pg, &[&["sam", "--site", "St Elsewhere"]]);
        let sam = Reviewer::signed_in(&base, "sam").await;
        let (_, rows) = board_rows(&sam, "mode=needle_insertion&cohort=Year%201").await;
        assert_eq!(rows, [(1, "cara".into(), 1900, 1)]);
        let (_, page) = sam.get(&format!("/api/trainees/{cara}")).await;
        assert_eq!(page["attempts"].as_array().unwrap().len(), 3);
        let linked: i64 = client
            .query_one(
                "SELECT count(*) FROM audit_events WHERE action = 'trainee.link' AND target = $1",
                &[&format!("trainee {cara}")],
            )
            .await
            .unwrap()
            .get(0);
        assert_eq!(linked, 1);

        // fay's only attempt was interrupted: she is listed with no ended attempt and her page
        // is there, empty, as on a station.
        let bytes = b"fay ".repeat(100);
        let mut upload = upload_of(&bytes, now_s());
        upload.trainee = "fay".into();
        upload.outcome = "interrupted".into();
        upload.attempt_outcome = None;
        upload.score = None;
        upload.started_at_s = 1.766e9 + 2000.0;
        upload.ended_at_s = upload.started_at_s + 5.0;
        assert_eq!(old_town.put(&uuid::Uuid::now_v7().to_string(), &upload).await.0, 201);
        let (_, list) = ines.get("/api/trainees").await;
        assert_eq!(
            names(&list),
            [("cara".into(), 4), ("dan".into(), 1), ("fay".into(), 0)]
        );
        assert_eq!(list[2]["last_at_s"], 1.766e9 + 2000.0);
        let (status_code, page) = ines.get(&format!("/api/trainees/{}", list[2]["id"])).await;
        assert_eq!(status_code, 200, "{page}");
        assert_eq!(page["attempts"], serde_json::json!([]));

        // The week's bounds: dan's best of 5000 a second before this week's Monday counts on
        // the board of all time and of the week before, not on this week's.
        let monday = tuohy_server::store::week_start_s(1_766_000_100);
        let bytes = b"dan late ".repeat(100);
        let mut upload = upload_of(&bytes, now_s());
        upload.trainee = "dan".into();
        upload.score = Some(5000);
        upload.started_at_s = monday as f64 - 1.0;
        upload.ended_at_s = upload.started_at_s + 60.0;
        assert_eq!(old_town.put(&uuid::Uuid::now_v7().to_string(), &upload).await.0, 201);
        let (_, rows) = board_rows(&ines, "mode=needle_insertion").await;
        assert_eq!(rows[0], (1, "dan".into(), 5000, 2));
        let (_, rows) = board_rows(&ines, "mode=needle_insertion&period=week&week=1766000100").await;
        assert_eq!(rows, [(1, "cara".into(), 2500, 2), (1 + 1, "dan".into(), 1200, 1)]);
        let (_, rows) = board_rows(
            &ines,
            &format!("mode=needle_insertion&period=week&week={}", monday - 1),
        )
        .await;
        assert_eq!(rows, [(1, "dan".into(), 5000, 1)]);
    });
}

/// A WebSocket to the hub's live watching with an instructor's token (none: no header).
async fn watch_socket(
    base: &str,
    path: &str,
    token: Option<&str>,
) -> Result<
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>,
    u16,
> {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;
    let mut request = format!("{}{path}", base.replacen("http", "ws", 1))
        .into_client_request()
        .unwrap();
    if let Some(t) = token {
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    match tokio_tungstenite::connect_async(request).await {
        Ok((ws, _)) => Ok(ws),
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(e) => panic!("the live socket: {e}"),
    }
}

/// The next text message on `ws` within 10 s.
async fn next_text<S>(ws: &mut S) -> String
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => return t.to_string(),
            Ok(Some(Ok(_))) => {}
            other => panic!("no message came: {other:?}"),
        }
    }
}

#[test]
fn an_instructor_watches_a_running_attempt_live_from_the_hub_and_cannot_drive_the_station() {
    let pg = Postgres::start();
    let objects = Objects::Folder(Folder::new("objects"));
    let hub = Hub::start(&pg, &objects, free_port());
    let token = enrol(&pg, "St Elsewhere", "sim-1");
    let mut station = Station::start(&hub.url(), &token);
    for (name, cohort) in [("ines", "unassigned"), ("olga", "Year 2")] {
        let pass = format!("{name}'s long password\n");
        assert_eq!(
            hub_cli(&pg, &["instructor", "--name", name], &pass).0,
            Some(0)
        );
        let grant = ["grant", "--instructor", name, "--cohort", cohort];
        assert_eq!(hub_cli(&pg, &grant, "").0, Some(0));
    }
    rt().block_on(async {
        let base = hub.url();
        let token_of = |name: &'static str| {
            let base = base.clone();
            async move {
                let r = sign_in(&base, name, &format!("{name}'s long password")).await;
                let v: serde_json::Value = r.json().await.unwrap();
                v["token"].as_str().unwrap().to_owned()
            }
        };
        let (ines, olga) = (token_of("ines").await, token_of("olga").await);
        let list = |t: String| {
            let base = base.clone();
            async move {
                http()
                    .get(format!("{base}/api/hub/v1/live/stations"))
                    .bearer_auth(t)
                    .send()
                    .await
                    .unwrap()
                    .json::<Vec<tuohy_protocol::hub::LiveStation>>()
                    .await
                    .unwrap()
            }
        };

        // ana starts an attempt at the station, and keeps the needle moving.
        let mut control = station.start_attempt("ana").await;

        // On the hub within seconds, for ines (her cohort) and not for olga.
        let until = Instant::now() + Duration::from_secs(15);
        let live = loop {
            let l = list(ines.clone()).await;
            if !l.is_empty() {
                break l;
            }
            assert!(Instant::now() < until, "the attempt is live on the hub");
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert_eq!(live.len(), 1);
        let (id, attempt) = (live[0].id, &live[0].attempt);
        assert_eq!(
            (
                live[0].site.as_str(),
                live[0].station.as_str(),
                attempt.trainee.as_str(),
                attempt.cohort.as_str()
            ),
            ("St Elsewhere", "sim-1", "ana", "unassigned")
        );
        assert!(list(olga.clone()).await.is_empty());
        let path = format!("/api/hub/v1/live/stations/{id}");
        assert_eq!(
            watch_socket(&base, &path, Some(&olga)).await.err(),
            Some(404)
        );
        assert_eq!(watch_socket(&base, &path, None).await.err(), Some(401));

        // ines watches: the station's welcome, its snapshot with ana's attempt, then state
        // frames at about 30 Hz.
        let mut ws = watch_socket(&base, &path, Some(&ines)).await.unwrap();
        match serde_json::from_str(&next_text(&mut ws).await).unwrap() {
            ServerMessage::Welcome { role, rate_hz, .. } => {
                assert_eq!((role, rate_hz), (Role::Watch, 30))
            }
            other => panic!("not a welcome first: {other:?}"),
        }
        let mut seen = match serde_json::from_str(&next_text(&mut ws).await).unwrap() {
            ServerMessage::Snapshot { session, .. } => session.map(|s| s.trainee),
            other => panic!("not the snapshot next: {other:?}"),
        };
        // The station snapshots again when an attempt starts: ana's, or its start just after.
        for _ in 0..100 {
            if seen.is_some() {
                break;
            }
            if let Ok(ServerMessage::Session { session, .. }) =
                serde_json::from_str(&next_text(&mut ws).await)
            {
                seen = Some(session.trainee);
            }
        }
        assert_eq!(seen.as_deref(), Some("ana"));
        let counted = Instant::now();
        let mut states = 0;
        while counted.elapsed() < Duration::from_secs(2) {
            control
                .send(send(ClientMessage::HandTarget {
                    position_mm: [0.0, 0.0, 2.0],
                    vertical_deg: 10.0,
                    horizontal_deg: 0.0,
                    buttons: 0,
                }))
                .await
                .unwrap();
            if next_text(&mut ws).await.starts_with(r#"{"type":"state""#) {
                states += 1;
            }
        }
        assert!((40..=75).contains(&states), "{states} state frames in 2 s");

        // What she sends is refused by the hub; nothing reaches the station.
        ws.send(send(ClientMessage::EndSession {})).await.unwrap();
        let refused = loop {
            let t = next_text(&mut ws).await;
            if t.contains(r#""type":"error""#) {
                break t;
            }
        };
        assert!(refused.contains("not_controller"), "{refused}");
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert_eq!(list(ines.clone()).await.len(), 1, "the attempt still runs");

        // The station ends it: she sees the end, relayed; her watching is audited.
        control
            .send(send(ClientMessage::EndSession {}))
            .await
            .unwrap();
        wait_for(&mut ws, EventKind::SessionEnded).await;
        let client = pg.client().await;
        let watched: i64 = client
            .query_one(
                "SELECT count(*) FROM audit_events WHERE action = 'attempt.watch' \
                    AND actor = 'instructor:ines' AND target = $1",
                &[&format!("attempt:{}", attempt.uuid)],
            )
            .await
            .unwrap()
            .get(0);
        assert_eq!(watched, 1);

        // The station goes away: her socket closes, saying why.
        station.proc.kill_9();
        let closed = loop {
            match tokio::time::timeout(Duration::from_secs(15), ws.next()).await {
                Ok(Some(Ok(Message::Close(frame)))) => break frame.map(|f| f.reason.to_string()),
                Ok(Some(Ok(_))) => {}
                other => panic!("no close came: {other:?}"),
            }
        };
        assert_eq!(closed.as_deref(), Some("the station's relay stopped"));
        assert!(list(ines.clone()).await.is_empty());
    });
}
