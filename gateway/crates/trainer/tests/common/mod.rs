//! Shared by the trainer's tests: the real force model driven by a scripted hand at 1 kHz, its
//! outputs packed into servo samples and fed to a trainer.
#![allow(dead_code, clippy::unwrap_used)]

use nalgebra::{UnitQuaternion, Vector3};
use tuohy_haptics::device::DeviceState;
use tuohy_haptics::servo::Sample;
use tuohy_model::{
    Influences, Model, ModelConfig, ModelInput, ModelOutput, NeedleAngles, Params, ScaledStack,
    Terms, TipType,
};
use tuohy_trainer::{
    Catalogue, Command, Difficulty, Mode, Summary, Tool, Trainer, TrainerConfig, TrainerEvent,
};

pub const DT_NS: u64 = 1_000_000;

/// A model, a trainer and a hand.
pub struct Rig {
    pub model: Model,
    pub trainer: Trainer,
    pub events: Vec<TrainerEvent>,
    pub outputs: Vec<ModelOutput>,
    pub t_ns: u64,
    pub tick: u64,
    pub tip: Vector3<f64>,
    pub dir: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
    /// The servo's syringe state (what button 1 toggles).
    pub syringe: bool,
    /// The servo's plunger state (button 2 held).
    pub plunger: bool,
    /// The force the syringe's plunger pushes back with, N.
    pub plunger_force_n: f64,
}

pub fn model_for(difficulty: &Difficulty, seed: u64) -> Model {
    let p = Params::builtin();
    let patient = difficulty.patient.patient().unwrap();
    let stack = ScaledStack::for_patient(&p.stack, &patient);
    let config = ModelConfig {
        needle: tuohy_model::Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap(),
        influences: Influences::default(),
        terms: Terms::ALL,
        seed,
        false_lor: difficulty.false_lor,
        max_stable_stiffness_n_per_mm: 0.9,
    };
    // As the station builds it: with the spine's bone at the session's flexion.
    let spine = p
        .spine_for(&stack, difficulty.spine_flexion)
        .unwrap()
        .unwrap();
    Model::training(&p, stack, config)
        .unwrap()
        .with_spine(spine)
}

/// The angles of the target: 12.5 degrees cephalad on the midline (the anatomy's channel).
pub fn target_angles() -> NeedleAngles {
    NeedleAngles {
        vertical_deg: 12.5,
        horizontal_deg: 0.0,
    }
}

impl Rig {
    pub fn new(mode: Mode) -> Self {
        Self::with(mode, Difficulty::default(), 1)
    }

    pub fn with(mode: Mode, difficulty: Difficulty, seed: u64) -> Self {
        let model = model_for(&difficulty, seed);
        let trainer = Trainer::new(
            TrainerConfig {
                mode,
                difficulty,
                seed,
                patient_from_device: UnitQuaternion::identity(),
            },
            &Catalogue::builtin(),
            model.stack(),
            model.spine(),
        )
        .unwrap();
        let mut rig = Self {
            model,
            trainer,
            events: Vec::new(),
            outputs: Vec::new(),
            t_ns: 1_000_000_000,
            tick: 0,
            tip: Vector3::new(0.0, 0.0, 20.0),
            dir: Vector3::new(0.0, 0.0, -1.0),
            rotation: UnitQuaternion::identity(),
            syringe: false,
            plunger: false,
            plunger_force_n: 0.0,
        };
        rig.aim(target_angles());
        rig
    }

    /// The depth of a layer's top along the needle (the stack's), mm.
    pub fn top(&self, layer: &str) -> f64 {
        let s = self.model.stack();
        s.layers[s.index_of(layer).unwrap()].top_mm
    }

    /// The middle of a layer, mm.
    pub fn mid(&self, layer: &str) -> f64 {
        let s = self.model.stack();
        let l = &s.layers[s.index_of(layer).unwrap()];
        l.top_mm + 0.5 * l.thickness_mm
    }

    /// Points the needle (as the simulated hand's `Aim` does).
    pub fn aim(&mut self, angles: NeedleAngles) {
        self.aim_along(angles.direction());
    }

    /// Points the needle along the unit `dir` (hub to tip).
    pub fn aim_along(&mut self, dir: Vector3<f64>) {
        self.dir = dir;
        self.rotation = UnitQuaternion::rotation_between(&Vector3::new(0.0, 0.0, -1.0), &self.dir)
            .unwrap_or_else(UnitQuaternion::identity);
    }

    /// The paramedian approach to the target interspace as the anatomy allows it: the entry 12 mm
    /// left of the midline and 10 mm caudal, the needle 8 degrees medial and 15 cephalad.
    pub fn paramedian() -> (Vector3<f64>, Vector3<f64>) {
        let (medial, cephalad) = (8f64.to_radians(), 15f64.to_radians());
        (
            Vector3::new(12.0, -10.0, 0.0),
            Vector3::new(-medial.tan(), cephalad.tan(), -1.0).normalize(),
        )
    }

    /// The middle of the first run of `tissue` along the current track's path, mm from the entry.
    pub fn mid_on_path(&self, tissue: &str) -> f64 {
        let path = self.model.path().expect("a track with a path");
        let i = path
            .layers()
            .iter()
            .position(|l| self.model.layer_name(l.tissue) == tissue)
            .unwrap_or_else(|| panic!("no {tissue} on the path"));
        path.layers()[i].top_mm + 0.5 * path.thickness_mm(i)
    }

    /// One tick with the tip at `tip`.
    pub fn tick_at(&mut self, tip: Vector3<f64>) {
        let velocity = (tip - self.tip) / (DT_NS as f64 * 1e-9);
        self.tip = tip;
        self.t_ns += DT_NS;
        let out = self.model.step(&ModelInput {
            dt_s: DT_NS as f64 * 1e-9,
            tip_mm: tip,
            direction: self.dir,
            velocity_mm_s: velocity,
            syringe_fitted: self.syringe,
            plunger_pressed: self.plunger,
        });
        self.outputs.push(out);
        let sample = Sample {
            tick: self.tick,
            t_ns: self.t_ns,
            dt_ns: DT_NS,
            model_generation: 0,
            influences: Influences::default(),
            device: DeviceState {
                position_mm: tip,
                rotation: self.rotation,
                velocity_mm_s: velocity,
                buttons: 0,
                motor_temperature: None,
            },
            tip_mm: out.tip_mm, // as the servo: where bone stopped the needle
            model: out,
            rendered_force_n: Vector3::zeros(),
            syringe_fitted: self.syringe,
            plunger_pressed: self.plunger,
            syringe: tuohy_model::syringe::SyringeOutput {
                force_n: self.plunger_force_n,
                ..Default::default()
            },
            syringe_contents: tuohy_model::syringe::Contents::Saline,
            syringe_device: None,
            thumb_press: 1.0,
            palpating: false,
            safety_gain: 1.0,
            force_cut: false,
            clamped: false,
        };
        self.tick += 1;
        self.trainer.on_sample(&sample, &mut self.events);
    }

    /// Moves the tip in a straight line to `to` at `speed_mm_s`.
    pub fn move_to(&mut self, to: Vector3<f64>, speed_mm_s: f64) {
        let step = speed_mm_s * DT_NS as f64 * 1e-9;
        loop {
            let left = to - self.tip;
            let n = left.norm();
            if n <= 1e-12 {
                break;
            }
            let next = if n <= step {
                to
            } else {
                self.tip + left * (step / n)
            };
            self.tick_at(next);
        }
    }

    /// Holds still for `seconds`.
    pub fn hold(&mut self, seconds: f64) {
        let ticks = (seconds * 1000.0).round() as usize;
        for _ in 0..ticks {
            self.tick_at(self.tip);
        }
    }

    /// Comes down above `entry` along the needle's direction (5 mm out) at 50 mm/s.
    pub fn approach(&mut self, entry: Vector3<f64>) {
        let above = entry - self.dir * 5.0;
        self.move_to(above, 50.0);
    }

    /// Along the needle from `entry`, to `depth_mm` past it, at `speed_mm_s`.
    pub fn advance_to(&mut self, entry: Vector3<f64>, depth_mm: f64, speed_mm_s: f64) {
        self.move_to(entry + self.dir * depth_mm, speed_mm_s);
    }

    /// From above: approach and insert to `depth_mm` at 10 mm/s.
    pub fn insert(&mut self, entry: Vector3<f64>, depth_mm: f64) {
        self.approach(entry);
        self.advance_to(entry, depth_mm, 10.0);
    }

    /// Out of the skin, 5 mm above `entry`, at `speed_mm_s`.
    pub fn withdraw(&mut self, entry: Vector3<f64>, speed_mm_s: f64) {
        self.move_to(entry - self.dir * 5.0, speed_mm_s);
    }

    /// A pressure check: the syringe fitted, the plunger held `seconds`, then released.
    pub fn check_pressure(&mut self, seconds: f64) {
        self.syringe = true;
        self.hold(0.05);
        self.plunger = true;
        self.hold(seconds);
        self.plunger = false;
        self.hold(0.05);
    }

    pub fn command(&mut self, c: Command) {
        self.trainer.on_command(c, &mut self.events);
    }

    pub fn tool(&mut self, tool: Tool) {
        self.command(Command::SetTool { tool });
    }

    pub fn completed(&self, id: &str) -> bool {
        self.events
            .iter()
            .any(|e| matches!(e, TrainerEvent::ChallengeCompleted { id: i, .. } if i == id))
    }

    pub fn failed(&self, id: &str) -> Option<String> {
        self.events.iter().find_map(|e| match e {
            TrainerEvent::ChallengeFailed { id: i, reason, .. } if i == id => Some(reason.clone()),
            _ => None,
        })
    }

    pub fn summary(&self) -> Summary {
        self.trainer.finish()
    }

    pub fn missed(&self, id: &str) -> bool {
        self.summary().missed.iter().any(|c| c.id == id)
    }

    /// The target interspace's entry on the skin.
    pub fn site() -> Vector3<f64> {
        Vector3::zeros()
    }

    /// A full, correct insertion to the middle of the epidural space with a pressure check in
    /// every layer that has one.
    pub fn clean_insertion(&mut self) {
        let e = Self::site();
        self.tool(Tool::Tuohy);
        self.aim(target_angles());
        self.approach(e);
        for layer in [
            "supraspinous_ligament",
            "interspinous_ligament",
            "ligamentum_flavum",
            "epidural_space",
        ] {
            let d = self.mid(layer);
            self.advance_to(e, d, 10.0);
            self.check_pressure(0.6);
        }
    }

    /// The local anaesthesia step done right: mark, swab, inject.
    pub fn local_anaesthesia(&mut self) {
        let a = self.trainer.anatomy().clone();
        self.tool(Tool::Palpation);
        self.move_to(Vector3::new(0.0, 0.0, 0.5), 100.0);
        self.command(Command::Mark);
        self.tool(Tool::Swab);
        self.swab_raster(&a, 0.0, 0.0, 26.0, 4.0);
        self.tool(Tool::AnaestheticSyringe);
        self.aim(NeedleAngles::default());
        self.insert(Vector3::zeros(), self.mid("fat"));
        self.plunger = true;
        self.hold(1.1);
        self.plunger = false;
        self.withdraw(Vector3::zeros(), 50.0);
    }

    /// Sweeps the swab over a square of half side `half_mm` around (`cx`, `cy`) on the skin's
    /// surface, in lines `pitch_mm` apart.
    pub fn swab_raster(
        &mut self,
        a: &tuohy_trainer::Anatomy,
        cx: f64,
        cy: f64,
        half_mm: f64,
        pitch_mm: f64,
    ) {
        let mut y = cy - half_mm;
        let mut forward = true;
        while y <= cy + half_mm {
            let (x0, x1) = if forward {
                (cx - half_mm, cx + half_mm)
            } else {
                (cx + half_mm, cx - half_mm)
            };
            let n = ((x1 - x0).abs() / 0.1) as usize;
            for i in 0..=n {
                let x = x0 + (x1 - x0) * i as f64 / n as f64;
                let z = a.surface_z_mm(x, y) + 0.5;
                self.tick_at(Vector3::new(x, y, z));
            }
            forward = !forward;
            y += pitch_mm;
        }
        let z = a.surface_z_mm(self.tip.x, self.tip.y) + 10.0;
        self.move_to(Vector3::new(self.tip.x, self.tip.y, z), 100.0);
    }
}
