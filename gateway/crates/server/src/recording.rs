//! A session's recording: one MCAP file (the official `mcap` crate), JSON messages with JSON
//! Schema, zstd chunks with an index, readable by Foxglove and the MCAP tools as they are.
//!
//! Channels: `/tuohy/setup` (once: the session, the device, the software version and the
//! parameter files' text, so that a recording alone explains the session), `/tuohy/sample` (every
//! servo sample), `/tuohy/event`, and `/tuohy/needle_pose` as `foxglove.PoseInFrame`. The
//! current chunk is cut about once a second, so a crash loses at most the last second; the
//! writer is finished explicitly and its result returned (dropping it would swallow errors).
//!
//! The recorder runs off the servo thread; nothing here is called from the tick.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::Serialize;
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

/// What a recording starts with.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Setup {
    /// The session.
    pub session: proto::SessionView,
    /// The device.
    pub device: proto::DeviceView,
    /// The gateway's version.
    pub software_version: String,
    /// Every parameter file the model was built from: `(name, text)`.
    pub parameter_files: Vec<(String, String)>,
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
    event: u16,
    pose: u16,
    sequence: u32,
    last_chunk_ns: u64,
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
            event,
            pose,
            sequence: 0,
            last_chunk_ns: t_ns,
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

    /// Records a servo sample (already encoded as JSON) and the needle's pose.
    pub fn sample(
        &mut self,
        t_ns: u64,
        sample_json: &str,
        tip_mm: [f64; 3],
        orientation_xyzw: [f64; 4],
    ) -> Result<(), RecordError> {
        self.write(self.sample, t_ns, sample_json.as_bytes())?;
        let time = proto::Time::from_ns(t_ns);
        let [x, y, z] = tip_mm.map(|v| v * 1e-3); // Foxglove's poses are in metres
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

    /// Finishes the file (summary, indexes) and says where it is.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(self.path)
    }
}
