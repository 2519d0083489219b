//! Self-intersection test: pairs of triangles without a shared vertex that cross.
//!
//! Broad phase: parry3d's BVH over the triangles; narrow phase: each edge of one triangle
//! against the other (Möller & Trumbore 1997 segment–triangle test). Two triangles that cross
//! always have an edge of one piercing the other; exactly coplanar overlaps are not counted.

use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::math::Vector;
use parry3d_f64::shape::TriMesh as ParryMesh;
use rayon::prelude::*;

use nalgebra::Point3;

use super::TriMesh;

fn segment_hits_triangle(p: Point3<f64>, q: Point3<f64>, tri: [Point3<f64>; 3]) -> bool {
    let dir = q - p;
    let (e1, e2) = (tri[1] - tri[0], tri[2] - tri[0]);
    let h = dir.cross(&e2);
    let det = e1.dot(&h);
    if det.abs() < 1e-14 * e1.norm() * e2.norm() * dir.norm() {
        return false;
    }
    let inv = 1.0 / det;
    let s = p - tri[0];
    let u = inv * s.dot(&h);
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let qv = s.cross(&e1);
    let v = inv * dir.dot(&qv);
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = inv * e2.dot(&qv);
    (0.0..=1.0).contains(&t)
}

fn triangles_cross(a: [Point3<f64>; 3], b: [Point3<f64>; 3]) -> bool {
    (0..3).any(|e| segment_hits_triangle(a[e], a[(e + 1) % 3], b))
        || (0..3).any(|e| segment_hits_triangle(b[e], b[(e + 1) % 3], a))
}

/// Number of crossing triangle pairs (each pair once).
pub fn count(mesh: &TriMesh) -> usize {
    if mesh.triangles.is_empty() {
        return 0;
    }
    let vertices: Vec<Vector> = mesh
        .vertices
        .iter()
        .map(|p| Vector::new(p.x, p.y, p.z))
        .collect();
    let Ok(parry) = ParryMesh::new(vertices, mesh.triangles.clone()) else {
        return 0;
    };
    (0..mesh.triangles.len())
        .into_par_iter()
        .map(|t| {
            let corners = mesh.corners(t);
            let lo = corners[0].inf(&corners[1]).inf(&corners[2]);
            let hi = corners[0].sup(&corners[1]).sup(&corners[2]);
            let aabb = Aabb::new(Vector::new(lo.x, lo.y, lo.z), Vector::new(hi.x, hi.y, hi.z));
            let mine = mesh.triangles[t];
            parry
                .bvh()
                .intersect_aabb(&aabb)
                .filter(|&other| {
                    let other = other as usize;
                    other > t
                        && !mesh.triangles[other].iter().any(|v| mine.contains(v))
                        && triangles_cross(corners, mesh.corners(other))
                })
                .count()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::measure::tests::unit_cube;

    #[test]
    fn cube_is_clean_and_a_pushed_corner_is_not() {
        let mut cube = unit_cube();
        assert_eq!(count(&cube), 0);
        // Push corner 7 through the opposite corner: the surface folds through itself.
        cube.vertices[7] = Point3::new(-0.5, -0.5, -0.5);
        assert!(count(&cube) > 0);
    }
}
