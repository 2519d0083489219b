//! Triangle meshes in millimetres, f64 inside.

pub mod adjacency;
pub mod distance;
pub mod mass;
pub mod measure;
pub mod self_intersection;
pub mod shapes;
pub mod subdivide;
pub mod topology;

use nalgebra::Point3;

/// An indexed triangle mesh. Triangles are counter-clockwise seen from outside, so a closed
/// mesh has positive signed volume.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (mm), in the frame the owner states.
    pub vertices: Vec<Point3<f64>>,
    /// Vertex indices, three per triangle.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The three corners of triangle `t`.
    #[inline]
    pub fn corners(&self, t: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Apply `f` to every vertex (e.g. a change of frame).
    pub fn map_vertices(&mut self, f: impl Fn(&Point3<f64>) -> Point3<f64>) {
        for v in &mut self.vertices {
            *v = f(v);
        }
    }

    /// Reverse every triangle's winding.
    pub fn flip(&mut self) {
        for t in &mut self.triangles {
            t.swap(1, 2);
        }
    }
}
