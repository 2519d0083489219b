//! Volume, area and bounds of triangle meshes.

use nalgebra::Point3;

use super::TriMesh;

/// Signed volume (mm³) by the divergence theorem: Σ (a · (b × c)) / 6 over triangles.
/// Positive for a closed, outward-wound mesh. Vertices are taken relative to the first one,
/// which keeps the sum exact-ish for meshes far from the origin.
pub fn signed_volume(mesh: &TriMesh) -> f64 {
    let Some(origin) = mesh.vertices.first() else {
        return 0.0;
    };
    let o = origin.coords;
    (0..mesh.triangles.len())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            (a.coords - o).dot(&(b.coords - o).cross(&(c.coords - o)))
        })
        .sum::<f64>()
        / 6.0
}

/// Surface area (mm²).
pub fn area(mesh: &TriMesh) -> f64 {
    (0..mesh.triangles.len())
        .map(|t| triangle_area(mesh, t))
        .sum()
}

/// Area of triangle `t` (mm²).
pub fn triangle_area(mesh: &TriMesh, t: usize) -> f64 {
    let [a, b, c] = mesh.corners(t);
    0.5 * (b - a).cross(&(c - a)).norm()
}

/// Axis-aligned bounds `[min, max]`, or `None` for an empty mesh.
pub fn bounds(mesh: &TriMesh) -> Option<[Point3<f64>; 2]> {
    let first = *mesh.vertices.first()?;
    Some(
        mesh.vertices
            .iter()
            .fold([first, first], |[lo, hi], v| [lo.inf(v), hi.sup(v)]),
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The unit cube [0, 1]³ as 12 outward triangles.
    pub(crate) fn unit_cube() -> TriMesh {
        crate::mesh::shapes::cuboid(Point3::origin(), Point3::new(1.0, 1.0, 1.0))
    }

    #[test]
    fn unit_cube_measures() {
        let mut cube = unit_cube();
        assert!((signed_volume(&cube) - 1.0).abs() < 1e-12);
        assert!((area(&cube) - 6.0).abs() < 1e-12);
        cube.map_vertices(|p| p + nalgebra::Vector3::new(1e4, -2e4, 3e4));
        assert!((signed_volume(&cube) - 1.0).abs() < 1e-6);
        cube.flip();
        assert!((signed_volume(&cube) + 1.0).abs() < 1e-6);
        let [lo, hi] = bounds(&cube).unwrap();
        assert_eq!(hi - lo, nalgebra::Vector3::new(1.0, 1.0, 1.0));
    }
}
