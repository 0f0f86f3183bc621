//! The station's side of the hub (`docs/hub.md`): a task that sends the outbox's sealed rows,
//! oldest due first, one at a time: the attempt's metadata, then whatever of its recording the
//! hub does not hold yet, in pieces. A row is done only when the hub has confirmed the
//! recording's SHA-256; until then it is tried again, with backoff, however long the hub is
//! away. The station only dials out; nothing the hub answers can drive it.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use sha2::{Digest as _, Sha256};
use tokio::io::{AsyncReadExt as _, AsyncSeekExt as _};
use tokio_util::sync::CancellationToken;
use tuohy_protocol::hub::{AttemptReceipt, HubError, UPLOAD_OFFSET};

use crate::config::HubLink;
use crate::store::{OutboxItem, SessionStore, now_s};

/// The longest wait between two tries of a row the hub did not take for a passing reason.
pub const MAX_BACKOFF_S: f64 = 60.0;
/// The wait after a refusal that only a change of configuration or data can cure (a conflict,
/// an invalid attempt): the row is kept, and tried again this much later (or at the next start).
pub const REFUSED_BACKOFF_S: f64 = 3600.0;

/// Why a row was not sent.
#[derive(Debug, thiserror::Error)]
enum SendError {
    /// The hub could not be reached, timed out, or failed (5xx): it will be back.
    #[error("the hub is unreachable or failing: {0}")]
    Transient(String),
    /// The hub refused the token (401): enrol the station again, or fix `[hub] token`.
    #[error("the hub refused this station's token: {0}")]
    Unauthorized(String),
    /// The hub dropped the recording, whose SHA-256 came out wrong: sent again from byte 0.
    #[error("the hub dropped the recording as corrupt in transit: {0}")]
    HashMismatch(String),
    /// The hub refused the attempt (409 or 422): kept, tried again in an hour.
    #[error("the hub refused the attempt: {0}")]
    Refused(String),
    /// The recording cannot be read here.
    #[error("the recording cannot be read: {0}")]
    Local(String),
}

impl SendError {
    /// Seconds until the row is tried again after `tries` failed tries before this one.
    fn backoff_s(&self, tries: u32) -> f64 {
        match self {
            Self::HashMismatch(_) => 0.5,
            Self::Refused(_) | Self::Local(_) => REFUSED_BACKOFF_S,
            Self::Transient(_) | Self::Unauthorized(_) => 2f64
                .powi(i32::try_from(tries.min(16)).unwrap_or(16))
                .min(MAX_BACKOFF_S),
        }
    }
}

/// The sender's wake-up: rung when a row is sealed, so that an attempt goes out as soon as its
/// recording is closed.
#[derive(Debug, Default)]
pub struct Wake(tokio::sync::Notify);

impl Wake {
    /// A row was sealed.
    pub fn ring(&self) {
        self.0.notify_one();
    }
}

/// Hashes the closed recording at `path` and seals session `session`'s outbox row with it.
pub fn seal(store: &dyn SessionStore, session: i64, path: &std::path::Path) -> std::io::Result<()> {
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let size = std::io::copy(&mut file, &mut hasher)?;
    let sha = tuohy_protocol::hub::hex(&hasher.finalize());
    store
        .seal_outbox(session, &sha, size)
        .map_err(std::io::Error::other)
}

/// Seals every row left unsealed when the station stopped (its recording closed, or repaired,
/// since); a row whose recording is missing stays unsealed, with a warning.
pub fn seal_left_over(store: &dyn SessionStore, recordings: &std::path::Path) {
    let rows = match store.unsealed_outbox() {
        Ok(rows) => rows,
        Err(e) => {
            tracing::error!(error = %e, "the hub's outbox cannot be read");
            return;
        }
    };
    for (session, file) in rows {
        if let Err(e) = seal(store, session, &recordings.join(&file)) {
            tracing::warn!(session, file = %file, error = %e, "a session's recording cannot be sealed for the hub");
        }
    }
}

/// Sends the outbox to `link`'s hub until `stop`.
pub async fn run(
    store: Arc<dyn SessionStore>,
    recordings: PathBuf,
    link: HubLink,
    wake: Arc<Wake>,
    stop: CancellationToken,
) {
    // reqwest's rustls takes the process's provider: ring's, as the remote listener's.
    #[allow(deprecated)]
    let _already = rustls::crypto::ring::default_provider()
        .install_default()
        .is_err();
    let client = match reqwest::Client::builder()
        .connect_timeout(Duration::from_secs(10))
        .timeout(Duration::from_secs(60))
        .user_agent(concat!("tuohy-station/", env!("CARGO_PKG_VERSION")))
        .build()
    {
        Ok(c) => c,
        Err(e) => {
            tracing::error!(error = %e, "the hub's client cannot be built: nothing is sent");
            return;
        }
    };
    let sender = Sender {
        client,
        base: link.url.trim_end_matches('/').to_owned(),
        token: link.token(),
        piece: link.piece_bytes,
        recordings,
    };
    tracing::info!(hub = %sender.base, "sending ended attempts to the hub");
    loop {
        if stop.is_cancelled() {
            return;
        }
        let now = now_s();
        let due = {
            let store = Arc::clone(&store);
            tokio::task::spawn_blocking(move || store.next_outbox(now)).await
        };
        let item = match due {
            Ok(Ok(item)) => item,
            Ok(Err(e)) => {
                tracing::error!(error = %e, "the hub's outbox cannot be read");
                None
            }
            Err(_) => None,
        };
        let Some(item) = item else {
            let next = {
                let store = Arc::clone(&store);
                tokio::task::spawn_blocking(move || store.next_outbox_at())
                    .await
                    .ok()
                    .and_then(Result::ok)
                    .flatten()
            };
            let wait = next.map_or(30.0, |t| (t - now_s()).clamp(0.02, 30.0));
            tokio::select! {
                () = wake.0.notified() => {}
                () = tokio::time::sleep(Duration::from_secs_f64(wait)) => {}
                () = stop.cancelled() => return,
            }
            continue;
        };
        let result = tokio::select! {
            r = sender.send(&item) => r,
            () = stop.cancelled() => return,
        };
        let store = Arc::clone(&store);
        match result {
            Ok(receipt) => {
                let lag_s = now_s() - item.upload.ended_at_s;
                tracing::info!(session = item.session_id, uuid = %item.uuid, lag_s, "the hub has the attempt and its recording");
                let id = item.session_id;
                let done = tokio::task::spawn_blocking(move || {
                    store.outbox_done(id, receipt.received_at_s)
                })
                .await;
                if let Ok(Err(e)) = done {
                    tracing::error!(error = %e, "the hub's outbox cannot be written");
                }
            }
            Err(e) => {
                let delay = e.backoff_s(item.tries);
                match &e {
                    SendError::Transient(_) => {
                        tracing::warn!(session = item.session_id, error = %e, retry_in_s = delay, "an attempt is not on the hub yet")
                    }
                    _ => {
                        tracing::error!(session = item.session_id, error = %e, retry_in_s = delay, "an attempt is not on the hub")
                    }
                }
                let (id, message) = (item.session_id, e.to_string());
                let failed = tokio::task::spawn_blocking(move || {
                    store.outbox_failed(id, &message, now_s() + delay)
                })
                .await;
                if let Ok(Err(e)) = failed {
                    tracing::error!(error = %e, "the hub's outbox cannot be written");
                }
            }
        }
    }
}

struct Sender {
    client: reqwest::Client,
    base: String,
    token: String,
    piece: usize,
    recordings: PathBuf,
}

/// What a refusal's body says, or the status.
async fn refusal(response: reqwest::Response) -> (reqwest::StatusCode, Option<HubError>, String) {
    let status = response.status();
    let text = response.text().await.unwrap_or_default();
    let body: Option<HubError> = serde_json::from_str(&text).ok();
    let message = body.as_ref().map_or_else(
        || format!("{status}: {}", text.chars().take(200).collect::<String>()),
        |b| format!("{status}: {}", b.message),
    );
    (status, body, message)
}

fn classify(status: reqwest::StatusCode, body: Option<&HubError>, message: String) -> SendError {
    match status.as_u16() {
        401 | 403 => SendError::Unauthorized(message),
        422 if body.is_some_and(|b| b.code == "hash_mismatch") => SendError::HashMismatch(message),
        409 | 422 | 400 | 404 | 413 => SendError::Refused(message),
        _ => SendError::Transient(message),
    }
}

fn transient(e: &reqwest::Error) -> SendError {
    SendError::Transient(e.to_string())
}

impl Sender {
    async fn send(&self, item: &OutboxItem) -> Result<AttemptReceipt, SendError> {
        let url = format!("{}/api/hub/v1/attempts/{}", self.base, item.uuid);
        let mut upload = item.upload.clone();
        upload.sent_at_s = now_s();
        let response = self
            .client
            .put(&url)
            .bearer_auth(&self.token)
            .json(&upload)
            .send()
            .await
            .map_err(|e| transient(&e))?;
        if !response.status().is_success() {
            let (status, body, message) = refusal(response).await;
            return Err(classify(status, body.as_ref(), message));
        }
        let mut receipt: AttemptReceipt = response.json().await.map_err(|e| transient(&e))?;
        let path = self.recordings.join(&item.recording);
        let size = item.upload.recording_size;
        let recording = format!("{url}/recording");
        let mut offset = receipt.recording_offset;
        let mut file = tokio::fs::File::open(&path)
            .await
            .map_err(|e| SendError::Local(format!("{}: {e}", path.display())))?;
        let mut piece = vec![0u8; self.piece];
        // Each piece moves the offset on (or a 409 tells where the hub's copy ends): a bounded
        // number of requests for a recording of this size.
        let mut budget = size / self.piece as u64 + 8;
        while !receipt.recording_confirmed {
            if budget == 0 {
                return Err(SendError::Transient("the upload did not converge".into()));
            }
            budget -= 1;
            let want = usize::try_from(size.saturating_sub(offset))
                .unwrap_or(usize::MAX)
                .min(self.piece);
            file.seek(std::io::SeekFrom::Start(offset))
                .await
                .map_err(|e| SendError::Local(e.to_string()))?;
            file.read_exact(&mut piece[..want])
                .await
                .map_err(|e| SendError::Local(format!("{}: {e}", path.display())))?;
            let response = self
                .client
                .patch(&recording)
                .bearer_auth(&self.token)
                .header(UPLOAD_OFFSET, offset)
                .header(
                    reqwest::header::CONTENT_TYPE,
                    "application/offset+octet-stream",
                )
                .body(piece[..want].to_vec())
                .send()
                .await
                .map_err(|e| transient(&e))?;
            let status = response.status();
            if status == reqwest::StatusCode::NO_CONTENT {
                offset = response
                    .headers()
                    .get(UPLOAD_OFFSET)
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.parse().ok())
                    .ok_or_else(|| SendError::Transient("a piece's answer had no offset".into()))?;
            } else if status.is_success() {
                receipt = response.json().await.map_err(|e| transient(&e))?;
                offset = receipt.recording_offset;
            } else {
                let (status, body, message) = refusal(response).await;
                match body
                    .as_ref()
                    .filter(|b| b.code == "offset_mismatch")
                    .and_then(|b| b.offset)
                {
                    Some(held) => offset = held,
                    None => return Err(classify(status, body.as_ref(), message)),
                }
            }
        }
        Ok(receipt)
    }
}
