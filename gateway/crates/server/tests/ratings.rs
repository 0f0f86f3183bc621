//! Issue 17's ratings against real SQLite and real HTTP: an instructor rates an attempt of their
//! cohort on the mode's checklist, replaces their own rating, a second instructor adds a second;
//! the refusals (a trainee, another cohort, no such session, bad bodies); the trainee reads the
//! ratings of their own attempts on their page; the cohort's agreement.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use tuohy_server::store::{FinishedSession, Scope, SessionFilter};

/// The needle insertion checklist's items, in order.
const INSERTION: [&str; 10] = [
    "reach_skin",
    "puncture_fat",
    "achieve_muscle",
    "pressure_muscle",
    "reach_interspinous",
    "pressure_interspinous",
    "pass_flavum",
    "pressure_flavum",
    "achieve_epidural_space",
    "pressure_epidural",
];

fn finished(trainee: &str, cohort: &str, at: f64) -> FinishedSession {
    FinishedSession {
        trainee: trainee.into(),
        cohort: cohort.into(),
        started_at_s: at,
        duration_s: 60.0,
        score: 800,
        attempt_outcome: Some("success".into()),
        recording: format!("{trainee}-{at}.mcap"),
        ..FinishedSession::default()
    }
}

/// A rating body: every insertion item, the first `done` of them done.
fn body(done: usize, global: i64, comment: &str) -> String {
    let checklist: Vec<serde_json::Value> = INSERTION
        .iter()
        .enumerate()
        .map(|(i, item)| serde_json::json!({"item": item, "done": i < done}))
        .collect();
    serde_json::json!({"checklist": checklist, "global": global, "comment": comment}).to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn instructors_rate_attempts_of_their_cohort_and_see_their_agreement() {
    let server = common::Server::review_only().await;
    let addr = server.addr;
    let store = server.app.store();
    store
        .import_finished(&[
            finished("amy", "Year 1", 10.0),
            finished("amy", "Year 1", 20.0),
            finished("amy", "Year 1", 30.0),
            finished("ben", "Year 2", 40.0),
        ])
        .unwrap();
    let all = Scope::Cohorts(vec!["Year 1".into(), "Year 2".into()]);
    let mut sessions: Vec<i64> = store
        .find_sessions(
            &SessionFilter {
                limit: 10,
                ..Default::default()
            },
            &all,
        )
        .unwrap()
        .iter()
        .map(|s| s.session.id)
        .collect();
    sessions.reverse(); // oldest first
    let [a1, a2, a3, ben_s] = sessions[..] else {
        panic!("{sessions:?}")
    };
    let ida = format!(
        "Bearer {}",
        server.instructor_token("ida", &["Year 1"]).await
    );
    let jo = format!(
        "Bearer {}",
        server.instructor_token("jo", &["Year 1"]).await
    );
    let call = |who: String, method: &'static str, path: String, body: Option<String>| async move {
        let auth = [("Authorization", who.as_str())];
        let headers: &[(&str, &str)] = if who.is_empty() { &[] } else { &auth };
        common::http(addr, method, &path, headers, body.as_deref()).await
    };

    // Nobody signed in: 401 for all three routes.
    for (method, path) in [
        ("GET", format!("/api/sessions/{a1}/ratings")),
        ("PUT", format!("/api/sessions/{a1}/rating")),
        ("GET", "/api/cohorts/Year%201/agreement".to_owned()),
    ] {
        let r = call(String::new(), method, path.clone(), Some(body(1, 3, ""))).await;
        assert_eq!(r.status, 401, "{method} {path}");
    }

    // The checklist comes with the (still empty) ratings.
    let r = call(
        ida.clone(),
        "GET",
        format!("/api/sessions/{a1}/ratings"),
        None,
    )
    .await;
    assert_eq!(r.status, 200);
    let v = r.json();
    assert_eq!(v["mode"], "needle_insertion");
    let items: Vec<&str> = v["checklist"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["id"].as_str().unwrap())
        .collect();
    assert_eq!(items, INSERTION);
    assert_eq!(v["checklist"][0]["step"], "epidural_insertion");
    assert_eq!(v["checklist"][0]["name"], "Reach skin tissue");
    assert_eq!(v["ratings"], serde_json::json!([]));

    // ida rates a1: 201; rating it again replaces hers: 200.
    let r = call(
        ida.clone(),
        "PUT",
        format!("/api/sessions/{a1}/rating"),
        Some(body(10, 3, "  steady  ")),
    )
    .await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    let first = r.json();
    assert_eq!(first["instructor"], "ida");
    assert_eq!(first["comment"], "steady");
    assert_eq!(first["checklist"].as_array().unwrap().len(), 10);
    let r = call(
        ida.clone(),
        "PUT",
        format!("/api/sessions/{a1}/rating"),
        Some(body(8, 4, "")),
    )
    .await;
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["created_at_s"], first["created_at_s"]);
    // jo has not rated a1: ida's rating is withheld from him (each rates independently), on the
    // session's ratings and on the trainee's page alike.
    let v = call(
        jo.clone(),
        "GET",
        format!("/api/sessions/{a1}/ratings"),
        None,
    )
    .await
    .json();
    assert_eq!(
        (v["ratings"].clone(), v["withheld"].clone()),
        (serde_json::json!([]), serde_json::json!(1))
    );
    let amy_id = server
        .app
        .store()
        .all_trainees()
        .unwrap()
        .into_iter()
        .find(|t| t.name == "amy")
        .unwrap()
        .id;
    let page = call(jo.clone(), "GET", format!("/api/trainees/{amy_id}"), None)
        .await
        .json();
    assert_eq!(page["ratings"], serde_json::json!([]));
    // The checklist is stored in its order, whatever the body's.
    let mut reversed: serde_json::Value = serde_json::from_str(&body(8, 4, "")).unwrap();
    reversed["checklist"].as_array_mut().unwrap().reverse();
    let r = call(
        jo.clone(),
        "PUT",
        format!("/api/sessions/{a1}/rating"),
        Some(reversed.to_string()),
    )
    .await;
    assert_eq!(r.status, 201);
    assert_eq!(r.json()["checklist"][0]["item"], "reach_skin");
    let v = call(
        ida.clone(),
        "GET",
        format!("/api/sessions/{a1}/ratings"),
        None,
    )
    .await
    .json();
    let who: Vec<(&str, i64)> = v["ratings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["instructor"].as_str().unwrap(),
                r["global"].as_i64().unwrap(),
            )
        })
        .collect();
    assert_eq!(who, [("ida", 4), ("jo", 4)]);

    // The refusals, each with its sentence.
    let refused = |who: &String, path: String, body: String| {
        let who = who.clone();
        async move {
            let r = call(who, "PUT", path, Some(body)).await;
            (
                r.status,
                r.json()["error"].as_str().unwrap_or("").to_owned(),
            )
        }
    };
    let on_a2 = format!("/api/sessions/{a2}/rating");
    assert_eq!(
        refused(&ida, on_a2.clone(), body(3, 6, "")).await,
        (422, "the global rating `6` is not 1 to 5".into())
    );
    assert_eq!(refused(&ida, on_a2.clone(), body(3, 0, "")).await.0, 422);
    let mut unknown: serde_json::Value = serde_json::from_str(&body(3, 3, "")).unwrap();
    unknown["checklist"][0]["item"] = "fix_catheter".into();
    assert_eq!(
        refused(&ida, on_a2.clone(), unknown.to_string()).await,
        (
            422,
            "`fix_catheter` is not an item of the needle_insertion checklist".into()
        )
    );
    let mut short: serde_json::Value = serde_json::from_str(&body(3, 3, "")).unwrap();
    short["checklist"].as_array_mut().unwrap().pop();
    assert_eq!(
        refused(&ida, on_a2.clone(), short.to_string()).await,
        (
            422,
            "the checklist lacks `pressure_epidural`: mark every item done or not".into()
        )
    );
    let mut twice: serde_json::Value = serde_json::from_str(&body(3, 3, "")).unwrap();
    twice["checklist"][1]["item"] = "reach_skin".into();
    assert_eq!(
        refused(&ida, on_a2.clone(), twice.to_string()).await,
        (422, "the checklist marks `reach_skin` twice".into())
    );
    assert_eq!(
        refused(&ida, on_a2.clone(), body(3, 3, &"x".repeat(2001))).await,
        (422, "a rating's comment has at most 2000 characters".into())
    );
    assert_eq!(
        refused(&ida, on_a2.clone(), body(3, 3, "a\u{1b}[2J")).await,
        (
            422,
            "a rating's comment may not contain the control character U+001B".into()
        )
    );
    let (status, error) = refused(&ida, on_a2.clone(), r#"{"global": 3}"#.into()).await;
    assert_eq!(status, 400);
    assert!(error.starts_with("the body must be"), "{error}");
    assert_eq!(
        refused(
            &ida,
            on_a2.clone(),
            r#"{"checklist": [], "global": 3, "extra": 1}"#.into()
        )
        .await
        .0,
        400
    );
    // Another cohort's session is out of reach, as if it did not exist; so is one that does not.
    assert_eq!(
        refused(
            &ida,
            format!("/api/sessions/{ben_s}/rating"),
            body(3, 3, "")
        )
        .await
        .0,
        404
    );
    assert_eq!(
        refused(&ida, "/api/sessions/9999/rating".into(), body(3, 3, "")).await,
        (404, "no session 9999".into())
    );
    assert_eq!(
        refused(&ida, "/api/sessions/x/rating".into(), body(3, 3, ""))
            .await
            .0,
        400
    );
    assert_eq!(
        call(
            ida.clone(),
            "GET",
            format!("/api/sessions/{ben_s}/ratings"),
            None
        )
        .await
        .status,
        404
    );
    // None of the refusals was kept.
    assert!(store.ratings_of(a2).unwrap().is_empty());

    // A trainee may not rate, and reads the ratings of their own attempts only.
    let amy = server.station_cookie("amy", None).await;
    let as_amy = |method: &'static str, path: String, body: Option<String>| {
        let amy = amy.clone();
        async move { common::http(addr, method, &path, &[("Cookie", &amy)], body.as_deref()).await }
    };
    let r = as_amy(
        "PUT",
        format!("/api/sessions/{a1}/rating"),
        Some(body(3, 3, "")),
    )
    .await;
    assert_eq!(r.status, 403);
    assert_eq!(r.json()["error"], "only instructors rate attempts");
    let r = as_amy("GET", format!("/api/sessions/{a1}/ratings"), None).await;
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["ratings"].as_array().unwrap().len(), 2);
    assert_eq!(
        as_amy("GET", "/api/cohorts/Year%201/agreement".into(), None)
            .await
            .status,
        403
    );
    // Another cohort's attempt is out of her reach.
    assert_eq!(
        as_amy("GET", format!("/api/sessions/{ben_s}/ratings"), None)
            .await
            .status,
        404
    );

    // Two more attempts rated by both: (4, 4) above, (2, 3), (5, 1); a3 by ida only.
    for (who, session, done, global) in [(&ida, a2, 10, 2), (&jo, a2, 9, 3), (&ida, a3, 10, 5)] {
        let r = call(
            who.clone(),
            "PUT",
            format!("/api/sessions/{session}/rating"),
            Some(body(done, global, "")),
        )
        .await;
        assert_eq!(r.status, 201);
    }

    // The trainee's page shows each attempt's ratings.
    let trainee_id = store.all_trainees().unwrap()[0].id;
    let page = as_amy("GET", format!("/api/trainees/{trainee_id}"), None)
        .await
        .json();
    let rated: Vec<(i64, &str)> = page["ratings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["session_id"].as_i64().unwrap(),
                r["instructor"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        rated,
        [
            (a1, "ida"),
            (a1, "jo"),
            (a2, "ida"),
            (a2, "jo"),
            (a3, "ida")
        ]
    );

    // Agreement over a1 (4, 4) and a2 (2, 3): exact 1/2, within one 2/2.
    let r = call(
        ida.clone(),
        "GET",
        "/api/cohorts/Year%201/agreement".into(),
        None,
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    assert_eq!(v["cohort"], "Year 1");
    assert_eq!(v["n"], 2);
    assert_eq!(v["exact"], 0.5);
    assert_eq!(v["within_one"], 1.0);
    // Quadratic kappa of (4, 4), (2, 3): observed (0 + 1) / 16 / 2 = 1/32; the marginals
    // {2, 4} and {3, 4} a half each give an expected (1 + 4 + 1 + 0) / 4 / 16 = 6/64, so
    // kappa = 1 - (1/32) / (6/64) = 2/3.
    assert!(
        (v["kappa_quadratic"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12,
        "{v}"
    );
    let items = v["items"].as_array().unwrap();
    assert_eq!(items.len(), 10);
    assert_eq!(
        items[0],
        serde_json::json!({"item": "reach_skin", "n": 2, "agreement": 1.0})
    );
    // a1: ida 8 done, jo 8 done; a2: ida 10, jo 9: they differ on the tenth only.
    assert_eq!(items[8]["agreement"], 1.0);
    assert_eq!(items[9]["agreement"], 0.5);
    // Another cohort's agreement is out of reach; an empty one of theirs is all nulls.
    assert_eq!(
        call(
            ida.clone(),
            "GET",
            "/api/cohorts/Year%202/agreement".into(),
            None
        )
        .await
        .status,
        404
    );
    let jane = format!(
        "Bearer {}",
        server.instructor_token("jane", &["Year 2"]).await
    );
    let v = call(jane, "GET", "/api/cohorts/Year%202/agreement".into(), None)
        .await
        .json();
    assert_eq!(
        v,
        serde_json::json!({"cohort": "Year 2", "n": 0, "exact": null, "within_one": null,
            "kappa_quadratic": null, "items": []})
    );
    // A reference attempt of her cohort is another trainee's to see, not how it was rated.
    store.set_reference(a1, true).unwrap();
    let cat = server.station_cookie("cat", Some("Year 1")).await;
    let as_cat = |path: String| {
        let cat = cat.clone();
        async move { common::http(addr, "GET", &path, &[("Cookie", &cat)], None).await }
    };
    assert_eq!(as_cat(format!("/api/sessions/{a1}")).await.status, 200);
    assert_eq!(
        as_cat(format!("/api/sessions/{a1}/ratings")).await.status,
        404
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_describes_the_rating_routes() {
    let server = common::Server::review_only().await;
    let r = common::http(server.addr, "GET", "/api/openapi.json", &[], None).await;
    let v = r.json();
    assert!(v["paths"]["/api/sessions/{id}/ratings"]["get"].is_object());
    assert!(v["paths"]["/api/sessions/{id}/rating"]["put"]["responses"]["422"].is_object());
    assert!(v["paths"]["/api/cohorts/{cohort}/agreement"]["get"].is_object());
    assert!(v["components"]["schemas"]["Agreement"]["properties"]["kappa_quadratic"].is_object());
    server.stop().await;
}
