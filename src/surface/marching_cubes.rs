//! Marching cubes (Lorensen & Cline 1987) with a face-consistent case table.
//!
//! The classic 256-case table resolves ambiguous faces differently in complementary cases,
//! which leaves holes. Here the table is *derived* at start-up from one rule applied per face:
//! on a face whose corners alternate inside/outside, the inside corners are kept apart. Two
//! cubes sharing a face therefore always cut it the same way, so the surface is watertight and
//! 2-manifold by construction (inside is 6-connected, matching the face-connected components
//! of [`super::wrap::components`]).
//!
//! Orientation: each face is walked counter-clockwise about its outward normal; an
//! isoline segment runs from the edge where the walk enters the inside to the edge where it
//! leaves. Chaining a cube's segments gives loops whose right-hand normal points from inside
//! to outside, and each loop is fanned into triangles.
//!
//! Input: a scalar field on grid points `(i, j, k)`, x fastest, with "inside" = value > `iso`.
//! Output vertices are in continuous voxel coordinates of that grid.

use std::sync::OnceLock;

use nalgebra::Point3;

use crate::mesh::TriMesh;

/// Corner `c` of the unit cube sits at `(c & 1, (c >> 1) & 1, (c >> 2) & 1)`.
const EDGES: [[u8; 2]; 12] = [
    [0, 1],
    [2, 3],
    [4, 5],
    [6, 7], // along x
    [0, 2],
    [1, 3],
    [4, 6],
    [5, 7], // along y
    [0, 4],
    [1, 5],
    [2, 6],
    [3, 7], // along z
];

/// Each face's corners, counter-clockwise seen from outside the cube.
const FACES: [[u8; 4]; 6] = [
    [0, 2, 3, 1], // z = 0
    [4, 5, 7, 6], // z = 1
    [0, 1, 5, 4], // y = 0
    [2, 6, 7, 3], // y = 1
    [0, 4, 6, 2], // x = 0
    [1, 3, 7, 5], // x = 1
];

fn edge_between(a: u8, b: u8) -> u8 {
    let key = [a.min(b), a.max(b)];
    EDGES.iter().position(|e| *e == key).expect("cube edge") as u8
}

/// Bit `f` is set when edge `e` lies on face `f`.
fn faces_of_edge(e: u8) -> u8 {
    let [a, b] = EDGES[e as usize];
    (0..6).fold(0, |m, f| {
        if FACES[f].contains(&a) && FACES[f].contains(&b) {
            m | 1 << f
        } else {
            m
        }
    })
}

/// For every inside-corner configuration, the triangles as triples of cube edges.
pub fn case_table() -> &'static [Vec<[u8; 3]>; 256] {
    static TABLE: OnceLock<[Vec<[u8; 3]>; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|config| triangles_for(config as u8)))
}

/// Fan one loop into triangles. The fan's diagonals must be edges that no other cube makes:
/// a diagonal between two vertices on a common face could coincide with the neighbour's
/// diagonal there (when both cubes hold a loop across an ambiguous face), which would give an
/// edge with four triangles. So the fan starts at a vertex none of whose diagonals joins two
/// vertices of one face; every loop of the table has one (checked in the tests).
fn fan(lap: &[u8], triangles: &mut Vec<[u8; 3]>) {
    let n = lap.len();
    let origin = (0..n)
        .find(|&o| (2..n - 1).all(|i| faces_of_edge(lap[o]) & faces_of_edge(lap[(o + i) % n]) == 0))
        .expect("every marching-cubes loop has a fan origin without same-face diagonals");
    for i in 1..n - 1 {
        triangles.push([
            lap[origin],
            lap[(origin + i) % n],
            lap[(origin + i + 1) % n],
        ]);
    }
}

fn triangles_for(config: u8) -> Vec<[u8; 3]> {
    let inside = |c: u8| config >> c & 1 == 1;
    let mut next_edge = [u8::MAX; 12];
    for face in FACES {
        for start in 0..4 {
            let (before, first) = (face[start], face[(start + 1) % 4]);
            if inside(before) || !inside(first) {
                continue;
            }
            // The walk enters the inside between `before` and `first`; find where it leaves.
            let mut k = (start + 1) % 4;
            while inside(face[(k + 1) % 4]) {
                k = (k + 1) % 4;
            }
            let enter = edge_between(before, first);
            let exit = edge_between(face[k], face[(k + 1) % 4]);
            next_edge[enter as usize] = exit;
        }
    }
    let mut triangles = Vec::new();
    let mut used = [false; 12];
    for start in 0..12 {
        if next_edge[start] == u8::MAX || used[start] {
            continue;
        }
        let mut lap = vec![start as u8];
        used[start] = true;
        let mut at = next_edge[start];
        while at as usize != start {
            used[at as usize] = true;
            lap.push(at);
            at = next_edge[at as usize];
        }
        fan(&lap, &mut triangles);
    }
    triangles
}

/// A scalar field on an `nx × ny × nz` grid of points, x fastest.
pub struct Field<'a> {
    pub dims: [usize; 3],
    pub values: &'a [f32],
}

/// Extract the `iso` surface of `field`. Points with value > `iso` are inside.
///
/// Vertices sit on grid edges by linear interpolation, kept at least 1 % of an edge away from
/// the grid points so that no two vertices coincide and no triangle degenerates.
pub fn marching_cubes(field: &Field<'_>, iso: f32) -> TriMesh {
    let [nx, ny, nz] = field.dims;
    assert_eq!(field.values.len(), nx * ny * nz, "field size");
    let table = case_table();
    let value = |i: usize, j: usize, k: usize| field.values[i + nx * (j + ny * k)];
    let mut mesh = TriMesh::default();
    if nx < 2 || ny < 2 || nz < 2 {
        return mesh;
    }
    let plane = nx * ny;
    // Vertex ids of x- and y-edges in the lower and upper planes, and of z-edges between them.
    let mut x_lo = vec![u32::MAX; plane];
    let mut y_lo = vec![u32::MAX; plane];
    let mut x_hi = vec![u32::MAX; plane];
    let mut y_hi = vec![u32::MAX; plane];
    let mut z_mid = vec![u32::MAX; plane];

    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let mut config = 0u8;
                let mut corner_values = [0f32; 8];
                for (c, v) in corner_values.iter_mut().enumerate() {
                    *v = value(i + (c & 1), j + (c >> 1 & 1), k + (c >> 2 & 1));
                    if *v > iso {
                        config |= 1 << c;
                    }
                }
                let case = &table[config as usize];
                if case.is_empty() {
                    continue;
                }
                let mut ids = [u32::MAX; 12];
                for tri in case {
                    for &e in tri {
                        if ids[e as usize] != u32::MAX {
                            continue;
                        }
                        let [a, b] = EDGES[e as usize];
                        let slot = match e {
                            0 => &mut x_lo[i + nx * j],
                            1 => &mut x_lo[i + nx * (j + 1)],
                            2 => &mut x_hi[i + nx * j],
                            3 => &mut x_hi[i + nx * (j + 1)],
                            4 => &mut y_lo[i + nx * j],
                            5 => &mut y_lo[i + 1 + nx * j],
                            6 => &mut y_hi[i + nx * j],
                            7 => &mut y_hi[i + 1 + nx * j],
                            8 => &mut z_mid[i + nx * j],
                            9 => &mut z_mid[i + 1 + nx * j],
                            10 => &mut z_mid[i + nx * (j + 1)],
                            _ => &mut z_mid[i + 1 + nx * (j + 1)],
                        };
                        if *slot == u32::MAX {
                            let (va, vb) = (corner_values[a as usize], corner_values[b as usize]);
                            let t = f64::from((iso - va) / (vb - va)).clamp(0.01, 0.99);
                            let corner = |c: u8| {
                                Point3::new(
                                    (i + (c as usize & 1)) as f64,
                                    (j + (c as usize >> 1 & 1)) as f64,
                                    (k + (c as usize >> 2 & 1)) as f64,
                                )
                            };
                            let (pa, pb) = (corner(a), corner(b));
                            *slot = mesh.vertices.len() as u32;
                            mesh.vertices.push(pa + (pb - pa) * t);
                        }
                        ids[e as usize] = *slot;
                    }
                }
                for tri in case {
                    mesh.triangles.push([
                        ids[tri[0] as usize],
                        ids[tri[1] as usize],
                        ids[tri[2] as usize],
                    ]);
                }
            }
        }
        std::mem::swap(&mut x_lo, &mut x_hi);
        std::mem::swap(&mut y_lo, &mut y_hi);
        x_hi.fill(u32::MAX);
        y_hi.fill(u32::MAX);
        z_mid.fill(u32::MAX);
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{measure, topology};

    #[test]
    fn every_case_closes_its_loops() {
        for config in 0..=255u8 {
            let tris = triangles_for(config);
            let expected_empty = config == 0 || config == 255;
            assert_eq!(tris.is_empty(), expected_empty, "config {config}");
        }
        // One inside corner: a single triangle cutting it off.
        assert_eq!(triangles_for(1).len(), 1);
    }

    /// Every one of the 2^8 single-cube configurations, embedded in a 4³ grid of outside
    /// points, gives a closed, outward, manifold surface — the property that the classic
    /// table lacks.
    #[test]
    fn every_cube_configuration_is_closed_and_outward() {
        for config in 1..=255u32 {
            let mut values = vec![0f32; 64];
            for c in 0..8 {
                if config >> c & 1 == 1 {
                    values[(1 + (c & 1)) + 4 * ((1 + (c >> 1 & 1)) + 4 * (1 + (c >> 2 & 1)))] = 1.0;
                }
            }
            let mesh = marching_cubes(
                &Field {
                    dims: [4, 4, 4],
                    values: &values,
                },
                0.5,
            );
            let check = topology::check(&mesh);
            assert!(check.is_closed_manifold(), "config {config}: {check:?}");
            assert!(measure::signed_volume(&mesh) > 0.0, "config {config}");
        }
    }

    /// Random fields: the result is always closed and manifold.
    #[test]
    fn random_fields_are_closed_manifold() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..200 {
            let n = 9;
            let mut values = vec![0f32; n * n * n];
            for k in 1..n - 1 {
                for j in 1..n - 1 {
                    for i in 1..n - 1 {
                        state ^= state << 13;
                        state ^= state >> 7;
                        state ^= state << 17;
                        values[i + n * (j + n * k)] = (state % 1000) as f32 / 1000.0;
                    }
                }
            }
            let mesh = marching_cubes(
                &Field {
                    dims: [n, n, n],
                    values: &values,
                },
                0.5,
            );
            let check = topology::check(&mesh);
            assert!(check.is_closed_manifold(), "{check:?}");
            assert!(measure::signed_volume(&mesh) > 0.0);
        }
    }
}
