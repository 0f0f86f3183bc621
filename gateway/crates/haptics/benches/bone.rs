//! Bone under the hand: the simulated hand (through the real servo tick, on a fake clock) comes
//! down the channel at 20 mm/s onto a lamina, pushes about 3 N into it, holds, then walks the
//! needle off it: turns it about its entry, a quarter of a degree at a time, towards the nearer
//! edge of the lamina until it points past it, pushing all the while. 100 seeded entries, half
//! beside the spinous process ("at the midline") and half further out ("off it", within the
//! window's width), on L2, L3 and L4.
//!
//! Figures (the last lines, `name: value`):
//! - `bone_proxy_penetration_max_mm`: the deepest the drawn tip (the proxy) ever lies in bone;
//! - `bone_stiffness_ratio_median` / `_min`: the rendered force's slope against the device tip's
//!   depth past the surface (its distance from the proxy on the surface, the force taken along
//!   that line), over the device's maximum stable stiffness, from the first contact to the walk
//!   (least squares while the hand drives in at a steady speed, the impact transient and ticks at
//!   the device's force limit excluded);
//! - `bone_force_step_max_n`: the largest change of the rendered force between two ticks outside
//!   the impact transient's window;
//! - `bone_force_max_fraction_median`: the largest rendered force pushing into bone, over the
//!   device's nominal maximum;
//! - `walk_off_ok`: the fraction of walks that slid off the lamina into the window.
//!
//! `scripts/bench-bone` runs it; without `--bench` (as `cargo test --benches` runs it) it does 6
//! entries as a smoke run.

use nalgebra::Vector3;
use tuohy_haptics::clock::FakeClock;
use tuohy_haptics::servo::{Servo, ServoConfig, TickOutcome};
use tuohy_haptics::sim::{HandParams, Script, SimDevice, Step};
use tuohy_model::spine::{BonePart, Spine};
use tuohy_model::{
    Influences, Model, ModelConfig, Needle, NeedleAngles, Params, Patient, ScaledStack, Terms,
    TipType,
};

/// The impact transient's window, excluded from the step and slope figures, s.
const TRANSIENT_WINDOW_S: f64 = 0.04;

/// A small deterministic generator (splitmix64), so that the entries are the same every run.
struct Seeded(u64);

impl Seeded {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }

    fn within(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

struct Entry {
    result: Option<Outcome>,
}

struct Outcome {
    penetration_max_mm: f64,
    stiffness_ratio: f64,
    step_max_n: f64,
    force_max_fraction: f64,
    walked_off: bool,
}

fn patient_stack(p: &Params) -> ScaledStack {
    ScaledStack::for_patient(
        &p.stack,
        &Patient::new(70.0, 1.70, 30.0).expect("valid patient"),
    )
}

fn model(p: &Params, spine: Spine, k: f64, seed: u64) -> Model {
    let config = ModelConfig {
        needle: Needle::from_gauge(&p.needles, TipType::Beveled, "18G").expect("18G exists"),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed,
        false_lor: false,
        max_stable_stiffness_n_per_mm: k,
    };
    Model::training(p, patient_stack(p), config)
        .expect("the builtin parameters build a model")
        .with_spine(spine)
}

/// How deep `p` lies in the spine's bone (0 outside), mm.
fn depth_in_bone(spine: &Spine, p: &Vector3<f64>) -> f64 {
    spine
        .piece_at(p)
        .map_or(0.0, |i| (spine.nearest_surface(p, i).0 - p).norm())
}

fn run_entry(p: &Params, spine: &Spine, rng: &mut Seeded, seed: u64, beside: bool) -> Entry {
    let facts = SimDevice::touch_like_facts();
    let k = facts.max_stiffness_n_per_mm;
    let tilt = spine.gap_tilt_deg();
    let angles = NeedleAngles {
        vertical_deg: tilt,
        horizontal_deg: 0.0,
    };
    let dir = angles.direction();
    // An entry over a lamina: L2, L3 or L4, either side, beside the process or further out.
    let (entry, hit) = loop {
        let v = 1 + (rng.next() * 3.0) as usize % 3;
        let side = if rng.next() < 0.5 { -1.0 } else { 1.0 };
        let x = side
            * if beside {
                rng.within(4.6, 6.5)
            } else {
                rng.within(6.5, 8.5)
            };
        let y = spine.vertebra_y_mm()[v] + rng.within(-3.0, 3.0);
        let entry = Vector3::new(x, y, 0.0);
        if let Some(hit) = spine.cast_segment(&entry, &(entry + dir * 100.0))
            && spine.pieces()[hit.piece].part == BonePart::Lamina
        {
            break (entry, hit);
        }
    };
    // Past the surface by what 3 N needs: the bone's spring and the hand's own in series.
    let hand = HandParams::default();
    let push_mm = 3.0 / k + 3.0 / hand.stiffness_n_per_mm;
    let surface = hit.point_mm;
    let pressed = surface + dir * push_mm;
    // Walking off: the needle turned about its entry towards the nearer edge of the lamina, as far
    // as the first direction that misses it and 2 degrees more, while the hand keeps pushing.
    let lamina = hit.piece;
    let misses = |deg: f64| {
        let d = NeedleAngles {
            vertical_deg: deg,
            horizontal_deg: 0.0,
        }
        .direction();
        spine
            .cast_segment(&entry, &(entry + d * 100.0))
            .is_none_or(|h| h.piece != lamina)
    };
    let turn = (1..=100)
        .map(|i| f64::from(i) * 0.25)
        .find_map(|d| {
            [-d, d]
                .into_iter()
                .find(|s| misses(tilt + s))
                .map(|s| s + 2.0 * s.signum())
        })
        .unwrap_or(0.0);
    let radius = (pressed - entry).norm();
    let mut steps = vec![
        Step::Aim(angles),
        Step::MoveTo {
            to_mm: entry - dir * 5.0,
            speed_mm_s: 50.0,
        },
        Step::MoveTo {
            to_mm: pressed,
            speed_mm_s: 20.0,
        },
        Step::Hold { seconds: 0.4 },
    ];
    let quarter_degrees = (turn.abs() / 0.25).round() as usize;
    for i in 1..=quarter_degrees {
        let a = NeedleAngles {
            vertical_deg: tilt + turn.signum() * 0.25 * i as f64,
            horizontal_deg: 0.0,
        };
        steps.push(Step::Aim(a));
        steps.push(Step::MoveTo {
            to_mm: entry + a.direction() * radius,
            speed_mm_s: 20.0,
        });
    }
    steps.push(Step::Hold { seconds: 0.4 });
    let script = Script {
        steps,
        repeat: false,
    };
    let mut device = SimDevice::scripted(hand, script);
    let clock = FakeClock::at(1_000_000_000);
    let m = model(p, spine.clone(), k, seed);
    let (mut servo, mut ch) =
        Servo::new(clock.clone(), m, &facts, ServoConfig::default()).expect("a valid loop");
    let (mut penetration_max_mm, mut step_max_n, mut force_max_n) = (0.0f64, 0.0f64, 0.0f64);
    let mut last_force: Option<Vector3<f64>> = None;
    let mut impact_s: Option<f64> = None;
    let mut last_impact_s = f64::NEG_INFINITY;
    let mut slope = (0.0, 0.0, 0.0, 0.0, 0usize); // sums of x, y, xx, xy and the count
    let mut arrived = false;
    let mut pushing = true;
    let mut on_bone_until_s = f64::NEG_INFINITY;
    let mut last_tissue_event = false;
    let mut end_piece = None;
    let mut t_s;
    for _ in 0..20_000 {
        clock.advance(1_000_000);
        if servo.tick(&mut device) != TickOutcome::Continue {
            break;
        }
        while let Ok(s) = ch.samples.pop() {
            t_s = s.t_ns as f64 * 1e-9;
            let m = &s.model;
            if m.events.has(tuohy_model::Events::BONE_CONTACT) {
                impact_s.get_or_insert(t_s);
                last_impact_s = t_s;
            }
            penetration_max_mm = penetration_max_mm.max(depth_in_bone(spine, &s.tip_mm));
            let f = s.rendered_force_n;
            // Steps while on bone and for a while after leaving it (the release), outside the
            // impact transient: the tissue's own pops are not bone's.
            if m.bone_piece.is_some() {
                on_bone_until_s = t_s + TRANSIENT_WINDOW_S;
            }
            // The tissue's own designed steps (a puncture's pop, the loss of resistance) are not
            // bone's either.
            let tissue_event = m.events.0
                & (tuohy_model::Events::PUNCTURE | tuohy_model::Events::ENTERED_LAYER)
                != 0;
            let after_tissue_event = std::mem::replace(&mut last_tissue_event, tissue_event);
            if let Some(prev) = last_force
                && !tissue_event
                && !after_tissue_event
                && t_s - last_impact_s > TRANSIENT_WINDOW_S
                && t_s <= on_bone_until_s
                && s.safety_gain >= 1.0
            {
                step_max_n = step_max_n.max((f - prev).norm());
            }
            last_force = Some(f);
            // The push: from the first contact until the caudal push begins.
            let target = device.target_mm();
            let at_pressed = (target - pressed).norm() < 1e-6;
            arrived |= at_pressed;
            if arrived && !at_pressed {
                pushing = false;
            }
            if pushing && let Some(t0) = impact_s {
                // How far the device's tip is past the bone's surface: from the proxy, which rests
                // on it (on whichever face it has slid to), and the force along that line.
                let gap = s.tip_mm - s.device.position_mm;
                let depth = gap.norm();
                force_max_n = force_max_n.max(f.norm());
                // While the hand still drives in at a steady speed (its damping then constant),
                // and until the device's limit flattens the force: past that, no force can rise.
                if t_s - t0 > TRANSIENT_WINDOW_S
                    && !arrived
                    && depth > 0.5
                    && m.bone_piece.is_some()
                    && !s.clamped
                {
                    let along_normal = f.dot(&(gap / depth));
                    slope.0 += depth;
                    slope.1 += along_normal;
                    slope.2 += depth * depth;
                    slope.3 += depth * along_normal;
                    slope.4 += 1;
                }
            }
            end_piece = m.bone_piece;
        }
        if device.finished() {
            break;
        }
    }
    let n = slope.4 as f64;
    if std::env::var_os("TUOHY_BENCH_VERBOSE").is_some() {
        eprintln!(
            "entry {seed}: x {:.1} y {:.1} walked off {} step {step_max_n:.3} pen {penetration_max_mm:.4} slope {:.3} n {}",
            entry.x,
            entry.y,
            end_piece.is_none(),
            (n * slope.3 - slope.0 * slope.1) / (n * slope.2 - slope.0 * slope.0),
            slope.4
        );
    }
    let stiffness = if slope.4 > 10 {
        (n * slope.3 - slope.0 * slope.1) / (n * slope.2 - slope.0 * slope.0)
    } else {
        f64::NAN
    };
    Entry {
        result: impact_s.map(|_| Outcome {
            penetration_max_mm,
            stiffness_ratio: stiffness / k,
            step_max_n,
            force_max_fraction: force_max_n / facts.nominal_max_force_n,
            walked_off: end_piece.is_none(),
        }),
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn main() {
    let benchmarking = std::env::args().any(|a| a == "--bench");
    let entries = if benchmarking { 100 } else { 6 };
    let p = Params::builtin();
    let spine = p
        .spine_for(&patient_stack(&p), 0.5)
        .expect("the builtin spine builds")
        .expect("the builtin parameters have a spine");
    let mut rng = Seeded(2026);
    let mut outcomes = Vec::new();
    let mut no_contact = 0;
    for seed in 0..entries {
        match run_entry(&p, &spine, &mut rng, seed, seed % 2 == 0).result {
            Some(o) => outcomes.push(o),
            None => no_contact += 1,
        }
    }
    let mut ratios: Vec<f64> = outcomes.iter().map(|o| o.stiffness_ratio).collect();
    let mut fractions: Vec<f64> = outcomes.iter().map(|o| o.force_max_fraction).collect();
    let penetration = outcomes
        .iter()
        .map(|o| o.penetration_max_mm)
        .fold(0.0, f64::max);
    let step = outcomes.iter().map(|o| o.step_max_n).fold(0.0, f64::max);
    let walked = outcomes.iter().filter(|o| o.walked_off).count();
    let ratio_min = ratios.iter().copied().fold(f64::INFINITY, f64::min);
    println!("entries: {entries}");
    println!("entries_without_contact: {no_contact}");
    println!(
        "bone_force_max_fraction_median: {:.3}",
        median(&mut fractions)
    );
    println!("bone_stiffness_ratio_min: {ratio_min:.3}");
    println!("bone_stiffness_ratio_median: {:.3}", median(&mut ratios));
    println!("bone_force_step_max_n: {step:.3}");
    println!("bone_proxy_penetration_max_mm: {penetration:.4}");
    println!(
        "walk_off_ok: {:.2}",
        walked as f64 / outcomes.len().max(1) as f64
    );
}
