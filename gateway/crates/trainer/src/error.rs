//! The trainer's one error type: what stops a trainer from being built. Running never fails.

use tuohy_model::patient::PatientError;

use crate::catalogue::CatalogueError;

/// A trainer that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainerError {
    /// The challenges file is invalid, or names something the patient does not have.
    #[error(transparent)]
    Catalogue(#[from] CatalogueError),
    /// The patient's stack lacks a layer the anatomy is built from.
    #[error("the patient's stack has no layer `{0}`, which the anatomy needs")]
    MissingLayer(String),
    /// A setting is out of its range.
    #[error("{field} {value} must be within {min}..={max}")]
    OutOfRange {
        /// The setting.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The range's lower end.
        min: f64,
        /// The range's upper end.
        max: f64,
    },
    /// The patient preset gave measures outside the model's ranges.
    #[error(transparent)]
    Patient(#[from] PatientError),
}
