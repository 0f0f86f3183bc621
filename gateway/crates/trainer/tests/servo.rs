//! The trainer fed by the real servo loop with the simulated hand and a fake clock: the device's
//! buttons reach the challenges through the samples, and the same script gives the same events,
//! score and metrics every time.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use nalgebra::UnitQuaternion;
use tuohy_haptics::clock::FakeClock;
use tuohy_haptics::device::{BUTTON_1, BUTTON_2};
use tuohy_haptics::servo::{Servo, ServoConfig, TickOutcome};
use tuohy_haptics::sim::{HandParams, Script, SimDevice, Step};
use tuohy_trainer::{
    Catalogue, Command, Difficulty, Mode, Summary, Tool, Trainer, TrainerConfig, TrainerEvent,
};

/// Runs the scripted insertion through the servo into a trainer; the trainee takes the Tuohy
/// after the first second (a command in order with the samples).
fn run() -> (Vec<TrainerEvent>, Summary) {
    let difficulty = Difficulty {
        false_lor: true,
        ..Difficulty::default()
    };
    let model = common::model_for(&difficulty, 11);
    let stack = model.stack().clone();
    let isl = stack.layers[stack.index_of("interspinous_ligament").unwrap()].clone();
    let es_top = stack.layers[stack.index_of("epidural_space").unwrap()].top_mm;
    let mut trainer = Trainer::new(
        TrainerConfig {
            mode: Mode::NeedleInsertion,
            difficulty,
            seed: 11,
            patient_from_device: UnitQuaternion::identity(),
        },
        &Catalogue::builtin(),
        &stack,
        model.spine(),
    )
    .unwrap();
    let angles = common::target_angles();
    let axis = angles.direction();
    let above = -axis * 5.0;
    let script = Script {
        steps: vec![
            Step::Aim(angles),
            Step::Hold { seconds: 1.5 },
            Step::MoveTo {
                to_mm: above,
                speed_mm_s: 50.0,
            },
            Step::MoveTo {
                to_mm: axis * (isl.top_mm + 0.5 * isl.thickness_mm),
                speed_mm_s: 5.0,
            },
            Step::Hold { seconds: 0.5 },
            Step::Buttons(BUTTON_1),
            Step::Hold { seconds: 0.2 },
            Step::Buttons(BUTTON_1 | BUTTON_2),
            Step::Hold { seconds: 0.8 },
            Step::Buttons(BUTTON_1),
            Step::MoveTo {
                to_mm: axis * (es_top + 4.0),
                speed_mm_s: 5.0,
            },
            Step::Hold { seconds: 1.0 },
            Step::MoveTo {
                to_mm: above,
                speed_mm_s: 10.0,
            },
        ],
        repeat: false,
    };
    let mut dev = SimDevice::scripted(HandParams::default(), script);
    let clock = FakeClock::at(1_000_000_000);
    let (mut servo, mut ch) = Servo::new(
        clock.clone(),
        model,
        &SimDevice::touch_like_facts(),
        ServoConfig::default(),
    )
    .unwrap();
    let mut events = Vec::new();
    let mut n = 0;
    while !dev.finished() && n < 40_000 {
        clock.advance(1_000_000);
        assert_eq!(servo.tick(&mut dev), TickOutcome::Continue);
        while let Ok(sample) = ch.samples.pop() {
            trainer.on_sample(&sample, &mut events);
        }
        n += 1;
        if n == 1000 {
            trainer.on_command(Command::SetTool { tool: Tool::Tuohy }, &mut events);
        }
    }
    assert!(dev.finished(), "the script ran to its end");
    (events, trainer.finish())
}

#[test]
fn the_buttons_measure_the_pressure_and_the_same_script_gives_the_same_result() {
    let (events, summary) = run();
    let done = |id: &str| {
        events
            .iter()
            .any(|e| matches!(e, TrainerEvent::ChallengeCompleted { id: i, .. } if i == id))
    };
    // Button 1 fitted the syringe, button 2 held pressed the plunger, through the servo.
    assert!(done("reach_interspinous"));
    assert!(done("pressure_interspinous"), "{events:#?}");
    assert_eq!(summary.metrics.pressure_checks, 1);
    assert!(summary.metrics.peak_force_n > 5.0);
    assert!(summary.multiplier > 1.0, "false losses of resistance on");

    let (again, summary_again) = run();
    assert!(events.len() > 5);
    assert_eq!(events, again);
    assert_eq!(summary, summary_again);
    assert_eq!(
        serde_json::to_string(&summary).unwrap(),
        serde_json::to_string(&summary_again).unwrap()
    );
}
