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
    loops_through(mesh, plane, mesh.triangles.iter())
}

/// Many sections of one mesh by parallel planes, each visiting only the triangles near its
/// plane instead of all of them: the triangles are binned once by their extent along the
/// planes' normal. [`Slicer::section`] gives the very loops [`section`] gives, bit for bit.
pub struct Slicer<'a> {
    mesh: &'a TriMesh,
    /// The unit normal, as [`Plane::new`] makes it from the direction given.
    normal: Vector3<f64>,
    /// The height (mm along `normal` from the origin) where the first bin starts.
    lowest: f64,
    /// The triangles whose extent meets each bin, ascending within a bin: bin `b` holds
    /// `triangles[starts[b]..starts[b + 1]]`. `None` for a mesh with a non-finite height, or
    /// so tall for its triangle count that bins would cost more than they save (a mesh
    /// kilometres long, say, from a header's wrong spacing): every section scans it whole.
    bins: Option<Bins>,
}

struct Bins {
    starts: Vec<usize>,
    triangles: Vec<u32>,
}

impl Bins {
    fn count(&self) -> usize {
        self.starts.len() - 1
    }

    fn get(&self, bin: usize) -> &[u32] {
        &self.triangles[self.starts[bin]..self.starts[bin + 1]]
    }
}

/// The height of a [`Slicer`]'s bins (mm): about a triangle's size on the meshes sectioned.
const BIN_MM: f64 = 0.5;

impl<'a> Slicer<'a> {
    /// Sections of `mesh` by the planes that [`Plane::new`] makes with `direction`.
    pub fn new(mesh: &'a TriMesh, direction: Vector3<f64>) -> Self {
        let normal = Plane::new(Point3::origin(), direction).normal;
        let heights: Vec<f64> = mesh
            .vertices
            .iter()
            .map(|p| p.coords.dot(&normal))
            .collect();
        // A section's side test, (p − point)·n, rounds apart from p·n − point·n by far less
        // than this: a triangle the plane cuts always has the plane's height in its extent.
        let magnitude = mesh
            .vertices
            .iter()
            .map(|p| p.coords.amax())
            .fold(0.0, f64::max);
        let slack = 1e-9 * (1.0 + magnitude);
        let extents: Vec<(f64, f64)> = mesh
            .triangles
            .iter()
            .map(|t| {
                let h = t.map(|v| heights[v as usize]);
                let lo = h[0].min(h[1]).min(h[2]);
                let hi = h[0].max(h[1]).max(h[2]);
                (lo - slack, hi + slack)
            })
            .collect();
        let (lowest, highest) = extents.iter().fold(
            (f64::INFINITY, f64::NEG_INFINITY),
            |(lowest, highest), &(lo, hi)| (lowest.min(lo), highest.max(hi)),
        );
        let finite = heights.iter().all(|h| h.is_finite());
        let bin = |h: f64| ((h - lowest) / BIN_MM) as usize;
        let worth_it = lowest <= highest && bin(highest) <= 4 * mesh.triangles.len() + 1024;
        let bins = (finite && worth_it).then(|| {
            let spans: Vec<(usize, usize)> =
                extents.iter().map(|&(lo, hi)| (bin(lo), bin(hi))).collect();
            let mut starts = vec![0usize; bin(highest) + 2];
            for &(first, last) in &spans {
                for count in &mut starts[first + 1..last + 2] {
                    *count += 1;
                }
            }
            for b in 1..starts.len() {
                starts[b] += starts[b - 1];
            }
            let mut filled = starts.clone();
            let mut triangles = vec![0u32; starts[starts.len() - 1]];
            for (t, &(first, last)) in spans.iter().enumerate() {
                for at in &mut filled[first..=last] {
                    triangles[*at] = t as u32;
                    *at += 1;
                }
            }
            Bins { starts, triangles }
        });
        Self {
            mesh,
            normal,
            lowest,
            bins,
        }
    }

    /// The same as `section(mesh, plane)`. Quick for a plane with the slicer's normal (bit
    /// for bit, as [`Plane::new`] makes it from the same direction); any other is scanned
    /// whole.
    pub fn section(&self, plane: &Plane) -> Vec<Loop> {
        let whole = || loops_through(self.mesh, plane, self.mesh.triangles.iter());
        let Some(bins) = self.bins.as_ref().filter(|_| plane.normal == self.normal) else {
            return whole();
        };
        let offset = (plane.point.coords.dot(&self.normal) - self.lowest) / BIN_MM;
        let near: &[u32] = if offset >= 0.0 && offset < bins.count() as f64 {
            bins.get(offset as usize)
        } else {
            &[]
        };
        let triangles = near.iter().map(|&t| &self.mesh.triangles[t as usize]);
        loops_through(self.mesh, plane, triangles)
    }
}

/// The loops where `plane` cuts those of `triangles` that it straddles, taken in the order
/// given (which fixes where each loop starts).
fn loops_through<'t>(
    mesh: &TriMesh,
    plane: &Plane,
    triangles: impl Iterator<Item = &'t [u32; 3]>,
) -> Vec<Loop> {
    let side = |v: u32| (mesh.vertices[v as usize] - plane.point).dot(&plane.normal);
    let above = |v: u32| side(v) >= 0.0;
    let crossing = |a: u32, b: u32| {
        let (da, db) = (side(a), side(b));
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
    for tri in triangles {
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

    /// Every loop the same, point for point, over planes at many heights: through vertices
    /// (the cuboid's faces and the sphere's poles), just off them, and beyond the mesh.
    #[test]
    fn slicer_gives_the_full_scan_bit_for_bit() {
        let sphere = icosphere(Point3::new(3.0, -2.0, 40.0), 12.0, 4);
        let cuboid = cuboid(Point3::new(-1.0, 0.0, 0.0), Point3::new(4.0, 2.0, 6.0));
        let directions = [
            Vector3::z(),
            Vector3::new(0.3, -0.2, 2.0),
            Vector3::new(1.0, 1.0, 0.0),
        ];
        let mut cut = 0;
        for mesh in [&sphere, &cuboid] {
            for direction in directions {
                let slicer = Slicer::new(mesh, direction);
                let n = direction.normalize();
                let heights: Vec<f64> = mesh.vertices.iter().map(|p| p.coords.dot(&n)).collect();
                let lo = heights.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = heights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let mut at: Vec<f64> = (-4..=104)
                    .map(|k| lo + (hi - lo) * k as f64 / 100.0)
                    .collect();
                at.extend(heights.iter().step_by(7));
                at.extend(heights.iter().step_by(11).map(|h| h + 1e-12));
                for h in at {
                    let plane = Plane::new(Point3::from(n * h), direction);
                    let full = section(mesh, &plane);
                    assert_eq!(slicer.section(&plane), full, "height {h}");
                    cut += usize::from(!full.is_empty());
                }
            }
        }
        assert!(cut > 300, "only {cut} planes cut a mesh");
        let huge =
            crate::mesh::shapes::cuboid(Point3::new(0.0, 0.0, -1e12), Point3::new(1.0, 1.0, 1e12));
        let across = Plane::new(Point3::new(0.0, 0.0, 5e11), Vector3::z());
        assert_eq!(Slicer::new(&huge, Vector3::z()).section(&across).len(), 1);
        let tilted = Plane::new(Point3::new(3.0, -2.0, 41.0), Vector3::new(0.0, 1.0, 1.0));
        let along_z = Slicer::new(&sphere, Vector3::z());
        assert!(!section(&sphere, &tilted).is_empty());
        assert_eq!(along_z.section(&tilted), section(&sphere, &tilted));
    }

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
