//! The trainer proper: fed every servo sample and every user command in order, it keeps the
//! procedure's state, judges the challenges, and reports what happened as [`TrainerEvent`]s.
//!
//! It never blocks, does no I/O and owns no thread; a sample costs a few dozen comparisons per
//! watched challenge and allocates only when it emits an event. It never fails: a command that
//! makes no sense now is answered with a message and changes nothing.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use tuohy_model::{Events, ScaledStack};
use tuohy_tick::Sample;

use crate::anatomy::Anatomy;
use crate::catalogue::{Catalogue, CatalogueError, Challenge, Mode, ModeSpec, ProcedureStep, Rule};
use crate::error::TrainerError;
use crate::metrics::{Seen, Tracker};
use crate::rules::{KeyLayers, Slot, Status, Verdict, World};
use crate::settings::{Difficulty, SplitMix64};
use crate::summary::{ChallengeResult, Outcome, Summary};
use tuohy_model::spine::Spine;

/// The catheter meets the vein (if the attempt has one) this far past the needle's tip, mm.
pub const BLOOD_AT_MM: f64 = 10.0;
/// A re-insertion avoids the vein when the bevel turned at least this much since, degrees.
pub const MIN_REROTATION_DEG: f64 = 10.0;
/// Withdrawing the needle faster than this drags the catheter, when no challenge says, mm/s.
pub const DEFAULT_DRAG_SPEED_MM_S: f64 = 20.0;
/// The longest a catheter command may move it at once, mm.
pub const MAX_CATHETER_STEP_MM: f64 = 100.0;

/// What the trainee holds.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
    ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
pub enum Tool {
    /// The Tuohy epidural needle.
    #[default]
    Tuohy,
    /// The local anaesthetic's syringe and needle.
    AnaestheticSyringe,
    /// The antiseptic swab.
    Swab,
    /// The palpating finger, which also marks the skin.
    Palpation,
    /// The epidural catheter (the Tuohy stays where it is).
    Catheter,
}

/// What the trainee (or the server for the trainee) asks.
#[derive(
    Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(tag = "command", rename_all = "snake_case")]
#[schemars(rename = "TrainerCommand")]
#[ts(rename = "TrainerCommand")]
pub enum Command {
    /// Takes another tool.
    SetTool {
        /// The new one.
        tool: Tool,
    },
    /// Marks the skin under the palpation tool's tip.
    Mark,
    /// Fits or removes the saline syringe (ORed with the sample's, which the servo keeps from
    /// button 1).
    SetSyringe {
        /// Fitted or not.
        fitted: bool,
    },
    /// Presses or releases the plunger (ORed with the sample's, from button 2).
    SetPlunger {
        /// Pressed or not.
        pressed: bool,
    },
    /// Turns the needle about its axis by this much, on top of the stylus's roll, degrees.
    RotateBevel {
        /// Signed, degrees.
        deg: f64,
    },
    /// Pushes the catheter on through the needle.
    AdvanceCatheter {
        /// How far, mm.
        mm: f64,
    },
    /// Pulls the catheter back.
    WithdrawCatheter {
        /// How far, mm.
        mm: f64,
    },
    /// Removes the Tuohy needle carefully over the catheter.
    RemoveNeedle,
    /// Fixes the catheter to the skin.
    FixCatheter,
}

/// A warning the browser should make heard.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
pub enum Warning {
    /// The dura was punctured.
    DuralPuncture,
    /// A needle struck bone.
    BoneContact,
    /// Blood came back through the catheter: a vein (section 2.1).
    BloodInCatheter,
}

/// What happened, for the WebSocket and the recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum TrainerEvent {
    /// A challenge completed (a penalty's negative points included).
    ChallengeCompleted {
        /// When, ns (the servo's clock).
        t_ns: u64,
        /// The challenge's id.
        id: String,
        /// Its name.
        name: String,
        /// Its points.
        points: i32,
    },
    /// A challenge can no longer be completed in this attempt.
    ChallengeFailed {
        /// When, ns.
        t_ns: u64,
        /// The challenge's id.
        id: String,
        /// Its name.
        name: String,
        /// Why, in a sentence.
        reason: String,
    },
    /// A new step began; `None` when the last one is done.
    StepChanged {
        /// When, ns.
        t_ns: u64,
        /// The step.
        step: Option<ProcedureStep>,
    },
    /// Guidance for the trainee.
    Message {
        /// When, ns.
        t_ns: u64,
        /// What to say.
        text: String,
    },
    /// Something went wrong in the patient.
    Warning {
        /// When, ns.
        t_ns: u64,
        /// What.
        warning: Warning,
        /// What to say.
        text: String,
    },
}

/// A challenge as the HUD shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct ChallengeView {
    /// Its id.
    pub id: String,
    /// Its name.
    pub name: String,
    /// What to do.
    pub description: String,
    /// Its points.
    pub points: i32,
}

/// The catheter's state.
#[derive(
    Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
pub struct CatheterView {
    /// Length threaded past the needle's tip, mm.
    pub beyond_tip_mm: f64,
    /// Length in the epidural space, mm.
    pub in_space_mm: f64,
    /// Blood is in it.
    pub blood: bool,
    /// The needle is out.
    pub needle_removed: bool,
    /// It is fixed.
    pub fixed: bool,
}

/// Where the attempt stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct TrainerState {
    /// The mode.
    pub mode: Mode,
    /// The current step; `None` once every step is done.
    pub step: Option<ProcedureStep>,
    /// The first pending challenge of the step.
    pub next_challenge: Option<ChallengeView>,
    /// Points earned so far (penalties included).
    pub points: i32,
    /// The score so far: points times the multiplier, 0 after a dural puncture penalty.
    pub score: i64,
    /// The tool in hand.
    pub tool: Tool,
    /// The mark on the skin, mm.
    pub mark_mm: Option<[f64; 2]>,
    /// The bevel's signed angle from cephalad about the needle's axis, degrees.
    pub bevel_deg: f64,
    /// The swab's coverage of its disc, 0 to 1.
    pub swab_coverage: f64,
    /// The catheter.
    pub catheter: CatheterView,
}

/// How a trainer is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainerConfig {
    /// What is practised.
    pub mode: Mode,
    /// How hard.
    pub difficulty: Difficulty,
    /// The attempt's seed (the blood-in-catheter draw).
    pub seed: u64,
    /// The device frame into the patient frame (the servo's rotation), for the bevel's roll.
    pub patient_from_device: UnitQuaternion<f64>,
}

/// One attempt's trainer.
#[derive(Debug, Clone)]
pub struct Trainer {
    config: TrainerConfig,
    mode: ModeSpec,
    /// The difficulty's multiplier, times the approach's balance.
    multiplier: f64,
    /// The mode's challenges the approach cannot complete.
    not_applicable: Vec<Challenge>,
    /// The stack's layer count, and the row the extra tissues read as (see `on_sample`).
    stack_len: usize,
    extra_row: usize,
    anatomy: Anatomy,
    key: KeyLayers,
    bone_layer: Option<usize>,
    slots: Vec<Slot>,
    step_index: usize,
    announced: bool,
    world: World,
    points: i32,
    penalty_zeroes: bool,
    tracker: Tracker,
    last_ns: Option<u64>,
    first_ns: Option<u64>,
    // Inputs kept between calls.
    sample_syringe: bool,
    sample_plunger: bool,
    command_syringe: bool,
    command_plunger: bool,
    measured_bevel_deg: f64,
    bevel_offset_deg: f64,
    last_tuohy_depth_mm: f64,
    // The catheter and the complication.
    drag_speed_mm_s: f64,
    dragged_mm: f64,
    fixed: bool,
    vein: bool,
    vein_avoided: bool,
    bloody_bevel_deg: Option<f64>,
    blood_seen: bool,
}

/// `deg` wrapped into -180..180.
fn wrap_deg(deg: f64) -> f64 {
    let w = (deg + 180.0).rem_euclid(360.0) - 180.0;
    if w.is_finite() { w } else { 0.0 }
}

impl Trainer {
    /// A trainer for one attempt on a patient whose scaled stack is `stack` and whose spine is
    /// `spine` (the model's; `None` for a recording made before the spine).
    pub fn new(
        config: TrainerConfig,
        catalogue: &Catalogue,
        stack: &ScaledStack,
        spine: Option<&Spine>,
    ) -> Result<Self, TrainerError> {
        let p = config.difficulty.blood_probability;
        if !(0.0..=1.0).contains(&p) {
            return Err(TrainerError::OutOfRange {
                field: "blood_probability",
                value: p,
                min: 0.0,
                max: 1.0,
            });
        }
        let anatomy = Anatomy::new(
            stack,
            config.difficulty.spine_flexion,
            spine,
            config.difficulty.interspace,
            config.difficulty.sex,
            config.seed,
        )?;
        let mode = catalogue.mode(config.mode).cloned().ok_or_else(|| {
            CatalogueError::new(
                &catalogue.file,
                "modes",
                format!("mode `{:?}` is missing", config.mode),
            )
        })?;
        let approach = config.difficulty.approach;
        let mut slots = Vec::new();
        let mut not_applicable = Vec::new();
        for (i, c) in catalogue.challenges.iter().enumerate() {
            // Every challenge is resolved, so that a bad name is found whatever the mode.
            let slot = Slot::compile(&catalogue.file, i, c, stack, &anatomy, approach)?;
            if !mode.steps.contains(&c.step) {
                continue;
            }
            if c.applies_to(approach) {
                slots.push(slot);
            } else {
                not_applicable.push(slot.def);
            }
        }
        // The points of the challenges the approach cannot complete are made up by scaling the
        // rest, so that a clean attempt can score as much on either approach.
        let positive = |c: &Challenge| c.points.max(0);
        let applicable: i32 = slots.iter().map(|s| positive(&s.def)).sum();
        let missing: i32 = not_applicable.iter().map(positive).sum();
        let approach_factor = if applicable > 0 {
            f64::from(applicable + missing) / f64::from(applicable)
        } else {
            1.0
        };
        let drag_speed_mm_s = catalogue
            .challenges
            .iter()
            .find_map(|c| match c.rule {
                Rule::RemoveNeedle { max_speed_mm_s, .. } => Some(max_speed_mm_s),
                _ => None,
            })
            .unwrap_or(DEFAULT_DRAG_SPEED_MM_S);
        let key = KeyLayers {
            epidural: stack.index_of("epidural_space"),
            dura: stack.index_of("dura_mater"),
        };
        let tracker = Tracker::new(
            key.epidural,
            stack.layers.iter().map(|l| l.name.clone()).collect(),
            (
                stack.index_of("interspinous_ligament"),
                stack.index_of("ligamentum_flavum"),
            ),
            anatomy.target_y_mm(),
        );
        let tool = if mode.steps.first() == Some(&ProcedureStep::LocalAnaesthesia) {
            Tool::Palpation
        } else {
            Tool::Tuohy
        };
        let vein = SplitMix64::new(config.seed).unit() < p;
        let world = World {
            dt_ns: 0,
            tool,
            tip_mm: Vector3::new(0.0, 0.0, 100.0),
            needle_in: false,
            needle_layer: None,
            needle_entry_mm: None,
            tuohy_in: false,
            tuohy_layer: None,
            syringe: false,
            plunger: false,
            in_bone: false,
            dural_puncture: false,
            mark_now: None,
            mark: None,
            target_mm: [0.0, anatomy.target_y_mm()],
            fix_now: false,
            threaded_now: false,
            bevel_deg: 0.0,
            beyond_tip_mm: 0.0,
            in_space_mm: 0.0,
            blood: false,
            removed_now: false,
            needle_removed: false,
        };
        Ok(Self {
            multiplier: config.difficulty.multiplier(&catalogue.multiplier) * approach_factor,
            not_applicable,
            stack_len: stack.layers.len(),
            extra_row: stack
                .index_of(tuohy_model::soft::EXTRA_TISSUES_LIKE)
                .unwrap_or(0),
            config,
            mode,
            anatomy,
            key,
            bone_layer: stack.index_of("bone"),
            slots,
            step_index: 0,
            announced: false,
            world,
            points: 0,
            penalty_zeroes: false,
            tracker,
            last_ns: None,
            first_ns: None,
            sample_syringe: false,
            sample_plunger: false,
            command_syringe: false,
            command_plunger: false,
            measured_bevel_deg: 0.0,
            bevel_offset_deg: 0.0,
            last_tuohy_depth_mm: 0.0,
            drag_speed_mm_s,
            dragged_mm: 0.0,
            fixed: false,
            vein,
            vein_avoided: false,
            bloody_bevel_deg: None,
            blood_seen: false,
        })
    }

    /// The patient's spine (serve it to the browser).
    pub fn anatomy(&self) -> &Anatomy {
        &self.anatomy
    }

    /// The score multiplier of this attempt's difficulty.
    pub fn multiplier(&self) -> f64 {
        self.multiplier
    }

    /// The tool in hand (the server renders the palpation surface while it is
    /// [`Tool::Palpation`] or [`Tool::Swab`]).
    pub fn tool(&self) -> Tool {
        self.world.tool
    }

    /// Whether this attempt's catheter will meet a vein (drawn from the seed).
    pub fn has_vein(&self) -> bool {
        self.vein
    }

    fn now_ns(&self) -> u64 {
        self.last_ns.unwrap_or(0)
    }

    fn current_step(&self) -> Option<ProcedureStep> {
        self.mode.steps.get(self.step_index).copied()
    }

    /// The signed angle of the bevel's opening (the stylus's local +X) from cephalad about the
    /// needle's axis, of a stylus at `rotation` (device frame), degrees.
    fn bevel_of(&self, rotation: &UnitQuaternion<f64>) -> Option<f64> {
        let r = self.config.patient_from_device * rotation;
        let axis = r * Vector3::new(0.0, 0.0, -1.0);
        let opening = r * Vector3::x();
        let head = Vector3::y();
        let o = opening - axis * opening.dot(&axis);
        let c = head - axis * head.dot(&axis);
        if o.norm() < 1e-9 || c.norm() < 1e-9 {
            return None;
        }
        Some(c.cross(&o).dot(&axis).atan2(c.dot(&o)).to_degrees())
    }

    fn update_catheter_lengths(&mut self) {
        self.world.in_space_mm = (self.world.beyond_tip_mm - self.dragged_mm).max(0.0);
    }

    /// Feeds one servo sample (every one, in order).
    pub fn on_sample(&mut self, s: &Sample, out: &mut Vec<TrainerEvent>) {
        let dt_ns = self
            .last_ns
            .map_or(0, |l| s.t_ns.saturating_sub(l))
            .min(100_000_000);
        self.last_ns = Some(s.t_ns);
        self.first_ns.get_or_insert(s.t_ns);
        self.sample_syringe = s.syringe_fitted;
        self.sample_plunger = s.plunger_pressed;
        let m = &s.model;
        let tool = self.world.tool;
        let needle_tool = matches!(tool, Tool::Tuohy | Tool::AnaestheticSyringe);
        // The rules read layers in the stack's order: a tissue beside the stack (the fascia and the
        // paraspinal muscle off the midline) reads as the layer whose place it takes.
        let row = tuohy_model::soft::stack_row(self.stack_len, self.extra_row);
        {
            let w = &mut self.world;
            w.dt_ns = dt_ns;
            w.tip_mm = s.tip_mm;
            w.syringe = self.sample_syringe || self.command_syringe;
            w.plunger = self.sample_plunger || self.command_plunger;
            w.needle_in = needle_tool && m.in_tissue && !(tool == Tool::Tuohy && w.needle_removed);
            w.needle_layer = if w.needle_in { m.layer.map(row) } else { None };
            w.needle_entry_mm = w.needle_in.then(|| s.tip_mm - m.axis * m.depth_mm);
        }
        if tool == Tool::Tuohy && !self.world.needle_removed {
            let was_in = self.world.tuohy_in;
            let threaded = self.world.beyond_tip_mm > 0.0;
            if threaded && was_in && m.axial_velocity_mm_s < -self.drag_speed_mm_s {
                self.dragged_mm += (self.last_tuohy_depth_mm - m.depth_mm).max(0.0);
                self.update_catheter_lengths();
            }
            self.world.tuohy_in = m.in_tissue;
            self.world.tuohy_layer = if m.in_tissue { m.layer.map(row) } else { None };
            self.last_tuohy_depth_mm = m.depth_mm;
            if was_in && !m.in_tissue && threaded {
                self.world.removed_now = true;
                self.world.needle_removed = true;
            }
            if let Some(b) = self.bevel_of(&s.device.rotation) {
                self.measured_bevel_deg = b;
            }
        }
        self.world.bevel_deg = wrap_deg(self.measured_bevel_deg + self.bevel_offset_deg);
        let needle_in = self.world.needle_in;
        let was_in_bone = self.world.in_bone;
        // Bone is the model's where it has the spine (its proxy rests on it; the drawn tip never
        // enters it), else the layout's volumes, as a recording before the spine was scored.
        let in_bone = needle_in
            && (m.events.has(Events::BONE_CONTACT)
                || (self.bone_layer.is_some() && m.layer == self.bone_layer)
                || m.bone_piece.is_some()
                || (!self.anatomy.has_spine() && self.anatomy.bone_at(&s.tip_mm).is_some()));
        self.world.in_bone = in_bone;
        let dural_now = needle_in && m.events.has(Events::DURAL_PUNCTURE);
        let t = s.t_ns;
        if in_bone && !was_in_bone {
            out.push(TrainerEvent::Warning {
                t_ns: t,
                warning: Warning::BoneContact,
                text: "Bone: withdraw the needle and redirect it.".into(),
            });
        }
        if dural_now && !self.world.dural_puncture {
            out.push(TrainerEvent::Warning {
                t_ns: t,
                warning: Warning::DuralPuncture,
                text: "Dural puncture: the needle went through the dura.".into(),
            });
        }
        self.world.dural_puncture |= dural_now;
        self.tracker.observe(
            s,
            Seen {
                tuohy: tool == Tool::Tuohy,
                needle: needle_in,
                syringe: self.world.syringe,
                plunger: self.world.plunger,
                in_bone,
                dural_puncture: dural_now,
            },
            self.world.needle_layer,
        );
        self.evaluate(out);
    }

    fn message(&self, out: &mut Vec<TrainerEvent>, text: impl Into<String>) {
        out.push(TrainerEvent::Message {
            t_ns: self.now_ns(),
            text: text.into(),
        });
    }

    /// Feeds one user command (in order with the samples).
    pub fn on_command(&mut self, command: Command, out: &mut Vec<TrainerEvent>) {
        self.world.dt_ns = 0;
        match command {
            Command::SetTool { tool } => {
                self.world.tool = tool;
                if !matches!(tool, Tool::Tuohy | Tool::AnaestheticSyringe) {
                    self.world.needle_in = false;
                    self.world.needle_layer = None;
                    self.world.needle_entry_mm = None;
                }
            }
            Command::Mark => {
                if self.world.tool == Tool::Palpation {
                    let m = [self.world.tip_mm.x, self.world.tip_mm.y];
                    self.world.mark = Some(m);
                    self.world.mark_now = Some(m);
                } else {
                    self.message(out, "Take the palpation tool to mark the skin.");
                }
            }
            Command::SetSyringe { fitted } => {
                self.command_syringe = fitted;
                self.world.syringe = self.sample_syringe || fitted;
            }
            Command::SetPlunger { pressed } => {
                self.command_plunger = pressed;
                self.world.plunger = self.sample_plunger || pressed;
            }
            Command::RotateBevel { deg } => {
                if deg.is_finite() {
                    self.bevel_offset_deg = wrap_deg(self.bevel_offset_deg + deg);
                    self.world.bevel_deg =
                        wrap_deg(self.measured_bevel_deg + self.bevel_offset_deg);
                }
            }
            Command::AdvanceCatheter { mm } => self.move_catheter(mm, out),
            Command::WithdrawCatheter { mm } => self.move_catheter(-mm, out),
            Command::RemoveNeedle => {
                if self.world.needle_removed || !self.world.tuohy_in {
                    self.message(out, "There is no Tuohy needle in the patient to remove.");
                } else {
                    self.world.removed_now = true;
                    self.world.needle_removed = true;
                    self.world.tuohy_in = false;
                    self.world.tuohy_layer = None;
                }
            }
            Command::FixCatheter => {
                if !self.world.needle_removed {
                    self.message(out, "Remove the Tuohy needle before fixing the catheter.");
                } else if self.world.beyond_tip_mm <= 0.0 {
                    self.message(out, "There is no catheter in the patient to fix.");
                } else if !self.fixed {
                    self.fixed = true;
                    self.world.fix_now = true;
                }
            }
        }
        self.evaluate(out);
    }

    fn move_catheter(&mut self, mm: f64, out: &mut Vec<TrainerEvent>) {
        if !(mm.is_finite() && mm.abs() <= MAX_CATHETER_STEP_MM) {
            self.message(out, "A catheter move must be a number of mm up to 100.");
            return;
        }
        if self.current_step() != Some(ProcedureStep::Catheter) {
            self.message(
                out,
                "The catheter comes once the needle is in the epidural space.",
            );
            return;
        }
        if self.world.tool != Tool::Catheter {
            self.message(out, "Take the catheter first.");
            return;
        }
        if self.fixed {
            self.message(out, "The catheter is fixed.");
            return;
        }
        if mm > 0.0 && self.world.needle_removed {
            self.message(out, "Without the needle the catheter cannot be advanced.");
            return;
        }
        let before = self.world.beyond_tip_mm;
        let after = (before + mm).max(0.0);
        self.world.beyond_tip_mm = after;
        self.update_catheter_lengths();
        let t = self.now_ns();
        if before <= 0.0 && after > 0.0 {
            self.world.threaded_now = true;
            if let Some(b) = self.bloody_bevel_deg
                && wrap_deg(self.world.bevel_deg - b).abs() >= MIN_REROTATION_DEG
            {
                self.vein_avoided = true;
            }
        }
        if self.vein
            && !self.vein_avoided
            && !self.world.blood
            && before < BLOOD_AT_MM
            && after >= BLOOD_AT_MM
        {
            self.world.blood = true;
            self.blood_seen = true;
            self.bloody_bevel_deg = Some(self.world.bevel_deg);
            out.push(TrainerEvent::Warning {
                t_ns: t,
                warning: Warning::BloodInCatheter,
                text: "Blood in the catheter: a vein. Withdraw the catheter, turn the needle \
                       slightly and thread it again."
                    .into(),
            });
        }
        if self.world.blood && after <= 0.0 {
            self.world.blood = false;
            self.message(
                out,
                "The catheter is back in the needle: turn the bevel slightly (10 degrees or more) \
                 and thread it again.",
            );
        }
    }

    /// Judges the watched challenges and moves the steps on.
    fn evaluate(&mut self, out: &mut Vec<TrainerEvent>) {
        let t = self.now_ns();
        if !self.announced {
            self.announced = true;
            out.push(TrainerEvent::StepChanged {
                t_ns: t,
                step: self.current_step(),
            });
            self.announce_next(out);
        }
        for _ in 0..=self.mode.steps.len() {
            let step = self.current_step();
            for slot in self.slots.iter_mut() {
                if slot.status != Status::Pending {
                    continue;
                }
                let watched = if slot.def.is_penalty() {
                    true
                } else {
                    Some(slot.def.step) == step
                };
                if !watched {
                    continue;
                }
                match slot.check(&self.world, &self.anatomy, self.key) {
                    Verdict::Pending => {}
                    Verdict::Complete => {
                        slot.status = Status::Completed { t_ns: t };
                        self.points += slot.def.points;
                        if slot.def.is_penalty() && matches!(slot.def.rule, Rule::DuralPuncture) {
                            self.penalty_zeroes = true;
                        }
                        out.push(TrainerEvent::ChallengeCompleted {
                            t_ns: t,
                            id: slot.def.id.clone(),
                            name: slot.def.name.clone(),
                            points: slot.def.points,
                        });
                    }
                    Verdict::Fail(reason) => {
                        slot.status = Status::Failed { t_ns: t };
                        slot.reason = Some(reason.clone());
                        out.push(TrainerEvent::ChallengeFailed {
                            t_ns: t,
                            id: slot.def.id.clone(),
                            name: slot.def.name.clone(),
                            reason,
                        });
                    }
                }
            }
            let Some(step) = step else { break };
            let done = self
                .slots
                .iter()
                .filter(|s| s.def.step == step && !s.def.is_penalty())
                .all(|s| s.status != Status::Pending);
            if !done {
                break;
            }
            self.step_index += 1;
            out.push(TrainerEvent::StepChanged {
                t_ns: t,
                step: self.current_step(),
            });
            if self.current_step().is_none() {
                self.message(
                    out,
                    "Every step is done: finish the attempt to see the summary.",
                );
                break;
            }
            self.announce_next(out);
        }
        let w = &mut self.world;
        w.mark_now = None;
        w.fix_now = false;
        w.threaded_now = false;
        w.removed_now = false;
    }

    fn next_slot(&self) -> Option<&Slot> {
        let step = self.current_step()?;
        self.slots
            .iter()
            .find(|s| s.def.step == step && !s.def.is_penalty() && s.status == Status::Pending)
    }

    fn announce_next(&self, out: &mut Vec<TrainerEvent>) {
        if let Some(s) = self.next_slot() {
            self.message(out, format!("{}: {}", s.def.name, s.def.description));
        }
    }

    fn score(&self) -> i64 {
        if self.penalty_zeroes {
            0
        } else {
            (f64::from(self.points.max(0)) * self.multiplier).round() as i64
        }
    }

    /// Where the attempt stands.
    pub fn state(&self) -> TrainerState {
        TrainerState {
            mode: self.config.mode,
            step: self.current_step(),
            next_challenge: self.next_slot().map(|s| ChallengeView {
                id: s.def.id.clone(),
                name: s.def.name.clone(),
                description: s.def.description.clone(),
                points: s.def.points,
            }),
            points: self.points,
            score: self.score(),
            tool: self.world.tool,
            mark_mm: self.world.mark,
            bevel_deg: self.world.bevel_deg,
            swab_coverage: self
                .slots
                .iter()
                .map(Slot::swab_coverage)
                .fold(0.0, f64::max),
            catheter: CatheterView {
                beyond_tip_mm: self.world.beyond_tip_mm,
                in_space_mm: self.world.in_space_mm,
                blood: self.world.blood,
                needle_removed: self.world.needle_removed,
                fixed: self.fixed,
            },
        }
    }

    /// The attempt's summary as it stands (call it when the attempt ends; it changes nothing, so
    /// it may be called before too).
    pub fn finish(&self) -> Summary {
        let t0 = self.first_ns.unwrap_or(0);
        let since = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
        let mut completed = Vec::new();
        let mut failed = Vec::new();
        let mut missed = Vec::new();
        for s in &self.slots {
            let mut r = ChallengeResult {
                id: s.def.id.clone(),
                name: s.def.name.clone(),
                step: s.def.step,
                points: s.def.points,
                t_s: None,
                reason: None,
            };
            match s.status {
                Status::Completed { t_ns } => {
                    r.t_s = Some(since(t_ns));
                    completed.push(r);
                }
                Status::Failed { t_ns } => {
                    r.t_s = Some(since(t_ns));
                    r.reason = s.reason.clone();
                    failed.push(r);
                }
                Status::Pending if !s.def.is_penalty() => missed.push(r),
                Status::Pending => {}
            }
        }
        let not_applicable = self
            .not_applicable
            .iter()
            .map(|c| ChallengeResult {
                id: c.id.clone(),
                name: c.name.clone(),
                step: c.step,
                points: c.points,
                t_s: None,
                reason: Some(format!(
                    "not applicable on the {} approach: the path does not cross the ligament it names",
                    self.config.difficulty.approach.as_str()
                )),
            })
            .collect();
        let goal_done = completed.iter().any(|c| c.id == self.mode.goal);
        let outcome = if self.penalty_zeroes {
            Outcome::DuralPuncture
        } else if goal_done {
            Outcome::Success
        } else {
            Outcome::Failed
        };
        Summary {
            mode: self.config.mode,
            outcome,
            points: self.points,
            multiplier: self.multiplier,
            score: self.score(),
            completed,
            failed,
            missed,
            not_applicable,
            aids: self.config.difficulty.aids,
            difficulty: self.config.difficulty,
            blood_in_catheter: self.blood_seen,
            metrics: self.tracker.metrics(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn commands_and_events_have_the_wire_shape_the_server_forwards() {
        let c: Command =
            serde_json::from_str(r#"{"command":"advance_catheter","mm":5.0}"#).unwrap();
        assert_eq!(c, Command::AdvanceCatheter { mm: 5.0 });
        let c: Command =
            serde_json::from_str(r#"{"command":"set_tool","tool":"anaesthetic_syringe"}"#).unwrap();
        assert_eq!(
            c,
            Command::SetTool {
                tool: Tool::AnaestheticSyringe
            }
        );
        let e = TrainerEvent::ChallengeCompleted {
            t_ns: 7,
            id: "reach_bone".into(),
            name: "Reach bone".into(),
            points: -250,
        };
        assert_eq!(
            serde_json::to_string(&e).unwrap(),
            r#"{"type":"challenge_completed","t_ns":7,"id":"reach_bone","name":"Reach bone","points":-250}"#
        );
        assert_eq!(wrap_deg(270.0), -90.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
    }
}
