//! One servo tick of the force model: from the needle's pose and velocity to the tissue's force,
//! the syringe's pressure, the angles and the events of that tick.
//!
//! What the tick must never do: allocate, fail, or return a non-finite force. Everything it needs
//! is sized when the [`Model`] is built; bad input is flagged and answered with zero force.
//!
//! How the needle's motion is read (section 5.2.2): the first point where the tip crosses the skin
//! (the plane `z = 0` of the patient frame, see [`crate::angles`]) is the entry, the needle's
//! direction there is the insertion axis, and depth is the distance along that axis. A track is
//! the cut the needle has made since it entered; it ends when the tip leaves the skin, so the next
//! entry, here or elsewhere, is a fresh puncture.
//!
//! The axial force (positive resists insertion) in each situation:
//! - advancing at the cutting front: the acting law, eq. (3) before the layer's puncture, eq. (4)
//!   after, walked by the [`Cursor`];
//! - backing off a layer not yet punctured: the tissue unloads elastically along eq. (3);
//! - backing off a cut front by less than `retraction_zone_mm`: the front's force fades out;
//! - anywhere else in the track (withdrawing, or re-advancing along it): only the shaft's friction,
//!   opposing the motion, from table 18's punctured friction of every layer the shaft is in. No
//!   layer is punctured twice and withdrawal never punctures one.
//!
//! Added to it: velocity damping (table 18's damping), and the needle's bending (eq. (5), relative
//! to the needle the tables were measured with). Beside it: the restriction spring of section
//! 5.2.3 that holds the punctured needle to its line, and friction on the skin before puncture.

use nalgebra::Vector3;

use crate::angles::NeedleAngles;
use crate::bone::BoneProxy;
use crate::needle::{Bending, Needle};
use crate::params::{Params, PressureDynamics, Properties, Tuning};
use crate::patient::ScaledStack;
use crate::pressure::{FalseLor, Gauge, SessionPressures};
use crate::profile::{Cursor, DepthMap, Naming, Profile, Stage, Transition};
use crate::soft::{EXTRA_TISSUES, EXTRA_TISSUES_LIKE, MAX_PATH_LAYERS, PathLayers, Tissue};
use crate::spine::Spine;

/// The influence of each tissue property on its force term, each in 0..1 (section 6.1's sliders).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Influences {
    /// The restriction spring.
    pub stiffness: f64,
    /// The velocity damping.
    pub damping: f64,
    /// Friction on the skin before puncture, at rest.
    pub static_friction: f64,
    /// Friction on the skin before puncture, moving.
    pub dynamic_friction: f64,
    /// How much of each layer's pop (the fall from MSf to eq. (4)) is kept.
    pub pop_through: f64,
    /// Shaft friction in the track, slow.
    pub punctured_static_friction: f64,
    /// Shaft friction in the track, moving.
    pub punctured_dynamic_friction: f64,
    /// The bending term.
    pub bending: f64,
}

impl Default for Influences {
    fn default() -> Self {
        Self {
            stiffness: 1.0,
            damping: 1.0,
            static_friction: 1.0,
            dynamic_friction: 1.0,
            pop_through: 1.0,
            punctured_static_friction: 1.0,
            punctured_dynamic_friction: 1.0,
            bending: 1.0,
        }
    }
}

impl Influences {
    fn fields(&self) -> [(&'static str, f64); 8] {
        [
            ("stiffness", self.stiffness),
            ("damping", self.damping),
            ("static_friction", self.static_friction),
            ("dynamic_friction", self.dynamic_friction),
            ("pop_through", self.pop_through),
            ("punctured_static_friction", self.punctured_static_friction),
            (
                "punctured_dynamic_friction",
                self.punctured_dynamic_friction,
            ),
            ("bending", self.bending),
        ]
    }

    /// The first influence outside 0..1, if any.
    pub fn check(&self) -> Result<(), ModelError> {
        match self
            .fields()
            .into_iter()
            .find(|(_, v)| !(0.0..=1.0).contains(v))
        {
            Some((name, value)) => Err(ModelError::Influence { name, value }),
            None => Ok(()),
        }
    }
}

/// Which terms beyond eqs. (3)/(4) are on. The reference curve switches them all off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Terms {
    /// Velocity damping.
    pub damping: bool,
    /// The bending term of eq. (5).
    pub bending: bool,
    /// The restriction spring and friction on the skin.
    pub lateral: bool,
    /// Shaft friction in the track.
    pub shaft_friction: bool,
}

impl Terms {
    /// Everything on: the trainer.
    pub const ALL: Self = Self {
        damping: true,
        bending: true,
        lateral: true,
        shaft_friction: true,
    };
    /// Eqs. (3)/(4) alone: the thesis's reference curves.
    pub const NONE: Self = Self {
        damping: false,
        bending: false,
        lateral: false,
        shaft_friction: false,
    };
}

/// What a model is built with, besides its parameters and profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConfig {
    /// The needle in use.
    pub needle: Needle,
    /// The sliders.
    pub influences: Influences,
    /// Which terms are on.
    pub terms: Terms,
    /// The session's seed for the pressure draws.
    pub seed: u64,
    /// Whether the session has a false loss of resistance.
    pub false_lor: bool,
    /// The device's maximum stable stiffness; the restriction spring stays below it, N/mm.
    pub max_stable_stiffness_n_per_mm: f64,
}

/// A model that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// An influence is outside 0..1.
    #[error("influence `{name}` is {value}; it must be within 0..1")]
    Influence {
        /// The influence's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The device's stiffness is not a positive number.
    #[error("maximum stable stiffness {0} N/mm must be a finite number above 0")]
    Stiffness(f64),
    /// No law, or more laws than the event mask can hold.
    #[error("the profile has {0} laws; 1 to 32 are supported")]
    TooManyLaws(usize),
    /// The stack, properties and pressures do not describe the same layers.
    #[error(
        "the stack has {stack} layers but the properties {properties} and the pressures {pressures}"
    )]
    StackMismatch {
        /// Layers in the stack.
        stack: usize,
        /// Rows of properties.
        properties: usize,
        /// Rows of pressures.
        pressures: usize,
    },
}

/// One tick's input: the needle as the device reports it, in the patient frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelInput {
    /// Time since the previous tick, s.
    pub dt_s: f64,
    /// The needle tip's position, mm.
    pub tip_mm: Vector3<f64>,
    /// The needle's direction from hub to tip (any length but zero).
    pub direction: Vector3<f64>,
    /// The tip's velocity, mm/s.
    pub velocity_mm_s: Vector3<f64>,
    /// Whether the saline syringe is on the needle.
    pub syringe_fitted: bool,
    /// Whether its plunger is pressed.
    pub plunger_pressed: bool,
}

/// The axial force and its parts, N; positive resists insertion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceComponents {
    /// Eq. (3): the stiffness force of a layer not yet punctured.
    pub stiffness_n: f64,
    /// Eq. (4): friction and cutting at the front of a punctured layer.
    pub cutting_friction_n: f64,
    /// Friction of the shaft in the track (signed: opposes the motion).
    pub shaft_friction_n: f64,
    /// Velocity damping (signed).
    pub damping_n: f64,
    /// Eq. (5)'s bending term (opposes the motion).
    pub bending_n: f64,
    /// Their sum.
    pub axial_n: f64,
}

/// Events of one tick, as bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Events(pub u32);

impl Events {
    /// The tip touched the skin: a new track began.
    pub const CONTACT: u32 = 1 << 0;
    /// A law was punctured (see [`ModelOutput::punctured_laws`]).
    pub const PUNCTURE: u32 = 1 << 1;
    /// The tip reached a layer it had not reached on this track.
    pub const ENTERED_LAYER: u32 = 1 << 2;
    /// The tip entered the epidural space: the loss of resistance.
    pub const LOSS_OF_RESISTANCE: u32 = 1 << 3;
    /// The dura was punctured.
    pub const DURAL_PUNCTURE: u32 = 1 << 4;
    /// The tip met bone.
    pub const BONE_CONTACT: u32 = 1 << 5;
    /// The tip entered the false loss-of-resistance pocket.
    pub const FALSE_LOR: u32 = 1 << 6;
    /// The tip left the skin: the track ended.
    pub const EXIT: u32 = 1 << 7;

    /// Whether `bit` is set.
    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }
}

/// Problems the tick handled, as bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags(pub u32);

impl Flags {
    /// The input had a non-finite number or a zero direction: zero force, state kept.
    pub const INVALID_INPUT: u32 = 1 << 0;
    /// A force came out non-finite and was replaced by zero.
    pub const NONFINITE_OUTPUT: u32 = 1 << 1;

    /// Whether `bit` is set.
    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }
}

/// One tick's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelOutput {
    /// Model time: the sum of every valid tick's `dt_s`, s.
    pub t_s: f64,
    /// Whether the tip is under the skin (a track exists).
    pub in_tissue: bool,
    /// Depth along the insertion axis from the entry, mm (0 outside).
    pub depth_mm: f64,
    /// The insertion axis (unit, into the body) the depth is measured along; zero outside.
    pub axis: Vector3<f64>,
    /// Velocity along the insertion axis, mm/s (positive inwards).
    pub axial_velocity_mm_s: f64,
    /// The deepest depth reached on this track, mm.
    pub front_mm: f64,
    /// The layer at the tip: an index for [`Model::layer_name`]; `None` outside.
    pub layer: Option<usize>,
    /// Where that layer begins along the track's path (the stack's depth on the midline), mm.
    pub layer_top_mm: f64,
    /// The acting law's stage at the tip.
    pub stage: Stage,
    /// Index of the law at the cutting front.
    pub law: usize,
    /// How many laws this track has punctured.
    pub punctured_count: u32,
    /// Laws punctured during this tick, one bit per law index.
    pub punctured_laws: u32,
    /// The axial force and its parts.
    pub force: ForceComponents,
    /// The restriction spring's force, N.
    pub restriction_n: Vector3<f64>,
    /// Friction of the tip on the skin before puncture, N.
    pub skin_friction_n: Vector3<f64>,
    /// Bone's force on the needle: the proxy's spring and the impact transient, N (zero off bone).
    pub bone_n: Vector3<f64>,
    /// The piece of bone the needle's tip rests on (an index into the spine's pieces), if any.
    pub bone_piece: Option<usize>,
    /// The needle's tip as drawn and as the tissue is cut: the device's tip, or where bone stops
    /// it (the proxy), mm.
    pub tip_mm: Vector3<f64>,
    /// The total force of the tissue and bone on the needle, N, in the patient frame.
    pub force_n: Vector3<f64>,
    /// The saline pressure the tissue at the tip opposes, kPa.
    pub tissue_pressure_kpa: f64,
    /// The syringe gauge's reading, kPa.
    pub pressure_kpa: f64,
    /// The needle's unit direction (hub to tip); [`ModelOutput::angles`] derives the angles.
    pub direction: Vector3<f64>,
    /// This tick's events.
    pub events: Events,
    /// Problems handled this tick.
    pub flags: Flags,
}

impl ModelOutput {
    /// The needle's vertical and horizontal angles (derived on demand: the tick itself has no
    /// use for them).
    pub fn angles(&self) -> NeedleAngles {
        if self.direction == Vector3::zeros() {
            NeedleAngles::default()
        } else {
            NeedleAngles::of(&self.direction)
        }
    }
}

/// The state of one track, from entry to exit.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    entry_mm: Vector3<f64>,
    axis: Vector3<f64>,
    cursor: Cursor,
    /// Needle depth where the acting law was first contacted.
    contact_mm: f64,
    /// Deepest needle depth reached.
    front_mm: f64,
    /// Where the shaft's friction is anchored (stick-slip), needle depth.
    stick_mm: f64,
    deepest_layer: Option<usize>,
    /// Needle depth of the skin's puncture, once punctured.
    skin_puncture_mm: Option<f64>,
    punctured_count: u32,
    false_lor_entered_s: Option<f64>,
}

impl Track {
    fn new(entry_mm: Vector3<f64>, axis: Vector3<f64>) -> Self {
        Self {
            entry_mm,
            axis,
            cursor: Cursor::default(),
            contact_mm: 0.0,
            front_mm: 0.0,
            stick_mm: 0.0,
            deepest_layer: None,
            skin_puncture_mm: None,
            punctured_count: 0,
            false_lor_entered_s: None,
        }
    }
}

/// The layer a paramedian path does not cross.
const INTERSPINOUS: &str = "interspinous_ligament";

/// The needle must point into the body by more than this cosine to enter (about 84 degrees
/// from the skin's normal at most).
const MIN_ENTRY_COSINE: f64 = 0.1;
/// The cosine of the largest turn of the needle in one tick that still pivots the track (about
/// 30 degrees: a hand turns a needle by well under a degree a millisecond).
const REDIRECT_MAX_COSINE: f64 = 0.866;
/// The tip must come this far back out of the skin to end the track, mm (so that a tip resting
/// on the surface does not flicker between entering and leaving).
const EXIT_HYSTERESIS_MM: f64 = 0.3;
/// The restriction spring engages over this depth past the skin's puncture, mm.
const RESTRICTION_ENGAGE_MM: f64 = 1.0;
/// The axial force's slope where the model itself shapes it (retraction, stick-slip) is kept at
/// or below this multiple of the device's stable stiffness: the force map renders about half the
/// model's force at small forces (its gain at zero is 0.5 on a Touch), so the rendered slope stays
/// within the device's stable stiffness.
const SLOPE_PER_STABLE_STIFFNESS: f64 = 2.0;
/// Velocity damping never exceeds this, N (a flick of the stylus must not slam the hand).
const MAX_DAMPING_N: f64 = 5.0;

/// Per-layer values the tick reads: the stack's layers, or with a spine the tissues along the
/// track's path in the order met. Laid out when the model is built and again (in place, within
/// the capacity it was built with) when a track's path is cast.
#[derive(Debug, Clone, PartialEq)]
struct LayerTable {
    /// Each entry's tissue: a stack layer's index, or an extra tissue's after them.
    tissue: Vec<Tissue>,
    top_mm: Vec<f64>,
    /// The last entry's bottom, mm.
    end_mm: f64,
    properties: Vec<Properties>,
    /// Shaft friction at each layer's top, slow and moving, N.
    friction_at_top_n: Vec<(f64, f64)>,
    /// Shaft friction per mm inside each layer, slow and moving, N/mm.
    friction_per_mm: Vec<(f64, f64)>,
}

impl LayerTable {
    fn with_capacity(n: usize) -> Self {
        Self {
            tissue: Vec::with_capacity(n),
            top_mm: Vec::with_capacity(n),
            end_mm: 0.0,
            properties: Vec::with_capacity(n),
            friction_at_top_n: Vec::with_capacity(n),
            friction_per_mm: Vec::with_capacity(n),
        }
    }

    /// Lays the table out on `entries` (tissue, top), ending at `end_mm`. No allocation within
    /// the capacity.
    fn fill(
        &mut self,
        entries: impl Iterator<Item = (Tissue, f64)>,
        end_mm: f64,
        properties: &[Properties],
    ) {
        self.tissue.clear();
        self.top_mm.clear();
        self.properties.clear();
        for (tissue, top) in entries.take(self.tissue.capacity()) {
            self.tissue.push(tissue);
            self.top_mm.push(top);
            self.properties.push(properties[tissue]);
        }
        self.end_mm = end_mm;
        let n = self.tissue.len();
        self.friction_at_top_n.resize(n, (0.0, 0.0));
        self.friction_per_mm.resize(n, (0.0, 0.0));
    }

    fn thickness_mm(&self, i: usize) -> f64 {
        self.top_mm.get(i + 1).unwrap_or(&self.end_mm) - self.top_mm[i]
    }
}

/// What a model with a spine keeps for its tracks' paths (the `soft` module): the soft tissue
/// along each track is cast through the anatomy, and the laws act on that sequence.
#[derive(Debug, Clone, PartialEq)]
struct Paths {
    /// The profiles a track may follow: every law, and without the interspinous ligament's (a
    /// path that does not cross it, like the paramedian approach).
    variants: [Profile; 2],
    /// Each variant's dura and bone laws.
    dura_law: [Option<usize>; 2],
    bone_law: [Option<usize>; 2],
    /// The interspinous ligament's stack index.
    interspinous: Option<usize>,
    /// Whether the second variant is its own (else it is the whole profile again).
    has_variant: bool,
    /// The current track's path, the variant it follows and its map.
    path: PathLayers,
    variant: usize,
    map: DepthMap,
    /// The axis the current path was cast along.
    cast_axis: Vector3<f64>,
    /// How far the path is cast, mm.
    length_mm: f64,
}

/// A path is cast again when the needle has turned by more than this from the last cast (about
/// 2 degrees; ours: a redirect a hand makes on purpose, not tremor).
const RECAST_COSINE: f64 = 0.9994;
/// A path crossing less of the interspinous ligament than this follows the profile without it,
/// mm (ours: a ligament grazed for a millimetre or two cannot be felt as a layer of its own, and
/// squeezing its law into that would be a wall).
const MIN_INTERSPINOUS_MM: f64 = 2.0;

/// The force model of one session: a patient, a profile, a needle, a seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    profile: Profile,
    stack: ScaledStack,
    layers: LayerTable,
    pressures: SessionPressures,
    tuning: Tuning,
    pressure_dynamics: PressureDynamics,
    bending: Bending,
    config: ModelConfig,
    epidural_layer: Option<usize>,
    dura_law: Option<usize>,
    bone_law: Option<usize>,
    restriction_max_n_per_mm: f64,
    t_s: f64,
    gauge: Gauge,
    track: Option<Track>,
    /// Whether the tip was outside the skin at the last valid tick: a track begins only when it
    /// crosses in.
    tip_above_skin: bool,
    /// The spine's bone, where the session has one, and the proxy that stops on it.
    spine: Option<Spine>,
    /// The tracks' paths through the spine's soft tissue, with the spine.
    paths: Option<Box<Paths>>,
    /// The trainer's profile without the interspinous ligament's law, for paths that miss it.
    without_interspinous: Option<Profile>,
    /// The stack row an extra tissue takes its pressure and its place in the laws from.
    extra_row: usize,
    /// Each tissue's properties (table 18): the stack's rows, then the extra tissues'.
    tissue_properties: Vec<Properties>,
    /// The false loss of resistance's pocket centre on the current track, needle depth, mm.
    false_lor_centre_mm: Option<f64>,
    bone: BoneProxy,
    /// How far short of the proxy the tissue is cut, along the axis, while it rests on bone and
    /// just after, mm.
    tissue_hold_mm: f64,
}

impl Model {
    /// A model for `stack` with `profile`.
    pub fn new(
        params: &Params,
        profile: Profile,
        stack: ScaledStack,
        config: ModelConfig,
    ) -> Result<Self, ModelError> {
        config.influences.check()?;
        let k = config.max_stable_stiffness_n_per_mm;
        if !(k.is_finite() && k > 0.0) {
            return Err(ModelError::Stiffness(k));
        }
        if profile.laws.is_empty() || profile.laws.len() > 32 {
            return Err(ModelError::TooManyLaws(profile.laws.len()));
        }
        let n = stack.layers.len();
        if n == 0 || params.properties.len() != n || params.pressures.len() != n {
            return Err(ModelError::StackMismatch {
                stack: n,
                properties: params.properties.len(),
                pressures: params.pressures.len(),
            });
        }
        let mut tissue_properties: Vec<Properties> =
            params.properties.iter().map(|r| r.properties).collect();
        let like = stack.index_of(EXTRA_TISSUES_LIKE).unwrap_or(0);
        let like_properties = tissue_properties[like];
        tissue_properties.extend(EXTRA_TISSUES.iter().map(|_| like_properties));
        let mut layers = LayerTable::with_capacity(n.max(MAX_PATH_LAYERS));
        layers.fill(
            stack.layers.iter().map(|l| l.top_mm).enumerate(),
            stack.layers.last().map_or(0.0, |l| l.bottom_mm()),
            &tissue_properties,
        );
        let pressures = SessionPressures::draw(params, &stack, config.seed, config.false_lor);
        let false_lor_centre_mm = pressures.false_lor.map(|f| f.centre_mm);
        // The trainer's profile (its knots are put on a stack) has a variant for paths that miss
        // the interspinous ligament; it is built from the same files, so it builds when the
        // profile did (if it did not, such paths keep the whole profile).
        let without_interspinous = (profile.naming == Naming::ByStack
            && !profile.knot_specs.is_empty()
            && profile.law_index(INTERSPINOUS).is_some())
        .then(|| Profile::training_without(params, &stack, Some(INTERSPINOUS)).ok())
        .flatten();
        let mut model = Self {
            epidural_layer: stack.index_of(crate::params::EPIDURAL_SPACE),
            dura_law: profile.law_index("dura_mater"),
            bone_law: profile.law_index("bone"),
            restriction_max_n_per_mm: params.training.tuning.restriction_stiffness_fraction * k,
            bending: Bending::new(&params.needles, &config.needle),
            tuning: params.training.tuning,
            pressure_dynamics: params.training.pressure,
            profile,
            stack,
            layers,
            pressures,
            config,
            t_s: 0.0,
            gauge: Gauge::default(),
            track: None,
            tip_above_skin: false,
            spine: None,
            paths: None,
            false_lor_centre_mm,
            without_interspinous,
            extra_row: like,
            tissue_properties,
            bone: BoneProxy::default(),
            tissue_hold_mm: 0.0,
        };
        model.lay_out_friction();
        Ok(model)
    }

    /// The trainer's model for a patient's stack: the training profile, every term on.
    pub fn training(
        params: &Params,
        stack: ScaledStack,
        config: ModelConfig,
    ) -> Result<Self, TrainingError> {
        let profile = Profile::training(params, &stack)?;
        Ok(Self::new(params, profile, stack, config)?)
    }

    /// The same model with the spine's bone felt wherever the needle meets it (docs/spine.md): a
    /// proxy holds the tip on the bone's surface.
    ///
    /// With the trainer's profile, the soft tissue comes from the needle's path too: each track
    /// casts its path through the spine's soft tissue when it starts and again when the needle
    /// turns, and the laws act on the tissues met, at their depths along it.
    pub fn with_spine(mut self, spine: Spine) -> Self {
        if self.profile.naming == Naming::ByStack && !self.profile.knot_specs.is_empty() {
            let full = self.profile.clone();
            let without = self
                .without_interspinous
                .clone()
                .unwrap_or_else(|| full.clone());
            let mut map = full.map.clone();
            map.reserve(full.knot_specs.len() + 2);
            let bottom = self.stack.layers.last().map_or(0.0, |l| l.bottom_mm());
            self.paths = Some(Box::new(Paths {
                dura_law: [
                    full.law_index("dura_mater"),
                    without.law_index("dura_mater"),
                ],
                bone_law: [full.law_index("bone"), without.law_index("bone")],
                variants: [full, without],
                interspinous: self.stack.index_of(INTERSPINOUS),
                has_variant: self.without_interspinous.is_some(),
                path: PathLayers::default(),
                variant: 0,
                map,
                cast_axis: Vector3::zeros(),
                length_mm: 2.0 * bottom,
            }));
        }
        self.spine = Some(spine);
        self
    }

    /// The spine, where the model has one.
    pub fn spine(&self) -> Option<&Spine> {
        self.spine.as_ref()
    }

    /// The tissues along the current track's path, where the model casts paths (a spine and the
    /// trainer's profile) and a track exists.
    pub fn path(&self) -> Option<&PathLayers> {
        self.paths
            .as_deref()
            .filter(|_| self.track.is_some())
            .map(|p| &p.path)
    }

    /// Changes the sliders between ticks (no allocation).
    pub fn set_influences(&mut self, influences: Influences) -> Result<(), ModelError> {
        influences.check()?;
        self.config.influences = influences;
        self.lay_out_friction();
        Ok(())
    }

    /// The configuration in force.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The patient's stack.
    pub fn stack(&self) -> &ScaledStack {
        &self.stack
    }

    /// The profile.
    pub fn profile(&self) -> &Profile {
        &self.profile
    }

    /// The session's drawn pressures.
    pub fn pressures(&self) -> &SessionPressures {
        &self.pressures
    }

    /// The name of a layer as [`ModelOutput::layer`] gives it.
    pub fn layer_name(&self, layer: usize) -> &str {
        match self.profile.naming {
            Naming::ByLaw => self.profile.laws.get(layer).map_or("", |l| l.name.as_str()),
            Naming::ByStack => match self.stack.layers.get(layer) {
                Some(l) => l.name.as_str(),
                None => EXTRA_TISSUES
                    .get(layer - self.stack.layers.len())
                    .copied()
                    .unwrap_or(""),
            },
        }
    }

    fn lay_out_friction(&mut self) {
        let k = self.tuning.shaft_friction_n_per_mm;
        let inf = &self.config.influences;
        let mut at_top = (0.0, 0.0);
        for i in 0..self.layers.tissue.len() {
            let p = &self.layers.properties[i];
            let per_mm = (
                k * p.punctured_static_friction * inf.punctured_static_friction,
                k * p.punctured_dynamic_friction * inf.punctured_dynamic_friction,
            );
            self.layers.friction_at_top_n[i] = at_top;
            self.layers.friction_per_mm[i] = per_mm;
            let thickness_mm = self.layers.thickness_mm(i);
            at_top = (
                at_top.0 + per_mm.0 * thickness_mm,
                at_top.1 + per_mm.1 * thickness_mm,
            );
        }
    }

    /// The stack row of a tissue: its own, or for an extra tissue the layer it is like.
    fn row(&self, tissue: Tissue) -> usize {
        crate::soft::stack_row(self.stack.layers.len(), self.extra_row)(tissue)
    }

    /// Casts the track's path from `entry_mm` along `axis` through the spine's soft tissue and
    /// lays the tick's tables out on it: the tissues met, the map onto the laws, the shaft's
    /// friction and the false loss's pocket. A new track (`front_mm` none) also picks its
    /// profile; a turned one keeps its profile and the map of what it has already cut.
    /// Allocation-free. Does nothing without a spine.
    fn cast_path(&mut self, entry_mm: &Vector3<f64>, axis: &Vector3<f64>, front_mm: Option<f64>) {
        let (Some(spine), Some(paths)) = (&self.spine, self.paths.as_deref_mut()) else {
            return;
        };
        spine
            .soft()
            .cast(entry_mm, axis, paths.length_mm, &mut paths.path);
        paths.cast_axis = *axis;
        let path = paths.path;
        if front_mm.is_none() {
            let crossed = paths.interspinous.map_or(0.0, |i| path.total_mm(i));
            paths.variant = usize::from(paths.has_variant && crossed < MIN_INTERSPINOUS_MM);
        }
        let row = crate::soft::stack_row(self.stack.layers.len(), self.extra_row);
        let profile = &paths.variants[paths.variant];
        // A knot on a layer's bottom goes where the path first meets a tissue of a later row (its
        // top: of that row or later), so that absent tissues and the order of the laws hold.
        let knots = |shift: f64| {
            profile.knot_specs.iter().filter_map(move |k| {
                path.layers()
                    .iter()
                    .find(|l| {
                        let r = row(l.tissue);
                        if k.bottom { r > k.layer } else { r >= k.layer }
                    })
                    .map(|l| (l.top_mm + shift, k.r_mm))
            })
        };
        // A turned needle keeps what it has cut; what it has not yet cut keeps its thickness: the
        // new path's map beyond the front is moved so that the front's reference depth is where
        // the front is (a needle walked off a lamina into the window, its tip already past the
        // flavum's top, meets the whole flavum, not its law squeezed into what is left).
        let shift = match front_mm {
            None => 0.0,
            Some(front) => {
                let r_front = paths.map.to_reference(front);
                front - DepthMap::depth_on(knots(0.0), paths.map.tail_slope(), r_front)
            }
        };
        match front_mm {
            None => paths.map.set_knots(knots(0.0)),
            Some(front) => paths.map.set_knots_beyond(front, knots(shift)),
        }
        // The tissues not yet reached move with their laws when they move deeper (shallower,
        // the tissue as cast names them, a little ahead of the laws).
        let reached = front_mm.map_or(0.0, |front| front - shift);
        let deeper = shift.max(0.0);
        self.layers.fill(
            path.layers().iter().map(|l| {
                let moved = if l.top_mm > reached { deeper } else { 0.0 };
                (l.tissue, l.top_mm + moved)
            }),
            path.end_mm() + deeper,
            &self.tissue_properties,
        );
        self.false_lor_centre_mm = self.pressures.false_lor.and_then(|f| {
            let layer = &self.stack.layers[f.layer];
            let fraction = (f.centre_mm - layer.top_mm) / layer.thickness_mm;
            let i = path.layers().iter().position(|l| l.tissue == f.layer)?;
            Some(path.layers()[i].top_mm + fraction * path.thickness_mm(i))
        });
        self.lay_out_friction();
    }

    /// The stack layer at `depth_mm`.
    fn stack_layer(&self, depth_mm: f64) -> Option<usize> {
        if depth_mm < 0.0 {
            return None;
        }
        let below = self.layers.top_mm.partition_point(|top| *top <= depth_mm);
        below.checked_sub(1)
    }

    /// The shaft's friction magnitude with the tip at `depth_mm`, in stack layer `layer`, moving
    /// at `speed_mm_s`.
    fn shaft_friction_n(&self, depth_mm: f64, layer: Option<usize>, speed_mm_s: f64) -> f64 {
        let Some(i) = layer else {
            return 0.0;
        };
        let inside = depth_mm - self.layers.top_mm[i];
        let (s0, d0) = self.layers.friction_at_top_n[i];
        let (s1, d1) = self.layers.friction_per_mm[i];
        let (slow, moving) = (s0 + s1 * inside, d0 + d1 * inside);
        let blend = (speed_mm_s / self.tuning.stribeck_velocity_mm_s).min(1.0);
        slow + (moving - slow) * blend
    }

    /// One servo tick. Allocates nothing, never fails, always returns finite forces.
    pub fn step(&mut self, input: &ModelInput) -> ModelOutput {
        let valid = input.dt_s.is_finite()
            && input.dt_s >= 0.0
            && input.dt_s < 1.0
            && input.tip_mm.iter().all(|v| v.is_finite())
            && input.velocity_mm_s.iter().all(|v| v.is_finite())
            && input.direction.iter().all(|v| v.is_finite())
            && input.direction.norm() > 1e-9;
        if !valid {
            return ModelOutput {
                t_s: self.t_s,
                tip_mm: input.tip_mm,
                flags: Flags(Flags::INVALID_INPUT),
                pressure_kpa: self.gauge.kpa,
                ..ModelOutput::default()
            };
        }
        self.t_s += input.dt_s;
        let direction = input.direction.normalize();
        let mut events = 0u32;
        // Bone first: where it stops the tip, the tissue is cut at the proxy, not the device.
        let mut bone_n = Vector3::zeros();
        let mut bone_piece = None;
        let bone_input;
        let mut drawn_tip_mm = input.tip_mm;
        let input = match &self.spine {
            Some(spine) => {
                let k =
                    self.config.max_stable_stiffness_n_per_mm * spine.tuning().stiffness_fraction;
                let b = self.bone.step(
                    spine,
                    &input.tip_mm,
                    &input.velocity_mm_s,
                    &direction,
                    k,
                    self.t_s,
                    input.dt_s,
                );
                if b.impact {
                    events |= Events::BONE_CONTACT;
                }
                bone_n = b.spring_n + b.transient_n;
                bone_piece = b.piece;
                drawn_tip_mm = b.proxy_mm;
                // A tip resting on bone cuts no deeper: sliding down a sloping lamina must not
                // advance the cutting front through the layers (they lie over the bone). Off the
                // bone, the held depth is let go at the proxy's release speed.
                let mut tissue_tip = b.proxy_mm;
                match &self.track {
                    Some(track) => {
                        let past = ((tissue_tip - track.entry_mm).dot(&track.axis)
                            - track.front_mm)
                            .max(0.0);
                        let release = spine.tuning().release_speed_mm_s * input.dt_s;
                        self.tissue_hold_mm = if b.piece.is_some() {
                            past
                        } else {
                            past.min(self.tissue_hold_mm - release).max(0.0)
                        };
                        tissue_tip -= track.axis * self.tissue_hold_mm;
                    }
                    None => self.tissue_hold_mm = 0.0,
                }
                bone_input = ModelInput {
                    tip_mm: tissue_tip,
                    ..*input
                };
                &bone_input
            }
            None => input,
        };
        let mut out = ModelOutput {
            t_s: self.t_s,
            direction,
            tip_mm: drawn_tip_mm,
            bone_n,
            bone_piece,
            force_n: bone_n,
            ..ModelOutput::default()
        };
        let was_above = std::mem::replace(&mut self.tip_above_skin, input.tip_mm.z > 0.0);

        // A track begins when the tip crosses the skin from outside, with the needle pointing
        // into the body (a needle within about 6 degrees of the skin's plane glides over it).
        if self.track.is_none()
            && was_above
            && input.tip_mm.z <= 0.0
            && direction.z < -MIN_ENTRY_COSINE
        {
            let entry_mm = input.tip_mm - direction * (input.tip_mm.z / direction.z);
            self.track = Some(Track::new(entry_mm, direction));
            self.cast_path(&entry_mm, &direction, None);
            events |= Events::CONTACT;
        }
        let Some(mut track) = self.track else {
            self.gauge.step(
                &self.pressure_dynamics,
                input.dt_s,
                input.syringe_fitted,
                input.plunger_pressed,
                0.0,
            );
            out.pressure_kpa = self.gauge.kpa;
            out.events = Events(events);
            return out;
        };
        // A redirect pivots the track about its entry: the insertion axis follows the needle,
        // so the restriction spring holds the tip to the line the needle now lies on (a needle is
        // redirected by turning it, and the tissue resists the tip's moving off that line).
        // A turn of more than REDIRECT_MAX_DEG in one tick is a glitch, not a hand: ignored.
        if direction.dot(&track.axis) > REDIRECT_MAX_COSINE && direction.z < -MIN_ENTRY_COSINE {
            track.axis = direction;
        }
        // Turned by more than a small angle with the tip in soft tissue: the path ahead is cast
        // again along the new axis.
        if bone_piece.is_none()
            && let Some(p) = self.paths.as_deref()
            && track.axis.dot(&p.cast_axis) < RECAST_COSINE
        {
            self.cast_path(&track.entry_mm, &track.axis, Some(track.front_mm));
            track.deepest_layer = self.stack_layer(track.front_mm);
        }
        let raw_depth_mm = (input.tip_mm - track.entry_mm).dot(&track.axis);
        if raw_depth_mm < -EXIT_HYSTERESIS_MM {
            self.track = None;
            self.gauge.step(
                &self.pressure_dynamics,
                input.dt_s,
                input.syringe_fitted,
                input.plunger_pressed,
                0.0,
            );
            out.pressure_kpa = self.gauge.kpa;
            out.events = Events(events | Events::EXIT);
            return out;
        }
        // Just outside, within the hysteresis, the tip is taken to be at the skin.
        let depth_mm = raw_depth_mm.max(0.0);
        let v_axial = input.velocity_mm_s.dot(&track.axis);
        let (laws, map, dura, bone) = match self.paths.as_deref() {
            Some(p) => (
                &p.variants[p.variant].laws,
                &p.map,
                p.dura_law[p.variant],
                p.bone_law[p.variant],
            ),
            None => (
                &self.profile.laws,
                &self.profile.map,
                self.dura_law,
                self.bone_law,
            ),
        };
        let r_mm = map.to_reference(depth_mm);

        // Cut forward.
        let mut punctured = 0u32;
        if depth_mm > track.front_mm {
            let mut contact_r = None;
            let mut skin_r = None;
            track.cursor.advance(laws, r_mm, |t| match t {
                Transition::Puncture { law, r_mm } => {
                    punctured |= 1 << law;
                    events |= Events::PUNCTURE;
                    if law == 0 {
                        skin_r = Some(r_mm);
                    }
                    if Some(law) == dura {
                        events |= Events::DURAL_PUNCTURE;
                    }
                }
                Transition::End { law, r_mm } => {
                    contact_r = Some(r_mm);
                    if Some(law + 1) == bone {
                        events |= Events::BONE_CONTACT;
                    }
                }
            });
            if let Some(r) = contact_r {
                track.contact_mm = map.to_depth(r);
            }
            if let Some(r) = skin_r {
                track.skin_puncture_mm = Some(map.to_depth(r));
            }
            track.punctured_count += punctured.count_ones();
            track.front_mm = depth_mm;
        }

        // The tissue's axial force: the acting law near the front, the shaft's friction behind it.
        let t = &self.tuning;
        let cursor = track.cursor;
        let law = &laws[cursor.law];
        let stack_layer = self.stack_layer(depth_mm);
        let stiffness_limit =
            SLOPE_PER_STABLE_STIFFNESS * self.config.max_stable_stiffness_n_per_mm;
        let mut force = ForceComponents::default();
        let (edge_mm, edge_n, at_edge_stage) = match cursor.stage {
            Stage::Pre => (
                track.contact_mm,
                cursor.force_n(laws, cursor.contact_r_mm),
                Stage::Pre,
            ),
            Stage::Post => {
                let post = cursor.force_n(laws, cursor.front_r_mm);
                let pop = self.config.influences.pop_through;
                let front = if law.penetrable() {
                    law.max_stiffness_force_n - pop * (law.max_stiffness_force_n - post)
                } else {
                    post
                };
                (track.front_mm, front.max(0.0), Stage::Post)
            }
        };
        // Backing off the edge relieves its force over a distance long enough that the slope
        // stays renderable on the device.
        let zone_mm = t.retraction_zone_mm.max(edge_n / stiffness_limit);
        let w = if cursor.stage == Stage::Pre && depth_mm >= track.contact_mm {
            1.0
        } else {
            (1.0 - (edge_mm - depth_mm) / zone_mm).clamp(0.0, 1.0)
        };
        let front_n = if cursor.stage == Stage::Pre && depth_mm >= track.contact_mm {
            cursor.force_n(laws, r_mm) // a layer not yet punctured unloads elastically
        } else {
            w * edge_n
        };
        match cursor.stage {
            Stage::Pre => force.stiffness_n = front_n,
            Stage::Post => force.cutting_friction_n = front_n,
        }
        let at_tip_stage = if w > 0.0 { at_edge_stage } else { Stage::Post };
        // Shaft friction: position-based stick-slip (a spring to a stick point that slides once
        // the friction limit is reached), so that holding still holds and velocity noise
        // cannot make it chatter. At the front the stick point follows the tip.
        if w >= 1.0 || !self.config.terms.shaft_friction {
            track.stick_mm = depth_mm;
        } else {
            let limit = self.shaft_friction_n(depth_mm, stack_layer, v_axial.abs());
            let spring = stiffness_limit * (depth_mm - track.stick_mm);
            let f = spring.clamp(-limit, limit);
            if spring.abs() > limit {
                track.stick_mm = depth_mm - f / stiffness_limit;
            }
            force.shaft_friction_n = (1.0 - w) * f;
        }
        let tissue = stack_layer.map(|i| self.layers.tissue[i]);
        let layer = match self.profile.naming {
            Naming::ByLaw => Some(cursor.law),
            Naming::ByStack => tissue,
        };
        let props = stack_layer.map(|i| self.layers.properties[i]);
        let inf = self.config.influences;
        if self.config.terms.damping
            && let Some(p) = props
        {
            let b = p.damping * inf.damping * t.damping_max_n_s_per_mm;
            force.damping_n = (b * v_axial).clamp(-MAX_DAMPING_N, MAX_DAMPING_N);
        }
        if self.config.terms.bending {
            // Bending acts where the tip cuts, like eq. (4); a needle that bends less than the
            // reference one can relieve at most half of the front's force, never pull it in.
            let b = inf.bending * self.bending.force_n(depth_mm);
            force.bending_n = w * b.max(-0.5 * front_n);
        }
        force.axial_n = force.stiffness_n
            + force.cutting_friction_n
            + force.shaft_friction_n
            + force.damping_n
            + force.bending_n;

        // Lateral forces.
        let mut restriction = Vector3::zeros();
        let mut skin_friction = Vector3::zeros();
        if self.config.terms.lateral
            && let Some(p) = props
        {
            if let Some(skin_mm) = track.skin_puncture_mm {
                // The spring engages over the first millimetre past the skin's puncture.
                let engage = ((depth_mm - skin_mm) / RESTRICTION_ENGAGE_MM).clamp(0.0, 1.0);
                let proxy = track.entry_mm + track.axis * depth_mm;
                let k = engage * p.stiffness * inf.stiffness * self.restriction_max_n_per_mm;
                restriction = -(input.tip_mm - proxy) * k;
            } else {
                let v_lat = input.velocity_mm_s - track.axis * v_axial;
                let speed = v_lat.norm();
                if speed > 1e-9 {
                    let skin = &self.tissue_properties[0];
                    let blend = (speed / t.stribeck_velocity_mm_s).min(1.0);
                    let mu_s = inf.static_friction * skin.static_friction;
                    let mu = mu_s + (inf.dynamic_friction * skin.dynamic_friction - mu_s) * blend;
                    skin_friction = -v_lat / speed
                        * (mu
                            * force.axial_n.max(0.0)
                            * (speed / t.velocity_epsilon_mm_s).min(1.0));
                }
            }
        }

        // Layers reached (every one passed this tick, in order), and the pressure at the tip.
        if let Some(i) = stack_layer
            && depth_mm >= track.front_mm
        {
            let first = track.deepest_layer.map_or(0, |d| d + 1);
            if first <= i {
                events |= Events::ENTERED_LAYER;
                if self
                    .epidural_layer
                    .is_some_and(|e| self.layers.tissue[first..=i].contains(&e))
                {
                    events |= Events::LOSS_OF_RESISTANCE;
                }
                track.deepest_layer = Some(i);
            }
        }
        let mut tissue_kpa = tissue.map_or(0.0, |t| self.pressures.layer_kpa[self.row(t)]);
        if let Some(f) = self.pressures.false_lor
            && tissue == Some(f.layer)
            && let Some(centre_mm) = self.false_lor_centre_mm
        {
            if track.false_lor_entered_s.is_none()
                && f.contains(centre_mm, depth_mm)
                && depth_mm >= track.front_mm
            {
                track.false_lor_entered_s = Some(self.t_s);
                events |= Events::FALSE_LOR;
            }
            if let Some(t0) = track.false_lor_entered_s {
                tissue_kpa *= FalseLor::multiplier(&f, self.t_s - t0);
            }
        }
        self.gauge.step(
            &self.pressure_dynamics,
            input.dt_s,
            input.syringe_fitted,
            input.plunger_pressed,
            tissue_kpa,
        );

        let mut force_n = -track.axis * force.axial_n + restriction + skin_friction + bone_n;
        let mut flags = 0u32;
        if !(force_n.iter().all(|v| v.is_finite()) && force.axial_n.is_finite()) {
            force_n = Vector3::zeros();
            out.bone_n = Vector3::zeros();
            restriction = Vector3::zeros();
            skin_friction = Vector3::zeros();
            force = ForceComponents::default();
            flags |= Flags::NONFINITE_OUTPUT;
        }
        out.in_tissue = true;
        out.depth_mm = depth_mm;
        out.axis = track.axis;
        out.axial_velocity_mm_s = v_axial;
        out.front_mm = track.front_mm;
        out.layer = layer;
        out.layer_top_mm = stack_layer.map_or(0.0, |i| self.layers.top_mm[i]);
        out.stage = at_tip_stage;
        out.law = cursor.law;
        out.punctured_count = track.punctured_count;
        out.punctured_laws = punctured;
        out.force = force;
        out.restriction_n = restriction;
        out.skin_friction_n = skin_friction;
        out.force_n = force_n;
        out.tissue_pressure_kpa = tissue_kpa;
        out.pressure_kpa = self.gauge.kpa;
        out.events = Events(events);
        out.flags = Flags(flags);
        self.track = Some(track);
        out
    }
}

/// Building the trainer's model failed: its profile or its configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainingError {
    /// The training map could not be applied to this stack.
    #[error(transparent)]
    Profile(#[from] crate::params::ParamError),
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ModelError),
}
