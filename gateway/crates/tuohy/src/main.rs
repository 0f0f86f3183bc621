//! `tuohy`, the epidural trainer's program: a thin shell over the gateway's crates.
//!
//! Every failure ends with one line on stderr (`tuohy: ...`) and a non-zero exit: 2 for a bad
//! command line or bad input, 1 for anything else.

mod assets;
mod cohort;
mod doctor;
mod export;
mod force_curve;
mod hub;
mod instructor;
mod patient;
mod serve;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

/// The epidural nerve block trainer.
#[derive(Debug, Parser)]
#[command(name = "tuohy", version, about)]
struct Cli {
    /// The parameter files' directory (default: $TUOHY_ASSETS, else the repository's assets/).
    #[arg(long, global = true, value_name = "DIR")]
    assets: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print a patient's scale factor, BMI, scaled layers and skin-to-epidural distance as JSON.
    #[command(allow_negative_numbers = true)]
    Patient(PatientArgs),
    /// Simulate a straight midline insertion at constant speed and print force against depth (CSV).
    #[command(allow_negative_numbers = true)]
    ForceCurve(force_curve::ForceCurveArgs),
    /// Export a recorded session: the thesis's CSV logs (per second, per mm) and a JSON summary.
    Export(export::ExportArgs),
    /// Run the trainer: the servo loop, the live WebSocket, the HTTP API and the web app.
    Serve(serve::ServeArgs),
    /// Check a Touch station's set-up (OpenHaptics library, driver, configuration, permissions,
    /// calibration) and say what to fix.
    Doctor(doctor::DoctorArgs),
    /// Add or list the instructors who sign in to review remotely.
    Instructor(instructor::InstructorArgs),
    /// Keep the roster: add cohorts, place trainees in them, list them and their changes.
    Cohort(cohort::CohortArgs),
    /// Run the hub, the review service for many stations (on PostgreSQL and object storage), or
    /// enrol its stations.
    Hub(hub::HubArgs),
}

/// A patient's body measures.
#[derive(Debug, Clone, Copy, Args)]
struct PatientArgs {
    /// Weight, kg (30-250).
    #[arg(long, value_name = "KG")]
    weight_kg: f64,
    /// Height, m (1.2-2.2).
    #[arg(long, value_name = "M")]
    height_m: f64,
    /// Age, years (14-100).
    #[arg(long, value_name = "YEARS")]
    age_years: f64,
}

/// An error that is the user's to fix: exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e)
            if matches!(
                e.kind(),
                clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion
            ) =>
        {
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // clap's message is a paragraph, then usage and tips: keep the paragraph, on one line.
            let text = e.to_string();
            let first: Vec<&str> = text
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect();
            eprintln!("tuohy: {}", first.join(" ").trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // A reader that stops early (`| head`) is not an error.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("tuohy: {e:#}");
            let usage = e
                .chain()
                .any(|c| c.is::<UsageError>() || c.is::<tuohy_model::ParamError>());
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if let Command::Doctor(args) = &cli.command {
        return doctor::run(args, &mut std::io::stdout().lock());
    }
    if let Command::Instructor(args) = &cli.command {
        return instructor::run(
            args,
            &mut std::io::stdin().lock(),
            &mut std::io::stdout().lock(),
        );
    }
    if let Command::Cohort(args) = &cli.command {
        return cohort::run(args, &mut std::io::stdout().lock());
    }
    if let Command::Hub(args) = &cli.command {
        return hub::run(
            args,
            &mut std::io::stdin().lock(),
            &mut std::io::stdout().lock(),
        );
    }
    let params = assets::load(cli.assets.as_deref())?;
    // The server logs to stderr and must not hold stdout's lock while it runs.
    if let Command::Serve(args) = &cli.command {
        return serve::run(params, args);
    }
    let mut out = std::io::stdout().lock();
    match cli.command {
        Command::Doctor(_)
        | Command::Serve(_)
        | Command::Instructor(_)
        | Command::Cohort(_)
        | Command::Hub(_) => {
            unreachable!("handled above")
        }
        Command::Export(args) => export::run(&params, &args, &mut out),
        Command::Patient(p) => patient::run(&params, p, &mut out),
        Command::ForceCurve(args) => force_curve::run(&params, &args, &mut out),
    }
}
