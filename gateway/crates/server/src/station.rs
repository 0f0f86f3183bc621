//! The station: the device, the servo loop, and the async side's view of them.
//!
//! The loop's rings are drained by a pump thread every millisecond: each sample goes into a short ring
//! of recent samples (for the plots), its events into a broadcast channel and the session's
//! event log, and the newest sample into a latest-value channel (a slow client skips to the
//! newest state). Commands from the controlling client reach the loop through its command ring.
//! Nothing here ever waits on the servo thread, and the servo thread never waits on anything here.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use tokio::sync::{broadcast, watch};
use tuohy_haptics::device::{DeviceCommand, DeviceFacts, round_to};
use tuohy_haptics::servo::{
    ArmSwitch, Command, Sample, Servo, ServoChannels, ServoConfig, ServoThread, StopReason,
    ThreadOptions,
};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_haptics::stats::LoopStats;
use tuohy_haptics::{Device, clock::MonotonicClock};
use tuohy_model::{
    Events, Influences, Model, ModelConfig, Needle, NeedleAngles, Params, Patient, ScaledStack,
    Stage, Terms, TipType,
};
use tuohy_protocol as proto;

use crate::config::{Config, DeviceChoice, SyringeChoice};
use crate::tissue_path::TissuePathCaster;

/// How many recent samples each published snapshot carries for the plots (250 ms at 1 kHz:
/// a client at 30 Hz needs 34).
const WINDOW: usize = 250;
/// How many of a session's events are kept for a late client's snapshot.
const SNAPSHOT_EVENTS: usize = 500;

/// A sample's plot values, with its sequence number.
#[derive(Debug, Clone, Copy)]
struct Point {
    seq: u64,
    t_ns: u64,
    depth_mm: f32,
    force_n: f32,
    pressure_kpa: f32,
}

/// The newest sample, already encoded for the wire, and the samples just before it.
#[derive(Debug)]
pub struct Latest {
    /// Its tick.
    pub tick: u32,
    /// The sample as JSON ([`proto::LiveSample`]).
    pub json: String,
    /// Its sequence number (every sample the pump has seen, counted).
    pub seq: u64,
    /// Whether the needle was in the patient.
    pub in_tissue: bool,
    /// The last [`WINDOW`] samples' plot values, oldest first, ending with this one.
    recent: Arc<[Point]>,
}

impl Latest {
    /// The samples after `after_seq` (those still in the window), as columns, and the newest
    /// sequence number. Lock-free: the window is this snapshot's own.
    pub fn recent_since(&self, after_seq: u64) -> (proto::SampleColumns, u64) {
        let mut cols = proto::SampleColumns::default();
        let first = self.recent.partition_point(|p| p.seq <= after_seq);
        let Some(p0) = self.recent.get(first) else {
            return (cols, after_seq.max(self.seq));
        };
        cols.t0 = proto::Time::from_ns(p0.t_ns);
        for p in &self.recent[first..] {
            cols.dt_ms.push(((p.t_ns - p0.t_ns) as f64 * 1e-6) as f32);
            cols.depth_mm.push(p.depth_mm);
            cols.force_n.push(p.force_n);
            cols.pressure_kpa.push(p.pressure_kpa);
        }
        (cols, self.seq)
    }
}

/// How the model's event bits read on the wire.
const EVENT_KINDS: [(u32, proto::EventKind, &str); 8] = [
    (
        Events::CONTACT,
        proto::EventKind::Contact,
        "the needle touched the skin",
    ),
    (
        Events::PUNCTURE,
        proto::EventKind::Puncture,
        "a layer was punctured",
    ),
    (
        Events::ENTERED_LAYER,
        proto::EventKind::EnteredLayer,
        "the tip reached a new layer",
    ),
    (
        Events::LOSS_OF_RESISTANCE,
        proto::EventKind::LossOfResistance,
        "the tip entered the epidural space",
    ),
    (
        Events::DURAL_PUNCTURE,
        proto::EventKind::DuralPuncture,
        "the dura was punctured",
    ),
    (
        Events::BONE_CONTACT,
        proto::EventKind::BoneContact,
        "the tip met bone",
    ),
    (
        Events::FALSE_LOR,
        proto::EventKind::FalseLossOfResistance,
        "a false loss of resistance",
    ),
    (
        Events::EXIT,
        proto::EventKind::Exit,
        "the needle left the skin",
    ),
];

/// The session in progress and its events.
#[derive(Debug, Default)]
struct Sessions {
    current: Option<proto::SessionView>,
    events: VecDeque<proto::Event>,
}

/// A refusal of a client's request, with a stable code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct Refusal {
    /// `bad_value`, `busy`, `no_session`.
    pub code: &'static str,
    /// A sentence.
    pub message: String,
}

impl Refusal {
    fn bad(message: impl Into<String>) -> Self {
        Self {
            code: "bad_value",
            message: message.into(),
        }
    }
}

/// The recording of the session in progress: its thread and the channel that feeds it.
struct Recording {
    /// The station's count of samples the recorder had no room for, when this one began.
    dropped_before: u64,
    tx: std::sync::mpsc::SyncSender<RecMsg>,
    thread: std::thread::JoinHandle<Result<std::path::PathBuf, crate::recording::RecordError>>,
}

/// What the recorder thread is given.
enum RecMsg {
    Sample(Box<Sample>),
    Event(proto::Event),
    Command(crate::recording::CommandRecord),
    Trainer(u64, tuohy_trainer::TrainerEvent),
    TissuePath(proto::TissuePath),
    /// The attempt has ended: no more samples belong to this recording.
    EndOfSamples,
}

/// What the pump's trainer is told. The trainer lives on the pump thread and sees the samples
/// and the trainee's commands in one order, which the recording keeps: a replay gives the same
/// events, score and metrics.
enum TrainerMsg {
    /// A new attempt, for the samples of model `generation`.
    Start {
        trainer: Box<tuohy_trainer::Trainer>,
        session: u32,
        generation: u32,
        /// The tissues along the needle's path, where the session's model has a spine.
        path: Option<Box<TissuePathCaster>>,
    },
    /// A trainee's command: applied before the next sample (live), or before the first sample
    /// at or after `at_ns` (a replay, at the recorded point).
    Command {
        command: tuohy_trainer::Command,
        record: crate::recording::CommandRecord,
        at_ns: Option<u64>,
    },
    /// The attempt of `session` ends: its summary, once the samples so far are in.
    Finish {
        session: u32,
        reply: std::sync::mpsc::SyncSender<Option<tuohy_trainer::Summary>>,
    },
}

/// The attempt the pump is following.
struct Attempt {
    trainer: Box<tuohy_trainer::Trainer>,
    session: u32,
    generation: u32,
    pending: Vec<(
        tuohy_trainer::Command,
        crate::recording::CommandRecord,
        Option<u64>,
    )>,
    events: Vec<tuohy_trainer::TrainerEvent>,
    /// Casts the needle's path for the cross-section (none without the model's spine).
    path: Option<Box<TissuePathCaster>>,
}

/// The trainer's view for late clients: its state and the patient's anatomy.
#[derive(Debug, Clone)]
struct TrainerView {
    session: u32,
    state: tuohy_trainer::TrainerState,
    anatomy: tuohy_trainer::Anatomy,
    /// The last `tissue_path` message sent, as JSON.
    path: Option<Arc<str>>,
}

/// The probe a session's start writes to its recordings' folder, bytes: an attempt needs room.
const PROBE_BYTES: usize = 64 * 1024;

/// How many messages may wait for the recorder (4 s of samples).
const RECORDER_QUEUE: usize = 4096;

/// Where the station's loop runs.
enum Runner {
    /// Our own thread (sim, replay).
    Thread(ServoThread),
    /// OpenHaptics' scheduler (touch), and why the tick stopped it, if it did.
    Touch(
        Box<tuohy_haptics::touch::RunningTouch>,
        Arc<std::sync::OnceLock<StopReason>>,
    ),
}

/// A device, opened.
enum Opened {
    Own(Box<dyn Device>),
    /// A Touch, and the syringe's second Touch if there is one.
    Touch(
        Box<tuohy_haptics::touch::TouchDevice>,
        Option<Box<tuohy_haptics::touch::TouchDevice>>,
    ),
    Replay(Box<tuohy_haptics::replay::ReplayDevice>),
}

/// What a replay plays: the recorded session, its parameters and its device input.
struct Replaying {
    setup: crate::recording::Setup,
    params: Arc<Params>,
    frames: Vec<tuohy_haptics::replay::ReplayFrame>,
    /// Every recorded tick's model force, gauge pressure and depth, as recorded, to compare the
    /// replay against.
    expected: Vec<Expected>,
    /// Whether the recording holds the physical syringe's state.
    syringe_recorded: bool,
    /// The recorded commands.
    commands: Vec<crate::recording::CommandRecord>,
}

/// What a replayed tick must reproduce.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
struct Expected {
    model_force_n: [f64; 3],
    pressure_kpa: Option<f64>,
    depth_mm: f64,
    /// The physical syringe, while fitted (absent from recordings made before it).
    #[serde(default)]
    syringe: Option<proto::SyringeState>,
}

/// A replay's progress and its agreement with the recording, tick by tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct ReplayStatus {
    /// The recording's session.
    pub session: u32,
    /// Ticks the recording holds.
    pub recorded_ticks: u64,
    /// Ticks replayed so far.
    pub replayed_ticks: u64,
    /// Replayed ticks whose model force, gauge pressure or depth differs from the recorded one
    /// (0 unless the model or its parameters changed since the recording).
    pub mismatched_ticks: u64,
    /// The first of them, if any.
    pub first_mismatch: Option<u64>,
}

/// The replay's check, shared with the pump.
struct ReplayCheck {
    session: u32,
    expected: Vec<Expected>,
    /// Whether the recording holds the physical syringe's state (made since it was added).
    syringe_recorded: bool,
    replayed: std::sync::atomic::AtomicU64,
    mismatched: std::sync::atomic::AtomicU64,
    first_mismatch: std::sync::atomic::AtomicU64,
}

impl ReplayCheck {
    /// Compares the next replayed sample with the recorded one (the pump, in order).
    fn check(&self, s: &Sample) {
        let i = self.replayed.fetch_add(1, Ordering::Relaxed);
        let f = s.model.force_n;
        let got = Expected {
            model_force_n: [f.x, f.y, f.z].map(|v| round_to(v, FORCE_STEP_N)),
            pressure_kpa: s
                .plunger_pressed
                .then(|| round_to(s.model.pressure_kpa, PRESSURE_STEP_KPA)),
            depth_mm: round_to(s.model.depth_mm, LENGTH_STEP_MM),
            // A recording made before the physical syringe has none to agree with.
            syringe: syringe_state(s).filter(|_| self.syringe_recorded),
        };
        if usize::try_from(i).ok().and_then(|i| self.expected.get(i)) != Some(&got) {
            self.mismatched.fetch_add(1, Ordering::Relaxed);
            let _first = self.first_mismatch.compare_exchange(
                u64::MAX,
                i,
                Ordering::Relaxed,
                Ordering::Relaxed,
            );
        }
    }

    fn status(&self) -> ReplayStatus {
        let first = self.first_mismatch.load(Ordering::Relaxed);
        ReplayStatus {
            session: self.session,
            recorded_ticks: self.expected.len() as u64,
            replayed_ticks: self.replayed.load(Ordering::Relaxed),
            mismatched_ticks: self.mismatched.load(Ordering::Relaxed),
            first_mismatch: (first != u64::MAX).then_some(first),
        }
    }
}

/// A device as the welcome and the recordings describe it.
fn view_of(f: &DeviceFacts) -> proto::DeviceView {
    proto::DeviceView {
        backend: f.backend.to_owned(),
        model: f.model.clone(),
        serial: f.serial.clone(),
        nominal_max_force_n: f.nominal_max_force_n,
        max_continuous_force_n: f.max_continuous_force_n,
        max_stiffness_n_per_mm: f.max_stiffness_n_per_mm,
    }
}

/// A recorded device's facts: the limits its view keeps, a Touch's for the rest.
fn facts_of(d: &proto::DeviceView) -> DeviceFacts {
    DeviceFacts {
        model: d.model.clone(),
        serial: d.serial.clone(),
        nominal_max_force_n: d.nominal_max_force_n,
        max_continuous_force_n: d.max_continuous_force_n,
        max_stiffness_n_per_mm: d.max_stiffness_n_per_mm,
        ..SimDevice::touch_like_facts()
    }
}

/// The resolution of forces in samples, N (the Touch renders about 1 mN: its force's DAC steps).
const FORCE_STEP_N: f64 = 1e-3;
/// The resolution of lengths in samples, mm (the Touch resolves about 55 um).
const LENGTH_STEP_MM: f64 = 1e-3;
/// The resolution of pressures in samples, kPa.
const PRESSURE_STEP_KPA: f64 = 1e-3;

impl Replaying {
    fn load(path: &std::path::Path) -> anyhow_like::Result<Self> {
        let rec = crate::recording::read(path).map_err(|e| anyhow_like::msg(e.to_string()))?;
        if rec.inputs.is_empty() {
            return Err(anyhow_like::msg(format!(
                "{} has no device input to replay (no /tuohy/input messages)",
                path.display()
            )));
        }
        if !rec.finished {
            tracing::warn!(path = %path.display(), ticks = rec.inputs.len(), "the recording was not finished (a crashed session): replaying what it holds");
        }
        let params = Params::from_files(&rec.setup.parameter_files).map_err(|e| {
            anyhow_like::msg(format!(
                "{}: the recorded parameter files do not parse: {e}",
                path.display()
            ))
        })?;
        let mut expected = Vec::with_capacity(rec.samples.len());
        for (i, data) in rec.samples.iter().enumerate() {
            let f: Expected = serde_json::from_slice(&data.json).map_err(|e| {
                anyhow_like::msg(format!(
                    "{}: sample {i} does not decode: {e}",
                    path.display()
                ))
            })?;
            expected.push(f);
        }
        let ticks = rec.inputs.len().min(expected.len());
        expected.truncate(ticks);
        let syringe_recorded = rec.setup.records_syringe;
        let frames = rec.inputs[..ticks]
            .iter()
            .map(crate::recording::DeviceInput::frame)
            .collect();
        Ok(Self {
            setup: rec.setup,
            params: Arc::new(params),
            frames,
            expected,
            syringe_recorded,
            commands: rec.commands,
        })
    }

    /// The recorded device's facts (the limits the session ran with).
    fn facts(&self) -> DeviceFacts {
        facts_of(&self.setup.device)
    }

    /// The session's model, built as the session built it.
    fn model(&self, stiffness: f64) -> anyhow_like::Result<Model> {
        let s = &self.setup.session;
        let p = &s.patient.patient;
        let patient = Patient::new(p.weight_kg, p.height_m, p.age_years)
            .map_err(|e| anyhow_like::msg(e.to_string()))?;
        let needle = Needle::from_gauge(
            &self.params.needles,
            tip_type(s.options.tip),
            &s.options.gauge,
        )
        .map_err(|e| anyhow_like::msg(e.to_string()))?;
        let seed = s
            .options
            .seed
            .ok_or_else(|| anyhow_like::msg("the recording has no pressure seed".into()))?;
        model_for(
            &self.params,
            &patient,
            needle,
            u64::from(seed),
            s.options.false_lor,
            stiffness,
            s.options.spine_flexion,
        )
        .map_err(|e| anyhow_like::msg(e.message))
    }
}

/// The plausible range of a patient's body-mass index, kg/m^2. Each measure within its own
/// range can still make an impossible body (30 kg at 2.2 m is a BMI of 6, 250 kg at 1.2 m one
/// of 174, with a skin-to-epidural distance beyond the device's reach).
pub const BMI_RANGE: std::ops::RangeInclusive<f64> = 15.0..=60.0;

/// A patient from the client's or the configuration's measures: each within the model's range,
/// and their BMI within [`BMI_RANGE`]; else a sentence.
pub fn plausible_patient(weight_kg: f64, height_m: f64, age_years: f64) -> Result<Patient, String> {
    let p = Patient::new(weight_kg, height_m, age_years).map_err(|e| e.to_string())?;
    let bmi = p.bmi();
    if !BMI_RANGE.contains(&bmi) {
        return Err(format!(
            "a BMI of {bmi:.1} ({weight_kg} kg at {height_m} m) is outside the plausible range {}-{} kg/m^2",
            BMI_RANGE.start(),
            BMI_RANGE.end()
        ));
    }
    Ok(p)
}

/// The trainer's mode from a session's `mode`.
fn parse_mode(mode: &str) -> Result<tuohy_trainer::Mode, Refusal> {
    serde_json::from_value(serde_json::Value::String(mode.to_owned())).map_err(|_| {
        Refusal::bad(format!(
            "mode `{mode}` is not one of tutorial, local_anaesthesia, needle_insertion, full_procedure"
        ))
    })
}

fn patient_of(p: &proto::PatientSpec) -> anyhow_like::Result<Patient> {
    Patient::new(p.weight_kg, p.height_m, p.age_years).map_err(|e| anyhow_like::msg(e.to_string()))
}

/// The trainer's set-up from a session's patient and options.
fn trainer_config(
    mode: tuohy_trainer::Mode,
    patient: &proto::PatientSpec,
    o: &proto::SessionOptions,
    patient_from_device: UnitQuaternion<f64>,
) -> tuohy_trainer::TrainerConfig {
    tuohy_trainer::TrainerConfig {
        mode,
        difficulty: tuohy_trainer::Difficulty {
            // The patient itself is the session's; the preset names it if it is one.
            patient: tuohy_trainer::PatientPreset::of(
                patient.weight_kg,
                patient.height_m,
                patient.age_years,
            ),
            spine_flexion: o.spine_flexion,
            interspace: o.interspace,
            approach: o.approach,
            sex: o.sex,
            aids: o.aids,
            false_lor: o.false_lor,
            blood_probability: o.blood_probability,
        },
        seed: u64::from(o.seed.unwrap_or(0)),
        patient_from_device,
    }
}

/// The trainer's part of a client's message, if it has one.
fn trainer_command(m: &proto::ClientMessage) -> Option<tuohy_trainer::Command> {
    use proto::ClientMessage as M;
    use tuohy_trainer::Command as C;
    Some(match *m {
        M::SetTool { tool } => C::SetTool { tool },
        M::SetSyringe { fitted, .. } => C::SetSyringe { fitted },
        M::SetPlunger { pressed, .. } => C::SetPlunger { pressed },
        M::Mark {} => C::Mark,
        M::RotateBevel { deg } => C::RotateBevel { deg },
        M::AdvanceCatheter { mm } => C::AdvanceCatheter { mm },
        M::WithdrawCatheter { mm } => C::WithdrawCatheter { mm },
        M::RemoveNeedle {} => C::RemoveNeedle,
        M::FixCatheter {} => C::FixCatheter,
        _ => return None,
    })
}

/// A replay's attempt: the recorded session's trainer, fed the recorded commands at their
/// recorded points. Sent before the loop starts, so that the trainer sees the first tick.
fn start_replay_attempt(
    r: &Replaying,
    catalogue: &tuohy_trainer::Catalogue,
    patient_from_device: UnitQuaternion<f64>,
    tx: &std::sync::mpsc::Sender<TrainerMsg>,
) -> anyhow_like::Result<()> {
    let s = &r.setup.session;
    let Ok(mode) = parse_mode(&s.mode) else {
        return Ok(()); // a mode the trainer does not know: replay the loop alone
    };
    let stack = ScaledStack::for_patient(&r.params.stack, &patient_of(&s.patient.patient)?);
    let spine = r
        .params
        .session_spine(
            &stack,
            s.options.spine_flexion,
            u64::from(s.options.seed.unwrap_or(0)),
        )
        .map_err(|e| anyhow_like::msg(e.to_string()))?;
    let trainer = tuohy_trainer::Trainer::new(
        trainer_config(mode, &s.patient.patient, &s.options, patient_from_device),
        catalogue,
        &stack,
        spine.as_ref(),
    )
    .map_err(|e| anyhow_like::msg(e.to_string()))?;
    let path = spine.as_ref().map(|spine| {
        let names = tuohy_model::soft::tissue_names(&r.params.stack);
        Box::new(TissuePathCaster::new(spine, names, stack_bottom_mm(&stack)))
    });
    let _sent = tx
        .send(TrainerMsg::Start {
            trainer: Box::new(trainer),
            session: s.id,
            generation: 0,
            path,
        })
        .is_ok();
    for record in &r.commands {
        if let Some(command) = trainer_command(&record.command) {
            let _sent = tx
                .send(TrainerMsg::Command {
                    command,
                    record: record.clone(),
                    at_ns: Some(record.time.as_ns()),
                })
                .is_ok();
        }
    }
    Ok(())
}

/// The bottom of a patient's scaled stack, mm.
fn stack_bottom_mm(stack: &ScaledStack) -> f64 {
    stack.layers.last().map_or(0.0, |l| l.bottom_mm())
}

fn tip_type(t: proto::Tip) -> TipType {
    match t {
        proto::Tip::Beveled => TipType::Beveled,
        proto::Tip::Coned => TipType::Coned,
        proto::Tip::Triangular => TipType::Triangular,
    }
}

/// The station, shared by every connection.
pub struct Station {
    /// The second device holding the syringe's plunger, as the recordings describe it.
    syringe_view: Option<proto::DeviceView>,
    params: Arc<Params>,
    facts: DeviceFacts,
    commands: Mutex<rtrb::Producer<Command>>,
    arm: ArmSwitch,
    models: Mutex<rtrb::Producer<Box<Model>>>,
    /// New patients' backs for palpation, to the loop with their models.
    surfaces: Mutex<rtrb::Producer<Box<dyn tuohy_haptics::servo::Surface>>>,
    stats: Arc<LoopStats>,
    latest: watch::Sender<Option<Arc<Latest>>>,
    health: RwLock<proto::Health>,
    events: broadcast::Sender<proto::Event>,
    sessions: Mutex<Sessions>,
    /// The controlling client's id (0: none).
    controller: Mutex<u64>,
    tool: AtomicU8,
    layer_names: Vec<String>,
    servo_config: ServoConfig,
    pump_stop: Arc<AtomicBool>,
    runner: Mutex<Option<Runner>>,
    pump: Mutex<Option<std::thread::JoinHandle<()>>>,
    started_ns: u64,
    sessions_started: AtomicU32,
    /// Table 15's challenges and the modes.
    catalogue: tuohy_trainer::Catalogue,
    /// To the pump's trainer.
    trainer_tx: std::sync::mpsc::Sender<TrainerMsg>,
    /// The pump's end, until the pump takes it.
    trainer_rx: Mutex<Option<std::sync::mpsc::Receiver<TrainerMsg>>>,
    /// The running attempt's trainer state and anatomy (for snapshots).
    trainer_view: RwLock<Option<TrainerView>>,
    /// Messages for every client besides samples and events (session, trainer, summary), as JSON.
    notices: broadcast::Sender<Arc<str>>,
    /// The replay's own attempt summary, once the recording has been played to its end.
    replay_summary: Mutex<Option<tuohy_trainer::Summary>>,
    /// The recorded session a replay station plays (it takes no commands).
    replaying: Option<proto::SessionView>,
    /// The replay's tick-by-tick comparison with the recording.
    replay_check: Option<ReplayCheck>,
    /// Models sent to the loop: the generation the next session's samples carry.
    models_pushed: AtomicU32,
    /// Where recordings go.
    recordings_dir: std::path::PathBuf,
    /// The session store.
    store: Box<dyn crate::store::SessionStore>,
    /// The feed of the recording in progress (read by the pump once a pass).
    recording_tx: RwLock<Option<std::sync::mpsc::SyncSender<RecMsg>>>,
    recording: Mutex<Option<Recording>>,
    /// Recorder threads finishing their files; joined at shutdown.
    finishing: Mutex<Vec<std::thread::JoinHandle<()>>>,
    /// Samples the recorder had no room for (must stay 0).
    recorder_dropped: std::sync::atomic::AtomicU64,
    /// This station, for the threads it starts.
    this: std::sync::OnceLock<std::sync::Weak<Station>>,
    /// Why the station is degraded (health says so), if it is: the last recording that failed.
    problem: Mutex<Option<String>>,
    /// The force was cut because a recording failed; the next session that records re-arms it.
    disarmed_for_recording: AtomicBool,
}

fn model_for(
    params: &Params,
    patient: &Patient,
    needle: Needle,
    seed: u64,
    false_lor: bool,
    stiffness: f64,
    spine_flexion: f64,
) -> Result<Model, Refusal> {
    let stack = ScaledStack::for_patient(&params.stack, patient);
    let spine = params
        .session_spine(&stack, spine_flexion, seed)
        .map_err(|e| Refusal::bad(e.to_string()))?;
    let config = ModelConfig {
        needle,
        influences: Influences::default(),
        terms: Terms::ALL,
        seed,
        false_lor,
        max_stable_stiffness_n_per_mm: stiffness,
    };
    let model = Model::training(params, stack, config).map_err(|e| Refusal::bad(e.to_string()))?;
    Ok(match spine {
        Some(spine) => model.with_spine(spine),
        None => model,
    })
}

/// The model's view of a patient, for the wire.
pub fn patient_view(params: &Params, patient: &Patient) -> proto::PatientView {
    let stack = ScaledStack::for_patient(&params.stack, patient);
    proto::PatientView {
        patient: proto::PatientSpec {
            weight_kg: patient.weight_kg(),
            height_m: patient.height_m(),
            age_years: patient.age_years(),
        },
        scale_factor: stack.scale_factor,
        bmi: patient.bmi(),
        layers: stack
            .layers
            .iter()
            .map(|l| proto::LayerMsg {
                name: l.name.clone(),
                top_mm: l.top_mm,
                thickness_mm: l.thickness_mm,
            })
            .collect(),
        dse_mm: stack.dse_mm(),
    }
}

const TOOLS: [proto::Tool; 5] = [
    proto::Tool::Tuohy,
    proto::Tool::AnaestheticSyringe,
    proto::Tool::Swab,
    proto::Tool::Palpation,
    proto::Tool::Catheter,
];

fn tool_code(t: proto::Tool) -> u8 {
    TOOLS.iter().position(|x| *x == t).unwrap_or(0) as u8
}

fn tool_of(code: u8) -> proto::Tool {
    TOOLS.get(usize::from(code)).copied().unwrap_or_default()
}

impl Station {
    /// Opens the device, builds the idle patient's model and starts the loop and the pump.
    pub fn start(params: Arc<Params>, config: &Config) -> anyhow_like::Result<Arc<Self>> {
        let mut replaying = None;
        let device = match config
            .device()
            .map_err(|e| anyhow_like::msg(e.to_string()))?
        {
            DeviceChoice::Sim => Opened::Own(Box::new(SimDevice::new(HandParams::default()))),
            DeviceChoice::SimDemo => {
                let p = &config.idle_patient;
                let idle = Patient::new(p.weight_kg, p.height_m, p.age_years)
                    .map_err(|e| anyhow_like::msg(e.to_string()))?;
                let depth = ScaledStack::for_patient(&params.stack, &idle).dse_mm() + 4.0;
                let angles = NeedleAngles {
                    vertical_deg: 12.0,
                    horizontal_deg: 0.0,
                };
                Opened::Own(Box::new(SimDevice::scripted(
                    HandParams::default(),
                    Script::insertion(Vector3::zeros(), angles, depth, 10.0, 0.5).repeated(),
                )))
            }
            DeviceChoice::Touch => {
                let path = (!config.station.libhd.is_empty())
                    .then(|| std::path::PathBuf::from(&config.station.libhd));
                let fix = "run `tuohy doctor` to see what to fix";
                let lib = tuohy_haptics::touch::HdLibrary::load(path.as_deref())
                    .map_err(|e| anyhow_like::msg(format!("{e}; {fix}")))?;
                let dev = tuohy_haptics::touch::TouchDevice::open(lib, None)
                    .map_err(|e| anyhow_like::msg(format!("{e}; {fix}")))?;
                let syringe = match config
                    .syringe()
                    .map_err(|e| anyhow_like::msg(e.to_string()))?
                {
                    Some(SyringeChoice::Touch(name)) => {
                        Some(Box::new(dev.open_another(&name).map_err(|e| {
                            anyhow_like::msg(format!("the syringe's Touch `{name}`: {e}; {fix}"))
                        })?))
                    }
                    None => None,
                };
                Opened::Touch(Box::new(dev), syringe)
            }
            DeviceChoice::Replay(path) => {
                let mut r = Replaying::load(&path)?;
                // The frames go to the device, the expected ticks to the check: neither is copied.
                let frames = std::mem::take(&mut r.frames);
                let device = tuohy_haptics::replay::ReplayDevice::new(r.facts(), frames);
                replaying = Some(r);
                Opened::Replay(Box::new(device))
            }
        };
        // The second device that holds the syringe's plunger, where there is one.
        let syringe_view = match &device {
            Opened::Touch(_, Some(syringe)) => Some(view_of(syringe.facts())),
            _ => replaying
                .as_ref()
                .and_then(|r| r.setup.syringe_device.clone()),
        };
        let facts = match &device {
            Opened::Own(d) => d.facts().clone(),
            Opened::Touch(d, _) => d.facts().clone(),
            Opened::Replay(d) => d.facts().clone(),
        };
        // A replay runs with the recorded parameters and motion scale.
        let params = replaying.as_ref().map_or(params, |r| Arc::clone(&r.params));
        let scale = replaying
            .as_ref()
            .map_or(config.servo.motion_scale, |r| r.setup.motion_scale);
        let servo_config = ServoConfig {
            patient_from_device: nalgebra::Similarity3::from_scaling(scale),
            start_armed: false,
            ..ServoConfig::default()
        };
        let p = &config.idle_patient;
        let idle = Patient::new(p.weight_kg, p.height_m, p.age_years)
            .map_err(|e| anyhow_like::msg(e.to_string()))?;
        let needle = Needle::from_gauge(&params.needles, TipType::Beveled, "18G")
            .map_err(|e| anyhow_like::msg(e.to_string()))?;
        let stiffness = servo_config.model_stiffness_limit_n_per_mm(facts.max_stiffness_n_per_mm);
        let model = match &replaying {
            Some(r) => r.model(stiffness)?,
            None => model_for(&params, &idle, needle, 1, false, stiffness, 0.5)
                .map_err(|e| anyhow_like::msg(e.message))?,
        };
        let options = ThreadOptions {
            realtime_priority: (config.servo.realtime_priority > 0)
                .then_some(config.servo.realtime_priority),
            cpu: usize::try_from(config.servo.cpu).ok(),
        };
        let servo_error = |e: tuohy_haptics::servo::ServoError| anyhow_like::msg(e.to_string());
        let thread_error =
            |e: std::io::Error| anyhow_like::msg(format!("cannot start the servo thread: {e}"));
        let catalogue = tuohy_trainer::Catalogue::builtin();
        let (trainer_tx, trainer_rx) = std::sync::mpsc::channel();
        if let Some(r) = &replaying {
            start_replay_attempt(
                r,
                &catalogue,
                servo_config.patient_from_device.isometry.rotation,
                &trainer_tx,
            )?;
        }
        let (runner, channels) = match device {
            Opened::Replay(device) => {
                // The replay's clock is the recording's: the model steps by the recorded periods.
                let (mut servo, mut channels) =
                    Servo::new(device.clock(), model, &facts, servo_config).map_err(servo_error)?;
                if let Some(t) = device.previous_tick_ns() {
                    servo.continue_from(t);
                }
                // A second device held the plunger: its recorded frames, through its coupling.
                if let Some(view) = &syringe_view {
                    servo.hold_syringe_with(&facts_of(view));
                }
                // The recorded patient's back, for the ticks the trainee palpated.
                if let Some(r) = &replaying {
                    let o = &r.setup.session;
                    let stack =
                        ScaledStack::for_patient(&params.stack, &patient_of(&o.patient.patient)?);
                    let spine = r
                        .params
                        .session_spine(
                            &stack,
                            o.options.spine_flexion,
                            u64::from(o.options.seed.unwrap_or(0)),
                        )
                        .ok()
                        .flatten();
                    if let Ok(anatomy) = tuohy_trainer::Anatomy::new(
                        &stack,
                        o.options.spine_flexion,
                        spine.as_ref(),
                        o.options.interspace,
                        o.options.sex,
                        u64::from(o.options.seed.unwrap_or(0)),
                    ) {
                        let _pushed = channels.surfaces.push(Box::new(anatomy)).is_ok();
                    }
                }
                let thread = ServoThread::spawn(servo, device, options).map_err(thread_error)?;
                tracing::info!(backend = facts.backend, path = %config.station.device, "replaying a recording");
                (Runner::Thread(thread), channels)
            }
            Opened::Own(device) => {
                let (servo, channels) =
                    Servo::new(MonotonicClock, model, &facts, servo_config).map_err(servo_error)?;
                let thread = ServoThread::spawn(servo, device, options).map_err(thread_error)?;
                tracing::info!(backend = facts.backend, model = %facts.model, serial = %facts.serial, sched = %thread.sched_class(), "device opened, servo loop running");
                (Runner::Thread(thread), channels)
            }
            Opened::Touch(device, syringe) => {
                let (mut servo, channels) =
                    Servo::new(MonotonicClock, model, &facts, servo_config).map_err(servo_error)?;
                let (running, reason) = match syringe {
                    Some(syringe) => {
                        // Its own limits, from its own facts.
                        servo.hold_syringe_with(syringe.facts());
                        tracing::info!(model = %syringe.facts().model, serial = %syringe.facts().serial, "the syringe's Touch opened");
                        device.run_servo_pair(*syringe, servo)
                    }
                    None => device.run_servo(servo),
                }
                .map_err(|e| anyhow_like::msg(e.to_string()))?;
                tracing::info!(backend = facts.backend, model = %facts.model, serial = %facts.serial, "device opened, servo loop running in OpenHaptics' scheduler");
                (Runner::Touch(Box::new(running), reason), channels)
            }
        };
        let ServoChannels {
            arm,
            samples,
            commands,
            models,
            retired,
            surfaces,
            retired_surfaces,
            stats,
        } = channels;
        std::fs::create_dir_all(&config.station.data_dir).map_err(|e| {
            anyhow_like::msg(format!(
                "cannot create the data directory {}: {e}",
                config.station.data_dir.display()
            ))
        })?;
        let db = config.station.data_dir.join("tuohy.db");
        let store: Box<dyn crate::store::SessionStore> = Box::new(
            crate::store::SqliteStore::open(&db)
                .map_err(|e| anyhow_like::msg(format!("{}: {e}", db.display())))?,
        );
        // Only a live station owns the store's running sessions (a replay may run beside one).
        let recovered = if replaying.is_none() {
            store
                .interrupt_running()
                .map_err(|e| anyhow_like::msg(format!("{}: {e}", db.display())))?
        } else {
            Vec::new()
        };
        let recordings_dir = config.station.data_dir.join("recordings");
        for (id, file) in &recovered {
            recover(store.as_ref(), &recordings_dir, *id, file);
        }
        let (latest, _) = watch::channel(None);
        let (events, _) = broadcast::channel(1024);
        let (notices, _) = broadcast::channel(256);
        let station = Arc::new(Self {
            layer_names: tuohy_model::soft::tissue_names(&params.stack),
            params,
            facts,
            syringe_view,
            commands: Mutex::new(commands),
            arm,
            models: Mutex::new(models),
            surfaces: Mutex::new(surfaces),
            stats,
            latest,
            health: RwLock::new(proto::Health {
                loop_running: true,
                ..proto::Health::default()
            }),
            events,
            sessions: Mutex::new(Sessions::default()),
            controller: Mutex::new(0),
            tool: AtomicU8::new(0),
            servo_config,
            pump_stop: Arc::new(AtomicBool::new(false)),
            runner: Mutex::new(Some(runner)),
            pump: Mutex::new(None),
            started_ns: tuohy_haptics::rt::monotonic_ns(),
            sessions_started: AtomicU32::new(0),
            models_pushed: AtomicU32::new(0),
            replay_check: replaying.as_mut().map(|r| ReplayCheck {
                session: r.setup.session.id,
                syringe_recorded: r.syringe_recorded,
                expected: std::mem::take(&mut r.expected),
                replayed: std::sync::atomic::AtomicU64::new(0),
                mismatched: std::sync::atomic::AtomicU64::new(0),
                first_mismatch: std::sync::atomic::AtomicU64::new(u64::MAX),
            }),
            catalogue,
            trainer_tx,
            trainer_rx: Mutex::new(Some(trainer_rx)),
            trainer_view: RwLock::new(None),
            notices,
            replay_summary: Mutex::new(None),
            replaying: replaying.as_ref().map(|r| r.setup.session.clone()),
            recordings_dir,
            store,
            recording_tx: RwLock::new(None),
            recording: Mutex::new(None),
            finishing: Mutex::new(Vec::new()),
            recorder_dropped: std::sync::atomic::AtomicU64::new(0),
            problem: Mutex::new(None),
            disarmed_for_recording: AtomicBool::new(false),
            this: std::sync::OnceLock::new(),
        });
        let _set = station.this.set(Arc::downgrade(&station)).is_ok();

        let pump = {
            let station = Arc::clone(&station);
            // Below the servo loop, above the web side: the newest sample must not wait for a CPU
            // busy encoding frames.
            let priority = (config.servo.realtime_priority > 10)
                .then_some(config.servo.realtime_priority - 10);
            std::thread::Builder::new()
                .name("pump".into())
                .spawn(move || {
                    if let Some(p) = priority {
                        tuohy_haptics::rt::try_realtime(p);
                    }
                    let trainer = station.trainer_rx.lock().ok().and_then(|mut r| r.take());
                    station.pump(samples, retired, retired_surfaces, trainer)
                })
                .map_err(|e| anyhow_like::msg(format!("cannot start the pump thread: {e}")))?
        };
        if let Ok(mut slot) = station.pump.lock() {
            *slot = Some(pump);
        }
        Ok(station)
    }

    /// The device's facts.
    pub fn facts(&self) -> &DeviceFacts {
        &self.facts
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The loop's statistics.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Seconds since the station started.
    pub fn uptime_s(&self) -> f64 {
        tuohy_haptics::rt::monotonic_ns().saturating_sub(self.started_ns) as f64 * 1e-9
    }

    /// Samples the recorder had no room for since the station started (must stay 0).
    pub fn recorder_dropped(&self) -> u64 {
        self.recorder_dropped.load(Ordering::Relaxed)
    }

    /// Sessions started since the station did.
    pub fn sessions_started(&self) -> u32 {
        self.sessions_started.load(Ordering::Relaxed)
    }

    /// The newest sample, as a receiver that wakes on each new one.
    pub fn latest(&self) -> watch::Receiver<Option<Arc<Latest>>> {
        self.latest.subscribe()
    }

    /// The events, as they happen.
    pub fn events(&self) -> broadcast::Receiver<proto::Event> {
        self.events.subscribe()
    }

    /// The device as the welcome describes it.
    pub fn device_view(&self) -> proto::DeviceView {
        view_of(&self.facts)
    }

    /// The second device on the syringe's plunger, as the recordings describe it, if any.
    pub fn syringe_view(&self) -> Option<&proto::DeviceView> {
        self.syringe_view.as_ref()
    }

    /// The loop's health for a client that has missed `events_lagged` events.
    pub fn health(&self, events_lagged: u32) -> proto::Health {
        let cached = self.health.read().map(|h| *h).unwrap_or_default();
        proto::Health {
            events_lagged,
            ..cached
        }
    }

    /// Reads the loop's statistics (their quantiles scan the histograms: the pump does it ten
    /// times a second, not every client every frame).
    fn read_health(&self) -> proto::Health {
        let s = self.stats.snapshot();
        let c = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        proto::Health {
            ticks: c(s.ticks),
            late_ticks: c(s.late_ticks),
            dropped_samples: c(s.dropped_samples),
            period_p99_us: s.period_p99_us,
            events_lagged: 0,
            loop_running: self.loop_running(),
        }
    }

    /// A replay's progress and agreement with its recording; `None` unless replaying.
    pub fn replay_status(&self) -> Option<ReplayStatus> {
        self.replay_check.as_ref().map(ReplayCheck::status)
    }

    /// Whether the servo loop is still running (a busy lock counts as running: the answer is
    /// refreshed ten times a second).
    fn loop_running(&self) -> bool {
        match self.runner.try_lock() {
            Ok(r) => match r.as_ref() {
                Some(Runner::Thread(t)) => !t.is_finished(),
                Some(Runner::Touch(_, why)) => why.get().is_none(),
                None => false,
            },
            Err(_) => true,
        }
    }

    /// The session so far.
    pub fn snapshot(&self) -> proto::ServerMessage {
        let (session, events) = match self.sessions.lock() {
            Ok(s) => (s.current.clone(), s.events.iter().cloned().collect()),
            Err(_) => (None, Vec::new()),
        };
        let view = self.trainer_view.read().ok().and_then(|v| v.clone());
        let view = view.filter(|v| session.as_ref().is_some_and(|s| s.id == v.session));
        proto::ServerMessage::Snapshot {
            session,
            events,
            trainer: view.as_ref().map(|v| v.state.clone()),
            anatomy: view.map(|v| v.anatomy),
        }
    }

    /// Messages for every client besides samples and events (session, trainer, summary).
    pub fn notices(&self) -> broadcast::Receiver<Arc<str>> {
        self.notices.subscribe()
    }

    fn notify(&self, message: &proto::ServerMessage) {
        if let Ok(json) = serde_json::to_string(message) {
            let _nobody = self.notices.send(Arc::from(json)).is_err();
        }
    }

    /// The replay's attempt summary, once the recording has been played to its end.
    pub fn replay_summary(&self) -> Option<tuohy_trainer::Summary> {
        self.replay_summary.lock().ok().and_then(|s| s.clone())
    }

    /// Claims control for client `id`; false if another client has it.
    pub fn claim_control(&self, id: u64) -> bool {
        let Ok(mut c) = self.controller.lock() else {
            return false;
        };
        if *c != 0 && *c != id {
            return false;
        }
        // Armed under the lock: a release racing with this claim cannot disarm the new
        // controller after it has armed.
        *c = id;
        self.arm.arm();
        drop(c);
        tracing::info!(client = id, "controller connected; force armed");
        true
    }

    /// Releases control held by `id`: zero force at once, and the session ends as interrupted.
    pub fn release_control(&self, id: u64) {
        let Ok(mut c) = self.controller.lock() else {
            return;
        };
        if *c != id {
            return;
        }
        *c = 0;
        self.arm.disarm();
        self.command(Command::SetPlunger(false));
        // The session ends under the lock too, so a new controller's session is never the one
        // interrupted.
        self.finish_session(proto::Outcome::Interrupted);
        drop(c);
        tracing::info!(client = id, "controller left; force zeroed");
    }

    /// Why the station is degraded, if it is (`/api/health` says `degraded` with this reason):
    /// the last attempt whose recording could not be written, until a recording starts again.
    pub fn problem(&self) -> Option<String> {
        self.problem.lock().ok().and_then(|p| p.clone())
    }

    /// A recording could not be written (the disk is full, or refuses): the attempt stops at
    /// once with the force at zero, every client is told in words, health turns degraded with
    /// the reason, and the session is stored as interrupted with what reached the disk.
    fn recording_failed(&self, session: u32, error: &crate::recording::RecordError) {
        self.arm.disarm();
        self.disarmed_for_recording.store(true, Ordering::SeqCst);
        self.command(Command::SetPlunger(false));
        let reason = format!("the recording of session {session} failed: {error}");
        tracing::error!(session, %error, "the recording failed: the attempt stops, force off");
        if let Ok(mut p) = self.problem.lock() {
            *p = Some(reason);
        }
        self.notify(&proto::ServerMessage::Error {
            code: "recording_failed".into(),
            message: format!(
                "The attempt has stopped and the force is off: its recording could not be written ({error}). What was recorded is kept. Free some disk space before starting again."
            ),
        });
        let running = self
            .sessions
            .lock()
            .ok()
            .and_then(|s| s.current.as_ref().map(|v| (v.id, v.outcome)));
        if running == Some((session, proto::Outcome::Running)) {
            self.finish_session(proto::Outcome::Interrupted);
        }
    }

    /// Whether any client controls the station (its force is armed).
    pub fn controlled(&self) -> bool {
        self.controller.lock().is_ok_and(|c| *c != 0)
    }

    /// Whether `id` controls the station.
    pub fn is_controller(&self, id: u64) -> bool {
        self.controller.lock().is_ok_and(|c| *c == id)
    }

    fn command(&self, command: Command) -> bool {
        match self.commands.lock() {
            Ok(mut q) => q.push(command).is_ok(),
            Err(_) => false,
        }
    }

    /// Applies a controller's message (other than hello) from connection `client`, and
    /// records it in the session's recording, refused or not.
    pub fn control(&self, client: u64, message: proto::ClientMessage) -> Result<(), Refusal> {
        let started = matches!(message, proto::ClientMessage::StartSession { .. });
        let record = crate::recording::CommandRecord {
            time: proto::Time::from_ns(tuohy_haptics::rt::monotonic_ns()),
            client,
            command: message.clone(),
            refused: None,
        };
        // A session's end is its recording's last command, its start its first; anything else
        // goes to the recording in progress.
        if matches!(message, proto::ClientMessage::EndSession {}) {
            self.record(RecMsg::Command(record.clone()));
        }
        let trainer = trainer_command(&message);
        let result = self.apply(message);
        if let (Some(command), Ok(())) = (trainer, &result) {
            // The trainer's commands are recorded where the pump's trainer applies them.
            let _gone = self
                .trainer_tx
                .send(TrainerMsg::Command {
                    command,
                    record,
                    at_ns: None,
                })
                .is_err();
            return result;
        }
        let ended = matches!(record.command, proto::ClientMessage::EndSession {});
        if !ended && (!started || result.is_ok()) {
            let refused = result
                .as_ref()
                .err()
                .map(|r| format!("{}: {}", r.code, r.message));
            self.record(RecMsg::Command(crate::recording::CommandRecord {
                refused,
                ..record
            }));
        }
        result
    }

    /// Ok(true) if a session is running (the trainer's commands need one).
    fn attempt_running(&self) -> Result<bool, Refusal> {
        let running = self.sessions.lock().is_ok_and(|s| {
            s.current
                .as_ref()
                .is_some_and(|v| v.outcome == proto::Outcome::Running)
        });
        if running {
            Ok(true)
        } else {
            Err(Refusal {
                code: "no_session",
                message: "no session is running: start one first".into(),
            })
        }
    }

    fn record(&self, msg: RecMsg) {
        if let Some(tx) = self.recording_tx.read().ok().and_then(|t| t.clone()) {
            let _full = tx.try_send(msg).is_err();
        }
    }

    fn apply(&self, message: proto::ClientMessage) -> Result<(), Refusal> {
        use proto::ClientMessage as M;
        if let Some(r) = &self.replaying {
            return Err(Refusal {
                code: "replay",
                message: format!(
                    "this station is replaying session {} of {}: it takes no commands",
                    r.id, r.trainee
                ),
            });
        }
        let sent = match message {
            M::Hello { .. } => return Err(Refusal::bad("hello is only the first message")),
            M::StartSession {
                trainee,
                patient,
                mode,
                options,
            } => return self.start_session(trainee, patient, mode, options),
            M::EndSession {} => {
                if !self.finish_session(proto::Outcome::Ended) {
                    return Err(Refusal {
                        code: "no_session",
                        message: "no session is running".into(),
                    });
                }
                true
            }
            M::SetTool { tool } => {
                self.tool.store(tool_code(tool), Ordering::Relaxed);
                // The finger and the swab feel the back's surface; the needles, the model.
                self.command(Command::SetPalpation(matches!(
                    tool,
                    proto::Tool::Palpation | proto::Tool::Swab
                )))
            }
            M::Mark {} | M::RemoveNeedle {} | M::FixCatheter {} => self.attempt_running()?,
            M::RotateBevel { deg } => {
                if !(deg.is_finite() && deg.abs() <= 180.0) {
                    return Err(Refusal::bad("deg must be within -180..180"));
                }
                self.attempt_running()?
            }
            M::AdvanceCatheter { mm } | M::WithdrawCatheter { mm } => {
                if !(mm.is_finite() && (0.0..=50.0).contains(&mm)) {
                    return Err(Refusal::bad("mm must be within 0..50"));
                }
                self.attempt_running()?
            }
            M::SetSyringe { fitted, contents } => {
                let contents_sent = contents.is_none_or(|c| {
                    self.command(Command::SetContents(crate::recording::contents_of(c)))
                });
                contents_sent && self.command(Command::SetSyringe(fitted))
            }
            M::SetPlunger { pressed, press } => {
                let press = press.unwrap_or(1.0);
                if !(press.is_finite() && (0.0..=1.0).contains(&press)) {
                    return Err(Refusal::bad("press must be a number from 0 to 1"));
                }
                self.command(Command::SetPress(press)) && self.command(Command::SetPlunger(pressed))
            }
            M::SetInfluences { influences: i } => {
                let inf = crate::recording::influences_of(i);
                inf.check().map_err(|e| Refusal::bad(e.to_string()))?;
                self.command(Command::SetInfluences(inf))
            }
            M::HandTarget {
                position_mm,
                vertical_deg,
                horizontal_deg,
                buttons,
            } => {
                let p =
                    Vector3::from(position_mm) / self.servo_config.patient_from_device.scaling();
                if !p.iter().all(|v| v.is_finite() && v.abs() <= 300.0) {
                    return Err(Refusal::bad(
                        "position_mm must be finite and within 300 mm of the insertion site",
                    ));
                }
                if !(vertical_deg.is_finite()
                    && horizontal_deg.is_finite()
                    && vertical_deg.abs() <= 80.0
                    && horizontal_deg.abs() <= 80.0)
                {
                    return Err(Refusal::bad(
                        "vertical_deg and horizontal_deg must be within -80..80",
                    ));
                }
                if buttons > 3 {
                    return Err(Refusal::bad(
                        "buttons takes bit 0 (button 1) and bit 1 (button 2) only",
                    ));
                }
                let dir = NeedleAngles {
                    vertical_deg,
                    horizontal_deg,
                }
                .direction();
                let rotation =
                    UnitQuaternion::rotation_between(&Vector3::new(0.0, 0.0, -1.0), &dir)
                        .unwrap_or_else(UnitQuaternion::identity);
                self.command(Command::Device(DeviceCommand::HandTarget {
                    position_mm: p,
                    rotation,
                    buttons,
                }))
            }
        };
        if sent {
            Ok(())
        } else {
            Err(Refusal {
                code: "busy",
                message: "the servo loop's command queue is full; try again".into(),
            })
        }
    }

    fn start_session(
        &self,
        trainee: String,
        patient: proto::PatientSpec,
        mode: String,
        options: proto::SessionOptions,
    ) -> Result<(), Refusal> {
        let trainee = trainee.trim().to_owned();
        if trainee.is_empty()
            || trainee.chars().count() > 64
            || trainee.chars().any(char::is_control)
        {
            return Err(Refusal::bad("trainee must be 1 to 64 printable characters"));
        }
        if mode.is_empty()
            || mode.len() > 32
            || !mode.bytes().all(|b| b.is_ascii_lowercase() || b == b'_')
        {
            return Err(Refusal::bad(
                "mode must be a snake_case name such as needle_insertion",
            ));
        }
        let p = plausible_patient(patient.weight_kg, patient.height_m, patient.age_years)
            .map_err(Refusal::bad)?;
        let needle =
            Needle::from_gauge(&self.params.needles, tip_type(options.tip), &options.gauge)
                .map_err(|e| Refusal::bad(e.to_string()))?;
        let seed = options
            .seed
            .unwrap_or_else(|| (tuohy_haptics::rt::monotonic_ns() % u64::from(u32::MAX)) as u32);
        let stiffness = self
            .servo_config
            .model_stiffness_limit_n_per_mm(self.facts.max_stiffness_n_per_mm);
        let model = model_for(
            &self.params,
            &p,
            needle,
            u64::from(seed),
            options.false_lor,
            stiffness,
            options.spine_flexion,
        )?;
        // The loop's syringe needs every tissue the tip can be in: a model it does not cover
        // would be felt with the previous patient's resistances.
        tuohy_haptics::syringe::check_model(&model).map_err(|e| Refusal {
            code: "syringe",
            message: e.to_string(),
        })?;
        let trainer_mode = parse_mode(&mode)?;
        // The seed and the sex it draws are kept with the session (and its recording), so that a
        // replay builds the same patient.
        let options = proto::SessionOptions {
            seed: Some(seed),
            sex: Some(
                options
                    .sex
                    .unwrap_or_else(|| tuohy_trainer::Sex::drawn(u64::from(seed))),
            ),
            ..options
        };
        let trainer = tuohy_trainer::Trainer::new(
            trainer_config(
                trainer_mode,
                &patient,
                &options,
                self.servo_config.patient_from_device.isometry.rotation,
            ),
            &self.catalogue,
            model.stack(),
            model.spine(),
        )
        .map_err(|e| Refusal::bad(e.to_string()))?;
        if self.latest.borrow().as_ref().is_some_and(|l| l.in_tissue) {
            return Err(Refusal { code: "needle_in_patient", message: "withdraw the needle from the patient first: a new patient can only be loaded with the needle out".into() });
        }
        // The model ring is held from here to the push: a free slot seen now is still free then.
        let Ok(mut models) = self.models.lock() else {
            return Err(Refusal::bad("the station is unavailable"));
        };
        if models.slots() == 0 {
            return Err(Refusal {
                code: "busy",
                message: "a new patient is still being loaded; try again".into(),
            });
        }
        self.finish_session(proto::Outcome::Interrupted);
        // Never an attempt without a recording: the folder must take a file now.
        self.probe_recordings()?;
        let started = proto::Time::from_ns(tuohy_haptics::rt::monotonic_ns());
        let recording = format!("session-{}.mcap", (crate::store::now_s() * 1000.0) as u64);
        let pview = patient_view(&self.params, &p);
        let stored = self
            .store
            .begin_session(&trainee, &mode, &pview, &options, &recording)
            .map_err(|e| Refusal {
                code: "store",
                message: e.to_string(),
            })?;
        let id = u32::try_from(stored).map_err(|_| Refusal {
            code: "store",
            message: format!("session id {stored} does not fit the protocol"),
        })?;
        let anatomy = trainer.anatomy().clone();
        if let Ok(mut v) = self.trainer_view.write() {
            *v = Some(TrainerView {
                session: id,
                state: trainer.state(),
                anatomy: anatomy.clone(),
                path: None,
            });
        }
        let path = model.spine().map(|spine| {
            let bottom = stack_bottom_mm(model.stack());
            Box::new(TissuePathCaster::new(
                spine,
                self.layer_names.clone(),
                bottom,
            ))
        });
        let view = {
            let Ok(mut s) = self.sessions.lock() else {
                return Err(Refusal::bad("the session store is unavailable"));
            };
            let view = proto::SessionView {
                id,
                trainee: trainee.clone(),
                mode,
                options,
                patient: pview,
                started,
                outcome: proto::Outcome::Running,
            };
            s.current = Some(view.clone());
            s.events.clear();
            view
        };
        // The recorder and the trainer before the model: both must have its very first sample.
        let generation = self.models_pushed.load(Ordering::SeqCst).wrapping_add(1);
        self.start_recording(&view, &recording, generation, &anatomy)?;
        let _sent = self
            .trainer_tx
            .send(TrainerMsg::Start {
                trainer: Box::new(trainer),
                session: id,
                generation,
                path,
            })
            .is_ok();
        // A new attempt starts with the needle bare in hand: no syringe left on from the last.
        let _sent = self.command(Command::SetSyringe(false))
            && self.command(Command::SetPlunger(false))
            && self.command(Command::SetPalpation(false));
        if let Ok(mut q) = self.surfaces.lock() {
            let _full = q.push(Box::new(anatomy.clone())).is_err(); // then the patient has no back to feel
        }
        self.tool
            .store(tool_code(proto::Tool::Tuohy), Ordering::Relaxed);
        if models.push(Box::new(model)).is_err() {
            return Err(Refusal::bad("the new patient could not be loaded"));
        }
        self.models_pushed.store(generation, Ordering::SeqCst);
        drop(models);
        self.sessions_started.fetch_add(1, Ordering::Relaxed);
        self.notify(&proto::ServerMessage::Session {
            session: view.clone(),
            anatomy: Some(anatomy),
        });
        tracing::info!(session = view.id, trainee = %trainee, mode = %view.mode, seed, "session started");
        self.publish(proto::Event {
            kind: proto::EventKind::SessionStarted,
            time: started,
            depth_mm: 0.0,
            layer: None,
            detail: format!("session {} started for {trainee}", view.id),
        });
        Ok(())
    }

    /// Ends the running session, if any; true if one was running.
    fn finish_session(&self, outcome: proto::Outcome) -> bool {
        let ended = {
            let Ok(mut s) = self.sessions.lock() else {
                return false;
            };
            match s.current.as_mut() {
                Some(view) if view.outcome == proto::Outcome::Running => {
                    view.outcome = outcome;
                    Some(view.id)
                }
                _ => None,
            }
        };
        let Some(id) = ended else { return false };
        tracing::info!(session = id, ?outcome, "session ended");
        self.publish(proto::Event {
            kind: proto::EventKind::SessionEnded,
            time: proto::Time::from_ns(tuohy_haptics::rt::monotonic_ns()),
            depth_mm: 0.0,
            layer: None,
            detail: match outcome {
                proto::Outcome::Interrupted => format!("session {id} interrupted"),
                _ => format!("session {id} ended"),
            },
        });
        // The trainer's summary, once the pump has given it every sample so far.
        let (reply, summary) = std::sync::mpsc::sync_channel(1);
        let summary = self
            .trainer_tx
            .send(TrainerMsg::Finish { session: id, reply })
            .ok()
            .and_then(|()| summary.recv_timeout(Duration::from_secs(2)).ok())
            .flatten();
        let dropped = self.finish_recording();
        let (events, view): (Vec<proto::Event>, Option<proto::SessionView>) = self
            .sessions
            .lock()
            .map(|s| (s.events.iter().cloned().collect(), s.current.clone()))
            .unwrap_or_default();
        if let Err(e) =
            self.store
                .end_session(i64::from(id), outcome, &events, summary.as_ref(), dropped)
        {
            tracing::error!(session = id, error = %e, "the session's end could not be stored");
        }
        let anatomy = self
            .trainer_view
            .write()
            .ok()
            .and_then(|mut v| v.take())
            .map(|v| v.anatomy);
        if let Some(view) = view {
            self.notify(&proto::ServerMessage::Session {
                session: view.clone(),
                anatomy,
            });
            if let Some(summary) = summary {
                let history = self.store.summaries_of(&view.trainee).unwrap_or_default();
                tracing::info!(session = id, score = summary.score, outcome = ?summary.outcome, "attempt summed up");
                self.notify(&proto::ServerMessage::Summary {
                    session: id,
                    status: tuohy_trainer::status(&history),
                    summary,
                });
            }
        }
        true
    }

    /// The session store.
    pub fn store(&self) -> &dyn crate::store::SessionStore {
        self.store.as_ref()
    }

    /// Where recordings are.
    pub fn recordings_dir(&self) -> &std::path::Path {
        &self.recordings_dir
    }

    /// Checks that the recordings' folder takes a file: a probe of [`PROBE_BYTES`] written and
    /// removed (a full disk refuses the write itself: the filesystem reserves the blocks then,
    /// so no fsync is needed, and none holds up the caller). A folder that cannot be made or
    /// written, or a disk with less room than the probe, refuses the attempt before it starts.
    fn probe_recordings(&self) -> Result<(), Refusal> {
        use std::io::Write as _;
        let dir = &self.recordings_dir;
        let refuse = |e: std::io::Error| Refusal {
            code: "recording",
            message: format!(
                "cannot record a session in {}: {e}; the attempt was not started",
                dir.display()
            ),
        };
        std::fs::create_dir_all(dir).map_err(refuse)?;
        let probe = dir.join(".probe");
        let written =
            std::fs::File::create(&probe).and_then(|mut f| f.write_all(&[0u8; PROBE_BYTES]));
        let removed = std::fs::remove_file(&probe);
        written.map_err(refuse)?;
        removed.map_err(refuse)
    }

    /// Opens the session's MCAP file and starts its recorder thread.
    fn start_recording(
        &self,
        view: &proto::SessionView,
        file: &str,
        generation: u32,
        anatomy: &tuohy_trainer::Anatomy,
    ) -> Result<(), Refusal> {
        let refuse = |e: String| Refusal {
            code: "recording",
            message: format!("cannot record the session: {e}"),
        };
        std::fs::create_dir_all(&self.recordings_dir)
            .map_err(|e| refuse(format!("{}: {e}", self.recordings_dir.display())))?;
        let path = self.recordings_dir.join(file);
        let setup = crate::recording::Setup {
            session: view.clone(),
            device: self.device_view(),
            motion_scale: self.servo_config.patient_from_device.scaling(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            parameter_files: self.params.files.clone(),
            anatomy: Some(anatomy.clone()),
            records_syringe: true,
            syringe_device: self.syringe_view.clone(),
        };
        let mut recorder = crate::recording::Recorder::create(&path, &setup, view.started.as_ns())
            .map_err(|e| refuse(e.to_string()))?;
        let station = self
            .this
            .get()
            .and_then(std::sync::Weak::upgrade)
            .ok_or_else(|| refuse("the station is shutting down".into()))?;
        // The session's samples are those of its own model, which the loop swaps in at the next
        // tick with the needle out: the previous patient's last ticks are not this session's.
        let (tx, rx) = std::sync::mpsc::sync_channel::<RecMsg>(RECORDER_QUEUE);
        let session = view.id;
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut samples_ended = false;
                let written = rx.iter().try_for_each(|msg: RecMsg| match msg {
                    RecMsg::Sample(s) if s.model_generation == generation && !samples_ended => {
                        recorder.tick(&s, station.live_sample(&s))
                    }
                    RecMsg::Sample(_) => Ok(()),
                    RecMsg::EndOfSamples => {
                        samples_ended = true;
                        Ok(())
                    }
                    RecMsg::Event(e) => recorder.event(&e),
                    RecMsg::Command(c) => recorder.command(&c),
                    RecMsg::Trainer(t_ns, e) => recorder.trainer(t_ns, &e),
                    RecMsg::TissuePath(p) => recorder.tissue_path(&p),
                });
                let finished = written.and_then(|()| recorder.finish());
                if let Err(e) = &finished {
                    // The feed stops here (the pump counts what it can no longer send).
                    drop(rx);
                    station.recording_failed(session, e);
                }
                finished
            })
            .map_err(|e| refuse(e.to_string()))?;
        if let Ok(mut slot) = self.recording_tx.write() {
            *slot = Some(tx.clone());
        }
        if let Ok(mut slot) = self.recording.lock() {
            *slot = Some(Recording {
                dropped_before: self.recorder_dropped.load(Ordering::Relaxed),
                tx,
                thread,
            });
        }
        tracing::info!(session = view.id, path = %path.display(), "recording");
        // A recording runs again: the station is no longer degraded, and force may return.
        if let Ok(mut p) = self.problem.lock() {
            *p = None;
        }
        if self.disarmed_for_recording.swap(false, Ordering::SeqCst) && self.controlled() {
            self.arm.arm();
        }
        Ok(())
    }

    /// Closes the recording's feed; its thread writes what is queued, finishes the file and
    /// says so in the log (joined at shutdown, never on the async side).
    /// Returns the samples of this recording the recorder had no room for (0 under normal load).
    fn finish_recording(&self) -> u64 {
        if let Ok(mut slot) = self.recording_tx.write() {
            *slot = None;
        }
        let Some(Recording {
            dropped_before,
            tx,
            thread,
        }) = self.recording.lock().ok().and_then(|mut r| r.take())
        else {
            return 0;
        };
        drop(tx);
        let dropped = self
            .recorder_dropped
            .load(Ordering::Relaxed)
            .saturating_sub(dropped_before);
        let waiter = std::thread::spawn(move || match thread.join() {
            Ok(Ok(path)) => {
                tracing::info!(path = %path.display(), dropped_samples = dropped, "session saved")
            }
            Ok(Err(e)) => tracing::error!(error = %e, "the session's recording failed"),
            Err(_) => tracing::error!("the recorder thread panicked"),
        });
        if let Ok(mut f) = self.finishing.lock() {
            f.push(waiter);
        }
        dropped
    }

    fn publish(&self, event: proto::Event) {
        // Only a running session logs events (and its own end).
        if let Ok(mut s) = self.sessions.lock()
            && s.current.as_ref().is_some_and(|v| {
                v.outcome == proto::Outcome::Running || event.kind == proto::EventKind::SessionEnded
            })
        {
            if s.events.len() == SNAPSHOT_EVENTS {
                s.events.pop_front();
            }
            s.events.push_back(event.clone());
        }
        self.record(RecMsg::Event(event.clone()));
        // No receiver is not an error: nobody is watching.
        let _nobody = self.events.send(event).is_err();
    }

    fn layer_name(&self, layer: Option<usize>) -> Option<String> {
        layer.and_then(|i| self.layer_names.get(i)).cloned()
    }

    fn live_sample(&self, s: &Sample) -> proto::LiveSample {
        live_sample(
            s,
            &self.layer_names,
            tool_of(self.tool.load(Ordering::Relaxed)),
        )
    }

    fn sample_events(&self, s: &Sample) {
        let m = &s.model;
        for &(bit, kind, detail) in &EVENT_KINDS {
            if m.events.has(bit) {
                let layer = self.layer_name(m.layer);
                let detail = match &layer {
                    Some(l) => format!("{detail} ({}, {:.1} mm)", l.replace('_', " "), m.depth_mm),
                    None => detail.to_owned(),
                };
                self.publish(proto::Event {
                    kind,
                    time: proto::Time::from_ns(s.t_ns),
                    depth_mm: m.depth_mm,
                    layer,
                    detail,
                });
            }
        }
    }

    /// The pump: drains the loop's rings every 2 ms until stopped.
    fn pump(
        &self,
        mut samples: rtrb::Consumer<Sample>,
        mut retired: rtrb::Consumer<Box<Model>>,
        mut retired_surfaces: rtrb::Consumer<Box<dyn tuohy_haptics::servo::Surface>>,
        trainer: Option<std::sync::mpsc::Receiver<TrainerMsg>>,
    ) {
        let mut attempt: Option<Attempt> = None;
        let mut seen_generation: Option<u32> = None;
        let mut seq: u64 = 0;
        let mut passes: u64 = 0;
        let mut window: VecDeque<Point> = VecDeque::with_capacity(WINDOW);
        while !self.pump_stop.load(Ordering::Relaxed) {
            // Never wait for a reader here: a reader preempted while holding the lock would stall
            // the newest sample for everyone.
            if passes.is_multiple_of(100) {
                let health = self.read_health();
                if let Ok(mut h) = self.health.try_write() {
                    *h = health;
                }
            }
            passes += 1;
            let mut newest = None;
            let mut recorder = self.recording_tx.read().ok().and_then(|t| t.clone());
            if let Some(rx) = &trainer {
                self.trainer_messages(rx, &mut attempt, recorder.as_ref());
            }
            while let Ok(s) = samples.pop() {
                seq += 1;
                if let Some(check) = &self.replay_check {
                    check.check(&s);
                }
                // The first sample of a newer model: its attempt's start is already sent.
                if let Some(rx) = &trainer
                    && seen_generation != Some(s.model_generation)
                {
                    seen_generation = Some(s.model_generation);
                    self.trainer_messages(rx, &mut attempt, recorder.as_ref());
                    // Its recording was opened before its model went to the loop.
                    recorder = self.recording_tx.read().ok().and_then(|t| t.clone());
                }
                if let Some(a) = attempt
                    .as_mut()
                    .filter(|a| a.generation == s.model_generation)
                {
                    self.attempt_sample(a, &s, recorder.as_ref());
                    self.attempt_path(a, &s, recorder.as_ref());
                }
                if let Some(tx) = &recorder
                    && tx.try_send(RecMsg::Sample(Box::new(s))).is_err()
                {
                    self.recorder_dropped.fetch_add(1, Ordering::Relaxed);
                }
                if s.model.events.0 != 0 {
                    self.sample_events(&s);
                }
                if window.len() == WINDOW {
                    window.pop_front();
                }
                window.push_back(Point {
                    seq,
                    t_ns: s.t_ns,
                    depth_mm: s.model.depth_mm as f32,
                    force_n: s.model.force.axial_n as f32,
                    // The gauge: the syringe barrel's pressure while the plunger is held.
                    pressure_kpa: if s.plunger_pressed && s.syringe_fitted {
                        s.syringe.pressure_kpa as f32
                    } else {
                        0.0
                    },
                });
                newest = Some(s);
            }
            if let Some(s) = newest {
                let sample = self.live_sample(&s);
                // Encoded once here rather than once per client; the window is the snapshot's
                // own, so no client ever holds a lock the pump needs.
                let json = serde_json::to_string(&sample).unwrap_or_default();
                let recent: Arc<[Point]> = window.iter().copied().collect();
                self.latest.send_replace(Some(Arc::new(Latest {
                    tick: sample.tick,
                    json,
                    seq,
                    recent,
                    in_tissue: s.model.in_tissue,
                })));
            }
            while let Ok(old) = retired.pop() {
                drop(old); // freed here, off the servo thread
            }
            while let Ok(old) = retired_surfaces.pop() {
                drop(old);
            }
            // A replay played to its end: its attempt is summed up.
            if let Some(check) = &self.replay_check
                && check.replayed.load(Ordering::Relaxed) >= check.expected.len() as u64
                && let Some(a) = attempt.take()
                && let Ok(mut s) = self.replay_summary.lock()
            {
                *s = Some(a.trainer.finish());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Takes the trainer's messages waiting for the pump.
    fn trainer_messages(
        &self,
        rx: &std::sync::mpsc::Receiver<TrainerMsg>,
        attempt: &mut Option<Attempt>,
        recorder: Option<&std::sync::mpsc::SyncSender<RecMsg>>,
    ) {
        while let Ok(m) = rx.try_recv() {
            match m {
                TrainerMsg::Start {
                    trainer,
                    session,
                    generation,
                    path,
                } => {
                    *attempt = Some(Attempt {
                        trainer,
                        session,
                        generation,
                        pending: Vec::new(),
                        events: Vec::new(),
                        path,
                    });
                }
                TrainerMsg::Command {
                    command,
                    record,
                    at_ns,
                } => {
                    if let Some(a) = attempt.as_mut() {
                        a.pending.push((command, record, at_ns));
                    }
                }
                TrainerMsg::Finish { session, reply } => {
                    let summary = attempt
                        .take_if(|a| a.session == session)
                        .map(|a| a.trainer.finish());
                    // The recording ends where the trainer's attempt ended: a replay of it sums
                    // up the same samples.
                    if let Some(tx) = recorder {
                        let _gone = tx.try_send(RecMsg::EndOfSamples).is_err();
                    }
                    let _gone = reply.try_send(summary).is_err();
                }
            }
        }
    }

    /// One sample of the running attempt: the commands due before it, then the sample; the
    /// trainer's events go to every client and into the recording.
    fn attempt_sample(
        &self,
        a: &mut Attempt,
        s: &Sample,
        recorder: Option<&std::sync::mpsc::SyncSender<RecMsg>>,
    ) {
        let mut k = 0;
        let mut commanded = false;
        while k < a.pending.len() {
            if a.pending[k].2.is_none_or(|t| t <= s.t_ns) {
                commanded = true;
                let (command, mut record, _) = a.pending.remove(k);
                a.trainer.on_command(command, &mut a.events);
                record.time = proto::Time::from_ns(s.t_ns);
                if let Some(tx) = recorder {
                    let _full = tx.try_send(RecMsg::Command(record)).is_err();
                }
            } else {
                k += 1;
            }
        }
        a.trainer.on_sample(s, &mut a.events);
        if a.events.is_empty() && !commanded {
            return;
        }
        let state = a.trainer.state();
        if let Ok(mut v) = self.trainer_view.try_write()
            && let Some(v) = v.as_mut().filter(|v| v.session == a.session)
        {
            v.state = state.clone();
        }
        if a.events.is_empty() {
            self.notify(&proto::ServerMessage::TrainerState { state });
            return;
        }
        for event in a.events.drain(..) {
            if let Some(tx) = recorder {
                let _full = tx.try_send(RecMsg::Trainer(s.t_ns, event.clone())).is_err();
            }
            self.notify(&proto::ServerMessage::Trainer {
                event,
                state: state.clone(),
            });
        }
    }

    /// The tissues along the needle's path after one sample of the running attempt, when the
    /// track starts or the needle turns: to every client, kept for late ones, and recorded.
    fn attempt_path(
        &self,
        a: &mut Attempt,
        s: &Sample,
        recorder: Option<&std::sync::mpsc::SyncSender<RecMsg>>,
    ) {
        let Some(path) = a.path.as_mut().and_then(|p| p.on_sample(&s.model, s.t_ns)) else {
            return;
        };
        if let Some(tx) = recorder {
            let _full = tx.try_send(RecMsg::TissuePath(path.clone())).is_err();
        }
        let Ok(json) = serde_json::to_string(&proto::ServerMessage::TissuePath { path }) else {
            return;
        };
        let json: Arc<str> = Arc::from(json);
        if let Ok(mut v) = self.trainer_view.try_write()
            && let Some(v) = v.as_mut().filter(|v| v.session == a.session)
        {
            v.path = Some(Arc::clone(&json));
        }
        let _nobody = self.notices.send(json).is_err();
    }

    /// The running session's last `tissue_path` message (JSON), for a client that arrives
    /// mid-session: it follows the snapshot.
    pub fn tissue_path(&self) -> Option<Arc<str>> {
        let running = self
            .sessions
            .lock()
            .ok()
            .and_then(|s| s.current.as_ref().map(|v| v.id));
        let view = self.trainer_view.read().ok()?;
        view.as_ref()
            .filter(|v| Some(v.session) == running)
            .and_then(|v| v.path.clone())
    }

    /// Shuts the station down: force to zero first, the session closed, then the loop and the
    /// pump stopped. Returns why the loop stopped.
    pub fn shutdown(&self) -> Option<StopReason> {
        self.arm.disarm();
        std::thread::sleep(Duration::from_millis(5)); // a few ticks: the disarm has been applied
        self.finish_session(proto::Outcome::Interrupted);
        let reason = self
            .runner
            .lock()
            .ok()
            .and_then(|mut r| r.take())
            .map(|r| match r {
                Runner::Thread(t) => t.stop(),
                Runner::Touch(t, why) => {
                    let stopped = t.stop();
                    match (why.get(), stopped) {
                        (Some(reason), _) => reason.clone(),
                        (None, Ok(())) => StopReason::Requested,
                        (None, Err(e)) => StopReason::DeviceFailed(e.to_string()),
                    }
                }
            });
        self.pump_stop.store(true, Ordering::Relaxed);
        for f in self
            .finishing
            .lock()
            .map(|mut f| std::mem::take(&mut *f))
            .unwrap_or_default()
        {
            let _joined = f.join().is_ok();
        }
        if let Some(p) = self.pump.lock().ok().and_then(|mut p| p.take()) {
            let _joined = p.join().is_ok();
        }
        tracing::info!(?reason, "servo loop stopped with zero force");
        reason
    }
}

/// A session left running by a server that died (`kill -9`, power loss): its recording is
/// rewritten as a finished, indexed file with everything that reached the disk, and its events
/// go into the store. The session stays `interrupted`, with its data.
fn recover(store: &dyn crate::store::SessionStore, dir: &std::path::Path, id: i64, file: &str) {
    let path = dir.join(file);
    if !path.is_file() {
        tracing::warn!(session = id, path = %path.display(), "an interrupted session has no recording");
        return;
    }
    match crate::recording::repair(&path) {
        Ok(r) => {
            tracing::warn!(session = id, path = %path.display(), repair = ?r, "a session left running by a server that stopped abruptly is marked interrupted; its recording is recovered")
        }
        Err(e) => {
            tracing::error!(session = id, error = %e, "an interrupted session's recording cannot be repaired");
            return;
        }
    }
    match crate::recording::read(&path) {
        Ok(rec) => {
            let first = rec.inputs.first().map_or(0, |i| i.t_ns);
            let last = rec.inputs.last().map_or(0, |i| i.t_ns);
            let duration_s = last.saturating_sub(first) as f64 * 1e-9;
            if let Err(e) = store.recover_session(id, duration_s, &rec.events) {
                tracing::error!(session = id, error = %e, "an interrupted session's events cannot be stored");
            }
        }
        Err(e) => {
            tracing::error!(session = id, error = %e, "an interrupted session's recording cannot be read")
        }
    }
}

/// A servo sample as the HUD and the recording see it: millimetres to 1 um, forces to 1 mN,
/// angles to 1e-3 degree, pressures to 1 Pa, directions to 1e-6.
pub fn live_sample(s: &Sample, layer_names: &[String], tool: proto::Tool) -> proto::LiveSample {
    let m = &s.model;
    let a = m.angles();
    let f = &m.force;
    let mm = |v: f64| round_to(v, LENGTH_STEP_MM);
    let n = |v: f64| round_to(v, FORCE_STEP_N);
    let v3 = |v: &Vector3<f64>, r: &dyn Fn(f64) -> f64| [r(v.x), r(v.y), r(v.z)];
    proto::LiveSample {
        tick: (s.tick % (1u64 << 32)) as u32,
        time: proto::Time::from_ns(s.t_ns),
        in_tissue: m.in_tissue,
        // The tip at the device input's own resolution: with a motion scale of 1 it is the input's
        // position digit for digit, which a recording's compression then stores once.
        tip_mm: v3(&s.tip_mm, &|v| round_to(v, 1e-4)),
        direction: v3(&m.direction, &|v| round_to(v, 1e-6)),
        depth_mm: mm(m.depth_mm),
        front_mm: mm(m.front_mm),
        layer: m.layer.and_then(|i| layer_names.get(i)).cloned(),
        stage: if m.stage == Stage::Pre {
            proto::StageMsg::Pre
        } else {
            proto::StageMsg::Post
        },
        force: proto::ForceParts {
            axial_n: n(f.axial_n),
            stiffness_n: n(f.stiffness_n),
            cutting_friction_n: n(f.cutting_friction_n),
            shaft_friction_n: n(f.shaft_friction_n),
            damping_n: n(f.damping_n),
            bending_n: n(f.bending_n),
        },
        model_force_n: v3(&m.force_n, &n),
        // Towards zero, so that the wire never shows more than the device was sent (at the
        // device's limit, rounding to nearest could add half a millinewton per axis).
        rendered_force_n: v3(&s.rendered_force_n, &|v| {
            (v / FORCE_STEP_N).trunc() * FORCE_STEP_N
        }),
        vertical_deg: round_to(a.vertical_deg, 1e-3),
        horizontal_deg: round_to(a.horizontal_deg, 1e-3),
        pressure_kpa: s
            .plunger_pressed
            .then_some(round_to(m.pressure_kpa, PRESSURE_STEP_KPA)),
        buttons: s.device.buttons,
        syringe_fitted: s.syringe_fitted,
        plunger_pressed: s.plunger_pressed,
        syringe: syringe_state(s),
        tool,
        safety_gain: round_to(s.safety_gain, 1e-4),
    }
}

/// The fitted syringe as the HUD and the recording see it: pressure to 10 Pa, the plunger to
/// 1 um, force to 1 mN, volumes to 0.1 uL (finer than the digits carry meaning, coarse enough
/// that a held plunger's samples repeat and a recording's compression stores them once).
fn syringe_state(s: &Sample) -> Option<proto::SyringeState> {
    let y = &s.syringe;
    s.syringe_fitted.then(|| proto::SyringeState {
        contents: crate::recording::contents_msg(s.syringe_contents),
        pressure_kpa: round_to(y.pressure_kpa, 1e-2),
        plunger_mm: round_to(y.plunger_mm, LENGTH_STEP_MM),
        barrel_ml: round_to(y.barrel_ml, 1e-4),
        force_n: round_to(y.force_n, FORCE_STEP_N),
        injected_ml: round_to(y.injected_ml, 1e-4),
    })
}

/// A small stand-in for anyhow inside the library: errors as sentences.
pub mod anyhow_like {
    /// A failure, as a sentence.
    #[derive(Debug, thiserror::Error)]
    #[error("{0}")]
    pub struct Error(pub String);

    /// The result type.
    pub type Result<T> = std::result::Result<T, Error>;

    /// An error from a sentence.
    pub fn msg(s: String) -> Error {
        Error(s)
    }
}
