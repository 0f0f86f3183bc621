//! A session's recording: one MCAP file (the official `mcap` crate), JSON messages with JSON
//! Schema, zstd chunks with an index, readable by Foxglove and the MCAP tools as they are.
//!
//! Channels: `/tuohy/setup` (once: the session, the device, the loop's motion scale, the
//! software version and the parameter files' text, so that a recording alone explains the
//! session), `/tuohy/sample` (every servo sample, as the HUD sees it), `/tuohy/input` (every
//! tick's device input and the loop's own inputs, exactly: what `--device replay:FILE` plays),
//! `/tuohy/command` (every command a client sent: sliders, tool, buttons, session),
//! `/tuohy/event`, and `/tuohy/needle_pose` as `foxglove.PoseInFrame`. The current chunk is cut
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
use tuohy_protocol as proto;

/// How often the current chunk is written out, ns: the most a crash can lose.
pub const CHUNK_EVERY_NS: u64 = 1_000_000_000;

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
    /// The MCAP writer failed.
    #[error("recording {path}: {source}")]
    Mcap {
        /// Where.
        path: String,
        /// Why.
        source: mcap::McapError,
    },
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
}

/// One tick's input, exactly as the loop took it (the device's state at the loop's resolution,
/// the loop's period and its own inputs): what a replay plays back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DeviceInput {
    /// The servo tick.
    pub tick: u64,
    /// When the tick started, ns (the loop's clock).
    pub t_ns: u64,
    /// The period the model was stepped by, ns.
    pub dt_ns: u64,
    /// The stylus tip, mm, device frame.
    pub position_mm: [f64; 3],
    /// The gimbal's rotation, `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
    /// The tip's velocity, mm/s, device frame.
    pub velocity_mm_s: [f64; 3],
    /// Buttons held.
    pub buttons: u8,
    /// The hottest motor's temperature (0..1), if the device reports it.
    pub motor_temperature: Option<f64>,
    /// Whether the saline syringe was fitted.
    pub syringe_fitted: bool,
    /// Whether the plunger was pressed.
    pub plunger_pressed: bool,
    /// The sliders, in the first tick and whenever they changed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub influences: Option<proto::InfluencesMsg>,
}

impl DeviceInput {
    /// The frame a replay gives the loop.
    pub fn frame(&self) -> ReplayFrame {
        let [x, y, z, w] = self.rotation_xyzw;
        ReplayFrame {
            t_ns: self.t_ns,
            dt_ns: self.dt_ns,
            state: DeviceState {
                position_mm: self.position_mm.into(),
                rotation: nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                    w, x, y, z,
                )),
                velocity_mm_s: self.velocity_mm_s.into(),
                buttons: self.buttons,
                motor_temperature: self.motor_temperature,
            },
            inputs: RecordedInputs {
                syringe_fitted: Some(self.syringe_fitted),
                plunger_pressed: Some(self.plunger_pressed),
                influences: self.influences.map(influences_of),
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
    input: u16,
    command: u16,
    event: u16,
    pose: u16,
    sequence: u32,
    last_chunk_ns: u64,
    last_influences: Option<Influences>,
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
            "tuohy.LiveSample",
            &schema_json::<proto::LiveSample>(),
            "/tuohy/sample",
        )?;
        let input = channel(
            &mut writer,
            "tuohy.DeviceInput",
            &schema_json::<DeviceInput>(),
            "/tuohy/input",
        )?;
        let command = channel(
            &mut writer,
            "tuohy.Command",
            &schema_json::<CommandRecord>(),
            "/tuohy/command",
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
        let mut rec = Self {
            writer,
            path: path.to_path_buf(),
            sample,
            input,
            command,
            event,
            pose,
            sequence: 0,
            last_chunk_ns: t_ns,
            last_influences: None,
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

    /// Records one servo tick: its sample as the HUD sees it (`live`), its device input, and the
    /// needle's pose.
    pub fn tick(&mut self, s: &Sample, live: &proto::LiveSample) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buffer);
        buf.clear();
        let _ = serde_json::to_writer(&mut buf, live).is_ok(); // plain data: cannot fail
        self.write(self.sample, s.t_ns, &buf)?;
        let changed = (self.last_influences != Some(s.influences)).then_some(s.influences);
        self.last_influences = Some(s.influences);
        let c = s.device.rotation.coords;
        let input = DeviceInput {
            tick: s.tick,
            t_ns: s.t_ns,
            dt_ns: s.dt_ns,
            position_mm: s.device.position_mm.into(),
            rotation_xyzw: [c.x, c.y, c.z, c.w],
            velocity_mm_s: s.device.velocity_mm_s.into(),
            buttons: s.device.buttons,
            motor_temperature: s.device.motor_temperature,
            syringe_fitted: s.syringe_fitted,
            plunger_pressed: s.plunger_pressed,
            influences: changed.as_ref().map(influences_msg),
        };
        buf.clear();
        let _ = serde_json::to_writer(&mut buf, &input).is_ok();
        self.write(self.input, s.t_ns, &buf)?;
        self.buffer = buf;
        let q = nalgebra::UnitQuaternion::rotation_between(
            &nalgebra::Vector3::new(0.0, 0.0, -1.0),
            &s.model.direction,
        )
        .unwrap_or_else(nalgebra::UnitQuaternion::identity)
        .coords;
        let round = |v: f64| (v * 1e7).round() / 1e7;
        self.pose(s.t_ns, live.tip_mm, [q.x, q.y, q.z, q.w].map(round))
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
        let [x, y, z] = tip_mm.map(|v| (v * 1e4).round() / 1e7);
        let [qx, qy, qz, qw] = orientation_xyzw;
        let pose = format!(
            r#"{{"timestamp":{{"sec":{},"nsec":{}}},"frame_id":"patient","pose":{{"position":{{"x":{x},"y":{y},"z":{z}}},"orientation":{{"x":{qx},"y":{qy},"z":{qz},"w":{qw}}}}}}}"#,
            time.sec, time.nsec
        );
        self.write(self.pose, t_ns, pose.as_bytes())
    }

    /// Records an event.
    pub fn event(&mut self, event: &proto::Event) -> Result<(), RecordError> {
        let data = serde_json::to_vec(event).unwrap_or_default();
        self.write(self.event, event.time.as_ns(), &data)
    }

    /// Records a sample already encoded as JSON (for tools that make recordings).
    pub fn raw_sample(&mut self, t_ns: u64, json: &[u8]) -> Result<(), RecordError> {
        self.write(self.sample, t_ns, json)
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
    /// Every tick's input, in order.
    pub inputs: Vec<DeviceInput>,
    /// Every sample, as recorded (JSON; decode the fields you need).
    pub samples: Vec<Vec<u8>>,
    /// Every event.
    pub events: Vec<proto::Event>,
    /// Every command.
    pub commands: Vec<CommandRecord>,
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
    let (mut inputs, mut samples, mut events, mut commands) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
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
            "/tuohy/input" => inputs.push(serde_json::from_slice(&m.data).map_err(bad)?),
            "/tuohy/sample" => samples.push(m.data.into_owned()),
            "/tuohy/event" => events.push(serde_json::from_slice(&m.data).map_err(bad)?),
            "/tuohy/command" => commands.push(serde_json::from_slice(&m.data).map_err(bad)?),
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
