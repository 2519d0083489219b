//! Vertex one-rings, vertex normals and the uniform (umbrella) Laplacian.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use super::TriMesh;

/// Each vertex's neighbours (sorted, unique), in compressed rows.
#[derive(Debug, Clone)]
pub struct Adjacency {
    offsets: Vec<usize>,
    neighbours: Vec<u32>,
}

impl Adjacency {
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.vertices.len();
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(6 * mesh.triangles.len());
        for t in &mesh.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                pairs.push((a, b));
                pairs.push((b, a));
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut offsets = vec![0usize; n + 1];
        for &(a, _) in &pairs {
            offsets[a as usize + 1] += 1;
        }
        for v in 0..n {
            offsets[v + 1] += offsets[v];
        }
        Self {
            offsets,
            neighbours: pairs.into_iter().map(|(_, b)| b).collect(),
        }
    }

    /// The neighbours of vertex `v`.
    #[inline]
    pub fn ring(&self, v: usize) -> &[u32] {
        &self.neighbours[self.offsets[v]..self.offsets[v + 1]]
    }
}

/// Uniform Laplacian `mean(ring) − v` of every vertex.
pub fn laplacian(vertices: &[Point3<f64>], adjacency: &Adjacency) -> Vec<Vector3<f64>> {
    (0..vertices.len())
        .into_par_iter()
        .map(|v| {
            let ring = adjacency.ring(v);
            if ring.is_empty() {
                return Vector3::zeros();
            }
            let sum = ring.iter().fold(Vector3::zeros(), |acc, &u| {
                acc + vertices[u as usize].coords
            });
            sum / ring.len() as f64 - vertices[v].coords
        })
        .collect()
}

/// Mean length of the edges at each vertex (mm).
pub fn mean_edge_length(vertices: &[Point3<f64>], adjacency: &Adjacency) -> Vec<f64> {
    (0..vertices.len())
        .into_par_iter()
        .map(|v| {
            let ring = adjacency.ring(v);
            let total: f64 = ring
                .iter()
                .map(|&u| (vertices[u as usize] - vertices[v]).norm())
                .sum();
            total / ring.len().max(1) as f64
        })
        .collect()
}

/// Area-weighted unit vertex normals (outward for an outward mesh).
pub fn vertex_normals(mesh: &TriMesh) -> Vec<Vector3<f64>> {
    let mut normals = vec![Vector3::zeros(); mesh.vertices.len()];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = mesh.corners(t);
        let n = (b - a).cross(&(c - a));
        for &v in tri {
            normals[v as usize] += n;
        }
    }
    for n in &mut normals {
        let len = n.norm();
        if len > 0.0 {
            *n /= len;
        }
    }
    normals
}

/// Unit normal of every triangle (zero for a degenerate one).
pub fn face_normals(mesh: &TriMesh) -> Vec<Vector3<f64>> {
    (0..mesh.triangles.len())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            (b - a)
                .cross(&(c - a))
                .try_normalize(0.0)
                .unwrap_or_else(Vector3::zeros)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::measure::tests::unit_cube;

    #[test]
    fn cube_rings_and_normals() {
        let cube = unit_cube();
        let adjacency = Adjacency::new(&cube);
        // Corner 0 is joined to 1, 2, 4 (cube edges) and to the face diagonals in its triangles.
        assert!(adjacency.ring(0).starts_with(&[1, 2]));
        let normals = vertex_normals(&cube);
        let outward = (cube.vertices[7] - Point3::new(0.5, 0.5, 0.5)).normalize();
        assert!(normals[7].dot(&outward) > 0.9);
        let l = laplacian(&cube.vertices, &adjacency);
        assert!(
            l[0].dot(&Vector3::new(1.0, 1.0, 1.0)) > 0.0,
            "the Laplacian points inward at a corner"
        );
    }
}
