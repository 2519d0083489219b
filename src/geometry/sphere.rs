//! Least-squares sphere through a point set, the algebraic fit of Kåsa (1976, IEEE Trans
//! Instrum Meas 25:8) extended to three dimensions.
//!
//! Writing the sphere as |p|² = 2 c·p + k with k = r² − |c|² makes the fit linear in (c, k):
//! minimise Σ_i (|p_i|² − 2 c·p_i − k)² by the 4×4 normal equations, on the points taken
//! relative to their centroid for conditioning. It is exact for points on a sphere, however
//! small the cap they cover. Points on two concentric spheres (both faces of a cartilage
//! layer) give their centre only when they cover the whole sphere: over a cap the centre moves
//! along the cap's axis (1 mm for radii 19 and 21 mm over 69°), so fit one face.

use nalgebra::{Matrix4, Point3, Vector3, Vector4};

/// A fitted sphere (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub centre: Point3<f64>,
    pub radius: f64,
    /// Root mean square of the points' distances from the sphere's surface (mm).
    pub rms_residual_mm: f64,
}

/// The sphere fitted to `points`; `None` for fewer than 4 points or points on a plane (or
/// otherwise no sphere: a singular system).
pub fn fit(points: &[Point3<f64>]) -> Option<Sphere> {
    if points.len() < 4 {
        return None;
    }
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let (mut normal, mut rhs) = (Matrix4::zeros(), Vector4::zeros());
    for p in points {
        let q = p.coords - centroid;
        let row = Vector4::new(2.0 * q.x, 2.0 * q.y, 2.0 * q.z, 1.0);
        normal += row * row.transpose();
        rhs += row * q.norm_squared();
    }
    let solution = normal.cholesky()?.solve(&rhs);
    let centre = Vector3::new(solution.x, solution.y, solution.z);
    let radius_squared = solution.w + centre.norm_squared();
    if !(radius_squared > 0.0 && radius_squared.is_finite()) {
        return None;
    }
    let radius = radius_squared.sqrt();
    let centre = Point3::from(centre + centroid);
    let sum_squares: f64 = points
        .iter()
        .map(|p| ((p - centre).norm() - radius).powi(2))
        .sum();
    Some(Sphere {
        centre,
        radius,
        rms_residual_mm: (sum_squares / n).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the sphere of `radius` about `centre`, over polar angles up to `cap` (rad).
    fn cap(centre: Point3<f64>, radius: f64, cap: f64) -> Vec<Point3<f64>> {
        (0..40)
            .flat_map(|i| {
                let polar = cap * (i as f64 + 0.5) / 40.0;
                (0..60).map(move |j| {
                    let azimuth = std::f64::consts::TAU * j as f64 / 60.0;
                    centre
                        + radius
                            * Vector3::new(
                                polar.sin() * azimuth.cos(),
                                polar.sin() * azimuth.sin(),
                                polar.cos(),
                            )
                })
            })
            .collect()
    }

    #[test]
    fn points_on_a_small_cap_give_the_sphere_within_1e_9() {
        let centre = Point3::new(12.0, -30.0, 4.0);
        for angle in [0.3, 1.0, 3.0] {
            let s = fit(&cap(centre, 20.0, angle)).unwrap();
            assert!((s.centre - centre).norm() < 1e-9, "{angle}: {s:?}");
            assert!(
                (s.radius - 20.0).abs() < 1e-9 && s.rms_residual_mm < 1e-9,
                "{angle}"
            );
        }
    }

    #[test]
    fn two_concentric_spheres_give_their_centre_only_when_whole() {
        let centre = Point3::new(-5.0, 2.0, 1.0);
        let shell = |angle: f64| {
            let mut points = cap(centre, 19.0, angle);
            points.extend(cap(centre, 21.0, angle));
            fit(&points).unwrap()
        };
        let whole = shell(std::f64::consts::PI);
        assert!((whole.centre - centre).norm() < 1e-9, "{whole:?}");
        assert!(whole.radius > 19.0 && whole.radius < 21.0);
        assert!((whole.rms_residual_mm - 1.0).abs() < 0.05, "{whole:?}");
        // Over a cap the centre moves along its axis: measured 0.99 mm at 1.2 rad.
        let capped = shell(1.2);
        let moved = capped.centre - centre;
        assert!(moved.z > 0.5 && moved.xy().norm() < 1e-9, "{capped:?}");
    }

    #[test]
    fn a_plane_has_no_sphere() {
        let flat: Vec<Point3<f64>> = (0..100)
            .map(|i| Point3::new((i % 10) as f64, (i / 10) as f64, 3.0))
            .collect();
        assert!(fit(&flat).is_none());
        assert!(fit(&flat[..3]).is_none());
    }
}
