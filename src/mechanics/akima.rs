//! Akima (1970) interpolation, as ADAMS' `AKISPL` evaluates it.
//!
//! Segment slopes mᵢ = (yᵢ₊₁ − yᵢ)/(xᵢ₊₁ − xᵢ) are extended by two on each side
//! (m₋₁ = 2m₀ − m₁, m₋₂ = 2m₋₁ − m₀, mirrored at the far end). The slope at node i is
//!
//! tᵢ = (|mᵢ₊₁ − mᵢ| mᵢ₋₁ + |mᵢ₋₁ − mᵢ₋₂| mᵢ) / (|mᵢ₊₁ − mᵢ| + |mᵢ₋₁ − mᵢ₋₂|),
//!
//! the mean (mᵢ₋₁ + mᵢ)/2 where both weights vanish, and each interval is the cubic Hermite
//! through its two nodes and slopes. Outside the data the curve continues as the parabola
//! through the three end points (ADAMS' default extrapolation).

/// Why a spline could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AkimaError {
    #[error("an Akima spline needs at least 4 points, got {0}")]
    TooFewPoints(usize),
    #[error("x and y have different lengths ({0} and {1})")]
    LengthMismatch(usize, usize),
    #[error("x must increase strictly and be finite (at index {0})")]
    NotIncreasing(usize),
}

/// An Akima spline through points `(x, y)`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "AkimaPoints", into = "AkimaPoints")]
pub struct Akima {
    x: Vec<f64>,
    y: Vec<f64>,
    slopes: Vec<f64>,
}

/// The serialised form: just the points.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct AkimaPoints {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

impl TryFrom<AkimaPoints> for Akima {
    type Error = AkimaError;
    fn try_from(p: AkimaPoints) -> Result<Self, AkimaError> {
        Akima::new(p.x, p.y)
    }
}

impl From<Akima> for AkimaPoints {
    fn from(a: Akima) -> Self {
        AkimaPoints { x: a.x, y: a.y }
    }
}

impl Akima {
    pub fn new(x: Vec<f64>, y: Vec<f64>) -> Result<Self, AkimaError> {
        let n = x.len();
        if n != y.len() {
            return Err(AkimaError::LengthMismatch(n, y.len()));
        }
        if n < 4 {
            return Err(AkimaError::TooFewPoints(n));
        }
        if let Some(i) = (0..n).find(|&i| !x[i].is_finite() || !y[i].is_finite()) {
            return Err(AkimaError::NotIncreasing(i));
        }
        if let Some(i) = (1..n).find(|&i| x[i] <= x[i - 1]) {
            return Err(AkimaError::NotIncreasing(i));
        }
        // m[k + 2] is the slope of segment k, k = −2 … n.
        let mut m = vec![0.0; n + 3];
        for k in 0..n - 1 {
            m[k + 2] = (y[k + 1] - y[k]) / (x[k + 1] - x[k]);
        }
        m[1] = 2.0 * m[2] - m[3];
        m[0] = 2.0 * m[1] - m[2];
        m[n + 1] = 2.0 * m[n] - m[n - 1];
        m[n + 2] = 2.0 * m[n + 1] - m[n];
        let slopes = (0..n)
            .map(|i| {
                let (mm2, mm1, m0, mp1) = (m[i], m[i + 1], m[i + 2], m[i + 3]);
                let (w1, w2) = ((mp1 - m0).abs(), (mm1 - mm2).abs());
                if w1 + w2 == 0.0 {
                    0.5 * (mm1 + m0)
                } else {
                    (w1 * mm1 + w2 * m0) / (w1 + w2)
                }
            })
            .collect();
        Ok(Self { x, y, slopes })
    }

    /// The slope the spline has at each node.
    pub fn node_slopes(&self) -> &[f64] {
        &self.slopes
    }

    /// Value and derivative at `x`.
    pub fn eval(&self, x: f64) -> (f64, f64) {
        let n = self.x.len();
        if x < self.x[0] {
            return parabola(
                [self.x[0], self.x[1], self.x[2]],
                [self.y[0], self.y[1], self.y[2]],
                x,
            );
        }
        if x > self.x[n - 1] {
            return parabola(
                [self.x[n - 3], self.x[n - 2], self.x[n - 1]],
                [self.y[n - 3], self.y[n - 2], self.y[n - 1]],
                x,
            );
        }
        let i = match self.x.binary_search_by(|v| v.total_cmp(&x)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i - 1,
        };
        let h = self.x[i + 1] - self.x[i];
        let m = (self.y[i + 1] - self.y[i]) / h;
        let (t0, t1) = (self.slopes[i], self.slopes[i + 1]);
        let a2 = (3.0 * m - 2.0 * t0 - t1) / h;
        let a3 = (t0 + t1 - 2.0 * m) / (h * h);
        let s = x - self.x[i];
        (
            self.y[i] + s * (t0 + s * (a2 + s * a3)),
            t0 + s * (2.0 * a2 + 3.0 * s * a3),
        )
    }
}

/// The parabola through three points, and its slope, at `x` (Newton form).
fn parabola(px: [f64; 3], py: [f64; 3], x: f64) -> (f64, f64) {
    let d01 = (py[1] - py[0]) / (px[1] - px[0]);
    let d12 = (py[2] - py[1]) / (px[2] - px[1]);
    let d012 = (d12 - d01) / (px[2] - px[0]);
    let value = py[0] + d01 * (x - px[0]) + d012 * (x - px[0]) * (x - px[1]);
    let slope = d01 + d012 * (2.0 * x - px[0] - px[1]);
    (value, slope)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn golden() -> Akima {
        Akima::new(
            (-4..=4).map(f64::from).collect(),
            vec![-3.6, -2.5, -1.2, -0.4, 0.0, 0.4, 1.2, 2.5, 3.6],
        )
        .unwrap()
    }

    #[test]
    fn golden_values() {
        let a = golden();
        let expected = [
            1.0, 1.157143, 1.133333, 0.4, 0.4, 0.4, 1.133333, 1.157143, 1.0,
        ];
        for (s, e) in a.node_slopes().iter().zip(expected) {
            assert!((s - e).abs() < 5e-7, "{s} vs {e}");
        }
        assert!((a.eval(0.5).0 - 0.2).abs() < 1e-9);
        assert!((a.eval(2.5).0 - 1.847024).abs() < 5e-7, "{}", a.eval(2.5).0);
        assert!(
            (a.eval(-3.5).0 - -3.069643).abs() < 5e-7,
            "{}",
            a.eval(-3.5).0
        );
        for (i, y) in [-3.6, -2.5, -1.2, -0.4, 0.0, 0.4, 1.2, 2.5, 3.6]
            .iter()
            .enumerate()
        {
            assert!((a.eval(i as f64 - 4.0).0 - y).abs() < 1e-12);
        }
    }

    #[test]
    fn extrapolates_by_the_end_parabola_continuously() {
        let a = golden();
        // Through (2, 1.2), (3, 2.5), (4, 3.6): y = 1.2 + 1.3 (x − 2) − 0.1 (x − 2)(x − 3).
        let x = 5.0;
        assert!((a.eval(x).0 - (1.2 + 1.3 * 3.0 - 0.1 * 3.0 * 2.0)).abs() < 1e-12);
        assert!((a.eval(4.0 + 1e-9).0 - a.eval(4.0).0).abs() < 1e-8);
        assert!((a.eval(-4.0 - 1e-9).0 - a.eval(-4.0).0).abs() < 1e-8);
    }

    #[test]
    fn derivative_matches_finite_difference_and_errors_are_clear() {
        let a = golden();
        for x in [-3.7, -1.5, 0.3, 2.5, 3.9, 4.5, -4.5] {
            let h = 1e-6;
            let fd = (a.eval(x + h).0 - a.eval(x - h).0) / (2.0 * h);
            assert!((a.eval(x).1 - fd).abs() < 1e-6, "x = {x}");
        }
        assert_eq!(
            Akima::new(vec![0.0, 1.0, 2.0], vec![0.0; 3]),
            Err(AkimaError::TooFewPoints(3))
        );
        assert_eq!(
            Akima::new(vec![0.0, 1.0, 1.0, 2.0], vec![0.0; 4]),
            Err(AkimaError::NotIncreasing(2))
        );
    }
}
