//! The study export (`docs/exports.md`): one row per attempt of a cohort, tidy (one column per
//! variable, stable snake_case names, typed, null where a value is absent), as CSV or Parquet.
//! The table is built here only, so that `tuohy export --cohort` and `GET /api/exports` give the
//! same one.
//!
//! The columns are three lists read in order: the session's ([`SESSION_COLUMNS`]: who, what,
//! when, with which patient and options, the score), the trainer's metrics ([`METRIC_COLUMNS`],
//! checked against `Metrics`' serde fields by a test so that a new metric cannot be left out
//! silently), and the instructors' ratings ([`RATING_COLUMNS`]).

use std::sync::Arc;

use arrow_array::builder::TimestampMicrosecondBuilder;
use arrow_array::builder::{BooleanBuilder, Float64Builder, Int64Builder, StringBuilder};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema, TimeUnit};
use serde::Serialize;

use crate::store::{ExportSession, SessionStore, StoreError};

/// A column's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A whole number (Parquet INT64).
    Int,
    /// A number (Parquet DOUBLE).
    Float,
    /// `true` or `false` (Parquet BOOLEAN).
    Bool,
    /// Text (Parquet UTF-8 string).
    Text,
    /// A moment: UTC ISO 8601 in CSV, a UTC timestamp in microseconds in Parquet.
    Time,
}

impl Kind {
    /// Its name in `docs/exports.md`.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Int => "int",
            Kind::Float => "float",
            Kind::Bool => "bool",
            Kind::Text => "string",
            Kind::Time => "timestamp",
        }
    }
}

/// One cell.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Absent.
    Null,
    /// A whole number.
    Int(i64),
    /// A number.
    Float(f64),
    /// A truth value.
    Bool(bool),
    /// Text.
    Text(String),
    /// A moment, microseconds since 1970 UTC.
    Time(i64),
}

impl Value {
    fn text(s: impl Into<String>) -> Self {
        Value::Text(s.into())
    }

    fn opt<T>(v: Option<T>, f: impl FnOnce(T) -> Value) -> Self {
        v.map_or(Value::Null, f)
    }

    /// A moment given in Unix seconds, to the microsecond.
    fn time(s: f64) -> Self {
        Value::Time((s * 1e6).round() as i64)
    }

    /// A serde enum's name (`success`, `L3-L4`).
    fn name(v: &impl Serialize) -> Self {
        match serde_json::to_value(v) {
            Ok(serde_json::Value::String(s)) => Value::Text(s),
            _ => Value::Null,
        }
    }

    /// The kind a value has (`None` for null).
    pub fn kind(&self) -> Option<Kind> {
        match self {
            Value::Null => None,
            Value::Int(_) => Some(Kind::Int),
            Value::Float(_) => Some(Kind::Float),
            Value::Bool(_) => Some(Kind::Bool),
            Value::Text(_) => Some(Kind::Text),
            Value::Time(_) => Some(Kind::Time),
        }
    }
}

/// A column: its name and type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Column {
    /// Its snake_case name.
    pub name: &'static str,
    /// Its type.
    pub kind: Kind,
}

/// The export's table: its columns and one row per attempt, each row's cells in the columns'
/// order.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The columns.
    pub columns: Vec<Column>,
    /// The rows.
    pub rows: Vec<Vec<Value>>,
}

/// A session column: name, type, and its value read from the session.
type SessionColumn = (&'static str, Kind, fn(&ExportSession) -> Value);

/// The options' value `f` reads, null for a session without stored options (an import).
fn option(s: &ExportSession, f: impl FnOnce(&tuohy_protocol::SessionOptions) -> Value) -> Value {
    s.options.as_ref().map_or(Value::Null, f)
}

/// The patient's value `f` reads, null for a session without a stored patient (an import).
fn patient(s: &ExportSession, f: impl FnOnce(&tuohy_protocol::PatientView) -> Value) -> Value {
    s.patient.as_ref().map_or(Value::Null, f)
}

/// The summary's value `f` reads, null for a session the trainer did not summarise.
fn summary(s: &ExportSession, f: impl FnOnce(&tuohy_trainer::Summary) -> Value) -> Value {
    s.summary.as_ref().map_or(Value::Null, f)
}

/// The session's columns, in order: identity, attempt, patient, options, score.
pub const SESSION_COLUMNS: &[SessionColumn] = &[
    ("session_id", Kind::Int, |s| Value::Int(s.id)),
    ("trainee_id", Kind::Int, |s| Value::Int(s.trainee_id)),
    ("trainee_name", Kind::Text, |s| Value::text(&s.trainee_name)),
    ("trainee_alias", Kind::Text, |s| {
        Value::opt(s.trainee_alias.as_ref(), Value::text)
    }),
    ("cohort", Kind::Text, |s| Value::text(&s.cohort)),
    ("mode", Kind::Text, |s| Value::text(&s.mode)),
    ("level", Kind::Text, |s| Value::text(&s.level)),
    ("session_outcome", Kind::Text, |s| {
        Value::text(&s.session_outcome)
    }),
    ("outcome", Kind::Text, |s| {
        Value::opt(s.attempt_outcome.as_ref(), Value::text)
    }),
    ("reference", Kind::Bool, |s| Value::Bool(s.reference)),
    ("started_at", Kind::Time, |s| Value::time(s.started_at_s)),
    ("ended_at", Kind::Time, |s| {
        Value::opt(s.ended_at_s, Value::time)
    }),
    ("session_duration_s", Kind::Float, |s| {
        Value::opt(s.ended_at_s, |e| Value::Float(e - s.started_at_s))
    }),
    ("patient_preset", Kind::Text, |s| {
        patient(s, |p| {
            let preset = tuohy_trainer::PatientPreset::of(
                p.patient.weight_kg,
                p.patient.height_m,
                p.patient.age_years,
            );
            match serde_json::to_value(preset) {
                Ok(v) => Value::opt(v["preset"].as_str(), Value::text),
                Err(_) => Value::Null,
            }
        })
    }),
    ("weight_kg", Kind::Float, |s| {
        patient(s, |p| Value::Float(p.patient.weight_kg))
    }),
    ("height_m", Kind::Float, |s| {
        patient(s, |p| Value::Float(p.patient.height_m))
    }),
    ("age_years", Kind::Float, |s| {
        patient(s, |p| Value::Float(p.patient.age_years))
    }),
    ("bmi", Kind::Float, |s| patient(s, |p| Value::Float(p.bmi))),
    ("skin_to_epidural_mm", Kind::Float, |s| {
        patient(s, |p| Value::Float(p.dse_mm))
    }),
    ("sex", Kind::Text, |s| {
        option(s, |o| Value::opt(o.sex.as_ref(), Value::name))
    }),
    ("seed", Kind::Int, |s| {
        option(s, |o| Value::opt(o.seed, |v| Value::Int(v.into())))
    }),
    ("gauge", Kind::Text, |s| {
        option(s, |o| Value::text(&o.gauge))
    }),
    ("tip", Kind::Text, |s| option(s, |o| Value::name(&o.tip))),
    ("interspace", Kind::Text, |s| {
        option(s, |o| Value::text(o.interspace.as_str()))
    }),
    ("approach", Kind::Text, |s| {
        option(s, |o| Value::text(o.approach.as_str()))
    }),
    ("false_lor", Kind::Bool, |s| {
        option(s, |o| Value::Bool(o.false_lor))
    }),
    ("blood_probability", Kind::Float, |s| {
        option(s, |o| Value::Float(o.blood_probability))
    }),
    ("spine_flexion", Kind::Float, |s| {
        option(s, |o| Value::Float(o.spine_flexion))
    }),
    ("aid_depth", Kind::Bool, |s| {
        option(s, |o| Value::Bool(o.aids.depth))
    }),
    ("aid_layers_visible", Kind::Bool, |s| {
        option(s, |o| Value::Bool(o.aids.layers_visible))
    }),
    ("aid_angles", Kind::Bool, |s| {
        option(s, |o| Value::Bool(o.aids.angles))
    }),
    ("aid_force_readout", Kind::Bool, |s| {
        option(s, |o| Value::Bool(o.aids.force_readout))
    }),
    ("points", Kind::Int, |s| {
        summary(s, |m| Value::Int(m.points.into()))
    }),
    ("multiplier", Kind::Float, |s| {
        summary(s, |m| Value::Float(m.multiplier))
    }),
    ("score", Kind::Int, |s| Value::opt(s.score, Value::Int)),
    ("challenges_completed", Kind::Int, |s| {
        summary(s, |m| Value::Int(m.completed.len() as i64))
    }),
    ("challenges_failed", Kind::Int, |s| {
        summary(s, |m| Value::Int(m.failed.len() as i64))
    }),
    ("challenges_missed", Kind::Int, |s| {
        summary(s, |m| Value::Int(m.missed.len() as i64))
    }),
    ("blood_in_catheter", Kind::Bool, |s| {
        summary(s, |m| Value::Bool(m.blood_in_catheter))
    }),
    ("dropped_samples", Kind::Int, |s| {
        Value::opt(s.dropped_samples, Value::Int)
    }),
    ("recording", Kind::Text, |s| Value::text(&s.recording)),
];

/// The trainer's metrics' columns (`tuohy_trainer::Metrics`), each with the JSON pointer of its
/// value in the metrics' serde form: nested arrays of numbers are flattened (`entry_mm` to
/// `entry_mm_x`, `_y`, `_z`); the list of pressure checks, of any length, is one column of JSON
/// text. The test `every_metric_is_a_column` (tests/export.rs) fails when a field of `Metrics`
/// is missing here.
pub const METRIC_COLUMNS: &[(&str, Kind, &str)] = &[
    ("time_to_epidural_s", Kind::Float, "/time_to_epidural_s"),
    ("pressure_checks", Kind::Int, "/pressure_checks"),
    ("probing", Kind::Text, "/probing"),
    ("overshoot_mm", Kind::Float, "/overshoot_mm"),
    ("bone_contacts", Kind::Int, "/bone_contacts"),
    ("redirections", Kind::Int, "/redirections"),
    ("reinsertions", Kind::Int, "/reinsertions"),
    ("dural_puncture", Kind::Bool, "/dural_puncture"),
    ("entry_mm_x", Kind::Float, "/entry_mm/0"),
    ("entry_mm_y", Kind::Float, "/entry_mm/1"),
    ("entry_mm_z", Kind::Float, "/entry_mm/2"),
    (
        "entry_from_midline_mm",
        Kind::Float,
        "/entry_from_midline_mm",
    ),
    (
        "entry_from_interspace_mm",
        Kind::Float,
        "/entry_from_interspace_mm",
    ),
    ("vertical_deg", Kind::Float, "/vertical_deg"),
    ("horizontal_deg", Kind::Float, "/horizontal_deg"),
    (
        "vertical_deviation_deg",
        Kind::Float,
        "/vertical_deviation_deg",
    ),
    (
        "horizontal_deviation_deg",
        Kind::Float,
        "/horizontal_deviation_deg",
    ),
    ("peak_force_n", Kind::Float, "/peak_force_n"),
    ("duration_s", Kind::Float, "/duration_s"),
    ("checks_json", Kind::Text, "/checks"),
];

// ---- Instructors' ratings --------------------------------------------------------------------
// After every other column, so that the earlier ones keep their places. The first two ratings by
// time have columns of their own (the two raters whose agreement docs/review.md reports); every
// rating, with its whole checklist, is in `ratings_json`.

/// The `n`th rating (0-based) of the session, first saved first.
fn rating(
    s: &ExportSession,
    n: usize,
    f: impl FnOnce(&tuohy_protocol::api::Rating) -> Value,
) -> Value {
    s.ratings.get(n).map_or(Value::Null, f)
}

fn steps_done(r: &tuohy_protocol::api::Rating) -> Value {
    Value::Int(r.checklist.iter().filter(|m| m.done).count() as i64)
}

/// A rating's comment; null when it has none (a CSV cannot tell an empty text from a missing one).
fn comment(r: &tuohy_protocol::api::Rating) -> Value {
    Value::opt(
        Some(r.comment.as_str()).filter(|c| !c.is_empty()),
        Value::text,
    )
}

/// The instructors' ratings' columns.
pub const RATING_COLUMNS: &[SessionColumn] = &[
    ("ratings", Kind::Int, |s| Value::Int(s.ratings.len() as i64)),
    ("rating_global_mean", Kind::Float, |s| {
        if s.ratings.is_empty() {
            Value::Null
        } else {
            let sum: f64 = s.ratings.iter().map(|r| f64::from(r.global)).sum();
            Value::Float(sum / s.ratings.len() as f64)
        }
    }),
    ("rating_1_instructor", Kind::Text, |s| {
        rating(s, 0, |r| Value::text(&r.instructor))
    }),
    ("rating_1_global", Kind::Int, |s| {
        rating(s, 0, |r| Value::Int(i64::from(r.global)))
    }),
    ("rating_1_steps_done", Kind::Int, |s| {
        rating(s, 0, steps_done)
    }),
    ("rating_1_comment", Kind::Text, |s| rating(s, 0, comment)),
    ("rating_2_instructor", Kind::Text, |s| {
        rating(s, 1, |r| Value::text(&r.instructor))
    }),
    ("rating_2_global", Kind::Int, |s| {
        rating(s, 1, |r| Value::Int(i64::from(r.global)))
    }),
    ("rating_2_steps_done", Kind::Int, |s| {
        rating(s, 1, steps_done)
    }),
    ("rating_2_comment", Kind::Text, |s| rating(s, 1, comment)),
    ("ratings_json", Kind::Text, |s| {
        if s.ratings.is_empty() {
            Value::Null
        } else {
            Value::Text(serde_json::to_string(&s.ratings).unwrap_or_default())
        }
    }),
];

// -----------------------------------------------------------------------------------------------

/// A metric's cell: the JSON value at `pointer` as `kind`, null where absent.
fn metric(json: &serde_json::Value, kind: Kind, pointer: &str) -> Value {
    let Some(v) = json.pointer(pointer).filter(|v| !v.is_null()) else {
        return Value::Null;
    };
    let cell = match kind {
        Kind::Int => v.as_i64().map(Value::Int),
        Kind::Float => v.as_f64().map(Value::Float),
        Kind::Bool => v.as_bool().map(Value::Bool),
        Kind::Text => Some(match v.as_str() {
            Some(s) => Value::text(s),
            None => Value::Text(v.to_string()),
        }),
        Kind::Time => None,
    };
    cell.unwrap_or(Value::Null)
}

/// Every column, in order.
pub fn columns() -> Vec<Column> {
    let session = SESSION_COLUMNS.iter().map(|(name, kind, _)| (name, kind));
    let metrics = METRIC_COLUMNS.iter().map(|(name, kind, _)| (name, kind));
    let ratings = RATING_COLUMNS.iter().map(|(name, kind, _)| (name, kind));
    session
        .chain(metrics)
        .chain(ratings)
        .map(|(name, kind)| Column { name, kind: *kind })
        .collect()
}

/// The table of these sessions, one row each, in their order.
pub fn table(sessions: &[ExportSession]) -> Table {
    let rows = sessions
        .iter()
        .map(|s| {
            let metrics = s
                .summary
                .as_ref()
                .and_then(|m| serde_json::to_value(&m.metrics).ok())
                .unwrap_or(serde_json::Value::Null);
            let session = SESSION_COLUMNS.iter().map(|(_, _, f)| f(s));
            let metrics = METRIC_COLUMNS
                .iter()
                .map(|(_, kind, pointer)| metric(&metrics, *kind, pointer));
            let ratings = RATING_COLUMNS.iter().map(|(_, _, f)| f(s));
            session.chain(metrics).chain(ratings).collect()
        })
        .collect();
    Table {
        columns: columns(),
        rows,
    }
}

/// What to export: a cohort's attempts that started within the dates, if given.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    /// The cohort.
    pub cohort: String,
    /// The first day, inclusive (UTC).
    pub from: Option<Date>,
    /// The last day, inclusive (UTC).
    pub to: Option<Date>,
}

/// A query whose first day is after its last.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("from {from} is after to {to}")]
pub struct DatesReversed {
    /// The first day asked.
    pub from: Date,
    /// The last day asked.
    pub to: Date,
}

impl Query {
    /// A query; refused when `from` is after `to`.
    pub fn new(
        cohort: String,
        from: Option<Date>,
        to: Option<Date>,
    ) -> Result<Self, DatesReversed> {
        if let (Some(from), Some(to)) = (from, to)
            && from > to
        {
            return Err(DatesReversed { from, to });
        }
        Ok(Self { cohort, from, to })
    }

    /// The table of its attempts, read from the store.
    pub fn table(&self, store: &dyn SessionStore) -> Result<Table, StoreError> {
        let (from_s, to_s) = self.bounds_s();
        Ok(table(&store.export_sessions(&self.cohort, from_s, to_s)?))
    }

    /// The starts it takes, Unix seconds: from the first day's 00:00 UTC, inclusive, to the day
    /// after the last, exclusive; either open.
    pub fn bounds_s(&self) -> (Option<f64>, Option<f64>) {
        (
            self.from.map(|d| d.start_s() as f64),
            self.to.map(|d| d.start_s() as f64 + 86_400.0),
        )
    }

    /// The file name a download gets: `tuohy-COHORT[-FROM][-TO].EXT`, the cohort's characters
    /// other than letters, digits, `-` and `_` replaced by `_`.
    pub fn file_name(&self, format: Format) -> String {
        let cohort: String = self
            .cohort
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let mut name = format!("tuohy-{cohort}");
        for d in [self.from, self.to].into_iter().flatten() {
            name.push_str(&format!("-{d}"));
        }
        format!("{name}.{}", format.extension())
    }
}

/// A calendar day (UTC), as days since 1970-01-01.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Date(i64);

impl Date {
    /// `YYYY-MM-DD`; refused with a sentence otherwise (or for a day the month does not have).
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}` is not a date YYYY-MM-DD");
        let parts: Vec<&str> = s.split('-').collect();
        let [y, m, d] = parts.as_slice() else {
            return Err(bad());
        };
        if y.len() != 4 || m.len() != 2 || d.len() != 2 {
            return Err(bad());
        }
        let num = |p: &str| {
            p.bytes()
                .all(|b| b.is_ascii_digit())
                .then(|| p.parse::<i64>().ok())
                .flatten()
        };
        let (Some(y), Some(m), Some(d)) = (num(y), num(m), num(d)) else {
            return Err(bad());
        };
        let leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
        let month_days = [
            31,
            if leap { 29 } else { 28 },
            31,
            30,
            31,
            30,
            31,
            31,
            30,
            31,
            30,
            31,
        ];
        if !(1..=12).contains(&m) || d < 1 || d > month_days[(m - 1) as usize] {
            return Err(format!("`{s}` is not a day of the calendar"));
        }
        Ok(Date(days_from_civil(y, m, d)))
    }

    /// Its midnight, Unix seconds.
    pub fn start_s(self) -> i64 {
        self.0 * 86_400
    }
}

impl std::fmt::Display for Date {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (y, m, d) = civil_from_days(self.0);
        write!(f, "{y:04}-{m:02}-{d:02}")
    }
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's `days_from_civil`).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date of a day since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// A moment as UTC ISO 8601 to the microsecond: `2026-12-07T09:30:00.250000Z`.
pub fn iso8601(micros: i64) -> String {
    let secs = micros.div_euclid(1_000_000);
    let us = micros.rem_euclid(1_000_000);
    let (days, s) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    format!(
        "{}T{:02}:{:02}:{:02}.{us:06}Z",
        Date(days),
        s / 3600,
        s / 60 % 60,
        s % 60
    )
}

/// The file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Comma-separated, RFC 4180, a header row.
    Csv,
    /// Apache Parquet, zstd-compressed.
    Parquet,
}

impl Format {
    /// `csv` or `parquet`; refused with a sentence otherwise.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "csv" => Ok(Format::Csv),
            "parquet" => Ok(Format::Parquet),
            _ => Err(format!("format `{s}` is not csv or parquet")),
        }
    }

    /// Its file name's extension.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Parquet => "parquet",
        }
    }

    /// Its media type.
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Csv => "text/csv; charset=utf-8",
            Format::Parquet => "application/vnd.apache.parquet",
        }
    }
}

impl Table {
    /// The table in `format`.
    pub fn encode(&self, format: Format) -> Result<Vec<u8>, parquet::errors::ParquetError> {
        match format {
            Format::Csv => Ok(self.csv().into_bytes()),
            Format::Parquet => self.parquet(),
        }
    }

    /// The table as CSV (RFC 4180): a header row of the column names, then the rows; a null is
    /// an empty field, text is quoted when it holds a comma, a quote or a line break, a number
    /// is written as Rust writes it (the shortest form that reads back as the same `f64`), a
    /// moment as UTC ISO 8601.
    pub fn csv(&self) -> String {
        fn field(out: &mut String, s: &str) {
            if s.contains([',', '"', '\n', '\r']) {
                out.push('"');
                out.push_str(&s.replace('"', "\"\""));
                out.push('"');
            } else {
                out.push_str(s);
            }
        }
        let mut out = String::new();
        let names: Vec<&str> = self.columns.iter().map(|c| c.name).collect();
        out.push_str(&names.join(","));
        out.push_str("\r\n");
        for row in &self.rows {
            for (i, v) in row.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                match v {
                    Value::Null => {}
                    Value::Int(n) => out.push_str(&n.to_string()),
                    Value::Float(x) if x.is_finite() => out.push_str(&x.to_string()),
                    Value::Float(_) => {}
                    Value::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
                    Value::Text(s) => field(&mut out, s),
                    Value::Time(us) => out.push_str(&iso8601(*us)),
                }
            }
            out.push_str("\r\n");
        }
        out
    }

    /// The table's Arrow schema: every column nullable, moments as UTC microseconds.
    pub fn schema(&self) -> Schema {
        Schema::new(
            self.columns
                .iter()
                .map(|c| {
                    let t = match c.kind {
                        Kind::Int => DataType::Int64,
                        Kind::Float => DataType::Float64,
                        Kind::Bool => DataType::Boolean,
                        Kind::Text => DataType::Utf8,
                        Kind::Time => {
                            DataType::Timestamp(TimeUnit::Microsecond, Some("UTC".into()))
                        }
                    };
                    Field::new(c.name, t, true)
                })
                .collect::<Vec<_>>(),
        )
    }

    /// The table as one Parquet file (one row group, zstd at its default level).
    pub fn parquet(&self) -> Result<Vec<u8>, parquet::errors::ParquetError> {
        let schema = Arc::new(self.schema());
        let arrays: Vec<ArrayRef> = self
            .columns
            .iter()
            .enumerate()
            .map(|(i, c)| self.array(i, c.kind))
            .collect();
        let batch = RecordBatch::try_new(Arc::clone(&schema), arrays)?;
        let props = parquet::file::properties::WriterProperties::builder()
            .set_compression(parquet::basic::Compression::ZSTD(Default::default()))
            .build();
        let mut out = Vec::new();
        let mut writer = parquet::arrow::ArrowWriter::try_new(&mut out, schema, Some(props))?;
        writer.write(&batch)?;
        writer.close()?;
        Ok(out)
    }

    /// Column `i`'s cells as an Arrow array of `kind` (a cell of another kind, which
    /// [`table`] never makes, is null).
    fn array(&self, i: usize, kind: Kind) -> ArrayRef {
        let cells = self.rows.iter().map(|r| &r[i]);
        match kind {
            Kind::Int => {
                let mut b = Int64Builder::new();
                cells.for_each(|v| {
                    b.append_option(if let Value::Int(n) = v {
                        Some(*n)
                    } else {
                        None
                    })
                });
                Arc::new(b.finish())
            }
            Kind::Float => {
                let mut b = Float64Builder::new();
                cells.for_each(|v| {
                    b.append_option(if let Value::Float(x) = v {
                        Some(*x)
                    } else {
                        None
                    })
                });
                Arc::new(b.finish())
            }
            Kind::Bool => {
                let mut b = BooleanBuilder::new();
                cells.for_each(|v| {
                    b.append_option(if let Value::Bool(x) = v {
                        Some(*x)
                    } else {
                        None
                    })
                });
                Arc::new(b.finish())
            }
            Kind::Text => {
                let mut b = StringBuilder::new();
                cells.for_each(|v| {
                    b.append_option(if let Value::Text(s) = v {
                        Some(s)
                    } else {
                        None
                    })
                });
                Arc::new(b.finish())
            }
            Kind::Time => {
                let mut b = TimestampMicrosecondBuilder::new().with_timezone("UTC");
                cells.for_each(|v| {
                    b.append_option(if let Value::Time(t) = v {
                        Some(*t)
                    } else {
                        None
                    })
                });
                Arc::new(b.finish())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn column_names_are_unique_snake_case_and_documented() {
        let cols = columns();
        let mut names: Vec<&str> = cols.iter().map(|c| c.name).collect();
        let docs = include_str!("../../../../docs/exports.md");
        for c in &cols {
            assert!(
                c.name
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_'),
                "{}",
                c.name
            );
            let line = format!("| `{}` | {} |", c.name, c.kind.name());
            assert!(
                docs.contains(&line),
                "docs/exports.md lacks the row `{line}`"
            );
        }
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), cols.len(), "a column name is used twice");
    }

    #[test]
    fn dates_parse_and_print_as_utc_days() {
        let d = Date::parse("2026-12-07").unwrap();
        assert_eq!(
            d.start_s(),
            1_796_601_600,
            "Monday 7 December 2026, 00:00 UTC"
        );
        assert_eq!(d.to_string(), "2026-12-07");
        assert_eq!(Date::parse("1970-01-01").unwrap().start_s(), 0);
        assert_eq!(Date::parse("2024-02-29").unwrap().to_string(), "2024-02-29");
        for bad in [
            "2026-13-01",
            "2025-02-29",
            "2026-12-7",
            "07/12/2026",
            "2026-12-07x",
            "+026-12-07",
        ] {
            assert!(Date::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(
            iso8601(1_796_601_600_250_000 + 3_723_000_000),
            "2026-12-07T01:02:03.250000Z"
        );
        assert_eq!(iso8601(-1), "1969-12-31T23:59:59.999999Z");
    }

    #[test]
    fn from_after_to_and_bad_formats_are_refused() {
        let (a, b) = (
            Date::parse("2026-12-08").ok(),
            Date::parse("2026-12-07").ok(),
        );
        assert_eq!(
            Query::new("Year 1".into(), a, b).unwrap_err().to_string(),
            "from 2026-12-08 is after to 2026-12-07"
        );
        assert!(Query::new("Year 1".into(), b, a).is_ok());
        assert_eq!(
            Format::parse("xlsx").unwrap_err(),
            "format `xlsx` is not csv or parquet"
        );
        let q = Query::new("Year 1/A".into(), b, None).unwrap();
        assert_eq!(
            q.file_name(Format::Parquet),
            "tuohy-Year_1_A-2026-12-07.parquet"
        );
    }

    #[test]
    fn csv_quotes_text_and_leaves_nulls_empty() {
        let t = Table {
            columns: vec![
                Column {
                    name: "a",
                    kind: Kind::Text,
                },
                Column {
                    name: "b",
                    kind: Kind::Float,
                },
                Column {
                    name: "c",
                    kind: Kind::Bool,
                },
            ],
            rows: vec![
                vec![
                    Value::text("x, \"y\""),
                    Value::Float(0.1),
                    Value::Bool(true),
                ],
                vec![Value::Null, Value::Null, Value::Null],
            ],
        };
        assert_eq!(t.csv(), "a,b,c\r\n\"x, \"\"y\"\"\",0.1,true\r\n,,\r\n");
    }
}
