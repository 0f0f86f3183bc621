//! Who is calling: a station, by its token. A token is enrolled for one station of one site
//! (`tuohy hub enrol`), kept as its SHA-256, rotated or revoked; the hub takes the site and the
//! station from it, never from a body. Every change of identity goes to the audit log in its
//! own transaction.

use axum::http::HeaderMap;
use base64::Engine as _;
use rand::RngCore as _;
use sha2::{Digest as _, Sha256};

use crate::Failure;

/// What a station's token starts with (so that a leaked one is recognisable).
pub const TOKEN_PREFIX: &str = "tuohy-station-";

/// The station a request's token names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Station {
    /// The station's id.
    pub id: i64,
    /// Its name within its site.
    pub name: String,
    /// Its site's id.
    pub site_id: i64,
    /// Its site's name.
    pub site: String,
}

fn new_token() -> String {
    let mut bytes = [0u8; 32];
    rand::rng().fill_bytes(&mut bytes);
    format!(
        "{TOKEN_PREFIX}{}",
        base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes)
    )
}

fn token_sha256(token: &str) -> Vec<u8> {
    Sha256::digest(token.as_bytes()).to_vec()
}

/// Writes `action` on `target` by `actor` to the audit log, inside `tx`.
pub async fn audit(
    tx: &tokio_postgres::Transaction<'_>,
    actor: &str,
    action: &str,
    target: &str,
    detail: serde_json::Value,
) -> Result<(), Failure> {
    tx.execute(
        "INSERT INTO audit_events (actor, action, target, detail) VALUES ($1, $2, $3, $4)",
        &[&actor, &action, &target, &detail],
    )
    .await?;
    Ok(())
}

/// Enrols station `station` of site `site` (created if new) and returns its token, which is
/// shown once; [`Failure::Conflict`] if the station is enrolled already (rotate its token).
pub async fn enrol(
    pool: &deadpool_postgres::Pool,
    site: &str,
    station: &str,
    actor: &str,
) -> Result<String, Failure> {
    for (what, name) in [("site", site), ("station", station)] {
        if name.trim().is_empty() || name.len() > 100 {
            return Err(Failure::Invalid(format!(
                "a {what}'s name has 1 to 100 characters"
            )));
        }
    }
    let token = new_token();
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    tx.execute(
        "INSERT INTO sites (name) VALUES ($1) ON CONFLICT (name) DO NOTHING",
        &[&site],
    )
    .await?;
    let site_id: i64 = tx
        .query_one("SELECT id FROM sites WHERE name = $1", &[&site])
        .await?
        .get(0);
    let inserted = tx
        .execute(
            "INSERT INTO stations (site_id, name, token_sha256) VALUES ($1, $2, $3) \
                ON CONFLICT (site_id, name) DO NOTHING",
            &[&site_id, &station, &token_sha256(&token)],
        )
        .await?;
    if inserted == 0 {
        return Err(Failure::Conflict(format!(
            "station {station:?} of site {site:?} is enrolled already: rotate its token instead"
        )));
    }
    audit(
        &tx,
        actor,
        "station.enrol",
        &format!("{site}/{station}"),
        serde_json::json!({}),
    )
    .await?;
    tx.commit().await?;
    Ok(token)
}

/// Gives station `station` of site `site` a new token (the old one stops working) and returns
/// it; a revoked station is enrolled again this way.
pub async fn rotate(
    pool: &deadpool_postgres::Pool,
    site: &str,
    station: &str,
    actor: &str,
) -> Result<String, Failure> {
    let token = new_token();
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let n = tx
        .execute(
            "UPDATE stations SET token_sha256 = $3, rotated_at = now(), revoked_at = NULL \
                WHERE name = $2 AND site_id = (SELECT id FROM sites WHERE name = $1)",
            &[&site, &station, &token_sha256(&token)],
        )
        .await?;
    if n == 0 {
        return Err(no_station(site, station));
    }
    audit(
        &tx,
        actor,
        "station.rotate",
        &format!("{site}/{station}"),
        serde_json::json!({}),
    )
    .await?;
    tx.commit().await?;
    Ok(token)
}

/// Revokes station `station`'s token: the hub refuses it from now on.
pub async fn revoke(
    pool: &deadpool_postgres::Pool,
    site: &str,
    station: &str,
    actor: &str,
) -> Result<(), Failure> {
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let n = tx
        .execute(
            "UPDATE stations SET revoked_at = now() WHERE name = $2 \
                AND site_id = (SELECT id FROM sites WHERE name = $1) AND revoked_at IS NULL",
            &[&site, &station],
        )
        .await?;
    if n == 0 {
        return Err(no_station(site, station));
    }
    audit(
        &tx,
        actor,
        "station.revoke",
        &format!("{site}/{station}"),
        serde_json::json!({}),
    )
    .await?;
    tx.commit().await?;
    Ok(())
}

fn no_station(site: &str, station: &str) -> Failure {
    Failure::NotFound(format!("no enrolled station {station:?} at site {site:?}"))
}

/// How long the hub trusts a token it has checked without asking the database again: a
/// revocation (by `tuohy hub revoke`, another process) takes effect within this long. Ours: a
/// station's requests come in bursts (a recording's pieces), and each would otherwise cost a
/// query.
pub const TOKEN_CACHE: std::time::Duration = std::time::Duration::from_secs(10);
/// Most tokens remembered at once (only known ones are: a guess is never cached).
const TOKEN_CACHE_MAX: usize = 10_000;

/// Tokens checked lately, by their SHA-256.
#[derive(Debug, Default)]
pub struct TokenCache(
    std::sync::Mutex<std::collections::HashMap<Vec<u8>, (Station, std::time::Instant)>>,
);

impl TokenCache {
    fn get(&self, sha: &[u8]) -> Option<Station> {
        let map = self.0.lock().ok()?;
        map.get(sha)
            .filter(|(_, at)| at.elapsed() < TOKEN_CACHE)
            .map(|(s, _)| s.clone())
    }

    fn put(&self, sha: Vec<u8>, station: &Station) {
        if let Ok(mut map) = self.0.lock() {
            if map.len() >= TOKEN_CACHE_MAX {
                map.retain(|_, (_, at)| at.elapsed() < TOKEN_CACHE);
                if map.len() >= TOKEN_CACHE_MAX {
                    map.clear();
                }
            }
            map.insert(sha, (station.clone(), std::time::Instant::now()));
        }
    }
}

/// The station whose token `headers` carry (`Authorization: Bearer ...`).
pub async fn station(hub: &crate::Hub, headers: &HeaderMap) -> Result<Station, Failure> {
    let token = headers
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .ok_or_else(|| {
            Failure::Unauthorized("a station's token is needed: Authorization: Bearer ...".into())
        })?;
    let sha = token_sha256(token);
    if let Some(station) = hub.tokens.get(&sha) {
        return Ok(station);
    }
    let client = hub.db.get().await?;
    let statement = client
        .prepare_cached(
            "SELECT s.id, s.name, s.site_id, si.name AS site FROM stations s \
                JOIN sites si ON si.id = s.site_id \
                WHERE s.token_sha256 = $1 AND s.revoked_at IS NULL",
        )
        .await?;
    let row = client
        .query_opt(&statement, &[&sha])
        .await?
        .ok_or_else(|| {
            Failure::Unauthorized(
                "the hub does not know this station's token (or revoked it)".into(),
            )
        })?;
    let station = Station {
        id: row.get("id"),
        name: row.get("name"),
        site_id: row.get("site_id"),
        site: row.get("site"),
    };
    hub.tokens.put(sha, &station);
    Ok(station)
}

/// What linking two sites' names of one trainee did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Linked {
    /// The trainee both names are of now (the first name's).
    pub trainee_id: i64,
    /// The trainee merged into it, gone now; none when both names were of one already.
    pub merged: Option<i64>,
    /// The attempts that moved to it.
    pub attempts: u64,
}

/// The trainee site `site` knows as `name`, locked for the transaction.
async fn alias_of(
    tx: &tokio_postgres::Transaction<'_>,
    site: &str,
    name: &str,
) -> Result<i64, Failure> {
    let row = tx
        .query_opt(
            "SELECT t.id FROM trainee_aliases x JOIN sites s ON s.id = x.site_id \
                JOIN trainees t ON t.id = x.trainee_id WHERE s.name = $1 AND x.name = $2 \
                FOR UPDATE OF t",
            &[&site, &name],
        )
        .await?
        .ok_or_else(|| Failure::NotFound(format!("no trainee {name:?} at site {site:?}")))?;
    Ok(row.get(0))
}

/// Records that `name` at site `site` and `other_name` at site `other_site` are one person: the
/// second's trainee is merged into the first's (their attempts, names and boards), in one
/// transaction, audited as `trainee.link`. Their attempts, pages and boards are one trainee's
/// from then on. The trainees are locked first, so an attempt arriving for either meanwhile
/// waits, and one that arrives for the merged trainee after is refused and sent again by its
/// station under the first's name.
pub async fn link_trainees(
    pool: &deadpool_postgres::Pool,
    (site, name): (&str, &str),
    (other_site, other_name): (&str, &str),
    actor: &str,
) -> Result<Linked, Failure> {
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let keep = alias_of(&tx, site, name).await?;
    let gone = alias_of(&tx, other_site, other_name).await?;
    if keep == gone {
        return Ok(Linked {
            trainee_id: keep,
            merged: None,
            attempts: 0,
        });
    }
    let attempts = tx
        .execute(
            "UPDATE attempts SET trainee_id = $1 WHERE trainee_id = $2",
            &[&keep, &gone],
        )
        .await?;
    tx.execute(
        "UPDATE trainee_aliases SET trainee_id = $1 WHERE trainee_id = $2",
        &[&keep, &gone],
    )
    .await?;
    crate::retention::rebuild_bests(&tx, &[keep, gone]).await?;
    tx.execute("DELETE FROM trainees WHERE id = $1", &[&gone])
        .await?;
    // The names are not written to the log (an erasure would leave them there): the ids are.
    audit(
        &tx,
        actor,
        "trainee.link",
        &format!("trainee {keep}"),
        serde_json::json!({ "merged": gone, "attempts": attempts }),
    )
    .await?;
    tx.commit().await?;
    Ok(Linked {
        trainee_id: keep,
        merged: Some(gone),
        attempts,
    })
}
