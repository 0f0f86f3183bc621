//! Instructors on the hub: their passwords (argon2id, as on a station), what each may see (a
//! grant: a site, a cohort at every site, or a cohort at one site), and their sign-in tokens
//! (kept as their SHA-256, 12 hours, as on a station). Adding an instructor and every change of
//! a grant go to the audit log in the change's own transaction.

use crate::Failure;
use crate::identity::audit;

/// What a grant lets its instructor do: `instructor` sees and watches the attempts within it;
/// `admin` also erases a trainee's attempts within it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Sees, plays back and watches.
    Instructor,
    /// And erases.
    Admin,
}

impl Role {
    /// Its name in the database and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Instructor => "instructor",
            Self::Admin => "admin",
        }
    }

    fn parse(s: &str) -> Self {
        if s == "admin" {
            Self::Admin
        } else {
            Self::Instructor
        }
    }
}

/// One thing an instructor may see.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grant {
    /// The site's name, or none: the cohort at every site.
    pub site: Option<String>,
    /// The cohort, or none: every cohort of the site.
    pub cohort: Option<String>,
    /// What they may do there.
    pub role: Role,
}

/// A signed-in instructor, with their grants.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Instructor {
    /// Their id.
    pub id: i64,
    /// Their sign-in name.
    pub name: String,
    /// What they may see.
    pub grants: Vec<Grant>,
}

impl Instructor {
    /// The actor the audit log names.
    pub fn actor(&self) -> String {
        format!("instructor:{}", self.name)
    }
}

/// The SQL condition that attempt `a` is within the grants of the instructor whose id is the
/// parameter `instructor` (`$1`); with `admin_only`, within their grants of the admin role.
pub fn within_grants(instructor: &str, admin_only: bool) -> String {
    within_grants_of("a", instructor, admin_only)
}

/// [`within_grants`] for the attempts row named `attempt` in the query.
pub fn within_grants_of(attempt: &str, instructor: &str, admin_only: bool) -> String {
    let role = if admin_only {
        " AND g.role = 'admin'"
    } else {
        ""
    };
    format!(
        "EXISTS (SELECT 1 FROM instructor_grants g WHERE g.instructor_id = {instructor}{role} \
            AND (g.site_id IS NULL OR g.site_id = {attempt}.site_id) \
            AND (g.cohort IS NULL OR g.cohort = {attempt}.cohort))"
    )
}

fn check_name(what: &str, s: &str) -> Result<(), Failure> {
    let n = s.chars().count();
    if n == 0 || n > 64 || s.chars().any(char::is_control) || s.trim() != s {
        return Err(Failure::Invalid(format!(
            "{what} must be 1 to 64 printable characters, without spaces at either end"
        )));
    }
    Ok(())
}

/// Adds instructor `name` with the argon2id PHC string `phc` (hashed by the caller, off the
/// async threads); [`Failure::Conflict`] if the name is taken.
pub async fn add(
    pool: &deadpool_postgres::Pool,
    name: &str,
    phc: &str,
    actor: &str,
) -> Result<i64, Failure> {
    check_name("an instructor's name", name)?;
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let id: Option<i64> = tx
        .query_opt(
            "INSERT INTO instructors (name, password_phc) VALUES ($1, $2) \
                ON CONFLICT (name) DO NOTHING RETURNING id",
            &[&name, &phc],
        )
        .await?
        .map(|r| r.get(0));
    let id = id.ok_or_else(|| Failure::Conflict(format!("instructor {name:?} exists already")))?;
    audit(
        &tx,
        actor,
        "instructor.add",
        &format!("instructor:{name}"),
        serde_json::json!({}),
    )
    .await?;
    tx.commit().await?;
    Ok(id)
}

/// Grants instructor `name` the attempts of `site` and/or `cohort` with `role` (a grant that
/// exists takes the new role). The site must exist (a station of it enrolled).
pub async fn grant(
    pool: &deadpool_postgres::Pool,
    name: &str,
    site: Option<&str>,
    cohort: Option<&str>,
    role: Role,
    actor: &str,
) -> Result<(), Failure> {
    if site.is_none() && cohort.is_none() {
        return Err(Failure::Invalid(
            "a grant names a site, a cohort, or both".into(),
        ));
    }
    if let Some(c) = cohort {
        check_name("a cohort", c)?;
    }
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let (instructor_id, site_id) = grant_target(&tx, name, site).await?;
    tx.execute(
        "INSERT INTO instructor_grants (instructor_id, site_id, cohort, role) \
            VALUES ($1, $2, $3, $4) \
            ON CONFLICT (instructor_id, COALESCE(site_id, 0), COALESCE(cohort, '')) \
            DO UPDATE SET role = EXCLUDED.role",
        &[&instructor_id, &site_id, &cohort, &role.as_str()],
    )
    .await?;
    audit(
        &tx,
        actor,
        "instructor.grant",
        &format!("instructor:{name}"),
        serde_json::json!({ "site": site, "cohort": cohort, "role": role.as_str() }),
    )
    .await?;
    tx.commit().await?;
    Ok(())
}

/// Takes a grant from instructor `name` (the one naming exactly `site` and `cohort`).
pub async fn ungrant(
    pool: &deadpool_postgres::Pool,
    name: &str,
    site: Option<&str>,
    cohort: Option<&str>,
    actor: &str,
) -> Result<(), Failure> {
    let mut client = pool.get().await?;
    let tx = client.transaction().await?;
    let (instructor_id, site_id) = grant_target(&tx, name, site).await?;
    let n = tx
        .execute(
            "DELETE FROM instructor_grants WHERE instructor_id = $1 \
                AND COALESCE(site_id, 0) = COALESCE($2::bigint, 0) \
                AND COALESCE(cohort, '') = COALESCE($3::text, '')",
            &[&instructor_id, &site_id, &cohort],
        )
        .await?;
    if n == 0 {
        return Err(Failure::NotFound(format!(
            "instructor {name:?} has no grant of site {site:?} and cohort {cohort:?}"
        )));
    }
    audit(
        &tx,
        actor,
        "instructor.ungrant",
        &format!("instructor:{name}"),
        serde_json::json!({ "site": site, "cohort": cohort }),
    )
    .await?;
    tx.commit().await?;
    Ok(())
}

async fn grant_target(
    tx: &tokio_postgres::Transaction<'_>,
    name: &str,
    site: Option<&str>,
) -> Result<(i64, Option<i64>), Failure> {
    let instructor_id: i64 = tx
        .query_opt("SELECT id FROM instructors WHERE name = $1", &[&name])
        .await?
        .ok_or_else(|| Failure::NotFound(format!("no instructor {name:?}")))?
        .get(0);
    let site_id = match site {
        None => None,
        Some(s) => Some(
            tx.query_opt("SELECT id FROM sites WHERE name = $1", &[&s])
                .await?
                .ok_or_else(|| {
                    Failure::NotFound(format!("no site {s:?} (enrol a station of it first)"))
                })?
                .get::<_, i64>(0),
        ),
    };
    Ok((instructor_id, site_id))
}

/// Instructor `name`'s id and PHC string, if they exist.
pub async fn credentials(
    pool: &deadpool_postgres::Pool,
    name: &str,
) -> Result<Option<(i64, String)>, Failure> {
    let client = pool.get().await?;
    Ok(client
        .query_opt(
            "SELECT id, password_phc FROM instructors WHERE name = $1",
            &[&name],
        )
        .await?
        .map(|r| (r.get(0), r.get(1))))
}

/// Keeps a sign-in token (its SHA-256) for instructor `id` until `expires_at_s`, dropping their
/// expired ones.
pub async fn put_token(
    pool: &deadpool_postgres::Pool,
    sha: &[u8; 32],
    id: i64,
    expires_at_s: f64,
) -> Result<(), Failure> {
    let client = pool.get().await?;
    client
        .execute(
            "DELETE FROM instructor_tokens WHERE instructor_id = $1 AND expires_at_s < $2",
            &[&id, &crate::now_s()],
        )
        .await?;
    client
        .execute(
            "INSERT INTO instructor_tokens (token_sha256, instructor_id, expires_at_s) \
                VALUES ($1, $2, $3)",
            &[&sha.as_slice(), &id, &expires_at_s],
        )
        .await?;
    Ok(())
}

/// Forgets a sign-in token.
pub async fn revoke_token(pool: &deadpool_postgres::Pool, sha: &[u8; 32]) -> Result<(), Failure> {
    let client = pool.get().await?;
    client
        .execute(
            "DELETE FROM instructor_tokens WHERE token_sha256 = $1",
            &[&sha.as_slice()],
        )
        .await?;
    Ok(())
}

/// The instructor whose unexpired token has SHA-256 `sha`, with their grants.
pub async fn by_token(
    pool: &deadpool_postgres::Pool,
    sha: &[u8; 32],
) -> Result<Option<Instructor>, Failure> {
    let client = pool.get().await?;
    let found = client
        .query_opt(
            "SELECT i.id, i.name FROM instructor_tokens t JOIN instructors i ON i.id = t.instructor_id \
                WHERE t.token_sha256 = $1 AND t.expires_at_s > $2",
            &[&sha.as_slice(), &crate::now_s()],
        )
        .await?;
    let Some(row) = found else {
        return Ok(None);
    };
    let id: i64 = row.get(0);
    let grants = client
        .query(
            "SELECT s.name, g.cohort, g.role FROM instructor_grants g \
                LEFT JOIN sites s ON s.id = g.site_id WHERE g.instructor_id = $1 \
                ORDER BY s.name NULLS FIRST, g.cohort NULLS FIRST",
            &[&id],
        )
        .await?
        .iter()
        .map(|r| Grant {
            site: r.get(0),
            cohort: r.get(1),
            role: Role::parse(r.get::<_, &str>(2)),
        })
        .collect();
    Ok(Some(Instructor {
        id,
        name: row.get(1),
        grants,
    }))
}
