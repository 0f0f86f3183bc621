//! The loss-of-resistance syringe (`tuohy_model::syringe`) against the real model: the pressure
//! the plunger meets in every layer is table 14's draw, the true loss falls at least 70 % within
//! 50 ms, a false loss 25-40 % and recovers, air bounces back in a ligament and saline does not,
//! the simulated thumb drives the same model, a step allocates nothing, and bad input is refused
//! or flagged with the force always finite.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;
#[path = "common/lor.rs"]
mod lor;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::top_of;
use lor::{Bench, HOLD_S, rebound, run, thumb_run};
use proptest::prelude::*;
use tuohy_model::syringe::{
    Contents, Drive, Resistances, Syringe, SyringeError, SyringeFile, SyringeFlags, SyringeInput,
    SyringeOutput,
};

// Allocations are counted on the watching thread only, so tests running beside it do not count.
thread_local! {
    static WATCHING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards every call to the system allocator unchanged; only counts.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if WATCHING.with(Cell::get) {
            ALLOCATIONS.with(|a| a.set(a.get() + 1));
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

fn file() -> SyringeFile {
    SyringeFile::builtin()
}

fn input(drive: Drive, tissue_kpa: f64, r: f64) -> SyringeInput {
    SyringeInput {
        dt_s: 0.001,
        drive,
        tissue_kpa,
        tissue_resistance_kpa_s_per_ml: r,
    }
}

#[test]
fn the_pressure_the_plunger_meets_is_table_14s_in_every_layer() {
    // In the middle of each layer the plunger is pushed past any tissue's pressure and held: the
    // excess leaves and the barrel settles at the layer's draw (bone: nothing leaves below it).
    let area_n_per_kpa = Syringe::new(&file(), Contents::Saline).force_at_n(1.0);
    for seed in [0, 7] {
        let mut b = Bench::new(seed, false, Contents::Saline, false);
        let layers: Vec<(String, f64, f64)> = b
            .model
            .stack()
            .layers
            .iter()
            .map(|l| (l.name.clone(), l.top_mm, l.thickness_mm))
            .collect();
        for (i, (name, top, thickness)) in layers.iter().enumerate() {
            let drawn = b.model.pressures().layer_kpa[i];
            b.advance(top + 0.5 * thickness, 5.0, |_, _, _| true);
            let held = b.press_and_hold();
            let (m, s) = *held.last().unwrap();
            assert_eq!(b.layer_at_tip(&m), name.as_str(), "seed {seed}");
            assert_eq!(m.tissue_pressure_kpa, drawn, "{name}");
            if name == "bone" {
                assert!(s.pressure_kpa >= drawn, "{name}: {}", s.pressure_kpa);
                continue;
            }
            // The model draws within table 14's mean +- sd (not yet above the file's `min_kpa`).
            let row = &common::params().pressures[i];
            assert!(
                (drawn - row.mean_kpa).abs() <= row.sd_kpa,
                "{name}: {drawn}"
            );
            assert!(
                (s.pressure_kpa - drawn).abs() <= 0.01 * drawn + 0.05,
                "seed {seed} {name}: {} kPa where table 14 drew {drawn} kPa",
                s.pressure_kpa
            );
            assert!((s.force_n - drawn * area_n_per_kpa).abs() <= 0.01 * s.force_n + 0.01);
        }
    }
}

#[test]
fn a_tissue_holds_up_to_its_pressure_and_gives_beyond_it() {
    // The thumb pressing (its press rising over half a second, so it does not overshoot) just
    // under a tissue's pressure moves nothing into it; just over, the ligament takes almost
    // nothing and the epidural space lets the plunger run.
    let f = file();
    let stack_r = |name: &str| f.tissue_resistance_kpa_s_per_ml[name];
    for (name, kpa, firm) in [
        ("interspinous_ligament", 15.5, true),
        ("ligamentum_flavum", 47.4, true),
        ("epidural_space", 8.5, false),
    ] {
        for (factor, flows) in [(0.97, false), (1.03, true)] {
            let mut s = Syringe::new(&f, Contents::Saline);
            let press = factor * s.force_at_n(kpa) / f.thumb.max_force_n;
            let mut last = s.peek();
            for i in 0..2000 {
                let ramp = press * (f64::from(i) / 500.0).min(1.0);
                last = s.step(&input(Drive::Thumb { press: ramp }, kpa, stack_r(name)));
            }
            if !flows {
                assert_eq!(last.injected_ml, 0.0, "{name} at {factor}");
                assert!(last.plunger_mm < 0.05, "{name}: {}", last.plunger_mm);
                assert!((last.pressure_kpa - factor * kpa).abs() < 0.01 * kpa);
            } else if firm {
                assert!(last.injected_ml > 0.0, "{name} at {factor}");
                assert!(last.plunger_velocity_mm_s < 0.01, "{name}: {last:?}");
            } else {
                assert!(last.plunger_velocity_mm_s > 0.1, "{name}: {last:?}");
            }
        }
    }
}

#[test]
fn the_true_loss_falls_at_least_70_percent_within_50_ms() {
    let targets = file().targets;
    let area = Syringe::new(&file(), Contents::Saline).force_at_n(1.0);
    for seed in 0..4 {
        let r = run(seed, false, Contents::Saline);
        // Before: the flavum's draw; after: the space's.
        assert!(
            (r.before_n - r.flavum_kpa * area).abs() < 0.01 * r.before_n,
            "{r:?}"
        );
        assert!(
            (r.after_n - r.space_kpa * area).abs() < 0.02 * r.after_n,
            "{r:?}"
        );
        assert!(r.drop() >= targets.true_lor_drop_min, "seed {seed}: {r:?}");
        assert!(r.latency_ms.unwrap() < 50.0, "seed {seed}: {r:?}");
        // A held plunger does not run into the space: the barrel only gives back its compression.
        assert!(r.space_travel_mm.abs() < 0.01, "{r:?}");
    }
}

#[test]
fn a_false_loss_falls_25_to_40_percent_and_recovers() {
    let t = file().targets;
    let mut met = 0;
    for seed in 0..4 {
        let r = run(seed, true, Contents::Saline);
        let f = r.false_lor.unwrap();
        met += 1;
        assert!(
            (t.false_lor_drop_min..=t.false_lor_drop_max).contains(&f.drop()),
            "seed {seed}: {f:?}"
        );
        // The plunger reads the tissue's own fall.
        assert!((f.drop() - f.tissue_drop).abs() < 0.01, "{f:?}");
        assert!(f.recovered() > 0.8, "seed {seed}: {f:?}");
        // And the true loss after it is still a true one.
        assert!(r.drop() >= t.true_lor_drop_min, "{r:?}");
    }
    assert_eq!(met, 4);
}

#[test]
fn air_bounces_back_in_a_ligament_and_saline_does_not() {
    for seed in [1, 2] {
        let air = rebound(seed, Contents::Air, 2.0);
        let saline = rebound(seed, Contents::Saline, 2.0);
        // Air compressed to the thumb's 73 kPa gives back about 40 % of its volume; saline only
        // the barrel's swelling.
        assert!(air > 0.3, "air {air}");
        assert!((0.0..0.01).contains(&saline), "saline {saline}");
    }
}

#[test]
fn the_simulated_thumb_drives_the_same_model() {
    let f = file();
    for seed in [3, 4] {
        let r = thumb_run(seed, Contents::Saline, 1.0);
        // In the flavum the thumb's full press stands: its force on a plunger that barely moves.
        assert!(
            (r.before_n - f.thumb.max_force_n).abs() < 0.02 * r.before_n,
            "{r:?}"
        );
        assert!(r.flavum_travel_mm < 0.5, "{r:?}");
        // In the space the plunger gives way and the force falls.
        assert!(r.space_travel_mm > 2.0, "{r:?}");
        assert!(r.drop() >= f.targets.true_lor_drop_min, "{r:?}");
        assert!(r.latency_ms.unwrap() < 50.0, "{r:?}");
        // Air gives way too.
        let a = thumb_run(seed, Contents::Air, 1.0);
        assert!(a.space_travel_mm > 2.0 && a.drop() >= 0.7, "{a:?}");
    }
    // A half press presses half as hard.
    let half = thumb_run(3, Contents::Saline, 0.5);
    assert!((half.before_n - 0.5 * f.thumb.max_force_n).abs() < 0.02 * half.before_n);
}

#[test]
fn a_step_allocates_nothing() {
    let mut b = Bench::new(5, true, Contents::Saline, false);
    let mut air = Bench::new(5, true, Contents::Air, true);
    let space = top_of(&b.model, "epidural_space");
    let mut ticks = 0;
    WATCHING.with(|w| w.set(true));
    for (depth, press) in [
        (space - 0.5, 1.0),
        (space + 2.0, 0.6),
        (10.0, 0.0),
        (space, 1.0),
    ] {
        b.press_device();
        b.advance(depth, 10.0, |_, _, _| {
            ticks += 1;
            true
        });
        air.press = press;
        air.advance(depth, 10.0, |_, _, _| true);
        for _ in 0..((HOLD_S / common::DT_S) as usize) {
            b.tick(0.0);
            air.tick(0.0);
        }
    }
    WATCHING.with(|w| w.set(false));
    assert!(ticks > 5000, "{ticks} ticks");
    assert_eq!(
        ALLOCATIONS.with(Cell::get),
        0,
        "allocations in {ticks} ticks"
    );
}

#[test]
fn the_file_is_valid_and_every_number_is_cited() {
    let f = file();
    assert_eq!(f.syringe.bore_mm, 14.5);
    let text = SyringeFile::builtin_text();
    let parse = |t: &str| SyringeFile::parse("lor-syringe.toml", t);
    // A number with no source nor reason is refused, by name.
    let stripped: String = text
        .lines()
        .filter(|l| !l.starts_with("\"syringe.bore_mm\""))
        .collect::<Vec<_>>()
        .join("\n");
    let e = parse(&stripped).unwrap_err();
    assert_eq!(e.field, "syringe.bore_mm");
    assert!(e.problem.contains("neither a source"), "{e}");
    // A source for a field that does not exist.
    let stray = text.replacen(
        "[sources]\n",
        "[sources]\n\"syringe.colour\" = \"blue\"\n",
        1,
    );
    assert_ne!(stray, text);
    assert_eq!(parse(&stray).unwrap_err().field, "sources.syringe.colour");
    // Non-finite, negative and out-of-range numbers, with the value in the message.
    for (from, to, field) in [
        ("bore_mm = 14.5", "bore_mm = nan", "syringe.bore_mm"),
        ("fill_ml = 4.0", "fill_ml = -4.0", "syringe.fill_ml"),
        ("fill_ml = 4.0", "fill_ml = 12.0", "syringe.fill_ml"),
        (
            "dead_space_ml = 0.1",
            "dead_space_ml = -0.1",
            "syringe.dead_space_ml",
        ),
        (
            "epidural_space = 0.5",
            "epidural_space = -0.5",
            "tissue_resistance_kpa_s_per_ml.epidural_space",
        ),
        (
            "true_lor_drop_min = 0.70",
            "true_lor_drop_min = 70.0",
            "targets.true_lor_drop_min",
        ),
        (
            "max_force_n = 12.0",
            "max_force_n = inf",
            "thumb.max_force_n",
        ),
    ] {
        let bad = text.replacen(from, to, 1);
        assert_ne!(bad, text, "{from}");
        let e = parse(&bad).unwrap_err();
        assert_eq!(e.field, field, "{e}");
    }
    let e = parse(&text.replacen("bore_mm = 14.5", "bore_mm = -14.5", 1)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "lor-syringe.toml: syringe.bore_mm: -14.5 must be a finite number above 0"
    );
    assert!(parse(&text.replacen("bore_mm = 14.5", "bore_mm = \"wide\"", 1)).is_err());
}

#[test]
fn a_syringe_refuses_a_fill_it_cannot_hold_and_a_tissue_it_does_not_know() {
    let f = file();
    for fill in [f64::NAN, -1.0, 0.0, 0.05, 10.5, f64::INFINITY] {
        let e = Syringe::with_fill(&f, Contents::Air, fill).unwrap_err();
        assert!(matches!(e, SyringeError::Fill { .. }), "{fill}");
        assert!(e.to_string().contains("must be a finite volume"), "{e}");
    }
    assert!(Syringe::with_fill(&f, Contents::Air, 10.0).is_ok());
    let e = Resistances::new(&f, ["skin", "gristle"]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the tissue `gristle` has no entry in assets/syringe/lor-syringe.toml's [tissue_resistance_kpa_s_per_ml]"
    );
    let r = Resistances::for_model(&f, &common::trainer(1, false)).unwrap();
    assert_eq!(r.of(None), 0.0);
    assert_eq!(r.of(Some(4)), 2000.0); // the flavum
}

#[test]
fn bad_input_is_flagged_and_the_force_stays_finite() {
    let f = file();
    let mut s = Syringe::new(&f, Contents::Saline);
    let ok = s.step(&input(Drive::Thumb { press: 0.5 }, 20.0, 2000.0));
    assert_eq!(ok.flags, SyringeFlags::default());
    let cases = [
        (
            SyringeInput {
                dt_s: f64::NAN,
                ..input(Drive::Thumb { press: 0.5 }, 20.0, 2000.0)
            },
            SyringeFlags::BAD_DT,
        ),
        (
            SyringeInput {
                dt_s: -0.001,
                ..input(Drive::Thumb { press: 0.5 }, 20.0, 2000.0)
            },
            SyringeFlags::BAD_DT,
        ),
        (
            SyringeInput {
                dt_s: 1.0,
                ..input(Drive::Thumb { press: 0.5 }, 20.0, 2000.0)
            },
            SyringeFlags::LONG_DT,
        ),
        (
            input(Drive::Thumb { press: f64::NAN }, 20.0, 2000.0),
            SyringeFlags::BAD_DRIVE,
        ),
        (
            input(Drive::Thumb { press: 3.0 }, 20.0, 2000.0),
            SyringeFlags::CLAMPED_DRIVE,
        ),
        (
            input(Drive::Thumb { press: -1.0 }, 20.0, 2000.0),
            SyringeFlags::CLAMPED_DRIVE,
        ),
        (
            input(
                Drive::Device {
                    position_mm: f64::INFINITY,
                    velocity_mm_s: 0.0,
                },
                20.0,
                2000.0,
            ),
            SyringeFlags::BAD_DRIVE,
        ),
        (
            input(
                Drive::Device {
                    position_mm: 500.0,
                    velocity_mm_s: 0.0,
                },
                20.0,
                2000.0,
            ),
            SyringeFlags::CLAMPED_DRIVE,
        ),
        (
            input(Drive::Thumb { press: 0.5 }, f64::NAN, 2000.0),
            SyringeFlags::BAD_TISSUE,
        ),
        (
            input(Drive::Thumb { press: 0.5 }, 20.0, -3.0),
            SyringeFlags::BAD_TISSUE,
        ),
    ];
    for (bad, flag) in cases {
        let before = s.peek();
        let out = s.step(&bad);
        assert!(out.flags.has(flag), "{bad:?}: {:?}", out.flags);
        assert!(
            out.force_n.is_finite() && out.pressure_kpa.is_finite(),
            "{out:?}"
        );
        if flag == SyringeFlags::BAD_TISSUE {
            assert_eq!(
                out.injected_ml, before.injected_ml,
                "nothing flows: {out:?}"
            );
        }
        if flag == SyringeFlags::BAD_DT {
            assert_eq!(out.t_s, before.t_s);
        }
    }
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -50.0..150.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => -1e9..1e9f64,
    ]
}

fn any_input() -> impl Strategy<Value = SyringeInput> {
    (
        0..3u8,
        any_f64(),
        any_f64(),
        any_f64(),
        any_f64(),
        any_f64(),
    )
        .prop_map(|(drive, a, b, dt, kpa, r)| SyringeInput {
            dt_s: if dt.is_finite() { dt.abs() * 1e-4 } else { dt },
            drive: match drive {
                0 => Drive::Thumb { press: a / 100.0 },
                1 => Drive::Device {
                    position_mm: a / 4.0,
                    velocity_mm_s: b,
                },
                _ => Drive::Coupled {
                    position_mm: a / 4.0,
                    velocity_mm_s: b,
                    stiffness_n_per_mm: r / 50.0,
                    damping_n_s_per_mm: kpa / 1e4,
                },
            },
            tissue_kpa: kpa,
            tissue_resistance_kpa_s_per_ml: r.abs() * 10.0,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn the_force_is_finite_and_the_plunger_in_its_barrel_for_any_input(
        inputs in prop::collection::vec(any_input(), 1..300),
        air in any::<bool>(),
    ) {
        let f = file();
        let contents = if air { Contents::Air } else { Contents::Saline };
        let mut s = Syringe::new(&f, contents);
        let area_ml = s.area_mm2() * 1e-3;
        let stroke_in = (f.syringe.fill_ml - f.syringe.dead_space_ml) / area_ml;
        let stroke_out = (f.syringe.nominal_volume_ml - f.syringe.fill_ml) / area_ml;
        for i in &inputs {
            let o = s.step(i);
            prop_assert!(o.force_n.is_finite() && o.pressure_kpa.is_finite(), "{o:?}");
            prop_assert!(o.device_force_n.is_finite() && o.device_force_n >= 0.0, "{o:?}");
            prop_assert!(o.stiffness_n_per_mm.is_finite() && o.stiffness_n_per_mm >= 0.0);
            prop_assert!(o.plunger_mm <= stroke_in + 1e-9 && o.plunger_mm >= -stroke_out - 1e-9);
            prop_assert!(o.injected_ml >= 0.0 && o.injected_ml.is_finite());
            prop_assert!(o.pressure_kpa >= -f.fluids.atmospheric_kpa - 1e-9);
        }
    }
}

/// A device pushed `to_mm` into the barrel over 200 ms and held there for `hold_ms`, through a
/// coupling of 0.9 N/mm (a Touch's stable stiffness with its margin), in tissue holding `kpa`
/// with resistance `r`: the syringe's outputs, tick by tick.
fn coupled(
    contents: Contents,
    to_mm: f64,
    hold_ms: usize,
    kpa: f64,
    r: f64,
) -> (Syringe, Vec<SyringeOutput>) {
    let mut s = Syringe::new(&file(), contents);
    let mut out = Vec::new();
    for i in 0..200 + hold_ms {
        let (x, v) = if i < 200 {
            (to_mm * (i + 1) as f64 / 200.0, to_mm / 0.2)
        } else {
            (to_mm, 0.0)
        };
        let drive = Drive::Coupled {
            position_mm: x,
            velocity_mm_s: v,
            stiffness_n_per_mm: 0.9,
            damping_n_s_per_mm: 0.002,
        };
        out.push(s.step(&input(drive, kpa, r)));
    }
    (s, out)
}

#[test]
fn a_coupled_device_meets_saline_as_the_devices_own_stiffest_wall_and_feels_it_give_in_the_space() {
    // In the flavum (47 kPa, a ligament's resistance) the plunger hardly moves: the device 5 mm in
    // is held back by the coupling's spring, 0.9 N/mm x 5 mm.
    let (mut s, out) = coupled(Contents::Saline, 5.0, 300, 47.0, 2000.0);
    let held = out.last().unwrap();
    assert!(held.plunger_mm < 0.1, "{held:?}");
    assert!(
        (held.device_force_n - 0.9 * (5.0 - held.plunger_mm)).abs() < 0.05,
        "{held:?}"
    );
    // The contents balance the coupling: pressure times area is the device's force.
    assert!((held.force_n - held.device_force_n).abs() < 0.1, "{held:?}");
    assert!(
        out.iter()
            .all(|o| o.device_force_n.is_finite() && o.device_force_n >= 0.0)
    );
    // The tip enters the space (8.5 kPa, next to no resistance) and the device is held where it
    // is: the plunger runs in to meet it and the force falls with the time constant of the
    // needle's resistance through the coupling's spring, R A^2 / k = 6.1 x 0.0273 / 0.9 = 0.19 s
    // (a hand that keeps pressing follows the plunger in: bench-lor's thumb runs).
    let before = held.device_force_n;
    let drive = Drive::Coupled {
        position_mm: 5.0,
        velocity_mm_s: 0.0,
        stiffness_n_per_mm: 0.9,
        damping_n_s_per_mm: 0.002,
    };
    let space: Vec<SyringeOutput> = (0..1000).map(|_| s.step(&input(drive, 8.5, 0.5))).collect();
    let half = space
        .iter()
        .position(|o| o.device_force_n < 0.5 * before)
        .expect("the force falls");
    assert!((100..300).contains(&half), "{half} ms to half");
    // It settles at what the space's own pressure pushes on the plunger: 8.5 kPa x 1.65 cm2.
    let last = space.last().unwrap();
    assert!((last.device_force_n - 8.5 * 0.1651).abs() < 0.1, "{last:?}");
    assert!(last.plunger_mm > 3.0, "{last:?}");
}

#[test]
fn a_coupled_device_feels_air_softer_and_nothing_when_it_backs_off() {
    let (_, saline) = coupled(Contents::Saline, 5.0, 50, 47.0, 2000.0);
    let (_, air) = coupled(Contents::Air, 5.0, 50, 47.0, 2000.0);
    let (s, a) = (saline.last().unwrap(), air.last().unwrap());
    // Air compresses in series with the coupling: the plunger goes in, the force is less.
    assert!(a.plunger_mm > 1.5, "{a:?}");
    assert!(
        a.device_force_n < 0.75 * s.device_force_n,
        "{a:?} against {s:?}"
    );
    // A device drawn back behind the plunger is off it: no force, and air pushes the plunger out.
    let mut syr = Syringe::new(&file(), Contents::Air);
    for _ in 0..200 {
        syr.step(&input(
            Drive::Coupled {
                position_mm: 5.0,
                velocity_mm_s: 0.0,
                stiffness_n_per_mm: 0.9,
                damping_n_s_per_mm: 0.0,
            },
            47.0,
            2000.0,
        ));
    }
    let off = syr.step(&input(
        Drive::Coupled {
            position_mm: -1.0,
            velocity_mm_s: -50.0,
            stiffness_n_per_mm: 0.9,
            damping_n_s_per_mm: 0.0,
        },
        47.0,
        2000.0,
    ));
    assert_eq!(off.device_force_n, 0.0);
    // Bad coupling numbers: flagged, never a non-finite force.
    let bad = syr.step(&input(
        Drive::Coupled {
            position_mm: f64::NAN,
            velocity_mm_s: 0.0,
            stiffness_n_per_mm: 0.9,
            damping_n_s_per_mm: 0.0,
        },
        47.0,
        2000.0,
    ));
    assert!(bad.flags.has(SyringeFlags::BAD_DRIVE) && bad.device_force_n == 0.0);
}
