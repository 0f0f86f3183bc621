//! `tuohy serve --device touch` against the fake libHD that the haptics tests use
//! (crates/haptics/tests/fake_hd/fake_hd.c, compiled here with the system C compiler).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::path::Path;
use std::process::Command;

/// The fake libHD is one library with one state per process, and compiling it rewrites the file
/// another test may be loading: the tests that use it take this first, one at a time.
static FAKE_HD: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The fake libHD, compiled once per run of these tests.
fn fake_libhd() -> String {
    static LIB: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    LIB.get_or_init(compile_fake_libhd).clone()
}

fn compile_fake_libhd() -> String {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../haptics/tests/fake_hd/fake_hd.c");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("server-fake-hd");
    std::fs::create_dir_all(&out).unwrap();
    let lib = out.join("libHD.so");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let ok = Command::new(&cc)
        .args(["-shared", "-fPIC", "-O2", "-pthread"])
        .arg(&src)
        .arg("-o")
        .arg(&lib)
        .arg("-lm")
        .status();
    assert!(
        ok.is_ok_and(|s| s.success()),
        "`{cc}` could not compile {} (install gcc)",
        src.display()
    );
    lib.display().to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_station_runs_a_touch_in_openhaptics_scheduler() {
    let _fake = FAKE_HD.lock().await;
    let lib = fake_libhd();
    let server = common::Server::start_with(|c| {
        c.station.device = "touch".into();
        c.station.libhd = lib;
    })
    .await;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let s = server.app.station().unwrap();
    assert_eq!(s.facts().backend, "touch");
    assert!(s.facts().owns_clock);
    let ticks = s.stats().snapshot().ticks;
    assert!(
        (200..=400).contains(&ticks),
        "{ticks} ticks in about 300 ms"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_libhd_is_a_clear_refusal() {
    let mut config = tuohy_server::Config::defaults();
    // The store opens before the device: its folder is the test's.
    let data = std::env::temp_dir().join(format!("tuohy-touch-nolib-{}", std::process::id()));
    config.station.data_dir = data.clone();
    config.station.device = "touch".into();
    config.station.libhd = "/nonexistent/libHD.so".into();
    let err = tuohy_server::App::start(
        config,
        std::sync::Arc::new(tuohy_model::Params::builtin()),
        0,
    )
    .err()
    .unwrap();
    let text = err.to_string();
    let _ = std::fs::remove_dir_all(&data);
    assert!(
        text.contains("/nonexistent/libHD.so") && text.contains("tuohy doctor"),
        "{text}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_station_runs_the_syringes_touch_beside_the_needles() {
    let _fake = FAKE_HD.lock().await;
    let lib = fake_libhd();
    let server = common::Server::start_with(|c| {
        c.station.device = "touch".into();
        c.station.syringe = "touch:Syringe".into();
        c.station.libhd = lib;
    })
    .await;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let s = server.app.station().unwrap();
    let view = s
        .syringe_view()
        .expect("the syringe's device, for the recordings");
    assert_eq!(view.backend, "touch");
    assert_eq!(view.serial, "FAKE-0002", "the second device's own facts");
    assert_eq!(s.device_view().serial, "FAKE-0001");
    let ticks = s.stats().snapshot().ticks;
    assert!(
        (200..=400).contains(&ticks),
        "{ticks} ticks in about 300 ms"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_syringe_touch_the_library_does_not_know_is_a_clear_refusal() {
    let _fake = FAKE_HD.lock().await;
    let mut config = tuohy_server::Config::defaults();
    let data = std::env::temp_dir().join(format!("tuohy-touch-nosyringe-{}", std::process::id()));
    config.station.data_dir = data.clone();
    config.station.device = "touch".into();
    config.station.syringe = "touch:Left Syringe".into();
    config.station.libhd = fake_libhd();
    let err = tuohy_server::App::start(
        config,
        std::sync::Arc::new(tuohy_model::Params::builtin()),
        0,
    )
    .err()
    .unwrap();
    let text = err.to_string();
    let _ = std::fs::remove_dir_all(&data);
    assert!(
        text.contains("the syringe's Touch `Left Syringe`")
            && text.contains("HD_COMM_CONFIG_ERROR")
            && text.contains("tuohy doctor"),
        "{text}"
    );
}
