//! The servo tick allocates nothing: a counting allocator watches thousands of ticks of a
//! scripted insertion, with samples published and drained, commands applied.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use nalgebra::Vector3;
use tuohy_haptics::clock::FakeClock;
use tuohy_haptics::servo::{Command, Servo, ServoConfig};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_model::syringe::Contents;
use tuohy_model::{
    Influences, Model, ModelConfig, NeedleAngles, Params, Patient, ScaledStack, Terms, TipType,
};

struct Counting;

static WATCHING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if WATCHING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract is passed on as it is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ten_thousand_ticks_allocate_nothing() {
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.70, 30.0).unwrap());
    let config = ModelConfig {
        needle: tuohy_model::Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 5,
        false_lor: true,
        max_stable_stiffness_n_per_mm: 1.0,
    };
    let model = Model::training(&p, stack.clone(), config).unwrap();
    // A second patient, swapped in mid-run: the syringe takes its tissues' resistances in the tick.
    let next = Box::new(Model::training(&p, stack, config).unwrap());
    let mut next = Some(next);
    let depth = model.stack().dse_mm() + 2.0;
    let clock = FakeClock::at(1);
    let (mut servo, mut ch) = Servo::new(
        clock.clone(),
        model,
        &SimDevice::touch_like_facts(),
        ServoConfig::default(),
    )
    .unwrap();
    let script = Script::insertion(
        Vector3::zeros(),
        NeedleAngles {
            vertical_deg: 12.0,
            horizontal_deg: 0.0,
        },
        depth,
        10.0,
        0.5,
    )
    .repeated();
    let mut dev = SimDevice::scripted(HandParams::default(), script);

    WATCHING.store(true, Ordering::SeqCst);
    let mut seen = 0;
    for i in 0..10_000 {
        clock.advance(1_000_000);
        if i % 1000 == 0 {
            ch.commands
                .push(Command::SetPlunger(i % 2000 == 0))
                .unwrap();
            // Fitted, taken off and fitted again with the other contents: each one a full syringe.
            ch.commands
                .push(Command::SetContents(if i % 4000 == 0 {
                    Contents::Air
                } else {
                    Contents::Saline
                }))
                .unwrap();
            ch.commands
                .push(Command::SetSyringe(i % 3000 != 0))
                .unwrap();
            ch.commands
                .push(Command::SetInfluences(Influences {
                    damping: 0.5,
                    ..Influences::default()
                }))
                .unwrap();
        }
        if i == 1 {
            ch.models.push(next.take().unwrap()).unwrap();
        }
        servo.tick(&mut dev);
        while let Ok(s) = ch.samples.pop() {
            seen += usize::from(s.model.in_tissue);
        }
    }
    WATCHING.store(false, Ordering::SeqCst);
    assert!(
        ch.retired.pop().is_ok(),
        "the second patient was swapped in"
    );
    assert!(seen > 3000, "{seen} ticks in tissue");
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0);
}
