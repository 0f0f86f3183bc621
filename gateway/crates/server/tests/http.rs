//! The HTTP routes without a network (tower's oneshot), and the command decoder's robustness.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use proptest::prelude::*;
use tower::ServiceExt;

/// A GET of `uri` on a server of its own with the simulated device.
async fn get(uri: &str, host: &str) -> (StatusCode, String) {
    let server = common::Server::start().await;
    let answer = ask(&server.app, uri, host).await;
    server.stop().await;
    answer
}

/// A GET of `uri` through `app`'s router, without a network.
async fn ask(app: &tuohy_server::App, uri: &str, host: &str) -> (StatusCode, String) {
    let resp = tuohy_server::router(app.clone())
        .oneshot(
            Request::get(uri)
                .header("Host", host)
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    let status = resp.status();
    let body = axum::body::to_bytes(resp.into_body(), 1 << 20)
        .await
        .unwrap();
    (status, String::from_utf8(body.to_vec()).unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_device_and_metrics_answer() {
    let (s, body) = get("/api/health", "127.0.0.1:8080").await;
    assert_eq!(s, StatusCode::OK);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["status"], "ok");
    assert_eq!(v["protocol"], 1);
    assert_eq!(v["device"], "sim");
    let (s, body) = get("/api/device", "localhost").await;
    assert_eq!(s, StatusCode::OK);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["device"]["nominal_max_force_n"], 3.3);
    let (s, body) = get("/metrics", "localhost:8080").await;
    assert_eq!(s, StatusCode::OK);
    assert!(body.contains("# TYPE tuohy_servo_period_seconds histogram"));
    assert!(body.contains("tuohy_servo_late_ticks_total "));
    assert!(body.contains("tuohy_live_clients 0"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_patient_preview_and_its_422s() {
    let (s, body) = get(
        "/api/patient?weight_kg=58.2&height_m=1.72&age_years=19",
        "localhost",
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert!((v["scale_factor"].as_f64().unwrap() - 1.095).abs() < 0.0005);
    assert!((v["dse_mm"].as_f64().unwrap() - 46.0).abs() < 0.05);
    let (s, body) = get(
        "/api/patient?weight_kg=20&height_m=1.72&age_years=19",
        "localhost",
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(
        body,
        r#"{"error":"weight_kg 20 is outside the plausible adult range 30-250 kg","code":"invalid"}"#
    );
    let (s, body) = get(
        "/api/patient?weight_kg=heavy&height_m=1.72&age_years=19",
        "localhost",
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(body.contains("weight_kg `heavy` is not a number"));
    let (s, body) = get("/api/patient?weight_kg=70", "localhost").await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(body.contains("height_m is required"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foreign_host_is_refused() {
    let (s, body) = get("/api/health", "evil.example").await;
    assert_eq!(s, StatusCode::FORBIDDEN);
    assert!(body.contains("Host `evil.example` is not this station"));
    let (s, _) = get("/api/health", "[::1]:8080").await;
    assert_eq!(s, StatusCode::OK);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn the_decoder_never_panics_on_any_text(text in ".{0,300}") {
        let _ = tuohy_server::live::decode(&text);
    }

    #[test]
    fn the_decoder_refuses_wrong_types_with_a_sentence(field in "(fitted|pressed|version|role|tool)", value in prop_oneof![Just("1".to_string()), Just("\"x\"".to_string()), Just("null".to_string()), Just("[]".to_string())]) {
        for ty in ["set_syringe", "set_plunger", "hello", "set_tool"] {
            let text = format!("{{\"type\":\"{ty}\",\"{field}\":{value}}}");
            if let Err(e) = tuohy_server::live::decode(&text) {
                prop_assert!(e.starts_with("not a valid message: "));
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_describes_every_route() {
    let (s, body) = get("/api/openapi.json", "localhost").await;
    assert_eq!(s, StatusCode::OK);
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert!(v["openapi"].as_str().unwrap().starts_with("3."));
    for path in [
        "/api/health",
        "/api/device",
        "/api/patient",
        "/metrics",
        "/api/board",
        "/api/trainees",
        "/api/trainees/{id}",
        "/api/cohorts",
        "/api/sessions",
        "/api/sessions/{id}",
        "/api/sessions/{id}/recording",
        "/api/references",
        "/api/exports",
        "/api/auth/me",
        "/api/station/trainees",
    ] {
        assert!(v["paths"][path]["get"].is_object(), "{path} missing");
    }
    let export = &v["paths"]["/api/exports"]["get"];
    for media in ["text/csv", "application/vnd.apache.parquet"] {
        assert!(
            export["responses"]["200"]["content"][media].is_object(),
            "/api/exports' 200 lacks {media}: {export}"
        );
    }
    let params: Vec<&str> = v["paths"]["/api/patient"]["get"]["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(params, ["weight_kg", "height_m", "age_years"]);
    let board = &v["paths"]["/api/board"]["get"]["parameters"];
    let named = |name: &str| {
        board
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .cloned()
            .unwrap_or_else(|| panic!("/api/board has no parameter {name}"))
    };
    assert_eq!(named("mode")["required"], true);
    assert_eq!(named("mode")["in"], "query");
    assert_eq!(named("limit")["required"], false);
    assert_eq!(named("limit")["schema"]["type"], "integer");
    assert!(v["paths"]["/api/patient"]["get"]["responses"]["422"].is_object());
    assert!(v["components"]["schemas"]["PatientView"]["properties"]["dse_mm"].is_object());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_web_app_is_served_with_its_routes_falling_back_to_index() {
    let dir = std::env::temp_dir().join(format!("tuohy-web-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("assets")).unwrap();
    std::fs::write(
        dir.join("index.html"),
        "<!doctype html><title>Tuohy</title>",
    )
    .unwrap();
    std::fs::write(dir.join("assets/app.js"), "console.log(1)").unwrap();
    let web = dir.clone();
    let server = common::Server::start_with(move |c| c.server.web_dir = web).await;
    let fetch = |uri: &'static str| {
        let app = tuohy_server::router(server.app.clone());
        async move {
            let resp = app
                .oneshot(
                    Request::get(uri)
                        .header("Host", "localhost")
                        .body(Body::empty())
                        .unwrap(),
                )
                .await
                .unwrap();
            let status = resp.status();
            let ctype = resp
                .headers()
                .get("content-type")
                .map(|v| v.to_str().unwrap().to_owned())
                .unwrap_or_default();
            let body = axum::body::to_bytes(resp.into_body(), 1 << 20)
                .await
                .unwrap();
            (status, ctype, String::from_utf8(body.to_vec()).unwrap())
        }
    };
    let (s, ct, body) = fetch("/").await;
    assert_eq!(s, StatusCode::OK);
    assert!(ct.starts_with("text/html") && body.contains("<title>Tuohy</title>"));
    let (s, ct, _) = fetch("/assets/app.js").await;
    assert_eq!(s, StatusCode::OK);
    assert!(ct.contains("javascript"), "{ct}");
    let (s, _, body) = fetch("/review/sessions/3").await;
    assert_eq!(s, StatusCode::OK);
    assert!(
        body.contains("<title>Tuohy</title>"),
        "the app's own routes get index.html"
    );
    let (s, _, _) = fetch("/api/health").await;
    assert_eq!(s, StatusCode::OK);
    server.stop().await;
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_review_only_server_runs_no_station_and_says_so() {
    let server = common::Server::review_only().await;
    let ask = |uri| ask(&server.app, uri, "localhost");
    let (s, body) = ask("/api/health").await;
    assert_eq!(s, StatusCode::OK, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (v["status"].as_str(), v["device"].as_str()),
        (Some("ok"), Some("none"))
    );
    for uri in [
        "/api/device",
        "/metrics",
        "/api/patient?weight_kg=70&height_m=1.7&age_years=30",
    ] {
        let (s, body) = ask(uri).await;
        assert_eq!(s, StatusCode::SERVICE_UNAVAILABLE, "{uri}: {body}");
        assert!(body.contains("runs no station"), "{uri}: {body}");
    }
    // The review routes are there: they ask who is asking.
    let (s, body) = ask("/api/trainees").await;
    assert_eq!(s, StatusCode::UNAUTHORIZED, "{body}");
    // The live socket is refused before it is upgraded.
    let err = tokio_tungstenite::connect_async(server.url())
        .await
        .unwrap_err();
    match err {
        tokio_tungstenite::tungstenite::Error::Http(r) => {
            assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE)
        }
        other => panic!("{other}"),
    }
    server.stop().await;
}
