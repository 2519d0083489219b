//! One level of midpoint subdivision: every triangle becomes four, new vertices at edge
//! midpoints. Keeps the surface exactly (the protocol's "subdivide" before re-smoothing) and
//! keeps a closed manifold closed and manifold.

use std::collections::HashMap;

use super::TriMesh;

pub fn midpoint(mesh: &TriMesh) -> TriMesh {
    let mut out = TriMesh {
        vertices: mesh.vertices.clone(),
        triangles: Vec::with_capacity(4 * mesh.triangles.len()),
    };
    let mut midpoints: HashMap<(u32, u32), u32> =
        HashMap::with_capacity(3 * mesh.triangles.len() / 2);
    let mut mid = |a: u32, b: u32, out: &mut TriMesh| {
        *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
            let p = nalgebra::center(&mesh.vertices[a as usize], &mesh.vertices[b as usize]);
            out.vertices.push(p);
            out.vertices.len() as u32 - 1
        })
    };
    for &[a, b, c] in &mesh.triangles {
        let ab = mid(a, b, &mut out);
        let bc = mid(b, c, &mut out);
        let ca = mid(c, a, &mut out);
        out.triangles
            .extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{measure, topology};

    #[test]
    fn cube_subdivides_closed() {
        let cube = measure::tests::unit_cube();
        let fine = midpoint(&cube);
        assert_eq!(fine.triangles.len(), 48);
        assert_eq!(fine.vertices.len(), 8 + 18);
        assert!(topology::check(&fine).is_closed_manifold());
        assert!((measure::signed_volume(&fine) - 1.0).abs() < 1e-12);
    }
}
