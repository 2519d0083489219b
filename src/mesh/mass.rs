//! Mass, centre of mass and inertia of a closed mesh of uniform density, by the divergence
//! theorem: the solid is the signed sum of tetrahedra (p₀, a, b, c) over its triangles, with
//! for each V = (a·(b×c))/6, centroid (p₀+a+b+c)/4 and second moment
//! ∫ x xᵀ dV = V/20 (a aᵀ + b bᵀ + c cᵀ + (a+b+c)(a+b+c)ᵀ) (relative to p₀; Eberly 2002,
//! "Polyhedral Mass Properties").

use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

use super::TriMesh;

/// Mass properties in the mesh's frame (mm, kg).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MassProperties {
    pub volume_mm3: f64,
    pub mass_kg: f64,
    pub centre_of_mass_mm: [f64; 3],
    /// Inertia tensor about the centre of mass, axes of the mesh's frame (kg·mm²), row-major.
    pub inertia_kg_mm2: [[f64; 3]; 3],
}

/// Mass properties of a closed, outward `mesh` of `density_kg_per_m3`.
pub fn mass_properties(mesh: &TriMesh, density_kg_per_m3: f64) -> MassProperties {
    let p0 = mesh
        .vertices
        .first()
        .copied()
        .unwrap_or_else(Point3::origin);
    let (mut volume, mut first, mut second) = (0.0, Vector3::zeros(), Matrix3::zeros());
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t).map(|p| p - p0);
        let v = a.dot(&b.cross(&c)) / 6.0;
        let s = a + b + c;
        volume += v;
        first += v * s / 4.0;
        second += (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose())
            * (v / 20.0);
    }
    let density = density_kg_per_m3 * 1e-9; // kg/mm³
    let mass = density * volume;
    let centre = if volume != 0.0 {
        first / volume
    } else {
        Vector3::zeros()
    };
    // Second moment about the centre, then the inertia tensor I = tr(C) 1 − C.
    let about_centre = (second - volume * centre * centre.transpose()) * density;
    let inertia = Matrix3::identity() * about_centre.trace() - about_centre;
    MassProperties {
        volume_mm3: volume,
        mass_kg: mass,
        centre_of_mass_mm: (p0.coords + centre).into(),
        inertia_kg_mm2: std::array::from_fn(|r| std::array::from_fn(|c| inertia[(r, c)])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{cuboid, icosphere};

    #[test]
    fn box_sphere_and_cylinder_against_their_formulae() {
        // A 10 × 20 × 30 mm bone-density box far from the origin.
        let b = cuboid(
            Point3::new(100.0, -50.0, 20.0),
            Point3::new(110.0, -30.0, 50.0),
        );
        let m = mass_properties(&b, 1600.0);
        let mass = 1600.0 * 1e-9 * 6000.0;
        assert!((m.mass_kg - mass).abs() < 1e-12);
        assert_eq!(m.centre_of_mass_mm, [105.0, -40.0, 35.0]);
        let i = m.inertia_kg_mm2;
        for (axis, (p, q)) in [(20.0f64, 30.0f64), (10.0, 30.0), (10.0, 20.0)]
            .into_iter()
            .enumerate()
        {
            assert!((i[axis][axis] - mass * (p * p + q * q) / 12.0).abs() < 1e-9 * mass * 1000.0);
        }
        assert!(i[0][1].abs() < 1e-12 && i[1][2].abs() < 1e-12);

        // A sphere: I = 2/5 m r² (the inscribed polyhedron: within 0.5 %).
        let s = icosphere(Point3::new(3.0, 4.0, 5.0), 10.0, 5);
        let m = mass_properties(&s, 1000.0);
        let expected = 0.4 * m.mass_kg * 100.0;
        for axis in 0..3 {
            assert!((m.inertia_kg_mm2[axis][axis] - expected).abs() < 0.005 * expected);
        }

        // A cylinder of radius 5, height 20 along z: Izz = m r²/2, Ixx = m (3r² + h²)/12.
        let n = 256;
        let mut c = TriMesh::default();
        for k in 0..n {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            c.vertices
                .push(Point3::new(5.0 * a.cos(), 5.0 * a.sin(), 0.0));
            c.vertices
                .push(Point3::new(5.0 * a.cos(), 5.0 * a.sin(), 20.0));
        }
        let (bottom, top) = (c.vertices.len() as u32, c.vertices.len() as u32 + 1);
        c.vertices.push(Point3::new(0.0, 0.0, 0.0));
        c.vertices.push(Point3::new(0.0, 0.0, 20.0));
        for k in 0..n as u32 {
            let (a0, a1, b0, b1) = (
                2 * k,
                2 * k + 1,
                2 * ((k + 1) % n as u32),
                2 * ((k + 1) % n as u32) + 1,
            );
            c.triangles
                .extend([[a0, b0, b1], [a0, b1, a1], [bottom, b0, a0], [top, a1, b1]]);
        }
        let m = mass_properties(&c, 1000.0);
        let i = m.inertia_kg_mm2;
        assert!((i[2][2] - m.mass_kg * 25.0 / 2.0).abs() < 1e-3 * i[2][2]);
        assert!((i[0][0] - m.mass_kg * (75.0 + 400.0) / 12.0).abs() < 1e-3 * i[0][0]);
        assert!((m.centre_of_mass_mm[2] - 10.0).abs() < 1e-9);
    }
}
