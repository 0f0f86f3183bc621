//! The needle: tip type, gauge, and the bending force of eq. (5) (section 4.3, table 7).

use crate::params::NeedleFile;

/// The tip types of table 7.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TipType {
    /// Three cutting edges; bends least.
    Triangular,
    /// No cutting edge; bends most.
    Coned,
    /// One cutting edge: the Tuohy needle of epidurals.
    Beveled,
}

impl TipType {
    /// The tip of this name (`triangular`, `coned`, `beveled`).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "triangular" => Some(Self::Triangular),
            "coned" => Some(Self::Coned),
            "beveled" => Some(Self::Beveled),
            _ => None,
        }
    }

    /// The tip's name as the parameter file spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Triangular => "triangular",
            Self::Coned => "coned",
            Self::Beveled => "beveled",
        }
    }
}

/// Needle diameters the model accepts, mm (a 27 G spinal needle to a 12 G cannula).
pub const DIAMETER_MM_RANGE: (f64, f64) = (0.4, 2.8);

/// A needle: its tip and outer diameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Needle {
    /// The tip type.
    pub tip: TipType,
    /// Outer diameter, mm.
    pub diameter_mm: f64,
}

/// A needle that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NeedleError {
    /// The gauge is not one of the named presets.
    #[error("unknown gauge `{gauge}`; known gauges: {known}")]
    UnknownGauge {
        /// What was asked for.
        gauge: String,
        /// The presets, comma-separated.
        known: String,
    },
    /// The diameter is outside [`DIAMETER_MM_RANGE`].
    #[error("needle diameter {diameter_mm} mm is outside {}-{} mm", DIAMETER_MM_RANGE.0, DIAMETER_MM_RANGE.1)]
    Diameter {
        /// What was given.
        diameter_mm: f64,
    },
}

impl Needle {
    /// A needle of any diameter within [`DIAMETER_MM_RANGE`].
    pub fn new(tip: TipType, diameter_mm: f64) -> Result<Self, NeedleError> {
        if diameter_mm.is_finite()
            && (DIAMETER_MM_RANGE.0..=DIAMETER_MM_RANGE.1).contains(&diameter_mm)
        {
            Ok(Self { tip, diameter_mm })
        } else {
            Err(NeedleError::Diameter { diameter_mm })
        }
    }

    /// A needle of a named gauge (`16G`, `17G`, `18G`).
    pub fn from_gauge(
        needles: &NeedleFile,
        tip: TipType,
        gauge: &str,
    ) -> Result<Self, NeedleError> {
        let g = needles
            .gauges
            .iter()
            .find(|g| g.name.eq_ignore_ascii_case(gauge))
            .ok_or_else(|| NeedleError::UnknownGauge {
                gauge: gauge.to_owned(),
                known: needles
                    .gauges
                    .iter()
                    .map(|g| g.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
        Self::new(tip, g.diameter_mm)
    }

    /// The needle the tissue tables were measured with (bending-table7.toml's reference).
    pub fn reference(needles: &NeedleFile) -> Self {
        let tip = TipType::from_name(&needles.reference_tip).unwrap_or(TipType::Beveled);
        let d = needles
            .gauges
            .iter()
            .find(|g| g.name == needles.reference_gauge)
            .map_or(1.27, |g| g.diameter_mm);
        Self {
            tip,
            diameter_mm: d,
        }
    }

    /// Eq. (5)'s rate for this needle: `slope * D + intercept` (negative, as in table 7).
    pub fn bending_rate(&self, needles: &NeedleFile) -> f64 {
        needles
            .tips
            .iter()
            .find(|t| t.name == self.tip.as_str())
            .map_or(0.0, |t| t.slope_per_mm * self.diameter_mm + t.intercept)
    }

    /// Eq. (5) as printed: `B_f = rate * depth / 2.65`, N (negative).
    pub fn eq5_bending_n(&self, needles: &NeedleFile, depth_mm: f64) -> f64 {
        self.bending_rate(needles) * depth_mm / needles.depth_divisor_mm
    }
}

/// The bending term the trainer adds: eq. (5)'s magnitude for the needle in use less that of the
/// needle the tissue data were measured with, whose bending the tables already contain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bending {
    excess_n_per_mm: f64,
}

impl Bending {
    /// The term for `needle`.
    pub fn new(needles: &NeedleFile, needle: &Needle) -> Self {
        let reference = Needle::reference(needles);
        let excess = needle.bending_rate(needles).abs() - reference.bending_rate(needles).abs();
        Self {
            excess_n_per_mm: excess / needles.depth_divisor_mm,
        }
    }

    /// The resistance it adds at `depth_mm` (negative for a needle that bends less).
    pub fn force_n(&self, depth_mm: f64) -> f64 {
        self.excess_n_per_mm * depth_mm.max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    #[test]
    fn eq5_reproduces_table_7() {
        let p = Params::builtin();
        // (tip, diameter mm, table 7 average)
        let rows = [
            (TipType::Beveled, 0.75, -0.263),
            (TipType::Beveled, 1.00, -0.309),
            (TipType::Beveled, 1.35, -0.420),
            (TipType::Beveled, 1.55, -0.469),
            (TipType::Coned, 0.59, -0.276),
            (TipType::Coned, 0.95, -0.328),
            (TipType::Coned, 1.55, -0.552),
            (TipType::Triangular, 0.59, -0.171),
            (TipType::Triangular, 0.95, -0.251),
            (TipType::Triangular, 1.55, -0.360),
        ];
        for (tip, d, table) in rows {
            let rate = Needle::new(tip, d).unwrap().bending_rate(&p.needles);
            // A line through three points: within 0.035 N/s of each (the coned 0.95 mm is furthest).
            assert!(
                (rate - table).abs() < 0.035,
                "{tip:?} {d} mm: {rate} vs table {table}"
            );
        }
        // At 2.65 mm of depth eq. (5) is the rate itself.
        let n = Needle::new(TipType::Beveled, 1.0).unwrap();
        assert!((n.eq5_bending_n(&p.needles, 2.65) - n.bending_rate(&p.needles)).abs() < 1e-12);
    }

    #[test]
    fn gauges_and_relative_bending() {
        let p = Params::builtin();
        let g18 = Needle::from_gauge(&p.needles, TipType::Beveled, "18G").unwrap();
        let g16 = Needle::from_gauge(&p.needles, TipType::Beveled, "16g").unwrap();
        let g17 = Needle::from_gauge(&p.needles, TipType::Beveled, "17G").unwrap();
        assert!(g16.diameter_mm > g17.diameter_mm && g17.diameter_mm > g18.diameter_mm);
        assert_eq!(Bending::new(&p.needles, &g18).force_n(50.0), 0.0);
        assert!(Bending::new(&p.needles, &g16).force_n(50.0) > 0.5);
        let coned = Needle::new(TipType::Coned, 1.27).unwrap();
        let triangular = Needle::new(TipType::Triangular, 1.27).unwrap();
        assert!(Bending::new(&p.needles, &coned).force_n(40.0) > 0.0);
        assert!(Bending::new(&p.needles, &triangular).force_n(40.0) < 0.0);
        let err = Needle::from_gauge(&p.needles, TipType::Beveled, "22G").unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown gauge `22G`; known gauges: 16G, 17G, 18G"
        );
        assert!(Needle::new(TipType::Beveled, 5.0).is_err());
    }
}
