//! `/api/live` under load: 200 watching clients at 120 Hz on loopback while the loop runs the
//! scripted insertion (`sim-demo`), and the loop's period measured in the same run without and
//! with them. `scripts/bench-live [--seconds N] [--clients N]` runs it; the last lines are the
//! figures. Without `--bench` (as `cargo test --benches` runs it) it is a short smoke run.

use std::sync::Arc;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tuohy_haptics::stats::quantile_of_counts;
use tuohy_protocol::{ClientMessage, Role};
use tuohy_server::{App, Config};

const RATE_HZ: u32 = 120;
/// Each client's first second (the others still connecting) is not counted.
const WARM_UP: Duration = Duration::from_secs(1);

fn arg(args: &[String], name: &str, default: f64) -> f64 {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |s| {
            s.parse()
                .unwrap_or_else(|_| panic!("{name} takes a number, not `{s}`"))
        })
}

/// The loop's period p99 over `seconds`, from the difference of two histogram readings.
async fn period_p99_us(app: &App, seconds: f64) -> f64 {
    let h = &app.station().expect("a station").stats().period;
    let before = h.counts();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let after = h.counts();
    let diff: Vec<u64> = after.iter().zip(&before).map(|(a, b)| a - b).collect();
    quantile_of_counts(&diff, h.bucket_ns(), 0.99).unwrap_or(0) as f64 / 1000.0
}

struct ClientResult {
    frames: u64,
    counted_s: f64,
    latencies_us: Vec<u32>,
}

/// The little a watcher reads of a frame here: its type and its sample's time.
#[derive(serde::Deserialize)]
struct Frame {
    #[serde(rename = "type")]
    kind: String,
    sample: Option<SampleTime>,
}

#[derive(serde::Deserialize)]
struct SampleTime {
    time: tuohy_protocol::Time,
}

async fn watcher(url: String, seconds: f64) -> ClientResult {
    let (mut ws, _) = tokio_tungstenite::connect_async_with_config(&url, None, true)
        .await
        .expect("connect");
    let hello = ClientMessage::Hello {
        version: tuohy_protocol::VERSION,
        role: Role::Watch,
        rate_hz: Some(RATE_HZ),
    };
    ws.send(Message::Text(
        serde_json::to_string(&hello).expect("json").into(),
    ))
    .await
    .expect("hello");
    let mut frames = 0;
    let mut latencies_us = Vec::with_capacity((seconds * f64::from(RATE_HZ) * 1.1) as usize);
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
    let mut counting_from = None;
    loop {
        let next = tokio::time::timeout_at(deadline, ws.next()).await;
        let Ok(Some(Ok(Message::Text(t)))) = next else {
            if next.is_err() {
                break;
            }
            continue;
        };
        let now = tuohy_haptics::rt::monotonic_ns();
        if let Ok(Frame {
            kind,
            sample: Some(sample),
        }) = serde_json::from_str::<Frame>(&t)
            && kind == "state"
        {
            match counting_from {
                None => counting_from = Some(tokio::time::Instant::now()), // the first frame
                Some(t) if t.elapsed() > WARM_UP => {
                    frames += 1;

                    latencies_us.push(
                        u32::try_from(now.saturating_sub(sample.time.as_ns()) / 1000)
                            .unwrap_or(u32::MAX),
                    );
                }
                Some(_) => {}
            }
        }
    }
    let _ = ws.close(None).await;
    let counted_s = counting_from.map_or(0.0, |t| {
        deadline
            .saturating_duration_since(t + WARM_UP)
            .as_secs_f64()
    });
    ClientResult {
        frames,
        counted_s,
        latencies_us,
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let benchmarking = args.iter().any(|a| a == "--bench");
    let seconds = arg(&args, "--seconds", if benchmarking { 60.0 } else { 2.0 });
    let clients = arg(&args, "--clients", if benchmarking { 200.0 } else { 10.0 }) as usize;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    runtime.block_on(async move {
        let mut config = Config::defaults();
        config.station.device = "sim-demo".into();
        config.station.data_dir =
            std::env::temp_dir().join(format!("tuohy-bench-live-{}", std::process::id()));
        let data = config.station.data_dir.clone();
        config.server.max_clients = clients + 8;
        // They all connect at once: each waits for its hello within the pending budget.
        config.server.max_pending_clients = (clients + 8).min(1000);
        // Every client is on 127.0.0.1: the listener's limits must hold them all.
        let c = &mut config.server.connections;
        c.max = c.max.max(clients + 64);
        c.max_per_address = c.max;
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().expect("addr");
        let app = App::start(
            config,
            Arc::new(tuohy_model::Params::builtin()),
            addr.port(),
        )
        .expect("station");
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(tuohy_server::serve(app.clone(), listener, async move {
            let _ = stopped.await;
        }));
        tokio::time::sleep(Duration::from_millis(500)).await;

        // How old the newest sample is when a client could read it (the pump's freshness), for
        // telling a stale sample from a late delivery.
        let probe_app = app.clone();
        let probe = tokio::spawn(async move {
            let rx = probe_app.station().expect("a station").latest();
            let mut ages = Vec::new();
            for _ in 0..3000 {
                tokio::time::sleep(Duration::from_millis(1)).await;
                let json = rx.borrow().as_ref().map(|l| l.json.clone());
                if let Some(j) = json {
                    let v: serde_json::Value = serde_json::from_str(&j).expect("json");
                    let ns = v["time"]["sec"].as_u64().unwrap_or(0) * 1_000_000_000
                        + v["time"]["nsec"].as_u64().unwrap_or(0);
                    ages.push(tuohy_haptics::rt::monotonic_ns().saturating_sub(ns) / 1000);
                }
            }
            ages.sort_unstable();
            ages.get(ages.len() * 99 / 100).copied().unwrap_or(0) as f64 / 1000.0
        });
        eprintln!("the loop without clients for {seconds} s");
        let without = period_p99_us(&app, seconds).await;

        eprintln!("{clients} clients at {RATE_HZ} Hz for {seconds} s");
        let url = format!("ws://{addr}/api/live");
        let tasks: Vec<_> = (0..clients)
            .map(|_| tokio::spawn(watcher(url.clone(), seconds + 2.0)))
            .collect();
        tokio::time::sleep(Duration::from_millis(2000)).await; // all connected and counting
        let with = period_p99_us(&app, seconds).await;
        let mut results = Vec::with_capacity(clients);
        for t in tasks {
            results.push(t.await.expect("client task"));
        }
        let staleness_p99_ms = probe.await.unwrap_or(0.0);
        let _ = stop.send(());
        let _ = server.await;

        let min_ratio = results
            .iter()
            .map(|r| r.frames as f64 / (r.counted_s * f64::from(RATE_HZ)).max(1.0))
            .fold(f64::MAX, f64::min);
        let mut all: Vec<u32> = results
            .iter()
            .flat_map(|r| r.latencies_us.iter().copied())
            .collect();
        all.sort_unstable();
        let p = |q: f64| {
            all.get(((all.len().max(1) - 1) as f64 * q) as usize)
                .copied()
                .unwrap_or(0) as f64
                / 1000.0
        };
        let s = app.station().expect("a station").stats().snapshot();
        println!("sample_to_client_p50_ms: {:.2}", p(0.5));
        println!("sample_to_client_p90_ms: {:.2}", p(0.9));
        println!("sample_to_client_p999_ms: {:.2}", p(0.999));
        println!("newest_sample_age_p99_ms: {staleness_p99_ms:.2}");
        println!("dropped_samples: {}", s.dropped_samples);
        println!("late_ticks: {}", s.late_ticks);
        println!("clients: {clients}");
        println!("frames_per_client_min_ratio: {min_ratio:.3}");
        println!("sample_to_client_p99_ms: {:.2}", p(0.99));
        println!("period_p99_us_with_clients: {with:.1}");
        println!("period_p99_us_without_clients: {without:.1}");
        // Its database and recordings are the run's own: gone with it.
        if let Err(e) = std::fs::remove_dir_all(&data) {
            eprintln!("could not remove {}: {e}", data.display());
        }
    });
}
