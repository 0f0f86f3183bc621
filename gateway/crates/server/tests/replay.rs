//! A recorded session played back with `--device replay:FILE`: the real server, driven by the
//! recording's device input, steps the model exactly as the session did (every tick's model force
//! is compared with the recorded one), and a replaying station takes no commands.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::time::Duration;

use common::{Server, connect, hello, next_msg, send, session_target_y, wait_event, wait_for};
use tuohy_protocol::{
    ClientMessage, EventKind, InfluencesMsg, PatientSpec, Role, ServerMessage, SessionOptions,
};

/// The hand `depth_mm` under the target interspace's centre on the skin, `y0` (each session's
/// spine lies where its seed draws it).
fn target(y0: f64, depth_mm: f64) -> ClientMessage {
    ClientMessage::HandTarget {
        position_mm: [0.0, y0, -depth_mm],
        vertical_deg: 8.0,
        horizontal_deg: 0.0,
        buttons: 0,
    }
}

/// Records a session into `data`: an insertion into the epidural space with the sliders moved,
/// the syringe fitted and the plunger pressed. Returns the recording's path.
async fn record_session(data: std::path::PathBuf) -> std::path::PathBuf {
    let server = Server::start_with(move |c| c.station.data_dir = data).await;
    let mut ws = connect(&server.url()).await;
    send(&mut ws, &hello(Role::Control)).await;
    next_msg(&mut ws).await;
    send(
        &mut ws,
        &ClientMessage::StartSession {
            trainee: "resident-11".into(),
            patient: PatientSpec {
                weight_kg: 64.0,
                height_m: 1.66,
                age_years: 27.0,
            },
            mode: "needle_insertion".into(),
            // A practice attempt: its sliders move during it, and the replay must follow them.
            options: SessionOptions {
                seed: Some(41),
                false_lor: true,
                practice: true,
                ..SessionOptions::default()
            },
        },
    )
    .await;
    let y0 = session_target_y(&mut ws, 3.0).await;
    let mut sliders = InfluencesMsg {
        stiffness: 1.0,
        damping: 0.6,
        static_friction: 1.0,
        dynamic_friction: 1.0,
        pop_through: 1.0,
        punctured_static_friction: 0.8,
        punctured_dynamic_friction: 1.0,
        bending: 1.0,
    };
    send(
        &mut ws,
        &ClientMessage::SetInfluences {
            influences: sliders,
        },
    )
    .await;
    send(
        &mut ws,
        &ClientMessage::SetSyringe {
            fitted: true,
            contents: None,
        },
    )
    .await;
    for i in 0..180 {
        send(&mut ws, &target(y0, -3.0 + f64::from(i) * 0.33)).await;
        match i {
            60 => {
                sliders.bending = 0.5;
                send(
                    &mut ws,
                    &ClientMessage::SetInfluences {
                        influences: sliders,
                    },
                )
                .await;
            }
            90 | 150 => {
                send(
                    &mut ws,
                    &ClientMessage::SetPlunger {
                        pressed: true,
                        press: None,
                    },
                )
                .await
            }
            120 => {
                send(
                    &mut ws,
                    &ClientMessage::SetPlunger {
                        pressed: false,
                        press: None,
                    },
                )
                .await
            }
            _ => {}
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    send(&mut ws, &ClientMessage::EndSession {}).await;
    wait_event(&mut ws, 3.0, EventKind::SessionEnded).await;
    assert_eq!(server.app.station().unwrap().recorder_dropped(), 0);
    let dir = server.app.recordings_dir().to_path_buf();
    server.stop().await; // the recorder finishes the file
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1);
    files.pop().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replay_steps_the_model_exactly_as_the_recorded_session() {
    let base = std::env::temp_dir().join(format!("tuohy-replay-{}", std::process::id()));
    let path = record_session(base.join("live")).await;

    // The recording: one sample, one input and one pose per tick, ticks in order, the commands.
    let rec = tuohy_server::recording::read(&path).unwrap();
    assert!(rec.finished);
    let n = rec.inputs.len();
    assert!(n > 1800, "{n} ticks for about 2 s");
    assert_eq!(rec.samples.len(), n);
    assert!(
        rec.inputs
            .windows(2)
            .all(|w| w[1].tick == w[0].tick + 1 && w[1].t_ns > w[0].t_ns)
    );
    assert!(
        rec.inputs[0].input.influences.is_some(),
        "the first tick carries the sliders"
    );
    assert!(
        rec.inputs
            .iter()
            .skip(1)
            .any(|i| i.input.influences.map(|s| s.bending) == Some(0.5))
    );
    assert!(rec.inputs.iter().any(|i| i.plunger_pressed));
    let commands: Vec<String> = rec
        .commands
        .iter()
        .map(|c| {
            serde_json::to_value(&c.command).unwrap()["type"]
                .as_str()
                .unwrap()
                .to_owned()
        })
        .collect();
    assert_eq!(commands.first().map(String::as_str), Some("start_session"));
    for kind in [
        "set_influences",
        "set_syringe",
        "set_plunger",
        "hand_target",
        "end_session",
    ] {
        assert!(
            commands.iter().any(|c| c == kind),
            "{kind} recorded: {commands:?}"
        );
    }
    let layers: Vec<String> = rec
        .samples
        .iter()
        .filter_map(|s| {
            serde_json::from_slice::<serde_json::Value>(&s.json).unwrap()["layer"]
                .as_str()
                .map(str::to_owned)
        })
        .collect();
    assert!(
        layers.iter().any(|l| l == "epidural_space"),
        "the needle reached the epidural space"
    );

    // The replay, in a real server: every tick's model force equals the recorded one.
    let replay_data = base.join("replay");
    let device = format!("replay:{}", path.display());
    let server = Server::start_with(move |c| {
        c.station.data_dir = replay_data;
        c.station.device = device;
    })
    .await;
    let mut ws = connect(&server.url()).await;
    send(&mut ws, &hello(Role::Control)).await;
    next_msg(&mut ws).await;
    send(
        &mut ws,
        &ClientMessage::SetSyringe {
            fitted: false,
            contents: None,
        },
    )
    .await;
    match wait_for(&mut ws, 3.0, |m| matches!(m, ServerMessage::Error { .. })).await {
        ServerMessage::Error { code, .. } => assert_eq!(code, "replay"),
        _ => unreachable!(),
    }
    let until = tokio::time::Instant::now() + Duration::from_secs(20);
    let status = loop {
        let s = server.app.station().unwrap().replay_status().unwrap();
        if s.replayed_ticks >= s.recorded_ticks || tokio::time::Instant::now() > until {
            break s;
        }
        // Reading meanwhile: the controller answers the server's pings (a controller silent
        // for 2 s loses control and its socket).
        let _quiet = tokio::time::timeout(
            Duration::from_millis(50),
            futures_util::StreamExt::next(&mut ws),
        )
        .await
        .is_err();
    };
    assert_eq!(status.recorded_ticks, n as u64);
    assert_eq!(status.replayed_ticks, n as u64);
    assert_eq!(
        status.mismatched_ticks, 0,
        "first mismatch at tick {:?}",
        status.first_mismatch
    );
    // The loop has stopped at the recording's end, and says so.
    let stopped = wait_for(
        &mut ws,
        3.0,
        |m| matches!(m, ServerMessage::State { health, .. } if !health.loop_running),
    )
    .await;
    assert!(matches!(stopped, ServerMessage::State { .. }));
    server.stop().await;
    std::fs::remove_dir_all(&base).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_recording_is_refused_with_a_sentence() {
    let dir = std::env::temp_dir().join(format!("tuohy-badrec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"this is not a recording at all").unwrap();
    let mut config = tuohy_server::Config::defaults();
    config.station.data_dir = dir.join("data");
    config.station.device = format!("replay:{}", junk.display());
    let err = tuohy_server::App::start(
        config,
        std::sync::Arc::new(tuohy_model::Params::builtin()),
        0,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("is not a readable MCAP recording"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
