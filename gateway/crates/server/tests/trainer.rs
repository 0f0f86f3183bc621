//! The trainer in the real server: a needle insertion driven over the live socket, closed-loop on
//! the samples it streams, with pressure checks in each layer; the trainer's messages, the
//! summary at the end, what the store keeps of it, and a replay of its recording that sums the
//! attempt up exactly as the live session did.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::time::Duration;

use common::{Server, Ws, connect, hello, next_msg, send, wait_for};
use tuohy_protocol::{ClientMessage, PatientSpec, Role, ServerMessage, SessionOptions, Tool};
use tuohy_trainer::{Outcome, TrainerEvent};

/// The needle's angles: 12.5 degrees cephalad on the midline (the interspace's channel).
const VERTICAL: f64 = 12.5;

/// The hand's target `depth_mm` along the channel of the interspace whose centre on the skin is
/// `y0` (each session's spine lies where its seed draws it).
fn target(y0: f64, depth_mm: f64) -> ClientMessage {
    let a = tuohy_model::NeedleAngles {
        vertical_deg: VERTICAL,
        horizontal_deg: 0.0,
    };
    let p = a.direction() * depth_mm;
    ClientMessage::HandTarget {
        position_mm: [p.x, y0 + p.y, p.z],
        vertical_deg: VERTICAL,
        horizontal_deg: 0.0,
        buttons: 0,
    }
}

/// What the script has seen, and where the target interspace lies.
#[derive(Default)]
struct Seen {
    y0: f64,
    layer: Option<String>,
    completed: Vec<String>,
    summary: Option<(tuohy_trainer::Summary, tuohy_trainer::Status)>,
    /// The plunger's force while pressed, N, by the tissue at the tip.
    plunger_n: Vec<(String, f64)>,
}

fn note(seen: &mut Seen, m: &ServerMessage) {
    match m {
        ServerMessage::State { sample, .. } => {
            seen.layer = sample.layer.clone();
            if let (true, Some(y), Some(layer)) =
                (sample.plunger_pressed, sample.syringe, &sample.layer)
            {
                seen.plunger_n.push((layer.clone(), y.force_n));
            }
        }
        ServerMessage::Trainer {
            event: TrainerEvent::ChallengeCompleted { id, .. },
            ..
        } => seen.completed.push(id.clone()),
        ServerMessage::Summary {
            summary, status, ..
        } => seen.summary = Some((summary.clone(), status.clone())),
        _ => {}
    }
}

/// Pushes the hand on until the tip is in `layer`, reading the stream meanwhile.
async fn advance_into(ws: &mut Ws, seen: &mut Seen, depth: &mut f64, layer: &str) {
    let until = tokio::time::Instant::now() + Duration::from_secs(20);
    while seen.layer.as_deref() != Some(layer) {
        assert!(tokio::time::Instant::now() < until, "reached {layer}");
        *depth += 0.05;
        send(ws, &target(seen.y0, *depth)).await;
        let deadline = tokio::time::Instant::now() + Duration::from_millis(10);
        while let Ok(m) = tokio::time::timeout_at(deadline, next_msg(ws)).await {
            note(seen, &m);
        }
    }
}

/// Holds still for `ms`, reading the stream.
async fn hold(ws: &mut Ws, seen: &mut Seen, ms: u64) {
    let deadline = tokio::time::Instant::now() + Duration::from_millis(ms);
    while let Ok(m) = tokio::time::timeout_at(deadline, next_msg(ws)).await {
        note(seen, &m);
    }
}

async fn pressure_check(ws: &mut Ws, seen: &mut Seen) {
    send(
        ws,
        &ClientMessage::SetPlunger {
            pressed: true,
            press: None,
        },
    )
    .await;
    hold(ws, seen, 800).await;
    send(
        ws,
        &ClientMessage::SetPlunger {
            pressed: false,
            press: None,
        },
    )
    .await;
    hold(ws, seen, 100).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_attempt_is_trained_summed_up_stored_and_replayed_the_same() {
    let base = std::env::temp_dir().join(format!("tuohy-trainer-{}", std::process::id()));
    let data = base.join("live");
    let server = Server::start_with({
        let data = data.clone();
        move |c| c.station.data_dir = data
    })
    .await;
    let mut ws = connect(&server.url()).await;
    send(&mut ws, &hello(Role::Control)).await;
    next_msg(&mut ws).await;
    next_msg(&mut ws).await;
    // An unknown mode is refused with the modes there are.
    send(
        &mut ws,
        &ClientMessage::StartSession {
            trainee: "resident-05".into(),
            patient: PatientSpec {
                weight_kg: 70.0,
                height_m: 1.70,
                age_years: 30.0,
            },
            mode: "free_play".into(),
            options: SessionOptions::default(),
        },
    )
    .await;
    match wait_for(&mut ws, 3.0, |m| matches!(m, ServerMessage::Error { .. })).await {
        ServerMessage::Error { message, .. } => {
            assert!(message.contains("needle_insertion"), "{message}")
        }
        _ => unreachable!(),
    }
    send(&mut ws, &target(0.0, -8.0)).await;
    send(
        &mut ws,
        &ClientMessage::StartSession {
            trainee: "resident-05".into(),
            patient: PatientSpec {
                weight_kg: 70.0,
                height_m: 1.70,
                age_years: 30.0,
            },
            mode: "needle_insertion".into(),
            options: SessionOptions {
                seed: Some(9),
                ..SessionOptions::default()
            },
        },
    )
    .await;
    let session = match wait_for(&mut ws, 3.0, |m| matches!(m, ServerMessage::Session { .. })).await
    {
        ServerMessage::Session { session, anatomy } => {
            let anatomy = anatomy.expect("the spine comes with the session");
            (session, anatomy.target_y_mm())
        }
        _ => unreachable!(),
    };
    let (session, y0) = session;
    let mut seen = Seen {
        y0,
        ..Seen::default()
    };
    send(&mut ws, &ClientMessage::SetTool { tool: Tool::Tuohy }).await;
    send(
        &mut ws,
        &ClientMessage::SetSyringe {
            fitted: true,
            contents: None,
        },
    )
    .await;
    let mut depth = -4.0;
    for layer in [
        "supraspinous_ligament",
        "interspinous_ligament",
        "ligamentum_flavum",
        "epidural_space",
    ] {
        advance_into(&mut ws, &mut seen, &mut depth, layer).await;
        hold(&mut ws, &mut seen, 150).await;
        pressure_check(&mut ws, &mut seen).await;
    }
    // Its recording, asked for while it is still being written, is served as far as it goes.
    let req = axum::http::Request::get(format!("/api/sessions/{}/recording", session.id))
        .header("Host", "localhost")
        .header("Cookie", server.station_cookie("resident-05", None).await)
        .body(axum::body::Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(tuohy_server::router(server.app.clone()), req)
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["x-tuohy-recording"], "in-progress");
    let partial = axum::body::to_bytes(resp.into_body(), 1 << 28)
        .await
        .unwrap();
    assert_eq!(&partial[..8], b"\x89MCAP0\r\n");
    send(&mut ws, &ClientMessage::EndSession {}).await;
    let until = tokio::time::Instant::now() + Duration::from_secs(5);
    while seen.summary.is_none() {
        assert!(tokio::time::Instant::now() < until, "a summary came");
        note(&mut seen, &next_msg(&mut ws).await);
    }
    let (summary, status) = seen.summary.take().unwrap();
    // The thumb on the plunger: the flavum pushes back with most of its press, the epidural space
    // lets it go (the syringe's physics, streamed with every state frame).
    let most = |layer: &str| {
        seen.plunger_n
            .iter()
            .filter(|(l, _)| l == layer)
            .map(|&(_, f)| f)
            .fold(f64::NAN, f64::max)
    };
    let least = |layer: &str| {
        seen.plunger_n
            .iter()
            .filter(|(l, _)| l == layer)
            .map(|&(_, f)| f)
            .fold(f64::NAN, f64::min)
    };
    assert!(most("ligamentum_flavum") > 9.0, "{:?}", seen.plunger_n);
    // The summary keeps each check with the plunger's force: the one in the space met a force
    // that fell away.
    let checks = &summary.metrics.checks;
    assert_eq!(checks.len() as u32, summary.metrics.pressure_checks);
    let space = checks
        .iter()
        .rfind(|c| c.layer.as_deref() == Some("epidural_space"))
        .unwrap_or_else(|| panic!("a check in the space: {checks:?}"));
    assert!(
        space.end_force_n < 0.5 * space.peak_force_n.max(most("ligamentum_flavum")),
        "{space:?}"
    );
    assert!(space.held_s > 0.5 && space.held_s < 1.5, "{space:?}");
    assert!(
        least("epidural_space") < 0.3 * most("ligamentum_flavum"),
        "{:?}",
        seen.plunger_n
    );
    // The simulated hand pops through thin layers at its own pace: the checks in the ligaments
    // may land a layer on, but the space is reached and tested.
    for id in [
        "reach_skin",
        "reach_interspinous",
        "achieve_epidural_space",
        "pressure_epidural",
    ] {
        assert!(
            seen.completed.iter().any(|c| c == id),
            "{id} completed live: {:?}",
            seen.completed
        );
        assert!(
            summary.completed.iter().any(|c| c.id == id),
            "{id} in the summary"
        );
    }
    assert_eq!(summary.outcome, Outcome::Success);
    assert!(summary.score > 0);
    assert!(
        summary.metrics.pressure_checks >= 4,
        "{:?}",
        summary.metrics
    );
    assert!(status.total_score >= summary.score);

    // The store keeps the score, the challenges and the summary.
    let detail = server
        .app
        .store()
        .session(i64::from(session.id))
        .unwrap()
        .unwrap();
    assert_eq!(detail.session.score, Some(summary.score));
    assert_eq!(detail.session.attempt_outcome.as_deref(), Some("success"));
    assert_eq!(
        detail.session.dropped_samples,
        Some(0),
        "the recorder kept up"
    );
    assert!(
        detail
            .challenges
            .iter()
            .any(|c| c.challenge == "achieve_epidural_space"
                && c.status == "completed"
                && c.points == 500)
    );
    assert_eq!(
        detail.summary,
        Some(serde_json::to_value(&summary).unwrap())
    );
    let board = server
        .app
        .store()
        .best_per_trainee("needle_insertion", 10)
        .unwrap();
    assert_eq!(board[0].trainee, "resident-05");
    assert_eq!(board[0].best_score, summary.score);
    // The review board has it too, at the session's difficulty, with the standing kept when
    // the session ended (the same as the summary message's).
    let store = server.app.store();
    assert_eq!(detail.difficulty, summary.difficulty.level());
    let review = store
        .board(&tuohy_server::store::BoardQuery {
            mode: "needle_insertion".into(),
            difficulty: detail.difficulty.clone(),
            cohort: "unassigned".into(),
            period: tuohy_server::store::Period::All,
            limit: 10,
            me: None,
        })
        .unwrap();
    assert_eq!(review.top[0].display, "resident-05");
    assert_eq!(review.top[0].best_score, summary.score);
    assert_eq!(review.top[0].best_session_id, detail.session.id);
    assert_eq!(
        store.status_of(review.top[0].trainee_id).unwrap(),
        status,
        "the cached standing is the summary's"
    );
    let recording = server.app.recordings_dir().join(&detail.session.recording);
    server.stop().await;

    // The recording, replayed, sums the attempt up the same: events, score and metrics.
    let rec = tuohy_server::recording::read(&recording).unwrap();
    assert!(rec.trainer.iter().any(|e| matches!(e, TrainerEvent::ChallengeCompleted { id, .. } if id == "achieve_epidural_space")));
    let device = format!("replay:{}", recording.display());
    let replay_data = base.join("replay");
    let replay = Server::start_with(move |c| {
        c.station.data_dir = replay_data;
        c.station.device = device;
    })
    .await;
    let until = tokio::time::Instant::now() + Duration::from_secs(60);
    let replayed = loop {
        if let Some(s) = replay.app.station().unwrap().replay_summary() {
            break s;
        }
        assert!(tokio::time::Instant::now() < until, "the replay ended");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(
        replay
            .app
            .station()
            .unwrap()
            .replay_status()
            .unwrap()
            .mismatched_ticks,
        0
    );
    assert_eq!(
        serde_json::to_value(&replayed).unwrap(),
        serde_json::to_value(&summary).unwrap()
    );
    replay.stop().await;
    std::fs::remove_dir_all(&base).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_palpating_finger_feels_the_back_and_marks_the_interspace() {
    let server = Server::start().await;
    let mut ws = connect(&server.url()).await;
    send(&mut ws, &hello(Role::Control)).await;
    next_msg(&mut ws).await;
    next_msg(&mut ws).await;
    send(&mut ws, &target(0.0, -8.0)).await;
    send(
        &mut ws,
        &ClientMessage::StartSession {
            trainee: "resident-06".into(),
            patient: PatientSpec {
                weight_kg: 70.0,
                height_m: 1.70,
                age_years: 30.0,
            },
            mode: "local_anaesthesia".into(),
            options: SessionOptions {
                seed: Some(4),
                ..SessionOptions::default()
            },
        },
    )
    .await;
    let l3 = match wait_for(&mut ws, 3.0, |m| matches!(m, ServerMessage::Session { .. })).await {
        ServerMessage::Session {
            anatomy: Some(a), ..
        } => a.process("L3").expect("L3's spinous process").y_mm,
        m => panic!("a session without its anatomy: {m:?}"),
    };
    // Force comes in once the hand has been still and free a moment (the safety layer's ramp).
    wait_for(
        &mut ws,
        5.0,
        |m| matches!(m, ServerMessage::State { sample, .. } if sample.safety_gain == 1.0),
    )
    .await;
    send(
        &mut ws,
        &ClientMessage::SetTool {
            tool: Tool::Palpation,
        },
    )
    .await;
    // The finger presses 4 mm into the back over L3's spinous process.
    send(
        &mut ws,
        &ClientMessage::HandTarget {
            position_mm: [0.0, l3, -4.0],
            vertical_deg: 0.0,
            horizontal_deg: 0.0,
            buttons: 0,
        },
    )
    .await;
    let pressed = wait_for(
        &mut ws,
        3.0,
        |m| matches!(m, ServerMessage::State { sample, .. } if sample.rendered_force_n[2] > 0.3),
    )
    .await;
    let ServerMessage::State { sample, .. } = pressed else {
        unreachable!()
    };
    assert!(!sample.in_tissue, "the finger does not cut");
    assert_eq!(sample.tool, Tool::Palpation);
    // Marking the spot changes the trainer's state without an event: it says so.
    send(&mut ws, &ClientMessage::Mark {}).await;
    match wait_for(&mut ws, 3.0, |m| {
        matches!(
            m,
            ServerMessage::TrainerState { .. } | ServerMessage::Trainer { .. }
        )
    })
    .await
    {
        ServerMessage::TrainerState { state } | ServerMessage::Trainer { state, .. } => {
            assert!(state.mark_mm.is_some(), "the mark is made");
        }
        _ => unreachable!(),
    }
    server.stop().await;
}

/// The sliders at these values: stiffness halved.
fn softer() -> ClientMessage {
    ClientMessage::SetInfluences {
        influences: tuohy_protocol::InfluencesMsg {
            stiffness: 0.5,
            ..tuohy_server::recording::influences_msg(&tuohy_model::Influences::default())
        },
    }
}

/// The code of the next error the station sends, after `msg` and a message that is always
/// refused (`hand_target` with buttons it does not have): `bad_value` means `msg` was taken.
async fn refusal_of(ws: &mut Ws, msg: &ClientMessage) -> String {
    send(ws, msg).await;
    send(
        ws,
        &ClientMessage::HandTarget {
            position_mm: [0.0, 0.0, 10.0],
            vertical_deg: 0.0,
            horizontal_deg: 0.0,
            buttons: 9,
        },
    )
    .await;
    match wait_for(ws, 3.0, |m| matches!(m, ServerMessage::Error { .. })).await {
        ServerMessage::Error { code, .. } => code,
        _ => unreachable!(),
    }
}

async fn start(ws: &mut Ws, practice: bool) -> u32 {
    send(
        ws,
        &ClientMessage::StartSession {
            trainee: "resident-07".into(),
            patient: PatientSpec {
                weight_kg: 70.0,
                height_m: 1.70,
                age_years: 30.0,
            },
            mode: "needle_insertion".into(),
            options: SessionOptions {
                seed: Some(5),
                practice,
                ..SessionOptions::default()
            },
        },
    )
    .await;
    match wait_for(ws, 3.0, |m| matches!(m, ServerMessage::Session { .. })).await {
        ServerMessage::Session { session, .. } => session.id,
        _ => unreachable!(),
    }
}

async fn end(ws: &mut Ws) {
    send(ws, &ClientMessage::EndSession {}).await;
    wait_for(ws, 5.0, |m| matches!(m, ServerMessage::Summary { .. })).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scored_attempt_fixes_the_sliders_and_a_practice_attempt_counts_for_nothing() {
    let server = Server::start().await;
    let mut ws = connect(&server.url()).await;
    send(&mut ws, &hello(Role::Control)).await;
    next_msg(&mut ws).await;
    next_msg(&mut ws).await;
    // Between attempts the sliders move.
    assert_eq!(refusal_of(&mut ws, &softer()).await, "bad_value");

    let scored = start(&mut ws, false).await;
    assert_eq!(refusal_of(&mut ws, &softer()).await, "settings_locked");
    end(&mut ws).await;
    assert_eq!(refusal_of(&mut ws, &softer()).await, "bad_value");

    let practice = start(&mut ws, true).await;
    assert_eq!(refusal_of(&mut ws, &softer()).await, "bad_value");
    end(&mut ws).await;

    let store = server.app.store();
    let level = |id: u32| store.session(i64::from(id)).unwrap().unwrap().difficulty;
    assert_eq!(level(scored), "guided");
    assert_eq!(level(practice), "practice");
    // The standing and the boards know the scored attempt alone.
    assert_eq!(store.summaries_of("resident-07").unwrap().len(), 1);
    let board = store.best_per_trainee("needle_insertion", 10).unwrap();
    assert_eq!(board.len(), 1);
    assert_eq!(board[0].attempts, 1);
    server.stop().await;
}
