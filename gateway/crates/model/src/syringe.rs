//! The loss-of-resistance syringe in the trainee's other hand: a 10 mL barrel of saline or air,
//! its plunger pushed by a device or by a simulated thumb, emptying through the needle into the
//! tissue at the tip. It owns the barrel's pressure and the plunger's force; it never touches a
//! device, a clock or a file, and [`Syringe::step`] allocates nothing and never fails (bad input is
//! clamped or ignored, flagged, and the force stays finite).
//!
//! The law (`assets/syringe/lor-syringe.toml` says where each number comes from):
//! - the barrel's pressure `p` (kPa, above atmospheric) comes from the plunger's travel and the
//!   contents: saline is incompressible and only the barrel's compliance gives; air is isothermal,
//!   `p_abs V = const` for the air in the barrel;
//! - the tissue at the tip holds up to its table 14 pressure `p_t` and beyond it takes the contents
//!   at `Q = (p - p_t) / (R_needle + R_tissue)`; nothing flows back out of tissue. `R_needle` is
//!   Poiseuille's for the needle's bore and the contents' viscosity, `R_tissue` the file's;
//! - the plunger's force on whatever pushes it is `p` times the plunger's area, along the
//!   syringe's axis, positive outwards (towards the thumb);
//! - the simulated thumb is a mass pressing with a muscle's force, `press * F_max`, falling
//!   linearly to zero at the thumb's top speed (a linear force-velocity relation).
//!
//! Each tick is cut into substeps of at most [`MAX_SUBSTEP_S`]; over a substep the outflow is
//! the exact exponential relaxation of the barrel's excess pressure through the resistance, so a
//! stiff barrel on a low resistance stays stable at any tick length.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::model::{Events, Model, ModelOutput};
use crate::params::{ParamError, check_non_negative, check_positive, parse_toml};

/// The barrel and its plunger (`[syringe]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarrelSpec {
    /// The syringe's nominal capacity, mL: how far the plunger can be drawn back.
    pub nominal_volume_ml: f64,
    /// The barrel's inner diameter, mm: the plunger's area.
    pub bore_mm: f64,
    /// What the syringe holds when it is fitted, mL.
    pub fill_ml: f64,
    /// What stays in front of the plunger when it is home, mL.
    pub dead_space_ml: f64,
    /// How much the barrel and stopper swell per kPa, mL/kPa: all that gives with saline.
    pub barrel_compliance_ml_per_kpa: f64,
    /// The plunger's mass, kg.
    pub plunger_mass_kg: f64,
    /// The stopper's viscous drag, N s/mm.
    pub plunger_damping_n_s_per_mm: f64,
}

/// The needle the syringe empties through (`[needle]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeedleBore {
    /// The needle's inner diameter, mm.
    pub inner_diameter_mm: f64,
    /// The length the contents flow through, mm.
    pub length_mm: f64,
}

/// The contents' constants (`[fluids]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fluids {
    /// Saline's viscosity, mPa s.
    pub saline_viscosity_mpa_s: f64,
    /// Air's viscosity, mPa s.
    pub air_viscosity_mpa_s: f64,
    /// The atmosphere's pressure, kPa: air's absolute pressure at rest.
    pub atmospheric_kpa: f64,
}

/// The simulated thumb (`[thumb]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThumbSpec {
    /// The thumb's mass moving with the plunger, kg.
    pub mass_kg: f64,
    /// Its force at a full press on a plunger that does not move, N.
    pub max_force_n: f64,
    /// The speed at which its force has fallen to zero, mm/s.
    pub max_speed_mm_s: f64,
}

/// What the loss of resistance must look like (`[targets]`), for the tests and the benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Targets {
    /// The smallest fall of the plunger's force on entering the epidural space, 0..1.
    pub true_lor_drop_min: f64,
    /// The smallest fall at a false loss of resistance, 0..1.
    pub false_lor_drop_min: f64,
    /// The largest fall at a false loss of resistance, 0..1.
    pub false_lor_drop_max: f64,
}

/// The syringe file (`assets/syringe/lor-syringe.toml`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyringeFile {
    /// Where the numbers come from.
    pub source: String,
    /// The barrel and plunger.
    pub syringe: BarrelSpec,
    /// The needle's bore.
    pub needle: NeedleBore,
    /// The contents' constants.
    pub fluids: Fluids,
    /// The simulated thumb.
    pub thumb: ThumbSpec,
    /// Each tissue's resistance to the contents beyond its pressure, kPa s/mL, by tissue name;
    /// [`FALSE_POCKET`] for a false loss of resistance's pocket.
    pub tissue_resistance_kpa_s_per_ml: BTreeMap<String, f64>,
    /// What the loss of resistance must look like.
    pub targets: Targets,
    /// The published source of each numeric field, by its dotted name.
    pub sources: BTreeMap<String, String>,
    /// Our own choices, by dotted field name, with the reason.
    pub ours: BTreeMap<String, String>,
}

/// The resistance table's entry for a false loss of resistance's pocket.
pub const FALSE_POCKET: &str = "false_pocket";

/// The file's path under the repository, as [`SyringeFile::builtin`] names it.
pub const SYRINGE_FILE: &str = "assets/syringe/lor-syringe.toml";

impl SyringeFile {
    /// The repository's own file, embedded at compile time.
    pub fn builtin() -> Self {
        #[allow(clippy::expect_used)]
        Self::parse(SYRINGE_FILE, Self::builtin_text())
            .expect("the embedded syringe file is valid (tested)")
    }

    /// The repository's file's text.
    pub fn builtin_text() -> &'static str {
        include_str!("../../../../assets/syringe/lor-syringe.toml")
    }

    /// Parses and checks the file: every number finite and in range, every numeric field cited
    /// under `[sources]` or `[ours]` (and only real fields there).
    pub fn parse(file: &str, text: &str) -> Result<Self, ParamError> {
        let f: SyringeFile = parse_toml((file, text))?;
        f.validate(file)?;
        Ok(f)
    }

    /// The file's scalar numeric fields with their dotted names.
    fn scalar_fields(&self) -> [(&'static str, f64); 18] {
        let s = &self.syringe;
        [
            ("syringe.nominal_volume_ml", s.nominal_volume_ml),
            ("syringe.bore_mm", s.bore_mm),
            ("syringe.fill_ml", s.fill_ml),
            ("syringe.dead_space_ml", s.dead_space_ml),
            (
                "syringe.barrel_compliance_ml_per_kpa",
                s.barrel_compliance_ml_per_kpa,
            ),
            ("syringe.plunger_mass_kg", s.plunger_mass_kg),
            (
                "syringe.plunger_damping_n_s_per_mm",
                s.plunger_damping_n_s_per_mm,
            ),
            ("needle.inner_diameter_mm", self.needle.inner_diameter_mm),
            ("needle.length_mm", self.needle.length_mm),
            (
                "fluids.saline_viscosity_mpa_s",
                self.fluids.saline_viscosity_mpa_s,
            ),
            (
                "fluids.air_viscosity_mpa_s",
                self.fluids.air_viscosity_mpa_s,
            ),
            ("fluids.atmospheric_kpa", self.fluids.atmospheric_kpa),
            ("thumb.mass_kg", self.thumb.mass_kg),
            ("thumb.max_force_n", self.thumb.max_force_n),
            ("thumb.max_speed_mm_s", self.thumb.max_speed_mm_s),
            ("targets.true_lor_drop_min", self.targets.true_lor_drop_min),
            (
                "targets.false_lor_drop_min",
                self.targets.false_lor_drop_min,
            ),
            (
                "targets.false_lor_drop_max",
                self.targets.false_lor_drop_max,
            ),
        ]
    }

    /// Every numeric field with its dotted name, as `[sources]` and `[ours]` cite them.
    pub fn numeric_fields(&self) -> Vec<(String, f64)> {
        let mut fields: Vec<(String, f64)> = self
            .scalar_fields()
            .iter()
            .map(|(n, v)| ((*n).to_owned(), *v))
            .collect();
        fields.extend(
            self.tissue_resistance_kpa_s_per_ml
                .iter()
                .map(|(n, v)| (format!("tissue_resistance_kpa_s_per_ml.{n}"), *v)),
        );
        fields
    }

    fn validate(&self, file: &str) -> Result<(), ParamError> {
        for (field, v) in self.scalar_fields() {
            if field.starts_with("targets.") {
                if !(0.0..=1.0).contains(&v) {
                    return Err(ParamError::new(
                        file,
                        field,
                        format!("{v} must be within 0..1"),
                    ));
                }
            } else if field == "syringe.plunger_damping_n_s_per_mm" {
                check_non_negative(file, field, v)?;
            } else {
                check_positive(file, field, v)?;
            }
        }
        let s = &self.syringe;
        if s.dead_space_ml >= s.fill_ml || s.fill_ml > s.nominal_volume_ml {
            return Err(ParamError::new(
                file,
                "syringe.fill_ml",
                format!(
                    "{} mL must be above the dead space ({} mL) and at most the nominal volume ({} mL)",
                    s.fill_ml, s.dead_space_ml, s.nominal_volume_ml
                ),
            ));
        }
        let t = &self.targets;
        if t.false_lor_drop_min > t.false_lor_drop_max {
            return Err(ParamError::new(
                file,
                "targets.false_lor_drop_min",
                "larger than false_lor_drop_max",
            ));
        }
        for (name, r) in &self.tissue_resistance_kpa_s_per_ml {
            let field = format!("tissue_resistance_kpa_s_per_ml.{name}");
            check_positive(file, &field, *r)?;
        }
        if !self
            .tissue_resistance_kpa_s_per_ml
            .contains_key(FALSE_POCKET)
        {
            return Err(ParamError::new(
                file,
                "tissue_resistance_kpa_s_per_ml",
                format!("no `{FALSE_POCKET}`: a false loss of resistance's pocket needs one"),
            ));
        }
        let fields = self.numeric_fields();
        for (name, _) in &fields {
            match (
                self.sources.contains_key(name),
                self.ours.contains_key(name),
            ) {
                (false, false) => {
                    return Err(ParamError::new(
                        file,
                        name.clone(),
                        "has neither a source under [sources] nor a reason under [ours]",
                    ));
                }
                (true, true) => {
                    return Err(ParamError::new(
                        file,
                        name.clone(),
                        "is under both [sources] and [ours]: say which it is",
                    ));
                }
                _ => {}
            }
        }
        for (table, map) in [("sources", &self.sources), ("ours", &self.ours)] {
            if let Some(stray) = map.keys().find(|k| !fields.iter().any(|(n, _)| n == *k)) {
                return Err(ParamError::new(
                    file,
                    format!("{table}.{stray}"),
                    "names no numeric field of this file",
                ));
            }
        }
        Ok(())
    }
}

/// What the barrel holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contents {
    /// Saline: stiff; only the barrel gives.
    Saline,
    /// Air: compresses isothermally, so the plunger bounces back when let go.
    Air,
}

/// A syringe that cannot be built as asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SyringeError {
    /// The fill is not a volume the barrel can hold.
    #[error(
        "a fill of {fill_ml} mL: must be a finite volume above the dead space ({dead_space_ml} mL) and at most the syringe's {nominal_ml} mL"
    )]
    Fill {
        /// The fill asked for, mL.
        fill_ml: f64,
        /// The barrel's dead space, mL.
        dead_space_ml: f64,
        /// The barrel's nominal volume, mL.
        nominal_ml: f64,
    },
    /// A tissue of the model has no resistance in the file.
    #[error(
        "the tissue `{name}` has no entry in {SYRINGE_FILE}'s [tissue_resistance_kpa_s_per_ml]"
    )]
    UnknownTissue {
        /// The tissue's name.
        name: String,
    },
    /// More tissues than the fixed table holds.
    #[error("{0} tissues: the resistance table holds at most {MAX_TISSUES}")]
    TooManyTissues(usize),
}

/// What pushes the plunger this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// A device holds the plunger: its travel into the barrel from where it was at the fill,
    /// mm (positive inwards), and its velocity, mm/s. The contents answer with a force.
    Device {
        /// Travel into the barrel from the fill position, mm.
        position_mm: f64,
        /// Velocity, mm/s, positive inwards.
        velocity_mm_s: f64,
    },
    /// The simulated thumb presses with `press` (0 = off the plunger, 1 = a full press).
    Thumb {
        /// The commanded press, 0..1.
        press: f64,
    },
    /// A haptic device holds the plunger through a virtual coupling (a spring and a damper from
    /// the device's travel to the plunger's, Colgate 1995): saline is far stiffer than any
    /// device renders, so the plunger moves under the coupling's force against the contents, and
    /// the device is sent the coupling's force back ([`SyringeOutput::device_force_n`]). A
    /// device behind the plunger (travel less than the plunger's) lets go of it: a thumb pushes,
    /// it does not pull.
    Coupled {
        /// The device's travel into the barrel from where it was at the fill, mm.
        position_mm: f64,
        /// Its velocity, mm/s, positive inwards.
        velocity_mm_s: f64,
        /// The coupling's stiffness, N/mm (at most the device's stable stiffness).
        stiffness_n_per_mm: f64,
        /// The coupling's damping, N s/mm.
        damping_n_s_per_mm: f64,
    },
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyringeInput {
    /// The tick's length, s.
    pub dt_s: f64,
    /// What pushes the plunger.
    pub drive: Drive,
    /// The pressure the tissue at the tip holds, kPa (0 with the tip outside the body).
    pub tissue_kpa: f64,
    /// The tissue's resistance beyond that pressure, kPa s/mL (0 outside: only the needle's).
    pub tissue_resistance_kpa_s_per_ml: f64,
}

/// Problems handled in a tick, one bit each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SyringeFlags(pub u32);

impl SyringeFlags {
    /// `dt_s` was not a finite positive number: the tick did nothing.
    pub const BAD_DT: u32 = 1;
    /// `dt_s` was longer than [`MAX_TICK_S`] and was shortened to it.
    pub const LONG_DT: u32 = 1 << 1;
    /// The drive was not finite: the plunger was left alone this tick.
    pub const BAD_DRIVE: u32 = 1 << 2;
    /// The press was outside 0..1, or the device's position outside the stroke: clamped.
    pub const CLAMPED_DRIVE: u32 = 1 << 3;
    /// The tissue's pressure or resistance was not usable: nothing flowed this tick.
    pub const BAD_TISSUE: u32 = 1 << 4;
    /// The state became non-finite and was put back as it was before the tick.
    pub const NONFINITE_STATE: u32 = 1 << 5;

    /// Whether `bit` is set.
    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }
}

/// One tick's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SyringeOutput {
    /// Syringe time: the sum of every valid tick's `dt_s`, s.
    pub t_s: f64,
    /// The barrel's pressure above atmospheric, kPa: what the gauge shows.
    pub pressure_kpa: f64,
    /// The contents' force on the plunger along the syringe's axis, N, positive outwards (what
    /// the thumb feels).
    pub force_n: f64,
    /// How fast that force grows per mm the plunger goes in, N/mm, at the present state (for a
    /// device's coupling: saline is far stiffer than a haptic device can render).
    pub stiffness_n_per_mm: f64,
    /// The plunger's travel into the barrel from the fill position, mm.
    pub plunger_mm: f64,
    /// The plunger's velocity, mm/s, positive inwards.
    pub plunger_velocity_mm_s: f64,
    /// Whether the plunger is against either end of its stroke.
    pub at_stop: bool,
    /// The rate the contents leave through the needle, mL/s (at the barrel's pressure).
    pub outflow_ml_s: f64,
    /// Everything that has left through the needle since the syringe was fitted, mL.
    pub injected_ml: f64,
    /// The space in front of the plunger, mL.
    pub barrel_ml: f64,
    /// The force for a coupled device to render, N, outwards along the syringe's axis (0 for
    /// the other drives, and while the device is off the plunger).
    pub device_force_n: f64,
    /// Problems handled this tick.
    pub flags: SyringeFlags,
}

/// The longest substep, s: 16 to a 1 kHz tick.
pub const MAX_SUBSTEP_S: f64 = 1.0 / 16_000.0;
/// The longest tick the syringe integrates; a longer one is shortened and flagged.
pub const MAX_TICK_S: f64 = 0.01;
/// The most tissues a [`Resistances`] table holds.
pub const MAX_TISSUES: usize = 32;

/// The state the physics moves.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    /// Plunger travel into the barrel from the fill position, mm.
    x_mm: f64,
    /// Plunger velocity, mm/s.
    v_mm_s: f64,
    /// Saline: the liquid's volume, mL. Air: the air's volume at atmospheric pressure, mL.
    amount_ml: f64,
    /// Everything that has left, mL.
    injected_ml: f64,
    /// Time, s.
    t_s: f64,
}

/// A fitted loss-of-resistance syringe.
#[derive(Debug, Clone, PartialEq)]
pub struct Syringe {
    /// What it holds.
    contents: Contents,
    /// The plunger's area, mm^2.
    area_mm2: f64,
    /// mL per mm of plunger travel.
    ml_per_mm: f64,
    /// N of plunger force per kPa.
    n_per_kpa: f64,
    /// The fill, mL: the space in front of the plunger at travel 0.
    fill_ml: f64,
    /// The space in front of a plunger that is home, mL.
    dead_ml: f64,
    /// Travel from the fill to home, mm.
    stroke_in_mm: f64,
    /// Travel from the fill back to the nominal volume, mm.
    stroke_out_mm: f64,
    /// The barrel's compliance, mL/kPa.
    barrel_ml_per_kpa: f64,
    /// The plunger's mass, kg.
    plunger_kg: f64,
    /// The stopper's drag, N s/mm.
    plunger_n_s_per_mm: f64,
    /// The needle's resistance to these contents, kPa s/mL.
    needle_kpa_s_per_ml: f64,
    /// The atmosphere, kPa.
    atmospheric_kpa: f64,
    /// The simulated thumb.
    thumb: ThumbSpec,
    /// What moves.
    state: State,
}

/// Poiseuille's resistance of a tube, kPa s/mL, for a viscosity in mPa s and a bore and length
/// in mm: `128 mu L / (pi D^4)`.
pub fn poiseuille_kpa_s_per_ml(viscosity_mpa_s: f64, length_mm: f64, diameter_mm: f64) -> f64 {
    // mPa s * mm / mm^4 = 1e-3 Pa s * 1e-3 m / 1e-12 m^4 = 1e6 Pa s / m^3 = 1e-3 kPa s / mL.
    128.0 * viscosity_mpa_s * length_mm / (std::f64::consts::PI * diameter_mm.powi(4)) * 1e-3
}

impl Syringe {
    /// A syringe as the file describes it, filled with `contents` to the file's fill.
    pub fn new(file: &SyringeFile, contents: Contents) -> Self {
        #[allow(clippy::expect_used)]
        Self::with_fill(file, contents, file.syringe.fill_ml)
            .expect("the file's own fill was checked when it was parsed")
    }

    /// A syringe filled to `fill_ml` instead of the file's fill.
    pub fn with_fill(
        file: &SyringeFile,
        contents: Contents,
        fill_ml: f64,
    ) -> Result<Self, SyringeError> {
        let s = &file.syringe;
        if !(fill_ml.is_finite() && fill_ml > s.dead_space_ml && fill_ml <= s.nominal_volume_ml) {
            return Err(SyringeError::Fill {
                fill_ml,
                dead_space_ml: s.dead_space_ml,
                nominal_ml: s.nominal_volume_ml,
            });
        }
        let area_mm2 = std::f64::consts::PI * 0.25 * s.bore_mm * s.bore_mm;
        let ml_per_mm = area_mm2 * 1e-3;
        let viscosity = match contents {
            Contents::Saline => file.fluids.saline_viscosity_mpa_s,
            Contents::Air => file.fluids.air_viscosity_mpa_s,
        };
        Ok(Self {
            contents,
            area_mm2,
            ml_per_mm,
            // kPa * mm^2 = 1e3 Pa * 1e-6 m^2 = 1e-3 N.
            n_per_kpa: area_mm2 * 1e-3,
            fill_ml,
            dead_ml: s.dead_space_ml,
            stroke_in_mm: (fill_ml - s.dead_space_ml) / ml_per_mm,
            stroke_out_mm: (s.nominal_volume_ml - fill_ml) / ml_per_mm,
            barrel_ml_per_kpa: s.barrel_compliance_ml_per_kpa,
            plunger_kg: s.plunger_mass_kg,
            plunger_n_s_per_mm: s.plunger_damping_n_s_per_mm,
            needle_kpa_s_per_ml: poiseuille_kpa_s_per_ml(
                viscosity,
                file.needle.length_mm,
                file.needle.inner_diameter_mm,
            ),
            atmospheric_kpa: file.fluids.atmospheric_kpa,
            thumb: file.thumb,
            state: State {
                x_mm: 0.0,
                v_mm_s: 0.0,
                amount_ml: fill_ml,
                injected_ml: 0.0,
                t_s: 0.0,
            },
        })
    }

    /// What it holds.
    pub fn contents(&self) -> Contents {
        self.contents
    }

    /// The plunger's area, mm^2.
    pub fn area_mm2(&self) -> f64 {
        self.area_mm2
    }

    /// The fill, mL.
    pub fn fill_ml(&self) -> f64 {
        self.fill_ml
    }

    /// The needle's resistance to these contents, kPa s/mL.
    pub fn needle_resistance_kpa_s_per_ml(&self) -> f64 {
        self.needle_kpa_s_per_ml
    }

    /// The plunger's force at `pressure_kpa`, N.
    pub fn force_at_n(&self, pressure_kpa: f64) -> f64 {
        pressure_kpa * self.n_per_kpa
    }

    /// The space in front of the plunger at travel `x_mm`, mL.
    fn barrel_ml(&self, x_mm: f64) -> f64 {
        (self.fill_ml - self.ml_per_mm * x_mm).max(self.dead_ml)
    }

    /// The barrel's pressure above atmospheric, kPa.
    fn pressure_kpa(&self, x_mm: f64, amount_ml: f64) -> f64 {
        let v = self.barrel_ml(x_mm);
        match self.contents {
            // Below a vacuum the saline would part from the stopper; it cannot pull harder.
            Contents::Saline => {
                ((amount_ml - v) / self.barrel_ml_per_kpa).max(-self.atmospheric_kpa)
            }
            Contents::Air => self.atmospheric_kpa * amount_ml / v - self.atmospheric_kpa,
        }
    }

    /// How much the contents give per kPa at this state, mL/kPa.
    fn compliance_ml_per_kpa(&self, x_mm: f64, pressure_kpa: f64) -> f64 {
        match self.contents {
            Contents::Saline => self.barrel_ml_per_kpa,
            Contents::Air => {
                self.barrel_ml(x_mm) / (pressure_kpa + self.atmospheric_kpa)
                    + self.barrel_ml_per_kpa
            }
        }
    }

    /// The contents' amount that gives `pressure_kpa` at travel `x_mm`.
    fn amount_for(&self, x_mm: f64, pressure_kpa: f64) -> f64 {
        let v = self.barrel_ml(x_mm);
        match self.contents {
            Contents::Saline => v + pressure_kpa * self.barrel_ml_per_kpa,
            Contents::Air => v * (pressure_kpa + self.atmospheric_kpa) / self.atmospheric_kpa,
        }
    }

    /// The state's output, without flags.
    fn output(&self, outflow_ml_s: f64) -> SyringeOutput {
        let s = &self.state;
        let p = self.pressure_kpa(s.x_mm, s.amount_ml);
        let stiff = if self.contents == Contents::Saline && p <= -self.atmospheric_kpa {
            0.0
        } else {
            self.n_per_kpa * self.ml_per_mm / self.compliance_ml_per_kpa(s.x_mm, p)
        };
        SyringeOutput {
            t_s: s.t_s,
            pressure_kpa: p,
            force_n: p * self.n_per_kpa,
            stiffness_n_per_mm: stiff,
            plunger_mm: s.x_mm,
            plunger_velocity_mm_s: s.v_mm_s,
            at_stop: s.x_mm <= -self.stroke_out_mm || s.x_mm >= self.stroke_in_mm,
            outflow_ml_s,
            injected_ml: s.injected_ml,
            barrel_ml: self.barrel_ml(s.x_mm),
            device_force_n: 0.0,
            flags: SyringeFlags::default(),
        }
    }

    /// The syringe as it is now, without stepping.
    pub fn peek(&self) -> SyringeOutput {
        self.output(0.0)
    }

    /// One tick: moves the plunger (the device's position, or the thumb's press against the
    /// contents), lets the contents out into the tissue, and reports the force.
    pub fn step(&mut self, input: &SyringeInput) -> SyringeOutput {
        let mut flags = 0u32;
        if !(input.dt_s.is_finite() && input.dt_s > 0.0) {
            let mut out = self.output(0.0);
            out.flags = SyringeFlags(SyringeFlags::BAD_DT);
            return out;
        }
        let dt = if input.dt_s > MAX_TICK_S {
            flags |= SyringeFlags::LONG_DT;
            MAX_TICK_S
        } else {
            input.dt_s
        };
        // The tissue: a pressure it holds and a resistance beyond it; unusable values let
        // nothing out (never a non-finite flow).
        let tissue = if input.tissue_kpa.is_finite()
            && input.tissue_kpa >= -self.atmospheric_kpa
            && input.tissue_resistance_kpa_s_per_ml.is_finite()
            && input.tissue_resistance_kpa_s_per_ml >= 0.0
        {
            Some((
                input.tissue_kpa,
                self.needle_kpa_s_per_ml + input.tissue_resistance_kpa_s_per_ml,
            ))
        } else {
            flags |= SyringeFlags::BAD_TISSUE;
            None
        };
        // The drive, clamped to what it can mean.
        let drive = match input.drive {
            Drive::Device {
                position_mm,
                velocity_mm_s,
            } => {
                if position_mm.is_finite() && velocity_mm_s.is_finite() {
                    let x = position_mm.clamp(-self.stroke_out_mm, self.stroke_in_mm);
                    if x != position_mm {
                        flags |= SyringeFlags::CLAMPED_DRIVE;
                    }
                    Some(Drive::Device {
                        position_mm: x,
                        velocity_mm_s,
                    })
                } else {
                    flags |= SyringeFlags::BAD_DRIVE;
                    None
                }
            }
            Drive::Coupled {
                position_mm,
                velocity_mm_s,
                stiffness_n_per_mm,
                damping_n_s_per_mm,
            } => {
                if [
                    position_mm,
                    velocity_mm_s,
                    stiffness_n_per_mm,
                    damping_n_s_per_mm,
                ]
                .iter()
                .all(|v| v.is_finite())
                {
                    let k = stiffness_n_per_mm.max(0.0);
                    let b = damping_n_s_per_mm.max(0.0);
                    if k != stiffness_n_per_mm || b != damping_n_s_per_mm {
                        flags |= SyringeFlags::CLAMPED_DRIVE;
                    }
                    Some(Drive::Coupled {
                        position_mm,
                        velocity_mm_s,
                        stiffness_n_per_mm: k,
                        damping_n_s_per_mm: b,
                    })
                } else {
                    flags |= SyringeFlags::BAD_DRIVE;
                    None
                }
            }
            Drive::Thumb { press } => {
                if press.is_finite() {
                    let p = press.clamp(0.0, 1.0);
                    if p != press {
                        flags |= SyringeFlags::CLAMPED_DRIVE;
                    }
                    Some(Drive::Thumb { press: p })
                } else {
                    flags |= SyringeFlags::BAD_DRIVE;
                    None
                }
            }
        };

        let before = self.state;
        let n = (dt / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt / n;
        let x0 = self.state.x_mm;
        let mut out_ml = 0.0;
        let mut device_n = 0.0;
        for i in 0..n as usize {
            match drive {
                Some(Drive::Device {
                    position_mm,
                    velocity_mm_s,
                }) => {
                    let f = (i + 1) as f64 / n;
                    self.state.x_mm = x0 + (position_mm - x0) * f;
                    self.state.v_mm_s = velocity_mm_s;
                }
                Some(Drive::Thumb { press }) => self.move_plunger(h, press),
                Some(Drive::Coupled {
                    position_mm,
                    velocity_mm_s,
                    stiffness_n_per_mm,
                    damping_n_s_per_mm,
                }) => {
                    device_n += self.couple(
                        h,
                        position_mm,
                        velocity_mm_s,
                        stiffness_n_per_mm,
                        damping_n_s_per_mm,
                    ) / n;
                }
                // A drive that cannot be read leaves the plunger free, as if let go.
                None => self.move_plunger(h, 0.0),
            }
            if let Some((tissue_kpa, r)) = tissue {
                out_ml += self.let_out(h, tissue_kpa, r);
            }
        }
        self.state.t_s += dt;

        let s = &self.state;
        if !(s.x_mm.is_finite()
            && s.v_mm_s.is_finite()
            && s.amount_ml.is_finite()
            && s.injected_ml.is_finite())
        {
            self.state = before;
            self.state.v_mm_s = 0.0;
            let mut out = self.output(0.0);
            out.flags = SyringeFlags(flags | SyringeFlags::NONFINITE_STATE);
            return out;
        }
        let mut out = self.output(out_ml / dt);
        out.device_force_n = device_n;
        out.flags = SyringeFlags(flags);
        out
    }

    /// One substep of the plunger held by a device through a spring `k` and a damper `b` from
    /// its travel `xd` (velocity `vd`); returns the coupling's force on the device, N (outwards).
    fn couple(&mut self, h: f64, xd: f64, vd: f64, k: f64, b: f64) -> f64 {
        let s = self.state;
        let p = self.pressure_kpa(s.x_mm, s.amount_ml);
        // The coupling pushes only: a device behind the plunger is off it.
        let engaged = xd > s.x_mm;
        let (k, b) = if engaged { (k, b) } else { (0.0, 0.0) };
        // Semi-implicit in the plunger's velocity for the drag and the damper, and for the
        // spring's share of the next position, so a stiff coupling on a light plunger is stable.
        let m = 1e3 * h / self.plunger_kg;
        let push = k * (xd - s.x_mm) + b * vd - p * self.n_per_kpa;
        let v = (s.v_mm_s + m * push) / (1.0 + m * (self.plunger_n_s_per_mm + b + k * h));
        let x = self.move_to(s.x_mm + v * h, v);
        if engaged {
            (k * (xd - x) + b * (vd - self.state.v_mm_s)).max(0.0)
        } else {
            0.0
        }
    }

    /// Puts the plunger at `x` moving at `v`, held within its stroke (stopped against either
    /// end); returns where it is.
    fn move_to(&mut self, x: f64, v: f64) -> f64 {
        let (x, v) = if x >= self.stroke_in_mm {
            (self.stroke_in_mm, v.min(0.0))
        } else if x <= -self.stroke_out_mm {
            (-self.stroke_out_mm, v.max(0.0))
        } else {
            (x, v)
        };
        self.state.x_mm = x;
        self.state.v_mm_s = v;
        x
    }

    /// One substep of the plunger under the thumb's `press` (0: nothing touches it).
    fn move_plunger(&mut self, h: f64, press: f64) {
        let s = self.state;
        let p = self.pressure_kpa(s.x_mm, s.amount_ml);
        let touching = press > 0.0;
        let (mass, push_n, drag_n_s_per_mm) = if touching {
            let f = press * self.thumb.max_force_n;
            (
                self.plunger_kg + self.thumb.mass_kg,
                f,
                self.plunger_n_s_per_mm + f / self.thumb.max_speed_mm_s,
            )
        } else {
            (self.plunger_kg, 0.0, self.plunger_n_s_per_mm)
        };
        // F = m a with a in mm/s^2: N / kg = m/s^2 = 1e3 mm/s^2. The drag is implicit, so a
        // heavy thumb's muscle on a light plunger stays stable.
        let k = 1e3 * h / mass;
        let mut v = (s.v_mm_s + k * (push_n - p * self.n_per_kpa)) / (1.0 + k * drag_n_s_per_mm);
        if touching && v > self.thumb.max_speed_mm_s {
            // Faster than the thumb can follow: it no longer pushes.
            v = (s.v_mm_s - 1e3 * h / self.plunger_kg * p * self.n_per_kpa)
                / (1.0 + 1e3 * h / self.plunger_kg * self.plunger_n_s_per_mm);
        }
        self.move_to(s.x_mm + v * h, v);
    }

    /// One substep of outflow into tissue holding `tissue_kpa` through resistance `r`: the
    /// barrel's excess pressure relaxes exactly as `exp(-h / (r C))` for the substep. Returns the
    /// volume let out, mL.
    fn let_out(&mut self, h: f64, tissue_kpa: f64, r: f64) -> f64 {
        let s = self.state;
        let p = self.pressure_kpa(s.x_mm, s.amount_ml);
        let excess = p - tissue_kpa;
        if excess <= 0.0 {
            return 0.0;
        }
        let c = self.compliance_ml_per_kpa(s.x_mm, p);
        let fall = excess * (1.0 - (-h / (r * c)).exp());
        let p_new = p - fall;
        let amount = self.amount_for(s.x_mm, p_new);
        let out_ml = match self.contents {
            Contents::Saline => s.amount_ml - amount,
            // The air that left, at the barrel's pressure.
            Contents::Air => {
                (s.amount_ml - amount) * self.atmospheric_kpa / (p_new + self.atmospheric_kpa)
            }
        };
        self.state.amount_ml = amount;
        self.state.injected_ml += out_ml;
        out_ml
    }
}

/// Each of a model's tissues' resistance, by the index [`ModelOutput::layer`] gives, in a fixed
/// table (looking one up allocates nothing).
#[derive(Debug, Clone, PartialEq)]
pub struct Resistances {
    /// By tissue index, kPa s/mL.
    by_tissue: [f64; MAX_TISSUES],
    /// How many entries are used.
    len: usize,
    /// A false loss of resistance's pocket's, kPa s/mL.
    false_pocket: f64,
}

impl Resistances {
    /// The table for tissues named `names`, in index order; every name must be in the file.
    pub fn new<'a>(
        file: &SyringeFile,
        names: impl IntoIterator<Item = &'a str>,
    ) -> Result<Self, SyringeError> {
        let mut by_tissue = [0.0; MAX_TISSUES];
        let mut len = 0;
        for name in names {
            if len == MAX_TISSUES {
                return Err(SyringeError::TooManyTissues(len + 1));
            }
            by_tissue[len] = *file
                .tissue_resistance_kpa_s_per_ml
                .get(name)
                .ok_or_else(|| SyringeError::UnknownTissue {
                    name: name.to_owned(),
                })?;
            len += 1;
        }
        Ok(Self {
            by_tissue,
            len,
            false_pocket: file
                .tissue_resistance_kpa_s_per_ml
                .get(FALSE_POCKET)
                .copied()
                .unwrap_or(0.0),
        })
    }

    /// The table for every tissue `model` can report at the tip.
    pub fn for_model(file: &SyringeFile, model: &Model) -> Result<Self, SyringeError> {
        let count = (0..=MAX_TISSUES)
            .take_while(|&i| !model.layer_name(i).is_empty())
            .count();
        if count > MAX_TISSUES {
            return Err(SyringeError::TooManyTissues(count));
        }
        Self::new(file, (0..count).map(|i| model.layer_name(i)))
    }

    /// The resistance of tissue `index`, kPa s/mL; 0 outside the body (`None`) and for an index
    /// the table does not have.
    pub fn of(&self, index: Option<usize>) -> f64 {
        index
            .filter(|&i| i < self.len)
            .map_or(0.0, |i| self.by_tissue[i])
    }

    /// A false loss of resistance's pocket's resistance, kPa s/mL.
    pub fn false_pocket(&self) -> f64 {
        self.false_pocket
    }
}

/// Follows the model's ticks to give the syringe the tissue at the tip: its pressure (the
/// model's draw, false loss included) and its resistance, the pocket's while a false loss of
/// resistance has the pressure down.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TipTissue {
    /// The layer at the tip last tick.
    layer: Option<usize>,
    /// The tissue's pressure last tick, kPa.
    last_kpa: f64,
    /// The layer's pressure before its false loss of resistance, while one is in it, kPa.
    pocket_from_kpa: Option<f64>,
}

impl TipTissue {
    /// The pressure fraction above which a false loss's pocket counts as sealed again.
    pub const SEALED_FRACTION: f64 = 0.99;

    /// The tissue's pressure (kPa) and resistance (kPa s/mL) at the tip after `out`.
    pub fn update(&mut self, out: &ModelOutput, resistances: &Resistances) -> (f64, f64) {
        let layer = out.layer.filter(|_| out.in_tissue);
        if layer != self.layer {
            self.layer = layer;
            self.pocket_from_kpa = None;
        }
        let kpa = if out.in_tissue {
            out.tissue_pressure_kpa
        } else {
            0.0
        };
        if out.events.has(Events::FALSE_LOR) {
            self.pocket_from_kpa = Some(self.last_kpa.max(kpa));
        }
        self.last_kpa = kpa;
        let r = match self.pocket_from_kpa {
            Some(from) if kpa < Self::SEALED_FRACTION * from => resistances.false_pocket(),
            _ => resistances.of(layer),
        };
        (kpa, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_needle_resistance_is_poiseuilles() {
        // 18 G thin wall, 90 mm, saline: about 5.6 kPa s/mL; air about 55 times less.
        let r = poiseuille_kpa_s_per_ml(1.0, 90.0, 0.9);
        assert!((r - 5.59).abs() < 0.01, "{r}");
        let f = SyringeFile::builtin();
        let s = Syringe::new(&f, Contents::Air);
        assert!(s.needle_resistance_kpa_s_per_ml() < r / 50.0);
    }

    #[test]
    fn the_plunger_area_and_force_are_designs() {
        // docs/syringe.md: a 14.5 mm bore is 1.65 cm2; table 14's flavum is about 7.8 N, the space
        // about 1.4 N.
        let s = Syringe::new(&SyringeFile::builtin(), Contents::Saline);
        assert!((s.area_mm2() - 165.1).abs() < 0.1, "{}", s.area_mm2());
        assert!((s.force_at_n(47.4) - 7.83).abs() < 0.01);
        assert!((s.force_at_n(8.5) - 1.40).abs() < 0.01);
    }
}
