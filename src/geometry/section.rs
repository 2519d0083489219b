//! Plane sections of closed triangle meshes: closed polygon loops, with area and centroid.
//!
//! A vertex exactly on the plane counts as being on its positive side, so every section point
//! lies strictly inside an edge and loops never touch: a closed manifold mesh gives closed,
//! simple loops.

use std::collections::HashMap;

use nalgebra::{Point2, Point3, Vector3};

use crate::mesh::TriMesh;

/// A plane through `point` with unit `normal`, and an in-plane basis (u, v) with u × v = n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub point: Point3<f64>,
    pub normal: Vector3<f64>,
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
}

impl Plane {
    /// The plane with `normal` through `point`, with a deterministic in-plane basis.
    pub fn new(point: Point3<f64>, normal: Vector3<f64>) -> Self {
        let n = normal.normalize();
        let helper = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u = n.cross(&helper).normalize();
        let v = n.cross(&u);
        Self {
            point,
            normal: n,
            u,
            v,
        }
    }

    /// In-plane coordinates of a point (mm).
    pub fn project(&self, p: &Point3<f64>) -> Point2<f64> {
        let d = p - self.point;
        Point2::new(d.dot(&self.u), d.dot(&self.v))
    }

    /// The 3-D point of in-plane coordinates.
    pub fn lift(&self, q: &Point2<f64>) -> Point3<f64> {
        self.point + self.u * q.x + self.v * q.y
    }
}

/// One closed loop of a section, in the plane's 2-D coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Loop {
    pub points: Vec<Point2<f64>>,
}

impl Loop {
    /// Signed area (mm²; positive counter-clockwise in (u, v)).
    pub fn signed_area(&self) -> f64 {
        let n = self.points.len();
        (0..n)
            .map(|i| {
                let (a, b) = (self.points[i], self.points[(i + 1) % n]);
                a.x * b.y - b.x * a.y
            })
            .sum::<f64>()
            / 2.0
    }

    /// Area centroid (in-plane coordinates).
    pub fn centroid(&self) -> Point2<f64> {
        let n = self.points.len();
        let (mut cx, mut cy, mut a2) = (0.0, 0.0, 0.0);
        for i in 0..n {
            let (p, q) = (self.points[i], self.points[(i + 1) % n]);
            let cross = p.x * q.y - q.x * p.y;
            a2 += cross;
            cx += (p.x + q.x) * cross;
            cy += (p.y + q.y) * cross;
        }
        Point2::new(cx / (3.0 * a2), cy / (3.0 * a2))
    }
}

/// The loops where `plane` cuts `mesh`, largest |area| first.
pub fn section(mesh: &TriMesh, plane: &Plane) -> Vec<Loop> {
    let side: Vec<f64> = mesh
        .vertices
        .iter()
        .map(|p| (p - plane.point).dot(&plane.normal))
        .collect();
    let above = |v: u32| side[v as usize] >= 0.0;
    let crossing = |a: u32, b: u32| {
        let (da, db) = (side[a as usize], side[b as usize]);
        let t = da / (da - db);
        let p =
            mesh.vertices[a as usize] + (mesh.vertices[b as usize] - mesh.vertices[a as usize]) * t;
        plane.project(&p)
    };
    // Each straddling triangle gives one segment between two edge keys; chain them. On a
    // closed manifold every key has exactly two segments.
    let mut points: HashMap<(u32, u32), Point2<f64>> = HashMap::new();
    let mut links: HashMap<(u32, u32), Vec<(u32, u32)>> = HashMap::new();
    let key = |a: u32, b: u32| (a.min(b), a.max(b));
    for tri in &mesh.triangles {
        if above(tri[0]) == above(tri[1]) && above(tri[1]) == above(tri[2]) {
            continue;
        }
        // A straddling triangle has exactly two edges across the plane.
        let mut ends = [(0, 0); 2];
        let mut found = 0;
        for e in 0..3 {
            let (a, b) = (tri[e], tri[(e + 1) % 3]);
            if above(a) != above(b) {
                ends[found] = key(a, b);
                found += 1;
                points.entry(key(a, b)).or_insert_with(|| crossing(a, b));
            }
        }
        let [p, q] = ends;
        links.entry(p).or_default().push(q);
        links.entry(q).or_default().push(p);
    }
    let mut keys: Vec<(u32, u32)> = points.keys().copied().collect();
    keys.sort_unstable();
    let mut visited: std::collections::HashSet<(u32, u32)> = std::collections::HashSet::new();
    let mut loops = Vec::new();
    for start in keys {
        if !visited.insert(start) {
            continue;
        }
        let mut chain = vec![points[&start]];
        let mut at = start;
        while let Some(&to) = links
            .get(&at)
            .and_then(|c| c.iter().find(|c| !visited.contains(c)))
        {
            visited.insert(to);
            chain.push(points[&to]);
            at = to;
        }
        if chain.len() >= 3 {
            loops.push(Loop { points: chain });
        }
    }
    loops.sort_by(|a, b| b.signed_area().abs().total_cmp(&a.signed_area().abs()));
    loops
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{cuboid, icosphere};

    #[test]
    fn box_and_sphere_sections() {
        let b = cuboid(Point3::new(0.0, 0.0, 0.0), Point3::new(4.0, 2.0, 6.0));
        let plane = Plane::new(Point3::new(0.0, 0.0, 2.5), Vector3::z());
        let loops = section(&b, &plane);
        assert_eq!(loops.len(), 1);
        assert!((loops[0].signed_area().abs() - 8.0).abs() < 1e-9);
        let c = plane.lift(&loops[0].centroid());
        assert!((c - Point3::new(2.0, 1.0, 2.5)).norm() < 1e-9);

        let s = icosphere(Point3::new(1.0, 1.0, 1.0), 10.0, 5);
        let loops = section(
            &s,
            &Plane::new(Point3::new(1.0, 1.0, 7.0), Vector3::new(0.0, 0.0, 1.0)),
        );
        assert_eq!(loops.len(), 1);
        let r2 = 100.0 - 36.0;
        assert!(
            (loops[0].signed_area().abs() - std::f64::consts::PI * r2).abs()
                < 0.01 * std::f64::consts::PI * r2
        );
    }
}
