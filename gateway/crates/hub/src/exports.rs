//! `GET /api/exports` on the hub: the station's study export (`docs/exports.md`) of a cohort's
//! attempts within the signed-in instructor's grants, at every station and site, as CSV or
//! Parquet. The table is the station's own (`tuohy_server::export::table`), so a file from the
//! hub reads as one from a station: a session's id is the attempt's sequence number on the hub,
//! its recording `UUID.mcap`; the patient and options are those the station sent (empty for an
//! attempt from a station older than that). Every export is audited in the transaction that
//! reads its rows.

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use tuohy_server::store::ExportSession;
use tuohy_server::{ApiError, ExportParams, QueryParams};

use crate::Hub;
use crate::instructors::within_grants;
use crate::review::{Signed, db};

/// A JSON column as a `T`: none for NULL, JSON null, or JSON this version cannot read.
fn json<T: serde::de::DeserializeOwned>(r: &tokio_postgres::Row, column: &str) -> Option<T> {
    r.get::<_, Option<serde_json::Value>>(column)
        .and_then(|v| serde_json::from_value(v).ok())
}

/// A cohort's attempts within the instructor's grants, oldest first, one row each; 403 for a
/// cohort with none within them (as a station answers for a cohort not the instructor's).
pub(crate) async fn export(
    State(hub): State<Hub>,
    Signed(i): Signed,
    QueryParams(q): QueryParams<ExportParams>,
) -> Result<Response, ApiError> {
    let (query, format) = q.parsed()?;
    let (from_s, to_s) = query.bounds_s();
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    if !crate::marks::cohort_within(&tx, &i, &query.cohort).await? {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            format!("cohort `{}` is not within your grants", query.cohort),
        ));
    }
    let rows = tx
        .query(
            &format!(
                "SELECT a.seq, a.uuid, a.trainee_id, a.metadata->>'trainee' AS trainee, a.cohort, \
                    a.mode, a.level, a.outcome, a.started_at_s, a.ended_at_s, a.attempt_outcome, \
                    a.score, a.metadata->'summary' AS summary, a.metadata->'patient' AS patient, \
                    a.metadata->'options' AS options, a.reference FROM attempts a \
                    WHERE a.cohort = $2 AND ($3::float8 IS NULL OR a.started_at_s >= $3) \
                    AND ($4::float8 IS NULL OR a.started_at_s < $4) AND {} \
                    ORDER BY a.started_at_s, a.seq",
                within_grants("$1", false)
            ),
            &[&i.id, &query.cohort, &from_s, &to_s],
        )
        .await
        .map_err(db)?;
    let ratings = tx
        .query(
            &format!(
                "{} WHERE a.cohort = $2 AND ($3::float8 IS NULL OR a.started_at_s >= $3) \
                    AND ($4::float8 IS NULL OR a.started_at_s < $4) AND {} \
                    ORDER BY a.seq, r.created_at_s, r.instructor_id",
                crate::marks::SELECT_RATINGS,
                within_grants("$1", false)
            ),
            &[&i.id, &query.cohort, &from_s, &to_s],
        )
        .await
        .map_err(db)?;
    let mut by_attempt = crate::marks::by_attempt(&ratings)?;
    let sessions: Vec<ExportSession> = rows
        .iter()
        .map(|r| {
            let id: i64 = r.get("seq");
            let uuid: uuid::Uuid = r.get("uuid");
            ExportSession {
                id,
                trainee_id: r.get("trainee_id"),
                trainee_name: r.get("trainee"),
                trainee_alias: None,
                cohort: r.get("cohort"),
                mode: r.get("mode"),
                level: r.get("level"),
                session_outcome: r.get("outcome"),
                started_at_s: r.get("started_at_s"),
                ended_at_s: Some(r.get("ended_at_s")),
                // What a station sent of its patient and options (older stations send neither).
                patient: json(r, "patient"),
                options: json(r, "options"),
                attempt_outcome: r.get("attempt_outcome"),
                score: r.get("score"),
                // A summary this trainer cannot read is exported as none.
                summary: json(r, "summary"),
                recording: format!("{uuid}.mcap"),
                dropped_samples: None,
                reference: r.get("reference"),
                ratings: by_attempt.remove(&id).unwrap_or_default(),
            }
        })
        .collect();
    let name = query.file_name(format);
    let bytes = tuohy_server::export::table(&sessions)
        .encode(format)
        .map_err(ApiError::internal)?;
    crate::identity::audit(
        &tx,
        &i.actor(),
        "cohort.export",
        &format!("cohort:{}", query.cohort),
        serde_json::json!({
            "rows": sessions.len(), "from": query.from.map(|d| d.to_string()),
            "to": query.to.map(|d| d.to_string()), "format": format.extension(),
        }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    tracing::info!(instructor = %i.name, cohort = %query.cohort, rows = sessions.len(), "a cohort was exported from the hub");
    tuohy_server::download(&name, format, bytes)
}
