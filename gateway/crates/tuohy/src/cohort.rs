//! `tuohy cohort`: the roster, from the station's shell. An instructor adds cohorts and places
//! trainees in them (`--by` names the instructor, who must review the cohorts involved; the
//! change is logged with their name and the time), as the review pages let them.

use std::io::Write;
use std::path::PathBuf;

use clap::{Args, Subcommand};
use tuohy_server::store::{SessionStore, SqliteStore, StoreError};

use crate::UsageError;

/// `tuohy cohort` and its subcommands.
#[derive(Debug, Args)]
pub struct CohortArgs {
    #[command(subcommand)]
    command: CohortCommand,
    /// The data directory (its tuohy.db holds the roster).
    #[arg(long, value_name = "DIR", default_value = "data", global = true)]
    data: PathBuf,
}

#[derive(Debug, Subcommand)]
enum CohortCommand {
    /// Add a cohort to the roster; the instructor who adds it reviews it.
    Create {
        /// Its name (1 to 64 printable characters).
        name: String,
        /// The instructor adding it.
        #[arg(long, value_name = "INSTRUCTOR")]
        by: String,
    },
    /// List the roster's cohorts and how many trainees each holds.
    List,
    /// Place a trainee in a cohort (logged).
    Place {
        /// The trainee's name.
        trainee: String,
        /// The cohort.
        cohort: String,
        /// The instructor placing them (they review the trainee's cohort and this one).
        #[arg(long, value_name = "INSTRUCTOR")]
        by: String,
    },
    /// Every change of a trainee's cohort, oldest first.
    History {
        /// The trainee's name.
        trainee: String,
    },
}

/// The store's refusal as the sentence a user can act on (exit code 2).
fn usage(e: StoreError) -> anyhow::Error {
    match e {
        StoreError::NotFound(m) | StoreError::Refused(m) | StoreError::Invalid(m) => {
            UsageError(m).into()
        }
        StoreError::Exists(what) => UsageError(format!("{what} exists already")).into(),
        other => other.into(),
    }
}

/// Runs `tuohy cohort ...`.
pub fn run(args: &CohortArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.data)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", args.data.display()))?;
    let db = args.data.join("tuohy.db");
    let store = SqliteStore::open(&db).map_err(|e| anyhow::anyhow!("{}: {e}", db.display()))?;
    let trainee_id = |name: &str| -> anyhow::Result<i64> {
        store
            .all_trainees()?
            .into_iter()
            .find(|t| t.name == name)
            .map(|t| t.id)
            .ok_or_else(|| UsageError(format!("no trainee {name}")).into())
    };
    match &args.command {
        CohortCommand::Create { name, by } => {
            store.create_cohort(name, by).map_err(usage)?;
            writeln!(out, "added the cohort {} (reviewed by {by})", name.trim())?;
        }
        CohortCommand::List => {
            let trainees = store.all_trainees()?;
            for c in store.roster_cohorts()? {
                let n = trainees.iter().filter(|t| t.cohort == c).count();
                writeln!(out, "{c}\t{n}")?;
            }
        }
        CohortCommand::Place {
            trainee,
            cohort,
            by,
        } => match store
            .place_trainee(trainee_id(trainee)?, cohort, by)
            .map_err(usage)?
        {
            Some(c) => writeln!(
                out,
                "placed {trainee} in {} (was {}), by {}",
                c.to, c.from, c.by
            )?,
            None => writeln!(out, "{trainee} is in {} already", cohort.trim())?,
        },
        CohortCommand::History { trainee } => {
            for c in store.cohort_changes(trainee_id(trainee)?)? {
                let at = tuohy_server::export::iso8601((c.at_s * 1e6).round() as i64);
                writeln!(out, "{at}\t{}\t{}\t{}", c.from, c.to, c.by)?;
            }
        }
    }
    Ok(())
}
