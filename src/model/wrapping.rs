//! The sMCL wrapping spheres (SPEC section 5): the proximal and distal sMCL fibres meet at the
//! proximal tibial insertion ~10 mm below the joint line; a small sphere sits there, tangent to
//! the tibia, on a planar joint in the tangent plane, tied to the tibia and to its neighbours by
//! 5 N/mm tension-only springs.
//!
//! Placement: the junction's nearest point on the tibial surface and the normal there (mean of
//! the vertex normals within 1.5 mm, area-weighted), which is also the normal of the planar
//! joint. The centre is the junction itself when it lies at least a radius outside the tibia
//! (the insertions file put it on soft tissue there), else the surface point moved out by the
//! radius, so that the sphere touches the bone and never sits inside it.

use nalgebra::{Point3, Vector3};

use crate::mesh::distance::DistanceField;
use crate::mesh::TriMesh;

/// A placed sphere.
#[derive(Debug, Clone, PartialEq)]
pub struct SpherePlacement {
    pub centre_mm: Point3<f64>,
    /// Outward unit normal of the tibial surface: the planar joint's normal.
    pub normal: Vector3<f64>,
}

/// Place a sphere of `radius_mm` at `junction` on `tibia` (both FemCS); `normals` are the
/// tibia's outward vertex normals ([`crate::mesh::adjacency::vertex_normals`]).
pub fn place_sphere(
    tibia: &TriMesh,
    field: &DistanceField,
    normals: &[Vector3<f64>],
    junction: &Point3<f64>,
    radius_mm: f64,
) -> Option<SpherePlacement> {
    let closest = field.closest_point(junction);
    let normal = tibia
        .vertices
        .iter()
        .zip(normals)
        .filter(|(p, _)| (*p - closest).norm() < 1.5)
        .fold(Vector3::zeros(), |a, (_, n)| a + n)
        .try_normalize(1e-12)?;
    let outside = (junction - closest).dot(&normal);
    Some(SpherePlacement {
        centre_mm: closest + normal * outside.max(radius_mm),
        normal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::icosphere;

    #[test]
    fn sphere_sits_tangent_on_a_ball() {
        let ball = icosphere(Point3::origin(), 20.0, 4);
        let field = DistanceField::new(&ball).unwrap();
        let n = crate::mesh::adjacency::vertex_normals(&ball);
        let junction = Point3::new(3.0, 19.5, 4.0);
        let s = place_sphere(&ball, &field, &n, &junction, 0.5).unwrap();
        // Centre 20.5 mm out along the junction's direction (facets: within 0.1 mm, 2°).
        assert!((s.centre_mm.coords.norm() - 20.5).abs() < 0.1);
        let radial = junction.coords.normalize();
        assert!(s.normal.dot(&radial) > 2f64.to_radians().cos());
        // A junction 2 mm off the surface is kept where it is.
        let off = Point3::from(radial * 22.0);
        let s = place_sphere(&ball, &field, &n, &off, 0.5).unwrap();
        assert!((s.centre_mm - off).norm() < 0.1, "{:?}", s.centre_mm);
    }
}
