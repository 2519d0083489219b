//! Cutting a closed triangle mesh by a plane, keeping one side, capped: the result is closed,
//! manifold and outward again.
//!
//! Vertices within `snap_mm` of the plane are first moved onto it, so that no sliver thinner
//! than that is made, whether the plane passes near or exactly through vertices and edges.
//! Each triangle is then kept, dropped, or split where its edges cross the plane (new vertices
//! shared between neighbours). The kept part's open boundary lies in the plane; it is chained
//! into loops and each loop is closed by an ear-clipped cap, traversed against the boundary so
//! the cap faces out of the kept side.

use std::collections::HashMap;

use nalgebra::{Point2, Point3, Vector3};

use crate::geometry::section::Plane;
use crate::mesh::TriMesh;

/// Why a cut failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CutError {
    #[error("a triangle lies in the cutting plane")]
    CoplanarTriangle,
    #[error("the cut section's boundary does not close into simple loops")]
    OpenBoundary,
    #[error("a cap polygon could not be triangulated (self-touching or nested section loops)")]
    Cap,
}

/// The part of `mesh` on the side the plane's normal points to (`keep_positive`) or the other.
/// An empty mesh when nothing is on that side.
pub fn cut(
    mesh: &TriMesh,
    plane: &Plane,
    keep_positive: bool,
    snap_mm: f64,
) -> Result<TriMesh, CutError> {
    let sign = if keep_positive { 1.0 } else { -1.0 };
    let mut vertices = mesh.vertices.clone();
    let mut d: Vec<f64> = vertices
        .iter()
        .map(|p| sign * (p - plane.point).dot(&plane.normal))
        .collect();
    for (p, dv) in vertices.iter_mut().zip(d.iter_mut()) {
        if dv.abs() < snap_mm {
            *p -= plane.normal * (sign * *dv);
            *dv = 0.0;
        }
    }
    let mut out = TriMesh {
        vertices: Vec::new(),
        triangles: Vec::new(),
    };
    let mut remap: Vec<u32> = vec![u32::MAX; vertices.len()];
    let mut keep_vertex = |v: u32, out: &mut TriMesh| {
        if remap[v as usize] == u32::MAX {
            remap[v as usize] = out.vertices.len() as u32;
            out.vertices.push(vertices[v as usize]);
        }
        remap[v as usize]
    };
    let mut crossings: HashMap<(u32, u32), u32> = HashMap::new();
    for tri in &mesh.triangles {
        let s = tri.map(|v| d[v as usize]);
        if s.iter().all(|&x| x == 0.0) {
            return Err(CutError::CoplanarTriangle);
        }
        if s.iter().all(|&x| x >= 0.0) {
            let t = tri.map(|v| keep_vertex(v, &mut out));
            out.triangles.push(t);
            continue;
        }
        if s.iter().all(|&x| x <= 0.0) {
            continue;
        }
        // Walk the triangle's boundary keeping the non-negative part, inserting crossings.
        let mut polygon: Vec<u32> = Vec::with_capacity(4);
        for e in 0..3 {
            let (a, b) = (tri[e], tri[(e + 1) % 3]);
            let (da, db) = (d[a as usize], d[b as usize]);
            if da >= 0.0 {
                polygon.push(keep_vertex(a, &mut out));
            }
            if (da > 0.0 && db < 0.0) || (da < 0.0 && db > 0.0) {
                let key = (a.min(b), a.max(b));
                let id = *crossings.entry(key).or_insert_with(|| {
                    let t = da / (da - db);
                    let p =
                        vertices[a as usize] + (vertices[b as usize] - vertices[a as usize]) * t;
                    out.vertices.push(p);
                    out.vertices.len() as u32 - 1
                });
                polygon.push(id);
            }
        }
        for i in 1..polygon.len().saturating_sub(1) {
            out.triangles.push([polygon[0], polygon[i], polygon[i + 1]]);
        }
    }
    // Drop triangles squeezed to nothing by the snapping (two corners on one point).
    out.triangles
        .retain(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]);
    if out.triangles.is_empty() {
        return Ok(TriMesh::default());
    }
    cap(&mut out, plane)?;
    Ok(out)
}

/// Close the open boundary of `mesh` (which lies in `plane`) with ear-clipped caps.
fn cap(mesh: &mut TriMesh, plane: &Plane) -> Result<(), CutError> {
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &mesh.triangles {
        for e in 0..3 {
            *directed.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
        }
    }
    // Boundary edges: used once, never in reverse. The cap runs along each the other way.
    let mut next: HashMap<u32, u32> = HashMap::new();
    let mut starts: Vec<u32> = Vec::new();
    for (&(a, b), _) in directed
        .iter()
        .filter(|(&(a, b), _)| !directed.contains_key(&(b, a)))
    {
        if next.insert(b, a).is_some() {
            return Err(CutError::OpenBoundary);
        }
        starts.push(b);
    }
    starts.sort_unstable();
    let mut done = std::collections::HashSet::new();
    for start in starts {
        if done.contains(&start) {
            continue;
        }
        let mut lap = vec![start];
        done.insert(start);
        let mut at = *next.get(&start).ok_or(CutError::OpenBoundary)?;
        while at != start {
            if !done.insert(at) {
                return Err(CutError::OpenBoundary);
            }
            lap.push(at);
            at = *next.get(&at).ok_or(CutError::OpenBoundary)?;
        }
        let points: Vec<Point2<f64>> = lap
            .iter()
            .map(|&v| plane.project(&mesh.vertices[v as usize]))
            .collect();
        for [a, b, c] in ear_clip(&points).ok_or(CutError::Cap)? {
            mesh.triangles.push([lap[a], lap[b], lap[c]]);
        }
    }
    Ok(())
}

fn cross(o: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Ear clipping of a simple polygon, keeping its orientation (triangles as index triples).
fn ear_clip(points: &[Point2<f64>]) -> Option<Vec<[usize; 3]>> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let area2: f64 = (0..n)
        .map(|i| cross(Point2::origin(), points[i], points[(i + 1) % n]))
        .sum();
    let orientation = area2.signum();
    let mut ring: Vec<usize> = (0..n).collect();
    let mut out = Vec::with_capacity(n - 2);
    let mut guard = 0;
    while ring.len() > 3 {
        let m = ring.len();
        let mut clipped = false;
        // The convex corner with the best-shaped ear first keeps slivers out of the cap.
        let mut best: Option<(usize, f64)> = None;
        for i in 0..m {
            let (a, b, c) = (ring[(i + m - 1) % m], ring[i], ring[(i + 1) % m]);
            let turn = cross(points[a], points[b], points[c]) * orientation;
            if turn <= 0.0 {
                continue;
            }
            let inside = ring.iter().any(|&p| {
                p != a && p != b && p != c && {
                    let (d1, d2, d3) = (
                        cross(points[a], points[b], points[p]),
                        cross(points[b], points[c], points[p]),
                        cross(points[c], points[a], points[p]),
                    );
                    d1 * orientation >= 0.0 && d2 * orientation >= 0.0 && d3 * orientation >= 0.0
                }
            });
            if inside {
                continue;
            }
            let (ab, bc, ca) = (
                (points[b] - points[a]).norm(),
                (points[c] - points[b]).norm(),
                (points[a] - points[c]).norm(),
            );
            let quality = turn / (ab * ab + bc * bc + ca * ca).max(1e-300);
            if best.is_none_or(|(_, q)| quality > q) {
                best = Some((i, quality));
            }
        }
        if let Some((i, _)) = best {
            let m = ring.len();
            out.push([ring[(i + m - 1) % m], ring[i], ring[(i + 1) % m]]);
            ring.remove(i);
            clipped = true;
        }
        guard += 1;
        if !clipped || guard > 4 * n {
            return None;
        }
    }
    out.push([ring[0], ring[1], ring[2]]);
    Some(out)
}

/// A unit vector perpendicular to `axis` at angle `theta` from `reference` (both ⊥ axis).
pub fn direction(axis: &Vector3<f64>, reference: &Vector3<f64>, theta: f64) -> Vector3<f64> {
    let other = axis.cross(reference);
    reference * theta.cos() + other * theta.sin()
}

/// The plane containing `axis` (through `point`) and the direction at `theta`; its normal
/// points towards increasing angle.
pub fn half_plane(
    point: Point3<f64>,
    axis: &Vector3<f64>,
    reference: &Vector3<f64>,
    theta: f64,
) -> Plane {
    let u = direction(axis, reference, theta);
    Plane::new(point, axis.cross(&u))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{cuboid, icosphere};
    use crate::mesh::{measure, topology};

    fn assert_closed(m: &TriMesh) {
        let c = topology::check(m);
        assert!(
            c.watertight && c.manifold && c.consistently_oriented,
            "{c:?}"
        );
        assert!(measure::signed_volume(m) > 0.0);
    }

    #[test]
    fn box_cut_through_faces_vertices_and_edges() {
        let b = cuboid(Point3::new(0.0, 0.0, 0.0), Point3::new(4.0, 2.0, 6.0));
        for (point, normal) in [
            (Point3::new(1.3, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0)), // through faces
            (Point3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 1.0, 0.0)), // through an edge
            (Point3::new(4.0, 2.0, 0.0), Vector3::new(1.0, -1.0, 0.5)), // through vertices
            (Point3::new(2.0, 1.0, 3.0), Vector3::new(0.3, -0.7, 0.2)), // oblique
        ] {
            let plane = Plane::new(point, normal);
            let (a, b2) = (
                cut(&b, &plane, true, 1e-6).unwrap(),
                cut(&b, &plane, false, 1e-6).unwrap(),
            );
            let total = [&a, &b2]
                .iter()
                .filter(|m| !m.triangles.is_empty())
                .map(|m| {
                    assert_closed(m);
                    measure::signed_volume(m)
                })
                .sum::<f64>();
            assert!((total - 48.0).abs() < 1e-9, "{normal}: {total}");
        }
    }

    #[test]
    fn sphere_halves() {
        let s = icosphere(Point3::origin(), 5.0, 4);
        let v = measure::signed_volume(&s);
        let plane = Plane::new(Point3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.1, 1.0));
        let (a, b) = (
            cut(&s, &plane, true, 1e-6).unwrap(),
            cut(&s, &plane, false, 1e-6).unwrap(),
        );
        assert_closed(&a);
        assert_closed(&b);
        assert!((measure::signed_volume(&a) + measure::signed_volume(&b) - v).abs() < 1e-9 * v);
    }
}
