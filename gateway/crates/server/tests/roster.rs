//! Rosters in a real server: instructors add cohorts and place trainees in them, every change is
//! logged with who and when, and the station can neither move a trainee nor start a cohort.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::{Server, http};

async fn put_station_trainee(server: &Server, body: serde_json::Value) -> common::Resp {
    http(
        server.addr,
        "PUT",
        "/api/station/trainee",
        &[],
        Some(&body.to_string()),
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_instructor_keeps_the_roster_and_the_station_cannot_change_it() {
    let server = Server::review_only().await;
    let ida = server.instructor_token("ida", &["Year 1"]).await;
    let una = server.instructor_token("una", &["Year 2"]).await;
    let auth = |t: &str| format!("Bearer {t}");
    let (ida, una) = (auth(&ida), auth(&una));

    // A new trainee joins a cohort of the roster at the station; a typo is refused with the
    // roster's names, and nobody is created.
    let r = put_station_trainee(
        &server,
        serde_json::json!({"name": "amy", "cohort": "Yera 1"}),
    )
    .await;
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    let message = r.json()["error"].as_str().unwrap().to_owned();
    assert!(
        message.contains("no cohort Yera 1 in the roster (it has Year 1, Year 2, unassigned)"),
        "{message}"
    );
    assert!(server.app.store().all_trainees().unwrap().is_empty());
    server.station_cookie("amy", Some("Year 1")).await;
    server.station_cookie("bob", None).await;

    // The station cannot move amy; signing her in with her own cohort is fine.
    let r = put_station_trainee(
        &server,
        serde_json::json!({"name": "amy", "cohort": "Year 2"}),
    )
    .await;
    assert_eq!(r.status, 403);
    assert!(
        r.json()["error"]
            .as_str()
            .unwrap()
            .contains("only an instructor places a trainee"),
        "{:?}",
        r.json()
    );
    server.station_cookie("amy", Some("Year 1")).await;
    let trainees = server.app.store().all_trainees().unwrap();
    let id = |n: &str| trainees.iter().find(|t| t.name == n).unwrap().id;
    let cohort = |n: &str| {
        server
            .app
            .store()
            .all_trainees()
            .unwrap()
            .into_iter()
            .find(|t| t.name == n)
            .unwrap()
            .cohort
    };
    assert_eq!(
        (cohort("amy"), cohort("bob")),
        ("Year 1".into(), "unassigned".into())
    );

    // una adds a cohort and reviews it at once; the name is taken the second time.
    let post = |who: &str, body: &str| {
        let who = who.to_owned();
        let body = body.to_owned();
        let addr = server.addr;
        async move {
            http(
                addr,
                "POST",
                "/api/cohorts",
                &[("Authorization", &who)],
                Some(&body),
            )
            .await
        }
    };
    let r = post(&una, r#"{"name": "Year 2 nights"}"#).await;
    assert_eq!(r.status, 201, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.json(), serde_json::json!(["Year 2", "Year 2 nights"]));
    assert_eq!(post(&una, r#"{"name": "Year 2 nights"}"#).await.status, 409);
    assert_eq!(post(&una, r#"{"name": ""}"#).await.status, 422);
    assert_eq!(post(&una, r#"{"title": "x"}"#).await.status, 400);
    // The cohorts una may see include the new one without signing in again.
    let r = http(
        server.addr,
        "GET",
        "/api/cohorts",
        &[("Authorization", &una)],
        None,
    )
    .await;
    assert_eq!(r.json(), serde_json::json!(["Year 2", "Year 2 nights"]));

    let place = |who: &str, trainee: i64, cohort: &str| {
        let who = who.to_owned();
        let body = serde_json::json!({ "cohort": cohort }).to_string();
        let addr = server.addr;
        async move {
            http(
                addr,
                "PUT",
                &format!("/api/trainees/{trainee}/cohort"),
                &[("Authorization", &who)],
                Some(&body),
            )
            .await
        }
    };
    // una places bob (unassigned) in her new cohort: logged with who and when.
    let before = tuohy_server::store::now_s();
    let r = place(&una, id("bob"), "Year 2 nights").await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let change = r.json();
    assert_eq!(
        (
            change["from"].as_str(),
            change["to"].as_str(),
            change["by"].as_str()
        ),
        (Some("unassigned"), Some("Year 2 nights"), Some("una"))
    );
    assert!(change["at_s"].as_f64().unwrap() >= before);
    assert_eq!(cohort("bob"), "Year 2 nights");
    // The same again changes nothing and logs nothing.
    assert_eq!(place(&una, id("bob"), "Year 2 nights").await.status, 204);
    // amy, of ida's cohort, is not within una's reach: 404 whatever una guesses, so the roster
    // tells her neither amy's name nor her cohort; ida may not put amy in a cohort she does not
    // review.
    for guess in ["Year 1", "Year 2", "Year 9"] {
        let r = place(&una, id("amy"), guess).await;
        assert_eq!(r.status, 404, "{guess}");
        assert_eq!(r.json()["error"], format!("no trainee {}", id("amy")));
    }
    let r = place(&ida, id("amy"), "Year 2").await;
    assert_eq!(r.status, 403);
    assert_eq!(r.json()["error"], "ida does not review the cohort Year 2");
    assert_eq!(place(&ida, id("amy"), "Year 9").await.status, 404);
    assert_eq!(place(&ida, 9999, "Year 1").await.status, 404);
    assert_eq!(cohort("amy"), "Year 1");
    // A trainee places nobody.
    let amy = server.station_cookie("amy", None).await;
    let r = http(
        server.addr,
        "PUT",
        &format!("/api/trainees/{}/cohort", id("bob")),
        &[("Cookie", &amy)],
        Some(r#"{"cohort": "Year 1"}"#),
    )
    .await;
    assert_eq!(r.status, 403);
    // A sign-in the roster refuses leaves the station's trainee signed in as they were.
    let r = http(
        server.addr,
        "PUT",
        "/api/station/trainee",
        &[("Cookie", &amy)],
        Some(r#"{"name": "amy", "cohort": "Year 2"}"#),
    )
    .await;
    assert_eq!(r.status, 403);
    let me = http(
        server.addr,
        "GET",
        "/api/auth/me",
        &[("Cookie", &amy)],
        None,
    )
    .await;
    assert_eq!(me.status, 200, "amy is still signed in");

    // An unassigned trainee is in every instructor's list and page, to be placed; once placed,
    // only in their instructors'.
    server.station_cookie("cy", None).await;
    let listed = |who: &str| {
        let who = who.to_owned();
        let addr = server.addr;
        async move {
            let r = http(
                addr,
                "GET",
                "/api/trainees",
                &[("Authorization", &who)],
                None,
            )
            .await;
            let mut names: Vec<String> = r
                .json()
                .as_array()
                .unwrap()
                .iter()
                .map(|t| t["name"].as_str().unwrap().to_owned())
                .collect();
            names.sort();
            names
        }
    };
    assert_eq!(listed(&ida).await, ["amy", "cy"]);
    assert_eq!(listed(&una).await, ["bob", "cy"]);
    let cy = server
        .app
        .store()
        .all_trainees()
        .unwrap()
        .into_iter()
        .find(|t| t.name == "cy")
        .unwrap()
        .id;
    let page = |who: &str, id: i64| {
        let who = who.to_owned();
        let addr = server.addr;
        async move {
            http(
                addr,
                "GET",
                &format!("/api/trainees/{id}"),
                &[("Authorization", &who)],
                None,
            )
            .await
            .status
        }
    };
    assert_eq!((page(&ida, cy).await, page(&una, cy).await), (200, 200));
    assert_eq!(place(&ida, cy, "Year 1").await.status, 200);
    assert_eq!((page(&ida, cy).await, page(&una, cy).await), (200, 404));
    assert_eq!(listed(&una).await, ["bob"]);

    // bob's page shows the change to una, who now reviews him.
    let r = http(
        server.addr,
        "GET",
        &format!("/api/trainees/{}", id("bob")),
        &[("Authorization", &una)],
        None,
    )
    .await;
    assert_eq!(r.status, 200);
    assert_eq!(r.json()["cohort_changes"], serde_json::json!([change]));
    server.stop().await;
}
