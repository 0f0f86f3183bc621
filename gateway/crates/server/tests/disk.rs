//! A disk that fills or refuses, against a real server: an attempt that cannot be recorded stops
//! at once with the force at zero and a sentence, health turns degraded, what was recorded is
//! kept and marked interrupted, and no attempt starts without a writable recording.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::time::{Duration, Instant};

use common::{Server, connect, hello, next_msg, send, wait_event, wait_for};
use tuohy_protocol::{ClientMessage, EventKind, PatientSpec, Role, ServerMessage, SessionOptions};

fn start_session() -> ClientMessage {
    ClientMessage::StartSession {
        trainee: "resident-05".into(),
        patient: PatientSpec {
            weight_kg: 70.0,
            height_m: 1.70,
            age_years: 30.0,
        },
        mode: "needle_insertion".into(),
        options: SessionOptions::default(),
    }
}

fn target(depth_mm: f64) -> ClientMessage {
    ClientMessage::HandTarget {
        position_mm: [0.0, 0.0, -depth_mm],
        vertical_deg: 0.0,
        horizontal_deg: 0.0,
        buttons: 0,
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tuohy-disk-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A tmpfs of `size` mounted at `dir`, unmounted when dropped.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    /// `None` where this process may not mount (not root, or no CAP_SYS_ADMIN).
    fn mount(dir: &std::path::Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Self(dir.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unwritable_recordings_folder_refuses_the_attempt_before_it_starts() {
    let dir = temp_dir("unwritable");
    // Where the recordings' folder should be, a file: nothing can be written there (root, who
    // runs these tests here, ignores permission bits).
    std::fs::write(dir.join("recordings"), b"not a folder").unwrap();
    let data = dir.clone();
    let server = Server::start_with(move |c| c.station.data_dir = data).await;
    let mut ctl = connect(&server.url()).await;
    send(&mut ctl, &hello(Role::Control)).await;
    send(&mut ctl, &start_session()).await;
    let e = wait_for(&mut ctl, 3.0, |m| matches!(m, ServerMessage::Error { .. })).await;
    let ServerMessage::Error { code, message } = e else {
        unreachable!()
    };
    assert_eq!(code, "recording");
    assert!(
        message.starts_with("cannot record a session in ")
            && message.ends_with("; the attempt was not started"),
        "{message}"
    );
    // No session row, no session running.
    assert!(server.app.store().session(1).unwrap().is_none());
    assert_eq!(server.app.station().unwrap().sessions_started(), 0);
    server.stop().await;
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_stops_the_attempt_with_the_force_off_and_a_sentence() {
    let dir = temp_dir("full");
    let Some(tmpfs) = Tmpfs::mount(&dir.join("recordings"), "384k") else {
        eprintln!("skipped: this process cannot mount a tmpfs (it needs root)");
        std::fs::remove_dir_all(&dir).unwrap();
        return;
    };
    let data = dir.clone();
    let server = Server::start_with(move |c| c.station.data_dir = data).await;
    let mut watch = connect(&server.url()).await;
    send(&mut watch, &hello(Role::Watch)).await;
    let mut ctl = connect(&server.url()).await;
    send(&mut ctl, &hello(Role::Control)).await;
    send(&mut ctl, &start_session()).await;
    wait_event(&mut watch, 3.0, EventKind::SessionStarted).await;
    // Into the tissue, and on, until the recording fills its 384 kB (about 8 s at 1 kHz).
    let t0 = Instant::now();
    let mut depth = -3.0;
    let failed = loop {
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "the disk never filled"
        );
        depth = f64::min(depth + 0.2, 20.0);
        send(&mut ctl, &target(depth)).await;
        let m = tokio::time::timeout(Duration::from_millis(10), next_msg(&mut ctl)).await;
        if let Ok(ServerMessage::Error { code, message }) = m
            && code == "recording_failed"
        {
            break message;
        }
    };
    println!("disk_full_after_s: {:.1}", t0.elapsed().as_secs_f64());
    assert!(
        failed.starts_with(
            "The attempt has stopped and the force is off: its recording could not be written ("
        ) && failed.contains("No space left on device"),
        "{failed}"
    );
    // The attempt ended as interrupted; from then on the force is zero.
    let ended = wait_event(&mut watch, 3.0, EventKind::SessionEnded).await;
    assert!(ended.detail.contains("interrupted"), "{}", ended.detail);
    let after = ended.time.as_ns() + 1_500_000;
    common::expect_no_force_after(&mut watch, after, 20).await;
    // Health says so.
    let health = common::http(server.addr, "GET", "/api/health", &[], None)
        .await
        .json();
    assert_eq!(health["status"], "degraded");
    let problem = health["problem"].as_str().unwrap();
    assert!(
        problem.starts_with("the recording of session 1 failed: ")
            && problem.contains("No space left on device"),
        "{problem}"
    );
    // What was recorded is kept: the session is interrupted, with its file as far as it went.
    let row = server.app.store().session(1).unwrap().unwrap();
    assert_eq!(row.session.outcome, "interrupted");
    let file = dir.join("recordings").join(&row.session.recording);
    let torn = tuohy_server::recording::read(&file).unwrap();
    assert!(!torn.finished);
    assert!(torn.inputs.len() > 1000, "{} ticks kept", torn.inputs.len());
    // No new attempt on a full disk (the needle withdrawn first, as a new patient needs).
    for _ in 0..50 {
        send(&mut ctl, &target(-10.0)).await;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    send(&mut ctl, &start_session()).await;
    let e = wait_for(
        &mut ctl,
        3.0,
        |m| matches!(m, ServerMessage::Error { code, .. } if code == "recording"),
    )
    .await;
    assert!(
        matches!(&e, ServerMessage::Error { message, .. } if message.contains("No space left on device")),
        "{e:?}"
    );
    assert_eq!(server.app.station().unwrap().sessions_started(), 1);
    server.stop().await;
    drop(tmpfs);
    std::fs::remove_dir_all(&dir).unwrap();
}
