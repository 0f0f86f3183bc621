//! An attempt's summary: outcome, score, challenges done, failed and missed, the aids that were on,
//! and the metrics. Serialisable, for the store (JSON) and the browser.

use serde::{Deserialize, Serialize};

use crate::catalogue::{Mode, ProcedureStep};
use crate::metrics::Metrics;
use crate::settings::{Difficulty, VisualAids};

/// How the attempt ended.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
#[schemars(rename = "AttemptOutcome")]
#[ts(rename = "AttemptOutcome")]
pub enum Outcome {
    /// The mode's goal was reached without a dural puncture.
    Success,
    /// The goal was not reached.
    Failed,
    /// The dura was punctured (a penalty): the score is zero, the metrics are kept.
    DuralPuncture,
}

/// One challenge's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct ChallengeResult {
    /// Its id.
    pub id: String,
    /// Its name.
    pub name: String,
    /// Its step.
    pub step: ProcedureStep,
    /// Its points.
    pub points: i32,
    /// When it completed or failed, s from the attempt's first sample.
    pub t_s: Option<f64>,
    /// Why it failed.
    pub reason: Option<String>,
}

/// One attempt, summed up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct Summary {
    /// The mode.
    pub mode: Mode,
    /// How it ended.
    pub outcome: Outcome,
    /// The points earned, penalties included.
    pub points: i32,
    /// The difficulty's multiplier.
    pub multiplier: f64,
    /// `max(points, 0) * multiplier`, rounded; 0 after a dural puncture.
    pub score: i64,
    /// Challenges completed (penalties that happened included), in the file's order.
    pub completed: Vec<ChallengeResult>,
    /// Challenges failed, with why.
    pub failed: Vec<ChallengeResult>,
    /// Challenges neither completed nor failed (penalties that did not happen are not listed).
    pub missed: Vec<ChallengeResult>,
    /// The mode's challenges the approach cannot complete (their points are made up by the
    /// multiplier), each with the reason.
    #[serde(default)]
    pub not_applicable: Vec<ChallengeResult>,
    /// The aids that were on.
    pub aids: VisualAids,
    /// The whole difficulty.
    pub difficulty: Difficulty,
    /// Whether the catheter met a vein.
    pub blood_in_catheter: bool,
    /// The metrics.
    pub metrics: Metrics,
}

impl Summary {
    /// An attempt at the needle (needle insertion or the full procedure) that reached its goal
    /// without striking bone.
    pub fn is_clean(&self) -> bool {
        matches!(self.mode, Mode::NeedleInsertion | Mode::FullProcedure)
            && self.outcome == Outcome::Success
            && self.metrics.bone_contacts == 0
    }
}
