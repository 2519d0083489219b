//! The nearest point of a mesh to a point that moves little between queries, answered from the
//! few triangles near where it was instead of a search of the whole hierarchy.
//!
//! A [`Neighbourhood`] holds every triangle of the mesh that lies within `radius` of the point
//! `at` where it was gathered; every other triangle lies farther than that (or, when the set
//! was full, at least as far as the nearest one left out). A point q at m = |q − at| is then at
//! least radius − m from every triangle outside the set, so when the set's nearest triangle
//! lies at d < radius − m it is the mesh's nearest. A contact vertex inside the other surface
//! moves by hundredths of a millimetre between a Newton solve's evaluations, and a set gathered
//! a quarter of a millimetre wider than its distance answers it from the few triangles that
//! could be nearer than the best so far (the set is kept in order of distance from `at`),
//! where the hierarchy search costs a descent from the root.
//!
//! The answer is the triangle least by (distance, index) and the projection onto it, with the
//! inside test of parry's oriented `TriMesh` (the angle-weighted pseudo-normal of the feature the
//! point projects onto; Bærentzen and Aanæs 2005): a function of the point alone, whichever set
//! answered it, and the hierarchy search's answer — unless two triangles lie at exactly the same
//! distance with different nearest points, where each picks one by its own order. Triangles
//! sharing the vertex a point projects to tie with the same point and pseudo-normal.

use nalgebra::Point3;
use parry3d_f64::math::Vector;
use parry3d_f64::query::{PointProjection, PointQuery, PointQueryWithLocation};
use parry3d_f64::shape::{TriMesh as ParryMesh, TrianglePointLocation};

/// Most triangles a neighbourhood holds; gathering more keeps the nearest ones and shrinks the
/// radius to the nearest one left out.
const CAPACITY: usize = 24;

/// Slack (mm) on the certificate, for the rounding of distances computed from different sides.
const ROUNDING_MM: f64 = 1e-9;

/// The triangles of a mesh within `radius` (mm) of `at` (the mesh's frame); see the module docs.
#[derive(Debug, Clone, Copy)]
pub struct Neighbourhood {
    at: Point3<f64>,
    radius: f64,
    len: u8,
    /// In order of their distance from `at`, which (rounded down to f32, mm) is kept in
    /// `distance_at`: a triangle lies at least that less the point's motion from it, so the
    /// search stops at the first one that cannot be nearer than the best so far.
    triangles: [u32; CAPACITY],
    distance_at: [f32; CAPACITY],
}

impl Default for Neighbourhood {
    /// Holds nothing and certifies nothing.
    fn default() -> Self {
        Self {
            at: Point3::origin(),
            radius: 0.0,
            len: 0,
            triangles: [0; CAPACITY],
            distance_at: [0.0; CAPACITY],
        }
    }
}

/// The nearest point of a mesh: its triangle and parry's projection onto it, `is_inside` by the
/// pseudo-normal test, `subshape` the triangle.
#[derive(Debug, Clone, Copy)]
pub struct Nearest {
    pub triangle: u32,
    pub projection: PointProjection,
}

impl Neighbourhood {
    /// Every triangle of `mesh` within `radius` (mm) of `at`, or the 24 nearest of them.
    pub fn gather(mesh: &ParryMesh, at: &Point3<f64>, radius: f64) -> Self {
        let q = Vector::new(at.x, at.y, at.z);
        let mut found: Vec<(f64, u32)> = mesh
            .bvh()
            .leaves(|node| node.aabb().distance_to_local_point(q, true) <= radius)
            .filter_map(|t| {
                let d = mesh.triangle(t).distance_to_local_point(q, false);
                (d <= radius).then_some((d, t))
            })
            .collect();
        found.sort_unstable_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        let mut radius = radius;
        if found.len() > CAPACITY {
            radius = found[CAPACITY].0;
            found.truncate(CAPACITY);
        }
        let mut triangles = [0; CAPACITY];
        let mut distance_at = [0.0; CAPACITY];
        for (k, &(d, t)) in found.iter().enumerate() {
            triangles[k] = t;
            let rounded = d as f32;
            distance_at[k] = if f64::from(rounded) > d {
                rounded.next_down()
            } else {
                rounded
            };
        }
        Self {
            at: *at,
            radius,
            len: found.len() as u8,
            triangles,
            distance_at,
        }
    }

    /// The nearest point of `mesh` to `p` (the mesh's frame) if this set certifies it.
    pub fn nearest(&self, mesh: &ParryMesh, p: &Point3<f64>) -> Option<Nearest> {
        let q = Vector::new(p.x, p.y, p.z);
        let moved = (p - self.at).norm();
        let mut best: Option<(f64, u32, PointProjection, TrianglePointLocation)> = None;
        let len = self.len as usize;
        for (&t, &at) in self.triangles[..len].iter().zip(&self.distance_at[..len]) {
            if best
                .as_ref()
                .is_some_and(|&(bd, ..)| f64::from(at) - moved - ROUNDING_MM > bd)
            {
                break;
            }
            let (projection, location) = mesh
                .triangle(t)
                .project_local_point_and_get_location(q, false);
            let d = (projection.point - q).length();
            if best
                .as_ref()
                .is_none_or(|&(bd, bt, ..)| d < bd || (d == bd && t < bt))
            {
                best = Some((d, t, projection, location));
            }
        }
        let (d, triangle, mut projection, location) = best?;
        if d + moved + ROUNDING_MM >= self.radius {
            return None;
        }
        if let Some(pseudo) = mesh.pseudo_normals_if_oriented() {
            let normal = match location {
                TrianglePointLocation::OnFace(..) | TrianglePointLocation::OnSolid => {
                    Some(mesh.triangle(triangle).scaled_normal())
                }
                TrianglePointLocation::OnEdge(i, _) => pseudo
                    .edges_pseudo_normal
                    .get(triangle as usize)
                    .map(|n| n[i as usize]),
                TrianglePointLocation::OnVertex(i) => pseudo
                    .vertices_pseudo_normal
                    .get(mesh.indices()[triangle as usize][i as usize] as usize)
                    .copied(),
            };
            if let Some(normal) = normal {
                projection.is_inside = (q - projection.point).dot(normal) <= 0.0;
            }
        }
        projection.subshape = triangle;
        Some(Nearest {
            triangle,
            projection,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::distance::oriented_hierarchy;
    use crate::mesh::shapes;

    fn sphere_mesh() -> ParryMesh {
        oriented_hierarchy(&shapes::icosphere(Point3::origin(), 10.0, 4)).unwrap()
    }

    /// Points near a sphere of 10 mm (edges about 0.6 mm), each queried from a set gathered where
    /// it was 0–0.4 mm before, 0.25 mm wider than its distance: a certified answer is parry's
    /// full search's nearest point and side, and a set gathered at the point itself always
    /// certifies.
    #[test]
    fn a_certified_answer_is_the_hierarchy_search_s() {
        let mesh = sphere_mesh();
        let (mut certified, mut refused) = (0, 0);
        for i in 0..2000 {
            let f = i as f64;
            let direction =
                nalgebra::Vector3::new((f * 0.37).sin(), (f * 0.71).cos(), (f * 0.13).sin())
                    .normalize();
            let radius = 10.0 + 0.6 * (f * 0.29).sin();
            let p = Point3::from(direction * radius);
            let step = nalgebra::Vector3::new((f * 1.3).cos(), (f * 0.5).sin(), (f * 2.1).cos())
                .normalize()
                * 0.4
                * (f * 0.9).sin().abs();
            let at = p - step;
            let depth = (p.coords.norm() - 10.0).abs();
            let here = Neighbourhood::gather(&mesh, &p, depth + 0.25);
            assert!(
                here.nearest(&mesh, &p).is_some(),
                "a set gathered at the point answers it"
            );
            let q = Vector::new(p.x, p.y, p.z);
            let exact = mesh.project_local_point(q, false);
            match Neighbourhood::gather(&mesh, &at, depth + 0.25).nearest(&mesh, &p) {
                Some(n) => {
                    certified += 1;
                    assert!(
                        (n.projection.point - exact.point).length() < 1e-12,
                        "point {i}"
                    );
                    assert_eq!(n.projection.is_inside, exact.is_inside, "side {i}");
                    if depth > 0.05 {
                        assert_eq!(n.projection.is_inside, p.coords.norm() < 10.0, "truth {i}");
                    }
                }
                None => refused += 1,
            }
        }
        assert!(
            certified > 500 && refused > 500,
            "{certified} certified, {refused} refused"
        );
    }

    /// A set that lost a triangle nearer than its radius would answer wrongly: the certificate
    /// must refuse a point that has moved as far as the radius.
    #[test]
    fn a_point_moved_beyond_the_radius_is_refused() {
        let mesh = sphere_mesh();
        let at = Point3::new(0.0, 0.0, 9.8);
        let set = Neighbourhood::gather(&mesh, &at, 0.45);
        assert!(set.nearest(&mesh, &at).is_some());
        assert!(set.nearest(&mesh, &Point3::new(0.3, 0.0, 9.8)).is_none());
    }
}
