//! The axial force profile: the two-stage laws of eqs. (3)/(4) in sequence, the cursor that
//! walks them as the needle cuts deeper, and the map from a patient's depth onto the laws' own
//! depth coordinate.
//!
//! The laws run in their own "reference" depth `r` (mm, as in tables 12/13). A [`DepthMap`] sends
//! the needle's depth `d` to `r`: the identity for the thesis's reference curve, a stretch by the
//! scale factor for a single-tissue set, and for the trainer a piecewise-linear map whose knots put
//! each reference transition on the matching boundary of the patient's scaled stack
//! (training.toml explains why). Transitions depend on `r` alone, so the map moves them without
//! changing any force value. Nothing here allocates once a [`Profile`] is built.

use crate::params::{ForceLaw, ForceLawSet, ParamError, Params, split_event};
use crate::patient::ScaledStack;

/// Which of a layer's two laws acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Stage {
    /// Before the layer's puncture: eq. (3), the stiffness force.
    #[default]
    Pre,
    /// After it: eq. (4), friction plus cutting.
    Post,
}

impl Stage {
    /// `pre` or `post`, as the force-curve CSV writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Pre => "pre",
            Stage::Post => "post",
        }
    }
}

/// A change of the acting law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transition {
    /// The law's pre-puncture force reached MSf at reference depth `r_mm`.
    Puncture {
        /// Index of the punctured law.
        law: usize,
        /// Where, in the reference coordinate.
        r_mm: f64,
    },
    /// The law ended (thickness passed or force under Tf) and the next one began at `r_mm`.
    End {
        /// Index of the law that ended.
        law: usize,
        /// Where, in the reference coordinate.
        r_mm: f64,
    },
}

/// Where the cutting front is in the sequence of laws. Copy, no heap: it lives in the tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cursor {
    /// Index of the law acting at the front.
    pub law: usize,
    /// Its stage.
    pub stage: Stage,
    /// Reference depth where this law was first contacted, mm.
    pub contact_r_mm: f64,
    /// Reference depth where it was punctured (meaningful in [`Stage::Post`]), mm.
    pub puncture_r_mm: f64,
    /// The deepest reference depth reached on this track, mm.
    pub front_r_mm: f64,
}

impl Default for Cursor {
    fn default() -> Self {
        Self {
            law: 0,
            stage: Stage::Pre,
            contact_r_mm: 0.0,
            puncture_r_mm: 0.0,
            front_r_mm: 0.0,
        }
    }
}

/// The scan step when looking for a transition, mm of reference depth. The laws are smooth low
/// order polynomials; a crossing is then refined by bisection to machine precision.
const SCAN_STEP_MM: f64 = 0.05;

/// The first `x` in `[lo, hi]` where `hit(x)` holds, if any: a scan in [`SCAN_STEP_MM`] steps
/// (so that a polynomial turning back, like the muscle's eq. (4), is caught at its first
/// crossing), then bisection.
fn first_crossing(lo: f64, hi: f64, hit: impl Fn(f64) -> bool) -> Option<f64> {
    if hit(lo) {
        return Some(lo);
    }
    let mut x = lo;
    while x < hi {
        let next = (x + SCAN_STEP_MM).min(hi);
        if next <= x {
            return None; // beyond f64's resolution at this depth: no crossing to find
        }
        if hit(next) {
            let (mut a, mut b) = (x, next);
            for _ in 0..64 {
                let mid = 0.5 * (a + b);
                if mid <= a || mid >= b {
                    break;
                }
                if hit(mid) { b = mid } else { a = mid }
            }
            return Some(b);
        }
        x = next;
    }
    None
}

impl Cursor {
    /// Cuts forward to reference depth `r_mm`, reporting every transition on the way, each at its
    /// exact depth. Going back (`r_mm` behind the front) changes nothing: withdrawal never
    /// un-punctures a layer and never punctures one.
    pub fn advance(&mut self, laws: &[ForceLaw], r_mm: f64, mut on: impl FnMut(Transition)) {
        if r_mm.is_nan() || r_mm <= self.front_r_mm {
            return;
        }
        // Each pass makes one transition or stops; a law can make at most two.
        for _ in 0..=2 * laws.len() {
            let law = &laws[self.law];
            match self.stage {
                Stage::Pre => {
                    let msf = law.max_stiffness_force_n;
                    if !law.penetrable() {
                        break;
                    }
                    let lo = self.front_r_mm.max(self.contact_r_mm);
                    let c = self.contact_r_mm;
                    let Some(at) = first_crossing(lo, r_mm, |x| law.pre_force_n(x - c) >= msf)
                    else {
                        break;
                    };
                    self.stage = Stage::Post;
                    self.puncture_r_mm = at;
                    self.front_r_mm = at;
                    on(Transition::Puncture {
                        law: self.law,
                        r_mm: at,
                    });
                }
                Stage::Post => {
                    if self.law + 1 >= laws.len() {
                        break;
                    }
                    let p = self.puncture_r_mm;
                    let start = self.front_r_mm.max(p);
                    let mut end = law.thickness_mm.map_or(f64::INFINITY, |t| p + t);
                    if let Some(tf) = law.transition_force_n
                        && let Some(at) =
                            first_crossing(start, end.min(r_mm), |x| law.post_force_n(x - p) < tf)
                    {
                        end = end.min(at);
                    }
                    if end > r_mm {
                        break;
                    }
                    let ended = self.law;
                    self.law += 1;
                    self.stage = Stage::Pre;
                    self.contact_r_mm = end;
                    self.front_r_mm = end;
                    on(Transition::End {
                        law: ended,
                        r_mm: end,
                    });
                }
            }
        }
        self.front_r_mm = self.front_r_mm.max(r_mm);
    }

    /// The acting law's quasi-static force (eq. (3) or (4), never negative) at reference depth
    /// `r_mm`, which should be at or behind the front. Pre-puncture, the tissue unloads
    /// elastically along eq. (3); a law that cannot be punctured saturates at its MSf (bone).
    pub fn force_n(&self, laws: &[ForceLaw], r_mm: f64) -> f64 {
        let law = &laws[self.law];
        let f = match self.stage {
            Stage::Pre => law
                .pre_force_n((r_mm - self.contact_r_mm).max(0.0))
                .min(law.max_stiffness_force_n),
            Stage::Post => {
                let mut ddp = (r_mm - self.puncture_r_mm).max(0.0);
                if self.law + 1 < laws.len()
                    && let Some(t) = law.thickness_mm
                {
                    ddp = ddp.min(t);
                }
                law.post_force_n(ddp)
            }
        };
        f.max(0.0)
    }
}

/// A monotone piecewise-linear map from needle depth `d` to reference depth `r`.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// `(d_mm, r_mm)` pairs, strictly increasing in both, starting at `(0, 0)`.
    knots: Vec<(f64, f64)>,
    /// `dr/dd` past the last knot (and before the first).
    tail_slope: f64,
}

impl DepthMap {
    /// `r = d / scale`.
    pub fn uniform(scale: f64) -> Self {
        Self {
            knots: vec![(0.0, 0.0)],
            tail_slope: 1.0 / scale,
        }
    }

    /// Needle depth to reference depth.
    pub fn to_reference(&self, d_mm: f64) -> f64 {
        let i = self.knots.partition_point(|k| k.0 <= d_mm);
        if i == 0 || i == self.knots.len() {
            let (d0, r0) = if i == 0 {
                self.knots[0]
            } else {
                self.knots[i - 1]
            };
            return r0 + (d_mm - d0) * self.tail_slope;
        }
        let (d0, r0) = self.knots[i - 1];
        let (d1, r1) = self.knots[i];
        r0 + (d_mm - d0) * (r1 - r0) / (d1 - d0)
    }

    /// Reference depth to needle depth.
    pub fn to_depth(&self, r_mm: f64) -> f64 {
        let i = self.knots.partition_point(|k| k.1 <= r_mm);
        if i == 0 || i == self.knots.len() {
            let (d0, r0) = if i == 0 {
                self.knots[0]
            } else {
                self.knots[i - 1]
            };
            return d0 + (r_mm - r0) / self.tail_slope;
        }
        let (d0, r0) = self.knots[i - 1];
        let (d1, r1) = self.knots[i];
        d0 + (r_mm - r0) * (d1 - d0) / (r1 - r0)
    }

    /// The knots, for inspection.
    pub fn knots(&self) -> &[(f64, f64)] {
        &self.knots
    }

    /// `dr/dd` past the last knot.
    pub fn tail_slope(&self) -> f64 {
        self.tail_slope
    }

    /// The needle depth of reference depth `r_mm` on a map made of `(0, 0)`, `knots` (kept as
    /// [`DepthMap::set_knots`] keeps them) and `tail_slope` past them, without building it.
    pub fn depth_on(knots: impl Iterator<Item = (f64, f64)>, tail_slope: f64, r_mm: f64) -> f64 {
        let mut last = (0.0, 0.0);
        for (d, r) in knots {
            if !(d > last.0 && r > last.1 && d.is_finite()) {
                continue;
            }
            if r_mm < r {
                return last.0 + (r_mm - last.1) * (d - last.0) / (r - last.1);
            }
            last = (d, r);
        }
        last.0 + (r_mm - last.1) / tail_slope
    }

    /// Makes room for `extra` more knots, so that putting the map on a path allocates nothing.
    pub fn reserve(&mut self, extra: usize) {
        self.knots.reserve(extra);
    }

    /// Puts the map's knots after `(0, 0)` on `knots`, keeping only those strictly deeper than
    /// the one before in both coordinates (a tissue a path does not cross gives a knot at the
    /// depth of the one before it). Allocation-free within the capacity the map was built with.
    pub fn set_knots(&mut self, knots: impl Iterator<Item = (f64, f64)>) {
        self.knots.clear();
        self.knots.push((0.0, 0.0));
        self.extend(knots);
    }

    /// Keeps the map as it is down to needle depth `d_mm` and puts it on `knots` beyond: the part
    /// already cut does not move, and the map stays continuous and monotone at `d_mm`.
    pub fn set_knots_beyond(&mut self, d_mm: f64, knots: impl Iterator<Item = (f64, f64)>) {
        let r_mm = self.to_reference(d_mm);
        let keep = self.knots.partition_point(|k| k.0 < d_mm).max(1);
        self.knots.truncate(keep);
        if d_mm > self.knots[keep - 1].0 {
            self.knots.push((d_mm, r_mm));
        }
        self.extend(knots);
    }

    fn extend(&mut self, knots: impl Iterator<Item = (f64, f64)>) {
        for (d, r) in knots {
            let &(d0, r0) = self.knots.last().unwrap_or(&(0.0, 0.0));
            if d > d0 && r > r0 && d.is_finite() && self.knots.len() < self.knots.capacity() {
                self.knots.push((d, r));
            }
        }
    }
}

/// A knot of the training map before it is put on a patient: a reference event's depth and the
/// boundary of a stack layer it goes on (training.toml's `[[knots]]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnotSpec {
    /// The event's reference depth, mm.
    pub r_mm: f64,
    /// The stack layer.
    pub layer: usize,
    /// Its bottom (or its top).
    pub bottom: bool,
}

/// How the layer at the needle tip is named.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Naming {
    /// By the acting law (the reference curve: table 12's rows).
    ByLaw,
    /// By the patient's anatomical stack at the tip's depth.
    ByStack,
}

/// A sequence of laws and the map onto a patient.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// The laws in the order the needle meets them.
    pub laws: Vec<ForceLaw>,
    /// Needle depth to the laws' depth.
    pub map: DepthMap,
    /// How layers are named.
    pub naming: Naming,
    /// The map's knots before they are put on a stack or a path (the trainer's profile).
    pub knot_specs: Vec<KnotSpec>,
}

impl Profile {
    /// The tables as printed, unscaled (the thesis's figure 34 for the Holton set).
    pub fn reference(set: &ForceLawSet) -> Self {
        Self {
            laws: set.layers.clone(),
            map: DepthMap::uniform(1.0),
            naming: Naming::ByLaw,
            knot_specs: Vec::new(),
        }
    }

    /// The set with its depth axis stretched by `scale` (depth / S in every law), named by law:
    /// for sets with no anatomical mapping, such as the bovine liver.
    pub fn stretched(set: &ForceLawSet, scale: f64) -> Self {
        Self {
            laws: set.layers.clone(),
            map: DepthMap::uniform(scale),
            naming: Naming::ByLaw,
            knot_specs: Vec::new(),
        }
    }

    /// The trainer's profile for a patient's stack, built as training.toml describes.
    pub fn training(params: &Params, stack: &ScaledStack) -> Result<Self, ParamError> {
        Self::training_without(params, stack, None)
    }

    /// The trainer's profile without the law `skip` (a path that never crosses its tissue, such
    /// as the paramedian approach and the interspinous ligament): its knots go, and a law that
    /// starts where it ended starts where the law before it ends instead.
    pub fn training_without(
        params: &Params,
        stack: &ScaledStack,
        skip: Option<&str>,
    ) -> Result<Self, ParamError> {
        let t = &params.training;
        let file = "training.toml";
        let err = |field: String, problem: String| ParamError {
            file: file.to_owned(),
            field,
            problem,
        };
        let mut laws: Vec<ForceLaw> = t
            .sequence
            .iter()
            .filter(|name| Some(name.as_str()) != skip)
            .map(|name| {
                t.layers
                    .iter()
                    .find(|l| &l.name == name)
                    .or_else(|| params.holton.law(name))
                    .cloned()
            })
            .collect::<Option<_>>()
            .ok_or_else(|| err("sequence".into(), "names a law that does not exist".into()))?;
        for (i, name) in t.continuous_start.iter().enumerate() {
            let at = laws.iter().position(|l| &l.name == name).unwrap_or(0);
            let end_force = transitions(&laws).iter().find_map(|tr| match *tr {
                Transition::End { law, r_mm } if law + 1 == at => Some((law, r_mm)),
                _ => None,
            });
            let Some((prev, r_mm)) = end_force else {
                return Err(err(
                    format!("continuous_start[{i}]"),
                    format!("the law before `{name}` never ends"),
                ));
            };
            let mut cursor = Cursor::default();
            cursor.advance(&laws, r_mm - 1e-9, |_| {});
            debug_assert_eq!(cursor.law, prev);
            laws[at].c0_n = cursor.force_n(&laws, r_mm);
        }
        let events = transitions(&laws);
        let mut knots = Vec::with_capacity(t.knots.len() + 3);
        knots.push((0.0, 0.0));
        let mut knot_specs = Vec::with_capacity(t.knots.len());
        for (i, k) in t.knots.iter().enumerate() {
            let (law_name, event) = split_event(&k.reference).unwrap_or(("", ""));
            if Some(law_name) == skip {
                continue;
            }
            let law = laws.iter().position(|l| l.name == law_name);
            let r = events.iter().find_map(|tr| match (*tr, event) {
                (Transition::Puncture { law: l, r_mm }, "puncture")
                | (Transition::End { law: l, r_mm }, "end")
                    if Some(l) == law =>
                {
                    Some(r_mm)
                }
                _ => None,
            });
            let r = r.ok_or_else(|| {
                err(
                    format!("knots[{i}].reference"),
                    format!("`{}` never happens in the profile", k.reference),
                )
            })?;
            let (layer, side) = split_event(&k.anatomy).unwrap_or(("", ""));
            let index = stack.index_of(layer);
            let l = index.map(|i| &stack.layers[i]);
            let d = match (l, side) {
                (Some(l), "top") => l.top_mm,
                (Some(l), "bottom") => l.bottom_mm(),
                _ => {
                    return Err(err(
                        format!("knots[{i}].anatomy"),
                        format!("`{}` is not a boundary of the stack", k.anatomy),
                    ));
                }
            };
            let &(d0, r0) = knots.last().unwrap_or(&(0.0, 0.0));
            if d <= d0 || r <= r0 {
                return Err(err(
                    format!("knots[{i}]"),
                    "knots must be strictly deeper than the one before, in both coordinates".into(),
                ));
            }
            knots.push((d, r));
            knot_specs.push(KnotSpec {
                r_mm: r,
                layer: index.unwrap_or(0),
                bottom: side == "bottom",
            });
        }
        let map = DepthMap {
            knots,
            tail_slope: 1.0 / stack.scale_factor,
        };
        Ok(Self {
            laws,
            map,
            naming: Naming::ByStack,
            knot_specs,
        })
    }

    /// Every transition of a straight advance through the whole profile.
    pub fn transitions(&self) -> Vec<Transition> {
        transitions(&self.laws)
    }

    /// The index of the law of this name.
    pub fn law_index(&self, name: &str) -> Option<usize> {
        self.laws.iter().position(|l| l.name == name)
    }
}

/// Every transition of a straight advance through `laws`, to 100 m (or an impenetrable law).
fn transitions(laws: &[ForceLaw]) -> Vec<Transition> {
    let mut out = Vec::new();
    Cursor::default().advance(laws, 1e5, |t| out.push(t));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patient::{Patient, ScaledStack};

    fn reference() -> Profile {
        Profile::reference(&Params::builtin().holton)
    }

    fn at(events: &[Transition], want_law: usize, puncture: bool) -> f64 {
        events
            .iter()
            .find_map(|t| match *t {
                Transition::Puncture { law, r_mm } if puncture && law == want_law => Some(r_mm),
                Transition::End { law, r_mm } if !puncture && law == want_law => Some(r_mm),
                _ => None,
            })
            .unwrap()
    }

    #[test]
    fn reference_transitions_match_appendix_a1_11() {
        let p = reference();
        let ev = p.transitions();
        // Skin perforated near 13.92 mm (A1.11) at MSf 6.0372 N.
        let skin = at(&ev, 0, true);
        assert!((skin - 13.92).abs() < 0.05, "skin puncture at {skin}");
        // Muscle perforated, interspinous ligament reached near 19.22 mm.
        let muscle = at(&ev, 1, true);
        assert!(
            (19.2..=19.4).contains(&muscle),
            "muscle puncture at {muscle}"
        );
        // The interspinous ligament lasts 18 mm after its puncture; the flavum 7.4 mm.
        assert!((at(&ev, 2, false) - at(&ev, 2, true) - 18.0).abs() < 1e-9);
        assert!((at(&ev, 3, false) - at(&ev, 3, true) - 7.4).abs() < 1e-9);
        // The epidural space is punctured on contact (its MSf is below its c0).
        assert_eq!(at(&ev, 4, true), at(&ev, 3, false));
        // Bone is never punctured.
        assert!(
            !ev.iter()
                .any(|t| matches!(t, Transition::Puncture { law: 5, .. }))
        );
    }

    #[test]
    fn advancing_in_small_steps_finds_the_same_transitions_as_one_step() {
        let p = reference();
        let whole = p.transitions();
        let mut stepped = Vec::new();
        let mut c = Cursor::default();
        let mut r = 0.0;
        while r < 80.0 {
            r += 0.37;
            c.advance(&p.laws, r, |t| stepped.push(t));
        }
        assert_eq!(whole.len(), stepped.len());
        for (a, b) in whole.iter().zip(&stepped) {
            let (Transition::Puncture { r_mm: x, .. } | Transition::End { r_mm: x, .. }) = *a;
            let (Transition::Puncture { r_mm: y, .. } | Transition::End { r_mm: y, .. }) = *b;
            assert!((x - y).abs() < 1e-9, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn the_depth_map_is_monotone_and_invertible() {
        let params = Params::builtin();
        let stack =
            ScaledStack::for_patient(&params.stack, &Patient::new(119.5, 1.56, 34.0).unwrap());
        let p = Profile::training(&params, &stack).unwrap();
        let mut last = f64::NEG_INFINITY;
        for i in 0..2000 {
            let d = i as f64 * 0.1 - 5.0;
            let r = p.map.to_reference(d);
            assert!(r > last);
            assert!((p.map.to_depth(r) - d).abs() < 1e-9);
            last = r;
        }
    }

    #[test]
    fn training_profile_puts_transitions_on_the_stack_boundaries() {
        let params = Params::builtin();
        let stack =
            ScaledStack::for_patient(&params.stack, &Patient::new(58.2, 1.72, 19.0).unwrap());
        let p = Profile::training(&params, &stack).unwrap();
        let ev = p.transitions();
        let depth = |law: &str, puncture: bool| {
            p.map.to_depth(at(&ev, p.law_index(law).unwrap(), puncture))
        };
        let bottom = |layer: &str| stack.layers[stack.index_of(layer).unwrap()].bottom_mm();
        assert!((depth("skin", true) - bottom("skin")).abs() < 1e-9);
        assert!((depth("ligamentum_flavum", false) - stack.dse_mm()).abs() < 1e-9);
        assert!((depth("epidural_space", false) - bottom("epidural_space")).abs() < 1e-9);
    }

    #[test]
    fn training_flavum_starts_where_the_interspinous_ligament_ends() {
        let params = Params::builtin();
        let stack = ScaledStack::new(&params.stack, 1.0);
        let p = Profile::training(&params, &stack).unwrap();
        let lf = &p.laws[p.law_index("ligamentum_flavum").unwrap()];
        assert!((lf.c0_n - 7.467).abs() < 1e-9, "{}", lf.c0_n);
        // The reference keeps the literal table.
        assert_eq!(reference().laws[3].c0_n, 4.533);
    }
}
