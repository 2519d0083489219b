//! Closed analytic meshes for tests, benchmarks and wrapping bodies: an icosphere and a box.

use nalgebra::{Point3, Vector3};

use super::{subdivide, TriMesh};

/// A sphere of `radius` (mm) about `centre`: an icosahedron subdivided `levels` times, vertices
/// pushed to the sphere. 20 · 4^levels triangles, outward.
pub fn icosphere(centre: Point3<f64>, radius: f64, levels: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let raw = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ];
    let mut mesh = TriMesh {
        vertices: raw
            .iter()
            .map(|&(x, y, z)| Point3::from(Vector3::new(x, y, z).normalize()))
            .collect(),
        triangles: vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
    };
    for _ in 0..levels {
        mesh = subdivide::midpoint(&mesh);
        mesh.map_vertices(|p| Point3::from(p.coords.normalize()));
    }
    mesh.map_vertices(|p| centre + p.coords * radius);
    mesh
}

/// The box `[lo, hi]` as 12 outward triangles.
pub fn cuboid(lo: Point3<f64>, hi: Point3<f64>) -> TriMesh {
    let vertices = (0..8)
        .map(|c| {
            Point3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect();
    TriMesh {
        vertices,
        triangles: vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{measure, topology};

    #[test]
    fn shapes_are_closed_and_measure_right() {
        let s = icosphere(Point3::new(1.0, 2.0, 3.0), 5.0, 4);
        assert!(topology::check(&s).is_closed_manifold());
        let v = measure::signed_volume(&s);
        let truth = 4.0 / 3.0 * std::f64::consts::PI * 125.0;
        assert!(
            (v - truth) / truth > -0.005 && v < truth,
            "inscribed polyhedron: {v}"
        );
        let b = cuboid(Point3::new(0.0, 0.0, 0.0), Point3::new(2.0, 3.0, 4.0));
        assert!(topology::check(&b).is_closed_manifold());
        assert!((measure::signed_volume(&b) - 24.0).abs() < 1e-12);
    }
}
