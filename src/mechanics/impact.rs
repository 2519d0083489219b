//! ADAMS' `IMPACT` contact force (one-sided, with a damping ramp).
//!
//! For a gap coordinate `x` that closes below `x1`, penetration p = x1 − x:
//!
//! F = max(0, k p^e − STEP(x, x1 − d, cmax, x1, 0) · ẋ)   for x < x1, else 0,
//!
//! so the damping grows smoothly from 0 at first touch to `cmax` at penetration `d`, and the
//! force never pulls. Units: x, x1, d in mm; ẋ in mm/s; k in N/mm^e; cmax in N·s/mm; F in N.

use super::step::step;

/// The force and its partial derivatives `(F, ∂F/∂x, ∂F/∂ẋ)`.
pub fn impact(x: f64, xdot: f64, x1: f64, k: f64, e: f64, cmax: f64, d: f64) -> (f64, f64, f64) {
    if x >= x1 {
        return (0.0, 0.0, 0.0);
    }
    let p = x1 - x;
    let (damping, damping_slope) = step(x, x1 - d, cmax, x1, 0.0);
    let force = k * p.powf(e) - damping * xdot;
    if force <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    let dforce_dx = -k * e * p.powf(e - 1.0) - damping_slope * xdot;
    (force, dforce_dx, -damping)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_values() {
        let f = |x: f64| impact(x, -1.0, 1.0, 100.0, 1.5, 25.0, 0.1).0;
        assert!((f(0.95) - 13.618).abs() < 5e-4, "{}", f(0.95));
        assert!((f(0.85) - 30.809).abs() < 5e-4, "{}", f(0.85));
        assert_eq!(f(1.0), 0.0);
        assert_eq!(f(1.2), 0.0);
        // Separating fast: damping would pull, the force stays at zero.
        assert_eq!(impact(0.99, 100.0, 1.0, 100.0, 1.5, 25.0, 0.1).0, 0.0);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let h = 1e-7;
        for (x, v) in [(0.95, -1.0), (0.85, -2.0), (0.97, 0.5)] {
            let (_, dx, dv) = impact(x, v, 1.0, 100.0, 1.5, 25.0, 0.1);
            let f = |x: f64, v: f64| impact(x, v, 1.0, 100.0, 1.5, 25.0, 0.1).0;
            assert!((dx - (f(x + h, v) - f(x - h, v)) / (2.0 * h)).abs() < 1e-4);
            assert!((dv - (f(x, v + h) - f(x, v - h)) / (2.0 * h)).abs() < 1e-4);
        }
    }
}
