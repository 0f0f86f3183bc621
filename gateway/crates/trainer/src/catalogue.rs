//! The challenges file (`assets/trainer/challenges.toml`): challenges, modes and the score
//! multiplier, parsed and validated from text.
//!
//! Never touches the file system: the program reads the file and hands its text here, like the
//! model's parameter files. Every rejection names the file, the field and the problem.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The repository's challenges file, embedded at compile time.
pub const BUILTIN: (&str, &str) = (
    "assets/trainer/challenges.toml",
    include_str!("../../../../assets/trainer/challenges.toml"),
);

/// A challenges file that could not be used: which file, which field, what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {problem}")]
pub struct CatalogueError {
    /// The file's name as the caller gave it.
    pub file: String,
    /// The field's path inside the file, such as `challenges[3].points`, or `line 12`.
    pub field: String,
    /// What is wrong with it, in a sentence.
    pub problem: String,
}

impl CatalogueError {
    pub(crate) fn new(file: &str, field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            file: file.to_owned(),
            field: field.into(),
            problem: problem.into(),
        }
    }
}

/// A step of the procedure (table 15's main steps; the tutorial is its own).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
pub enum ProcedureStep {
    /// Vertebrae, the epidural space and the dura, with everything visible.
    Tutorial,
    /// Find the interspace, clean, anaesthetise the skin.
    LocalAnaesthesia,
    /// The Tuohy needle to the epidural space, with loss-of-resistance checks.
    EpiduralInsertion,
    /// Thread the catheter, remove the needle, fix the catheter.
    Catheter,
}

impl ProcedureStep {
    /// The step's snake_case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Tutorial => "tutorial",
            Self::LocalAnaesthesia => "local_anaesthesia",
            Self::EpiduralInsertion => "epidural_insertion",
            Self::Catheter => "catheter",
        }
    }
}

/// What the trainee practises in one attempt.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The tutorial step alone.
    Tutorial,
    /// The local anaesthesia step alone.
    LocalAnaesthesia,
    /// The epidural needle insertion alone.
    NeedleInsertion,
    /// Local anaesthesia, needle insertion and catheter placement.
    FullProcedure,
}

impl Mode {
    /// Every mode, in the file's order.
    pub const ALL: [Mode; 4] = [
        Mode::Tutorial,
        Mode::LocalAnaesthesia,
        Mode::NeedleInsertion,
        Mode::FullProcedure,
    ];
}

/// How a challenge completes (or fails): a closed set the engine interprets. Each variant's
/// behaviour is documented in [`crate::rules`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Rule {
    /// The needle's tip within `radius_mm` of a vertebra marker.
    TouchMarker {
        /// `L1` to `L5`.
        marker: String,
        /// How close, mm.
        radius_mm: f64,
    },
    /// The Tuohy's tip in `layer` or deeper.
    ReachLayer {
        /// A layer of the stack.
        layer: String,
    },
    /// The Tuohy's tip beyond `layer`.
    PassLayer {
        /// A layer of the stack.
        layer: String,
    },
    /// The plunger of the fitted saline syringe held for `min_hold_ms` with the tip in `layer`.
    PressureCheckInLayer {
        /// A layer of the stack.
        layer: String,
        /// How long, ms.
        min_hold_ms: u64,
    },
    /// The dura punctured.
    DuralPuncture,
    /// A needle's tip met bone.
    BoneContact,
    /// A mark made with the palpation tool within `tolerance_mm` of an interspace.
    MarkInterspace {
        /// Such as `L3-L4`.
        interspace: String,
        /// How close, mm, in the skin's plane.
        tolerance_mm: f64,
    },
    /// The swab over `coverage` of the cells of a disc around the mark.
    SwabArea {
        /// The disc's radius, mm.
        radius_mm: f64,
        /// The fraction of its cells to cover, 0 to 1.
        coverage: f64,
        /// A cell's side, mm.
        cell_mm: f64,
        /// The swab touches the skin when its tip is within this of the surface, mm.
        contact_mm: f64,
    },
    /// The anaesthetic syringe's tip into the skin within `max_from_mark_mm` of the mark.
    InsertSyringe {
        /// How far from the mark it may enter, mm.
        max_from_mark_mm: f64,
    },
    /// The anaesthetic syringe's plunger held `min_hold_ms` with its tip no deeper than a layer.
    Inject {
        /// How long, ms.
        min_hold_ms: u64,
        /// The deepest layer where injecting counts.
        deepest_layer: String,
    },
    /// The catheter threaded `min..max` mm beyond the tip, bevel towards the head.
    CatheterDepth {
        /// Least length beyond the needle's tip, mm.
        min_beyond_tip_mm: f64,
        /// Most length beyond the needle's tip, mm.
        max_beyond_tip_mm: f64,
        /// The bevel within this of cephalad when the catheter leaves the tip, degrees.
        bevel_tolerance_deg: f64,
    },
    /// The needle out of the body, the catheter left in the space.
    RemoveNeedle {
        /// Withdrawing faster than this drags the catheter out with the needle, mm/s.
        max_speed_mm_s: f64,
        /// Least catheter left in the epidural space, mm.
        min_catheter_in_space_mm: f64,
    },
    /// The catheter fixed with `min..max` mm of it in the epidural space.
    FixCatheter {
        /// Least length in the space, mm.
        min_in_space_mm: f64,
        /// Most length in the space, mm.
        max_in_space_mm: f64,
    },
}

impl Rule {
    /// The stack layers the rule names, with the field that names them.
    pub fn layers(&self) -> Vec<(&'static str, &str)> {
        match self {
            Rule::ReachLayer { layer }
            | Rule::PassLayer { layer }
            | Rule::PressureCheckInLayer { layer, .. } => vec![("layer", layer.as_str())],
            Rule::Inject { deepest_layer, .. } => vec![("deepest_layer", deepest_layer.as_str())],
            _ => Vec::new(),
        }
    }

    /// The rule's numbers that must be finite and positive, with their field names.
    fn positives(&self) -> Vec<(&'static str, f64)> {
        match self {
            Rule::TouchMarker { radius_mm, .. } => vec![("radius_mm", *radius_mm)],
            Rule::MarkInterspace { tolerance_mm, .. } => vec![("tolerance_mm", *tolerance_mm)],
            Rule::SwabArea {
                radius_mm,
                coverage,
                cell_mm,
                contact_mm,
            } => vec![
                ("radius_mm", *radius_mm),
                ("coverage", *coverage),
                ("cell_mm", *cell_mm),
                ("contact_mm", *contact_mm),
            ],
            Rule::InsertSyringe { max_from_mark_mm } => {
                vec![("max_from_mark_mm", *max_from_mark_mm)]
            }
            Rule::CatheterDepth {
                min_beyond_tip_mm,
                max_beyond_tip_mm,
                bevel_tolerance_deg,
            } => vec![
                ("min_beyond_tip_mm", *min_beyond_tip_mm),
                ("max_beyond_tip_mm", *max_beyond_tip_mm),
                ("bevel_tolerance_deg", *bevel_tolerance_deg),
            ],
            Rule::RemoveNeedle {
                max_speed_mm_s,
                min_catheter_in_space_mm,
            } => vec![
                ("max_speed_mm_s", *max_speed_mm_s),
                ("min_catheter_in_space_mm", *min_catheter_in_space_mm),
            ],
            Rule::FixCatheter {
                min_in_space_mm,
                max_in_space_mm,
            } => vec![
                ("min_in_space_mm", *min_in_space_mm),
                ("max_in_space_mm", *max_in_space_mm),
            ],
            _ => Vec::new(),
        }
    }

    /// A range whose ends are out of order, as (low field, high field).
    fn disordered(&self) -> Option<(&'static str, &'static str)> {
        match self {
            Rule::CatheterDepth {
                min_beyond_tip_mm,
                max_beyond_tip_mm,
                ..
            } if min_beyond_tip_mm > max_beyond_tip_mm => {
                Some(("min_beyond_tip_mm", "max_beyond_tip_mm"))
            }
            Rule::FixCatheter {
                min_in_space_mm,
                max_in_space_mm,
            } if min_in_space_mm > max_in_space_mm => Some(("min_in_space_mm", "max_in_space_mm")),
            _ => None,
        }
    }
}

/// One challenge of table 15.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
#[serde(deny_unknown_fields)]
pub struct Challenge {
    /// A stable snake_case identifier (stored with sessions).
    pub id: String,
    /// The step it belongs to.
    pub step: ProcedureStep,
    /// Table 15's name.
    pub name: String,
    /// What to do, for the trainee.
    pub description: String,
    /// Table 15's points; negative for a penalty.
    pub points: i32,
    /// How it completes.
    pub rule: Rule,
    /// Whether only the midline approach can complete it: its rule names a ligament the
    /// paramedian path never crosses. On the paramedian approach it is not applicable.
    #[serde(default)]
    pub midline_only: bool,
    /// On the paramedian approach, what to do, where the path meets its layer's place in another
    /// tissue.
    #[serde(default)]
    pub paramedian_description: Option<String>,
}

impl Challenge {
    /// Whether it applies to an attempt on `approach`.
    pub fn applies_to(&self, approach: crate::Approach) -> bool {
        approach == crate::Approach::Midline || !self.midline_only
    }

    /// Whether this is a penalty (it "completes" when the fault happens).
    pub fn is_penalty(&self) -> bool {
        self.points < 0
    }
}

/// A mode's steps and goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
#[serde(deny_unknown_fields)]
pub struct ModeSpec {
    /// Which mode.
    pub id: Mode,
    /// Its steps, in order.
    pub steps: Vec<ProcedureStep>,
    /// The challenge whose completion makes the attempt a success.
    pub goal: String,
}

/// The score multiplier's bonuses (see the data file for the numbers and why).
#[derive(
    Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(deny_unknown_fields)]
pub struct MultiplierSpec {
    /// Added with the depth readout off.
    pub depth_off: f64,
    /// Added with the tissue layers hidden.
    pub layers_hidden: f64,
    /// Added with the angle readout off.
    pub angles_off: f64,
    /// Added with the force readout off.
    pub force_readout_off: f64,
    /// Added with false losses of resistance on.
    pub false_lor_on: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[allow(dead_code)]
    source: String,
    challenges: Vec<Challenge>,
    modes: Vec<ModeSpec>,
    multiplier: MultiplierSpec,
}

/// The parsed, validated challenges file.
#[derive(Debug, Clone, PartialEq)]
pub struct Catalogue {
    /// The file's name, for errors found later (layer names are checked against a stack).
    pub file: String,
    /// Every challenge, in the file's order.
    pub challenges: Vec<Challenge>,
    /// Every mode.
    pub modes: Vec<ModeSpec>,
    /// The score multiplier's bonuses.
    pub multiplier: MultiplierSpec,
}

impl Catalogue {
    /// The repository's own file, embedded at compile time.
    pub fn builtin() -> Self {
        #[allow(clippy::expect_used)]
        Self::parse(BUILTIN.0, BUILTIN.1).expect("the embedded challenges file is valid (tested)")
    }

    /// Parses and validates a challenges file's text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Self, CatalogueError> {
        let parsed: File = parse_toml(file, text)?;
        let c = Self {
            file: file.to_owned(),
            challenges: parsed.challenges,
            modes: parsed.modes,
            multiplier: parsed.multiplier,
        };
        c.validate()?;
        Ok(c)
    }

    /// The challenge with this id.
    pub fn challenge(&self, id: &str) -> Option<&Challenge> {
        self.challenges.iter().find(|c| c.id == id)
    }

    /// A mode's steps and goal.
    pub fn mode(&self, mode: Mode) -> Option<&ModeSpec> {
        self.modes.iter().find(|m| m.id == mode)
    }

    /// The checklist an instructor rates an attempt of `mode` on (`docs/review.md`): the
    /// challenges with positive points of the mode's steps, step by step, each step's in the
    /// file's order. The penalties (a dural puncture, bone) are not items: the checklist asks
    /// what the trainee did of the procedure, and the faults are the attempt's events already.
    /// One place defines it, so the form, the store's checks and the exports agree.
    pub fn checklist(&self, mode: Mode) -> Vec<&Challenge> {
        let Some(spec) = self.mode(mode) else {
            return Vec::new();
        };
        spec.steps
            .iter()
            .flat_map(|step| {
                self.challenges
                    .iter()
                    .filter(move |c| c.step == *step && !c.is_penalty())
            })
            .collect()
    }

    fn validate(&self) -> Result<(), CatalogueError> {
        let err = |field: String, problem: String| CatalogueError::new(&self.file, field, problem);
        for (i, c) in self.challenges.iter().enumerate() {
            let at = |f: &str| format!("challenges[{i}].{f}");
            let snake = !c.id.is_empty()
                && c.id
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_');
            if !snake {
                return Err(err(
                    at("id"),
                    format!("`{}` must be snake_case (a-z, 0-9, _)", c.id),
                ));
            }
            if self.challenges[..i].iter().any(|o| o.id == c.id) {
                return Err(err(at("id"), format!("`{}` is used twice", c.id)));
            }
            if c.name.trim().is_empty() {
                return Err(err(at("name"), "must not be empty".into()));
            }
            if c.points == 0 {
                return Err(err(at("points"), "must not be 0".into()));
            }
            for (field, v) in c.rule.positives() {
                let ok = v.is_finite() && v > 0.0 && (field != "coverage" || v <= 1.0);
                if !ok {
                    let range = if field == "coverage" {
                        "above 0 and at most 1"
                    } else {
                        "a finite number above 0"
                    };
                    return Err(err(
                        at(&format!("rule.{field}")),
                        format!("{v} must be {range}"),
                    ));
                }
            }
            if let Some((lo, hi)) = c.rule.disordered() {
                return Err(err(
                    at(&format!("rule.{lo}")),
                    format!("must not exceed rule.{hi}"),
                ));
            }
        }
        for mode in Mode::ALL {
            if !self.modes.iter().any(|m| m.id == mode) {
                return Err(err("modes".into(), format!("mode `{mode:?}` is missing")));
            }
        }
        for (i, m) in self.modes.iter().enumerate() {
            if self.modes[..i].iter().any(|o| o.id == m.id) {
                return Err(err(format!("modes[{i}].id"), "is listed twice".into()));
            }
            if m.steps.is_empty() {
                return Err(err(format!("modes[{i}].steps"), "must not be empty".into()));
            }
            match self.challenge(&m.goal) {
                None => {
                    return Err(err(
                        format!("modes[{i}].goal"),
                        format!("no challenge has the id `{}`", m.goal),
                    ));
                }
                Some(g) if !m.steps.contains(&g.step) || g.is_penalty() => {
                    return Err(err(
                        format!("modes[{i}].goal"),
                        format!(
                            "`{}` must be a challenge with positive points in one of the mode's steps",
                            m.goal
                        ),
                    ));
                }
                Some(_) => {}
            }
        }
        let m = &self.multiplier;
        for (field, v) in [
            ("depth_off", m.depth_off),
            ("layers_hidden", m.layers_hidden),
            ("angles_off", m.angles_off),
            ("force_readout_off", m.force_readout_off),
            ("false_lor_on", m.false_lor_on),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(err(
                    format!("multiplier.{field}"),
                    format!("{v} must be a finite number at least 0"),
                ));
            }
        }
        Ok(())
    }
}

fn parse_toml<T: DeserializeOwned>(file: &str, text: &str) -> Result<T, CatalogueError> {
    let value: toml::Table = toml::from_str(text).map_err(|e| {
        let at = e
            .span()
            .map(|s| line_of(text, s.start))
            .map_or_else(|| "(syntax)".to_owned(), |l| format!("line {l}"));
        CatalogueError::new(file, at, e.message().trim().to_owned())
    })?;
    serde_path_to_error::deserialize(toml::Value::Table(value)).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." {
            "(top level)".to_owned()
        } else {
            path
        };
        CatalogueError::new(file, field, e.into_inner().message().trim().to_owned())
    })
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())]
        .bytes()
        .filter(|b| *b == b'\n')
        .count()
        + 1
}
