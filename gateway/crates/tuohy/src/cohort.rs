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
        StoreError::NotFound(m) | StoreError::Refused(m) => UsageError(m).into(),
        StoreError::Exists(what) => UsageError(format!("{what} exists already")).into(),
        other => other.into(),
    }
}

/// When, as UTC.
fn utc(at_s: f64) -> String {
    let secs = at_s.floor() as i64;
    let days = secs.div_euclid(86_400);
    let rest = secs.rem_euclid(86_400);
    // Days since 1970-01-01 to a civil date (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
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
                writeln!(out, "{}\t{}\t{}\t{}", utc(c.at_s), c.from, c.to, c.by)?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::utc;

    #[test]
    fn times_print_as_utc() {
        assert_eq!(utc(0.0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(1_766_030_400.5), "2025-12-18 04:00:00 UTC");
        assert_eq!(utc(951_782_400.0), "2000-02-29 00:00:00 UTC");
    }
}
