//! The completion rules: each [`Rule`] kind of the challenges file, resolved against the patient
//! (layer names to indices, markers and interspaces to positions) and judged against the
//! trainer's view of the world after every sample and command. Never allocates while judging,
//! except for a failure's reason.
//!
//! When each kind completes, and when it fails (a failure is final for the attempt; a challenge
//! neither completed nor failed when the attempt ends is missed):
//! - `touch_marker`: any tool's tip within `radius_mm` of the marker. Never fails.
//! - `reach_layer`: the Tuohy's tip in `layer` or deeper. Never fails.
//! - `pass_layer`: the Tuohy's tip deeper than `layer`. Never fails.
//! - `pressure_check_in_layer`: the saline syringe fitted and its plunger held for `min_hold_ms`
//!   without a break, the Tuohy's tip in `layer` throughout. Fails when the tip goes deeper than
//!   `layer` before the check: the technique tests before it advances.
//! - `dural_puncture`: the model's dural puncture, or a needle's tip past the dura. A penalty
//!   when its points are negative.
//! - `bone_contact`: a needle's tip in bone (the model's event or the anatomy's volumes).
//! - `mark_interspace`: a mark made with the palpation tool within `tolerance_mm` (in the skin's
//!   plane) of the interspace. Fails on a mark farther away.
//! - `swab_area`: the swab's tip within `contact_mm` of the skin's surface over `coverage` of the
//!   `cell_mm` cells of a disc of `radius_mm` around the mark (around the target interspace
//!   without a mark). Fails when a needle enters the skin first.
//! - `insert_syringe`: the anaesthetic syringe in the skin, entered within `max_from_mark_mm` of
//!   the mark (of the target interspace without one). Fails when the Tuohy enters the skin first.
//! - `inject`: the anaesthetic syringe's plunger (button 2) held `min_hold_ms` in all, its tip in
//!   the tissue no deeper than `deepest_layer`. Fails when the Tuohy enters the skin first.
//! - `catheter_depth`: the catheter `min..max` mm beyond the needle's tip without blood in it.
//!   Fails when it leaves the tip with the needle's tip outside the epidural space or the bevel
//!   more than `bevel_tolerance_deg` from cephalad, or when the needle is removed first.
//! - `remove_needle`: the needle out (the stylus withdrawn out of the skin, or the command) with
//!   at least `min_catheter_in_space_mm` of catheter left in the space; withdrawing faster than
//!   `max_speed_mm_s` drags the catheter out by as much. Fails on removal with less catheter
//!   left, or before the catheter was threaded.
//! - `fix_catheter`: the fix command after the needle's removal with `min..max` mm in the space.
//!   Fails when fixed with less or more.

use nalgebra::Vector3;

use crate::Approach;
use crate::anatomy::Anatomy;
use crate::catalogue::{CatalogueError, Challenge, Rule};
use crate::trainer::Tool;
use tuohy_model::ScaledStack;
use tuohy_model::soft::{EXTRA_TISSUES, EXTRA_TISSUES_LIKE};

/// What the trainer knows after a sample or a command: the input of every rule.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct World {
    /// Time since the previous sample (0 for a command), ns.
    pub dt_ns: u64,
    /// The tool in hand.
    pub tool: Tool,
    /// The stylus tip, patient frame, mm.
    pub tip_mm: Vector3<f64>,
    /// The tool in hand is a needle and its tip is under the skin.
    pub needle_in: bool,
    /// That needle's layer.
    pub needle_layer: Option<usize>,
    /// Where that needle entered the skin's plane.
    pub needle_entry_mm: Option<Vector3<f64>>,
    /// The Tuohy is in the tissue (kept while another tool is in hand, until it is removed).
    pub tuohy_in: bool,
    /// The Tuohy's layer (likewise kept).
    pub tuohy_layer: Option<usize>,
    /// The saline syringe is fitted.
    pub syringe: bool,
    /// The plunger is pressed.
    pub plunger: bool,
    /// A needle's tip is in bone.
    pub in_bone: bool,
    /// The dura has been punctured (this tick or before).
    pub dural_puncture: bool,
    /// A mark made by this command.
    pub mark_now: Option<[f64; 2]>,
    /// The mark in force.
    pub mark: Option<[f64; 2]>,
    /// The target interspace on the skin.
    pub target_mm: [f64; 2],
    /// The fix command came.
    pub fix_now: bool,
    /// The catheter has just left the needle's tip.
    pub threaded_now: bool,
    /// The bevel's angle from cephalad, degrees.
    pub bevel_deg: f64,
    /// The catheter's length beyond the needle's tip, mm.
    pub beyond_tip_mm: f64,
    /// The catheter's length in the epidural space, mm.
    pub in_space_mm: f64,
    /// Blood is in the catheter.
    pub blood: bool,
    /// The needle has just been removed.
    pub removed_now: bool,
    /// The needle has been removed.
    pub needle_removed: bool,
}

/// A rule resolved against the patient.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Compiled {
    TouchMarker {
        at: Vector3<f64>,
        radius_mm: f64,
    },
    ReachLayer(usize),
    PassLayer(usize),
    PressureCheck {
        layer: usize,
        hold_ns: u64,
    },
    DuralPuncture,
    BoneContact,
    MarkInterspace {
        name: String,
        y_mm: f64,
        tolerance_mm: f64,
    },
    Swab {
        radius_mm: f64,
        coverage: f64,
        cell_mm: f64,
        contact_mm: f64,
        side: usize,
    },
    InsertSyringe {
        max_from_mark_mm: f64,
    },
    Inject {
        hold_ns: u64,
        deepest: usize,
    },
    CatheterDepth {
        min_mm: f64,
        max_mm: f64,
        bevel_tolerance_deg: f64,
    },
    RemoveNeedle {
        min_in_space_mm: f64,
    },
    FixCatheter {
        min_mm: f64,
        max_mm: f64,
    },
}

/// Layer indices the rules need besides their own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct KeyLayers {
    pub epidural: Option<usize>,
    pub dura: Option<usize>,
}

/// A challenge's status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Status {
    Pending,
    Completed { t_ns: u64 },
    Failed { t_ns: u64 },
}

/// What a check decided.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Verdict {
    Pending,
    Complete,
    Fail(String),
}

/// One challenge and its progress in this attempt.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Slot {
    pub def: Challenge,
    pub rule: Compiled,
    pub status: Status,
    pub reason: Option<String>,
    /// A hold's time so far, ns.
    held_ns: u64,
    /// The swab's cells: 0 outside the disc, 1 to clean, 2 cleaned.
    cells: Vec<u8>,
    cells_total: usize,
    cells_done: usize,
    swab_centre: Option<[f64; 2]>,
}

fn ms_to_ns(ms: u64) -> u64 {
    ms.saturating_mul(1_000_000)
}

/// A rule's interspace that names the session's target rather than a fixed one; `{target}` in a
/// challenge's name or description is replaced by the target's name.
pub(crate) const TARGET: &str = "target";

impl Slot {
    /// Resolves `def`'s rule against the patient; `index` names it in errors.
    pub(crate) fn compile(
        file: &str,
        index: usize,
        def: &Challenge,
        stack: &ScaledStack,
        anatomy: &Anatomy,
        approach: Approach,
    ) -> Result<Self, CatalogueError> {
        // A tissue the model names: a layer of the stack, or one beside it on other paths, read as
        // the layer whose place it takes (as the trainer reads the samples).
        let n = stack.layers.len();
        let row = tuohy_model::soft::stack_row(n, stack.index_of(EXTRA_TISSUES_LIKE).unwrap_or(0));
        let layer = |field: &str, name: &str| {
            stack
                .index_of(name)
                .or_else(|| {
                    EXTRA_TISSUES
                        .iter()
                        .position(|t| *t == name)
                        .map(|k| row(n + k))
                })
                .ok_or_else(|| {
                    let known: Vec<&str> = stack
                        .layers
                        .iter()
                        .map(|l| l.name.as_str())
                        .chain(EXTRA_TISSUES)
                        .collect();
                    CatalogueError::new(
                        file,
                        format!("challenges[{index}].rule.{field}"),
                        format!("no tissue `{name}` in the patient ({})", known.join(", ")),
                    )
                })
        };
        let rule = match &def.rule {
            Rule::TouchMarker { marker, radius_mm } => {
                let m = anatomy.marker(marker).ok_or_else(|| {
                    CatalogueError::new(
                        file,
                        format!("challenges[{index}].rule.marker"),
                        format!("no marker `{marker}` (the tutorial's markers are L3 and L4)"),
                    )
                })?;
                let [x, y, z] = m.position_mm;
                Compiled::TouchMarker {
                    at: Vector3::new(x, y, z),
                    radius_mm: *radius_mm,
                }
            }
            Rule::ReachLayer { layer: l } => Compiled::ReachLayer(layer("layer", l)?),
            Rule::PassLayer { layer: l } => Compiled::PassLayer(layer("layer", l)?),
            Rule::PressureCheckInLayer {
                layer: l,
                min_hold_ms,
            } => Compiled::PressureCheck {
                layer: layer("layer", l)?,
                hold_ns: ms_to_ns(*min_hold_ms),
            },
            Rule::DuralPuncture => Compiled::DuralPuncture,
            Rule::BoneContact => Compiled::BoneContact,
            Rule::MarkInterspace {
                interspace,
                tolerance_mm,
            } => {
                // `target`: the interspace the session aims at.
                let interspace = if interspace == TARGET {
                    &anatomy.target_interspace
                } else {
                    interspace
                };
                let is = anatomy.interspace(interspace).ok_or_else(|| {
                    CatalogueError::new(
                        file,
                        format!("challenges[{index}].rule.interspace"),
                        format!("no interspace `{interspace}` (L1-L2 to L5-S1)"),
                    )
                })?;
                Compiled::MarkInterspace {
                    name: interspace.clone(),
                    y_mm: is.y_mm,
                    tolerance_mm: *tolerance_mm,
                }
            }
            Rule::SwabArea {
                radius_mm,
                coverage,
                cell_mm,
                contact_mm,
            } => {
                let side = ((2.0 * radius_mm / cell_mm).ceil() as usize).clamp(1, 400);
                Compiled::Swab {
                    radius_mm: *radius_mm,
                    coverage: *coverage,
                    cell_mm: *cell_mm,
                    contact_mm: *contact_mm,
                    side,
                }
            }
            Rule::InsertSyringe { max_from_mark_mm } => Compiled::InsertSyringe {
                max_from_mark_mm: *max_from_mark_mm,
            },
            Rule::Inject {
                min_hold_ms,
                deepest_layer,
            } => Compiled::Inject {
                hold_ns: ms_to_ns(*min_hold_ms),
                deepest: layer("deepest_layer", deepest_layer)?,
            },
            Rule::CatheterDepth {
                min_beyond_tip_mm,
                max_beyond_tip_mm,
                bevel_tolerance_deg,
            } => Compiled::CatheterDepth {
                min_mm: *min_beyond_tip_mm,
                max_mm: *max_beyond_tip_mm,
                bevel_tolerance_deg: *bevel_tolerance_deg,
            },
            Rule::RemoveNeedle {
                min_catheter_in_space_mm,
                ..
            } => Compiled::RemoveNeedle {
                min_in_space_mm: *min_catheter_in_space_mm,
            },
            Rule::FixCatheter {
                min_in_space_mm,
                max_in_space_mm,
            } => Compiled::FixCatheter {
                min_mm: *min_in_space_mm,
                max_mm: *max_in_space_mm,
            },
        };
        let mut cells = Vec::new();
        if let Compiled::Swab {
            radius_mm,
            cell_mm,
            side,
            ..
        } = rule
        {
            cells = vec![0u8; side * side];
            for j in 0..side {
                for i in 0..side {
                    let cx = (i as f64 + 0.5) * cell_mm - radius_mm;
                    let cy = (j as f64 + 0.5) * cell_mm - radius_mm;
                    if cx.hypot(cy) <= radius_mm {
                        cells[j * side + i] = 1;
                    }
                }
            }
        }
        let cells_total = cells.iter().filter(|c| **c == 1).count();
        Ok(Self {
            def: Challenge {
                name: def.name.replace("{target}", &anatomy.target_interspace),
                description: match (approach, &def.paramedian_description) {
                    (Approach::Paramedian, Some(d)) => d.clone(),
                    _ => def.description.clone(),
                }
                .replace("{target}", &anatomy.target_interspace),
                ..def.clone()
            },
            rule,
            status: Status::Pending,
            reason: None,
            held_ns: 0,
            cells,
            cells_total,
            cells_done: 0,
            swab_centre: None,
        })
    }

    /// The fraction of the swab's disc cleaned (0 for other rules).
    pub(crate) fn swab_coverage(&self) -> f64 {
        if self.cells_total == 0 {
            0.0
        } else {
            self.cells_done as f64 / self.cells_total as f64
        }
    }

    /// Judges the rule against the world.
    pub(crate) fn check(&mut self, w: &World, anatomy: &Anatomy, key: KeyLayers) -> Verdict {
        let needle_tool = matches!(w.tool, Tool::Tuohy | Tool::AnaestheticSyringe);
        let tuohy_entered = w.tool == Tool::Tuohy && w.needle_in;
        let site = w.mark.unwrap_or(w.target_mm);
        match &self.rule {
            Compiled::TouchMarker { at, radius_mm } => {
                if (w.tip_mm - at).norm() <= *radius_mm {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::ReachLayer(l) => {
                if w.tuohy_in && w.tuohy_layer.is_some_and(|x| x >= *l) {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::PassLayer(l) => {
                if w.tuohy_in && w.tuohy_layer.is_some_and(|x| x > *l) {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::PressureCheck { layer, hold_ns } => {
                let here = w.tuohy_in && w.tuohy_layer == Some(*layer);
                if here && w.syringe && w.plunger && w.tool == Tool::Tuohy {
                    self.held_ns = self.held_ns.saturating_add(w.dt_ns);
                } else {
                    self.held_ns = 0;
                }
                if self.held_ns >= *hold_ns {
                    Verdict::Complete
                } else if w.tuohy_in && w.tuohy_layer.is_some_and(|x| x > *layer) {
                    Verdict::Fail("the needle went deeper before the pressure was tested".into())
                } else {
                    Verdict::Pending
                }
            }
            Compiled::DuralPuncture => {
                let past = w.needle_in
                    && needle_tool
                    && key.dura.is_some()
                    && w.needle_layer.is_some()
                    && w.needle_layer > key.dura;
                if w.dural_puncture || past {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::BoneContact => {
                if w.in_bone {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::MarkInterspace {
                name,
                y_mm,
                tolerance_mm,
            } => match w.mark_now {
                Some([x, y]) => {
                    let off = x.hypot(y - y_mm);
                    if off <= *tolerance_mm {
                        Verdict::Complete
                    } else {
                        // Which space the trainee found instead, as the summary should say.
                        let nearest = anatomy
                            .interspaces
                            .iter()
                            .min_by(|a, b| (a.y_mm - y).abs().total_cmp(&(b.y_mm - y).abs()))
                            .map_or("", |i| i.name.as_str());
                        Verdict::Fail(format!(
                            "the mark is {off:.0} mm from the {name} space, at {nearest}"
                        ))
                    }
                }
                None => Verdict::Pending,
            },
            Compiled::Swab {
                radius_mm,
                coverage,
                cell_mm,
                contact_mm,
                side,
            } => {
                if needle_tool && w.needle_in {
                    return Verdict::Fail("a needle went in before the skin was clean".into());
                }
                if w.tool == Tool::Swab {
                    let surface = anatomy.surface_z_mm(w.tip_mm.x, w.tip_mm.y);
                    if (w.tip_mm.z - surface).abs() <= *contact_mm {
                        let [cx, cy] = *self.swab_centre.get_or_insert(site);
                        let u = (w.tip_mm.x - cx + radius_mm) / cell_mm;
                        let v = (w.tip_mm.y - cy + radius_mm) / cell_mm;
                        if u >= 0.0 && v >= 0.0 && (u as usize) < *side && (v as usize) < *side {
                            let k = (v as usize) * side + (u as usize);
                            if self.cells[k] == 1 {
                                self.cells[k] = 2;
                                self.cells_done += 1;
                            }
                        }
                    }
                }
                if self.swab_coverage() >= *coverage {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::InsertSyringe { max_from_mark_mm } => {
                if tuohy_entered {
                    return Verdict::Fail("the Tuohy went in before the local anaesthetic".into());
                }
                match (w.tool, w.needle_in, w.needle_entry_mm) {
                    (Tool::AnaestheticSyringe, true, Some(e))
                        if (e.x - site[0]).hypot(e.y - site[1]) <= *max_from_mark_mm =>
                    {
                        Verdict::Complete
                    }
                    _ => Verdict::Pending,
                }
            }
            Compiled::Inject { hold_ns, deepest } => {
                if tuohy_entered {
                    return Verdict::Fail("the Tuohy went in before the local anaesthetic".into());
                }
                let shallow = w.needle_layer.is_some_and(|l| l <= *deepest);
                if w.tool == Tool::AnaestheticSyringe && w.needle_in && shallow && w.plunger {
                    self.held_ns = self.held_ns.saturating_add(w.dt_ns);
                }
                if self.held_ns >= *hold_ns {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::CatheterDepth {
                min_mm,
                max_mm,
                bevel_tolerance_deg,
            } => {
                if w.needle_removed && w.beyond_tip_mm <= 0.0 {
                    return Verdict::Fail("the needle was removed before the catheter".into());
                }
                if w.threaded_now {
                    if key.epidural.is_none() || w.tuohy_layer != key.epidural || !w.tuohy_in {
                        return Verdict::Fail(
                            "the catheter left a needle whose tip is not in the epidural space"
                                .into(),
                        );
                    }
                    if w.bevel_deg.abs() > *bevel_tolerance_deg {
                        return Verdict::Fail(format!(
                            "the bevel faced {:.0} degrees away from the head",
                            w.bevel_deg.abs()
                        ));
                    }
                }
                if !w.blood && (*min_mm..=*max_mm).contains(&w.beyond_tip_mm) {
                    Verdict::Complete
                } else {
                    Verdict::Pending
                }
            }
            Compiled::RemoveNeedle { min_in_space_mm } => {
                if !w.removed_now {
                    Verdict::Pending
                } else if w.beyond_tip_mm <= 0.0 {
                    Verdict::Fail("the needle was removed before the catheter was threaded".into())
                } else if w.in_space_mm >= *min_in_space_mm {
                    Verdict::Complete
                } else {
                    Verdict::Fail(format!(
                        "the catheter came out with the needle: {:.0} mm left in the space",
                        w.in_space_mm
                    ))
                }
            }
            Compiled::FixCatheter { min_mm, max_mm } => {
                if !w.fix_now {
                    Verdict::Pending
                } else if (*min_mm..=*max_mm).contains(&w.in_space_mm) {
                    Verdict::Complete
                } else {
                    Verdict::Fail(format!(
                        "fixed with {:.0} mm of catheter in the space",
                        w.in_space_mm
                    ))
                }
            }
        }
    }
}
