//! A session played back from its device input steps the model exactly as it was: every tick's
//! model output equal, bit for bit, through commands, slider changes, an uneven clock and a model
//! swapped in mid-run.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use nalgebra::Vector3;
use tuohy_haptics::clock::FakeClock;
use tuohy_haptics::device::{Device, DeviceError, RecordedInputs};
use tuohy_haptics::replay::{ReplayDevice, ReplayFrame};
use tuohy_haptics::servo::{Command, Sample, Servo, ServoConfig, TickOutcome};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_model::{
    Influences, Model, ModelConfig, NeedleAngles, Params, Patient, ScaledStack, Terms, TipType,
};

fn model(seed: u64) -> Model {
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(82.0, 1.76, 41.0).unwrap());
    let config = ModelConfig {
        needle: tuohy_model::Needle::from_gauge(&p.needles, TipType::Beveled, "17G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed,
        false_lor: true,
        // Through the tests' motion scale of 1.5.
        max_stable_stiffness_n_per_mm: SimDevice::touch_like_facts().max_stiffness_n_per_mm / 1.5,
    };
    Model::training(&p, stack, config).unwrap()
}

/// A period around 1 ms with a deterministic jitter of up to +-150 us.
fn period_ns(i: u64) -> u64 {
    1_000_000 + (i * 7919 % 301) * 1000 - 150_000
}

/// Runs a live session: an idle model first, then the session's model swapped in, an insertion
/// past the epidural space, sliders moved, the syringe fitted and the plunger pressed (by the keys'
/// thumb, or with `pair` by a second device pushing the syringe's stylus). Returns the session's
/// samples (those of the swapped-in model).
fn live_session(pair: bool) -> Vec<Sample> {
    let clock = FakeClock::at(5_000_000_000);
    let facts = SimDevice::touch_like_facts();
    let config = ServoConfig {
        patient_from_device: nalgebra::Similarity3::from_scaling(1.5),
        ..ServoConfig::default()
    };
    let (mut servo, mut ch) = Servo::new(clock.clone(), model(1), &facts, config).unwrap();
    if pair {
        servo.hold_syringe_with(&facts);
    }
    // The syringe's stylus, pressed 6 mm in and let go twice.
    let mut thumb = SimDevice::scripted(
        HandParams::default(),
        Script::insertion(Vector3::zeros(), NeedleAngles::default(), 6.0, 12.0, 1.0).repeated(),
    );
    let depth = model(77).stack().dse_mm() + 6.0;
    let angles = NeedleAngles {
        vertical_deg: 12.0,
        horizontal_deg: 2.0,
    };
    let mut dev = SimDevice::scripted(
        HandParams::default(),
        Script::insertion(Vector3::new(1.0, -2.0, 0.0), angles, depth / 1.5, 6.0, 1.0),
    );
    let mut samples = Vec::new();
    for i in 0..9000u64 {
        clock.advance(period_ns(i));
        match i {
            10 => ch.models.push(Box::new(model(77))).unwrap(),
            2000 => {
                let inf = Influences {
                    damping: 0.4,
                    bending: 0.0,
                    ..Influences::default()
                };
                ch.commands.push(Command::SetInfluences(inf)).unwrap();
            }
            3000 => ch.commands.push(Command::SetSyringe(true)).unwrap(),
            3100 => ch.commands.push(Command::SetPlunger(true)).unwrap(),
            6000 => {
                // A trigger pulled two thirds of the way.
                ch.commands.push(Command::SetPress(0.65)).unwrap();
                ch.commands.push(Command::SetPlunger(true)).unwrap();
            }
            3600 | 8000 => ch.commands.push(Command::SetPlunger(false)).unwrap(),
            _ => {}
        }
        let outcome = if pair {
            servo.tick_pair(&mut dev, &mut thumb)
        } else {
            servo.tick(&mut dev)
        };
        if outcome != TickOutcome::Continue {
            break;
        }
        while let Ok(s) = ch.samples.pop() {
            samples.push(s);
        }
    }
    samples.retain(|s| s.model_generation == 1);
    samples
}

/// The frames a recording of `samples` holds.
fn frames(samples: &[Sample]) -> Vec<ReplayFrame> {
    let mut last: Option<Influences> = None;
    samples
        .iter()
        .map(|s| {
            let changed = (last != Some(s.influences)).then_some(s.influences);
            last = Some(s.influences);
            ReplayFrame {
                t_ns: s.t_ns,
                dt_ns: s.dt_ns,
                state: s.device,
                inputs: RecordedInputs {
                    syringe_fitted: Some(s.syringe_fitted),
                    syringe_contents: Some(s.syringe_contents),
                    plunger_pressed: Some(s.plunger_pressed),
                    influences: changed,
                    palpating: Some(s.palpating),
                    syringe_device: s.syringe_device,
                    thumb_press: Some(s.thumb_press),
                },
            }
        })
        .collect()
}

fn replay(frames: Vec<ReplayFrame>, pair: bool) -> Vec<Sample> {
    let mut dev = ReplayDevice::new(SimDevice::touch_like_facts(), frames);
    let config = ServoConfig {
        patient_from_device: nalgebra::Similarity3::from_scaling(1.5),
        ..ServoConfig::default()
    };
    let (mut servo, mut ch) = Servo::new(dev.clock(), model(77), dev.facts(), config).unwrap();
    servo.continue_from(dev.previous_tick_ns().unwrap());
    if pair {
        servo.hold_syringe_with(dev.facts());
    }
    let mut out = Vec::new();
    loop {
        let outcome = servo.tick(&mut dev);
        while let Ok(s) = ch.samples.pop() {
            out.push(s);
        }
        if outcome != TickOutcome::Continue {
            break;
        }
    }
    assert_eq!(dev.remaining(), 0);
    out
}

#[test]
fn a_replayed_session_steps_the_model_exactly_as_recorded() {
    replays_exactly(false);
}

#[test]
fn a_replayed_session_with_the_syringe_on_a_second_device_steps_both_exactly() {
    let recorded = replays_exactly(true);
    // The second device pressed the plunger, and its frames came back from the recording alone.
    assert!(
        recorded
            .iter()
            .any(|s| s.plunger_pressed && s.syringe.device_force_n > 1.0)
    );
    assert!(recorded.iter().all(|s| s.syringe_device.is_some()));
}

fn replays_exactly(pair: bool) -> Vec<Sample> {
    let recorded = live_session(pair);
    assert!(recorded.len() > 8900, "{} session samples", recorded.len());
    assert!(
        recorded
            .iter()
            .any(|s| s.model.pressure_kpa > 0.0 && s.plunger_pressed)
    );
    assert!(
        recorded.iter().any(|s| s.model.layer == Some(5)),
        "the epidural space is reached"
    );
    let replayed = replay(frames(&recorded), pair);
    assert_eq!(replayed.len(), recorded.len());
    for (r, p) in recorded.iter().zip(&replayed) {
        assert_eq!(r.t_ns, p.t_ns);
        assert_eq!(r.dt_ns, p.dt_ns);
        assert_eq!(r.model, p.model, "tick at {} ns", r.t_ns);
        assert_eq!(
            (r.syringe_fitted, r.plunger_pressed),
            (p.syringe_fitted, p.plunger_pressed)
        );
        assert_eq!(r.syringe, p.syringe, "the syringe at {} ns", r.t_ns);
    }
    recorded
}

#[test]
fn a_replay_that_runs_out_ends_the_loop_cleanly() {
    let recorded = live_session(false);
    let mut dev = ReplayDevice::new(SimDevice::touch_like_facts(), frames(&recorded[..3]));
    for _ in 0..3 {
        dev.read(0).unwrap();
        dev.write(Vector3::zeros()).unwrap();
    }
    assert_eq!(dev.read(0), Err(DeviceError::Ended));
    assert_eq!(dev.forces_written(), 3);
}
