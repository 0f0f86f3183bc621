//! Issue 8's server side against real SQLite and real HTTP: boards (ties, the weekly boundary,
//! dural punctures, interrupted sessions, the window at the edges), cohort isolation, 401s
//! without a principal, sign-in with its limiter, and the remote listener over real TLS.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::sync::Arc;

use tuohy_server::store::{
    BoardQuery, FinishedSession, Period, SessionStore, SqliteStore, week_start_s,
};

/// Monday 7 December 2026, 00:00:00 UTC.
const MONDAY: i64 = 1_796_601_600;

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tuohy-review-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(trainee: &str, cohort: &str, score: i64, at: i64) -> FinishedSession {
    FinishedSession {
        trainee: trainee.into(),
        cohort: cohort.into(),
        mode: "needle_insertion".into(),
        started_at_s: at as f64,
        duration_s: 60.0,
        score,
        attempt_outcome: Some(if score > 0 { "success" } else { "failed" }.into()),
        recording: format!("{trainee}-{at}.mcap"),
        ..FinishedSession::default()
    }
}

fn q(period: Period, me: Option<i64>) -> BoardQuery {
    BoardQuery {
        mode: "needle_insertion".into(),
        difficulty: "guided".into(),
        cohort: "Year 1".into(),
        period,
        limit: 10,
        me,
    }
}

fn id_of(store: &SqliteStore, name: &str) -> i64 {
    store
        .trainees(
            &tuohy_server::store::Scope::Cohorts(vec!["Year 1".into(), "Year 2".into()]),
            None,
        )
        .unwrap()
        .into_iter()
        .find(|t| t.trainee.name == name)
        .unwrap()
        .trainee
        .id
}

#[test]
fn the_week_starts_on_monday_at_midnight_utc() {
    assert_eq!(week_start_s(MONDAY), MONDAY);
    assert_eq!(
        week_start_s(MONDAY + 7 * 86_400 - 1),
        MONDAY,
        "Sunday 23:59:59"
    );
    assert_eq!(week_start_s(MONDAY - 1), MONDAY - 7 * 86_400);
    assert_eq!(week_start_s(MONDAY + 3 * 86_400 + 5), MONDAY);
    // The contract's example week.
    assert_eq!(week_start_s(1_765_300_000), 1_765_152_000);
}

#[test]
fn boards_rank_ties_count_ended_scored_sessions_and_split_weeks() {
    let dir = temp_dir("board");
    let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
    let last_sunday = MONDAY - 1; // Sunday 23:59:59: last week
    let mut dural = s("eve", "Year 1", 0, MONDAY + 500);
    dural.attempt_outcome = Some("dural_puncture".into());
    let mut interrupted = s("fay", "Year 1", 5000, MONDAY + 600);
    interrupted.interrupted = true;
    let mut unaided = s("ana", "Year 1", 100, MONDAY + 700);
    unaided.difficulty = "unaided".into();
    store
        .import_finished(&[
            s("ana", "Year 1", 600, MONDAY + 10),
            s("ana", "Year 1", 900, MONDAY + 20), // ana's best: improved by 300
            s("bo", "Year 1", 800, MONDAY + 30),
            s("cy", "Year 1", 800, MONDAY + 40), // ties bo, later: after bo
            s("al", "Year 1", 800, MONDAY + 30), // ties bo at the same time: by name, first
            s("dan", "Year 1", 700, MONDAY + 50),
            s("dan", "Year 1", 2000, last_sunday), // last week's: only on the all-time board
            dural,                                 // a dural puncture: on the board with 0
            interrupted,                           // not on any board
            unaided,                               // another board
            s("gus", "Year 2", 9999, MONDAY + 60), // another cohort
        ])
        .unwrap();
    let (ana, bo, eve) = (
        id_of(&store, "ana"),
        id_of(&store, "bo"),
        id_of(&store, "eve"),
    );

    let week = store
        .board(&q(Period::Week { start_s: MONDAY }, Some(ana)))
        .unwrap();
    let rows: Vec<(usize, &str, i64)> = week
        .top
        .iter()
        .map(|r| (r.rank, r.display.as_str(), r.best_score))
        .collect();
    assert_eq!(
        rows,
        [
            (1, "ana", 900),
            (2, "al", 800),
            (2, "bo", 800),
            (2, "cy", 800),
            (5, "dan", 700),
            (6, "eve", 0),
        ]
    );
    assert_eq!(week.entries, 6);
    assert!(week.top[0].is_me && !week.top[1].is_me);
    assert_eq!(week.top[0].attempts, 2);
    let me = week.me.as_ref().unwrap();
    assert_eq!(
        (me.rank, me.best_score, me.previous_best, me.improvement),
        (1, 900, Some(600), Some(300))
    );
    assert_eq!(me.personal_best_at_s, (MONDAY + 20) as f64);

    // Last week has only dan's Sunday 23:59:59 attempt.
    let last = store
        .board(&q(
            Period::Week {
                start_s: MONDAY - 7 * 86_400,
            },
            None,
        ))
        .unwrap();
    assert_eq!(last.entries, 1);
    assert_eq!(
        (last.top[0].display.as_str(), last.top[0].best_score),
        ("dan", 2000)
    );
    assert!(last.window.is_empty() && last.me.is_none());

    // All time: dan's 2000 counts; the same ties; eve at 0 last; no fay, gus or unaided.
    let all = store.board(&q(Period::All, Some(eve))).unwrap();
    let rows: Vec<(usize, &str)> = all
        .top
        .iter()
        .map(|r| (r.rank, r.display.as_str()))
        .collect();
    assert_eq!(
        rows,
        [
            (1, "dan"),
            (2, "ana"),
            (3, "al"),
            (3, "bo"),
            (3, "cy"),
            (6, "eve")
        ]
    );
    assert_eq!(
        all.top[1].best_session_id, 2,
        "ana's 900 was the second session"
    );
    assert_eq!(all.me.as_ref().unwrap().rank, 6);
    // eve is last: the window is her row and the three above.
    let window: Vec<&str> = all.window.iter().map(|r| r.display.as_str()).collect();
    assert_eq!(window, ["al", "bo", "cy", "eve"]);
    // Points earn no title: 2700 of them, imported without summaries, leave dan a Novice.
    assert_eq!(all.top[0].title, "Novice", "2700 points");

    let bo_me = store.board(&q(Period::All, Some(bo))).unwrap();
    let window: Vec<&str> = bo_me.window.iter().map(|r| r.display.as_str()).collect();
    assert_eq!(window, ["dan", "ana", "al", "bo", "cy", "eve"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_window_is_three_above_and_three_below_clipped_at_the_edges() {
    let dir = temp_dir("window");
    let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
    let names: Vec<String> = (0..10).map(|i| format!("t{i}")).collect();
    let sessions: Vec<FinishedSession> = names
        .iter()
        .enumerate()
        .map(|(i, n)| s(n, "Year 1", 1000 - 10 * i as i64, MONDAY + i as i64))
        .collect();
    store.import_finished(&sessions).unwrap();
    let window = |who: &str| -> Vec<usize> {
        let mut query = q(Period::All, Some(id_of(&store, who)));
        query.limit = 3;
        let b = store.board(&query).unwrap();
        assert_eq!(b.top.len(), 3);
        assert_eq!(b.entries, 10);
        b.window.iter().map(|r| r.rank).collect()
    };
    assert_eq!(window("t0"), [1, 2, 3, 4], "the top edge");
    assert_eq!(window("t1"), [1, 2, 3, 4, 5]);
    assert_eq!(window("t5"), [3, 4, 5, 6, 7, 8, 9]);
    assert_eq!(window("t9"), [7, 8, 9, 10], "the bottom edge");
    // A new best moves t9 to the top: the ranked board is not kept past a write.
    store
        .import_finished(&[s("t9", "Year 1", 2000, MONDAY + 100)])
        .unwrap();
    assert_eq!(window("t9"), [1, 2, 3, 4]);
    assert_eq!(window("t0"), [1, 2, 3, 4, 5]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every review route, for the 401 check.
const REVIEW_ROUTES: [(&str, &str); 11] = [
    ("GET", "/api/board?mode=needle_insertion"),
    ("GET", "/api/trainees"),
    ("GET", "/api/trainees/1"),
    ("GET", "/api/cohorts"),
    ("GET", "/api/sessions"),
    ("GET", "/api/sessions/1"),
    ("GET", "/api/sessions/1/recording"),
    ("POST", "/api/sessions/1/comments"),
    ("PUT", "/api/sessions/1/reference"),
    ("GET", "/api/references"),
    ("GET", "/api/auth/me"),
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cohorts_are_isolated_and_nobody_gets_401() {
    let server = common::Server::review_only().await;
    let addr = server.addr;
    let store = server.app.store();
    store
        .import_finished(&[
            s("amy", "Year 1", 500, MONDAY),
            s("ben", "Year 2", 700, MONDAY + 1),
        ])
        .unwrap();
    let all = tuohy_server::store::Scope::Cohorts(vec!["Year 1".into(), "Year 2".into()]);
    let listed = store.trainees(&all, None).unwrap();
    let id = |n: &str| {
        listed
            .iter()
            .find(|t| t.trainee.name == n)
            .unwrap()
            .trainee
            .id
    };
    let (amy, ben) = (id("amy"), id("ben"));
    let sessions = store
        .find_sessions(
            &tuohy_server::store::SessionFilter {
                limit: 10,
                ..Default::default()
            },
            &all,
        )
        .unwrap();
    let session = |t: i64| {
        sessions
            .iter()
            .find(|s| s.trainee_id == t)
            .unwrap()
            .session
            .id
    };
    let (amy_s, ben_s) = (session(amy), session(ben));
    let recordings = server.app.recordings_dir().to_path_buf();
    std::fs::create_dir_all(&recordings).unwrap();
    for s in &sessions {
        std::fs::write(recordings.join(&s.session.recording), b"\x89MCAP0\r\n").unwrap();
    }

    for (method, path) in REVIEW_ROUTES {
        let r = common::http(addr, method, path, &[], Some("{}")).await;
        assert_eq!(r.status, 401, "{method} {path}");
        assert_eq!(r.json()["code"], "unauthenticated", "{method} {path}");
    }

    // The station's picker lists every trainee, to the station's own page only.
    let picker = common::http(addr, "GET", "/api/station/trainees", &[], None).await;
    let names: Vec<String> = picker
        .json()
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["name"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(names, ["amy", "ben"]);
    let foreign = common::http(
        addr,
        "GET",
        "/api/station/trainees",
        &[("Origin", "http://evil.example")],
        None,
    )
    .await;
    assert_eq!(foreign.status, 403);

    // amy, signed in at the station, sees herself and nothing of Year 2.
    let cookie = server.station_cookie("amy", None).await;
    let as_amy = |path: String| {
        let cookie = cookie.clone();
        async move { common::http(addr, "GET", &path, &[("Cookie", &cookie)], None).await }
    };
    let me = as_amy("/api/auth/me".into()).await.json();
    assert_eq!(me["kind"], "trainee");
    assert_eq!(
        me["trainee"]["cohort"], "Year 1",
        "a returning trainee keeps her cohort"
    );
    assert_eq!(as_amy(format!("/api/trainees/{ben}")).await.status, 404);
    assert_eq!(as_amy(format!("/api/sessions/{ben_s}")).await.status, 404);
    assert_eq!(
        as_amy(format!("/api/sessions/{ben_s}/recording"))
            .await
            .status,
        404
    );
    assert_eq!(
        as_amy(format!("/api/sessions/{amy_s}/recording"))
            .await
            .status,
        200
    );
    let page = as_amy(format!("/api/trainees/{amy}")).await;
    assert_eq!(page.status, 200);
    let page = page.json();
    assert_eq!(page["attempts"][0]["success"], true);
    assert_eq!(page["cusum"]["values"].as_array().unwrap().len(), 1);
    assert_eq!(
        as_amy(format!("/api/trainees/{amy}?p0=0.5&p1=0.3"))
            .await
            .status,
        422
    );
    let list = as_amy("/api/sessions".into()).await.json();
    let ids: Vec<i64> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, [amy_s]);
    assert_eq!(list[0]["display"], "amy");
    assert_eq!(list[0]["difficulty"], "guided");
    assert_eq!(
        as_amy("/api/cohorts".into()).await.json(),
        serde_json::json!(["Year 1"])
    );
    assert_eq!(
        as_amy("/api/board?mode=needle_insertion&cohort=Year%202".into())
            .await
            .status,
        404
    );
    let board = as_amy("/api/board?mode=needle_insertion&period=week&week=1796601600".into())
        .await
        .json();
    assert_eq!(board["cohort"], "Year 1");
    assert_eq!(board["week_start_s"], MONDAY);
    assert_eq!(board["entries"], 1);
    assert_eq!(board["top"][0]["is_me"], true);
    assert_eq!(board["me"]["rank"], 1);
    assert_eq!(as_amy("/api/board?mode=epidural".into()).await.status, 422);
    let ten = as_amy("/api/board?mode=needle_insertion&limit=ten".into()).await;
    assert_eq!(ten.status, 422);
    assert_eq!(ten.json()["error"], "limit `ten` is not a whole number");
    let before = as_amy("/api/sessions?before=yesterday".into()).await;
    assert_eq!(
        before.json()["error"],
        "before `yesterday` is not a whole number"
    );
    let r = common::http(
        addr,
        "POST",
        &format!("/api/sessions/{amy_s}/comments"),
        &[("Cookie", &cookie)],
        Some(r#"{"text":"mine"}"#),
    )
    .await;
    assert_eq!(r.status, 403, "trainees do not comment");

    // An instructor of Year 2 sees ben and comments; amy is out of reach.
    let token = server.instructor_token("ida", &["Year 2"]).await;
    let bearer = format!("Bearer {token}");
    let as_ida = |method: &'static str, path: String, body: Option<&'static str>| {
        let bearer = bearer.clone();
        async move { common::http(addr, method, &path, &[("Authorization", &bearer)], body).await }
    };
    assert_eq!(
        as_ida("GET", format!("/api/trainees/{amy}"), None)
            .await
            .status,
        404
    );
    assert_eq!(
        as_ida("GET", format!("/api/sessions/{amy_s}"), None)
            .await
            .status,
        404
    );
    let trainees = as_ida("GET", "/api/trainees".into(), None).await.json();
    assert_eq!(trainees.as_array().unwrap().len(), 1);
    assert_eq!(trainees[0]["name"], "ben");
    assert_eq!(trainees[0]["attempts"], 1);
    assert_eq!(
        as_ida("GET", "/api/trainees?cohort=Year%201".into(), None)
            .await
            .status,
        404
    );
    let r = as_ida(
        "POST",
        format!("/api/sessions/{ben_s}/comments"),
        Some(r#"{"text":"  steady hands  "}"#),
    )
    .await;
    assert_eq!(r.status, 201);
    assert_eq!(r.json()["text"], "steady hands");
    assert_eq!(
        as_ida(
            "POST",
            format!("/api/sessions/{ben_s}/comments"),
            Some(r#"{"text":""}"#)
        )
        .await
        .status,
        422
    );
    let r = as_ida(
        "PUT",
        format!("/api/sessions/{ben_s}/reference"),
        Some(r#"{"reference":true}"#),
    )
    .await;
    assert_eq!(r.status, 200);
    let detail = as_ida("GET", format!("/api/sessions/{ben_s}"), None)
        .await
        .json();
    assert_eq!(detail["reference"], true);
    assert_eq!(detail["comments"][0]["instructor"], "ida");
    assert_eq!(detail["difficulty"], "guided");
    let refs = as_ida("GET", "/api/references?mode=needle_insertion".into(), None)
        .await
        .json();
    assert_eq!(refs.as_array().unwrap().len(), 1);
    assert_eq!(refs[0]["comments"], 1);
    // A reference of another cohort stays out of amy's reach; one of her own comes in.
    assert_eq!(
        as_amy("/api/references".into()).await.json(),
        serde_json::json!([])
    );
    assert_eq!(as_amy(format!("/api/sessions/{ben_s}")).await.status, 404);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sign_in_sign_out_and_the_limiter() {
    let server = common::Server::review_only().await;
    let addr = server.addr;
    let phc = tuohy_server::auth::hash_password("the right password").unwrap();
    server
        .app
        .store()
        .add_instructor("ida", &phc, &["Year 1".into()])
        .unwrap();
    let sign_in = |name: &'static str, password: &'static str| async move {
        let body = serde_json::json!({"name": name, "password": password}).to_string();
        common::http(addr, "POST", "/api/auth/sign-in", &[], Some(&body)).await
    };
    let ok = sign_in("ida", "the right password").await;
    assert_eq!(ok.status, 200);
    let cookie = ok
        .headers
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case("set-cookie"))
        .unwrap()
        .1
        .clone();
    assert!(
        cookie.contains("HttpOnly; SameSite=Strict; Path=/; Max-Age=43200")
            && !cookie.contains("Secure"),
        "{cookie}"
    );
    let body = ok.json();
    assert_eq!(body["instructor"]["cohorts"], serde_json::json!(["Year 1"]));
    let expires = body["expires_at_s"].as_f64().unwrap();
    assert!((expires - tuohy_server::store::now_s() - 12.0 * 3600.0).abs() < 60.0);
    let cookie = ok.cookie("tuohy_session");
    let me = common::http(addr, "GET", "/api/auth/me", &[("Cookie", &cookie)], None).await;
    assert_eq!(me.json()["instructor"]["name"], "ida");
    let out = common::http(
        addr,
        "POST",
        "/api/auth/sign-out",
        &[("Cookie", &cookie)],
        None,
    )
    .await;
    assert_eq!(out.status, 204);
    let me = common::http(addr, "GET", "/api/auth/me", &[("Cookie", &cookie)], None).await;
    assert_eq!(me.status, 401, "the token is revoked");

    let wrong = sign_in("ida", "the wrong password").await;
    assert_eq!(wrong.status, 401);
    assert_eq!(wrong.json()["code"], "bad_credentials");
    let unknown = sign_in("nobody", "the wrong password").await;
    assert_eq!(
        unknown.json(),
        wrong.json(),
        "the same answer for an unknown name"
    );
    assert_eq!(sign_in("ida", "x").await.status, 401);
    let malformed =
        common::http(addr, "POST", "/api/auth/sign-in", &[], Some("{\"name\":1}")).await;
    assert_eq!(malformed.status, 400);
    // Three failures so far from this address; two more make five.
    for _ in 0..2 {
        assert_eq!(sign_in("ida", "still wrong").await.status, 401);
    }
    let limited = sign_in("ida", "the right password").await;
    assert_eq!(limited.status, 429, "even the right password");
    assert_eq!(limited.json()["code"], "rate_limited");
    let retry: u64 = limited.header("retry-after").unwrap().parse().unwrap();
    assert!((800..=900).contains(&retry), "{retry}");
    server.stop().await;
}

/// A TLS client that trusts `cert` only, for `localhost`.
async fn tls_request(
    addr: std::net::SocketAddr,
    cert: &rcgen::Certificate,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> common::Resp {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut roots = rustls::RootCertStore::empty();
    roots.add(cert.der().clone()).unwrap();
    #[allow(deprecated)] // ring, as the server (see tuohy_server::remote_tls)
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(Arc::new(config));
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let mut tls = connector.connect(name, tcp).await.unwrap();
    tls.write_all(&common::request_bytes(
        method,
        path,
        "localhost",
        headers,
        body,
    ))
    .await
    .unwrap();
    let mut bytes = Vec::new();
    match tokio::time::timeout(
        std::time::Duration::from_secs(10),
        tls.read_to_end(&mut bytes),
    )
    .await
    .unwrap()
    {
        Ok(_) => {}
        // A server that closes without TLS's close_notify has still sent the whole answer.
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {}
        Err(e) => panic!("{e}"),
    }
    common::parse_response(&bytes)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_remote_listener_speaks_tls_serves_boards_and_has_no_live_socket() {
    let dir = temp_dir("tls");
    let cert = common::self_signed(&dir);
    let server = common::Server::review_only().await;
    let phc = tuohy_server::auth::hash_password("the right password").unwrap();
    let store = server.app.store();
    store
        .add_instructor("ida", &phc, &["Year 1".into()])
        .unwrap();
    store
        .import_finished(&[s("amy", "Year 1", 500, MONDAY)])
        .unwrap();
    let tls = tuohy_server::remote_tls(&dir.join("cert.pem"), &dir.join("key.pem"))
        .await
        .unwrap();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let remote = tokio::spawn(tuohy_server::serve_remote(
        server.app.clone(),
        listener,
        Some(tls),
    ));

    assert_eq!(
        tls_request(addr, &cert, "GET", "/api/health", &[], None)
            .await
            .status,
        200
    );
    for (method, path) in [
        ("GET", "/api/live"),
        ("PUT", "/api/station/trainee"),
        ("GET", "/api/station/trainees"),
        ("GET", "/api/device"),
        ("GET", "/metrics"),
    ] {
        let r = tls_request(addr, &cert, method, path, &[], Some(r#"{"name":"amy"}"#)).await;
        assert_eq!(
            r.status, 404,
            "{method} {path} is not on the remote listener"
        );
    }
    let body = r#"{"name":"ida","password":"the right password"}"#;
    let r = tls_request(addr, &cert, "POST", "/api/auth/sign-in", &[], Some(body)).await;
    assert_eq!(r.status, 200);
    let set = r.header("set-cookie").unwrap().to_owned();
    assert!(set.ends_with("; Secure"), "{set}");
    let bearer = format!("Bearer {}", r.json()["token"].as_str().unwrap());
    let board = tls_request(
        addr,
        &cert,
        "GET",
        "/api/board?mode=needle_insertion",
        &[("Authorization", &bearer)],
        None,
    )
    .await;
    assert_eq!(board.status, 200);
    let board = board.json();
    assert_eq!(board["cohort"], "Year 1");
    assert_eq!(board["top"][0]["display"], "amy");
    assert_eq!(
        board["window"],
        serde_json::json!([]),
        "no window for instructors"
    );
    assert_eq!(
        tls_request(
            addr,
            &cert,
            "GET",
            "/api/board?mode=needle_insertion",
            &[],
            None
        )
        .await
        .status,
        401
    );
    // The station's cookie means nothing on the remote listener.
    let station = server.station_cookie("amy", None).await;
    let r = tls_request(
        addr,
        &cert,
        "GET",
        "/api/auth/me",
        &[("Cookie", &station)],
        None,
    )
    .await;
    assert_eq!(r.status, 401);
    server.stop().await; // cancels the app: the remote listener stops too
    tokio::time::timeout(std::time::Duration::from_secs(10), remote)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_remote_host_check_takes_its_configured_names_or_any() {
    use tower::ServiceExt as _;
    let get = |app: tuohy_server::App, host: &'static str| async move {
        let req = axum::http::Request::get("/api/health")
            .header("Host", host)
            .body(axum::body::Body::empty())
            .unwrap();
        tuohy_server::remote_router(app, true)
            .oneshot(req)
            .await
            .unwrap()
            .status()
    };
    let open = common::Server::review_only().await;
    assert_eq!(
        get(open.app.clone(), "review.example").await,
        200,
        "any Host by default"
    );
    open.stop().await;
    let named = common::Server::review_only_with(|c| {
        c.remote.allowed_hosts = vec!["review.example".into()];
    })
    .await;
    assert_eq!(get(named.app.clone(), "review.example:8443").await, 200);
    assert_eq!(get(named.app.clone(), "evil.example").await, 403);
    named.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_remote_listener_closes_a_connection_that_trickles_its_headers() {
    use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
    let server = common::Server::review_only().await;
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let remote = tokio::spawn(tuohy_server::serve_remote(
        server.app.clone(),
        listener,
        None,
    ));
    let mut tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    // A request line and one header, and never the blank line that ends the headers.
    tcp.write_all(b"GET /api/health HTTP/1.1\r\nHost: review.example\r\n")
        .await
        .unwrap();
    let t0 = std::time::Instant::now();
    let mut buf = [0u8; 256];
    let header_timeout = std::time::Duration::from_secs_f64(
        tuohy_server::Config::defaults()
            .remote
            .connections
            .header_timeout_s,
    );
    let read = tokio::time::timeout(
        header_timeout + std::time::Duration::from_secs(5),
        tcp.read(&mut buf),
    )
    .await
    .expect("the connection is closed, not held open");
    let waited = t0.elapsed();
    assert!(
        matches!(read, Ok(0) | Err(_)),
        "closed without an answer, got {read:?}"
    );
    assert!(
        waited + std::time::Duration::from_millis(500) >= header_timeout,
        "closed after {waited:?}, not before the timeout"
    );
    // The listener still serves everyone else.
    let mut ok = tokio::net::TcpStream::connect(addr).await.unwrap();
    ok.write_all(b"GET /api/health HTTP/1.1\r\nHost: review.example\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut answer = Vec::new();
    ok.read_to_end(&mut answer).await.unwrap();
    assert!(
        answer.starts_with(b"HTTP/1.1 200"),
        "{}",
        String::from_utf8_lossy(&answer)
    );
    server.stop().await;
    tokio::time::timeout(std::time::Duration::from_secs(10), remote)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}
