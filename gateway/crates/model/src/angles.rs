//! Needle angles (sections 5.2.4 and 6.6) in the patient frame.
//!
//! The patient frame: `x` to the patient's left, `y` towards the head, `z` out of the back
//! (posterior). At the insertion site the skin is the plane `z = 0` and the coronal plane's normal
//! is `+z`. A needle's direction points from its hub to its tip, so inserting means `z < 0`.

use nalgebra::Vector3;

/// The needle's vertical and horizontal angles, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NeedleAngles {
    /// The needle's projection on the sagittal (`y`-`z`) plane against the coronal normal,
    /// positive when the tip points towards the head (the midline target is 10-15 degrees).
    pub vertical_deg: f64,
    /// Its projection on the transverse (`x`-`z`) plane against the coronal normal, positive
    /// towards the patient's left (the midline target is about 0).
    pub horizontal_deg: f64,
}

impl NeedleAngles {
    /// The angles of a needle pointing along `direction` (any length but zero).
    pub fn of(direction: &Vector3<f64>) -> Self {
        let inward = -direction.z;
        Self {
            vertical_deg: direction.y.atan2(inward).to_degrees(),
            horizontal_deg: direction.x.atan2(inward).to_degrees(),
        }
    }

    /// The unit direction with these angles (the inverse of [`NeedleAngles::of`]).
    pub fn direction(&self) -> Vector3<f64> {
        let v = Vector3::new(
            self.horizontal_deg.to_radians().tan(),
            self.vertical_deg.to_radians().tan(),
            -1.0,
        );
        v.normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perpendicular_and_tilted_needles() {
        let a = NeedleAngles::of(&Vector3::new(0.0, 0.0, -1.0));
        assert_eq!((a.vertical_deg, a.horizontal_deg), (0.0, 0.0));
        // 12 degrees towards the head, on the midline.
        let d = Vector3::new(0.0, 12f64.to_radians().sin(), -12f64.to_radians().cos());
        let a = NeedleAngles::of(&d);
        assert!((a.vertical_deg - 12.0).abs() < 1e-9 && a.horizontal_deg.abs() < 1e-12);
        // 5 degrees off the midline, to the right.
        let a = NeedleAngles::of(&Vector3::new(-(5f64.to_radians().tan()), 0.0, -1.0));
        assert!((a.horizontal_deg + 5.0).abs() < 1e-9);
        let back = NeedleAngles {
            vertical_deg: 13.0,
            horizontal_deg: -4.0,
        };
        let again = NeedleAngles::of(&back.direction());
        assert!(
            (again.vertical_deg - 13.0).abs() < 1e-9 && (again.horizontal_deg + 4.0).abs() < 1e-9
        );
    }
}
