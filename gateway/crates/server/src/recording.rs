//! A session's recording: one MCAP file (the official `mcap` crate), JSON messages with JSON
//! Schema, zstd chunks with an index, readable by Foxglove and the MCAP tools as they are.
//!
//! Channels: `/tuohy/setup` (once: the session, the device, the loop's motion scale, the
//! software version and the parameter files' text, so that a recording alone explains the
//! session), `/tuohy/sample` (every servo tick: the sample as the HUD sees it, and in its `input`
//! field the tick's device input exactly, which is what `--device replay:FILE` plays),
//! `/tuohy/command` (every command a client sent: sliders, tool, buttons, session; the trainer's
//! at the sample before which the trainer applied them), `/tuohy/trainer` (what the trainer
//! decided: challenges, steps, messages, warnings),
//! `/tuohy/event`, `/tuohy/tissue_path` (the tissues along the needle's path, whenever the
//! pump casts it: a track's start, a turn), and `/tuohy/needle_pose` as `foxglove.PoseInFrame` at 50 Hz (Foxglove's 3D
//! panel needs no more; one message a tick is the sample's, and each costs the file 16 bytes of
//! index). The current chunk is cut
//! about once a second, so a crash loses at most the last second; the writer is finished
//! explicitly and its result returned (dropping it would swallow errors).
//!
//! [`read`] reads a recording back, finished or torn by a crash; [`repair`] rewrites a torn one
//! as a finished, indexed file. The recorder runs off the servo thread; nothing here is called
//! from the tick.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tuohy_haptics::replay::ReplayFrame;
use tuohy_haptics::servo::Sample;
use tuohy_haptics::{DeviceState, RecordedInputs};
use tuohy_model::Influences;
use tuohy_model::syringe::Contents;
use tuohy_protocol as proto;

/// How often the current chunk is written out, ns: the most a crash can lose.
pub const CHUNK_EVERY_NS: u64 = 1_000_000_000;

/// The needle's pose goes out every this many ticks (50 Hz).
pub const POSE_EVERY_TICKS: u64 = 20;

/// A recording that cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create the recording {path}: {source}")]
    Create {
        /// Where.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP writer failed (the message names the cause beneath: "No space left on device").
    #[error("recording {path}: {}", with_causes(source))]
    Mcap {
        /// Where.
        path: String,
        /// Why.
        source: mcap::McapError,
    },
}

/// An error and the errors beneath it, as one line: mcap's I/O error says only "I/O error from
/// writing", its cause says why.
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut line = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        line.push_str(": ");
        line.push_str(&c.to_string());
        cause = c.source();
    }
    line
}

/// A recording that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file cannot be read.
    #[error("cannot read the recording {path}: {source}")]
    Io {
        /// Where.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// It is not an MCAP file, or its start is damaged.
    #[error("{path} is not a readable MCAP recording: {source}")]
    NotMcap {
        /// Where.
        path: String,
        /// Why.
        source: mcap::McapError,
    },
    /// It has no set-up message: not one of ours, or cut before its first message.
    #[error("{path} has no /tuohy/setup message: it is not a Tuohy session recording")]
    NoSetup {
        /// Where.
        path: String,
    },
    /// The first sample does not say its period.
    #[error("{path}: sample message {index} has no dt_ns and no sample before it")]
    NoPeriod {
        /// Where.
        path: String,
        /// Its place in the file.
        index: usize,
    },
    /// A message does not decode.
    #[error("{path}: message {index} on {topic} does not decode: {source}")]
    BadMessage {
        /// Where.
        path: String,
        /// Its channel.
        topic: String,
        /// Its place in the file.
        index: usize,
        /// Why.
        source: serde_json::Error,
    },
}

/// What a recording starts with.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Setup {
    /// The session.
    pub session: proto::SessionView,
    /// The device.
    pub device: proto::DeviceView,
    /// Patient millimetres per device millimetre (the loop's motion scale).
    pub motion_scale: f64,
    /// The gateway's version.
    pub software_version: String,
    /// Every parameter file the model was built from: `(name, text)`.
    pub parameter_files: Vec<(String, String)>,
    /// The spine as the session felt and drew it (its bone pieces among it), so that the player
    /// draws the same; absent in a recording made before it was recorded.
    #[serde(default)]
    pub anatomy: Option<tuohy_trainer::Anatomy>,
    /// Whether the samples carry the physical syringe's state while it is fitted (false in a
    /// recording made before the syringe was a physical one: its replay checks the gauge alone).
    #[serde(default)]
    pub records_syringe: bool,
    /// The second device that held the syringe's plunger, if one did (its limits rebuild the
    /// coupling a replay feels the recorded frames through).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub syringe_device: Option<proto::DeviceView>,
}

/// The `input` field of every recorded sample: the tick's device input at the loop's resolution
/// and its period, exactly as the loop took them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TickInput {
    /// The period the model was stepped by, ns: only where it is not the time since the previous
    /// sample (the first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_ns: Option<u64>,
    /// The stylus tip, mm, device frame.
    pub position_mm: [f64; 3],
    /// The gimbal's rotation, `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
    /// The tip's velocity, mm/s, device frame.
    pub velocity_mm_s: [f64; 3],
    /// The hottest motor's temperature (0..1), if the device reports it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_temperature: Option<f64>,
    /// The sliders, in the first tick and whenever they changed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub influences: Option<proto::InfluencesMsg>,
    /// Whether the stylus felt the patient's back (palpation, swabbing) instead of the needle.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub palpating: bool,
    /// The second device holding the syringe's plunger, where there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub syringe_device: Option<StylusInput>,
    /// How hard the simulated thumb pressed, 0..1, where it was not a full press.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thumb_press: Option<f64>,
}

/// A second device's frame as the loop took it (device frame, the loop's resolution).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StylusInput {
    /// The stylus tip, mm.
    pub position_mm: [f64; 3],
    /// The gimbal's rotation, `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
    /// The tip's velocity, mm/s.
    pub velocity_mm_s: [f64; 3],
    /// Buttons held.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub buttons: u8,
    /// The hottest motor's temperature (0..1), if the device reports it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_temperature: Option<f64>,
}

fn is_zero(b: &u8) -> bool {
    *b == 0
}

impl StylusInput {
    /// A device's state as recorded.
    pub fn of(d: &DeviceState) -> Self {
        let c = d.rotation.coords;
        Self {
            position_mm: d.position_mm.into(),
            rotation_xyzw: [c.x, c.y, c.z, c.w],
            velocity_mm_s: d.velocity_mm_s.into(),
            buttons: d.buttons,
            motor_temperature: d.motor_temperature,
        }
    }

    /// The device's state again, exactly as the loop took it.
    pub fn state(&self) -> DeviceState {
        let [x, y, z, w] = self.rotation_xyzw;
        DeviceState {
            position_mm: self.position_mm.into(),
            rotation: nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                w, x, y, z,
            )),
            velocity_mm_s: self.velocity_mm_s.into(),
            buttons: self.buttons,
            motor_temperature: self.motor_temperature,
        }
    }
}

/// A `/tuohy/sample` message: what the HUD and the player show of a tick, and the tick's input.
///
/// Its time is the message's log time. What follows from the rest (the needle's direction and
/// angles, from the input's rotation: [`RecordedSample::direction`]) or what a replay recomputes
/// exactly (the force's parts, the force rendered from the model's force and the safety gain,
/// the deepest point of the track) is left out: at 1 kHz every field costs a recording's size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RecordedSample {
    /// The servo tick (wraps after 49 days).
    pub tick: u32,
    /// Whether the tip is under the skin.
    pub in_tissue: bool,
    /// The needle tip, mm, patient frame.
    pub tip_mm: proto::Vec3,
    /// Depth along the insertion axis, mm.
    pub depth_mm: f64,
    /// The tissue at the tip, or null outside.
    pub layer: Option<String>,
    /// Its stage.
    pub stage: proto::StageMsg,
    /// The model's axial force, N (positive resists insertion).
    pub axial_n: f64,
    /// The model's force on the needle, N, patient frame.
    pub model_force_n: proto::Vec3,
    /// The saline gauge, kPa, while the plunger is held.
    pub pressure_kpa: Option<f64>,
    /// Buttons held.
    pub buttons: u8,
    /// Whether the saline syringe is fitted.
    pub syringe_fitted: bool,
    /// Whether the plunger is pressed.
    pub plunger_pressed: bool,
    /// The syringe, while one is fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub syringe: Option<proto::SyringeState>,
    /// The instrument in hand.
    pub tool: proto::Tool,
    /// The safety layer's gain (0 to 1).
    pub safety_gain: f64,
    /// The tick's input.
    pub input: TickInput,
}

impl RecordedSample {
    /// The recorded form of a live sample and its tick's input.
    pub fn of(live: proto::LiveSample, input: TickInput) -> Self {
        Self {
            tick: live.tick,
            in_tissue: live.in_tissue,
            tip_mm: live.tip_mm,
            depth_mm: live.depth_mm,
            layer: live.layer,
            stage: live.stage,
            axial_n: live.force.axial_n,
            model_force_n: live.model_force_n,
            pressure_kpa: live.pressure_kpa,
            buttons: live.buttons,
            syringe_fitted: live.syringe_fitted,
            plunger_pressed: live.plunger_pressed,
            syringe: live.syringe,
            tool: live.tool,
            safety_gain: live.safety_gain,
            input,
        }
    }

    /// The needle's direction (unit, hub to tip): the stylus's -Z through the input's rotation
    /// (the loop's device-to-patient map is a pure scale, so the frames' directions agree).
    pub fn direction(&self) -> [f64; 3] {
        let [x, y, z, w] = self.input.rotation_xyzw;
        let q = nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(w, x, y, z));
        (q * nalgebra::Vector3::new(0.0, 0.0, -1.0)).into()
    }
}

/// A recorded sample as read back: its time (the message's log time) and its JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleData {
    /// When, ns (the loop's clock).
    pub t_ns: u64,
    /// A [`RecordedSample`] as JSON.
    pub json: Vec<u8>,
}

/// One tick's input as a replay needs it, read from a recorded sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceInput {
    /// The servo tick (as recorded: it wraps at 2^32).
    pub tick: u32,
    /// When the tick started, ns (the loop's clock).
    pub t_ns: u64,
    /// Buttons held.
    pub buttons: u8,
    /// Whether the saline syringe was fitted.
    pub syringe_fitted: bool,
    /// Whether the plunger was pressed.
    pub plunger_pressed: bool,
    /// What the fitted syringe held, where the recording says.
    pub syringe_contents: Option<proto::SyringeContents>,
    /// The period the model was stepped by, ns.
    pub dt_ns: u64,
    /// The rest of the tick's input.
    pub input: TickInput,
}

/// The fields of a recorded sample that make its [`DeviceInput`].
#[derive(Deserialize)]
struct InputFields {
    tick: u32,
    buttons: u8,
    syringe_fitted: bool,
    plunger_pressed: bool,
    #[serde(default)]
    syringe: Option<SyringeContentsField>,
    input: TickInput,
}

/// The model's syringe contents for the wire's.
pub fn contents_of(c: proto::SyringeContents) -> Contents {
    match c {
        proto::SyringeContents::Saline => Contents::Saline,
        proto::SyringeContents::Air => Contents::Air,
    }
}

/// The wire's syringe contents for the model's.
pub fn contents_msg(c: Contents) -> proto::SyringeContents {
    match c {
        Contents::Saline => proto::SyringeContents::Saline,
        Contents::Air => proto::SyringeContents::Air,
    }
}

/// The part of a recorded syringe state that is the tick's input.
#[derive(Deserialize)]
struct SyringeContentsField {
    contents: proto::SyringeContents,
}

impl DeviceInput {
    /// The frame a replay gives the loop.
    pub fn frame(&self) -> ReplayFrame {
        let i = &self.input;
        let needle = StylusInput {
            position_mm: i.position_mm,
            rotation_xyzw: i.rotation_xyzw,
            velocity_mm_s: i.velocity_mm_s,
            buttons: self.buttons,
            motor_temperature: i.motor_temperature,
        };
        ReplayFrame {
            t_ns: self.t_ns,
            dt_ns: self.dt_ns,
            state: needle.state(),
            inputs: RecordedInputs {
                syringe_fitted: Some(self.syringe_fitted),
                syringe_contents: self.syringe_contents.map(contents_of),
                plunger_pressed: Some(self.plunger_pressed),
                influences: i.influences.map(influences_of),
                palpating: Some(i.palpating),
                syringe_device: i.syringe_device.as_ref().map(StylusInput::state),
                thumb_press: Some(i.thumb_press.unwrap_or(1.0)),
            },
        }
    }
}

/// The model's sliders from the wire's.
pub fn influences_of(i: proto::InfluencesMsg) -> Influences {
    Influences {
        stiffness: i.stiffness,
        damping: i.damping,
        static_friction: i.static_friction,
        dynamic_friction: i.dynamic_friction,
        pop_through: i.pop_through,
        punctured_static_friction: i.punctured_static_friction,
        punctured_dynamic_friction: i.punctured_dynamic_friction,
        bending: i.bending,
    }
}

/// The wire's sliders from the model's.
pub fn influences_msg(i: &Influences) -> proto::InfluencesMsg {
    proto::InfluencesMsg {
        stiffness: i.stiffness,
        damping: i.damping,
        static_friction: i.static_friction,
        dynamic_friction: i.dynamic_friction,
        pop_through: i.pop_through,
        punctured_static_friction: i.punctured_static_friction,
        punctured_dynamic_friction: i.punctured_dynamic_friction,
        bending: i.bending,
    }
}

/// A command a client sent, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CommandRecord {
    /// When it was taken (the loop's clock).
    pub time: proto::Time,
    /// The connection that sent it.
    pub client: u64,
    /// What it asked.
    pub command: proto::ClientMessage,
    /// Why it was refused, if it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

/// `foxglove.PoseInFrame`'s JSON Schema (Foxglove's published schema, the fields we write).
const POSE_IN_FRAME_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;

/// A recorded time as it reads back (`{sec, nsec}`).
#[derive(Debug, Clone, Copy, serde::Deserialize)]
pub struct TimeIn {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds.
    pub nsec: u32,
}

impl TimeIn {
    /// Nanoseconds.
    pub fn as_ns(&self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }

    /// Seconds.
    pub fn secs(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nsec) * 1e-9
    }
}

/// An MCAP recording being written.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    sample: u16,
    command: u16,
    trainer: u16,
    event: u16,
    pose: u16,
    tissue_path: u16,
    sequence: u32,
    last_chunk_ns: u64,
    last_influences: Option<Influences>,
    last_tick_ns: Option<u64>,
    buffer: Vec<u8>,
}

fn schema_json<T: schemars::JsonSchema>() -> Vec<u8> {
    serde_json::to_vec(&schemars::schema_for!(T)).unwrap_or_default()
}

impl Recorder {
    /// Creates `path` and writes the set-up, at `t_ns`.
    pub fn create(path: &Path, setup: &Setup, t_ns: u64) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.display().to_string(),
            source,
        })?;
        let p = path.display().to_string();
        let mcap_err = |source| RecordError::Mcap {
            path: p.clone(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // One thread: the recorder's CPU is its own thread's, and nothing else competes
            // with the servo loop for the cores.
            .compression_threads(0)
            // zstd level 9: about a sixth smaller than the default 3 for ~2 % of a core.
            .compression_level(9)
            .profile("")
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let none = BTreeMap::new();
        let channel = |w: &mut mcap::Writer<BufWriter<File>>,
                       name: &str,
                       schema: &[u8],
                       topic: &str|
         -> Result<u16, RecordError> {
            let s = w.add_schema(name, "jsonschema", schema).map_err(mcap_err)?;
            w.add_channel(s, topic, "json", &none).map_err(mcap_err)
        };
        let setup_ch = channel(
            &mut writer,
            "tuohy.Setup",
            &schema_json::<Setup>(),
            "/tuohy/setup",
        )?;
        let sample = channel(
            &mut writer,
            "tuohy.Sample",
            &schema_json::<RecordedSample>(),
            "/tuohy/sample",
        )?;
        let command = channel(
            &mut writer,
            "tuohy.Command",
            &schema_json::<CommandRecord>(),
            "/tuohy/command",
        )?;
        let trainer = channel(
            &mut writer,
            "tuohy.TrainerEvent",
            &schema_json::<tuohy_trainer::TrainerEvent>(),
            "/tuohy/trainer",
        )?;
        let event = channel(
            &mut writer,
            "tuohy.Event",
            &schema_json::<proto::Event>(),
            "/tuohy/event",
        )?;
        let pose = channel(
            &mut writer,
            "foxglove.PoseInFrame",
            POSE_IN_FRAME_SCHEMA.as_bytes(),
            "/tuohy/needle_pose",
        )?;
        let tissue_path = channel(
            &mut writer,
            "tuohy.TissuePath",
            &schema_json::<proto::TissuePath>(),
            "/tuohy/tissue_path",
        )?;
        let mut rec = Self {
            writer,
            path: path.to_path_buf(),
            sample,
            command,
            trainer,
            event,
            pose,
            tissue_path,
            sequence: 0,
            last_chunk_ns: t_ns,
            last_influences: None,
            last_tick_ns: None,
            buffer: Vec::with_capacity(1024),
        };
        let data = serde_json::to_vec(setup).unwrap_or_default();
        rec.write(setup_ch, t_ns, &data)?;
        Ok(rec)
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.display().to_string(),
            source,
        }
    }

    fn write(&mut self, channel_id: u16, t_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.mcap_err(e))?;
        if t_ns.saturating_sub(self.last_chunk_ns) >= CHUNK_EVERY_NS {
            // Cut the chunk and push it to the file: a crash now loses at most this second.
            self.writer.flush().map_err(|e| self.mcap_err(e))?;
            self.last_chunk_ns = t_ns;
        }
        Ok(())
    }

    /// Records one servo tick: its sample as the HUD sees it (`live`) with the tick's device
    /// input, and every tenth tick the needle's pose.
    pub fn tick(&mut self, s: &Sample, live: proto::LiveSample) -> Result<(), RecordError> {
        let changed = (self.last_influences != Some(s.influences)).then_some(s.influences);
        self.last_influences = Some(s.influences);
        let needle = StylusInput::of(&s.device);
        let follows = self
            .last_tick_ns
            .is_some_and(|t| s.t_ns.checked_sub(t) == Some(s.dt_ns));
        self.last_tick_ns = Some(s.t_ns);
        let record = RecordedSample::of(
            live,
            TickInput {
                dt_ns: (!follows).then_some(s.dt_ns),
                position_mm: needle.position_mm,
                rotation_xyzw: needle.rotation_xyzw,
                velocity_mm_s: needle.velocity_mm_s,
                motor_temperature: needle.motor_temperature,
                influences: changed.as_ref().map(influences_msg),
                palpating: s.palpating,
                syringe_device: s.syringe_device.as_ref().map(StylusInput::of),
                thumb_press: (s.thumb_press != 1.0).then_some(s.thumb_press),
            },
        );
        let mut buf = std::mem::take(&mut self.buffer);
        buf.clear();
        let _ = serde_json::to_writer(&mut buf, &record).is_ok(); // plain data: cannot fail
        let written = self.write(self.sample, s.t_ns, &buf);
        self.buffer = buf;
        written?;
        if !s.tick.is_multiple_of(POSE_EVERY_TICKS) {
            return Ok(());
        }
        let q = nalgebra::UnitQuaternion::rotation_between(
            &nalgebra::Vector3::new(0.0, 0.0, -1.0),
            &s.model.direction,
        )
        .unwrap_or_else(nalgebra::UnitQuaternion::identity)
        .coords;
        let round = |v: f64| tuohy_haptics::device::round_to(v, 1e-7);
        self.pose(s.t_ns, record.tip_mm, [q.x, q.y, q.z, q.w].map(round))
    }

    /// Records what the trainer decided.
    pub fn trainer(
        &mut self,
        t_ns: u64,
        e: &tuohy_trainer::TrainerEvent,
    ) -> Result<(), RecordError> {
        let data = serde_json::to_vec(e).unwrap_or_default();
        self.write(self.trainer, t_ns, &data)
    }

    /// Records a command a client sent.
    pub fn command(&mut self, c: &CommandRecord) -> Result<(), RecordError> {
        let data = serde_json::to_vec(c).unwrap_or_default();
        self.write(self.command, c.time.as_ns(), &data)
    }

    /// Records the needle's pose (tip in mm, patient frame; orientation `[x, y, z, w]`).
    pub fn pose(
        &mut self,
        t_ns: u64,
        tip_mm: [f64; 3],
        orientation_xyzw: [f64; 4],
    ) -> Result<(), RecordError> {
        let time = proto::Time::from_ns(t_ns);
        // Foxglove's poses are in metres; 0.1 um is the loop's own resolution.
        let [x, y, z] = tip_mm.map(|v| v / 1e3);
        let [qx, qy, qz, qw] = orientation_xyzw;
        let pose = format!(
            r#"{{"timestamp":{{"sec":{},"nsec":{}}},"frame_id":"patient","pose":{{"position":{{"x":{x},"y":{y},"z":{z}}},"orientation":{{"x":{qx},"y":{qy},"z":{qz},"w":{qw}}}}}}}"#,
            time.sec, time.nsec
        );
        self.write(self.pose, t_ns, pose.as_bytes())
    }

    /// Records the tissues along the needle's path, at the sample they were cast at.
    pub fn tissue_path(&mut self, path: &proto::TissuePath) -> Result<(), RecordError> {
        let data = serde_json::to_vec(path).unwrap_or_default();
        self.write(self.tissue_path, path.time.as_ns(), &data)
    }

    /// Records an event.
    pub fn event(&mut self, event: &proto::Event) -> Result<(), RecordError> {
        let data = serde_json::to_vec(event).unwrap_or_default();
        self.write(self.event, event.time.as_ns(), &data)
    }

    /// Records a sample made elsewhere (for tools and tests that make recordings).
    pub fn recorded_sample(&mut self, t_ns: u64, s: &RecordedSample) -> Result<(), RecordError> {
        let data = serde_json::to_vec(s).unwrap_or_default();
        self.write(self.sample, t_ns, &data)
    }

    /// Finishes the file (summary, indexes) and says where it is.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(self.path)
    }
}

/// A recording as read back.
#[derive(Debug, Clone)]
pub struct ReadBack {
    /// The set-up.
    pub setup: Setup,
    /// Every tick's input, in order (one per sample).
    pub inputs: Vec<DeviceInput>,
    /// Every sample, as recorded (decode the fields you need).
    pub samples: Vec<SampleData>,
    /// Every event.
    pub events: Vec<proto::Event>,
    /// Every command.
    pub commands: Vec<CommandRecord>,
    /// What the trainer decided.
    pub trainer: Vec<tuohy_trainer::TrainerEvent>,
    /// Whether the file was finished (its summary and index written); false for a recording
    /// torn by a crash, read up to the tear.
    pub finished: bool,
}

/// Reads a recording, finished or torn by a crash (up to the tear).
pub fn read(path: &Path) -> Result<ReadBack, ReadError> {
    let p = || path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io { path: p(), source })?;
    read_bytes(&bytes, &p())
}

/// [`read`] from memory; `name` names the file in errors.
pub fn read_bytes(bytes: &[u8], name: &str) -> Result<ReadBack, ReadError> {
    let path = || name.to_owned();
    let stream = mcap::MessageStream::new(bytes).map_err(|source| ReadError::NotMcap {
        path: path(),
        source,
    })?;
    let finished = matches!(mcap::Summary::read(bytes), Ok(Some(_)));
    let mut setup = None;
    let (mut inputs, mut samples, mut events, mut commands, mut trainer) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (index, m) in stream.enumerate() {
        let m = match m {
            Ok(m) => m,
            // The first message must read: a file torn inside its header is not a recording.
            Err(source) if index == 0 => {
                return Err(ReadError::NotMcap {
                    path: path(),
                    source,
                });
            }
            Err(_) => break, // the torn end of a crashed session: keep what is there
        };
        let bad = |source| ReadError::BadMessage {
            path: path(),
            topic: m.channel.topic.clone(),
            index,
            source,
        };
        match m.channel.topic.as_str() {
            "/tuohy/setup" => setup = Some(serde_json::from_slice(&m.data).map_err(bad)?),
            "/tuohy/sample" => {
                let f: InputFields = serde_json::from_slice(&m.data).map_err(bad)?;
                let after = inputs.last().map(|i: &DeviceInput| i.t_ns);
                let dt_ns = f
                    .input
                    .dt_ns
                    .or_else(|| after.and_then(|t| m.log_time.checked_sub(t)))
                    .ok_or_else(|| ReadError::NoPeriod {
                        path: path(),
                        index,
                    })?;
                inputs.push(DeviceInput {
                    tick: f.tick,
                    t_ns: m.log_time,
                    dt_ns,
                    buttons: f.buttons,
                    syringe_fitted: f.syringe_fitted,
                    plunger_pressed: f.plunger_pressed,
                    syringe_contents: f.syringe.map(|s| s.contents),
                    input: f.input,
                });
                samples.push(SampleData {
                    t_ns: m.log_time,
                    json: m.data.into_owned(),
                });
            }
            "/tuohy/event" => events.push(serde_json::from_slice(&m.data).map_err(bad)?),
            "/tuohy/command" => commands.push(serde_json::from_slice(&m.data).map_err(bad)?),
            "/tuohy/trainer" => trainer.push(serde_json::from_slice(&m.data).map_err(bad)?),
            _ => {}
        }
    }
    let setup = setup.ok_or_else(|| ReadError::NoSetup { path: path() })?;
    Ok(ReadBack {
        setup,
        inputs,
        samples,
        events,
        commands,
        trainer,
        finished,
    })
}

/// What [`repair`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Repair {
    /// The file was finished already; nothing was changed.
    AlreadyFinished,
    /// The file was torn; it was rewritten with every message that survived, finished and indexed.
    Rewritten {
        /// How many messages it kept.
        messages: usize,
    },
}

/// A torn recording (a crashed session) rewritten as a finished, indexed one with every message
/// that survived. The new file replaces the old one only once it is complete.
pub fn repair(path: &Path) -> Result<Repair, RecordError> {
    let p = path.display().to_string();
    let io = |source| RecordError::Create {
        path: p.clone(),
        source,
    };
    let mcap_err = |source| RecordError::Mcap {
        path: p.clone(),
        source,
    };
    let bytes = std::fs::read(path).map_err(io)?;
    if matches!(mcap::Summary::read(&bytes), Ok(Some(_))) {
        return Ok(Repair::AlreadyFinished);
    }
    let tmp = path.with_extension("mcap.repairing");
    let file = File::create(&tmp).map_err(io)?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .create(BufWriter::new(file))
        .map_err(mcap_err)?;
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut messages = 0;
    for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
        let Ok(m) = m else { break };
        let id = match channels.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let schema = match &m.channel.schema {
                    Some(s) => writer
                        .add_schema(&s.name, &s.encoding, &s.data)
                        .map_err(mcap_err)?,
                    None => 0,
                };
                let id = writer
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(mcap_err)?;
                channels.insert(m.channel.id, id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        writer
            .write_to_known_channel(&header, &m.data)
            .map_err(mcap_err)?;
        messages += 1;
    }
    writer.finish().map_err(mcap_err)?;
    drop(writer);
    std::fs::rename(&tmp, path).map_err(io)?;
    Ok(Repair::Rewritten { messages })
}
