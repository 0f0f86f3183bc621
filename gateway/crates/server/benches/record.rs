//! `scripts/bench-record`: the session recorder and the store, measured.
//!
//! Part one runs the real station in real time (its servo loop at 1 kHz with the scripted
//! simulated hand of `--device sim-demo`, its pump and its recorder thread) for a session of
//! `--seconds` (default 600) and reports the recording's size per minute, the samples the
//! recorder had no room for, and the recorder thread's CPU time over the session's length. It
//! runs in real time, not on a simulated clock: the dropped-sample count only means something at
//! the loop's real rate.
//!
//! Part two generates a store of `--sessions` (default 100,000) ended sessions over 200
//! trainees and four modes and times the board query (best score per trainee for a mode), 500
//! times round the modes, reporting p50 and p99.
//!
//! `--keep FILE` copies the recording there. Without `--bench` (`cargo test --benches`) it is a
//! smoke run of 3 s and 2,000 sessions.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark that cannot unwrap has failed

use std::sync::Arc;
use std::time::{Duration, Instant};

use tuohy_protocol as proto;
use tuohy_server::store::{FinishedSession, SessionStore, SqliteStore};
use tuohy_server::{App, Config};

struct Args {
    seconds: f64,
    sessions: usize,
    keep: Option<std::path::PathBuf>,
}

fn args() -> Args {
    // Without `--bench` (as `cargo test --benches` runs it) it is a short smoke run, which keeps
    // its recording where $TUOHY_KEEP_RECORDING says (scripts/test checks it with PyPI's mcap).
    let benchmarking = std::env::args().any(|a| a == "--bench");
    let mut a = Args {
        seconds: if benchmarking { 600.0 } else { 3.0 },
        sessions: if benchmarking { 100_000 } else { 2_000 },
        keep: std::env::var_os("TUOHY_KEEP_RECORDING").map(Into::into),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        match flag.as_str() {
            "--seconds" => a.seconds = it.next().and_then(|v| v.parse().ok()).expect("--seconds N"),
            "--sessions" => {
                a.sessions = it
                    .next()
                    .and_then(|v| v.parse().ok())
                    .expect("--sessions N")
            }
            "--keep" => a.keep = it.next().map(Into::into),
            "--bench" => {}
            other => panic!("unknown flag {other}: --seconds N --sessions N --keep FILE"),
        }
    }
    a
}

/// The CPU time of this process's thread named `name`, s (utime + stime from /proc).
fn thread_cpu_s(name: &str) -> Option<f64> {
    let tick = 100.0; // USER_HZ: 100 on every Linux we run on
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let dir = task.ok()?.path();
        if std::fs::read_to_string(dir.join("comm")).ok()?.trim() != name {
            continue;
        }
        let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
        // Fields after the command's closing parenthesis: state is field 3, utime 14, stime 15.
        let rest = &stat[stat.rfind(')')? + 2..];
        let f: Vec<&str> = rest.split(' ').collect();
        let utime: f64 = f.get(11)?.parse().ok()?;
        let stime: f64 = f.get(12)?.parse().ok()?;
        return Some((utime + stime) / tick);
    }
    None
}

fn record(a: &Args, dir: &std::path::Path) {
    let mut config = Config::defaults();
    config.station.device = "sim-demo".into();
    config.station.data_dir = dir.to_path_buf();
    let app = App::start(config, Arc::new(tuohy_model::Params::builtin()), 0).unwrap();
    let station = app.station().expect("a station").clone();
    // The station's requests are answered on channels a runtime awaits.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let start = proto::ClientMessage::StartSession {
        trainee: "bench".into(),
        patient: proto::PatientSpec {
            weight_kg: 70.0,
            height_m: 1.70,
            age_years: 30.0,
        },
        mode: "needle_insertion".into(),
        options: proto::SessionOptions::default(),
    };
    // As a connected controller does: force on.
    assert!(rt.block_on(station.claim_control(1)));
    // The scripted hand goes in and out: start when the needle is out.
    let until = Instant::now() + Duration::from_secs(30);
    while let Err(e) = rt.block_on(station.control(1, start.clone())) {
        assert!(
            Instant::now() < until,
            "the session did not start: {}",
            e.message
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s("recorder").unwrap_or(0.0);
    std::thread::sleep(Duration::from_secs_f64(a.seconds));
    let cpu = thread_cpu_s("recorder").expect("the recorder thread is running") - cpu0;
    let wall = t0.elapsed().as_secs_f64();
    rt.block_on(station.control(1, proto::ClientMessage::EndSession {}))
        .unwrap();
    let dropped = station.recorder_dropped();
    let servo_dropped = station.stats().snapshot().dropped_samples;
    let _ = station.shutdown(); // joins the recorder: the file is finished
    let file = std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    let rec = tuohy_server::recording::read(&file).unwrap();
    assert!(rec.finished);
    let bytes = std::fs::metadata(&file).unwrap().len() as f64;
    let minutes = rec.inputs.len() as f64 / 60_000.0;
    println!(
        "session: {:.1} s in real time, {} ticks recorded, {:.1} MB, servo ring drops {servo_dropped}",
        wall,
        rec.inputs.len(),
        bytes / 1e6
    );
    if let Some(keep) = &a.keep {
        std::fs::copy(&file, keep).unwrap();
        println!("kept the recording at {}", keep.display());
    }
    println!("record_bytes_per_min {:.0}", bytes / minutes);
    println!("record_dropped_samples {dropped}");
    println!("record_cpu_percent {:.2}", cpu / wall * 100.0);
}

fn board(a: &Args, dir: &std::path::Path) {
    let store = SqliteStore::open(&dir.join("board.db")).unwrap();
    let modes = [
        "tutorial",
        "local_anaesthesia",
        "needle_insertion",
        "full_procedure",
    ];
    // A fixed pseudo-random sequence (xorshift): the same store every run.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let t = Instant::now();
    let mut batch = Vec::with_capacity(10_000);
    for i in 0..a.sessions {
        let r = next();
        let dural = r % 20 == 0; // one attempt in twenty punctures the dura: scored zero
        batch.push(FinishedSession {
            trainee: format!("trainee-{:03}", r % 200),
            mode: modes[(r >> 8) as usize % modes.len()].into(),
            started_at_s: 1.7e9 + i as f64 * 60.0,
            duration_s: 60.0 + (r >> 16) as f64 % 600.0,
            score: if dural { 0 } else { ((r >> 24) % 2500) as i64 },
            recording: format!("session-{i}.mcap"),
            ..FinishedSession::default()
        });
        if batch.len() == batch.capacity() {
            store.import_finished(&batch).unwrap();
            batch.clear();
        }
    }
    store.import_finished(&batch).unwrap();
    println!(
        "store: {} sessions generated in {:.1} s",
        a.sessions,
        t.elapsed().as_secs_f64()
    );
    let mut times = Vec::with_capacity(500);
    for i in 0..500 {
        let t = Instant::now();
        let rows = store.best_per_trainee(modes[i % modes.len()], 50).unwrap();
        times.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(!rows.is_empty());
    }
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    println!("leaderboard_query_p50_ms {:.3}", q(0.5));
    println!("leaderboard_query_p99_ms {:.3}", q(0.99));
}

fn main() {
    let a = args();
    let dir = std::env::temp_dir().join(format!("tuohy-bench-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // The store first: the session's last lines are the ones the issue asks for last.
    board(&a, &dir);
    record(&a, &dir);
    std::fs::remove_dir_all(&dir).unwrap();
}
