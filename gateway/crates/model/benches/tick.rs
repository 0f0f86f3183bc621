//! One model evaluation (one servo tick) on a realistic trajectory: a 5 mm/s insertion through
//! every layer to the epidural space with the plunger pressed, a withdrawal out of the skin, and
//! again, cycling. Criterion measures the mean and median; a second pass times every tick on its
//! own to give the tail, with the timer's own cost measured in the same run as the baseline.
//!
//! `scripts/bench-model` runs it and prints the figures.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::Criterion;
use nalgebra::Vector3;
use tuohy_model::{
    Influences, Model, ModelConfig, ModelInput, Needle, Params, Patient, ScaledStack, Terms,
    TipType,
};

fn model() -> Model {
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(
        &p.stack,
        &Patient::new(70.0, 1.70, 30.0).expect("valid patient"),
    );
    let config = ModelConfig {
        needle: Needle::from_gauge(&p.needles, TipType::Beveled, "18G").expect("18G exists"),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 42,
        false_lor: true,
        max_stable_stiffness_n_per_mm: 0.9,
    };
    Model::training(&p, stack, config).expect("the builtin parameters build a model")
}

/// The trajectory at 1 kHz: in to 2 mm past the epidural space's top and out again.
fn trajectory(model: &Model) -> Vec<ModelInput> {
    let target = model.stack().dse_mm() + 2.0;
    let speed = 5.0;
    let dt = 0.001;
    let mut inputs = Vec::new();
    let mut push = |depth: f64, v: f64, plunger: bool| {
        inputs.push(ModelInput {
            dt_s: dt,
            // A hand is never exactly on the line: a small wobble loads the restriction spring.
            tip_mm: Vector3::new(0.3 * (depth * 0.7).sin(), 0.2, -depth),
            direction: Vector3::new(0.0, 0.2, -1.0),
            velocity_mm_s: Vector3::new(0.0, 0.0, -v),
            syringe_fitted: true,
            plunger_pressed: plunger,
        })
    };
    let n = (target / (speed * dt)) as usize;
    for i in 0..n {
        push(-1.0 + i as f64 * speed * dt, speed, i % 2000 > 1000);
    }
    for i in 0..n {
        push(target - i as f64 * speed * dt, -speed, false);
    }
    inputs
}

fn bench_tick(c: &mut Criterion) {
    let mut m = model();
    let inputs = trajectory(&m);
    let mut i = 0;
    c.bench_function("model_tick", |b| {
        b.iter(|| {
            let out = m.step(black_box(&inputs[i]));
            i = if i + 1 == inputs.len() { 0 } else { i + 1 };
            black_box(out)
        })
    });
}

fn percentile(sorted: &[u64], q: f64) -> u64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Times `ticks` ticks one by one, and the same loop around nothing.
fn tail(ticks: usize) {
    let mut m = model();
    let inputs = trajectory(&m);
    let mut timed = Vec::with_capacity(ticks);
    let mut baseline = Vec::with_capacity(ticks);
    for k in 0..ticks {
        let input = &inputs[k % inputs.len()];
        let t0 = Instant::now();
        black_box(m.step(black_box(input)));
        timed.push(t0.elapsed().as_nanos() as u64);
        let t0 = Instant::now();
        black_box(black_box(input));
        baseline.push(t0.elapsed().as_nanos() as u64);
    }
    timed.sort_unstable();
    baseline.sort_unstable();
    println!("tail_ticks: {ticks}");
    println!("timed_tick_p50_ns: {}", percentile(&timed, 0.50));
    println!("timed_tick_p99_ns: {}", percentile(&timed, 0.99));
    println!("timed_tick_p999_ns: {}", percentile(&timed, 0.999));
    println!("timed_tick_max_ns: {}", timed[timed.len() - 1]);
    println!("timer_baseline_p50_ns: {}", percentile(&baseline, 0.50));
    println!("timer_baseline_p99_ns: {}", percentile(&baseline, 0.99));
}

fn main() {
    let quick = std::env::var_os("TUOHY_BENCH_QUICK").is_some();
    let mut c = Criterion::default().configure_from_args();
    if quick {
        c = c
            .warm_up_time(Duration::from_millis(200))
            .measurement_time(Duration::from_millis(500))
            .sample_size(20);
    }
    bench_tick(&mut c);
    c.final_summary();
    // `cargo bench` passes `--bench`; without it (`cargo test --benches`) criterion only checks
    // that the benchmark runs, and the tail pass is a short smoke run too.
    let benchmarking = std::env::args().any(|a| a == "--bench");
    tail(if quick || !benchmarking {
        20_000
    } else {
        2_000_000
    });
}
