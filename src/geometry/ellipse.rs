//! Direct least-squares ellipse fit (Fitzgibbon, Pilu & Fisher 1999), in the numerically
//! stable form of Halíř & Flusser (1998).
//!
//! Fits a x² + b xy + c y² + d x + e y + f = 0 subject to 4ac − b² = 1 to 2-D points, which
//! always yields an ellipse. Points are centred and scaled first for conditioning.

use nalgebra::{Matrix3, Point2, Vector2, Vector3};

/// A fitted ellipse (mm, radians).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Ellipse {
    pub centre: [f64; 2],
    /// Semi-axis lengths, major ≥ minor.
    pub semi_major: f64,
    pub semi_minor: f64,
    /// Unit direction of the major axis.
    pub major_direction: [f64; 2],
    /// RMS distance of the points from the ellipse, along rays from its centre (mm).
    pub rms_residual: f64,
}

/// Fit an ellipse to at least 6 points; `None` when they do not determine one.
pub fn fit(points: &[Point2<f64>]) -> Option<Ellipse> {
    if points.len() < 6 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / n;
    let scale = (points
        .iter()
        .map(|p| (p.coords - mean).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    if scale <= 0.0 {
        return None;
    }
    let q: Vec<Vector2<f64>> = points.iter().map(|p| (p.coords - mean) / scale).collect();
    let (mut s1, mut s2, mut s3) = (Matrix3::zeros(), Matrix3::zeros(), Matrix3::zeros());
    for p in &q {
        let quad = Vector3::new(p.x * p.x, p.x * p.y, p.y * p.y);
        let lin = Vector3::new(p.x, p.y, 1.0);
        s1 += quad * quad.transpose();
        s2 += quad * lin.transpose();
        s3 += lin * lin.transpose();
    }
    let t = -s3.try_inverse()? * s2.transpose();
    let m = s1 + s2 * t;
    // Premultiply by C1⁻¹, C1 = [[0, 0, 2], [0, −1, 0], [2, 0, 0]].
    let m = Matrix3::new(
        m[(2, 0)] / 2.0,
        m[(2, 1)] / 2.0,
        m[(2, 2)] / 2.0,
        -m[(1, 0)],
        -m[(1, 1)],
        -m[(1, 2)],
        m[(0, 0)] / 2.0,
        m[(0, 1)] / 2.0,
        m[(0, 2)] / 2.0,
    );
    let a1 = m
        .complex_eigenvalues()
        .iter()
        .filter(|l| l.im.abs() < 1e-9 * (1.0 + l.re.abs()))
        .filter_map(|l| {
            let v = (m - Matrix3::identity() * l.re)
                .svd(false, true)
                .v_t?
                .row(2)
                .transpose();
            (4.0 * v[0] * v[2] - v[1] * v[1] > 0.0).then_some(v)
        })
        .next()?;
    let a2 = t * a1;
    let (a, b, c, d, e, f) = (a1[0], a1[1], a1[2], a2[0], a2[1], a2[2]);
    // Centre, axes and orientation of the conic (in the scaled frame).
    let det = 4.0 * a * c - b * b;
    let cx = (b * e - 2.0 * c * d) / det;
    let cy = (b * d - 2.0 * a * e) / det;
    let f0 = a * cx * cx + b * cx * cy + c * cy * cy + d * cx + e * cy + f;
    let quad = nalgebra::Matrix2::new(a, b / 2.0, b / 2.0, c);
    let eig = quad.symmetric_eigen();
    let axis = |i: usize| (-f0 / eig.eigenvalues[i]).sqrt();
    let (r0, r1) = (axis(0), axis(1));
    if !(r0.is_finite() && r1.is_finite()) {
        return None;
    }
    let (major, minor, dir) = if r0 >= r1 {
        (r0, r1, eig.eigenvectors.column(0).into_owned())
    } else {
        (r1, r0, eig.eigenvectors.column(1).into_owned())
    };
    let centre = Vector2::new(cx, cy) * scale + mean;
    let (semi_major, semi_minor) = (major * scale, minor * scale);
    let perp = Vector2::new(-dir.y, dir.x);
    let rms = (points
        .iter()
        .map(|p| {
            let d = p.coords - centre;
            let (x, y) = (d.dot(&dir), d.dot(&perp));
            let rho = ((x / semi_major).powi(2) + (y / semi_minor).powi(2)).sqrt();
            let r = d.norm();
            if rho > 0.0 {
                (r - r / rho).powi(2)
            } else {
                0.0
            }
        })
        .sum::<f64>()
        / n)
        .sqrt();
    Some(Ellipse {
        centre: centre.into(),
        semi_major,
        semi_minor,
        major_direction: dir.into(),
        rms_residual: rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_rotated_ellipse() {
        let (cx, cy, a, b, theta): (f64, f64, f64, f64, f64) = (12.0, -7.0, 38.0, 25.0, 0.3);
        let points: Vec<Point2<f64>> = (0..90)
            .map(|i| {
                let t = i as f64 * 4f64.to_radians();
                let (x, y) = (a * t.cos(), b * t.sin());
                Point2::new(
                    cx + x * theta.cos() - y * theta.sin(),
                    cy + x * theta.sin() + y * theta.cos(),
                )
            })
            .collect();
        let e = fit(&points).unwrap();
        assert!((e.centre[0] - cx).abs() < 1e-6 && (e.centre[1] - cy).abs() < 1e-6);
        assert!((e.semi_major - a).abs() < 1e-6 && (e.semi_minor - b).abs() < 1e-6);
        let d = Vector2::from(e.major_direction);
        assert!((d.dot(&Vector2::new(theta.cos(), theta.sin()))).abs() > 1.0 - 1e-9);
        assert!(e.rms_residual < 1e-6);
    }
}
