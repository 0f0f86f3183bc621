//! What instructors add to attempts on the hub (`docs/hub.md`, "Review on the hub"): comments,
//! reference marks and ratings, with the cohort's agreement, on the station's paths and bodies
//! and checked by the station's rules (`tuohy_server::comment_text`, `rating_marks`). An
//! instructor marks what is within their grants; each mark is written with its audit event in
//! one transaction, and reading others' ratings is audited as a view.

use std::collections::BTreeMap;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use tuohy_protocol::api::{
    Agreement, ChecklistMark, Comment, Rating, ReferenceMark, SessionListed, SessionRatings,
};
use tuohy_server::{ApiError, Body, QueryParams};

use crate::Hub;
use crate::instructors::{Instructor, within_grants};
use crate::review::{SessionsParams, Signed, db, find, within};

/// The largest comment body, bytes: as on a station.
const MAX_COMMENT_BYTES: usize = 32 * 1024;
/// The largest rating body, bytes: as on a station.
const MAX_RATING_BYTES: usize = MAX_COMMENT_BYTES + 8 * 1024;

/// An attempt's comments, first written first.
pub(crate) async fn comments_of(
    client: &tokio_postgres::Client,
    uuid: uuid::Uuid,
) -> Result<Vec<Comment>, ApiError> {
    let rows = client
        .query(
            "SELECT c.id, i.name, c.text, c.at_s FROM comments c \
                JOIN instructors i ON i.id = c.instructor_id \
                WHERE c.attempt_uuid = $1 ORDER BY c.id",
            &[&uuid],
        )
        .await
        .map_err(db)?;
    Ok(rows
        .iter()
        .map(|r| Comment {
            id: r.get(0),
            instructor: r.get(1),
            text: r.get(2),
            at_s: r.get(3),
        })
        .collect())
}

/// An instructor comments on an attempt within their grants: 201 with the comment.
pub(crate) async fn comment(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
    Body(body): Body<MAX_COMMENT_BYTES>,
) -> Result<(StatusCode, Json<Comment>), ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let row = within(&tx, &i, &id, "a.uuid").await?;
    let text = tuohy_server::comment_text(&body)?;
    let uuid: uuid::Uuid = row.get("uuid");
    let at_s = crate::now_s();
    let comment_id: i64 = tx
        .query_one(
            "INSERT INTO comments (attempt_uuid, instructor_id, text, at_s) \
                VALUES ($1, $2, $3, $4) RETURNING id",
            &[&uuid, &i.id, &text, &at_s],
        )
        .await
        .map_err(db)?
        .get(0);
    crate::identity::audit(
        &tx,
        &i.actor(),
        "attempt.comment",
        &format!("attempt:{uuid}"),
        serde_json::json!({ "comment": comment_id }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok((
        StatusCode::CREATED,
        Json(Comment {
            id: comment_id,
            instructor: i.name,
            text,
            at_s,
        }),
    ))
}

/// An instructor marks an attempt within their grants as a reference, or unmarks it.
pub(crate) async fn reference(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
    Body(body): Body<1024>,
) -> Result<Json<ReferenceMark>, ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let row = within(&tx, &i, &id, "a.uuid").await?;
    let reference = tuohy_server::reference_mark(&body)?;
    let uuid: uuid::Uuid = row.get("uuid");
    tx.execute(
        "UPDATE attempts SET reference = $2 WHERE uuid = $1",
        &[&uuid, &reference],
    )
    .await
    .map_err(db)?;
    crate::identity::audit(
        &tx,
        &i.actor(),
        "attempt.reference",
        &format!("attempt:{uuid}"),
        serde_json::json!({ "reference": reference }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(Json(ReferenceMark { reference }))
}

/// `/api/references`' parameters.
#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct ReferencesParams {
    /// One mode's.
    mode: Option<String>,
}

/// The reference attempts within the instructor's grants, newest first.
pub(crate) async fn references(
    State(hub): State<Hub>,
    Signed(i): Signed,
    QueryParams(q): QueryParams<ReferencesParams>,
) -> Result<Json<Vec<SessionListed>>, ApiError> {
    find(&hub, &i, SessionsParams::references(q.mode)).await
}

/// The ratings with the columns [`rating_of`] reads: each joined to its attempt (`a`, for the
/// caller's conditions) and its instructor's name.
pub(crate) const SELECT_RATINGS: &str = "SELECT a.seq, r.instructor_id, ri.name AS instructor, \
    r.checklist, r.global, r.comment, r.created_at_s, r.updated_at_s FROM ratings r \
    JOIN attempts a ON a.uuid = r.attempt_uuid JOIN instructors ri ON ri.id = r.instructor_id";

/// Ratings rows (of [`SELECT_RATINGS`]) grouped by attempt, in the rows' order within each.
pub(crate) fn by_attempt(
    rows: &[tokio_postgres::Row],
) -> Result<BTreeMap<i64, Vec<Rating>>, ApiError> {
    let mut out: BTreeMap<i64, Vec<Rating>> = BTreeMap::new();
    for r in rows {
        let rating = rating_of(r)?;
        out.entry(rating.session_id).or_default().push(rating);
    }
    Ok(out)
}

pub(crate) fn rating_of(r: &tokio_postgres::Row) -> Result<Rating, ApiError> {
    let checklist: Vec<ChecklistMark> =
        serde_json::from_value(r.get("checklist")).map_err(ApiError::internal)?;
    Ok(Rating {
        session_id: r.get("seq"),
        instructor_id: r.get("instructor_id"),
        instructor: r.get("instructor"),
        checklist,
        global: u8::try_from(r.get::<_, i16>("global")).map_err(ApiError::internal)?,
        comment: r.get("comment"),
        created_at_s: r.get("created_at_s"),
        updated_at_s: r.get("updated_at_s"),
    })
}

/// An attempt's checklist and ratings, first saved first. Each instructor rates independently,
/// as on a station: one who has not rated it yet sees how many ratings there are, not what they
/// say.
pub(crate) async fn ratings(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
) -> Result<Json<SessionRatings>, ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let row = within(&tx, &i, &id, "a.uuid, a.seq, a.mode").await?;
    let uuid: uuid::Uuid = row.get("uuid");
    let rows = tx
        .query(
            &format!(
                "{SELECT_RATINGS} WHERE r.attempt_uuid = $1 \
                    ORDER BY r.created_at_s, r.instructor_id"
            ),
            &[&uuid],
        )
        .await
        .map_err(db)?;
    let mut ratings = rows.iter().map(rating_of).collect::<Result<Vec<_>, _>>()?;
    let withheld = if ratings.iter().any(|r| r.instructor_id == i.id) {
        0
    } else {
        std::mem::take(&mut ratings).len()
    };
    crate::identity::audit(
        &tx,
        &i.actor(),
        "attempt.ratings",
        &format!("attempt:{uuid}"),
        serde_json::json!({ "shown": ratings.len(), "withheld": withheld }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    let mode: String = row.get("mode");
    Ok(Json(SessionRatings {
        session_id: row.get("seq"),
        checklist: tuohy_server::checklist_of(&mode),
        mode,
        ratings,
        withheld,
    }))
}

/// An instructor rates an attempt within their grants: the mode's checklist, a global rating of
/// 1 to 5 and a comment. Their rating replaces their own earlier one (200); their first is 201.
pub(crate) async fn rate(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(id): Path<String>,
    Body(body): Body<MAX_RATING_BYTES>,
) -> Result<(StatusCode, Json<Rating>), ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let row = within(&tx, &i, &id, "a.uuid, a.seq, a.mode").await?;
    let marks = tuohy_server::rating_marks(&row.get::<_, String>("mode"), &body)?;
    let uuid: uuid::Uuid = row.get("uuid");
    let checklist = serde_json::to_value(&marks.checklist).map_err(ApiError::internal)?;
    let now_s = crate::now_s();
    // xmax is 0 for a row this statement inserted, and set for one it updated.
    let saved = tx
        .query_one(
            "INSERT INTO ratings (attempt_uuid, instructor_id, checklist, global, comment, \
                    created_at_s, updated_at_s) VALUES ($1, $2, $3, $4, $5, $6, $6) \
                ON CONFLICT (attempt_uuid, instructor_id) DO UPDATE SET \
                    checklist = EXCLUDED.checklist, global = EXCLUDED.global, \
                    comment = EXCLUDED.comment, updated_at_s = EXCLUDED.updated_at_s \
                RETURNING created_at_s, (xmax = 0) AS created",
            &[
                &uuid,
                &i.id,
                &checklist,
                &i16::from(marks.global),
                &marks.comment,
                &now_s,
            ],
        )
        .await
        .map_err(db)?;
    let created: bool = saved.get("created");
    crate::identity::audit(
        &tx,
        &i.actor(),
        "attempt.rate",
        &format!("attempt:{uuid}"),
        serde_json::json!({ "global": marks.global, "replaced": !created }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((
        status,
        Json(Rating {
            session_id: row.get("seq"),
            instructor_id: i.id,
            instructor: i.name,
            checklist: marks.checklist,
            global: marks.global,
            comment: marks.comment,
            created_at_s: saved.get("created_at_s"),
            updated_at_s: now_s,
        }),
    ))
}

/// How far instructors agree on a cohort's attempts within the asker's grants, at every station
/// and site (`docs/review.md` gives the formulas): 404 for a cohort with no attempt within them.
pub(crate) async fn agreement(
    State(hub): State<Hub>,
    Signed(i): Signed,
    Path(cohort): Path<String>,
) -> Result<Json<Agreement>, ApiError> {
    let mut client = hub.db.get().await.map_err(db)?;
    let tx = client.transaction().await.map_err(db)?;
    let reached = cohort_within(&tx, &i, &cohort).await?;
    if !reached {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no cohort `{cohort}` within your grants"),
        ));
    }
    let rows = tx
        .query(
            &format!(
                "{SELECT_RATINGS} WHERE a.cohort = $2 AND {} \
                    ORDER BY a.seq, r.created_at_s, r.instructor_id",
                within_grants("$1", false)
            ),
            &[&i.id, &cohort],
        )
        .await
        .map_err(db)?;
    let by_attempt = by_attempt(&rows)?;
    crate::identity::audit(
        &tx,
        &i.actor(),
        "cohort.agreement",
        &format!("cohort:{cohort}"),
        serde_json::json!({ "ratings": rows.len() }),
    )
    .await?;
    tx.commit().await.map_err(db)?;
    Ok(Json(tuohy_server::agreement::agreement(
        &cohort,
        &by_attempt,
    )))
}

/// Whether an attempt of `cohort` is within the instructor's grants.
pub(crate) async fn cohort_within(
    tx: &tokio_postgres::Transaction<'_>,
    i: &Instructor,
    cohort: &str,
) -> Result<bool, ApiError> {
    let row = tx
        .query_one(
            &format!(
                "SELECT EXISTS (SELECT 1 FROM attempts a WHERE a.cohort = $2 AND {})",
                within_grants("$1", false)
            ),
            &[&i.id, &cohort],
        )
        .await
        .map_err(db)?;
    Ok(row.get(0))
}
