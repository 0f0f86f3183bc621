//! One model evaluation (one servo tick) on a realistic trajectory: a 5 mm/s insertion through
//! every layer to the epidural space with the plunger pressed, a withdrawal out of the skin, a
//! strike on a lamina and a push into it, and again, cycling. With the spine's bone on (as the
//! station runs it) and, as the baseline in the same run, without. Criterion measures the mean and
//! median; a second pass times every tick on its own to give the tail, with the timer's own cost
//! measured in the same run as the baseline; a third times whole-path casts through the spine
//! (from the skin to 120 mm deep, the entries spread over the lumbar spine): the soft tissue
//! along the path and the bone it meets, as a track's start casts them. The trajectory also has a
//! paramedian insertion that turns as it goes, so ticks that cast again are among those timed.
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
    let m = model_without_spine();
    let p = Params::builtin();
    let spine = p
        .spine_for(m.stack(), 0.5)
        .expect("the builtin spine builds")
        .expect("the builtin parameters have one");
    m.with_spine(spine)
}

fn model_without_spine() -> Model {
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
    let axis = Vector3::new(0.0, 0.2, -1.0).normalize();
    let mut push = |depth: f64, v: f64, plunger: bool| {
        inputs.push(ModelInput {
            dt_s: dt,
            // Along the needle, down the midline channel between the processes (about 11
            // degrees cephalad); a hand is never exactly on the line: a small wobble loads the
            // restriction spring.
            tip_mm: axis * depth + Vector3::new(0.3 * (depth * 0.7).sin(), 0.2, 0.0),
            direction: axis,
            velocity_mm_s: axis * v,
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
    // Onto L3's lamina 8 mm off the midline at the target angle, 4 mm into it, and out.
    let dir = tuohy_model::NeedleAngles {
        vertical_deg: 12.5,
        horizontal_deg: 0.0,
    }
    .direction();
    let entry = Vector3::new(8.0, 35.0, 0.0);
    let depth = 55.0;
    let n = (depth / (speed * dt)) as usize;
    for i in 0..2 * n {
        let along = if i < n { i } else { 2 * n - i } as f64 * speed * dt - 1.0;
        inputs.push(ModelInput {
            dt_s: dt,
            tip_mm: entry + dir * along,
            direction: dir,
            velocity_mm_s: dir * if i < n { speed } else { -speed },
            syringe_fitted: true,
            plunger_pressed: false,
        });
    }
    // Paramedian: 12 mm left of the midline (x is the patient's left) and 10 mm caudal, turning from 3 to 14 degrees medial on the way
    // in (a path cast again every 2 degrees), and straight out.
    let entry = Vector3::new(12.0, -10.0, 0.0);
    let depth = 55.0;
    let n = (depth / (speed * dt)) as usize;
    for i in 0..2 * n {
        let f = if i < n { i } else { 2 * n - i } as f64 / n as f64;
        let dir = Vector3::new(-0.05 - 0.2 * f, 0.27, -1.0).normalize();
        inputs.push(ModelInput {
            dt_s: dt,
            tip_mm: entry + dir * (f * depth - 1.0),
            direction: dir,
            velocity_mm_s: dir * if i < n { speed } else { -speed },
            syringe_fitted: true,
            plunger_pressed: i < n,
        });
    }
    inputs
}

fn bench_tick(c: &mut Criterion) {
    for (name, mut m) in [
        ("model_tick", model()),
        ("model_tick_without_spine", model_without_spine()),
    ] {
        let inputs = trajectory(&m);
        let mut i = 0;
        c.bench_function(name, |b| {
            b.iter(|| {
                let out = m.step(black_box(&inputs[i]));
                i = if i + 1 == inputs.len() { 0 } else { i + 1 };
                black_box(out)
            })
        });
    }
}

/// Whole-path casts through the spine: from the skin to 120 mm deep along the needle, from
/// entries spread over L1-S1 and 25 mm either side of the midline, at angles from 0 to 25
/// degrees cephalad; each timed on its own.
fn casts(count: usize) {
    let m = model();
    let spine = m.spine().expect("the model has the spine");
    let mut timed = Vec::with_capacity(count);
    let mut soft = Vec::with_capacity(count);
    let mut path = tuohy_model::soft::PathLayers::default();
    let mut hits = 0usize;
    for k in 0..count {
        let f = |n: usize| (k * n % 997) as f64 / 997.0;
        let entry = Vector3::new(-25.0 + 50.0 * f(389), -90.0 + 180.0 * f(613), 0.0);
        let dir = tuohy_model::NeedleAngles {
            vertical_deg: 25.0 * f(211),
            horizontal_deg: -10.0 + 20.0 * f(157),
        }
        .direction();
        let end = entry + dir * 120.0;
        let t0 = Instant::now();
        spine
            .soft()
            .cast(black_box(&entry), black_box(&dir), 120.0, &mut path);
        let t1 = Instant::now();
        let hit = black_box(spine.cast_segment(black_box(&entry), black_box(&end)));
        timed.push(t0.elapsed().as_nanos() as u64);
        soft.push((t1 - t0).as_nanos() as u64);
        black_box(&path);
        hits += usize::from(hit.is_some());
    }
    timed.sort_unstable();
    soft.sort_unstable();
    println!("anatomy_casts: {count} ({hits} meet bone)");
    println!("soft_tissue_cast_p50_ns: {}", percentile(&soft, 0.50));
    println!("soft_tissue_cast_p99_ns: {}", percentile(&soft, 0.99));
    println!("anatomy_cast_p50_ns: {}", percentile(&timed, 0.50));
    println!("anatomy_cast_p99_ns: {}", percentile(&timed, 0.99));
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
    casts(if quick || !benchmarking {
        10_000
    } else {
        1_000_000
    });
}
