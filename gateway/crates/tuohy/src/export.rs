//! `tuohy export SESSION`: a recorded session as the thesis's two logs (section 5.1.2: one row a
//! second and one row a millimetre of depth, `;`-separated, with a header row) and as a JSON
//! summary, read from the store and the session's MCAP file.
//!
//! `tuohy export --cohort C`: the study export (`docs/exports.md`), a cohort's attempts as one
//! tidy table in CSV or Parquet, the table `tuohy_server::export` builds.

use std::io::{IsTerminal as _, Write};
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use tuohy_model::Params;
use tuohy_server::export::{Date, Format, Query};
use tuohy_server::store::SessionStore as _;

use crate::UsageError;

/// `tuohy export` flags.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The session's id (see /api/sessions); or --cohort for a cohort's attempts.
    #[arg(required_unless_present = "cohort", conflicts_with = "cohort")]
    session: Option<i64>,
    /// Write `session-ID-per-second.csv` and `session-ID-per-mm.csv` into this directory.
    #[arg(long, value_name = "DIR", conflicts_with = "cohort")]
    csv: Option<PathBuf>,
    /// Print the session's summary (the store's row and events) as JSON.
    #[arg(long, conflicts_with = "cohort")]
    json: bool,
    /// Export every attempt of this cohort as one table, a row per attempt (docs/exports.md).
    #[arg(long, value_name = "COHORT")]
    cohort: Option<String>,
    /// With --cohort: attempts started on this UTC day or later.
    #[arg(long, value_name = "YYYY-MM-DD", requires = "cohort", value_parser = Date::parse)]
    from: Option<Date>,
    /// With --cohort: attempts started on this UTC day or earlier.
    #[arg(long, value_name = "YYYY-MM-DD", requires = "cohort", value_parser = Date::parse)]
    to: Option<Date>,
    /// With --cohort: csv (the default) or parquet.
    #[arg(long, requires = "cohort", value_parser = Format::parse)]
    format: Option<Format>,
    /// With --cohort: write the table to this file (default: stdout, for CSV only).
    #[arg(long, value_name = "FILE", requires = "cohort")]
    out: Option<PathBuf>,
    /// The data directory (default: the configuration's, `data`).
    #[arg(long, value_name = "DIR", default_value = "data")]
    data: PathBuf,
}

/// What the logs show of a recorded sample.
struct Recorded {
    /// The message's log time, s.
    t_s: f64,
    depth_mm: f64,
    tip_mm: [f64; 3],
    direction: [f64; 3],
    model_force_n: [f64; 3],
    layer: Option<String>,
    pressure_kpa: Option<f64>,
    vertical_deg: f64,
    horizontal_deg: f64,
}

impl Recorded {
    fn of(t_ns: u64, s: tuohy_server::recording::RecordedSample) -> Self {
        let direction = s.direction();
        let angles = tuohy_model::NeedleAngles::of(&direction.into());
        Self {
            t_s: t_ns as f64 * 1e-9,
            depth_mm: s.depth_mm,
            tip_mm: s.tip_mm,
            direction,
            model_force_n: s.model_force_n,
            layer: s.layer,
            pressure_kpa: s.pressure_kpa,
            vertical_deg: angles.vertical_deg,
            horizontal_deg: angles.horizontal_deg,
        }
    }
}

const HEADER: &str = "time_s;depth_mm;force_x_n;force_y_n;force_z_n;position_x_mm;position_y_mm;position_z_mm;direction_x;direction_y;direction_z;torque_x_nm;torque_y_nm;torque_z_nm;layer;stiffness;damping;static_friction;dynamic_friction;pop_through;punctured_static_friction;punctured_dynamic_friction;tissue_pressure_kpa;gauge_pressure_kpa;vertical_deg;horizontal_deg";

fn row(params: &Params, t0: f64, s: &Recorded) -> String {
    let layer = s.layer.as_deref().unwrap_or("");
    let props = params
        .properties
        .iter()
        .find(|p| p.name == layer)
        .map(|p| p.properties);
    let pressure = params
        .pressures
        .iter()
        .find(|p| p.name == layer)
        .map_or(0.0, |p| p.mean_kpa);
    let p = |f: fn(&tuohy_model::params::Properties) -> f64| props.as_ref().map_or(0.0, f);
    format!(
        "{:.3};{:.3};{:.4};{:.4};{:.4};{:.3};{:.3};{:.3};{:.5};{:.5};{:.5};0;0;0;{layer};{};{};{};{};{};{};{};{pressure};{};{:.2};{:.2}",
        s.t_s - t0,
        s.depth_mm,
        s.model_force_n[0],
        s.model_force_n[1],
        s.model_force_n[2],
        s.tip_mm[0],
        s.tip_mm[1],
        s.tip_mm[2],
        s.direction[0],
        s.direction[1],
        s.direction[2],
        p(|x| x.stiffness),
        p(|x| x.damping),
        p(|x| x.static_friction),
        p(|x| x.dynamic_friction),
        p(|x| x.pop_through),
        p(|x| x.punctured_static_friction),
        p(|x| x.punctured_dynamic_friction),
        s.pressure_kpa.map_or(String::new(), |v| format!("{v:.2}")),
        s.vertical_deg,
        s.horizontal_deg,
    )
}

/// The store in the data directory; a usage error if there is none.
fn open_store(data: &Path) -> anyhow::Result<(PathBuf, tuohy_server::store::SqliteStore)> {
    let db = data.join("tuohy.db");
    if !db.is_file() {
        return Err(UsageError(format!(
            "no session store at {} (pass --data DIR)",
            db.display()
        ))
        .into());
    }
    let store = tuohy_server::store::SqliteStore::open(&db)?;
    Ok((db, store))
}

/// Writes a cohort's table to --out or stdout; notes go to stderr.
fn run_cohort(a: &ExportArgs, cohort: &str, out: &mut impl Write) -> anyhow::Result<()> {
    let format = a.format.unwrap_or(Format::Csv);
    if format == Format::Parquet && a.out.is_none() && std::io::stdout().is_terminal() {
        return Err(UsageError(
            "a Parquet file is binary: pass --out FILE, or redirect stdout to a file".into(),
        )
        .into());
    }
    let query = Query::new(cohort.to_owned(), a.from, a.to)
        .map_err(|e| UsageError(format!("--from {} is after --to {}", e.from, e.to)))?;
    let (db, store) = open_store(&a.data)?;
    let table = query.table(&store)?;
    if table.rows.is_empty() {
        let dates = match (a.from, a.to) {
            (None, None) => String::new(),
            (f, t) => format!(
                " from {} to {}",
                f.map_or("the start".into(), |d| d.to_string()),
                t.map_or("now".into(), |d| d.to_string())
            ),
        };
        eprintln!(
            "tuohy: note: cohort `{cohort}` has no ended or interrupted attempts{dates} in {} \
             (the table has its header only)",
            db.display()
        );
    }
    let bytes = table.encode(format)?;
    match &a.out {
        Some(path) => {
            std::fs::write(path, &bytes)
                .with_context(|| format!("cannot write {}", path.display()))?;
            writeln!(out, "wrote {} ({} rows)", path.display(), table.rows.len())?;
        }
        None => out.write_all(&bytes)?,
    }
    Ok(())
}

/// Writes the logs and/or the summary, or a cohort's table.
pub fn run(params: &Params, a: &ExportArgs, out: &mut impl Write) -> anyhow::Result<()> {
    if let Some(cohort) = &a.cohort {
        return run_cohort(a, cohort, out);
    }
    let Some(session) = a.session else {
        return Err(UsageError("say what to export: SESSION or --cohort COHORT".into()).into());
    };
    if a.csv.is_none() && !a.json {
        return Err(UsageError("say what to export: --csv DIR and/or --json".into()).into());
    }
    let (db, store) = open_store(&a.data)?;
    let detail = store
        .session(session)?
        .ok_or_else(|| UsageError(format!("no session {session} in {}", db.display())))?;
    if a.json {
        serde_json::to_writer_pretty(&mut *out, &detail)?;
        writeln!(out)?;
    }
    let Some(dir) = &a.csv else { return Ok(()) };
    let file = a.data.join("recordings").join(&detail.session.recording);
    if !file.is_file() {
        anyhow::bail!(
            "session {}'s recording {} is missing",
            session,
            file.display()
        );
    }
    let rec = tuohy_server::recording::read(&file).map_err(|e| UsageError(e.to_string()))?;
    // The parameters the session ran with, as its recording carries them.
    let recorded;
    let params = if rec.setup.parameter_files.is_empty() {
        params
    } else {
        recorded = Params::from_files(&rec.setup.parameter_files).map_err(|e| {
            UsageError(format!(
                "{}: its parameter files do not parse: {e}",
                file.display()
            ))
        })?;
        &recorded
    };
    let mut samples = Vec::with_capacity(rec.samples.len());
    for (i, data) in rec.samples.iter().enumerate() {
        let s = serde_json::from_slice(&data.json).map_err(|e| {
            UsageError(format!(
                "{}: sample {i} does not decode: {e}",
                file.display()
            ))
        })?;
        samples.push(Recorded::of(data.t_ns, s));
    }
    if !rec.finished {
        writeln!(
            out,
            "note: {} was not finished (a crashed session); exported the {} samples it holds",
            file.display(),
            samples.len()
        )?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let t0 = samples.first().map_or(0.0, |s| s.t_s);
    let mut per_second = vec![HEADER.to_owned()];
    let mut per_mm = vec![HEADER.to_owned()];
    let (mut next_s, mut next_mm) = (0.0, 0.0);
    for s in &samples {
        if s.t_s - t0 >= next_s {
            per_second.push(row(params, t0, s));
            next_s += 1.0;
        }
        if s.depth_mm >= next_mm {
            per_mm.push(row(params, t0, s));
            next_mm = s.depth_mm.floor() + 1.0;
        }
    }
    for (name, rows) in [("per-second", &per_second), ("per-mm", &per_mm)] {
        let path = dir.join(format!("session-{}-{name}.csv", session));
        std::fs::write(&path, rows.join("\n") + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        writeln!(out, "wrote {} ({} rows)", path.display(), rows.len() - 1)?;
    }
    Ok(())
}
