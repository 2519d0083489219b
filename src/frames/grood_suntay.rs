//! The joint coordinate system of Grood & Suntay (1983) for kneeprep's frames.
//!
//! Both bone frames have X along the long axis pointing distally and Y along the medial–lateral
//! axis pointing laterally; Z = X × Y is therefore posterior on a right knee and anterior on a
//! left one. The JCS axes are e1 = femoral Y (flexion axis, fixed in the femur), e3 = tibial X
//! (long axis, fixed in the tibia) and the floating e2 = (e3 × e1)/|e3 × e1|. The relative
//! rotation is exactly femcs_R_tibcs = R_Y(α) · R_Z(β) · R_X(γ), with
//! α the angle from femoral Z to e2 about e1, β = asin(e1 · e3), γ the angle from e2 to tibial
//! Z about e3. The translation of the tibial origin from the femoral origin is decomposed along
//! the non-orthogonal (e1, e2, e3): d = q1 e1 + q2 e2 + q3 e3.
//!
//! Anatomical signs, the same meaning on both sides (s = +1 for a left knee, −1 for a right):
//!
//! | coordinate | value | positive means |
//! |---|---|---|
//! | flexion | s · α | the tibia rotated posteriorly |
//! | varus | −β | the distal tibia moved medially (adduction) |
//! | internal | s · γ | the anterior tibia turned medially |
//! | medial | −q1 | the tibial origin medial of the femoral one |
//! | anterior | s · q2 | the tibial origin anterior |
//! | proximal | −q3 | the tibial origin proximal (negative: the tibia lies below) |

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::config::Side;

/// Grood–Suntay coordinates (radians and millimetres; see the module table for signs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointCoordinates {
    pub flexion_rad: f64,
    pub varus_rad: f64,
    pub internal_rad: f64,
    pub medial_mm: f64,
    pub anterior_mm: f64,
    pub proximal_mm: f64,
}

/// The header of a kinematics table, its columns in [`JointCoordinates::table_row`]'s order.
pub const TABLE_HEADER: &str =
    "flexion_deg,varus_deg,internal_deg,medial_mm,anterior_mm,proximal_mm";

impl JointCoordinates {
    /// The coordinates as a kinematics table's row ([`TABLE_HEADER`]): the rotations in
    /// degrees, the translations in millimetres, each with `decimals` decimals.
    pub fn table_row(&self, decimals: usize) -> String {
        [
            self.flexion_rad.to_degrees(),
            self.varus_rad.to_degrees(),
            self.internal_rad.to_degrees(),
            self.medial_mm,
            self.anterior_mm,
            self.proximal_mm,
        ]
        .map(|v| format!("{v:.decimals$}"))
        .join(",")
    }
}

/// s of the module table: +1 for a left knee, −1 for a right one — the sign that turns the
/// frames' Z (posterior on a right knee, anterior on a left) into anterior.
pub(crate) fn side_sign(side: Side) -> f64 {
    match side {
        Side::Left => 1.0,
        Side::Right => -1.0,
    }
}

fn signed_angle(from: &Vector3<f64>, to: &Vector3<f64>, axis: &Vector3<f64>) -> f64 {
    from.cross(to).dot(axis).atan2(from.dot(to))
}

/// The coordinates of the tibia relative to the femur, from the poses of their frames. All
/// NaN when the tibial long axis is parallel to the femoral flexion axis (no JCS exists).
pub fn coordinates(
    world_from_femcs: &Isometry3<f64>,
    world_from_tibcs: &Isometry3<f64>,
    side: Side,
) -> JointCoordinates {
    let femcs_from_tibcs = world_from_femcs.inverse() * world_from_tibcs;
    let r = femcs_from_tibcs.rotation.to_rotation_matrix();
    let (e1, e3) = (Vector3::y(), r.matrix().column(0).into_owned());
    let e2 = e3
        .cross(&e1)
        .try_normalize(1e-12)
        .unwrap_or(Vector3::repeat(f64::NAN));
    let alpha = signed_angle(&Vector3::z(), &e2, &e1);
    let beta = e1.dot(&e3).clamp(-1.0, 1.0).asin();
    let gamma = signed_angle(&e2, &r.matrix().column(2).into_owned(), &e3);
    let d = femcs_from_tibcs.translation.vector;
    // e1, e2, e3 span space unless the tibial axis lies along the flexion axis (90° of
    // varus), where the decomposition does not exist: NaN then, for the caller to refuse.
    let q = Matrix3::from_columns(&[e1, e2, e3])
        .try_inverse()
        .map_or(Vector3::repeat(f64::NAN), |inverse| inverse * d);
    let s = side_sign(side);
    JointCoordinates {
        flexion_rad: s * alpha,
        varus_rad: -beta,
        internal_rad: s * gamma,
        medial_mm: -q[0],
        anterior_mm: s * q[1],
        proximal_mm: -q[2],
    }
}

/// The tibial frame's pose in the femoral frame for given coordinates (the inverse of
/// [`coordinates`]).
pub fn femcs_from_tibcs(c: &JointCoordinates, side: Side) -> Isometry3<f64> {
    let s = side_sign(side);
    let (alpha, beta, gamma) = (s * c.flexion_rad, -c.varus_rad, s * c.internal_rad);
    let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), alpha)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), beta)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), gamma);
    let e1 = Vector3::y();
    let e3 = rotation * Vector3::x();
    let e2 = e3.cross(&e1).normalize();
    let d = e1 * -c.medial_mm + e2 * (s * c.anterior_mm) + e3 * -c.proximal_mm;
    Isometry3::from_parts(Translation3::from(d), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn right_femur() -> Isometry3<f64> {
        // Right knee in RAS: X distal (−S), Y lateral (+R), Z = X × Y posterior (−A).
        let r = Matrix3::from_columns(&[-Vector3::z(), Vector3::x(), -Vector3::y()]);
        Isometry3::from_parts(
            Translation3::new(3.0, -4.0, 10.0),
            UnitQuaternion::from_matrix(&r),
        )
    }

    fn left_femur() -> Isometry3<f64> {
        let r = Matrix3::from_columns(&[-Vector3::z(), -Vector3::x(), Vector3::y()]);
        Isometry3::from_parts(
            Translation3::new(-3.0, -4.0, 10.0),
            UnitQuaternion::from_matrix(&r),
        )
    }

    /// The tibia of `femur` moved by a rotation about a world axis through the femoral origin.
    fn tibia_rotated(
        femur: &Isometry3<f64>,
        world_axis: Vector3<f64>,
        angle: f64,
        drop_mm: f64,
    ) -> Isometry3<f64> {
        let rot =
            UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(world_axis), angle);
        let origin = femur.translation.vector;
        let below = Vector3::new(0.0, 0.0, -drop_mm);
        Isometry3::from_parts(
            Translation3::from(origin + rot * below),
            rot * femur.rotation,
        )
    }

    #[test]
    fn pure_motions_have_anatomical_signs_on_both_sides() {
        let a = 20f64.to_radians();
        for (femur, lateral) in [(right_femur(), Vector3::x()), (left_femur(), -Vector3::x())] {
            let side = if lateral.x > 0.0 {
                Side::Right
            } else {
                Side::Left
            };
            let medial = -lateral;
            let (distal, anterior) = (-Vector3::z(), Vector3::y());
            // Each motion as a rotation taking one anatomical direction towards another.
            // Flexion: the distal tibia swings posteriorly.
            let flex = tibia_rotated(&femur, distal.cross(&-anterior), a, 0.0);
            let c = coordinates(&femur, &flex, side);
            assert!(
                (c.flexion_rad - a).abs() < 1e-12
                    && c.varus_rad.abs() < 1e-12
                    && c.internal_rad.abs() < 1e-12,
                "{side:?} {c:?}"
            );
            // Varus: the distal tibia moves medially.
            let var = tibia_rotated(&femur, distal.cross(&medial), a, 0.0);
            let c = coordinates(&femur, &var, side);
            assert!(
                (c.varus_rad - a).abs() < 1e-12 && c.flexion_rad.abs() < 1e-12,
                "{side:?} {c:?}"
            );
            // Internal rotation: the anterior tibia turns medially.
            let int = tibia_rotated(&femur, anterior.cross(&medial), a, 0.0);
            let c = coordinates(&femur, &int, side);
            assert!(
                (c.internal_rad - a).abs() < 1e-12
                    && c.flexion_rad.abs() < 1e-12
                    && c.varus_rad.abs() < 1e-12,
                "{side:?} {c:?}"
            );
            // Translations: tibia 40 mm below, 2 mm medial, 3 mm anterior.
            let mut moved = femur;
            moved.translation.vector +=
                Vector3::new(0.0, 0.0, -40.0) + medial * 2.0 + Vector3::new(0.0, 3.0, 0.0);
            let c = coordinates(&femur, &moved, side);
            assert!(
                (c.proximal_mm + 40.0).abs() < 1e-9
                    && (c.medial_mm - 2.0).abs() < 1e-9
                    && (c.anterior_mm - 3.0).abs() < 1e-9,
                "{side:?} {c:?}"
            );
        }
    }

    #[test]
    fn no_joint_coordinates_along_the_flexion_axis() {
        let femur = right_femur();
        // The tibial X along the femoral Y: 90° of varus.
        let tibia = femur
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
            );
        let c = coordinates(&femur, &tibia, Side::Right);
        assert!(c.proximal_mm.is_nan() && c.flexion_rad.is_nan());
    }

    #[test]
    fn round_trip_through_poses() {
        let c = JointCoordinates {
            flexion_rad: 1.1,
            varus_rad: -0.07,
            internal_rad: 0.25,
            medial_mm: 1.5,
            anterior_mm: -4.0,
            proximal_mm: -38.0,
        };
        for (side, femur) in [(Side::Right, right_femur()), (Side::Left, left_femur())] {
            let tibia = femur * femcs_from_tibcs(&c, side);
            let back = coordinates(&femur, &tibia, side);
            for (x, y) in [
                (back.flexion_rad, c.flexion_rad),
                (back.varus_rad, c.varus_rad),
                (back.internal_rad, c.internal_rad),
                (back.medial_mm, c.medial_mm),
                (back.anterior_mm, c.anterior_mm),
                (back.proximal_mm, c.proximal_mm),
            ] {
                assert!((x - y).abs() < 1e-9, "{side:?}: {back:?}");
            }
        }
    }
}
