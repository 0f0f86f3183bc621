//! `tuohy force-curve`: a straight insertion at constant speed, force against depth: along the
//! midline's normal by default, or from any entry at any angle with the spine's bone felt.

use std::io::Write;

use clap::{Args, ValueEnum};
use nalgebra::Vector3;
use tuohy_model::curve::{AimedInsertion, StraightInsertion};
use tuohy_model::{
    Influences, Model, ModelConfig, Needle, NeedleAngles, Params, Patient, Profile, ScaledStack,
    Terms, TipType,
};

use crate::UsageError;

/// Which parameter set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ParamSet {
    /// Tables 12/13 (Holton and Hiemenz 2001): the epidural profile.
    Holton,
    /// Tables 16/17 (Okamura et al. 2004): bovine liver, for validation.
    Okamura,
}

/// The needle tip types of table 7.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Tip {
    /// The Tuohy needle's.
    Beveled,
    /// Conical.
    Coned,
    /// Three-edged.
    Triangular,
}

/// `tuohy force-curve` flags.
#[derive(Debug, Args)]
pub struct ForceCurveArgs {
    /// The parameter set.
    #[arg(long, value_enum, default_value = "holton")]
    params: ParamSet,
    /// The tables unscaled, eqs. (3)/(4) alone, layers named as table 12's rows (figure 34).
    #[arg(long, conflicts_with_all = ["weight_kg", "height_m", "age_years"])]
    reference: bool,
    /// Patient weight, kg (default 70).
    #[arg(long, value_name = "KG")]
    weight_kg: Option<f64>,
    /// Patient height, m (default 1.70).
    #[arg(long, value_name = "M")]
    height_m: Option<f64>,
    /// Patient age, years (default 30).
    #[arg(long, value_name = "YEARS")]
    age_years: Option<f64>,
    /// Insertion speed, mm/s (0-500; the thesis's figures use 3).
    #[arg(long, value_name = "V", default_value_t = 3.0)]
    speed_mm_s: f64,
    /// Depth between rows, mm (0-5).
    #[arg(long, value_name = "S", default_value_t = 0.1)]
    step_mm: f64,
    /// The last depth, mm (up to 300; default 70 for --reference, else 5 mm into bone).
    #[arg(long, value_name = "D")]
    max_depth_mm: Option<f64>,
    /// Needle gauge (16G, 17G, 18G).
    #[arg(long, default_value = "18G")]
    gauge: String,
    /// Needle tip.
    #[arg(long, value_enum, default_value = "beveled")]
    tip: Tip,
    /// Seed of the session's pressure draws (they do not change the force).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// With the spine's bone (`assets/anatomy/`): the needle stops on bone, and the force is the
    /// whole force along the needle, bone's included. Not with --reference.
    #[arg(long, conflicts_with = "reference")]
    spine: bool,
    /// The entry's distance off the midline, mm (to the patient's left; with --spine).
    #[arg(long, value_name = "MM", default_value_t = 0.0, requires = "spine")]
    entry_x_mm: f64,
    /// The entry's distance cephalad of the L3-L4 interspace's centre, mm (with --spine).
    #[arg(long, value_name = "MM", default_value_t = 0.0, requires = "spine")]
    entry_y_mm: f64,
    /// The needle's cephalad angle, degrees (with --spine; 12.5 runs down the midline channel).
    #[arg(long, value_name = "DEG", default_value_t = 0.0, requires = "spine")]
    vertical_deg: f64,
    /// The needle's angle to the patient's left, degrees (with --spine).
    #[arg(long, value_name = "DEG", default_value_t = 0.0, requires = "spine")]
    horizontal_deg: f64,
}

/// A nominal device stiffness for the restriction spring; a straight insertion never loads it.
const NOMINAL_STIFFNESS_N_PER_MM: f64 = 1.0;

fn in_range(name: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, UsageError> {
    if v.is_finite() && v > lo && v <= hi {
        Ok(v)
    } else {
        Err(UsageError(format!(
            "--{name} {v} must be above {lo} and at most {hi} {unit}"
        )))
    }
}

/// Builds the model the flags ask for and the sweep, then prints the CSV.
pub fn run(params: &Params, a: &ForceCurveArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let speed = in_range("speed-mm-s", a.speed_mm_s, 0.0, 500.0, "mm/s")?;
    let step = in_range("step-mm", a.step_mm, 0.0, 5.0, "mm")?;
    let tip = match a.tip {
        Tip::Beveled => TipType::Beveled,
        Tip::Coned => TipType::Coned,
        Tip::Triangular => TipType::Triangular,
    };
    let needle = Needle::from_gauge(&params.needles, tip, &a.gauge)
        .map_err(|e| UsageError(e.to_string()))?;
    let set = match a.params {
        ParamSet::Holton => &params.holton,
        ParamSet::Okamura => &params.okamura,
    };
    let (profile, stack, terms) = if a.reference {
        (
            Profile::reference(set),
            ScaledStack::new(&params.stack, 1.0),
            Terms::NONE,
        )
    } else {
        let patient = Patient::new(
            a.weight_kg.unwrap_or(70.0),
            a.height_m.unwrap_or(1.70),
            a.age_years.unwrap_or(30.0),
        )
        .map_err(|e| UsageError(e.to_string()))?;
        let stack = ScaledStack::for_patient(&params.stack, &patient);
        let profile = match a.params {
            ParamSet::Holton => Profile::training(params, &stack)?,
            ParamSet::Okamura => Profile::stretched(set, stack.scale_factor),
        };
        (profile, stack, Terms::ALL)
    };
    let default_depth = if a.reference {
        70.0
    } else {
        stack
            .index_of("bone")
            .map_or(100.0, |i| stack.layers[i].top_mm + 5.0)
    };
    let max_depth = in_range(
        "max-depth-mm",
        a.max_depth_mm.unwrap_or(default_depth),
        0.0,
        300.0,
        "mm",
    )?;
    if step > max_depth {
        return Err(UsageError(format!(
            "--step-mm {step} is larger than --max-depth-mm {max_depth}"
        ))
        .into());
    }
    let config = ModelConfig {
        needle,
        influences: Influences::default(),
        terms,
        seed: a.seed,
        false_lor: false,
        max_stable_stiffness_n_per_mm: NOMINAL_STIFFNESS_N_PER_MM,
    };
    let sweep = StraightInsertion {
        speed_mm_s: speed,
        step_mm: step,
        max_depth_mm: max_depth,
    };
    if a.spine {
        return aimed(params, a, profile, stack, config, sweep, out);
    }
    let mut model = Model::new(params, profile, stack, config)?;
    let rows = sweep.run(&mut model);
    writeln!(out, "depth_mm,force_n,layer,stage")?;
    for r in rows {
        let layer = r.layer.map_or("", |l| model.layer_name(l));
        writeln!(
            out,
            "{:.3},{:.4},{},{}",
            r.depth_mm,
            r.force.axial_n,
            layer,
            r.stage.as_str()
        )?;
    }
    Ok(())
}

/// The insertion from an entry at an angle with the spine's bone: `depth_mm` is the device tip's
/// distance along the needle from the skin, `force_n` the whole force against the needle along
/// it (tissue and bone), `layer` the tissue at the tip or, on bone, the bone's part.
fn aimed(
    params: &Params,
    a: &ForceCurveArgs,
    profile: Profile,
    stack: ScaledStack,
    config: ModelConfig,
    sweep: StraightInsertion,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    for (name, v, lim) in [
        ("entry-x-mm", a.entry_x_mm, 60.0),
        ("entry-y-mm", a.entry_y_mm, 120.0),
        ("vertical-deg", a.vertical_deg, 45.0),
        ("horizontal-deg", a.horizontal_deg, 45.0),
    ] {
        if !(v.is_finite() && v.abs() <= lim) {
            return Err(UsageError(format!("--{name} {v} must be within -{lim} and {lim}")).into());
        }
    }
    let spine = params.spine_for(&stack, 0.5)?.ok_or_else(|| {
        UsageError("the parameter files have no anatomy/lumbar-spine.toml".into())
    })?;
    let mut model = Model::new(params, profile, stack, config)?.with_spine(spine);
    let direction = NeedleAngles {
        vertical_deg: a.vertical_deg,
        horizontal_deg: a.horizontal_deg,
    }
    .direction();
    let rows = AimedInsertion {
        entry_mm: Vector3::new(a.entry_x_mm, a.entry_y_mm, 0.0),
        direction,
        sweep,
    }
    .run(&mut model);
    writeln!(out, "depth_mm,force_n,layer,stage")?;
    for (i, r) in rows.iter().enumerate() {
        let bone = r.bone_piece.and_then(|p| model.spine()?.pieces().get(p));
        let layer = match bone {
            Some(piece) => piece.part.as_str().replace(' ', "_"),
            None => r.layer.map_or("", |l| model.layer_name(l)).to_owned(),
        };
        writeln!(
            out,
            "{:.3},{:.4},{},{}",
            i as f64 * sweep.step_mm,
            -r.force_n.dot(&direction),
            layer,
            r.stage.as_str()
        )?;
    }
    Ok(())
}
