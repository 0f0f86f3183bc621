//! The servo loop at 1 kHz with the scripted simulated hand (an insertion to the epidural space
//! and back, repeated) and the spine's bone on, against a baseline measured in the same run: the
//! same timer loop on the same CPU doing a fixed workload of about the tick's median cost, timed
//! the way the loop times a tick (so that the host's preemption, which no code of ours can
//! avoid, shows in the baseline's compute figure too). Optionally with a CPU-burning process on
//! the other core.
//!
//! `scripts/bench-servo [--seconds N] [--load]` runs it; the last lines are the figures.
//! Without `--bench` (as `cargo test --benches` runs it) it is a one-second smoke run.

use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use nalgebra::Vector3;
use tuohy_haptics::clock::MonotonicClock;
use tuohy_haptics::rt;
use tuohy_haptics::servo::{Servo, ServoChannels, ServoConfig, ServoThread, ThreadOptions};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_haptics::stats::Histogram;
use tuohy_model::{
    Influences, Model, ModelConfig, Needle, NeedleAngles, Params, Patient, ScaledStack, Terms,
    TipType,
};

const PERIOD_NS: u64 = 1_000_000;
const LATE_NS: u64 = 1_500_000;
const LOOP_CPU: usize = 1;
const BURN_CPU: usize = 0;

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
        seed: 7,
        false_lor: true,
        max_stable_stiffness_n_per_mm: SimDevice::touch_like_facts().max_stiffness_n_per_mm,
    };
    let spine = p
        .spine_for(&stack, 0.5)
        .expect("the builtin spine builds")
        .expect("the builtin parameters have one");
    let m = Model::training(&p, stack, config).expect("the builtin parameters build a model");
    // `--without-spine`: the 1-D model alone, to compare the loop's figures with and without.
    if std::env::args().any(|a| a == "--without-spine") {
        m
    } else {
        m.with_spine(spine)
    }
}

/// The hand's script: an insertion down the midline channel to 4 mm past the epidural space's
/// top at 10 mm/s, half a second there, out, and again.
fn script(m: &Model) -> Script {
    Script::insertion(
        Vector3::zeros(),
        NeedleAngles {
            vertical_deg: 12.0,
            horizontal_deg: 0.0,
        },
        m.stack().dse_mm() + 4.0,
        10.0,
        0.5,
    )
    .repeated()
}

/// The second device's hand, with `--devices 2`: a thumb pushing the syringe's stylus 8 mm into
/// the barrel at 20 mm/s, holding half a second, letting go, and again.
fn thumb() -> SimDevice {
    SimDevice::scripted(
        HandParams::default(),
        Script::insertion(Vector3::zeros(), NeedleAngles::default(), 8.0, 20.0, 0.5).repeated(),
    )
}

/// The loop for `m`, with the syringe fitted and held by a second device when `pair`.
fn servo_for<C: tuohy_haptics::clock::Clock>(
    clock: C,
    m: Model,
    pair: bool,
) -> (Servo<C>, ServoChannels) {
    let (mut servo, mut ch) =
        Servo::new(clock, m, device_facts(), ServoConfig::default()).expect("a valid loop");
    if pair {
        servo.hold_syringe_with(device_facts());
        ch.commands
            .push(tuohy_haptics::servo::Command::SetSyringe(true))
            .expect("an empty command ring");
    }
    (servo, ch)
}

/// A fixed workload: `rounds` of a dependent multiply-add chain, as the baseline's "tick".
fn workload(rounds: u64) -> u64 {
    let mut x: u64 = 1;
    for _ in 0..rounds {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
    x
}

/// How many rounds of [`workload`] take about as long as the loop's median tick: the median of
/// 5,000 ticks of the same model and hand on a fake clock, against the workload's own cost.
fn calibrate(pair: bool) -> (u64, f64) {
    use tuohy_haptics::clock::FakeClock;
    let m = model();
    let mut device = SimDevice::scripted(HandParams::default(), script(&m));
    let mut syringe = thumb();
    let clock = FakeClock::at(1_000_000_000);
    let (mut servo, mut ch) = servo_for(clock.clone(), m, pair);
    let mut costs = Vec::with_capacity(5_000);
    for _ in 0..5_000 {
        clock.advance(PERIOD_NS);
        let t0 = rt::monotonic_ns();
        std::hint::black_box(if pair {
            servo.tick_pair(&mut device, &mut syringe)
        } else {
            servo.tick(&mut device)
        });
        costs.push(rt::monotonic_ns() - t0);
        while ch.samples.pop().is_ok() {}
    }
    costs.sort_unstable();
    let tick_ns = costs[costs.len() / 2] as f64;
    let probe = 100_000;
    let t0 = rt::monotonic_ns();
    std::hint::black_box(workload(probe));
    let per_round = (rt::monotonic_ns() - t0) as f64 / probe as f64;
    ((tick_ns / per_round.max(1e-3)).round() as u64, tick_ns)
}

/// The same timer loop as the servo thread's, doing the fixed workload each period and timing it
/// as the loop times its tick: the baseline.
fn baseline(seconds: f64, rounds: u64) -> (Histogram, Histogram) {
    let periods = Histogram::new(1_000, 20_000);
    let compute = Histogram::new(1_000, 20_000);
    std::thread::scope(|s| {
        s.spawn(|| {
            rt::pin_to_cpu(LOOP_CPU);
            rt::try_realtime(80);
            let ticks = (seconds * 1e9 / PERIOD_NS as f64) as u64;
            let start = rt::monotonic_ns();
            let mut last = start;
            let mut n = 0;
            while n < ticks {
                n += 1;
                rt::sleep_until(start + n * PERIOD_NS);
                let now = rt::monotonic_ns();
                periods.record(now - last);
                last = now;
                std::hint::black_box(workload(rounds));
                compute.record(rt::monotonic_ns() - now);
                if now > start + (n + 1) * PERIOD_NS {
                    n = (now - start) / PERIOD_NS;
                }
            }
        });
    });
    (periods, compute)
}

fn burner() -> Option<Child> {
    let exe = std::env::current_exe().ok()?;
    Command::new(exe).arg("--burn").spawn().ok()
}

fn burn() -> ! {
    rt::pin_to_cpu(BURN_CPU);
    let mut x: u64 = 1;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

fn us(ns: Option<u64>) -> f64 {
    ns.unwrap_or(0) as f64 / 1000.0
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--burn") {
        burn();
    }
    let benchmarking = args.iter().any(|a| a == "--bench");
    let seconds: f64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .map(|s| {
            s.parse()
                .unwrap_or_else(|_| panic!("--seconds takes a number, not `{s}`"))
        })
        .unwrap_or(if benchmarking { 60.0 } else { 1.0 });
    let load = args.iter().any(|a| a == "--load");
    let devices = args
        .iter()
        .position(|a| a == "--devices")
        .and_then(|i| args.get(i + 1))
        .map_or(1, |s| match s.as_str() {
            "1" => 1,
            "2" => 2,
            _ => panic!(
                "--devices takes 1 (the needle) or 2 (the needle and the syringe), not `{s}`"
            ),
        });
    let pair = devices == 2;

    let mut burn = if load { burner() } else { None };
    if load && burn.is_none() {
        eprintln!("warning: could not start the CPU burner");
    }
    std::thread::sleep(Duration::from_millis(200));

    let (rounds, tick_ns) = calibrate(pair);
    eprintln!(
        "baseline: the timer loop with a fixed workload of {rounds} rounds (the tick's median, {:.1} us) for {seconds} s on CPU {LOOP_CPU}",
        tick_ns / 1000.0
    );
    let (base, base_compute) = baseline(seconds, rounds);

    eprintln!(
        "servo: the loop with the scripted hand{} for {seconds} s on CPU {LOOP_CPU}",
        if pair {
            " and a thumb on the syringe's device"
        } else {
            ""
        }
    );
    let m = model();
    let device = SimDevice::scripted(HandParams::default(), script(&m));
    let (servo, mut ch) = servo_for(MonotonicClock, m, pair);
    let options = ThreadOptions {
        realtime_priority: Some(80),
        cpu: Some(LOOP_CPU),
    };
    let thread = if pair {
        ServoThread::spawn_pair(servo, Box::new(device), Box::new(thumb()), options)
    } else {
        ServoThread::spawn(servo, Box::new(device), options)
    }
    .expect("spawn the servo thread");
    eprintln!("servo thread: {}", thread.sched_class());
    // The async side's consumer, as the server will have: it drains the ring every few ms.
    let done = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&done);
    let consumer = std::thread::spawn(move || {
        let mut in_tissue = 0u64;
        let mut lor = 0u64;
        let mut pressed = 0u64;
        while !flag.load(Ordering::Relaxed) {
            while let Ok(s) = ch.samples.pop() {
                in_tissue += u64::from(s.model.in_tissue);
                pressed += u64::from(s.plunger_pressed && s.syringe_device.is_some());
                lor += u64::from(s.model.events.has(tuohy_model::Events::LOSS_OF_RESISTANCE));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        (in_tissue, lor, pressed, ch.stats)
    });
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let stop = thread.stop();
    done.store(true, Ordering::Relaxed);
    let (in_tissue, lor, pressed, stats) = consumer.join().expect("the consumer thread");
    if let Some(child) = burn.as_mut() {
        let _ = child.kill().and_then(|()| child.wait().map(|_| ()));
    }

    let s = stats.snapshot();
    let late = stats.period.count_above(LATE_NS + 1);
    let base_p99 = us(base.quantile_ns(0.99));
    eprintln!(
        "stopped: {stop:?}; {} ticks, {in_tissue} in tissue, {lor} losses of resistance, {pressed} with the syringe's device pressing",
        s.ticks
    );
    if pair && pressed == 0 {
        eprintln!("error: the syringe's device never pressed the plunger: not a two-device run");
        std::process::exit(1);
    }
    println!(
        "load: {}",
        if load {
            "burner on the other core"
        } else {
            "none"
        }
    );
    println!("devices: {devices}");
    println!("ticks: {}", s.ticks);
    println!("baseline_period_p50_us: {:.1}", us(base.quantile_ns(0.5)));
    println!(
        "baseline_period_max_us: {:.1}",
        base.max_ns() as f64 / 1000.0
    );
    println!("baseline_late_ticks: {}", base.count_above(LATE_NS + 1));
    println!(
        "p99_error_ratio: {:.2}",
        (s.period_p99_us - 1000.0).abs() / (base_p99 - 1000.0).abs().max(1.0)
    );
    println!("period_p50_us: {:.1}", s.period_p50_us);
    println!("period_p99_us: {:.1}", s.period_p99_us);
    println!("period_p999_us: {:.1}", s.period_p999_us);
    println!("period_max_us: {:.1}", s.period_max_us);
    println!("late_ticks: {late}");
    println!("dropped_samples: {}", s.dropped_samples);
    println!("tick_compute_p99_us: {:.1}", s.compute_p99_us);
    println!(
        "baseline_compute_p99_us: {:.1}",
        us(base_compute.quantile_ns(0.99))
    );
    println!("baseline_period_p99_us: {base_p99:.1}");
}

fn device_facts() -> &'static tuohy_haptics::DeviceFacts {
    static FACTS: std::sync::OnceLock<tuohy_haptics::DeviceFacts> = std::sync::OnceLock::new();
    FACTS.get_or_init(SimDevice::touch_like_facts)
}
