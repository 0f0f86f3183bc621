//! `tuohy hub`: the review service for many stations (`docs/hub.md`), and its stations'
//! enrolment. `tuohy hub --database URL` serves; `tuohy hub enrol|rotate|revoke` manage the
//! stations' tokens.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use tuohy_hub::{Failure, Hub, HubConfig};

use crate::UsageError;

/// `tuohy hub`: serve, or manage the stations.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct HubArgs {
    #[command(subcommand)]
    command: Option<HubCommand>,
    #[command(flatten)]
    serve: ServeArgs,
}

/// Where the hub keeps what it has (every subcommand needs the database).
#[derive(Debug, Clone, Args)]
struct DatabaseArg {
    /// PostgreSQL's URL (default: $TUOHY_HUB_DATABASE).
    #[arg(long, value_name = "URL")]
    database: Option<String>,
}

#[derive(Debug, Args)]
struct ServeArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// Where recordings go: file:///path or s3://bucket/prefix (S3's endpoint and credentials
    /// from AWS_ENDPOINT, AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION, AWS_ALLOW_HTTP).
    #[arg(
        long,
        value_name = "URL",
        default_value = "file:///var/lib/tuohy-hub/recordings"
    )]
    store: String,
    /// Where to listen.
    #[arg(long, value_name = "ADDR", default_value = "0.0.0.0:8443")]
    listen: SocketAddr,
    /// TLS certificate chain (PEM).
    #[arg(long, value_name = "PEM", requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Serve plain HTTP, only behind a reverse proxy on this host that terminates TLS.
    #[arg(long, conflicts_with_all = ["tls_cert", "tls_key"])]
    plain: bool,
    /// Seconds between two passes of retention (sites with `retention_days`; the first pass at
    /// the start).
    #[arg(long, value_name = "S", default_value_t = 3600, value_parser = clap::value_parser!(u64).range(1..))]
    retention_every_s: u64,
    /// The web app's folder for the review pages (relative to the repository's root; the app
    /// built into the binary where the folder has no index.html).
    #[arg(long, value_name = "DIR", default_value = "web/dist")]
    web: PathBuf,
}

#[derive(Debug, Subcommand)]
enum HubCommand {
    /// Enrol a station of a site (the site is added if new) and print its token, once.
    Enrol(StationArgs),
    /// Give a station a new token (the old one stops working) and print it.
    Rotate(StationArgs),
    /// Revoke a station's token: the hub refuses it from now on.
    Revoke(StationArgs),
    /// Set a site's retention (its attempts deleted after N days) or its pseudonyms on boards
    /// across sites.
    Site(SiteArgs),
    /// Erase a trainee: every attempt of theirs at every site, their recordings, their names.
    Erase(EraseArgs),
    /// Say that two sites' names are one trainee's: the second is merged into the first (their
    /// attempts, names and boards).
    Link(LinkArgs),
    /// Run one pass of retention now and say what it deleted.
    Sweep(SweepArgs),
    /// Add an instructor of the review pages; the password is read from stdin (one line, at
    /// least 10 characters).
    Instructor(InstructorArgs),
    /// Let an instructor see the attempts of a site, of a cohort at every site, or of a cohort
    /// at one site (a grant that exists takes the new role).
    Grant(GrantArgs),
    /// Take back the grant that names exactly this site and cohort.
    Ungrant(GrantArgs),
}

#[derive(Debug, Args)]
struct InstructorArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// The instructor's sign-in name.
    #[arg(long, value_name = "NAME")]
    name: String,
    /// Read the password from stdin (always so; accepted for scripts that say it).
    #[arg(long)]
    password_stdin: bool,
}

#[derive(Debug, Args)]
struct GrantArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// The instructor's sign-in name.
    #[arg(long, value_name = "NAME")]
    instructor: String,
    /// The site (every cohort of it, or only --cohort's).
    #[arg(long, value_name = "SITE", required_unless_present = "cohort")]
    site: Option<String>,
    /// The cohort (at every site, or only at --site).
    #[arg(long, value_name = "COHORT")]
    cohort: Option<String>,
    /// instructor (sees, plays back, watches) or admin (also erases a trainee's attempts).
    #[arg(long, value_name = "ROLE", default_value = "instructor", value_parser = ["instructor", "admin"])]
    role: String,
}

#[derive(Debug, Args)]
struct SiteArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// The site.
    #[arg(long, value_name = "SITE")]
    site: String,
    /// Delete the site's attempts (rows and recordings) this many days after they end.
    #[arg(long, value_name = "DAYS", conflicts_with = "keep_forever")]
    retention_days: Option<i32>,
    /// Keep the site's attempts for ever (the default).
    #[arg(long)]
    keep_forever: bool,
    /// Show the site's trainees as pseudonyms on boards across sites (true or false).
    #[arg(long, value_name = "BOOL")]
    pseudonymous: Option<bool>,
}

#[derive(Debug, Args)]
struct EraseArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// The site whose name for the trainee is given.
    #[arg(long, value_name = "SITE")]
    site: String,
    /// The trainee's name at that site.
    #[arg(long, value_name = "NAME")]
    trainee: String,
    /// Where the recordings are (as `tuohy hub --store`).
    #[arg(
        long,
        value_name = "URL",
        default_value = "file:///var/lib/tuohy-hub/recordings"
    )]
    store: String,
}

#[derive(Debug, Args)]
struct LinkArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// The site of the name kept.
    #[arg(long, value_name = "SITE")]
    site: String,
    /// The trainee's name at that site.
    #[arg(long, value_name = "NAME")]
    trainee: String,
    /// The other site (the same site for two names there).
    #[arg(long, value_name = "SITE")]
    with_site: String,
    /// The trainee's name at the other site, merged into the first.
    #[arg(long, value_name = "NAME")]
    with_trainee: String,
}

#[derive(Debug, Args)]
struct SweepArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// Where the recordings are (as `tuohy hub --store`).
    #[arg(
        long,
        value_name = "URL",
        default_value = "file:///var/lib/tuohy-hub/recordings"
    )]
    store: String,
}

#[derive(Debug, Args)]
struct StationArgs {
    #[command(flatten)]
    database: DatabaseArg,
    /// The site (a centre).
    #[arg(long, value_name = "SITE")]
    site: String,
    /// The station's name within its site.
    #[arg(long, value_name = "NAME")]
    station: String,
}

impl DatabaseArg {
    /// A pool of connections to the database, migrated.
    async fn pool(&self) -> anyhow::Result<tuohy_hub::db::Pool> {
        let pool = tuohy_hub::db::pool(&self.url()?).map_err(failure)?;
        tuohy_hub::db::migrate(&pool).await.map_err(failure)?;
        Ok(pool)
    }

    fn url(&self) -> anyhow::Result<String> {
        self.database
            .clone()
            .or_else(|| std::env::var("TUOHY_HUB_DATABASE").ok())
            .filter(|u| !u.is_empty())
            .ok_or_else(|| {
                UsageError(
                    "the hub needs its database: --database postgres://... or $TUOHY_HUB_DATABASE"
                        .into(),
                )
                .into()
            })
    }
}

/// The hub's refusal as a sentence; a user's mistake exits 2.
fn failure(e: Failure) -> anyhow::Error {
    match e {
        Failure::Invalid(m) | Failure::NotFound(m) | Failure::Conflict(m) | Failure::Config(m) => {
            UsageError(m).into()
        }
        other => anyhow::anyhow!("{other}"),
    }
}

/// Runs `tuohy hub`.
pub fn run(
    args: &HubArgs,
    stdin: &mut dyn std::io::BufRead,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    // Who ran the command, for the audit log: the login's name, else the process's uid.
    let user = ["USER", "LOGNAME"]
        .iter()
        .find_map(|v| std::env::var(v).ok().filter(|u| !u.is_empty()))
        .or_else(|| {
            std::fs::read_to_string("/proc/self/status")
                .ok()
                .and_then(|s| {
                    s.lines()
                        .find_map(|l| l.strip_prefix("Uid:"))
                        .and_then(|u| u.split_whitespace().next())
                        .map(|uid| format!("uid {uid}"))
                })
        })
        .unwrap_or_else(|| "unknown".into());
    let actor = format!("cli:{user}");
    match &args.command {
        None => {
            crate::serve::init_logging();
            runtime.block_on(serve(&args.serve))
        }
        Some(HubCommand::Enrol(s)) => {
            let token = runtime.block_on(async {
                let pool = s.database.pool().await?;
                tuohy_hub::identity::enrol(&pool, &s.site, &s.station, &actor)
                    .await
                    .map_err(failure)
            })?;
            writeln!(out, "{token}")?;
            Ok(())
        }
        Some(HubCommand::Rotate(s)) => {
            let token = runtime.block_on(async {
                let pool = s.database.pool().await?;
                tuohy_hub::identity::rotate(&pool, &s.site, &s.station, &actor)
                    .await
                    .map_err(failure)
            })?;
            writeln!(out, "{token}")?;
            Ok(())
        }
        Some(HubCommand::Site(s)) => runtime.block_on(async {
            let retention = match (s.retention_days, s.keep_forever) {
                (Some(d), _) => Some(Some(d)),
                (None, true) => Some(None),
                (None, false) => None,
            };
            if retention.is_none() && s.pseudonymous.is_none() {
                return Err(UsageError(
                    "nothing to set: --retention-days N, --keep-forever or --pseudonymous BOOL"
                        .into(),
                )
                .into());
            }
            let pool = s.database.pool().await?;
            tuohy_hub::retention::set_site(&pool, &s.site, retention, s.pseudonymous, &actor)
                .await
                .map_err(failure)?;
            writeln!(out, "site {:?} set", s.site)?;
            Ok(())
        }),
        Some(HubCommand::Erase(e)) => runtime.block_on(async {
            let hub = open_hub(&e.database, &e.store).await?;
            let d = tuohy_hub::retention::erase_trainee(&hub, &e.site, &e.trainee, &actor)
                .await
                .map_err(failure)?;
            writeln!(
                out,
                "erased {:?} of site {:?}: {} attempts, {} recordings",
                e.trainee, e.site, d.attempts, d.recordings
            )?;
            Ok(())
        }),
        Some(HubCommand::Link(l)) => runtime.block_on(async {
            let pool = l.database.pool().await?;
            let linked = tuohy_hub::identity::link_trainees(
                &pool,
                (&l.site, &l.trainee),
                (&l.with_site, &l.with_trainee),
                &actor,
            )
            .await
            .map_err(failure)?;
            match linked.merged {
                None => writeln!(
                    out,
                    "{:?} of site {:?} and {:?} of site {:?} are one trainee already",
                    l.trainee, l.site, l.with_trainee, l.with_site
                )?,
                Some(_) => writeln!(
                    out,
                    "linked {:?} of site {:?} to {:?} of site {:?}: {} attempts moved",
                    l.with_trainee, l.with_site, l.trainee, l.site, linked.attempts
                )?,
            }
            Ok(())
        }),
        Some(HubCommand::Sweep(w)) => runtime.block_on(async {
            let hub = open_hub(&w.database, &w.store).await?;
            let d = tuohy_hub::retention::sweep(&hub, &actor)
                .await
                .map_err(failure)?;
            writeln!(
                out,
                "retention deleted {} attempts and {} recordings",
                d.attempts, d.recordings
            )?;
            Ok(())
        }),
        Some(HubCommand::Instructor(i)) => {
            let mut line = String::new();
            stdin.read_line(&mut line)?;
            let password = line.trim_end_matches(['\n', '\r']);
            if password.chars().count() < tuohy_server::auth::MIN_PASSWORD_CHARS {
                return Err(UsageError(format!(
                    "the password (one line on stdin) must have at least {} characters",
                    tuohy_server::auth::MIN_PASSWORD_CHARS
                ))
                .into());
            }
            let phc = tuohy_server::auth::hash_password(password)?;
            runtime.block_on(async {
                let pool = i.database.pool().await?;
                tuohy_hub::instructors::add(&pool, &i.name, &phc, &actor)
                    .await
                    .map_err(failure)
            })?;
            writeln!(
                out,
                "added instructor {:?}; grant them a site or a cohort with `tuohy hub grant`",
                i.name
            )?;
            Ok(())
        }
        Some(HubCommand::Grant(g)) => runtime.block_on(async {
            let role = if g.role == "admin" {
                tuohy_hub::instructors::Role::Admin
            } else {
                tuohy_hub::instructors::Role::Instructor
            };
            let pool = g.database.pool().await?;
            tuohy_hub::instructors::grant(
                &pool,
                &g.instructor,
                g.site.as_deref(),
                g.cohort.as_deref(),
                role,
                &actor,
            )
            .await
            .map_err(failure)?;
            writeln!(out, "granted {:?} {}", g.instructor, scope(g))?;
            Ok(())
        }),
        Some(HubCommand::Ungrant(g)) => runtime.block_on(async {
            let pool = g.database.pool().await?;
            tuohy_hub::instructors::ungrant(
                &pool,
                &g.instructor,
                g.site.as_deref(),
                g.cohort.as_deref(),
                &actor,
            )
            .await
            .map_err(failure)?;
            writeln!(out, "took {} from {:?}", scope(g), g.instructor)?;
            Ok(())
        }),
        Some(HubCommand::Revoke(s)) => runtime.block_on(async {
            let pool = s.database.pool().await?;
            tuohy_hub::identity::revoke(&pool, &s.site, &s.station, &actor)
                .await
                .map_err(failure)?;
            writeln!(out, "station {:?} of site {:?} revoked", s.station, s.site)?;
            Ok(())
        }),
    }
}

/// A grant's scope in words.
fn scope(g: &GrantArgs) -> String {
    match (&g.site, &g.cohort) {
        (Some(s), Some(c)) => format!("cohort {c:?} at site {s:?}"),
        (Some(s), None) => format!("site {s:?}"),
        (None, Some(c)) => format!("cohort {c:?} at every site"),
        (None, None) => "nothing".to_owned(),
    }
}

/// The hub on `database` and `store`, migrated (for the commands that change what it holds).
async fn open_hub(database: &DatabaseArg, store: &str) -> anyhow::Result<Hub> {
    #[allow(deprecated)]
    let _already = rustls::crypto::ring::default_provider()
        .install_default()
        .is_err();
    Hub::open(&HubConfig {
        database: database.url()?,
        store: store.to_owned(),
    })
    .await
    .map_err(failure)
}

async fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    if args.tls_cert.is_none() && !args.plain {
        return Err(UsageError(
            "the hub serves over TLS: --tls-cert and --tls-key, or --plain behind a reverse proxy on this host".into(),
        )
        .into());
    }
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(c), Some(k)) => Some(
            tuohy_server::remote_tls(c, k)
                .await
                .map_err(|e| UsageError(e.to_string()))?,
        ),
        _ => None,
    };
    // object_store's S3 client talks TLS through rustls with the process's provider (ring).
    #[allow(deprecated)]
    let _already = rustls::crypto::ring::default_provider()
        .install_default()
        .is_err();
    let config = HubConfig {
        database: args.database.url()?,
        store: args.store.clone(),
    };
    let mut hub = Hub::open(&config).await.map_err(failure)?;
    hub.web.clone_from(&args.web);
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| format!("cannot listen on {}", args.listen))?;
    let local = listener.local_addr()?;
    let scheme = if tls.is_some() { "https" } else { "http" };
    tracing::info!(url = %format!("{scheme}://{local}"), store = %config.store, "the hub is up");
    let stop = tokio_util::sync::CancellationToken::new();
    let on_signal = stop.clone();
    tokio::spawn(async move {
        crate::serve::shutdown_signal().await;
        on_signal.cancel();
    });
    let (sweeper, every) = (
        hub.clone(),
        std::time::Duration::from_secs(args.retention_every_s),
    );
    let sweeping = stop.clone();
    tokio::spawn(async move {
        loop {
            if let Err(e) = tuohy_hub::retention::sweep(&sweeper, "hub:retention").await {
                tracing::error!(error = %e, "a pass of retention failed; it runs again later");
            }
            tokio::select! {
                () = tokio::time::sleep(every) => {}
                () = sweeping.cancelled() => return,
            }
        }
    });
    let limits = tuohy_server::listener::Limits::from(&tuohy_hub::connection_limits());
    tuohy_hub::serve(hub, listener, tls, limits, stop)
        .await
        .context("the hub failed")
}
