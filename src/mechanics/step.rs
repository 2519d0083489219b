//! ADAMS' `STEP` and `STEP5` functions: smooth transitions from `h0` at `x0` to `h1` at `x1`.
//!
//! With Δ = (x − x0)/(x1 − x0):
//! - `step`:  h0 + (h1 − h0) Δ² (3 − 2Δ)            (cubic; C¹)
//! - `step5`: h0 + (h1 − h0) Δ³ (10 − 15Δ + 6Δ²)     (quintic; C²)
//!
//! and h0 for x ≤ x0, h1 for x ≥ x1. Each returns `(value, d value / dx)`.

/// ADAMS `STEP(x, x0, h0, x1, h1)` and its derivative with respect to `x`.
pub fn step(x: f64, x0: f64, h0: f64, x1: f64, h1: f64) -> (f64, f64) {
    if x <= x0 {
        return (h0, 0.0);
    }
    if x >= x1 {
        return (h1, 0.0);
    }
    let width = x1 - x0;
    let d = (x - x0) / width;
    let value = h0 + (h1 - h0) * d * d * (3.0 - 2.0 * d);
    let slope = (h1 - h0) * 6.0 * d * (1.0 - d) / width;
    (value, slope)
}

/// ADAMS `STEP5(x, x0, h0, x1, h1)` and its derivative with respect to `x`.
pub fn step5(x: f64, x0: f64, h0: f64, x1: f64, h1: f64) -> (f64, f64) {
    if x <= x0 {
        return (h0, 0.0);
    }
    if x >= x1 {
        return (h1, 0.0);
    }
    let width = x1 - x0;
    let d = (x - x0) / width;
    let value = h0 + (h1 - h0) * d.powi(3) * (10.0 - 15.0 * d + 6.0 * d * d);
    let slope = (h1 - h0) * 30.0 * d * d * (1.0 - d).powi(2) / width;
    (value, slope)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_values() {
        for (x, expected) in [
            (2.0, 0.0),
            (3.0, 0.0),
            (3.5, 0.5),
            (4.0, 1.0),
            (5.0, 1.0),
            (3.25, 0.15625),
        ] {
            assert!(
                (step(x, 3.0, 0.0, 4.0, 1.0).0 - expected).abs() < 1e-12,
                "step({x})"
            );
        }
        assert!((step5(3.25, 3.0, 0.0, 4.0, 1.0).0 - 0.103515625).abs() < 1e-12);
        assert!((step5(3.5, 3.0, 0.0, 4.0, 1.0).0 - 0.5).abs() < 1e-12);
        // Falling steps and other heights.
        assert!((step(3.25, 3.0, 2.0, 4.0, -2.0).0 - (2.0 - 4.0 * 0.15625)).abs() < 1e-12);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let h = 1e-6;
        for f in [step as fn(f64, f64, f64, f64, f64) -> (f64, f64), step5] {
            for x in [3.1, 3.25, 3.5, 3.9] {
                let fd =
                    (f(x + h, 3.0, 1.0, 4.0, -2.0).0 - f(x - h, 3.0, 1.0, 4.0, -2.0).0) / (2.0 * h);
                assert!((f(x, 3.0, 1.0, 4.0, -2.0).1 - fd).abs() < 1e-6, "x = {x}");
            }
            // C¹ at the ends: the slope vanishes there.
            assert!(f(3.0 + 1e-9, 3.0, 0.0, 4.0, 1.0).1.abs() < 1e-6);
            assert!(f(4.0 - 1e-9, 3.0, 0.0, 4.0, 1.0).1.abs() < 1e-6);
        }
    }
}
