//! `tuohy doctor`: checks a Touch station's set-up and says what to fix.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use tuohy_haptics::touch::{CheckStatus, doctor};
use tuohy_server::Config;
use tuohy_server::config::SyringeChoice;

use crate::UsageError;

/// `tuohy doctor` flags.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// OpenHaptics' libHD.so (default: $TUOHY_LIBHD, then the usual install paths).
    #[arg(long, value_name = "PATH")]
    libhd: Option<PathBuf>,
    /// The syringe's second Touch to check too: touch:NAME, its name in Touch Setup.
    #[arg(long, value_name = "DEVICE")]
    syringe: Option<String>,
    /// `tuohy serve`'s configuration file: its station.libhd and station.syringe are checked
    /// (the flags above override them).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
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
    let mut config = match &args.config {
        Some(path) => Some(Config::load(path).map_err(|e| UsageError(e.to_string()))?),
        None => None,
    };
    if let (Some(c), Some(s)) = (config.as_mut(), &args.syringe) {
        c.station.syringe = s.clone();
    }
    let syringe = match (&config, &args.syringe) {
        (Some(c), _) => c.syringe().map_err(|e| UsageError(e.to_string()))?,
        (None, Some(s)) => match s.strip_prefix("touch:").filter(|n| !n.trim().is_empty()) {
            Some(name) => Some(SyringeChoice::Touch(name.to_owned())),
            None => {
                return Err(UsageError(format!(
                    "--syringe: `{s}` is not touch:NAME (the second Touch's name in Touch Setup)"
                ))
                .into());
            }
        },
        (None, None) => None,
    };
    let libhd = args.libhd.clone().or_else(|| {
        config
            .as_ref()
            .map(|c| PathBuf::from(&c.station.libhd))
            .filter(|p| !p.as_os_str().is_empty())
    });
    let syringe = syringe.map(|SyringeChoice::Touch(name)| name);
    let checks = doctor(libhd.as_deref(), syringe.as_deref());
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
