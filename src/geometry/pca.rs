//! Principal axes of a point set.

use nalgebra::{Matrix3, Point3, Vector3};

/// Centroid and principal axes (unit, by decreasing variance) with their variances (mm²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrincipalAxes {
    pub centroid: Point3<f64>,
    pub axes: [Vector3<f64>; 3],
    pub variances: [f64; 3],
}

/// PCA of `points`; `None` for fewer than 3 points.
pub fn principal_axes(points: &[Point3<f64>]) -> Option<PrincipalAxes> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let centroid = Point3::from(points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n);
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p - centroid;
        a + d * d.transpose()
    }) / n;
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    Some(PrincipalAxes {
        centroid,
        axes: order.map(|i| eig.eigenvectors.column(i).into_owned()),
        variances: order.map(|i| eig.eigenvalues[i]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elongated_cloud() {
        let dir = Vector3::new(1.0, 2.0, 2.0).normalize();
        let points: Vec<Point3<f64>> = (0..200)
            .map(|i| {
                let t = i as f64 - 100.0;
                Point3::new(5.0, -3.0, 2.0)
                    + dir * t
                    + Vector3::new(0.3 * (i % 3) as f64, 0.0, 0.2 * (i % 5) as f64)
            })
            .collect();
        let p = principal_axes(&points).unwrap();
        assert!(p.axes[0].dot(&dir).abs() > 0.9999);
        assert!(p.variances[0] > 100.0 * p.variances[1]);
    }
}
