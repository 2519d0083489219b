//! The protocol's ligament fibre force (SPEC section 5, Eq. 1a–1b), tension only.
//!
//! With l the insertion distance (mm), l̇ its rate (mm/s), l₀ the slack length, Δt the toe
//! elongation, K the linear stiffness (N/mm), c_d the damping (N·s/mm), n the fibre count of
//! the structure and f* the toe-region spline of the elongation l − l₀:
//!
//! F = (1/n) { [f*(l) + c_d l̇ B1] B2 + [K (l − (l₀+Δt)) + f*(l₀+Δt) + c_d l̇ B1] B3 }
//!
//! B1 = STEP(l̇, 0, 0, l̇ + 0.1, 1) — exactly as the protocol writes it: the upper bound moves
//!      with l̇, so B1 = Δ²(3 − 2Δ) with Δ = l̇ / (l̇ + 0.1) for l̇ > 0 and 0 otherwise
//!      (damping only while the fibre lengthens);
//! B2 = STEP(l, l₀, 0, l₀ + 0.1, 1) · STEP(l, l₀+Δt, 1, l₀+Δt+0.001, 0);
//! B3 = STEP(l, l₀+Δt, 0, l₀+Δt+0.001, 1).
//!
//! Variants (protocol Table 1):
//! - [`FibreLaw::ToeAndLinear`]: the equation as written (ACL, PCL, LCL, ALL, POL, sMCL).
//! - [`FibreLaw::ToeOnly`]: B3 = 0 (MPC, LPC, OPL, FFL). The spline is the whole curve, so
//!   B2 keeps only its lower switch: with nothing to hand over to, the upper switch would make
//!   the fibre go slack when stretched past its toe. **(decision)**
//! - [`FibreLaw::Linear`]: f* = 0, B2 = 0, B3 = STEP(l, l₀, 0, l₀ + 0.1, 1), Δt = 0 (meniscal
//!   horns and coronaries; the sMCL wrapping springs).
//!
//! The MPC and LPC fibres switch off above 30° of flexion through [`capsule_switch`], a STEP
//! over 29–31° rather than a jump that would break Newton's method.

use serde::{Deserialize, Serialize};

use super::akima::Akima;
use super::step::step;

/// Which form of the law a fibre follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FibreLaw {
    ToeAndLinear,
    ToeOnly,
    Linear,
}

/// One fibre's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fibre {
    pub law: FibreLaw,
    /// K (N/mm).
    pub stiffness_n_per_mm: f64,
    /// l₀ (mm).
    pub slack_length_mm: f64,
    /// Δt (mm); 0 for [`FibreLaw::Linear`].
    pub toe_elongation_mm: f64,
    /// n: fibres sharing the structure's force.
    pub fibre_count: u32,
    /// c_d (N·s/mm); the protocol's 1.5.
    pub damping_n_s_per_mm: f64,
    /// f*: force (N) against elongation l − l₀ (mm). Unused by [`FibreLaw::Linear`].
    pub toe: Option<Akima>,
}

/// Force and its partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FibreForce {
    /// Tension (N), ≥ 0.
    pub force_n: f64,
    /// ∂F/∂l (N/mm).
    pub d_length: f64,
    /// ∂F/∂l̇ (N·s/mm).
    pub d_velocity: f64,
}

/// The Blankevoort et al. (1991) toe, F = K u² / (2Δt) for 0 ≤ u ≤ Δt, sampled at `points`
/// elongations as an Akima spline: the default toe when no digitised curve is given. It meets
/// the linear region with the same force (K Δt / 2) and slope (K).
pub fn blankevoort1991_toe(
    stiffness_n_per_mm: f64,
    toe_elongation_mm: f64,
    points: usize,
) -> Akima {
    let points = points.max(4);
    let u: Vec<f64> = (0..points)
        .map(|i| toe_elongation_mm * i as f64 / (points - 1) as f64)
        .collect();
    let f = u
        .iter()
        .map(|u| stiffness_n_per_mm * u * u / (2.0 * toe_elongation_mm))
        .collect();
    Akima::new(u, f).expect("increasing samples")
}

/// B1 and dB1/dl̇, as the protocol writes it.
fn b1(velocity: f64) -> (f64, f64) {
    if velocity <= 0.0 {
        return (0.0, 0.0);
    }
    let upper = velocity + 0.1;
    let d = velocity / upper;
    let dd = 0.1 / (upper * upper);
    (d * d * (3.0 - 2.0 * d), 6.0 * d * (1.0 - d) * dd)
}

impl Fibre {
    /// Tension at length `length_mm` and lengthening rate `velocity_mm_per_s`.
    pub fn force(&self, length_mm: f64, velocity_mm_per_s: f64) -> FibreForce {
        let (l, v) = (length_mm, velocity_mm_per_s);
        let (l0, dt, k, cd) = (
            self.slack_length_mm,
            self.toe_elongation_mm,
            self.stiffness_n_per_mm,
            self.damping_n_s_per_mm,
        );
        let (b1, db1) = b1(v);
        let toe = |u: f64| self.toe.as_ref().map_or((0.0, 0.0), |s| s.eval(u));
        let damping = cd * v * b1;
        let d_damping = cd * (b1 + v * db1);
        let (f, df_dl, df_dv) = match self.law {
            FibreLaw::ToeAndLinear => {
                let (lower, dlower) = step(l, l0, 0.0, l0 + 0.1, 1.0);
                let (upper, dupper) = step(l, l0 + dt, 1.0, l0 + dt + 0.001, 0.0);
                let (b3, db3) = step(l, l0 + dt, 0.0, l0 + dt + 0.001, 1.0);
                let (b2, db2) = (lower * upper, dlower * upper + lower * dupper);
                let (fs, dfs) = toe(l - l0);
                let (fe, _) = toe(dt);
                let toe_part = fs + damping;
                let linear_part = k * (l - (l0 + dt)) + fe + damping;
                (
                    toe_part * b2 + linear_part * b3,
                    dfs * b2 + toe_part * db2 + k * b3 + linear_part * db3,
                    d_damping * (b2 + b3),
                )
            }
            FibreLaw::ToeOnly => {
                let (b2, db2) = step(l, l0, 0.0, l0 + 0.1, 1.0);
                let (fs, dfs) = toe(l - l0);
                let part = fs + damping;
                (part * b2, dfs * b2 + part * db2, d_damping * b2)
            }
            FibreLaw::Linear => {
                let (b3, db3) = step(l, l0, 0.0, l0 + 0.1, 1.0);
                let part = k * (l - l0) + damping;
                (part * b3, k * b3 + part * db3, d_damping * b3)
            }
        };
        let n = f64::from(self.fibre_count.max(1));
        if f <= 0.0 {
            return FibreForce {
                force_n: 0.0,
                d_length: 0.0,
                d_velocity: 0.0,
            };
        }
        FibreForce {
            force_n: f / n,
            d_length: df_dl / n,
            d_velocity: df_dv / n,
        }
    }
}

/// The factor (and its derivative per radian) that switches the posterior capsule fibres (MPC,
/// LPC) off above 30° of flexion: 1 below 29°, 0 above 31°, a STEP between.
pub fn capsule_switch(flexion_rad: f64) -> (f64, f64) {
    step(
        flexion_rad,
        29f64.to_radians(),
        1.0,
        31f64.to_radians(),
        0.0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acl() -> Fibre {
        Fibre {
            law: FibreLaw::ToeAndLinear,
            stiffness_n_per_mm: 19.09,
            slack_length_mm: 30.0,
            toe_elongation_mm: 1.8,
            fibre_count: 6,
            damping_n_s_per_mm: 1.5,
            toe: Some(blankevoort1991_toe(19.09, 1.8, 7)),
        }
    }

    #[test]
    fn hand_computed_forces_for_each_law() {
        let f = acl();
        // Below slack: nothing.
        assert_eq!(f.force(29.0, 0.0).force_n, 0.0);
        // In the toe (past the 0.1 mm lower switch): the Blankevoort quadratic, / n.
        let u: f64 = 1.2;
        let expected = 19.09 * u * u / (2.0 * 1.8) / 6.0;
        assert!(
            (f.force(30.0 + u, 0.0).force_n - expected).abs() < 0.01 * expected,
            "{}",
            f.force(31.2, 0.0).force_n
        );
        // In the linear region: K (l − l0 − Δt) + K Δt / 2, / n.
        let expected = (19.09 * 2.0 + 19.09 * 1.8 / 2.0) / 6.0;
        assert!((f.force(33.8, 0.0).force_n - expected).abs() < 1e-9);
        // Damping while lengthening: c_d l̇ B1, with B1 = Δ²(3 − 2Δ), Δ = l̇ / (l̇ + 0.1).
        let (v, d) = (0.3, 0.3 / 0.4);
        let b1 = d * d * (3.0 - 2.0 * d);
        let expected = (19.09 * 2.0 + 19.09 * 0.9 + 1.5 * v * b1) / 6.0;
        assert!((f.force(33.8, v).force_n - expected).abs() < 1e-9);
        // Shortening: no damping.
        assert!((f.force(33.8, -5.0).force_n - (19.09 * 2.0 + 19.09 * 0.9) / 6.0).abs() < 1e-9);

        let horn = Fibre {
            law: FibreLaw::Linear,
            stiffness_n_per_mm: 180.0,
            slack_length_mm: 10.0,
            toe_elongation_mm: 0.0,
            fibre_count: 1,
            damping_n_s_per_mm: 1.5,
            toe: None,
        };
        assert!((horn.force(10.5, 0.0).force_n - 90.0).abs() < 1e-9);
        assert_eq!(horn.force(9.9, 0.0).force_n, 0.0);

        let capsule = Fibre {
            law: FibreLaw::ToeOnly,
            toe: Some(blankevoort1991_toe(80.0, 2.0, 7)),
            stiffness_n_per_mm: 80.0,
            slack_length_mm: 30.0,
            toe_elongation_mm: 2.0,
            fibre_count: 3,
            damping_n_s_per_mm: 1.5,
        };
        // Past the toe the spline goes on (extrapolated parabola): the force keeps growing.
        let within = capsule.force(31.5, 0.0).force_n;
        let beyond = capsule.force(33.0, 0.0).force_n;
        assert!((within - 80.0 * 1.5 * 1.5 / 4.0 / 3.0).abs() < 0.01 * within);
        assert!(beyond > within);
    }

    #[test]
    fn continuous_monotonic_and_differentiable() {
        let f = acl();
        let mut previous = 0.0;
        let mut l = 29.5;
        while l < 34.0 {
            let force = f.force(l, 0.0);
            assert!(force.force_n >= previous - 1e-9, "not monotonic at {l}");
            // Bounded difference quotient: no jump (the steepest slope is K / n plus the
            // 0.001 mm blend's contribution, which is tiny since both sides agree there).
            assert!(
                (force.force_n - previous) / 1e-4 < 10.0 * 19.09 / 6.0,
                "jump at {l}"
            );
            previous = force.force_n;
            l += 1e-4;
        }
        for (l, v) in [
            (30.05, 0.0),
            (30.9, 0.2),
            (31.8005, 0.0),
            (33.0, 1.0),
            (33.0, 0.01),
        ] {
            let h = 1e-7;
            let d = f.force(l, v);
            let dl = (f.force(l + h, v).force_n - f.force(l - h, v).force_n) / (2.0 * h);
            let dv = (f.force(l, v + h).force_n - f.force(l, v - h).force_n) / (2.0 * h);
            assert!(
                (d.d_length - dl).abs() < 1e-3 * (1.0 + dl.abs()),
                "∂F/∂l at {l}: {} vs {dl}",
                d.d_length
            );
            assert!(
                (d.d_velocity - dv).abs() < 1e-3 * (1.0 + dv.abs()),
                "∂F/∂l̇ at {l}, {v}: {} vs {dv}",
                d.d_velocity
            );
        }
    }

    #[test]
    fn capsule_switch_is_smooth() {
        assert_eq!(capsule_switch(20f64.to_radians()).0, 1.0);
        assert_eq!(capsule_switch(35f64.to_radians()).0, 0.0);
        assert!((capsule_switch(30f64.to_radians()).0 - 0.5).abs() < 1e-12);
    }
}
