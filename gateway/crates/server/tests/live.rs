//! `/api/live` against a real server on an ephemeral port with the simulated device, through a
//! real WebSocket client: a whole session, and every refusal.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::time::Duration;

use common::{
    Next, Server, connect, hello, next, next_msg, send, session_target_y, wait_event, wait_for,
};
use futures_util::SinkExt;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tuohy_protocol::{
    ClientMessage, EventKind, PatientSpec, Role, ServerMessage, SessionOptions, close,
};

fn start_session() -> ClientMessage {
    ClientMessage::StartSession {
        trainee: "resident-07".into(),
        patient: PatientSpec {
            weight_kg: 70.0,
            height_m: 1.70,
            age_years: 30.0,
        },
        mode: "needle_insertion".into(),
        options: SessionOptions {
            seed: Some(3),
            ..SessionOptions::default()
        },
    }
}

/// The hand's target `depth_mm` along the midline channel at the interspace whose centre on the
/// skin is `y0`: 12.5 degrees cephalad, the middle of the target angle, where the spine's bone
/// leaves the way open to the epidural space (straight down, the spinous process below stops the
/// needle).
fn target(y0: f64, depth_mm: f64) -> ClientMessage {
    let tilt = 12.5f64.to_radians();
    ClientMessage::HandTarget {
        position_mm: [0.0, y0 + depth_mm * tilt.sin(), -depth_mm * tilt.cos()],
        vertical_deg: 12.5,
        horizontal_deg: 0.0,
        buttons: 0,
    }
}

async fn welcomed(ws: &mut common::Ws, role: Role) {
    send(ws, &hello(role)).await;
    assert!(matches!(
        next_msg(ws).await,
        ServerMessage::Welcome {
            version: 1,
            rate_hz: 120,
            ..
        }
    ));
    assert!(matches!(next_msg(ws).await, ServerMessage::Snapshot { .. }));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_shows_the_layers_in_order_the_loss_of_resistance_and_its_end() {
    let server = Server::start().await;
    let mut ws = connect(&server.url()).await;
    welcomed(&mut ws, Role::Control).await;
    send(&mut ws, &start_session()).await;
    let y0 = session_target_y(&mut ws, 3.0).await;

    // The hand comes down through the skin along the midline channel at 10 mm/s, past the
    // epidural space.
    let dse = 42.0 * (0.625 + (1.1 * 70.0 / (1.7 * 1.7) - 0.1 * 30.0) / 42.0);
    let mut entered = Vec::new();
    let mut lor = None;
    let mut states = 0;
    let mut depth = -5.0;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    while depth < dse + 6.0 {
        tick.tick().await;
        depth += 0.1;
        send(&mut ws, &target(y0, depth)).await;
        while let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(
            Duration::from_millis(0),
            futures_util::StreamExt::next(&mut ws),
        )
        .await
        {
            match serde_json::from_str::<ServerMessage>(&t).unwrap() {
                ServerMessage::Event { event } if event.kind == EventKind::EnteredLayer => {
                    entered.push(event.layer.unwrap())
                }
                ServerMessage::Event { event } if event.kind == EventKind::LossOfResistance => {
                    lor = Some(event.depth_mm)
                }
                ServerMessage::State { sample, recent, .. } => {
                    states += 1;
                    assert!(recent.dt_ms.len() == recent.depth_mm.len());
                    assert!(
                        sample
                            .rendered_force_n
                            .iter()
                            .map(|f| f * f)
                            .sum::<f64>()
                            .sqrt()
                            <= 3.3 + 1e-9
                    );
                }
                ServerMessage::Error { code, message } => panic!("{code}: {message}"),
                _ => {}
            }
        }
    }
    let order = [
        "skin",
        "fat",
        "supraspinous_ligament",
        "interspinous_ligament",
        "ligamentum_flavum",
        "epidural_space",
    ];
    assert!(entered.len() >= 6, "{entered:?}");
    assert_eq!(&entered[..6], order);
    let at = lor.expect("a loss of resistance");
    assert!((at - dse).abs() < 0.5, "LOR at {at} mm, DSE {dse}");
    assert!(states > 300, "{states} state frames in about 6 s at 120 Hz");

    send(&mut ws, &ClientMessage::EndSession {}).await;
    let event = wait_event(&mut ws, 3.0, EventKind::SessionEnded).await;
    assert!(event.detail.ends_with("ended"), "{}", event.detail);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_page_from_another_origin_is_refused() {
    let server = Server::start().await;
    let mut req = server.url().into_client_request().unwrap();
    req.headers_mut()
        .insert("Origin", "http://evil.example".parse().unwrap());
    let err = tokio_tungstenite::connect_async(req).await.unwrap_err();
    let tokio_tungstenite::tungstenite::Error::Http(resp) = err else {
        panic!("{err}")
    };
    assert_eq!(resp.status(), 403);
    let mut ok = server.url().into_client_request().unwrap();
    ok.headers_mut().insert(
        "Origin",
        format!("http://127.0.0.1:{}", server.addr.port())
            .parse()
            .unwrap(),
    );
    assert!(
        tokio_tungstenite::connect_async(ok).await.is_ok(),
        "the station's own page may connect"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_controller_is_refused_with_a_reason() {
    let server = Server::start().await;
    let mut first = connect(&server.url()).await;
    welcomed(&mut first, Role::Control).await;
    let mut second = connect(&server.url()).await;
    send(&mut second, &hello(Role::Control)).await;
    let Next::Closed(code, reason) = next(&mut second).await else {
        panic!("not refused")
    };
    assert_eq!(code, close::CONTROL_TAKEN);
    assert!(
        reason.contains("another client controls the station"),
        "{reason}"
    );
    // Watching is fine.
    let mut watcher = connect(&server.url()).await;
    welcomed(&mut watcher, Role::Watch).await;
    send(
        &mut watcher,
        &ClientMessage::SetPlunger {
            pressed: true,
            press: None,
        },
    )
    .await;
    let err = wait_for(&mut watcher, 2.0, |m| {
        matches!(m, ServerMessage::Error { .. })
    })
    .await;
    assert!(matches!(err, ServerMessage::Error { code, .. } if code == "not_controller"));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn losing_the_controller_zeroes_the_force_and_interrupts_the_session() {
    let server = Server::start().await;
    let mut ctl = connect(&server.url()).await;
    welcomed(&mut ctl, Role::Control).await;
    let mut watch = connect(&server.url()).await;
    welcomed(&mut watch, Role::Watch).await;
    send(&mut ctl, &start_session()).await;
    let y0 = session_target_y(&mut watch, 3.0).await;
    // Into the interspinous ligament and hold there, pushing.
    for i in 0..300 {
        send(&mut ctl, &target(y0, -5.0 + i as f64 * 0.1)).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    for _ in 0..100 {
        send(&mut ctl, &target(y0, 30.0)).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let force = |s: &tuohy_protocol::LiveSample| {
        s.rendered_force_n.iter().map(|f| f * f).sum::<f64>().sqrt()
    };
    wait_for(&mut watch, 3.0, |m| matches!(m, ServerMessage::State { sample, .. } if sample.safety_gain == 1.0 && sample.in_tissue && force(sample) > 0.3)).await;

    // A new patient cannot be loaded with the needle in this one.
    send(&mut ctl, &start_session()).await;
    let e = wait_for(&mut ctl, 2.0, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        matches!(&e, ServerMessage::Error { code, .. } if code == "needle_in_patient"),
        "{e:?}"
    );
    drop(ctl); // the controller's browser closes, without a word
    let event = wait_event(&mut watch, 3.0, EventKind::SessionEnded).await;
    assert!(event.detail.contains("interrupted"), "{}", event.detail);
    // Every sample from one tick after the session ended renders nothing.
    let after = event.time.as_ns() + 1_500_000;
    common::expect_no_force_after(&mut watch, after, 20).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_an_error_or_a_close_with_a_reason() {
    let server = Server::start().await;
    // An unknown version.
    let mut ws = connect(&server.url()).await;
    send(
        &mut ws,
        &ClientMessage::Hello {
            version: 7,
            role: Role::Watch,
            rate_hz: None,
        },
    )
    .await;
    let Next::Closed(code, reason) = next(&mut ws).await else {
        panic!()
    };
    assert_eq!(code, close::UNSUPPORTED_VERSION);
    assert_eq!(
        reason,
        "protocol version 7 is not supported; this server speaks 1"
    );
    // Not a hello first.
    let mut ws = connect(&server.url()).await;
    send(
        &mut ws,
        &ClientMessage::SetPlunger {
            pressed: true,
            press: None,
        },
    )
    .await;
    assert!(matches!(
        next(&mut ws).await,
        Next::Closed(close::HELLO_EXPECTED, _)
    ));
    // Malformed and out-of-range messages: errors, and the connection stays.
    let mut ws = connect(&server.url()).await;
    welcomed(&mut ws, Role::Control).await;
    ws.send(Message::Text(
        "{\"type\": \"set_plunger\", \"pressed\": \"yes\"}".into(),
    ))
    .await
    .unwrap();
    let e = wait_for(&mut ws, 2.0, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        matches!(&e, ServerMessage::Error { code, message } if code == "bad_message" && message.contains("expected a boolean")),
        "{e:?}"
    );
    let bad_patient = ClientMessage::StartSession {
        trainee: "x".into(),
        patient: PatientSpec {
            weight_kg: 20.0,
            height_m: 1.7,
            age_years: 30.0,
        },
        mode: "needle_insertion".into(),
        options: SessionOptions::default(),
    };
    send(&mut ws, &bad_patient).await;
    let e = wait_for(&mut ws, 2.0, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        matches!(&e, ServerMessage::Error { code, message } if code == "bad_value" && message == "weight_kg 20 is outside the plausible adult range 30-250 kg"),
        "{e:?}"
    );
    send(
        &mut ws,
        &ClientMessage::HandTarget {
            position_mm: [0.0, 0.0, f64::MAX],
            vertical_deg: 0.0,
            horizontal_deg: 0.0,
            buttons: 0,
        },
    )
    .await;
    let e = wait_for(&mut ws, 2.0, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(matches!(&e, ServerMessage::Error { code, .. } if code == "bad_value"));
    // A thumb pressing harder than it can.
    send(
        &mut ws,
        &ClientMessage::SetPlunger {
            pressed: true,
            press: Some(1.5),
        },
    )
    .await;
    let e = wait_for(&mut ws, 2.0, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        matches!(&e, ServerMessage::Error { code, message } if code == "bad_value" && message == "press must be a number from 0 to 1"),
        "{e:?}"
    );
    // Oversized: closed.
    ws.send(Message::Text("x".repeat(100_000).into()))
        .await
        .unwrap();
    let closed = loop {
        if let Next::Closed(code, reason) = next(&mut ws).await {
            break (code, reason);
        }
    };
    assert!(closed.0 == close::LIMIT || closed.0 == 1009, "{closed:?}");
    // The loop never noticed.
    assert_eq!(server.app.station().unwrap().stats().snapshot().faults, 0);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_closes_every_socket_with_a_reason() {
    let server = Server::start().await;
    let mut a = connect(&server.url()).await;
    welcomed(&mut a, Role::Control).await;
    let mut b = connect(&server.url()).await;
    welcomed(&mut b, Role::Watch).await;
    let stopping = tokio::spawn(server.stop());
    for ws in [&mut a, &mut b] {
        let reason = loop {
            if let Next::Closed(code, reason) = next(ws).await {
                assert_eq!(code, close::SHUTDOWN);
                break reason;
            }
        };
        assert_eq!(reason, "the server is shutting down");
    }
    stopping.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_is_recorded_to_an_mcap_file() {
    let dir = std::env::temp_dir().join(format!("tuohy-data-{}", std::process::id()));
    let data = dir.clone();
    let server = Server::start_with(move |c| c.station.data_dir = data).await;
    let mut ws = connect(&server.url()).await;
    welcomed(&mut ws, Role::Control).await;
    send(&mut ws, &start_session()).await;
    let y0 = session_target_y(&mut ws, 3.0).await;
    for i in 0..150 {
        send(&mut ws, &target(y0, -5.0 + i as f64 * 0.1)).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    send(&mut ws, &ClientMessage::EndSession {}).await;
    wait_event(&mut ws, 3.0, EventKind::SessionEnded).await;
    assert_eq!(
        server.app.station().unwrap().recorder_dropped(),
        0,
        "the recorder kept up"
    );
    // The store has it, as ended, and serves its recording with Range support.
    let cookie = server.station_cookie("resident-07", None).await;
    let get = |uri: String, range: Option<&'static str>| {
        let app = tuohy_server::router(server.app.clone());
        let cookie = cookie.clone();
        async move {
            let mut req = axum::http::Request::get(uri)
                .header("Host", "localhost")
                .header("Cookie", cookie);
            if let Some(r) = range {
                req = req.header("Range", r);
            }
            let resp =
                tower::ServiceExt::oneshot(app, req.body(axum::body::Body::empty()).unwrap())
                    .await
                    .unwrap();
            let status = resp.status();
            (
                status,
                axum::body::to_bytes(resp.into_body(), 1 << 26)
                    .await
                    .unwrap(),
            )
        }
    };
    let (status, body) = get("/api/sessions".into(), None).await;
    assert_eq!(status, 200);
    let list: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(list[0]["trainee"], "resident-07");
    assert_eq!(list[0]["outcome"], "ended");
    let id = list[0]["id"].as_i64().unwrap();
    let (status, body) = get(format!("/api/sessions/{id}"), None).await;
    assert_eq!(status, 200);
    let detail: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(detail["events"][0]["kind"], "session_started");
    assert_eq!(get("/api/sessions/999999".into(), None).await.0, 404);
    assert_eq!(get("/api/sessions/abc".into(), None).await.0, 400);
    assert_eq!(get("/api/sessions?limit=0".into(), None).await.0, 422);
    server.stop().await; // joins the recorder: the file is finished
    // After the file is finished: the first 8 bytes are MCAP's magic.
    let restarted = Server::start_with({
        let data = dir.clone();
        move |c| c.station.data_dir = data
    })
    .await;
    let app = tuohy_server::router(restarted.app.clone());
    let req = axum::http::Request::get(format!("/api/sessions/{id}/recording"))
        .header("Host", "localhost")
        .header(
            "Cookie",
            restarted.station_cookie("resident-07", None).await,
        )
        .header("Range", "bytes=0-7")
        .body(axum::body::Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(app, req).await.unwrap();
    assert_eq!(resp.status(), 206);
    let magic = axum::body::to_bytes(resp.into_body(), 64).await.unwrap();
    assert_eq!(&magic[..], b"\x89MCAP0\r\n");
    restarted.stop().await;
    let files: Vec<_> = std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let bytes = std::fs::read(&files[0]).unwrap();
    let mut samples = 0;
    let mut kinds = Vec::new();
    let mut setup = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/tuohy/sample" => samples += 1,
            "/tuohy/event" => kinds.push(
                serde_json::from_slice::<tuohy_protocol::Event>(&m.data)
                    .unwrap()
                    .kind,
            ),
            "/tuohy/setup" => {
                setup = Some(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap())
            }
            _ => {}
        }
    }
    assert!(samples > 1200, "{samples} samples for about 1.5 s");
    assert_eq!(kinds.first(), Some(&EventKind::SessionStarted));
    assert_eq!(kinds.last(), Some(&EventKind::SessionEnded));
    assert!(kinds.contains(&EventKind::Contact), "{kinds:?}");
    let setup = setup.unwrap();
    assert_eq!(setup["session"]["trainee"], "resident-07");
    assert_eq!(setup["session"]["options"]["seed"], 3);
    // The spine as the session felt it, for the player to draw the same.
    assert_eq!(setup["anatomy"]["bones"].as_array().unwrap().len(), 52);
    assert_eq!(setup["anatomy"]["target_interspace"], "L3-L4");
    assert!(
        setup["parameter_files"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f[0].as_str().unwrap().ends_with("holton2001.toml"))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
