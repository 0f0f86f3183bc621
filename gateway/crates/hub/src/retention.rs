//! Deleting what a site no longer keeps: its attempts (rows and recordings) older than its
//! `retention_days` (off unless set), and everything of one trainee on request (erasure). Both
//! are audited, and the boards of the trainees touched are rebuilt from what remains.

use object_store::ObjectStoreExt as _;

use crate::identity::audit;
use crate::{Failure, Hub};

/// What a deletion removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Deleted {
    /// Attempts (rows).
    pub attempts: u64,
    /// Recordings (objects).
    pub recordings: u64,
}

/// The best-score rows of `trainees`, rebuilt from their remaining attempts (after a deletion
/// took some of their bests away), inside `tx`.
pub async fn rebuild_bests(
    tx: &tokio_postgres::Transaction<'_>,
    trainees: &[i64],
) -> Result<(), Failure> {
    tx.execute(
        "DELETE FROM best_scores WHERE trainee_id = ANY($1)",
        &[&trainees],
    )
    .await?;
    const WEEK: &str = "'week:' || to_char(date_trunc('week', to_timestamp(a.started_at_s) \
        AT TIME ZONE 'UTC'), 'YYYY-MM-DD')";
    for (period, cohort, site) in [
        ("'all'", "a.cohort", "a.site_id"),
        ("'all'", "'*'", "a.site_id"),
        ("'all'", "a.cohort", "0"),
        ("'all'", "'*'", "0"),
        (WEEK, "a.cohort", "a.site_id"),
        (WEEK, "'*'", "a.site_id"),
        (WEEK, "a.cohort", "0"),
        (WEEK, "'*'", "0"),
    ] {
        tx.execute(
            &format!(
                "INSERT INTO best_scores (period, mode, level, cohort, site_id, trainee_id, \
                    score, attempt_uuid, started_at_s) \
                 SELECT DISTINCT ON (1, 2, 3, 4, 5, 6) {period}, a.mode, a.level, {cohort}, \
                    {site}::int8, a.trainee_id, a.score, a.uuid, a.started_at_s FROM attempts a \
                    WHERE a.trainee_id = ANY($1) AND a.outcome = 'ended' \
                        AND a.score IS NOT NULL AND a.level <> 'practice' \
                    ORDER BY 1, 2, 3, 4, 5, 6, a.score DESC, a.started_at_s"
            ),
            &[&trainees],
        )
        .await?;
    }
    Ok(())
}

/// Deletes the attempts `uuids` (recordings first: a recording whose row is gone could never be
/// found again), rebuilds their trainees' boards, removes trainee `erase` altogether if given,
/// and audits it as `action` on `target`, all but the recordings in one transaction.
async fn delete_attempts(
    hub: &Hub,
    uuids: &[uuid::Uuid],
    erase: Option<i64>,
    actor: &str,
    action: &str,
    target: &str,
    detail: serde_json::Value,
) -> Result<Deleted, Failure> {
    let mut client = hub.db.get().await?;
    let rows = client
        .query(
            "SELECT uuid, recording_key, site_id FROM attempts WHERE uuid = ANY($1)",
            &[&uuids],
        )
        .await?;
    let mut deleted = Deleted::default();
    for r in &rows {
        let uuid: uuid::Uuid = r.get("uuid");
        let site_id: i64 = r.get("site_id");
        // The confirmed recording, and any piece of an upload still under way.
        let key = r
            .get::<_, Option<String>>("recording_key")
            .map(object_store::path::Path::from)
            .unwrap_or_else(|| crate::ingest::recording_path(site_id, uuid));
        match hub.objects.delete(&key).await {
            Ok(()) => deleted.recordings += 1,
            Err(object_store::Error::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        let parts = client
            .query(
                "SELECT start_offset FROM upload_parts WHERE uuid = $1",
                &[&uuid],
            )
            .await?;
        for p in parts {
            let start = u64::try_from(p.get::<_, i64>(0)).unwrap_or(0);
            match hub
                .objects
                .delete(&crate::ingest::part_path(uuid, start))
                .await
            {
                Ok(()) | Err(object_store::Error::NotFound { .. }) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
    let tx = client.transaction().await?;
    let trainees: Vec<i64> = tx
        .query(
            "DELETE FROM attempts WHERE uuid = ANY($1) RETURNING trainee_id",
            &[&uuids],
        )
        .await?
        .iter()
        .map(|r| r.get(0))
        .collect();
    deleted.attempts = trainees.len() as u64;
    let mut touched = trainees;
    touched.sort_unstable();
    touched.dedup();
    rebuild_bests(&tx, &touched).await?;
    if let Some(trainee) = erase {
        tx.execute("DELETE FROM best_scores WHERE trainee_id = $1", &[&trainee])
            .await?;
        tx.execute(
            "DELETE FROM trainee_aliases WHERE trainee_id = $1",
            &[&trainee],
        )
        .await?;
        tx.execute("DELETE FROM trainees WHERE id = $1", &[&trainee])
            .await?;
    }
    let mut detail = detail;
    if let Some(d) = detail.as_object_mut() {
        d.insert("attempts".into(), deleted.attempts.into());
        d.insert("recordings".into(), deleted.recordings.into());
    }
    audit(&tx, actor, action, target, detail).await?;
    tx.commit().await?;
    hub.boards.changed();
    Ok(deleted)
}

/// One pass of retention: at every site with `retention_days`, the attempts that ended (by
/// their station's clock, corrected by its skew) longer ago than that, in batches of 500.
pub async fn sweep(hub: &Hub, actor: &str) -> Result<Deleted, Failure> {
    let sites = {
        let client = hub.db.get().await?;
        client
            .query(
                "SELECT id, name, retention_days FROM sites WHERE retention_days IS NOT NULL \
                    ORDER BY id",
                &[],
            )
            .await?
    };
    let mut total = Deleted::default();
    for site in sites {
        let (id, name, days): (i64, String, i32) = (site.get(0), site.get(1), site.get(2));
        loop {
            let expired: Vec<uuid::Uuid> = {
                let client = hub.db.get().await?;
                client
                    .query(
                        "SELECT uuid FROM attempts WHERE site_id = $1 AND \
                            ended_at_s + clock_skew_s < extract(epoch FROM now()) - $2::int8 * 86400 \
                            ORDER BY seq LIMIT 500",
                        &[&id, &i64::from(days)],
                    )
                    .await?
                    .iter()
                    .map(|r| r.get(0))
                    .collect()
            };
            if expired.is_empty() {
                break;
            }
            let d = delete_attempts(
                hub,
                &expired,
                None,
                actor,
                "retention.delete",
                &format!("site {name}"),
                serde_json::json!({ "retention_days": days }),
            )
            .await?;
            total.attempts += d.attempts;
            total.recordings += d.recordings;
        }
    }
    if total.attempts > 0 {
        tracing::info!(
            attempts = total.attempts,
            recordings = total.recordings,
            "retention deleted what the sites no longer keep"
        );
    }
    Ok(total)
}

/// Erases the trainee known at `site` as `name`: every attempt of theirs at every site, their
/// recordings, their names and their boards. The audit log keeps the trainee's id, not a name.
pub async fn erase_trainee(
    hub: &Hub,
    site: &str,
    name: &str,
    actor: &str,
) -> Result<Deleted, Failure> {
    let trainee: i64 = {
        let client = hub.db.get().await?;
        client
            .query_opt(
                "SELECT a.trainee_id FROM trainee_aliases a JOIN sites s ON s.id = a.site_id \
                    WHERE s.name = $1 AND a.name = $2",
                &[&site, &name],
            )
            .await?
            .ok_or_else(|| Failure::NotFound(format!("no trainee {name:?} at site {site:?}")))?
            .get(0)
    };
    erase_trainee_id(hub, trainee, actor).await
}

/// Erases trainee `trainee` (the hub's id), as [`erase_trainee`] does.
pub async fn erase_trainee_id(hub: &Hub, trainee: i64, actor: &str) -> Result<Deleted, Failure> {
    let uuids: Vec<uuid::Uuid> = {
        let client = hub.db.get().await?;
        client
            .query(
                "SELECT uuid FROM attempts WHERE trainee_id = $1",
                &[&trainee],
            )
            .await?
            .iter()
            .map(|r| r.get(0))
            .collect()
    };
    delete_attempts(
        hub,
        &uuids,
        Some(trainee),
        actor,
        "trainee.erase",
        &format!("trainee {trainee}"),
        serde_json::json!({}),
    )
    .await
}

/// Sets a site's retention (`None`: keep forever) and whether its trainees are pseudonyms on
/// boards across sites (unchanged if `None`); audited. A running hub's boards show the change
/// within their cache's second.
pub async fn set_site(
    pool: &deadpool_postgres::Pool,
    site: &str,
    retention_days: Option<Option<i32>>,
    pseudonymous: Option<bool>,
    actor: &str,
) -> Result<(), Failure> {
    if let Some(Some(d)) = retention_days
        && d < 1
    {
        return Err(Failure::Invalid(
            "a site keeps its attempts for at least one day".into(),
        ));
    }
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let n = tx
        .execute(
            "UPDATE sites SET \
                retention_days = CASE WHEN $2 THEN $3 ELSE retention_days END, \
                pseudonymous = COALESCE($4, pseudonymous) WHERE name = $1",
            &[
                &site,
                &retention_days.is_some(),
                &retention_days.flatten(),
                &pseudonymous,
            ],
        )
        .await?;
    if n == 0 {
        return Err(Failure::NotFound(format!("no site {site:?}")));
    }
    audit(
        &tx,
        actor,
        "site.settings",
        &format!("site {site}"),
        serde_json::json!({
            "retention_days": retention_days.map(|d| d.map_or(serde_json::Value::Null, Into::into)),
            "pseudonymous": pseudonymous,
        }),
    )
    .await?;
    tx.commit().await?;
    Ok(())
}
