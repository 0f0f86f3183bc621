//! Trainees on the hub (`docs/hub.md`, "Review on the hub"): the station's trainees list and
//! trainee page, over the attempts within the signed-in instructor's grants at every station and
//! site. A trainee's title, badges and learning curve are worked out here from those attempts'
//! summaries, by the trainer's own rules (`tuohy_trainer::status`, `cusum`): what an instructor
//! sees of a trainee is what their grants reach, at every site they trained at. Both are audited.
//! Rosters stay the stations': the hub takes each attempt's cohort as its station sent it.

use std::collections::BTreeMap;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use tuohy_protocol::api::{Attempt, AttemptMetrics, Rating, Trainee, TraineeListed, TraineePage};
use tuohy_server::store::PRACTICE;
use tuohy_server::{ApiError, CusumParams, QueryParams};

use crate::Hub;
use crate::instructors::{Instructor, within_grants};
use crate::review::{Signed, db};

/// A trainee's ended attempts within reach, oldest first, as this module reads them.
pub(crate) struct Record {
    pub(crate) trainee: Trainee,
    attempts: Vec<Attempt>,
    summaries: Vec<tuohy_trainer::Summary>,
    total_score: i64,
    last_at_s: Option<f64>,
}

impl Record {
    /// Their title, badges and total, as a station keeps them: from the summaries of every
    /// attempt but practice, the total of their scores above zero.
    pub(crate) fn status(&self) -> tuohy_trainer::Status {
        let mut status = tuohy_trainer::status(&self.summaries);
        status.total_score = self.total_score;
        status
    }
}

/// The attempts within the instructor's grants, of some trainees or of all, grouped by trainee:
/// each named and placed as their latest attempt has them, with their last start; their ended
/// attempts listed, and counted for the standing (an interrupted one has no summary or score).
pub(crate) async fn records(
    client: &tokio_postgres::Transaction<'_>,
    i: &Instructor,
    trainees: Option<&[i64]>,
) -> Result<BTreeMap<i64, Record>, ApiError> {
    let rows = client
        .query(
            &format!(
                "SELECT a.trainee_id, a.seq, a.started_at_s, a.mode, a.level, a.score, \
                    a.attempt_outcome, a.outcome, a.metadata->'summary' AS summary, \
                    a.metadata->>'trainee' AS name, a.cohort FROM attempts a \
                    WHERE ($2::int8[] IS NULL OR a.trainee_id = ANY($2)) AND {} \
                    ORDER BY a.trainee_id, a.started_at_s, a.seq",
                within_grants("$1", false)
            ),
            &[&i.id, &trainees],
        )
        .await
        .map_err(db)?;
    let mut out: BTreeMap<i64, Record> = BTreeMap::new();
    for r in &rows {
        let id: i64 = r.get("trainee_id");
        let name: String = r.get("name");
        let cohort: String = r.get("cohort");
        let record = out.entry(id).or_insert_with(|| Record {
            trainee: Trainee {
                id,
                name: String::new(),
                alias: None,
                display: String::new(),
                cohort: String::new(),
            },
            attempts: Vec::new(),
            summaries: Vec::new(),
            total_score: 0,
            last_at_s: None,
        });
        // Oldest first: the last row names and places them.
        record.trainee.display.clone_from(&name);
        record.trainee.name = name;
        record.trainee.cohort = cohort;
        let started_at_s: f64 = r.get("started_at_s");
        record.last_at_s = Some(started_at_s);
        if r.get::<_, String>("outcome") != "ended" {
            continue;
        }
        let level: String = r.get("level");
        let score: Option<i64> = r.get("score");
        // A summary a newer or older trainer wrote that this one cannot read counts as none.
        let summary: Option<tuohy_trainer::Summary> = r
            .get::<_, Option<serde_json::Value>>("summary")
            .and_then(|s| serde_json::from_value(s).ok());
        if level != PRACTICE {
            record.total_score += score.unwrap_or(0).max(0);
            record.summaries.extend(summary.clone());
        }
        let outcome: Option<String> = r.get("attempt_outcome");
        record.attempts.push(Attempt {
            session_id: r.get("seq"),
            started_at_s,
            mode: r.get("mode"),
            difficulty: level,
            score,
            success: outcome.as_deref() == Some("success"),
            attempt_outcome: outcome,
            metrics: AttemptMetrics::of(summary.as_ref()),
        });
    }
    Ok(out)
}

/// `/api/trainees`' parameters.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct TraineesParams {
    /// Only those whose latest attempt within reach is of this cohort
    cohort: Option<String>,
}

/// The trainees with attempts within the instructor's grants, by name: each with their
/// standing, ended attempts and last start within reach.
pub(crate) async fn list(
    State(hub): State<Hub>,
    Signed(i): Signed,
    QueryParams(q): QueryParams<TraineesParams>,
) -> Result<Json<Vec<TraineeListed>>, ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    // A cohort out of reach is not found, as on a station.
    if let Some(c) = &q.cohort
        && !crate::marks::cohort_within(&tx, &i, c).await?
    {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no cohort `{c}` within your grants"),
        ));
    }
    let records = records(&tx, &i, None).await?;
    let mut listed: Vec<TraineeListed> = records
        .into_values()
        .filter(|r| q.cohort.as_ref().is_none_or(|c| *c == r.trainee.cohort))
        .map(|r| TraineeListed {
            status: r.status(),
            attempts: i64::try_from(r.attempts.len()).unwrap_or(i64::MAX),
            last_at_s: r.last_at_s,
            trainee: r.trainee,
        })
        .collect();
    listed.sort_by(|a, b| {
        (a.trainee.name.as_str(), a.trainee.id).cmp(&(b.trainee.name.as_str(), b.trainee.id))
    });
    crate::identity::audit(
        &tx,
        &i.actor(),
        "trainees.list",
        "trainees",
        serde_json::json!({ "shown": listed.len(), "cohort": q.cohort }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(Json(listed))
}

/// A trainee's page (the hub's trainee id): their standing, attempts with metrics and learning
/// curve within the instructor's grants, and the ratings of the attempts the instructor rated
/// themselves (each rates independently). No cohort changes: rosters are the stations'. 404 for
/// a trainee with no attempt within reach.
pub(crate) async fn page(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(raw): Path<String>,
    QueryParams(q): QueryParams<CusumParams>,
) -> Result<Json<TraineePage>, ApiError> {
    let missing = || {
        ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no trainee {raw:?} within your grants"),
        )
    };
    let id = raw
        .parse::<i64>()
        .ok()
        .filter(|n| *n > 0)
        .ok_or_else(missing)?;
    let params = q.checked()?;
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let record = records(&tx, &i, Some(&[id]))
        .await?
        .remove(&id)
        .ok_or_else(missing)?;
    // Practice is listed, and no learning curve counts it.
    let successes: Vec<bool> = record
        .attempts
        .iter()
        .filter(|a| a.difficulty != PRACTICE)
        .map(|a| a.success)
        .collect();
    let cusum = tuohy_trainer::cusum(params, &successes)
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, e.to_string()))?;
    let rows = tx
        .query(
            &format!(
                "{} WHERE a.trainee_id = $2 AND a.outcome = 'ended' AND {} \
                    AND EXISTS (SELECT 1 FROM ratings mine \
                        WHERE mine.attempt_uuid = a.uuid AND mine.instructor_id = $1) \
                    ORDER BY a.seq, r.created_at_s, r.instructor_id",
                crate::marks::SELECT_RATINGS,
                within_grants("$1", false)
            ),
            &[&i.id, &id],
        )
        .await
        .map_err(db)?;
    let ratings = rows
        .iter()
        .map(crate::marks::rating_of)
        .collect::<Result<Vec<Rating>, _>>()?;
    crate::identity::audit(
        &tx,
        &i.actor(),
        "trainee.view",
        &format!("trainee {id}"),
        serde_json::json!({ "attempts": record.attempts.len() }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(Json(TraineePage {
        status: record.status(),
        trainee: record.trainee,
        attempts: record.attempts,
        cusum,
        ratings,
        cohort_changes: Vec::new(),
    }))
}
