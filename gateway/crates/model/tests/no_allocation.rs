//! The tick allocates nothing: a counting allocator watches a whole scripted session.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use common::Hand;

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
fn a_full_insertion_withdrawal_and_reentry_allocates_nothing() {
    let mut m = common::trainer(3, true);
    let mut hand = Hand::new();
    hand.syringe = true;
    let bone = common::top_of(&m, "bone") + 2.0;
    WATCHING.store(true, Ordering::SeqCst);
    let mut n = 0;
    for target in [bone, 20.0, bone - 10.0, -1.0, 30.0] {
        hand.plunger = !hand.plunger;
        let speed = 10.0;
        let sign = if target >= hand.depth_mm { 1.0 } else { -1.0 };
        while (target - hand.depth_mm) * sign > 1e-9 {
            hand.depth_mm += sign * (speed * common::DT_S).min((target - hand.depth_mm).abs());
            let input = tuohy_model::ModelInput {
                dt_s: common::DT_S,
                tip_mm: nalgebra::Vector3::new(0.2, 0.0, -hand.depth_mm),
                direction: nalgebra::Vector3::new(0.0, 0.1, -1.0),
                velocity_mm_s: nalgebra::Vector3::new(0.0, 0.0, -sign * speed),
                syringe_fitted: true,
                plunger_pressed: hand.plunger,
            };
            let o = m.step(&input);
            n += usize::from(o.in_tissue);
        }
    }
    WATCHING.store(false, Ordering::SeqCst);
    assert!(n > 10_000, "the script ran {n} ticks in tissue");
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "allocations during {n} ticks"
    );

    // With the spine: ticks that cast against bone, strike it, slide on it and leave it.
    let p = common::params();
    let stack = m.stack().clone();
    let spine = tuohy_model::spine::Spine::build(p.spine.as_ref().unwrap(), &stack, 0.5).unwrap();
    let mut m = common::trainer(3, false).with_spine(spine);
    WATCHING.store(true, Ordering::SeqCst);
    let mut contacts = 0;
    for (x, depth) in [(0.0, 40.0), (9.0, 60.0), (0.0, -1.0)] {
        for i in 0..4000 {
            let f = f64::from(i) / 4000.0;
            let input = tuohy_model::ModelInput {
                dt_s: common::DT_S,
                tip_mm: nalgebra::Vector3::new(x * (1.0 - f) + 2.0 * f, 0.0, -depth * f),
                direction: nalgebra::Vector3::new(0.0, 0.0, -1.0),
                velocity_mm_s: nalgebra::Vector3::new(0.0, 0.0, -depth / 4.0),
                syringe_fitted: false,
                plunger_pressed: false,
            };
            contacts += usize::from(m.step(&input).bone_piece.is_some());
        }
    }
    // A paramedian entry that turns as it goes: its path is cast at the entry and again at every
    // couple of degrees of turn.
    let mut casts = 0;
    let mut last = None;
    for i in 0..6000 {
        let f = f64::from(i) / 6000.0;
        let dir = nalgebra::Vector3::new(-0.05 - 0.25 * f, 0.25, -1.0).normalize();
        let entry = nalgebra::Vector3::new(12.0, -10.0, 0.0);
        let input = tuohy_model::ModelInput {
            dt_s: common::DT_S,
            tip_mm: entry + dir * (60.0 * f - 2.0),
            direction: dir,
            velocity_mm_s: dir * 10.0,
            syringe_fitted: true,
            plunger_pressed: true,
        };
        m.step(&input);
        let path = m.path().copied();
        casts += usize::from(path.is_some() && path != last);
        last = path;
    }
    WATCHING.store(false, Ordering::SeqCst);
    assert!(contacts > 1000, "{contacts} ticks on bone");
    assert!(casts >= 4, "{casts} casts");
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "allocations with the spine"
    );
}
