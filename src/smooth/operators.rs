//! The smoothing operators, each a Jacobi sweep (all new positions from the old ones), so the
//! result does not depend on vertex order or thread count.
//!
//! - Spike removal: a vertex standing far above its one-ring, relative both to its edge length
//!   and to its neighbours, moves onto the ring's centroid.
//! - Taubin (1995) λ|μ smoothing: a shrinking step λ·L then an inflating step μ·L (μ < −λ),
//!   a low-pass filter that, unlike plain Laplacian smoothing, keeps the volume.
//! - Bounded Taubin: removes noise while moving no vertex further than a bound per iteration.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::mesh::adjacency::{laplacian, mean_edge_length, vertex_normals, Adjacency};
use crate::mesh::TriMesh;

/// Signed height of every vertex over its ring, L · n (mm): negative on a convex bump.
fn heights(mesh: &TriMesh, adjacency: &Adjacency) -> Vec<f64> {
    let l = laplacian(&mesh.vertices, adjacency);
    let n = vertex_normals(mesh);
    l.iter().zip(&n).map(|(l, n)| l.dot(n)).collect()
}

/// Vertices that are spikes by the criteria of [`super::levels`]: standing `height_ratio` ring
/// radii over the ring, `outlier_factor` times higher than the ring's median, and with the
/// ring bent the other way (a spike pulls its neighbours' centroids towards itself; the tip of
/// a cone-like corner, whose neighbours curve the same way, is a feature and stays).
pub fn find_spikes(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    height_ratio: f64,
    outlier_factor: f64,
) -> Vec<usize> {
    let h = heights(mesh, adjacency);
    let radius = ring_radius(&mesh.vertices, adjacency);
    (0..mesh.vertices.len())
        .into_par_iter()
        .filter(|&v| {
            if h[v].abs() <= height_ratio * radius[v] {
                return false;
            }
            let mut ring: Vec<f64> = adjacency.ring(v).iter().map(|&u| h[u as usize]).collect();
            if ring.is_empty() {
                return false;
            }
            ring.sort_by(f64::total_cmp);
            let median = ring[ring.len() / 2];
            let mut magnitudes: Vec<f64> = ring.iter().map(|x| x.abs()).collect();
            magnitudes.sort_by(f64::total_cmp);
            median * h[v] < 0.0 && h[v].abs() > outlier_factor * magnitudes[magnitudes.len() / 2]
        })
        .collect()
}

/// Mean distance of each vertex's ring from the ring's centroid (mm): the local length scale,
/// unlike the vertex's own edge lengths not stretched by a spike.
fn ring_radius(vertices: &[Point3<f64>], adjacency: &Adjacency) -> Vec<f64> {
    (0..vertices.len())
        .into_par_iter()
        .map(|v| {
            let ring = adjacency.ring(v);
            let centroid = ring
                .iter()
                .fold(Vector3::zeros(), |a, &u| a + vertices[u as usize].coords)
                / ring.len().max(1) as f64;
            ring.iter()
                .map(|&u| (vertices[u as usize].coords - centroid).norm())
                .sum::<f64>()
                / ring.len().max(1) as f64
        })
        .collect()
}

/// Move every spike onto its ring centroid; returns how many moved.
pub fn remove_spikes(
    mesh: &mut TriMesh,
    adjacency: &Adjacency,
    height_ratio: f64,
    outlier_factor: f64,
) -> usize {
    let spikes = find_spikes(mesh, adjacency, height_ratio, outlier_factor);
    let l = laplacian(&mesh.vertices, adjacency);
    for &v in &spikes {
        mesh.vertices[v] += l[v];
    }
    spikes.len()
}

/// `pairs` Taubin λ|μ pairs; only vertices with `movable[v]` move (all when `None`).
pub fn taubin(
    mesh: &mut TriMesh,
    adjacency: &Adjacency,
    lambda: f64,
    mu: f64,
    pairs: usize,
    movable: Option<&[bool]>,
) {
    for _ in 0..pairs {
        for weight in [lambda, mu] {
            let l = laplacian(&mesh.vertices, adjacency);
            step(&mut mesh.vertices, |v| weight * l[v], movable);
        }
    }
}

/// One Taubin pair per iteration, each iteration moving no vertex further than `max_step` ×
/// its mean edge length: features larger than that bound survive. (Moving along vertex normals
/// only was tried first; on the rims of 2-voxel-thick cartilage it folded sliver triangles.)
pub fn reduce_noise(
    mesh: &mut TriMesh,
    adjacency: &Adjacency,
    lambda: f64,
    mu: f64,
    iterations: usize,
    max_step: f64,
) {
    for _ in 0..iterations {
        let start = mesh.vertices.clone();
        let bound = mean_edge_length(&start, adjacency);
        taubin(mesh, adjacency, lambda, mu, 1, None);
        for (v, p) in mesh.vertices.iter_mut().enumerate() {
            let d = *p - start[v];
            let limit = max_step * bound[v];
            if d.norm() > limit {
                *p = start[v] + d * (limit / d.norm());
            }
        }
    }
}

fn step(
    vertices: &mut [Point3<f64>],
    delta: impl Fn(usize) -> Vector3<f64> + Sync,
    movable: Option<&[bool]>,
) {
    vertices.par_iter_mut().enumerate().for_each(|(v, p)| {
        if movable.is_none_or(|m| m[v]) {
            *p += delta(v);
        }
    });
}

/// Vertices whose curvature proxy |L · n| / edge² exceeds `factor` × the 99th percentile, grown
/// by two rings: where a local relax should act.
pub fn bumps(mesh: &TriMesh, adjacency: &Adjacency, factor: f64) -> Vec<bool> {
    let h: Vec<f64> = heights(mesh, adjacency).into_iter().map(f64::abs).collect();
    let edge = mean_edge_length(&mesh.vertices, adjacency);
    let curvature: Vec<f64> = h
        .iter()
        .zip(&edge)
        .map(|(h, e)| h / (e * e).max(1e-12))
        .collect();
    let mut sorted = curvature.clone();
    sorted.sort_by(f64::total_cmp);
    let threshold = factor * sorted[(sorted.len() - 1) * 99 / 100];
    let mut region: Vec<bool> = curvature.iter().map(|&c| c > threshold).collect();
    for _ in 0..2 {
        let grown: Vec<bool> = (0..region.len())
            .map(|v| region[v] || adjacency.ring(v).iter().any(|&u| region[u as usize]))
            .collect();
        region = grown;
    }
    region
}
