//! The attempt's metrics, measured from the Tuohy needle's samples: what an instructor reads in a
//! debriefing and what the store keeps per attempt.
//!
//! Definitions (ours where the thesis gives none):
//! - time to the epidural space: from the Tuohy's first entry through the skin to the first tick
//!   with its tip in the epidural space;
//! - a pressure check: a press of the plunger with the saline syringe fitted and the needle in the
//!   tissue (each press counts once, however long it is held); the probing pattern is
//!   `continuous` when at least half of the distance advanced through the interspinous ligament
//!   and the flavum was advanced with the plunger pressed, `intermittent` when there were checks
//!   but less than that, `none` without checks;
//! - overshoot: on the track that reached the epidural space, how far the deepest point went past
//!   the space's top (axial depth), mm;
//! - a bone contact: each time a needle's tip goes into bone (model's event or the anatomy's
//!   volumes); a redirection: on one track, a withdrawal of at least
//!   [`REDIRECT_WITHDRAW_MM`] followed by a re-advance of at least [`REDIRECT_ADVANCE_MM`];
//!   a re-insertion: each skin entry after the first;
//! - entry point and angles: of the track that reached the epidural space, or else the last one;
//!   the entry is where the needle crossed the skin's plane; its distance from the midline is
//!   `|x|`, from the target interspace `|y - y_target|`; the angles are the model's (section
//!   5.2.4) at the entry tick; the vertical deviation is the distance outside 10-15 degrees, the
//!   horizontal one `|horizontal|`;
//! - peak force: the largest model force (not the rendered one) on a needle, N;
//! - duration: from the first sample to the last, s;
//! - each pressure check, as [`PressureCheck`] says: when, where, how long, how far the needle
//!   went meanwhile, and the plunger's force (the syringe's, pressure times the plunger's area):
//!   its largest and its last, so that a check that met the loss of resistance reads as a force
//!   that fell away. The first [`MAX_CHECKS`] are kept; the count goes on.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use tuohy_tick::Sample;

/// A withdrawal of at least this much on one track starts a redirection, mm.
pub const REDIRECT_WITHDRAW_MM: f64 = 5.0;
/// The re-advance after it that completes one, mm.
pub const REDIRECT_ADVANCE_MM: f64 = 2.0;
/// The vertical angle's target range (section 5.2.4), degrees.
pub const VERTICAL_TARGET_DEG: (f64, f64) = (10.0, 15.0);
/// The pressure checks kept in detail per attempt (ours: far more than any attempt makes, and a
/// bound on what an attempt's summary holds).
pub const MAX_CHECKS: usize = 64;

/// One pressure check: the plunger pressed with the syringe fitted and the needle in the tissue.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct PressureCheck {
    /// When it began, s from the attempt's first sample.
    pub t_s: f64,
    /// How long the plunger was held, s.
    pub held_s: f64,
    /// The tissue at the tip when it began (the stack's name for it), if any.
    pub layer: Option<String>,
    /// The needle's depth when it began, mm.
    pub depth_mm: f64,
    /// How far the needle went in while the plunger was held, mm: about 0 for a check at a stop,
    /// the distance covered for the continuous technique.
    pub advanced_mm: f64,
    /// The plunger's largest force during the check, N.
    pub peak_force_n: f64,
    /// Its force at the release, N.
    pub end_force_n: f64,
}

/// How the trainee tested for the loss of resistance.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS,
)]
#[serde(rename_all = "snake_case")]
pub enum Probing {
    /// No pressure check.
    None,
    /// Checks at stops.
    Intermittent,
    /// The plunger pressed while advancing.
    Continuous,
}

/// One attempt's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema, ts_rs::TS)]
pub struct Metrics {
    /// From the first skin entry to the epidural space, s.
    pub time_to_epidural_s: Option<f64>,
    /// Plunger presses with the syringe fitted, in the tissue.
    pub pressure_checks: u32,
    /// Continuous or intermittent.
    pub probing: Probing,
    /// Past the epidural space's top, mm.
    pub overshoot_mm: Option<f64>,
    /// Entries into bone.
    pub bone_contacts: u32,
    /// Withdraw-and-re-advance on one track.
    pub redirections: u32,
    /// Skin entries after the first.
    pub reinsertions: u32,
    /// Whether the dura was punctured.
    pub dural_puncture: bool,
    /// The entry point on the skin's plane, mm.
    pub entry_mm: Option<[f64; 3]>,
    /// Its distance from the midline, mm.
    pub entry_from_midline_mm: Option<f64>,
    /// Its distance from the target interspace along the spine, mm.
    pub entry_from_interspace_mm: Option<f64>,
    /// The vertical angle at the skin, degrees.
    pub vertical_deg: Option<f64>,
    /// The horizontal angle at the skin, degrees.
    pub horizontal_deg: Option<f64>,
    /// How far the vertical angle was outside 10-15 degrees.
    pub vertical_deviation_deg: Option<f64>,
    /// How far the horizontal angle was from 0.
    pub horizontal_deviation_deg: Option<f64>,
    /// The largest model force on a needle, N.
    pub peak_force_n: f64,
    /// The attempt's length, s.
    pub duration_s: f64,
    /// The pressure checks, in order (the first [`MAX_CHECKS`]; absent from summaries stored
    /// before they were kept).
    #[serde(default)]
    pub checks: Vec<PressureCheck>,
}

/// The vertical angle's distance outside the target range, degrees.
pub fn vertical_deviation_deg(vertical_deg: f64) -> f64 {
    let (lo, hi) = VERTICAL_TARGET_DEG;
    if vertical_deg < lo {
        lo - vertical_deg
    } else if vertical_deg > hi {
        vertical_deg - hi
    } else {
        0.0
    }
}

/// What the trainer tells the tracker about one sample besides the sample itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Seen {
    /// The tool in hand is the Tuohy.
    pub tuohy: bool,
    /// The tool in hand is a needle (Tuohy or anaesthetic syringe).
    pub needle: bool,
    /// The saline syringe is fitted (sample or command).
    pub syringe: bool,
    /// Its plunger is pressed.
    pub plunger: bool,
    /// A needle's tip is in bone.
    pub in_bone: bool,
    /// The dura was punctured this tick.
    pub dural_puncture: bool,
}

/// Accumulates [`Metrics`] sample by sample. Allocation-free.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Tracker {
    epidural_layer: Option<usize>,
    probe_layers: (Option<usize>, Option<usize>),
    target_y_mm: f64,
    first_ns: Option<u64>,
    last_ns: u64,
    first_entry_ns: Option<u64>,
    entries: u32,
    was_in: bool,
    was_pressing: bool,
    was_in_bone: bool,
    reached_epidural: bool,
    track_reached_epidural: bool,
    /// Where this track met the epidural space, mm: its top along the needle's path (the stack's
    /// on the midline, deeper on an oblique or paramedian path).
    track_epidural_top_mm: f64,
    last_front_mm: f64,
    advanced_mm: f64,
    advanced_pressed_mm: f64,
    peak_mm: f64,
    trough_mm: f64,
    withdrawing: bool,
    /// The stack's layer names, for the checks' tissues; tissue indices from their count on are
    /// the extra tissues.
    layer_names: Vec<String>,
    /// The checks so far, with their tissue as a stack row (named in [`Tracker::metrics`]).
    checks: Vec<(PressureCheck, Option<usize>)>,
    m: Metrics,
}

impl Tracker {
    pub(crate) fn new(
        epidural_layer: Option<usize>,
        layer_names: Vec<String>,
        probe_layers: (Option<usize>, Option<usize>),
        target_y_mm: f64,
    ) -> Self {
        Self {
            layer_names,
            checks: Vec::with_capacity(MAX_CHECKS),
            epidural_layer,
            probe_layers,
            target_y_mm,
            first_ns: None,
            last_ns: 0,
            first_entry_ns: None,
            entries: 0,
            was_in: false,
            was_pressing: false,
            was_in_bone: false,
            reached_epidural: false,
            track_reached_epidural: false,
            track_epidural_top_mm: 0.0,
            last_front_mm: 0.0,
            advanced_mm: 0.0,
            advanced_pressed_mm: 0.0,
            peak_mm: 0.0,
            trough_mm: 0.0,
            withdrawing: false,
            m: Metrics {
                time_to_epidural_s: None,
                pressure_checks: 0,
                probing: Probing::None,
                overshoot_mm: None,
                bone_contacts: 0,
                redirections: 0,
                reinsertions: 0,
                dural_puncture: false,
                entry_mm: None,
                entry_from_midline_mm: None,
                entry_from_interspace_mm: None,
                vertical_deg: None,
                horizontal_deg: None,
                vertical_deviation_deg: None,
                horizontal_deviation_deg: None,
                peak_force_n: 0.0,
                duration_s: 0.0,
                checks: Vec::new(),
            },
        }
    }

    /// `layer` is the tissue at the tip as a stack row (the rules' reading of it).
    pub(crate) fn observe(&mut self, s: &Sample, seen: Seen, layer: Option<usize>) {
        self.first_ns.get_or_insert(s.t_ns);
        self.last_ns = s.t_ns;
        let out = &s.model;
        if seen.needle && out.in_tissue {
            let f = out.force_n.norm();
            if f.is_finite() && f > self.m.peak_force_n {
                self.m.peak_force_n = f;
            }
            if seen.in_bone && !self.was_in_bone {
                self.m.bone_contacts += 1;
            }
        }
        self.was_in_bone = seen.needle && out.in_tissue && seen.in_bone;
        if seen.dural_puncture {
            self.m.dural_puncture = true;
        }
        if !seen.tuohy {
            self.was_pressing = false;
            return;
        }
        let entered = out.in_tissue && !self.was_in;
        self.was_in = out.in_tissue;
        if entered {
            self.entries += 1;
            self.m.reinsertions = self.entries.saturating_sub(1);
            self.first_entry_ns.get_or_insert(s.t_ns);
            self.track_reached_epidural = false;
            self.last_front_mm = out.front_mm;
            self.peak_mm = out.depth_mm;
            self.trough_mm = out.depth_mm;
            self.withdrawing = false;
            if !self.reached_epidural {
                let entry: Vector3<f64> = s.tip_mm - out.axis * out.depth_mm;
                let a = out.angles();
                self.m.entry_mm = Some([entry.x, entry.y, entry.z]);
                self.m.entry_from_midline_mm = Some(entry.x.abs());
                self.m.entry_from_interspace_mm = Some((entry.y - self.target_y_mm).abs());
                self.m.vertical_deg = Some(a.vertical_deg);
                self.m.horizontal_deg = Some(a.horizontal_deg);
                self.m.vertical_deviation_deg = Some(vertical_deviation_deg(a.vertical_deg));
                self.m.horizontal_deviation_deg = Some(a.horizontal_deg.abs());
            }
        }
        let pressing = seen.syringe && seen.plunger && out.in_tissue;
        let t_s = s.t_ns.saturating_sub(self.first_ns.unwrap_or(s.t_ns)) as f64 * 1e-9;
        if pressing && !self.was_pressing {
            self.m.pressure_checks += 1;
            if self.checks.len() < MAX_CHECKS {
                self.checks.push((
                    PressureCheck {
                        t_s,
                        held_s: 0.0,
                        layer: None,
                        depth_mm: out.depth_mm,
                        advanced_mm: 0.0,
                        peak_force_n: 0.0,
                        end_force_n: 0.0,
                    },
                    layer,
                ));
            }
        }
        // The check being held: the last kept (none once MAX_CHECKS are).
        let holding = self.m.pressure_checks as usize == self.checks.len();
        if pressing
            && holding
            && let Some((c, _)) = self.checks.last_mut()
        {
            let f = s.syringe.force_n;
            c.held_s = t_s - c.t_s;
            c.advanced_mm = out.depth_mm - c.depth_mm;
            if f.is_finite() {
                c.peak_force_n = c.peak_force_n.max(f);
                c.end_force_n = f;
            }
        }
        self.was_pressing = pressing;
        if !out.in_tissue {
            return;
        }
        // Probing: the distance advanced at the front through the ligaments, pressed or not.
        let advance = out.front_mm - self.last_front_mm;
        if advance > 0.0
            && out.layer.is_some()
            && (out.layer == self.probe_layers.0 || out.layer == self.probe_layers.1)
        {
            self.advanced_mm += advance;
            if pressing {
                self.advanced_pressed_mm += advance;
            }
        }
        self.last_front_mm = out.front_mm;
        self.m.probing = if self.m.pressure_checks == 0 {
            Probing::None
        } else if self.advanced_mm > 0.0 && self.advanced_pressed_mm >= 0.5 * self.advanced_mm {
            Probing::Continuous
        } else {
            Probing::Intermittent
        };
        // The epidural space, and the overshoot past its top on that track.
        // Past the space: the stack's layers from it inwards (an extra tissue's index, such as
        // the paraspinal muscle's, follows the stack's but lies outside the canal).
        if let (Some(l), Some(e)) = (out.layer, self.epidural_layer)
            && (e..self.layer_names.len()).contains(&l)
        {
            if !self.reached_epidural {
                self.reached_epidural = true;
                self.m.time_to_epidural_s = self
                    .first_entry_ns
                    .map(|t0| s.t_ns.saturating_sub(t0) as f64 * 1e-9);
            }
            if !self.track_reached_epidural {
                self.track_epidural_top_mm = if l == e {
                    out.layer_top_mm
                } else {
                    out.front_mm // passed through the space within one tick
                };
            }
            self.track_reached_epidural = true;
        }
        if self.track_reached_epidural {
            let over = out.front_mm - self.track_epidural_top_mm;
            if self.m.overshoot_mm.is_none_or(|o| over > o) {
                self.m.overshoot_mm = Some(over);
            }
        }
        // Redirections: withdraw by REDIRECT_WITHDRAW_MM, then re-advance REDIRECT_ADVANCE_MM.
        let d = out.depth_mm;
        if self.withdrawing {
            self.trough_mm = self.trough_mm.min(d);
            if d >= self.trough_mm + REDIRECT_ADVANCE_MM {
                self.m.redirections += 1;
                self.withdrawing = false;
                self.peak_mm = d;
            }
        } else {
            self.peak_mm = self.peak_mm.max(d);
            if d <= self.peak_mm - REDIRECT_WITHDRAW_MM {
                self.withdrawing = true;
                self.trough_mm = d;
            }
        }
    }

    pub(crate) fn metrics(&self) -> Metrics {
        let mut m = self.m.clone();
        m.checks = self
            .checks
            .iter()
            .map(|(c, row)| PressureCheck {
                layer: row.and_then(|r| self.layer_names.get(r)).cloned(),
                ..c.clone()
            })
            .collect();
        m.duration_s = self
            .first_ns
            .map_or(0.0, |t0| self.last_ns.saturating_sub(t0) as f64 * 1e-9);
        m
    }
}
