//! `tuohy doctor`: checks a Touch station's set-up and says what to fix.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use tuohy_haptics::touch::{CheckStatus, doctor};

/// `tuohy doctor` flags.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// OpenHaptics' libHD.so (default: $TUOHY_LIBHD, then the usual install paths).
    #[arg(long, value_name = "PATH")]
    libhd: Option<PathBuf>,
}

/// A check failed: the station is not ready (exit code 1, after every check is printed).
#[derive(Debug, thiserror::Error)]
#[error("{failed} of {total} checks failed; fix them and run `tuohy doctor` again")]
pub struct NotReady {
    failed: usize,
    total: usize,
}

/// Runs every check and prints one line each.
pub fn run(args: &DoctorArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let checks = doctor(args.libhd.as_deref());
    for check in &checks {
        writeln!(out, "{check}")?;
    }
    let failed = checks
        .iter()
        .filter(|c| c.status == CheckStatus::Fail)
        .count();
    if failed > 0 {
        return Err(NotReady {
            failed,
            total: checks.len(),
        }
        .into());
    }
    writeln!(out, "the station is ready")?;
    Ok(())
}
