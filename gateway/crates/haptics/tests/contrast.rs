//! Every cue survives the rendering: along the reference path (the midline at L3-L4, 12.5 degrees
//! cephalad, the average patient, 5 mm/s), each tissue transition's relative change of force is
//! measured in the model and after the device mapping, and compared with the saturating curve
//! the mapping replaced. `cargo test -p tuohy-haptics --test contrast -- --nocapture` prints the
//! table docs/servo.md shows.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use nalgebra::Vector3;
use tuohy_haptics::render::ForceMap;
use tuohy_haptics::sim::SimDevice;
use tuohy_model::{
    Events, Influences, Model, ModelConfig, ModelInput, ModelOutput, NeedleAngles, Params, Patient,
    ScaledStack, Terms, TipType,
};

/// The saturating curve the linear map replaced: `0.9 max (1 - exp(-f / 6 N))`.
fn old_curve(max_n: f64, f: f64) -> f64 {
    0.9 * max_n * (1.0 - (-f / 6.0).exp())
}

fn insertion() -> (Model, Vec<ModelOutput>) {
    let p = Params::builtin();
    let stack = ScaledStack::for_patient(&p.stack, &Patient::new(70.0, 1.70, 30.0).unwrap());
    let spine = p.spine_for(&stack, 0.5).unwrap().unwrap();
    let config = ModelConfig {
        needle: tuohy_model::Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed: 1,
        false_lor: false,
        max_stable_stiffness_n_per_mm: SimDevice::touch_like_facts().max_stiffness_n_per_mm,
    };
    let mut m = Model::training(&p, stack, config)
        .unwrap()
        .with_spine(spine);
    let dir = NeedleAngles {
        vertical_deg: 12.5,
        horizontal_deg: 0.0,
    }
    .direction();
    let end = m.stack().layers[m.stack().index_of("dura_mater").unwrap()].top_mm + 4.0;
    let speed = 5.0;
    let ticks = ((end + 2.0) / (speed * 1e-3)) as usize;
    let out = (0..ticks)
        .map(|i| {
            let along = -2.0 + i as f64 * speed * 1e-3;
            m.step(&ModelInput {
                dt_s: 1e-3,
                tip_mm: dir * along,
                direction: dir,
                velocity_mm_s: dir * speed,
                syringe_fitted: false,
                plunger_pressed: false,
            })
        })
        .collect();
    (m, out)
}

struct Row {
    name: String,
    before_n: f64,
    after_n: f64,
}

/// The transitions: each puncture (the peak before it, the force 0.25 mm after), each layer
/// boundary (the force just before, and 0.25 mm into the new layer), and the fade inside the
/// flavum after its puncture (the peak to its end) measured apart from the boundary step.
fn transitions(m: &Model, out: &[ModelOutput]) -> Vec<Row> {
    let later = 50; // ticks: 0.25 mm at 5 mm/s
    let name = |o: &ModelOutput| o.layer.map_or("", |l| m.layer_name(l)).to_owned();
    let mut rows = Vec::new();
    let mut flavum_peak = None;
    for i in 1..out.len().saturating_sub(later) {
        let (prev, o) = (&out[i - 1], &out[i]);
        // A law punctured as its layer is entered (the epidural space's, the fluid's) is the
        // boundary's step, listed below.
        if o.events.has(Events::PUNCTURE) && prev.in_tissue && name(prev) == name(o) {
            let layer = name(prev);
            rows.push(Row {
                name: format!("{layer}: puncture"),
                before_n: prev.force.axial_n,
                after_n: out[i + later].force.axial_n,
            });
            if layer == "ligamentum_flavum" && flavum_peak.is_none() {
                flavum_peak = Some(prev.force.axial_n);
            }
        }
        if o.events.has(Events::ENTERED_LAYER) && prev.in_tissue && name(prev) != name(o) {
            if name(prev) == "ligamentum_flavum"
                && let Some(peak) = flavum_peak
            {
                rows.push(Row {
                    name: "ligamentum_flavum: fade after its puncture".into(),
                    before_n: peak,
                    after_n: prev.force.axial_n,
                });
            }
            rows.push(Row {
                name: format!("{} -> {}", name(prev), name(o)),
                before_n: prev.force.axial_n,
                after_n: out[i + later].force.axial_n,
            });
        }
    }
    rows
}

fn change(a: f64, b: f64) -> f64 {
    (b - a) / a
}

#[test]
fn every_transition_keeps_its_relative_change_after_rendering() {
    let (m, out) = insertion();
    let rows = transitions(&m, &out);
    let map = ForceMap::for_device(&SimDevice::touch_like_facts());
    println!(
        "| transition | model N | change | rendered N (Touch) | change | saturating curve before |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for r in &rows {
        let (ra, rb) = (map.axial_n(r.before_n), map.axial_n(r.after_n));
        let model = change(r.before_n, r.after_n);
        let rendered = change(ra, rb);
        let old = change(
            old_curve(map.max_n, r.before_n),
            old_curve(map.max_n, r.after_n),
        );
        println!(
            "| {} | {:.3} -> {:.3} | {:+.0} % | {:.3} -> {:.3} | {:+.0} % | {:+.0} % |",
            r.name,
            r.before_n,
            r.after_n,
            100.0 * model,
            ra,
            rb,
            100.0 * rendered,
            100.0 * old
        );
        // The map is linear: the rendered change is the model's, exactly.
        assert!((rendered - model).abs() < 1e-9, "{}", r.name);
        // No rendered force on this path reaches the device's limit.
        assert!(ra.max(rb) < map.max_n, "{}", r.name);
    }
    let find = |n: &str| rows.iter().find(|r| r.name == n).unwrap();
    // Every transition of 10 % or more in the model (a force JND is 7-10 %) keeps 10 % or more
    // after rendering; the saturating curve had taken the flavum's start below it.
    for r in rows
        .iter()
        .filter(|r| change(r.before_n, r.after_n).abs() >= 0.10)
    {
        let c = change(map.axial_n(r.before_n), map.axial_n(r.after_n)).abs();
        assert!(c >= 0.10, "{}: {:.1} %", r.name, 100.0 * c);
    }
    let start = find("interspinous_ligament -> ligamentum_flavum");
    assert!(
        change(
            old_curve(3.3, start.before_n),
            old_curve(3.3, start.after_n)
        ) < 0.10
    );
    // The cues themselves are there, and large.
    assert!(
        change(
            find("ligamentum_flavum -> epidural_space").before_n,
            find("ligamentum_flavum -> epidural_space").after_n
        ) < -0.4
    );
    assert!(
        change(
            find("ligamentum_flavum: fade after its puncture").before_n,
            find("ligamentum_flavum: fade after its puncture").after_n
        ) < -0.5
    );
    assert!(
        change(
            find("dura_mater: puncture").before_n,
            find("dura_mater: puncture").after_n
        ) < -0.4
    );
    // The rise from the interspinous ligament's end to the flavum's puncture: +62 %.
    let isl_end = find("interspinous_ligament -> ligamentum_flavum").before_n;
    let flavum_peak = find("ligamentum_flavum: puncture").before_n;
    let rise = change(map.axial_n(isl_end), map.axial_n(flavum_peak));
    println!(
        "interspinous ligament's end to the flavum's puncture: {:+.0} %",
        100.0 * rise
    );
    assert!(rise > 0.6, "{rise}");
}

#[test]
fn bone_reaches_the_devices_maximum() {
    // Bone's spring is at the device's stiffness and passes through the map as it is: 3.3 mm
    // past the surface, a Touch-like device renders its whole 3.3 N.
    let map = ForceMap::for_device(&SimDevice::touch_like_facts());
    let k = SimDevice::touch_like_facts().max_stiffness_n_per_mm;
    let spring = Vector3::new(0.0, 0.0, k * 3.3);
    let (f, clamped) = map.render(0.0, &Vector3::zeros(), &spring, map.limit_n(None));
    assert!(
        f.norm() >= 0.9 * map.max_n && f.norm() <= map.max_n + 1e-12,
        "{f}"
    );
    assert!(!clamped || f.norm() == map.max_n);
}
