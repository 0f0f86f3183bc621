//! The live WebSocket's messages (`/api/live`): the one contract between the gateway and the web
//! app. These Rust types are the source of truth; `shared-schema/` holds the JSON Schema and the
//! TypeScript types generated from them ([`generate`]), and one example of every message. The
//! HTTP API's bodies are in [`api`], generated into TypeScript beside them.
//!
//! Rules every message keeps: JSON with a `type` tag; no 64-bit integers (JavaScript's numbers
//! cannot hold them): times are [`Time`] (seconds and nanoseconds, as Foxglove's), counters are
//! `u32`; units in field names.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use ts_rs::TS;

pub mod api;
pub mod hub;

/// The protocol's version. A client that speaks another is refused with a reason.
pub const VERSION: u32 = 1;

/// A time: seconds and nanoseconds since the loop's clock origin (Foxglove's form).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Default,
    Serialize,
    Deserialize,
    JsonSchema,
    TS,
)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds within the second, 0 to 999,999,999.
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds (saturating at `u32::MAX` seconds, 136 years).
    pub fn from_ns(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32;
        Self {
            sec,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }

    /// To nanoseconds.
    pub fn as_ns(&self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }

    /// To seconds.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nsec) * 1e-9
    }
}

/// A 3-vector: `[x, y, z]` in the patient frame unless a field says otherwise.
pub type Vec3 = [f64; 3];

/// What a client wants to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, TS)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Drives the station: one at a time, only from the station itself.
    Control,
    /// Watches: any number, from anywhere allowed.
    Watch,
}

pub use tuohy_trainer::Tool;

/// A patient's body measures.
#[derive(
    Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema, TS, utoipa::ToSchema,
)]
pub struct PatientSpec {
    /// Weight, kg (30-250).
    pub weight_kg: f64,
    /// Height, m (1.2-2.2).
    pub height_m: f64,
    /// Age, years (14-100).
    pub age_years: f64,
}

/// The needle's tip type (table 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema, TS)]
#[serde(rename_all = "snake_case")]
pub enum Tip {
    /// The Tuohy's.
    #[default]
    Beveled,
    /// Conical.
    Coned,
    /// Three-edged.
    Triangular,
}

/// A session's options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct SessionOptions {
    /// A false loss of resistance somewhere before the epidural space.
    #[serde(default)]
    pub false_lor: bool,
    /// The needle's gauge: `16G`, `17G` or `18G`.
    #[serde(default = "default_gauge")]
    pub gauge: String,
    /// The needle's tip.
    #[serde(default)]
    pub tip: Tip,
    /// The seed of the session's pressure draws; the server picks one when absent.
    #[serde(default)]
    pub seed: Option<u32>,
    /// The visual aids on (fewer aids, a higher score multiplier).
    #[serde(default = "all_aids")]
    pub aids: tuohy_trainer::VisualAids,
    /// The spine's flexion, 0 (straight: narrow interspaces) to 1 (fully flexed).
    #[serde(default = "default_flexion")]
    pub spine_flexion: f64,
    /// The interspace the attempt aims at: `L2-L3`, `L3-L4` (the default, the thesis's) or
    /// `L4-L5`.
    #[serde(default)]
    pub interspace: tuohy_trainer::TargetInterspace,
    /// The approach: `midline` (the default, the thesis's) or `paramedian`; the challenges that
    /// name a ligament the paramedian path does not cross are not applicable on it.
    #[serde(default)]
    pub approach: tuohy_trainer::Approach,
    /// The patient's sex, `female` or `male` (Tuffier's line lies lower in women); absent, the
    /// session's seed draws it.
    #[serde(default)]
    pub sex: Option<tuohy_trainer::Sex>,
    /// The chance, 0 to 1, that the catheter meets a vein (blood in the catheter).
    #[serde(default = "default_blood")]
    pub blood_probability: f64,
    /// A practice attempt: the sliders stay free during it, and no board, title or learning
    /// curve counts it (its level is stored as `practice`). Absent: a scored attempt, whose
    /// settings are fixed from its start to its end.
    #[serde(default)]
    pub practice: bool,
}

fn all_aids() -> tuohy_trainer::VisualAids {
    tuohy_trainer::VisualAids::ALL
}

fn default_flexion() -> f64 {
    0.5
}

fn default_blood() -> f64 {
    0.1
}

fn default_gauge() -> String {
    "18G".to_owned()
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self {
            false_lor: false,
            gauge: default_gauge(),
            tip: Tip::Beveled,
            seed: None,
            aids: all_aids(),
            spine_flexion: default_flexion(),
            interspace: tuohy_trainer::TargetInterspace::default(),
            approach: tuohy_trainer::Approach::default(),
            sex: None,
            blood_probability: default_blood(),
            practice: false,
        }
    }
}

/// The influence of each tissue property, each 0..1 (the sliders of section 6.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct InfluencesMsg {
    /// The restriction spring.
    pub stiffness: f64,
    /// Velocity damping.
    pub damping: f64,
    /// Friction on the skin at rest.
    pub static_friction: f64,
    /// Friction on the skin, moving.
    pub dynamic_friction: f64,
    /// How much of each layer's pop is kept.
    pub pop_through: f64,
    /// Shaft friction in the track, slow.
    pub punctured_static_friction: f64,
    /// Shaft friction in the track, moving.
    pub punctured_dynamic_friction: f64,
    /// The needle's bending term.
    pub bending: f64,
}

/// Everything a client may send.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    /// The first message: the protocol version the client speaks, what it wants to be, and how
    /// often it wants state frames.
    Hello {
        /// Must be [`VERSION`].
        version: u32,
        /// Control or watch.
        role: Role,
        /// State frames per second, 30 to 240 (default 120).
        #[serde(default)]
        rate_hz: Option<u32>,
    },
    /// Starts a session with a new patient (controller only).
    StartSession {
        /// The trainee's name or alias.
        trainee: String,
        /// The patient.
        patient: PatientSpec,
        /// The mode, such as `needle_insertion` (the trainer issue defines them).
        mode: String,
        /// Options.
        #[serde(default)]
        options: SessionOptions,
    },
    /// Ends the session (controller only).
    EndSession {},
    /// Changes the instrument.
    SetTool {
        /// The new one.
        tool: Tool,
    },
    /// Fits a full loss-of-resistance syringe or removes it (button 1's equivalent).
    SetSyringe {
        /// Fitted or not.
        fitted: bool,
        /// What the syringe fitted holds; absent: what the last one held (saline at first).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[ts(optional)]
        contents: Option<SyringeContents>,
    },
    /// Presses or releases the plunger (holding button 2's equivalent).
    SetPlunger {
        /// Pressed or not.
        pressed: bool,
        /// How hard the simulated thumb presses, 0 to 1 (a gamepad trigger's travel); absent: a
        /// full press.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[ts(optional)]
        press: Option<f64>,
    },
    /// Moves the sliders.
    SetInfluences {
        /// The new influences.
        influences: InfluencesMsg,
    },
    /// Marks the skin under the palpating finger (locating the L3-L4 interspace).
    Mark {},
    /// Turns the needle about its axis by this much, degrees, on top of the stylus's roll.
    RotateBevel {
        /// Signed, degrees (-180 to 180).
        deg: f64,
    },
    /// Pushes the catheter on through the needle.
    AdvanceCatheter {
        /// How far, mm (0 to 50).
        mm: f64,
    },
    /// Pulls the catheter back.
    WithdrawCatheter {
        /// How far, mm (0 to 50).
        mm: f64,
    },
    /// Removes the Tuohy needle over the catheter.
    RemoveNeedle {},
    /// Fixes the catheter to the skin.
    FixCatheter {},
    /// Where the simulated hand should hold the needle (keyboard, mouse, gamepad).
    HandTarget {
        /// Tip position, mm, patient frame.
        position_mm: Vec3,
        /// The needle's vertical angle, degrees.
        vertical_deg: f64,
        /// The needle's horizontal angle, degrees.
        horizontal_deg: f64,
        /// Buttons held: bit 0 button 1, bit 1 button 2.
        #[serde(default)]
        buttons: u8,
    },
}

/// The axial force and its parts, N (positive resists insertion).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema, TS)]
pub struct ForceParts {
    /// Their sum.
    pub axial_n: f64,
    /// Eq. (3), before a layer's puncture.
    pub stiffness_n: f64,
    /// Eq. (4), friction and cutting at a punctured front.
    pub cutting_friction_n: f64,
    /// The shaft's friction in the track.
    pub shaft_friction_n: f64,
    /// Velocity damping.
    pub damping_n: f64,
    /// Eq. (5)'s bending term.
    pub bending_n: f64,
}

/// The layer's stage at the tip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, TS)]
#[serde(rename_all = "snake_case")]
pub enum StageMsg {
    /// Before the layer's puncture.
    Pre,
    /// After it.
    Post,
}

/// What a loss-of-resistance syringe holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema, TS)]
#[serde(rename_all = "snake_case")]
pub enum SyringeContents {
    /// Saline: the plunger stands firm in a ligament.
    #[default]
    Saline,
    /// Air: it compresses, and the plunger bounces back when the thumb lets go.
    Air,
}

/// The fitted syringe in one tick: what the gauge shows and where the plunger is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct SyringeState {
    /// What it holds.
    pub contents: SyringeContents,
    /// The barrel's pressure above atmospheric, kPa: the gauge.
    pub pressure_kpa: f64,
    /// The plunger's travel into the barrel since the syringe was fitted, mm (negative: drawn
    /// back).
    pub plunger_mm: f64,
    /// The space in front of the plunger, mL.
    pub barrel_ml: f64,
    /// The contents' force on the thumb, N (the barrel's pressure times the plunger's area).
    pub force_n: f64,
    /// What has left through the needle since it was fitted, mL.
    pub injected_ml: f64,
}

/// One servo sample, as the HUD needs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct LiveSample {
    /// The servo tick (wraps after 49 days).
    pub tick: u32,
    /// When.
    pub time: Time,
    /// Whether the tip is under the skin.
    pub in_tissue: bool,
    /// The needle tip, mm.
    pub tip_mm: Vec3,
    /// The needle's direction (unit, hub to tip).
    pub direction: Vec3,
    /// Depth along the insertion axis, mm.
    pub depth_mm: f64,
    /// The deepest depth on this track, mm.
    pub front_mm: f64,
    /// The tissue at the tip (snake_case), or null outside.
    pub layer: Option<String>,
    /// Its stage.
    pub stage: StageMsg,
    /// The model's axial force and its parts.
    pub force: ForceParts,
    /// The model's force on the needle, N.
    pub model_force_n: Vec3,
    /// The force the device renders, N, device frame.
    pub rendered_force_n: Vec3,
    /// The needle's vertical angle, degrees (target 10-15).
    pub vertical_deg: f64,
    /// The needle's horizontal angle, degrees (target about 0).
    pub horizontal_deg: f64,
    /// The saline gauge, kPa, while the plunger is held; null otherwise.
    pub pressure_kpa: Option<f64>,
    /// Buttons held.
    pub buttons: u8,
    /// Whether the saline syringe is fitted.
    pub syringe_fitted: bool,
    /// Whether the plunger is pressed.
    pub plunger_pressed: bool,
    /// The syringe, while one is fitted (recordings made before the physical syringe have none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[ts(optional)]
    pub syringe: Option<SyringeState>,
    /// The instrument in hand.
    pub tool: Tool,
    /// The safety layer's gain (0 to 1).
    pub safety_gain: f64,
}

/// The samples since the previous frame, one column per quantity (for plots).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema, TS)]
pub struct SampleColumns {
    /// The first sample's time.
    pub t0: Time,
    /// Each sample's time after `t0`, ms.
    pub dt_ms: Vec<f32>,
    /// Depth, mm.
    pub depth_mm: Vec<f32>,
    /// Axial model force, N.
    pub force_n: Vec<f32>,
    /// Saline gauge, kPa (0 when the plunger is not held).
    pub pressure_kpa: Vec<f32>,
}

/// The servo loop's health.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema, TS)]
pub struct Health {
    /// Ticks since start.
    pub ticks: u32,
    /// Ticks later than 1.5 ms.
    pub late_ticks: u32,
    /// Samples the server had no room for.
    pub dropped_samples: u32,
    /// The tick period's 99th percentile, us.
    pub period_p99_us: f64,
    /// Events this client missed because it was slow (it then gets a fresh snapshot).
    pub events_lagged: u32,
    /// Whether the servo loop is running; false once it has stopped (the device failed, or a
    /// replay reached the recording's end).
    pub loop_running: bool,
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, TS)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The needle touched the skin.
    Contact,
    /// A layer was punctured.
    Puncture,
    /// The tip reached a layer.
    EnteredLayer,
    /// The tip entered the epidural space.
    LossOfResistance,
    /// The dura was punctured.
    DuralPuncture,
    /// The tip met bone.
    BoneContact,
    /// A false loss of resistance.
    FalseLossOfResistance,
    /// The needle left the skin.
    Exit,
    /// A session began.
    SessionStarted,
    /// A session ended.
    SessionEnded,
}

/// An event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct Event {
    /// What.
    pub kind: EventKind,
    /// When.
    pub time: Time,
    /// The depth, mm.
    pub depth_mm: f64,
    /// The layer concerned, if any.
    pub layer: Option<String>,
    /// A sentence for the log and the HUD.
    pub detail: String,
}

/// One layer of the patient's stack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS, utoipa::ToSchema)]
pub struct LayerMsg {
    /// snake_case name.
    pub name: String,
    /// Depth of its top, mm.
    pub top_mm: f64,
    /// Thickness, mm.
    pub thickness_mm: f64,
}

/// A patient as the model sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS, utoipa::ToSchema)]
pub struct PatientView {
    /// The measures.
    pub patient: PatientSpec,
    /// Eq. (2)'s scale factor.
    pub scale_factor: f64,
    /// Body-mass index, kg/m^2.
    pub bmi: f64,
    /// The scaled stack.
    pub layers: Vec<LayerMsg>,
    /// Skin to epidural space, mm.
    pub dse_mm: f64,
}

/// One run of a tissue along the needle's path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct TissueRun {
    /// The tissue (snake_case): a stack layer's name, `thoracolumbar_fascia` or
    /// `paraspinal_muscle`.
    pub tissue: String,
    /// Where along the path it begins, mm from the entry.
    pub start_mm: f64,
    /// Where it ends, mm from the entry.
    pub end_mm: f64,
}

/// The tissues along the current track's path, in the order met: the model's cast of the straight
/// line from the entry along the axis through the session's soft tissue (`tuohy_model::soft`).
/// Sent when a track starts and when the needle has turned since the last cast; the
/// cross-section draws it. Bone is not among them: it is the set-up's anatomy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct TissuePath {
    /// The sample it was cast at.
    pub time: Time,
    /// Where the track met the skin, mm.
    pub entry_mm: Vec3,
    /// The axis it was cast along (unit, into the body).
    pub axis: Vec3,
    /// The runs, in order from the entry, each ending where the next begins.
    pub runs: Vec<TissueRun>,
}

/// How a session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, TS)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Still running.
    Running,
    /// Ended by the trainee.
    Ended,
    /// Ended by a lost controller or a shutdown.
    Interrupted,
}

/// The session in progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
pub struct SessionView {
    /// The session's number on this station.
    pub id: u32,
    /// Trainee.
    pub trainee: String,
    /// Mode.
    pub mode: String,
    /// Options.
    pub options: SessionOptions,
    /// The patient.
    pub patient: PatientView,
    /// When it started.
    pub started: Time,
    /// Where it stands.
    pub outcome: Outcome,
}

/// The device, as the welcome describes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS, utoipa::ToSchema)]
pub struct DeviceView {
    /// `sim`, `touch` or `replay`.
    pub backend: String,
    /// Model name.
    pub model: String,
    /// Serial number.
    pub serial: String,
    /// Nominal maximum force, N.
    pub nominal_max_force_n: f64,
    /// Continuous maximum force, N.
    pub max_continuous_force_n: f64,
    /// Maximum stable stiffness, N/mm.
    pub max_stiffness_n_per_mm: f64,
}

/// Everything the server sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, TS)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    /// The answer to a hello.
    Welcome {
        /// The protocol version.
        version: u32,
        /// The role granted.
        role: Role,
        /// The state frame rate granted, Hz.
        rate_hz: u32,
        /// The device.
        device: DeviceView,
    },
    /// The session so far, for a client that arrives mid-session (or after missing events).
    Snapshot {
        /// The session, if one is running.
        session: Option<SessionView>,
        /// Its events so far (the most recent 500).
        events: Vec<Event>,
        /// The trainer's state in the running session.
        trainer: Option<tuohy_trainer::TrainerState>,
        /// The patient's spine and markers in the running session.
        anatomy: Option<tuohy_trainer::Anatomy>,
    },
    /// A session started or ended (its outcome says which), sent to every client.
    Session {
        /// The session.
        session: SessionView,
        /// The patient's spine and markers.
        anatomy: Option<tuohy_trainer::Anatomy>,
    },
    /// What the trainer decided, with its state after it.
    Trainer {
        /// A challenge completed or failed, a new step, guidance or a warning.
        event: tuohy_trainer::TrainerEvent,
        /// The trainer's state.
        state: tuohy_trainer::TrainerState,
    },
    /// The trainer's state after a command that changed it without an event (a tool taken, a
    /// mark made, the bevel turned, the catheter moved).
    TrainerState {
        /// The trainer's state.
        state: tuohy_trainer::TrainerState,
    },
    /// The attempt's summary, when its session ends.
    Summary {
        /// The session.
        session: u32,
        /// Score, challenges, metrics, and the aids that were on.
        summary: tuohy_trainer::Summary,
        /// The trainee's titles and badges, this attempt included.
        status: tuohy_trainer::Status,
    },
    /// A state frame.
    State {
        /// The latest sample.
        sample: LiveSample,
        /// The samples since the previous frame.
        recent: SampleColumns,
        /// The loop's health.
        health: Health,
    },
    /// Something happened.
    Event {
        /// What.
        event: Event,
    },
    /// The tissues along the current track's path (a session with the model's spine only).
    TissuePath {
        /// The path.
        path: TissuePath,
    },
    /// A message was refused; the connection stays open.
    Error {
        /// A stable code: `bad_message`, `not_controller`, `bad_value`, `rate_limited`.
        code: String,
        /// What was wrong, in a sentence.
        message: String,
    },
}

/// WebSocket close codes the server uses, with their reasons.
pub mod close {
    /// The client speaks another protocol version.
    pub const UNSUPPORTED_VERSION: u16 = 4000;
    /// The first message was not a hello.
    pub const HELLO_EXPECTED: u16 = 4001;
    /// Control was asked for while another client has it.
    pub const CONTROL_TAKEN: u16 = 4002;
    /// Control was asked for from another machine.
    pub const CONTROL_NOT_LOCAL: u16 = 4003;
    /// Too many messages, messages too large, or no place left for another watcher.
    pub const LIMIT: u16 = 4004;
    /// The server is shutting down.
    pub const SHUTDOWN: u16 = 4005;
    /// The controlling client sent nothing (not even a pong) for 2 s: control is released.
    pub const SILENT: u16 = 4006;
}

/// The first line of every generated TypeScript file.
const GENERATED: &str =
    "// Generated from gateway/crates/protocol by scripts/gen-schema. Do not edit.\n\n";

/// The generated files: `(path under shared-schema/, content)`.
pub fn generate() -> Vec<(&'static str, String)> {
    let schema = |s: schemars::Schema| serde_json::to_string_pretty(&s).unwrap_or_default() + "\n";
    // JSON numbers: 64-bit integers arrive as numbers (exact up to 2^53: scores, nanoseconds
    // for 104 days), not as the BigInts ts-rs assumes by default.
    let cfg = ts_rs::Config::default().with_large_int("number");
    let mut ts = String::from(GENERATED);
    let decls = [
        Time::decl(&cfg),
        Role::decl(&cfg),
        Tool::decl(&cfg),
        tuohy_trainer::VisualAids::decl(&cfg),
        tuohy_trainer::Mode::decl(&cfg),
        tuohy_trainer::ProcedureStep::decl(&cfg),
        tuohy_trainer::ChallengeView::decl(&cfg),
        tuohy_trainer::CatheterView::decl(&cfg),
        tuohy_trainer::TrainerState::decl(&cfg),
        tuohy_trainer::Warning::decl(&cfg),
        tuohy_trainer::TrainerEvent::decl(&cfg),
        tuohy_trainer::Outcome::decl(&cfg),
        tuohy_trainer::ChallengeResult::decl(&cfg),
        tuohy_trainer::PatientPreset::decl(&cfg),
        tuohy_trainer::TargetInterspace::decl(&cfg),
        tuohy_trainer::Approach::decl(&cfg),
        tuohy_trainer::Sex::decl(&cfg),
        tuohy_trainer::Difficulty::decl(&cfg),
        tuohy_trainer::Probing::decl(&cfg),
        tuohy_trainer::PressureCheck::decl(&cfg),
        tuohy_trainer::Metrics::decl(&cfg),
        tuohy_trainer::Summary::decl(&cfg),
        tuohy_trainer::Badge::decl(&cfg),
        tuohy_trainer::status::Earned::decl(&cfg),
        tuohy_trainer::status::Record::decl(&cfg),
        tuohy_trainer::status::NextTitle::decl(&cfg),
        tuohy_trainer::Status::decl(&cfg),
        tuohy_trainer::anatomy::Interspace::decl(&cfg),
        tuohy_trainer::anatomy::SpinousProcess::decl(&cfg),
        tuohy_trainer::anatomy::Marker::decl(&cfg),
        tuohy_trainer::Bone::decl(&cfg),
        tuohy_trainer::BoneShape::decl(&cfg),
        tuohy_trainer::BonePiece::decl(&cfg),
        tuohy_trainer::Anatomy::decl(&cfg),
        PatientSpec::decl(&cfg),
        Tip::decl(&cfg),
        SessionOptions::decl(&cfg),
        InfluencesMsg::decl(&cfg),
        ClientMessage::decl(&cfg),
        ForceParts::decl(&cfg),
        StageMsg::decl(&cfg),
        SyringeContents::decl(&cfg),
        SyringeState::decl(&cfg),
        LiveSample::decl(&cfg),
        SampleColumns::decl(&cfg),
        Health::decl(&cfg),
        EventKind::decl(&cfg),
        Event::decl(&cfg),
        LayerMsg::decl(&cfg),
        PatientView::decl(&cfg),
        TissueRun::decl(&cfg),
        TissuePath::decl(&cfg),
        Outcome::decl(&cfg),
        SessionView::decl(&cfg),
        DeviceView::decl(&cfg),
        ServerMessage::decl(&cfg),
    ];
    for d in decls {
        ts.push_str("export ");
        ts.push_str(&d);
        ts.push_str("\n\n");
    }
    ts.push_str(&format!("export const PROTOCOL_VERSION = {VERSION};\n"));
    vec![
        (
            "client-message.schema.json",
            schema(schemars::schema_for!(ClientMessage)),
        ),
        (
            "server-message.schema.json",
            schema(schemars::schema_for!(ServerMessage)),
        ),
        ("ts/protocol.ts", ts),
        ("ts/api.ts", api::typescript(&cfg)),
    ]
}
