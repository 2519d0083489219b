//! Checks of the assembled model at full extension.
//!
//! - Fibre through bone: the straight line between a fibre's ends, sampled every 0.25 mm, is
//!   tested against each bone's closed surface; the deepest sample inside a bone is the fibre's
//!   depth in it. Samples within `2 × max insertion distance` of an end fixed to that bone are
//!   skipped: an insertion may lie that far inside its own bone.
//! - Initial contact: each pair evaluated in the reference pose (depth and IMPACT force), or
//!   with one side moved (the meniscus lift).

use nalgebra::Point3;

use crate::mechanics::contact::{evaluate, BodyState, ContactCache, ContactParams, ContactSurface};
use crate::mesh::distance::DistanceField;
use crate::mesh::TriMesh;

/// A bone surface for [`deepest_in_bone`].
pub struct Bone<'a> {
    /// The tissue name (femur, tibia, fibula, patella).
    pub name: &'a str,
    /// The body it belongs to.
    pub body: &'a str,
    pub field: &'a DistanceField,
}

/// The deepest point of the segment `a`–`b` inside any of `bones` (mm) and which bone;
/// `a_body`/`b_body` are the bodies the ends are fixed to, `skip_mm` the length near an end
/// that is not tested against that end's own body's bones.
pub fn deepest_in_bone(
    a: &Point3<f64>,
    b: &Point3<f64>,
    [a_body, b_body]: [&str; 2],
    bones: &[Bone],
    skip_mm: f64,
) -> (f64, Option<String>) {
    let length = (b - a).norm();
    let steps = (length / 0.25).ceil().max(1.0) as usize;
    let mut deepest = (0.0, None);
    for bone in bones {
        let samples: Vec<Point3<f64>> = (1..steps)
            .map(|i| i as f64 / steps as f64)
            .filter(|t| {
                let from_a = t * length;
                let from_b = (1.0 - t) * length;
                !(bone.body == a_body && from_a < skip_mm
                    || bone.body == b_body && from_b < skip_mm)
            })
            .map(|t| a + (b - a) * t)
            .collect();
        if samples.is_empty() {
            continue;
        }
        let probe = TriMesh {
            vertices: samples,
            triangles: vec![],
        };
        let depth = bone.field.max_penetration(&probe, 50.0);
        if depth > deepest.0 {
            deepest = (depth, Some(bone.name.to_string()));
        }
    }
    deepest
}

/// Depth (mm) and force (N) of a pair in the reference pose, A moved by `a_shift_mm`.
pub fn initial_contact(
    a: &ContactSurface,
    b: &ContactSurface,
    params: &ContactParams,
    a_shift_mm: nalgebra::Vector3<f64>,
) -> (f64, f64) {
    let rest = BodyState::at_rest(nalgebra::Isometry3::identity());
    let moved = BodyState::at_rest(nalgebra::Isometry3::translation(
        a_shift_mm.x,
        a_shift_mm.y,
        a_shift_mm.z,
    ));
    let contact = evaluate(a, &moved, b, &rest, params, &mut ContactCache::default());
    let depth = contact
        .patches
        .iter()
        .map(|p| p.depth_mm)
        .fold(0.0, f64::max);
    let force = nalgebra::Vector3::from(contact.force_on_a).norm();
    (depth, force)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::cuboid;

    #[test]
    fn a_line_through_a_box_is_found_and_one_beside_it_is_not() {
        let block = cuboid(Point3::new(-5.0, -5.0, -5.0), Point3::new(5.0, 5.0, 5.0));
        let field = DistanceField::new(&block).unwrap();
        let bones = [Bone {
            name: "femur",
            body: "femur",
            field: &field,
        }];
        let through = deepest_in_bone(
            &Point3::new(-20.0, 0.0, 1.0),
            &Point3::new(20.0, 0.0, 1.0),
            ["tibia", "tibia"],
            &bones,
            4.0,
        );
        assert!((through.0 - 4.0).abs() < 0.01, "{through:?}");
        assert_eq!(through.1.as_deref(), Some("femur"));
        let beside = deepest_in_bone(
            &Point3::new(-20.0, 6.0, 1.0),
            &Point3::new(20.0, 6.0, 1.0),
            ["tibia", "tibia"],
            &bones,
            4.0,
        );
        assert_eq!(beside.0, 0.0);
        // An insertion 1 mm inside its own bone is not "through" it.
        let inserted = deepest_in_bone(
            &Point3::new(4.0, 0.0, 0.0),
            &Point3::new(20.0, 0.0, 0.0),
            ["femur", "tibia"],
            &bones,
            4.0,
        );
        assert_eq!(inserted.0, 0.0);
    }
}
