//! The stations' routes: an attempt's metadata (`PUT /api/hub/v1/attempts/{uuid}`, idempotent
//! by the UUID), then its recording by a resumable upload (`GET` or `HEAD` of
//! `/api/hub/v1/attempts/{uuid}/recording` says how much the hub holds; `PATCH` with
//! `Upload-Offset` adds a piece). When the last piece arrives the hub hashes the whole and keeps
//! it only if its SHA-256 is the attempt's; otherwise it drops it and the station sends it again.

use axum::Router;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, put};
use object_store::{ObjectStoreExt as _, PutPayload, WriteMultipart};
use sha2::{Digest as _, Sha256};
use tuohy_protocol::hub::{
    AttemptReceipt, AttemptUpload, MAX_CHUNK_BYTES, RECORDING_SHA256, UPLOAD_LENGTH, UPLOAD_OFFSET,
};

use crate::identity::{self, Station};
use crate::{Failure, Hub, boards, hex, now_s, unhex};

/// A station's clock this far from the hub's is logged (never refused).
pub const SKEW_LOGGED_S: f64 = 60.0;
/// The largest recording the hub takes (SimCapture caps its recordings at 4 GB; ours are far
/// smaller: an hour at 1 kHz is about 100 MB).
pub const MAX_RECORDING_BYTES: u64 = 4 << 30;
/// The size of the pieces the hub writes the whole recording in (S3's smallest multipart part).
const PART_BYTES: usize = 5 * 1024 * 1024;

/// The stations' routes.
pub fn routes() -> Router<Hub> {
    Router::new()
        .route("/api/hub/v1/attempts/{uuid}", put(put_attempt))
        .route(
            "/api/hub/v1/attempts/{uuid}/recording",
            get(recording_status).patch(patch_recording),
        )
        .layer(DefaultBodyLimit::max(MAX_CHUNK_BYTES + 64 * 1024))
}

fn parse_uuid(s: &str) -> Result<uuid::Uuid, Failure> {
    uuid::Uuid::parse_str(s)
        .map_err(|e| Failure::Invalid(format!("{s:?} is not an attempt's UUID: {e}")))
}

fn check(upload: &AttemptUpload) -> Result<Vec<u8>, Failure> {
    let text = |what: &str, s: &str, max: usize| {
        if s.trim().is_empty() || s.len() > max {
            Err(Failure::Invalid(format!(
                "the attempt's {what} has 1 to {max} characters"
            )))
        } else {
            Ok(())
        }
    };
    text("trainee", &upload.trainee, 200)?;
    text("cohort", &upload.cohort, 200)?;
    text("mode", &upload.mode, 64)?;
    text("level", &upload.level, 64)?;
    if !matches!(upload.outcome.as_str(), "ended" | "interrupted") {
        return Err(Failure::Invalid(format!(
            "the attempt's outcome is ended or interrupted, not {:?}",
            upload.outcome
        )));
    }
    for (what, t) in [
        ("started_at_s", upload.started_at_s),
        ("ended_at_s", upload.ended_at_s),
        ("sent_at_s", upload.sent_at_s),
    ] {
        if !t.is_finite() || t < 0.0 {
            return Err(Failure::Invalid(format!(
                "the attempt's {what} is a time in Unix seconds, not {t}"
            )));
        }
    }
    if upload.ended_at_s < upload.started_at_s {
        return Err(Failure::Invalid("the attempt ends before it starts".into()));
    }
    if upload.recording_size > MAX_RECORDING_BYTES {
        return Err(Failure::Invalid(format!(
            "a recording of {} bytes is over the hub's {MAX_RECORDING_BYTES}",
            upload.recording_size
        )));
    }
    match unhex(&upload.recording_sha256) {
        Some(sha) if sha.len() == 32 && upload.recording_sha256 == hex(&sha) => Ok(sha),
        _ => Err(Failure::Invalid(format!(
            "the recording's SHA-256 is 64 lowercase hex digits, not {:?}",
            upload.recording_sha256
        ))),
    }
}

/// The SHA-256 of what the attempt says, less when it was sent: what two deliveries of the same
/// attempt share.
fn content_sha256(upload: &AttemptUpload) -> Vec<u8> {
    let same = AttemptUpload {
        sent_at_s: 0.0,
        ..upload.clone()
    };
    let json = serde_json::to_vec(&same).unwrap_or_default();
    Sha256::digest(&json).to_vec()
}

/// What the hub holds of an attempt.
struct Held {
    station_id: i64,
    site_id: i64,
    content_sha256: Vec<u8>,
    received_at_s: f64,
    recording_sha256: Vec<u8>,
    recording_size: u64,
    confirmed: bool,
    offset: u64,
}

async fn held(client: &tokio_postgres::Client, uuid: uuid::Uuid) -> Result<Option<Held>, Failure> {
    let row = client
        .query_opt(
            "SELECT station_id, site_id, content_sha256, \
                extract(epoch FROM received_at)::float8 AS received_at_s, recording_sha256, \
                recording_size, recording_confirmed_at IS NOT NULL AS confirmed, \
                COALESCE((SELECT sum(size) FROM upload_parts p WHERE p.uuid = a.uuid), 0)::int8 \
                    AS offset \
                FROM attempts a WHERE uuid = $1",
            &[&uuid],
        )
        .await?;
    Ok(row.map(|r| {
        let size: i64 = r.get("recording_size");
        let offset: i64 = r.get("offset");
        let confirmed: bool = r.get("confirmed");
        let size = u64::try_from(size).unwrap_or(0);
        Held {
            station_id: r.get("station_id"),
            site_id: r.get("site_id"),
            content_sha256: r.get("content_sha256"),
            received_at_s: r.get("received_at_s"),
            recording_sha256: r.get("recording_sha256"),
            recording_size: size,
            confirmed,
            offset: if confirmed {
                size
            } else {
                u64::try_from(offset).unwrap_or(0)
            },
        }
    }))
}

fn receipt(uuid: uuid::Uuid, h: &Held) -> AttemptReceipt {
    AttemptReceipt {
        uuid: uuid.to_string(),
        received_at_s: h.received_at_s,
        recording_offset: h.offset,
        recording_confirmed: h.confirmed,
    }
}

fn answer(status: StatusCode, uuid: uuid::Uuid, h: &Held) -> Response {
    let mut response = (status, axum::Json(receipt(uuid, h))).into_response();
    let headers = response.headers_mut();
    headers.insert(UPLOAD_OFFSET, HeaderValue::from(h.offset));
    headers.insert(UPLOAD_LENGTH, HeaderValue::from(h.recording_size));
    if h.confirmed
        && let Ok(v) = HeaderValue::from_str(&hex(&h.recording_sha256))
    {
        headers.insert(RECORDING_SHA256, v);
    }
    response
}

async fn put_attempt(
    State(hub): State<Hub>,
    Path(uuid): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, Failure> {
    let station = identity::station(&hub, &headers).await?;
    let uuid = parse_uuid(&uuid)?;
    let upload: AttemptUpload =
        serde_path_to_error::deserialize(&mut serde_json::Deserializer::from_slice(&body))
            .map_err(|e| Failure::Invalid(format!("the attempt's metadata: {e}")))?;
    let sha = check(&upload)?;
    let content = content_sha256(&upload);
    let mut client = hub.db.get().await?;
    if let Some(h) = held(&client, uuid).await? {
        let before_views = content_sha256(&AttemptUpload {
            patient: None,
            options: None,
            ..upload.clone()
        });
        if h.station_id == station.id
            && h.content_sha256 != content
            && h.content_sha256 == before_views
        {
            // Sent by this station before attempts carried their patient and options (it was
            // upgraded with the attempt in its outbox): the same attempt, whose fuller metadata
            // the hub keeps from now on.
            let metadata = serde_json::to_value(&upload).unwrap_or_default();
            client
                .execute(
                    "UPDATE attempts SET metadata = $2, content_sha256 = $3 WHERE uuid = $1",
                    &[&uuid, &metadata, &content],
                )
                .await?;
            let h = held(&client, uuid)
                .await?
                .ok_or_else(|| Failure::NotFound(format!("attempt {uuid} vanished")))?;
            return Ok(answer(StatusCode::OK, uuid, &h));
        }
        return same_or_conflict(uuid, &station, &content, &h);
    }
    let received = now_s();
    let skew = received - upload.sent_at_s;
    if skew.abs() > SKEW_LOGGED_S {
        tracing::warn!(station = %station.name, site = %station.site, skew_s = skew, "the station's clock is off the hub's");
    }
    let tx = client.transaction().await?;
    let trainee = trainee_at(&tx, station.site_id, &upload.trainee).await?;
    let size = i64::try_from(upload.recording_size).unwrap_or(i64::MAX);
    let metadata = serde_json::to_value(&upload).unwrap_or_default();
    let inserted = tx
        .execute(
            "INSERT INTO attempts (uuid, site_id, station_id, trainee_id, cohort, mode, level, \
                outcome, attempt_outcome, score, started_at_s, ended_at_s, sent_at_s, \
                clock_skew_s, content_sha256, metadata, recording_sha256, recording_size) \
                VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, \
                $17, $18) ON CONFLICT (uuid) DO NOTHING",
            &[
                &uuid,
                &station.site_id,
                &station.id,
                &trainee,
                &upload.cohort,
                &upload.mode,
                &upload.level,
                &upload.outcome,
                &upload.attempt_outcome,
                &upload.score,
                &upload.started_at_s,
                &upload.ended_at_s,
                &upload.sent_at_s,
                &skew,
                &content,
                &metadata,
                &sha,
                &size,
            ],
        )
        .await?;
    if inserted == 0 {
        // Another delivery of it won the race.
        drop(tx);
        let h = held(&client, uuid)
            .await?
            .ok_or_else(|| Failure::NotFound(format!("attempt {uuid} vanished")))?;
        return same_or_conflict(uuid, &station, &content, &h);
    }
    tx.execute(
        "UPDATE stations SET last_seen_at = now() WHERE id = $1",
        &[&station.id],
    )
    .await?;
    let mut boards_changed = false;
    if let Some(score) = upload.score
        && upload.outcome == "ended"
        && upload.level != "practice"
    {
        boards_changed = boards::keep_best(
            &tx,
            &boards::Best {
                mode: &upload.mode,
                level: &upload.level,
                cohort: &upload.cohort,
                site_id: station.site_id,
                trainee_id: trainee,
                score,
                attempt: uuid,
                started_at_s: upload.started_at_s,
            },
        )
        .await?;
    }
    tx.commit().await?;
    if boards_changed {
        hub.boards.changed();
    }
    let h = held(&client, uuid)
        .await?
        .ok_or_else(|| Failure::NotFound(format!("attempt {uuid} vanished")))?;
    Ok(answer(StatusCode::CREATED, uuid, &h))
}

fn same_or_conflict(
    uuid: uuid::Uuid,
    station: &Station,
    content: &[u8],
    h: &Held,
) -> Result<Response, Failure> {
    if h.station_id != station.id || h.content_sha256 != content {
        return Err(Failure::Conflict(format!(
            "attempt {uuid} is on the hub already with other content"
        )));
    }
    Ok(answer(StatusCode::OK, uuid, h))
}

/// The global trainee known at site `site_id` as `name`, made if new.
async fn trainee_at(
    tx: &tokio_postgres::Transaction<'_>,
    site_id: i64,
    name: &str,
) -> Result<i64, Failure> {
    let find = "SELECT trainee_id FROM trainee_aliases WHERE site_id = $1 AND name = $2";
    if let Some(r) = tx.query_opt(find, &[&site_id, &name]).await? {
        return Ok(r.get(0));
    }
    let id: i64 = tx
        .query_one("INSERT INTO trainees DEFAULT VALUES RETURNING id", &[])
        .await?
        .get(0);
    tx.execute(
        "INSERT INTO trainee_aliases (site_id, name, trainee_id) VALUES ($1, $2, $3) \
            ON CONFLICT DO NOTHING",
        &[&site_id, &name, &id],
    )
    .await?;
    Ok(tx.query_one(find, &[&site_id, &name]).await?.get(0))
}

/// The attempt `uuid` of `station`'s.
async fn station_attempt(
    client: &tokio_postgres::Client,
    uuid: uuid::Uuid,
    station: &Station,
) -> Result<Held, Failure> {
    match held(client, uuid).await? {
        Some(h) if h.station_id == station.id => Ok(h),
        _ => Err(Failure::NotFound(format!(
            "this station has sent no attempt {uuid}: send its metadata first"
        ))),
    }
}

async fn recording_status(
    State(hub): State<Hub>,
    Path(uuid): Path<String>,
    headers: HeaderMap,
) -> Result<Response, Failure> {
    let station = identity::station(&hub, &headers).await?;
    let uuid = parse_uuid(&uuid)?;
    let client = hub.db.get().await?;
    let h = station_attempt(&client, uuid, &station).await?;
    Ok(answer(StatusCode::OK, uuid, &h))
}

/// Where the piece of attempt `uuid`'s recording from byte `offset` is kept while it uploads.
pub(crate) fn part_path(uuid: uuid::Uuid, offset: u64) -> object_store::path::Path {
    object_store::path::Path::from(format!("uploads/{uuid}/{offset:020}"))
}

/// Where attempt `uuid`'s recording is kept.
pub fn recording_path(site_id: i64, uuid: uuid::Uuid) -> object_store::path::Path {
    object_store::path::Path::from(format!("recordings/site-{site_id}/{uuid}.mcap"))
}

async fn patch_recording(
    State(hub): State<Hub>,
    Path(uuid): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, Failure> {
    let station = identity::station(&hub, &headers).await?;
    let uuid = parse_uuid(&uuid)?;
    let offset: u64 = headers
        .get(UPLOAD_OFFSET)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse().ok())
        .ok_or_else(|| {
            Failure::Invalid("a piece of a recording needs its Upload-Offset header".into())
        })?;
    let client = hub.db.get().await?;
    let h = station_attempt(&client, uuid, &station).await?;
    if h.confirmed {
        return Ok(answer(StatusCode::OK, uuid, &h));
    }
    if offset != h.offset {
        return Err(Failure::OffsetMismatch {
            message: format!(
                "the hub holds {} bytes of attempt {uuid}'s recording, not {offset}",
                h.offset
            ),
            offset: h.offset,
        });
    }
    let len = body.len() as u64;
    let end = offset.saturating_add(len);
    if end > h.recording_size {
        return Err(Failure::Invalid(format!(
            "the piece ends at byte {end}, past the recording's {} bytes",
            h.recording_size
        )));
    }
    if len == 0 && end < h.recording_size {
        return Err(Failure::Invalid(
            "an empty piece, with the recording not all sent".into(),
        ));
    }
    if len > 0 {
        hub.objects
            .put(&part_path(uuid, offset), PutPayload::from_bytes(body))
            .await?;
        let (start, size) = (i64::try_from(offset).unwrap_or(i64::MAX), len as i64);
        let n = client
            .execute(
                "INSERT INTO upload_parts (uuid, start_offset, size) VALUES ($1, $2, $3) \
                    ON CONFLICT DO NOTHING",
                &[&uuid, &start, &size],
            )
            .await?;
        if n == 0 {
            return Err(Failure::OffsetMismatch {
                message: format!("another upload of attempt {uuid}'s recording came first"),
                offset,
            });
        }
    }
    if end < h.recording_size {
        let mut response = StatusCode::NO_CONTENT.into_response();
        response
            .headers_mut()
            .insert(UPLOAD_OFFSET, HeaderValue::from(end));
        return Ok(response);
    }
    confirm(&hub, &client, uuid, &h).await?;
    let h = station_attempt(&client, uuid, &station).await?;
    Ok(answer(StatusCode::OK, uuid, &h))
}

/// Assembles the pieces into the recording and keeps it if its SHA-256 is the attempt's; drops
/// the pieces either way.
async fn confirm(
    hub: &Hub,
    client: &tokio_postgres::Client,
    uuid: uuid::Uuid,
    h: &Held,
) -> Result<(), Failure> {
    let parts: Vec<u64> = client
        .query(
            "SELECT start_offset FROM upload_parts WHERE uuid = $1 ORDER BY start_offset",
            &[&uuid],
        )
        .await?
        .iter()
        .map(|r| u64::try_from(r.get::<_, i64>(0)).unwrap_or(0))
        .collect();
    let key = recording_path(h.site_id, uuid);
    let mut writer =
        WriteMultipart::new_with_chunk_size(hub.objects.put_multipart(&key).await?, PART_BYTES);
    let mut hasher = Sha256::new();
    for &start in &parts {
        let bytes = hub
            .objects
            .get(&part_path(uuid, start))
            .await?
            .bytes()
            .await?;
        hasher.update(&bytes);
        writer.wait_for_capacity(2).await?;
        writer.write(&bytes);
    }
    let digest = hasher.finalize();
    let matches = digest.as_slice() == h.recording_sha256.as_slice();
    if matches {
        writer.finish().await?;
        client
            .execute(
                "UPDATE attempts SET recording_key = $2, recording_confirmed_at = now() \
                    WHERE uuid = $1 AND recording_confirmed_at IS NULL",
                &[&uuid, &key.to_string()],
            )
            .await?;
    } else {
        writer.abort().await?;
    }
    client
        .execute("DELETE FROM upload_parts WHERE uuid = $1", &[&uuid])
        .await?;
    for start in parts {
        // A piece left behind is overwritten by the next upload of the same attempt.
        if let Err(e) = hub.objects.delete(&part_path(uuid, start)).await {
            tracing::warn!(%uuid, error = %e, "a piece of an upload could not be deleted");
        }
    }
    if matches {
        tracing::info!(%uuid, size = h.recording_size, "recording confirmed");
        Ok(())
    } else {
        tracing::warn!(%uuid, "a recording's SHA-256 is not its attempt's: dropped, to be sent again");
        Err(Failure::HashMismatch(format!(
            "the recording's SHA-256 is {}, not attempt {uuid}'s {}: send it again from byte 0",
            hex(&digest),
            hex(&h.recording_sha256)
        )))
    }
}
