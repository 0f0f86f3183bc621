//! `tuohy instructor`: adds and lists the instructors who sign in to review remotely. The
//! password comes from stdin (one line), never from the command line, where `ps` and the shell's
//! history would show it.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use clap::{Args, Subcommand};
use tuohy_server::auth::{MIN_PASSWORD_CHARS, hash_password};
use tuohy_server::store::{SessionStore, SqliteStore, StoreError};

use crate::UsageError;

/// `tuohy instructor` and its subcommands.
#[derive(Debug, Args)]
pub struct InstructorArgs {
    #[command(subcommand)]
    command: InstructorCommand,
    /// The data directory (its tuohy.db holds the instructors).
    #[arg(long, value_name = "DIR", default_value = "data", global = true)]
    data: PathBuf,
}

#[derive(Debug, Subcommand)]
enum InstructorCommand {
    /// Add an instructor; the password is read from stdin (one line, at least 10 characters).
    Add {
        /// Their sign-in name.
        name: String,
        /// A cohort they review (repeat for more).
        #[arg(long = "cohort", value_name = "COHORT", required = true)]
        cohorts: Vec<String>,
        /// Read the password from stdin (always so; accepted for scripts that say it).
        #[arg(long)]
        password_stdin: bool,
    },
    /// List the instructors and their cohorts.
    List,
}

/// Runs `tuohy instructor ...`.
pub fn run(
    args: &InstructorArgs,
    stdin: &mut dyn BufRead,
    out: &mut dyn Write,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.data)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", args.data.display()))?;
    let db = args.data.join("tuohy.db");
    let store = SqliteStore::open(&db).map_err(|e| anyhow::anyhow!("{}: {e}", db.display()))?;
    match &args.command {
        InstructorCommand::Add { name, cohorts, .. } => {
            let name = name.trim();
            if name.is_empty() || name.chars().count() > 64 || name.chars().any(char::is_control) {
                return Err(
                    UsageError("the name must be 1 to 64 printable characters".into()).into(),
                );
            }
            let cohorts: Vec<String> = cohorts.iter().map(|c| c.trim().to_owned()).collect();
            if cohorts
                .iter()
                .any(|c| c.is_empty() || c.chars().count() > 64)
            {
                return Err(UsageError("a cohort must be 1 to 64 characters".into()).into());
            }
            let mut line = String::new();
            stdin.read_line(&mut line)?;
            let password = line.trim_end_matches(['\n', '\r']);
            if password.chars().count() < MIN_PASSWORD_CHARS {
                return Err(UsageError(format!(
                    "the password (one line on stdin) must have at least {MIN_PASSWORD_CHARS} characters"
                ))
                .into());
            }
            let phc = hash_password(password)?;
            let added = store
                .add_instructor(name, &phc, &cohorts)
                .map_err(|e| match e {
                    StoreError::Exists(what) => {
                        anyhow::Error::new(UsageError(format!("{what} exists already")))
                    }
                    other => anyhow::Error::new(other),
                })?;
            writeln!(
                out,
                "added instructor {} (id {}) for {}",
                added.name,
                added.id,
                added.cohorts.join(", ")
            )?;
        }
        InstructorCommand::List => {
            for i in store.instructors()? {
                writeln!(out, "{}\t{}", i.name, i.cohorts.join(", "))?;
            }
        }
    }
    Ok(())
}
