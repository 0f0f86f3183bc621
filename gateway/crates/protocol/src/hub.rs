//! What a station sends the hub (`docs/hub.md`): an ended attempt's metadata, then its recording
//! by a resumable upload. The station's sender builds these from its SQLite store; the hub checks
//! and keeps them. A station names itself only by its token: no body carries a site or station.

use serde::{Deserialize, Serialize};

/// The header that carries an upload's offset (tus 1.0's name): how many bytes of the recording
/// the hub holds, and where a `PATCH` of more bytes starts.
pub const UPLOAD_OFFSET: &str = "upload-offset";
/// The header that carries the recording's whole size in answers about an upload.
pub const UPLOAD_LENGTH: &str = "upload-length";
/// The header that carries the SHA-256 (hex) of a recording the hub has confirmed.
pub const RECORDING_SHA256: &str = "recording-sha256";
/// The largest piece of a recording one `PATCH` may carry.
pub const MAX_CHUNK_BYTES: usize = 8 * 1024 * 1024;

/// An ended (or interrupted) attempt as a station sends it: `PUT /api/hub/v1/attempts/{uuid}`.
///
/// Sending the same attempt again is harmless: the hub answers 200 when what it holds is the
/// same, and 409 when it differs (`sent_at_s` is not part of the comparison).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttemptUpload {
    /// The trainee's name at the station (an alias of a global trainee on the hub).
    pub trainee: String,
    /// The trainee's cohort at the station when it was sent.
    pub cohort: String,
    /// The session's mode (`needle_insertion`, ...).
    pub mode: String,
    /// The difficulty level it was stored at (`guided`, `reduced`, `unaided`, `practice`).
    pub level: String,
    /// The session's outcome: `ended` or `interrupted`.
    pub outcome: String,
    /// The attempt's outcome (`success`, `failed`, `dural_puncture`), if the trainer summed it up.
    pub attempt_outcome: Option<String>,
    /// Its score, if the trainer summed it up (an interrupted attempt has none).
    pub score: Option<i64>,
    /// Its start by the station's clock, Unix seconds.
    pub started_at_s: f64,
    /// Its end by the station's clock, Unix seconds.
    pub ended_at_s: f64,
    /// The trainer's summary, as the station keeps it (JSON), if it has one.
    pub summary: Option<serde_json::Value>,
    /// The patient as the session showed it (`PatientView`, JSON), if the station kept it. Left
    /// out when absent, so an attempt sent by an older station hashes as it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patient: Option<serde_json::Value>,
    /// The session's options (`SessionOptions`, JSON), if the station kept them; as `patient`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub options: Option<serde_json::Value>,
    /// The recording's SHA-256, lowercase hex.
    pub recording_sha256: String,
    /// The recording's size, bytes.
    pub recording_size: u64,
    /// When the station sent this, by its own clock, Unix seconds: the hub logs the skew against
    /// its own clock and keeps both times.
    pub sent_at_s: f64,
}

/// The hub's answer to an attempt's metadata or to a confirmed recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttemptReceipt {
    /// The attempt's UUID.
    pub uuid: String,
    /// When the hub first received it, by the hub's clock, Unix seconds.
    pub received_at_s: f64,
    /// How many bytes of the recording the hub holds.
    pub recording_offset: u64,
    /// Whether the hub holds the whole recording with the SHA-256 the attempt names.
    pub recording_confirmed: bool,
}

/// A refusal's body, on every route of the hub: a code and a sentence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HubError {
    /// What kind of refusal (`unauthorized`, `conflict`, `offset_mismatch`, `hash_mismatch`,
    /// `invalid`, `not_found`, `unavailable`).
    pub code: String,
    /// What went wrong, in a sentence.
    pub message: String,
    /// The recording's offset the hub holds, where the refusal is about one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<u64>,
}

/// A board on the hub: `GET /api/hub/v1/boards?mode=&level=&cohort=&site=&period=&limit=`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HubBoard {
    /// `all` or `week` (this week, Monday to Sunday, UTC).
    pub period: String,
    /// The mode.
    pub mode: String,
    /// The difficulty level.
    pub level: String,
    /// The cohort, or `*` for every cohort.
    pub cohort: String,
    /// The site, or `*` for every site.
    pub site: String,
    /// Each trainee's best, best first (ties: the earlier attempt first).
    pub rows: Vec<HubBoardRow>,
}

/// A trainee's best on a hub board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HubBoardRow {
    /// 1 for the best.
    pub rank: u32,
    /// The trainee's name at the site of the attempt, or a pseudonym (`trainee-<id>`) on a
    /// board across sites where that site asks for one.
    pub trainee: String,
    /// The site of the attempt.
    pub site: String,
    /// The score.
    pub score: i64,
    /// The attempt's UUID.
    pub attempt: String,
    /// The attempt's start by its station's clock, Unix seconds.
    pub started_at_s: f64,
}

/// Lowercase hex of `bytes` (how a SHA-256 travels).
pub fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(char::from(DIGITS[usize::from(b >> 4)]));
        s.push(char::from(DIGITS[usize::from(b & 0xf)]));
    }
    s
}

/// Where a station's live relay connects (a WebSocket, the station's token as `Authorization:
/// Bearer`): the station sends its live socket's own messages (`ServerMessage`, as to a watcher
/// at [`LIVE_RATE_HZ`]) and [`LiveAttempt`]s; the hub sends nothing a station acts on.
pub const LIVE_PATH: &str = "/api/hub/v1/live";
/// The state frames a station relays to its hub, per second: lossy, apart from the recording.
pub const LIVE_RATE_HZ: u32 = 30;

/// What a station's relay says about its running attempt, beside its live messages, at the start
/// of the relay and whenever an attempt starts or ends. The hub decides from it who may watch, and
/// never forwards it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename = "hub_attempt")]
pub struct LiveAttempt {
    /// The running attempt, or none between attempts.
    pub attempt: Option<LiveAttemptInfo>,
}

/// A running attempt, as the hub shows it to those who may watch it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveAttemptInfo {
    /// The attempt's UUID.
    pub uuid: String,
    /// The trainee's name at the station.
    pub trainee: String,
    /// Their cohort.
    pub cohort: String,
    /// The mode.
    pub mode: String,
    /// Its start by the station's clock, Unix seconds.
    pub started_at_s: f64,
}

/// A station the hub relays, as `GET /api/hub/v1/live/stations` lists it for an instructor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveStation {
    /// The station's id on the hub (`/api/hub/v1/live/stations/{id}` watches it).
    pub id: i64,
    /// Its site.
    pub site: String,
    /// Its name.
    pub station: String,
    /// Its running attempt.
    pub attempt: LiveAttemptInfo,
}
