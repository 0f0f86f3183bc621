//! `GET /api/exports`: the study export (`docs/exports.md`) of one of the signed-in
//! instructor's cohorts, as a CSV or Parquet download. The table is [`crate::export`]'s, the one
//! `tuohy export --cohort` writes.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use crate::App;
use crate::auth::Auth;
use crate::export::{Date, Format, Query};
use crate::http::ApiError;
use crate::params::Params;
use crate::store::Principal;

/// `/api/exports`' parameters.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ExportParams {
    /// One of the instructor's cohorts
    cohort: String,
    /// Attempts started on this UTC day or later, YYYY-MM-DD
    from: Option<String>,
    /// Attempts started on this UTC day or earlier, YYYY-MM-DD
    to: Option<String>,
    /// csv (default) or parquet
    format: Option<String>,
}

fn bad(message: String) -> ApiError {
    ApiError::new(StatusCode::BAD_REQUEST, message)
}

/// A cohort's attempts, one row each (`docs/exports.md`), as a file to download.
#[utoipa::path(
    get,
    path = "/api/exports",
    params(ExportParams),
    responses(
        (status = 200, description = "The table, with Content-Disposition: attachment", content(
            (String = "text/csv"),
            (Vec<u8> = "application/vnd.apache.parquet"),
        )),
        (status = 400, description = "A bad date, from after to, or a format not csv or parquet", body = crate::http::ErrorBody),
        (status = 401, description = "Nobody signed in", body = crate::http::ErrorBody),
        (status = 403, description = "A trainee, or a cohort not the instructor's", body = crate::http::ErrorBody),
        (status = 422, description = "No cohort given", body = crate::http::ErrorBody),
    )
)]
pub async fn export(
    axum::extract::State(app): axum::extract::State<App>,
    Auth(p): Auth,
    Params(q): Params<ExportParams>,
) -> Result<Response, ApiError> {
    let forbidden = |m: String| ApiError::new(StatusCode::FORBIDDEN, m);
    match &p {
        Principal::Trainee(_) => {
            return Err(forbidden("only instructors export attempts".into()));
        }
        Principal::Instructor(i) if !i.cohorts.contains(&q.cohort) => {
            return Err(forbidden(format!(
                "cohort `{}` is not one of yours",
                q.cohort
            )));
        }
        Principal::Instructor(_) => {}
    }
    let (query, format) = q.parsed()?;
    let name = query.file_name(format);
    let bytes = app
        .on_store(move |store| {
            let table = query.table(store).map_err(ApiError::internal)?;
            table.encode(format).map_err(ApiError::internal)
        })
        .await?;
    download(&name, format, bytes)
}

impl ExportParams {
    /// What the parameters ask for: 400 for a bad date, `from` after `to`, or a format not csv
    /// or parquet.
    pub fn parsed(self) -> Result<(Query, Format), ApiError> {
        let date = |d: Option<String>| d.map(|d| Date::parse(&d)).transpose().map_err(bad);
        let (from, to) = (date(self.from)?, date(self.to)?);
        let format = Format::parse(self.format.as_deref().unwrap_or("csv")).map_err(bad)?;
        let query = Query::new(self.cohort, from, to).map_err(|e| bad(e.to_string()))?;
        Ok((query, format))
    }
}

/// An export's table as a download named `name`, never cached.
pub fn download(name: &str, format: Format, bytes: Vec<u8>) -> Result<Response, ApiError> {
    let disposition = HeaderValue::from_str(&format!("attachment; filename=\"{name}\""))
        .map_err(ApiError::internal)?;
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static(format.content_type()),
            ),
            (header::CONTENT_DISPOSITION, disposition),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        bytes,
    )
        .into_response())
}
