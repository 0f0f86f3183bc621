//! The servo tick and its thread with the simulated hand: a full insertion, every safety rule,
//! commands, the rings, and the loop's timing.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::model;

use std::sync::{Arc, Mutex};

use nalgebra::Vector3;
use tuohy_haptics::clock::FakeClock;
use tuohy_haptics::device::{BUTTON_1, Device, DeviceError, DeviceFacts, DeviceState};
use tuohy_haptics::render::{FaultCause, SafetyState};
use tuohy_haptics::servo::{
    Command, Sample, Servo, ServoChannels, ServoConfig, ServoThread, StopReason, ThreadOptions,
    TickOutcome,
};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_model::{Events, NeedleAngles};

fn insertion_to_epidural() -> SimDevice {
    let m = model();
    // The hand lags its target by the force over its stiffness: aim a few mm past the space.
    let depth = m.stack().dse_mm() + 4.0;
    let angles = NeedleAngles {
        vertical_deg: 10.0,
        horizontal_deg: 0.0,
    };
    SimDevice::scripted(
        HandParams::default(),
        Script::insertion(Vector3::zeros(), angles, depth, 5.0, 1.0),
    )
}

fn servo(config: ServoConfig) -> (Servo<FakeClock>, ServoChannels, FakeClock) {
    let clock = FakeClock::at(1_000_000_000);
    let (s, ch) = Servo::new(
        clock.clone(),
        model(),
        &SimDevice::touch_like_facts(),
        config,
    )
    .unwrap();
    (s, ch, clock)
}

/// Runs `ticks` ticks at 1 kHz of fake time, collecting every sample.
fn run(
    s: &mut Servo<FakeClock>,
    ch: &mut ServoChannels,
    clock: &FakeClock,
    device: &mut dyn Device,
    ticks: usize,
) -> Vec<Sample> {
    let mut out = Vec::with_capacity(ticks);
    for _ in 0..ticks {
        clock.advance(1_000_000);
        assert_eq!(s.tick(device), TickOutcome::Continue);
        while let Ok(sample) = ch.samples.pop() {
            out.push(sample);
        }
    }
    out
}

#[test]
fn a_scripted_insertion_reaches_the_epidural_space_within_the_devices_limits() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = insertion_to_epidural();
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 16_000);
    let lor = samples
        .iter()
        .position(|x| x.model.events.has(Events::LOSS_OF_RESISTANCE));
    let deepest = samples.iter().map(|x| x.model.depth_mm).fold(0.0, f64::max);
    assert!(
        lor.is_some(),
        "the needle reached the epidural space (deepest {deepest} mm)"
    );
    let max = samples
        .iter()
        .map(|x| x.rendered_force_n.norm())
        .fold(0.0, f64::max);
    assert!(max <= 3.3 + 1e-9, "{max} N rendered");
    assert!(max > 1.5, "the pops are felt: {max} N");
    // The model force is what everything reports; it exceeds what the device renders.
    let model_max = samples
        .iter()
        .map(|x| x.model.force.axial_n)
        .fold(0.0, f64::max);
    assert!(model_max > 10.0, "{model_max}");
    // The hand overshoots after the flavum's pop: the tip runs ahead of the 5 mm/s script.
    let fastest = samples
        .iter()
        .map(|x| x.model.axial_velocity_mm_s)
        .fold(0.0, f64::max);
    assert!(fastest > 8.0, "{fastest} mm/s");
    assert_eq!(ch.stats.snapshot().dropped_samples, 0);
}

#[test]
fn the_force_ramps_in_at_start() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    // A hand pressing on the skin from the first tick.
    let mut dev = SimDevice::scripted(
        HandParams::default(),
        Script::insertion(
            Vector3::new(0.0, 0.0, 21.0),
            NeedleAngles::default(),
            25.0,
            20.0,
            5.0,
        ),
    );
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 900);
    assert!(samples[0].safety_gain < 0.01);
    assert!(
        (samples[250].safety_gain - 0.5).abs() < 0.01,
        "{}",
        samples[250].safety_gain
    );
    assert!(
        samples
            .windows(2)
            .all(|w| w[1].safety_gain >= w[0].safety_gain)
    );
    assert_eq!(samples[899].safety_gain, 1.0);
    assert_eq!(s.safety_state(), SafetyState::Engaged);
}

/// A sim device with faults injected at given ticks.
struct Faulty {
    inner: SimDevice,
    tick: usize,
    nan_at: Option<usize>,
    force_error_at: Option<usize>,
    fatal_at: Option<usize>,
    panic_at: Option<usize>,
    written: Arc<Mutex<Vec<Vector3<f64>>>>,
}

impl Faulty {
    fn new(inner: SimDevice) -> Self {
        Self {
            inner,
            tick: 0,
            nan_at: None,
            force_error_at: None,
            fatal_at: None,
            panic_at: None,
            written: Arc::default(),
        }
    }
}

impl Device for Faulty {
    fn facts(&self) -> &DeviceFacts {
        self.inner.facts()
    }

    fn read(&mut self, t_ns: u64) -> Result<DeviceState, DeviceError> {
        self.tick += 1;
        if self.panic_at == Some(self.tick) {
            panic!("injected panic in the device read");
        }
        if self.fatal_at == Some(self.tick) {
            return Err(DeviceError::Fatal("injected communication error".into()));
        }
        let mut s = self.inner.read(t_ns)?;
        if self.nan_at == Some(self.tick) {
            s.position_mm.x = f64::NAN;
        }
        Ok(s)
    }

    fn write(&mut self, force_n: Vector3<f64>) -> Result<(), DeviceError> {
        self.written.lock().unwrap().push(force_n);
        self.inner.write(force_n)?;
        if self.force_error_at == Some(self.tick) {
            return Err(DeviceError::Force("injected: exceeded max force"));
        }
        Ok(())
    }
}

/// A hand pushing into the interspinous ligament and holding there: a steady force.
fn pushing_hand() -> SimDevice {
    SimDevice::scripted(
        HandParams::default(),
        Script::insertion(Vector3::zeros(), NeedleAngles::default(), 30.0, 10.0, 30.0),
    )
}

#[test]
fn a_nan_from_the_device_cuts_the_force_until_the_user_lets_go() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = Faulty::new(pushing_hand());
    dev.nan_at = Some(4000);
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 4100);
    assert!(samples[3998].rendered_force_n.norm() > 0.5);
    assert!(
        samples[3999]
            .model
            .flags
            .has(tuohy_model::Flags::INVALID_INPUT)
    );
    // Not one tick of zero and back: latched, while the hand still pushes.
    assert!(
        samples[3999..]
            .iter()
            .all(|x| x.rendered_force_n == Vector3::zeros())
    );
    assert!(matches!(
        s.safety_state(),
        SafetyState::Faulted {
            cause: FaultCause::NonFinite,
            ..
        }
    ));
}

#[test]
fn a_gateway_that_goes_away_leaves_no_force() {
    let (mut s, ch, clock) = servo(ServoConfig::default());
    let mut dev = pushing_hand();
    for _ in 0..4000 {
        clock.advance(1_000_000);
        s.tick(&mut dev);
    }
    assert!(dev.last_force_n().norm() > 0.5);
    drop(ch);
    clock.advance(1_000_000);
    s.tick(&mut dev);
    assert_eq!(dev.last_force_n(), Vector3::zeros());
}

#[test]
fn a_new_model_waits_until_the_needle_is_out_of_the_tissue() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let script = Script::insertion(Vector3::zeros(), NeedleAngles::default(), 30.0, 20.0, 1.0);
    let mut dev = SimDevice::scripted(HandParams::default(), script);
    let inside = run(&mut s, &mut ch, &clock, &mut dev, 2500);
    assert!(inside.last().unwrap().model.in_tissue);
    ch.models.push(Box::new(model())).unwrap();
    let during = run(&mut s, &mut ch, &clock, &mut dev, 500);
    assert!(
        ch.retired.pop().is_err(),
        "not swapped while the needle is in"
    );
    assert!(
        during
            .iter()
            .all(|x| x.model.in_tissue && x.rendered_force_n.norm() > 0.5),
        "no drop of the force"
    );
    let after = run(&mut s, &mut ch, &clock, &mut dev, 3000);
    assert!(!after.last().unwrap().model.in_tissue);
    assert!(ch.retired.pop().is_ok(), "swapped once the needle was out");
}

#[test]
fn the_ramp_starts_at_the_first_tick_however_late() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    clock.advance(2_000_000_000); // the device took two seconds to open
    let mut dev = pushing_hand();
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 300);
    assert!(samples[0].safety_gain == 0.0 && samples[299].safety_gain < 0.7);
}

#[test]
fn a_model_stiffer_than_the_device_is_refused() {
    let facts = SimDevice::touch_like_facts();
    let scaled = ServoConfig {
        patient_from_device: nalgebra::Similarity3::from_scaling(2.0),
        ..ServoConfig::default()
    };
    let err = Servo::new(FakeClock::at(0), model(), &facts, scaled)
        .err()
        .unwrap();
    assert!(
        err.to_string().contains("above the device's 0.5 N/mm"),
        "{err}"
    );
    let zero = ServoConfig {
        period_ns: 0,
        ..ServoConfig::default()
    };
    let err = Servo::new(FakeClock::at(0), model(), &facts, zero)
        .err()
        .unwrap();
    assert!(err.to_string().contains("servo period 0 ns"));
}

#[test]
fn a_device_force_error_cuts_the_force_until_the_user_lets_go() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = Faulty::new(pushing_hand());
    dev.force_error_at = Some(4000);
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 8000);
    assert!(samples[3999].rendered_force_n.norm() > 0.5);
    // Still pushing into the ligament: zero, however long.
    assert!(
        samples[4000..8000]
            .iter()
            .all(|x| x.rendered_force_n == Vector3::zeros())
    );
    assert!(matches!(
        s.safety_state(),
        SafetyState::Faulted {
            cause: FaultCause::DeviceForce,
            ..
        }
    ));
    assert_eq!(ch.stats.snapshot().faults, 1);
}

#[test]
fn after_a_fault_the_force_re_engages_only_once_small_then_ramps() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    // In, hold briefly (fault while there), then out of the tissue: the force falls to zero.
    let script = Script::insertion(Vector3::zeros(), NeedleAngles::default(), 30.0, 20.0, 0.5);
    let mut dev = Faulty::new(SimDevice::scripted(HandParams::default(), script));
    dev.force_error_at = Some(2200);
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 6000);
    let back = samples[2200..]
        .iter()
        .position(|x| x.safety_gain > 0.0)
        .unwrap()
        + 2200;
    let quiet_from = samples[2200..]
        .iter()
        .position(|x| x.model.force_n.norm() < 0.5)
        .unwrap()
        + 2200;
    assert!(
        back >= quiet_from + 200,
        "re-engaged at {back}, quiet from {quiet_from}"
    );
    assert!(samples[back].safety_gain < 0.01, "it ramps in");
}

#[test]
fn a_streak_of_late_ticks_cuts_the_force_at_once() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = pushing_hand();
    let samples = run(&mut s, &mut ch, &clock, &mut dev, 4000);
    assert!(samples.last().unwrap().rendered_force_n.norm() > 0.5);
    // Two late ticks are tolerated.
    for _ in 0..2 {
        clock.advance(2_000_000);
        s.tick(&mut dev);
    }
    let x = run(&mut s, &mut ch, &clock, &mut dev, 1);
    assert!(
        x[0].rendered_force_n.norm() > 0.5,
        "two late ticks do not cut"
    );
    for _ in 0..3 {
        clock.advance(2_000_000);
        s.tick(&mut dev);
    }
    let sample = std::iter::from_fn(|| ch.samples.pop().ok()).last().unwrap();
    assert_eq!(sample.rendered_force_n, Vector3::zeros());
    assert_eq!(ch.stats.snapshot().late_ticks, 5);
    assert!(matches!(
        s.safety_state(),
        SafetyState::Faulted {
            cause: FaultCause::LateStreak,
            ..
        }
    ));
}

#[test]
fn disarm_zeroes_at_once_and_arm_waits_for_a_small_force() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = pushing_hand();
    run(&mut s, &mut ch, &clock, &mut dev, 4000);
    // Even behind a full queue of commands, the disarm takes effect at the next tick.
    while ch.commands.push(Command::SetPlunger(false)).is_ok() {}
    ch.arm.disarm();
    let after = run(&mut s, &mut ch, &clock, &mut dev, 10);
    assert!(after.iter().all(|x| x.rendered_force_n == Vector3::zeros()));
    ch.arm.arm();
    let still = run(&mut s, &mut ch, &clock, &mut dev, 500);
    assert!(
        still.iter().all(|x| x.safety_gain == 0.0),
        "the hand still pushes in the ligament"
    );
}

#[test]
fn button_1_toggles_the_syringe_and_commands_reach_the_loop() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = SimDevice::new(HandParams::default());
    let press = |dev: &mut SimDevice, b: u8| {
        dev.command(&tuohy_haptics::DeviceCommand::HandTarget {
            position_mm: Vector3::new(0.0, 0.0, 20.0),
            rotation: nalgebra::UnitQuaternion::identity(),
            buttons: b,
        })
    };
    press(&mut dev, BUTTON_1);
    assert!(run(&mut s, &mut ch, &clock, &mut dev, 2)[1].syringe_fitted);
    press(&mut dev, 0);
    run(&mut s, &mut ch, &clock, &mut dev, 2);
    press(&mut dev, BUTTON_1);
    assert!(!run(&mut s, &mut ch, &clock, &mut dev, 2)[1].syringe_fitted);
    ch.commands.push(Command::SetSyringe(true)).unwrap();
    ch.commands.push(Command::SetPlunger(true)).unwrap();
    let x = run(&mut s, &mut ch, &clock, &mut dev, 1)[0];
    assert!(x.syringe_fitted && x.plunger_pressed);
    // A new model goes in; the old one comes back out to be freed here.
    ch.models.push(Box::new(model())).unwrap();
    run(&mut s, &mut ch, &clock, &mut dev, 1);
    assert!(ch.retired.pop().is_ok());
}

#[test]
fn a_full_sample_ring_counts_drops_and_the_loop_goes_on() {
    let config = ServoConfig {
        sample_capacity: 100,
        ..ServoConfig::default()
    };
    let (mut s, ch, clock) = servo(config);
    let mut dev = pushing_hand();
    for _ in 0..1000 {
        clock.advance(1_000_000);
        assert_eq!(s.tick(&mut dev), TickOutcome::Continue);
    }
    let st = ch.stats.snapshot();
    assert_eq!(st.ticks, 1000);
    assert_eq!(st.dropped_samples, 900);
}

#[test]
fn a_fatal_device_error_stops_the_loop() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = Faulty::new(pushing_hand());
    dev.fatal_at = Some(50);
    run(&mut s, &mut ch, &clock, &mut dev, 49);
    clock.advance(1_000_000);
    assert_eq!(
        s.tick(&mut dev),
        TickOutcome::Stop(StopReason::DeviceFailed(
            "injected communication error".into()
        ))
    );
    assert_eq!(
        *dev.written.lock().unwrap().last().unwrap(),
        Vector3::zeros(),
        "the failed frame still ends with zero force"
    );
}

#[test]
fn the_thread_ticks_at_1_khz_and_stops_with_zero_force() {
    let clock = tuohy_haptics::clock::MonotonicClock;
    let (s, ch) = Servo::new(
        clock,
        model(),
        &SimDevice::touch_like_facts(),
        ServoConfig::default(),
    )
    .unwrap();
    let dev = Faulty::new(pushing_hand());
    let written = Arc::clone(&dev.written);
    let t = ServoThread::spawn(s, Box::new(dev), ThreadOptions::default()).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(3000));
    assert_eq!(t.stop(), StopReason::Requested);
    let st = ch.stats.snapshot();
    assert!(
        (2700..=3050).contains(&st.ticks),
        "{} ticks in 3 s",
        st.ticks
    );
    let forces = written.lock().unwrap();
    assert!(
        forces[forces.len() - 2].norm() > 0.3,
        "force was on before the stop"
    );
    assert_eq!(*forces.last().unwrap(), Vector3::zeros());
}

#[test]
fn a_panic_in_the_tick_stops_the_thread_with_zero_force() {
    let (s, _ch) = Servo::new(
        tuohy_haptics::clock::MonotonicClock,
        model(),
        &SimDevice::touch_like_facts(),
        ServoConfig::default(),
    )
    .unwrap();
    let mut dev = Faulty::new(pushing_hand());
    dev.panic_at = Some(200);
    let written = Arc::clone(&dev.written);
    let t = ServoThread::spawn(s, Box::new(dev), ThreadOptions::default()).unwrap();
    while !t.is_finished() {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(t.stop(), StopReason::Panicked);
    assert_eq!(*written.lock().unwrap().last().unwrap(), Vector3::zeros());
}

/// A flat skin at z = 0 that pushes back at 0.5 N per mm pressed in.
struct FlatBack;

impl tuohy_haptics::servo::Surface for FlatBack {
    fn force_n(&self, tip_mm: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, (-tip_mm.z * 0.5).max(0.0))
    }
}

#[test]
fn palpating_feels_the_surface_and_leaves_the_needle_model_alone() {
    let (mut s, mut ch, clock) = servo(ServoConfig::default());
    let mut dev = pushing_hand(); // pushes 30 mm in along the needle
    ch.surfaces.push(Box::new(FlatBack)).ok().unwrap();
    ch.commands.push(Command::SetPalpation(true)).unwrap();
    let out = run(&mut s, &mut ch, &clock, &mut dev, 3000);
    let last = out.last().unwrap();
    assert!(last.palpating);
    assert!(
        out.iter().all(|x| !x.model.in_tissue),
        "the needle never entered"
    );
    // The hand pushes 10 N against a 0.5 N/mm surface capped by the device: the rendered force
    // points up out of the back and holds the tip at the surface's depth.
    assert!(last.rendered_force_n.z > 1.0, "{:?}", last.rendered_force_n);
    assert!(last.tip_mm.z < 0.0 && last.tip_mm.z > -30.0);
    assert!(
        out.iter().all(|x| x.model.t_s == 0.0),
        "the model was not stepped"
    );
    // Back to the needle: the model steps again. The tip, pressed below the skin by the finger,
    // never crossed the skin as a needle: no track, so no sudden puncture.
    ch.commands.push(Command::SetPalpation(false)).unwrap();
    let out = run(&mut s, &mut ch, &clock, &mut dev, 200);
    let last = out.last().unwrap();
    assert!(!last.palpating);
    assert!(last.model.t_s > 0.1);
    assert!(!last.model.in_tissue);
}
