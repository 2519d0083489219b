//! Point-to-surface distances between meshes, on parry3d's bounding-volume hierarchy.
//!
//! parry3d 0.31 is built on glam; meshes convert at this boundary only. Its `TriMesh` needs the
//! `ORIENTED` flag (angle-weighted pseudo-normals) to tell inside from outside.

use parry3d_f64::math::Vector;
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{TriMesh as ParryMesh, TriMeshFlags};
use rayon::prelude::*;

use super::TriMesh;

/// parry's hierarchy over `mesh` with the `ORIENTED` flag (angle-weighted pseudo-normals), so that
/// its projections tell inside from outside; `None` when the mesh has no triangles.
pub fn oriented_hierarchy(mesh: &TriMesh) -> Option<ParryMesh> {
    let vertices = mesh
        .vertices
        .iter()
        .map(|p| Vector::new(p.x, p.y, p.z))
        .collect();
    ParryMesh::with_flags(vertices, mesh.triangles.clone(), TriMeshFlags::ORIENTED).ok()
}

/// A mesh prepared for distance queries.
pub struct DistanceField {
    mesh: ParryMesh,
}

impl DistanceField {
    /// Build the hierarchy over `mesh` (a closed, outward mesh for inside tests).
    /// `None` when the mesh has no triangles.
    pub fn new(mesh: &TriMesh) -> Option<Self> {
        oriented_hierarchy(mesh).map(|mesh| Self { mesh })
    }

    /// The field over a hierarchy already built by [`DistanceField::new`]'s rules (the
    /// `ORIENTED` flag), such as a contact surface's: the same answers without building it
    /// again, which for a femur of 300 k triangles takes about a second.
    pub(crate) fn from_oriented(mesh: ParryMesh) -> Self {
        Self { mesh }
    }

    /// The point of this surface nearest to `p`.
    pub fn closest_point(&self, p: &nalgebra::Point3<f64>) -> nalgebra::Point3<f64> {
        let q = self
            .mesh
            .project_local_point(Vector::new(p.x, p.y, p.z), false)
            .point;
        nalgebra::Point3::new(q.x, q.y, q.z)
    }

    /// Unsigned distance (mm) from each vertex of `points` to this surface.
    pub fn distances(&self, points: &TriMesh) -> Vec<f64> {
        points
            .vertices
            .par_iter()
            .map(|p| {
                let q = Vector::new(p.x, p.y, p.z);
                (self.mesh.project_local_point(q, false).point - q).length()
            })
            .collect()
    }

    /// The deepest any vertex of `points` lies inside this surface (mm), looking no deeper
    /// than `max_depth_mm` (deeper vertices count as `max_depth_mm`); 0 when none is inside.
    pub fn max_penetration(&self, points: &TriMesh, max_depth_mm: f64) -> f64 {
        points
            .vertices
            .par_iter()
            .map(|p| self.signed_depth(p, max_depth_mm).max(0.0))
            .reduce(|| 0.0, f64::max)
    }

    /// How deep `p` lies inside this surface (mm, positive; at most `max_depth_mm`), or how far
    /// outside it is (negative: minus its distance, at most `max_depth_mm`).
    pub fn signed_depth(&self, p: &nalgebra::Point3<f64>, max_depth_mm: f64) -> f64 {
        let q = Vector::new(p.x, p.y, p.z);
        let sign = if self.mesh.contains_local_point(q) {
            1.0
        } else {
            -1.0
        };
        match self
            .mesh
            .project_local_point_with_max_dist(q, false, max_depth_mm)
        {
            Some(proj) => sign * (proj.point - q).length(),
            None => sign * max_depth_mm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::measure::tests::unit_cube;

    #[test]
    fn cube_distances_and_depths() {
        let cube = unit_cube();
        let field = DistanceField::new(&cube).unwrap();
        let mut probe = cube.clone();
        // Scale about the centre: corners move 0.1·√3 outward, then inward.
        probe.map_vertices(|p| {
            nalgebra::Point3::new(0.5, 0.5, 0.5) + (p - nalgebra::Point3::new(0.5, 0.5, 0.5)) * 1.2
        });
        for d in field.distances(&probe) {
            assert!((d - 0.1 * 3f64.sqrt()).abs() < 1e-9);
        }
        assert_eq!(field.max_penetration(&probe, 1.0), 0.0);
        let mut inner = cube.clone();
        inner.map_vertices(|p| {
            nalgebra::Point3::new(0.5, 0.5, 0.5) + (p - nalgebra::Point3::new(0.5, 0.5, 0.5)) * 0.8
        });
        // Corners of the shrunk cube are 0.1 from the three nearest faces.
        assert!((field.max_penetration(&inner, 1.0) - 0.1).abs() < 1e-9);
        assert!((field.max_penetration(&inner, 0.05) - 0.05).abs() < 1e-12);
    }
}
