//! The virtual patient: validated body measures, the scale factor of eq. (2) and the scaled layer
//! stack of table 11. Pure arithmetic; no I/O.

use crate::params::{EPIDURAL_SPACE, StackFile};

/// Plausible adult ranges. Outside them eq. (2) extrapolates beyond its data, so they are refused.
pub const WEIGHT_KG_RANGE: (f64, f64) = (30.0, 250.0);
/// See [`WEIGHT_KG_RANGE`].
pub const HEIGHT_M_RANGE: (f64, f64) = (1.2, 2.2);
/// See [`WEIGHT_KG_RANGE`].
pub const AGE_YEARS_RANGE: (f64, f64) = (14.0, 100.0);

/// A patient's body measures, validated to plausible adult ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patient {
    weight_kg: f64,
    height_m: f64,
    age_years: f64,
}

/// A body measure outside its plausible range (or not a number).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} {value} is outside the plausible adult range {min}-{max} {unit}")]
pub struct PatientError {
    /// `weight_kg`, `height_m` or `age_years`.
    pub field: &'static str,
    /// The value given.
    pub value: f64,
    /// The range's lower end.
    pub min: f64,
    /// The range's upper end.
    pub max: f64,
    /// The unit, for the message.
    pub unit: &'static str,
}

fn check(
    field: &'static str,
    value: f64,
    (min, max): (f64, f64),
    unit: &'static str,
) -> Result<f64, PatientError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(PatientError {
            field,
            value,
            min,
            max,
            unit,
        })
    }
}

impl Patient {
    /// A patient, if every measure is within its range.
    pub fn new(weight_kg: f64, height_m: f64, age_years: f64) -> Result<Self, PatientError> {
        Ok(Self {
            weight_kg: check("weight_kg", weight_kg, WEIGHT_KG_RANGE, "kg")?,
            height_m: check("height_m", height_m, HEIGHT_M_RANGE, "m")?,
            age_years: check("age_years", age_years, AGE_YEARS_RANGE, "years")?,
        })
    }

    /// Weight, kg.
    pub fn weight_kg(&self) -> f64 {
        self.weight_kg
    }

    /// Height, m.
    pub fn height_m(&self) -> f64 {
        self.height_m
    }

    /// Age, years.
    pub fn age_years(&self) -> f64 {
        self.age_years
    }

    /// Body-mass index, kg/m^2.
    pub fn bmi(&self) -> f64 {
        self.weight_kg / (self.height_m * self.height_m)
    }

    /// Eq. (2): `S_t = S_0 + ((B_i W / H^2) - (A_i A)) / D_se`.
    pub fn scale_factor(&self, stack: &StackFile) -> f64 {
        let c = &stack.scale_factor;
        c.s0 + (c.bmi_coefficient_mm_m2_per_kg * self.bmi()
            - c.age_coefficient_mm_per_year * self.age_years)
            / c.reference_dse_mm
    }
}

/// One layer of a patient's scaled stack.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaledLayer {
    /// The layer's snake_case name.
    pub name: String,
    /// Depth of the layer's top along a perpendicular midline insertion, mm.
    pub top_mm: f64,
    /// The layer's thickness, mm.
    pub thickness_mm: f64,
}

impl ScaledLayer {
    /// Depth of the layer's bottom, mm.
    pub fn bottom_mm(&self) -> f64 {
        self.top_mm + self.thickness_mm
    }
}

/// A patient's layer stack: table 11's thicknesses times the scale factor, tops accumulated.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaledStack {
    /// The scale factor the stack was built with.
    pub scale_factor: f64,
    /// The layers from the skin inwards.
    pub layers: Vec<ScaledLayer>,
}

impl ScaledStack {
    /// Scales every layer of `stack` by `scale_factor`.
    pub fn new(stack: &StackFile, scale_factor: f64) -> Self {
        let mut top_mm = 0.0;
        let layers = stack
            .layers
            .iter()
            .map(|l| {
                let layer = ScaledLayer {
                    name: l.name.clone(),
                    top_mm,
                    thickness_mm: l.thickness_mm * scale_factor,
                };
                top_mm += layer.thickness_mm;
                layer
            })
            .collect();
        Self {
            scale_factor,
            layers,
        }
    }

    /// The stack of a patient.
    pub fn for_patient(stack: &StackFile, patient: &Patient) -> Self {
        Self::new(stack, patient.scale_factor(stack))
    }

    /// The skin-to-epidural-space distance (DSE): the sum of the layers above the epidural space.
    pub fn dse_mm(&self) -> f64 {
        self.layers
            .iter()
            .find(|l| l.name == EPIDURAL_SPACE)
            .map_or(0.0, |l| l.top_mm)
    }

    /// The index of the layer at `depth_mm` (a depth at a boundary belongs to the deeper layer);
    /// `None` above the skin; the last layer beyond the stack's end.
    pub fn layer_at(&self, depth_mm: f64) -> Option<usize> {
        if depth_mm.is_nan() || depth_mm < 0.0 {
            return None;
        }
        let below = self
            .layers
            .iter()
            .take_while(|l| l.top_mm <= depth_mm)
            .count();
        below.checked_sub(1)
    }

    /// The index of the layer of this name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.layers.iter().position(|l| l.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn the_thesis_patients_scale_factors() {
        let p = Params::builtin();
        let thin = Patient::new(58.2, 1.72, 19.0).unwrap();
        let obese = Patient::new(119.5, 1.56, 34.0).unwrap();
        assert!(
            close(thin.scale_factor(&p.stack), 1.095, 0.0005),
            "{}",
            thin.scale_factor(&p.stack)
        );
        assert!(
            close(obese.scale_factor(&p.stack), 1.830, 0.0005),
            "{}",
            obese.scale_factor(&p.stack)
        );
        // Section 4.1 gives the BMIs as 19.67 and 49.10.
        assert!(close(thin.bmi(), 19.67, 0.005));
        assert!(close(obese.bmi(), 49.10, 0.005));
    }

    #[test]
    fn dse_is_42_mm_times_the_scale_factor() {
        let p = Params::builtin();
        // docs/force-model.md: the text's "4.99" should be about 4.60 cm (42 mm x 1.095); 7.69 cm is right.
        let thin = ScaledStack::for_patient(&p.stack, &Patient::new(58.2, 1.72, 19.0).unwrap());
        let obese = ScaledStack::for_patient(&p.stack, &Patient::new(119.5, 1.56, 34.0).unwrap());
        assert!(close(thin.dse_mm(), 46.0, 0.05), "{}", thin.dse_mm());
        assert!(close(obese.dse_mm(), 76.9, 0.05), "{}", obese.dse_mm());
    }

    #[test]
    fn the_stack_is_contiguous_and_scaled() {
        let p = Params::builtin();
        let s = ScaledStack::new(&p.stack, 1.5);
        assert_eq!(s.layers[0].name, "skin");
        assert_eq!(s.layers[0].top_mm, 0.0);
        assert!(close(s.layers[3].thickness_mm, 39.0, 1e-12));
        for pair in s.layers.windows(2) {
            assert!(close(pair[0].bottom_mm(), pair[1].top_mm, 1e-12));
        }
        assert_eq!(s.layer_at(-0.1), None);
        assert_eq!(s.layer_at(0.0), Some(0));
        assert_eq!(s.layer_at(4.5), Some(1)); // the skin ends at 4.5 mm
        assert_eq!(s.layer_at(1e6), Some(s.layers.len() - 1));
    }

    #[test]
    fn out_of_range_measures_say_which_and_the_range() {
        let err = Patient::new(20.0, 1.7, 30.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "weight_kg 20 is outside the plausible adult range 30-250 kg"
        );
        let err = Patient::new(70.0, 2.5, 30.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "height_m 2.5 is outside the plausible adult range 1.2-2.2 m"
        );
        let err = Patient::new(70.0, 1.7, 101.0).unwrap_err();
        assert_eq!(err.field, "age_years");
        assert!(Patient::new(f64::NAN, 1.7, 30.0).is_err());
        assert!(Patient::new(30.0, 1.2, 14.0).is_ok());
        assert!(Patient::new(250.0, 2.2, 100.0).is_ok());
    }
}
