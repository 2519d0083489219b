//! The finite helical axis (screw axis) of a rigid displacement, after Spoor & Veldpaus (1980,
//! J Biomech 13:391) and Woltring et al. (1985, J Biomech 18:379).
//!
//! Every rigid displacement x ↦ R x + t (R ≠ I) is a turn by φ about one line, the helical
//! axis, and a slide d along it. With n and φ the axis and angle of R (0 < φ ≤ π):
//!
//! d = n · t,   s = ½ (t − d n) + ½ cot(φ/2) (n × t),
//!
//! s the point of the axis nearest the origin of the frame the displacement is written in.
//! Unlike the Grood–Suntay angles, the axis needs no reference axis: it says about which line
//! a knee actually flexed, which can then be compared with the flexion axis a frame assumes.

use nalgebra::{Isometry3, Point3, Vector3};

/// The helical axis of a displacement, in the frame the displacement is written in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HelicalAxis {
    /// Unit direction; the displacement turns by `angle_rad` about it, right-handed.
    pub direction: Vector3<f64>,
    /// φ, in (0, π] (rad).
    pub angle_rad: f64,
    /// The point of the axis nearest the frame's origin (mm).
    pub point_mm: Point3<f64>,
    /// d, the slide along `direction` (mm).
    pub slide_mm: f64,
}

impl HelicalAxis {
    /// The same axis described with its direction flipped, so that it points along the half
    /// space of `toward` (the angle changes sign, the line and the motion do not).
    pub fn oriented_along(self, toward: &Vector3<f64>) -> (Vector3<f64>, f64, f64) {
        if self.direction.dot(toward) < 0.0 {
            (-self.direction, -self.angle_rad, -self.slide_mm)
        } else {
            (self.direction, self.angle_rad, self.slide_mm)
        }
    }
}

/// The helical axis of `displacement` (x ↦ R x + t); `None` when it turns by less than
/// 1e-9 rad, where the axis is not defined (a translation has none).
pub fn finite_helical_axis(displacement: &Isometry3<f64>) -> Option<HelicalAxis> {
    let (axis, angle) = displacement.rotation.axis_angle()?;
    if angle < 1e-9 {
        return None;
    }
    let n = axis.into_inner();
    let t = displacement.translation.vector;
    let slide = n.dot(&t);
    let point = 0.5 * (t - slide * n) + 0.5 / (0.5 * angle).tan() * n.cross(&t);
    Some(HelicalAxis {
        direction: n,
        angle_rad: angle,
        point_mm: Point3::from(point),
        slide_mm: slide,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, Unit, UnitQuaternion};

    /// A turn by `angle` about the line through `point` along `direction`, then a slide along it.
    fn screw(
        direction: Vector3<f64>,
        point: Point3<f64>,
        angle: f64,
        slide: f64,
    ) -> Isometry3<f64> {
        let n = Unit::new_normalize(direction);
        let turn = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&n, angle),
        );
        Translation3::from(point.coords + slide * n.into_inner())
            * turn
            * Translation3::from(-point.coords)
    }

    #[test]
    fn recovers_a_known_screw_within_1e_12() {
        let direction = Vector3::new(-0.2, 0.95, 0.15).normalize();
        // Any point of the line; the nearest one to the origin is what comes back.
        let on_line = Point3::new(3.0, -4.0, 12.0);
        let nearest = on_line - direction * direction.dot(&on_line.coords);
        for angle in [1e-3, 0.3, 1.5, 3.0] {
            let axis = finite_helical_axis(&screw(direction, on_line, angle, 2.5)).unwrap();
            assert!((axis.direction - direction).norm() < 1e-12, "{angle}");
            assert!((axis.angle_rad - angle).abs() < 1e-12, "{angle}");
            assert!((axis.slide_mm - 2.5).abs() < 1e-9, "{angle}");
            // The point's rounding error grows as cot(φ/2) for tiny turns.
            assert!((axis.point_mm - nearest).norm() < 1e-8, "{angle}");
        }
    }

    #[test]
    fn a_turn_the_other_way_is_the_same_line_reversed() {
        let direction = Vector3::new(0.1, 1.0, -0.3).normalize();
        let on_line = Point3::new(-5.0, 0.0, 7.0);
        let axis = finite_helical_axis(&screw(direction, on_line, -0.8, 1.0)).unwrap();
        assert!((axis.direction + direction).norm() < 1e-12);
        assert!((axis.angle_rad - 0.8).abs() < 1e-12);
        let (along, angle, slide) = axis.oriented_along(&Vector3::y());
        assert!((along - direction).norm() < 1e-12);
        assert!((angle + 0.8).abs() < 1e-12 && (slide - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_pure_translation_has_no_axis() {
        let slide = Isometry3::translation(1.0, 2.0, 3.0);
        assert!(finite_helical_axis(&slide).is_none());
    }
}
