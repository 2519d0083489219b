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

/// A bone surface for [`deepest_in_bone`].
pub struct Bone<'a> {
    /// The tissue name (femur, tibia, fibula, patella).
    pub name: &'a str,
    /// The body it belongs to.
    pub body: &'a str,
    pub field: &'a DistanceField,
}

/// The body an insertion on `body` counts as fixed to for the insertion skip of
/// [`deepest_in_bone`]: the sMCL's wrapping spheres ride on the tibia.
pub fn bone_body(body: &str) -> &str {
    if body.starts_with("smcl_sphere") {
        "tibia"
    } else {
        body
    }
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
        // The last sample measured outside and its clearance: the distance to a surface
        // changes no faster than the point moves, so samples nearer to it than that are
        // outside too and need no query.
        let mut clear: Option<(Point3<f64>, f64)> = None;
        for i in 1..steps {
            let t = i as f64 / steps as f64;
            let (from_a, from_b) = (t * length, (1.0 - t) * length);
            if bone.body == a_body && from_a < skip_mm || bone.body == b_body && from_b < skip_mm {
                continue;
            }
            let p = a + (b - a) * t;
            if clear.is_some_and(|(at, clearance)| (p - at).norm() < clearance) {
                continue;
            }
            let depth = bone.field.signed_depth(&p, 50.0);
            if depth > deepest.0 {
                deepest = (depth, Some(bone.name.to_string()));
            }
            clear = (depth < 0.0).then_some((p, -depth));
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

    /// A 10 mm cube about the origin.
    fn block() -> DistanceField {
        DistanceField::new(&cuboid(
            Point3::new(-5.0, -5.0, -5.0),
            Point3::new(5.0, 5.0, 5.0),
        ))
        .unwrap()
    }

    fn femur(field: &DistanceField) -> [Bone<'_>; 1] {
        [Bone {
            name: "femur",
            body: "femur",
            field,
        }]
    }

    #[test]
    fn a_line_through_a_box_is_found_and_one_beside_it_is_not() {
        let field = block();
        let bones = femur(&field);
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

    /// Samples nearer to the last outside sample than its clearance are not queried: a line
    /// that runs far from a block and then clips a slab 0.4 mm deep gets the depth that
    /// querying every sample gives, bit for bit.
    #[test]
    fn passing_by_samples_within_the_clearance_misses_no_depth() {
        let field = block();
        let bones = femur(&field);
        // From 30 mm away, grazing the top face: at most 0.4 mm under it.
        let (a, b) = (Point3::new(-40.0, 0.0, 25.0), Point3::new(3.0, 0.0, 4.6));
        let (depth, _) = deepest_in_bone(&a, &b, ["tibia", "tibia"], &bones, 4.0);
        let steps = ((b - a).norm() / 0.25).ceil() as usize;
        let every = (1..steps)
            .map(|i| field.signed_depth(&(a + (b - a) * (i as f64 / steps as f64)), 50.0))
            .fold(0.0, f64::max);
        assert!(every > 0.1, "the line enters the block: {every}");
        assert_eq!(depth, every);
    }
}
