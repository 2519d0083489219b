//! `[simulate]`: the setting-up and passive-flexion run (SPEC sections 6–7).

use serde::{Deserialize, Serialize};

use super::calibration::CalibrationOptions;
use super::dynamics::DynamicOptions;
use super::statics::StaticsOptions;
use crate::config::expect;

/// How the passive flexion is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Equilibrium at every increment (the default; the loading is slow).
    #[default]
    QuasiStatic,
    /// The equations of motion integrated by BDF (see `simulate::dynamics`).
    Dynamic,
}

/// `[simulate]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulateOptions {
    /// How the passive flexion is solved. Default `quasi_static`.
    pub method: Method,
    /// Flexion at the end of the run (deg). Default 130.
    pub flexion_max_deg: f64,
    /// Flexion rate (deg/s). Default 1.35: it sets the time step of the wedges' damping.
    pub rate_deg_per_s: f64,
    /// Output increment (deg). Default 1.
    pub output_step_deg: f64,
    /// Largest solution increment of the quasi-static method (deg): each output interval is
    /// walked in equal increments no larger than this (one increment per interval when it is
    /// the larger). Default 0.5. On lenhart2015 (back to back, 2026-12-14)
    /// it is no faster than 1° with the current line search (61.9 s vs 61.8 s in all; 889 vs
    /// 715 Newton iterations) and moves the kinematics by under 0.06° / 0.03 mm.
    pub increment_deg: f64,
    /// A failed increment (quasi-static) or integration step (dynamic: of the output
    /// interval) is halved up to this many times. Default 6 (1/64 of it).
    pub max_halvings: u32,
    /// Damping of the massless wedges' motion (N·s/mm; see `simulate::flexion`). Default 3,
    /// half the contacts' full IMPACT damping (6 N·s/mm): with 1, lenhart2015's medial
    /// meniscus stopped converging at 117°, with 2 at 118.6°. The path depends on it: with 4
    /// and 6 lenhart2015's moves by up to 1.2° and 2.4° (2026-12-25; the README's table).
    pub wedge_damping_n_s_per_mm: f64,
    /// Contact force above which the assessment acts (N). Default 10.
    pub assessment_force_limit_n: f64,
    pub statics: StaticsOptions,
    pub calibration: CalibrationOptions,
    /// The dynamic method's integrator (used with `method = "dynamic"`).
    pub dynamic: DynamicOptions,
}

impl Default for SimulateOptions {
    fn default() -> Self {
        Self {
            method: Method::QuasiStatic,
            flexion_max_deg: 130.0,
            rate_deg_per_s: 1.35,
            output_step_deg: 1.0,
            increment_deg: 0.5,
            max_halvings: 6,
            wedge_damping_n_s_per_mm: 3.0,
            assessment_force_limit_n: 10.0,
            statics: StaticsOptions::default(),
            calibration: CalibrationOptions::default(),
            dynamic: DynamicOptions::default(),
        }
    }
}

impl SimulateOptions {
    /// Check ranges; the message names the key and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let finite_positive = |v: f64| v > 0.0 && v.is_finite();
        expect(
            self.flexion_max_deg > 0.0 && self.flexion_max_deg <= 160.0,
            "[simulate] flexion_max_deg",
            self.flexion_max_deg,
            "0 < angle ≤ 160",
        )?;
        expect(
            (0.05..=10.0).contains(&self.output_step_deg),
            "[simulate] output_step_deg",
            self.output_step_deg,
            "0.05 to 10",
        )?;
        // The sweep writes a row every output step and the last one at the end: an end between
        // two steps would be left out (12.5° in 2° steps ended at 12°) or overshot.
        let steps = self.flexion_max_deg / self.output_step_deg;
        let whole = steps.round();
        // Printed to a nanodegree, so that 433 steps of 0.3° read 129.9.
        let end_after = |steps: f64| (steps * self.output_step_deg * 1e9).round() / 1e9;
        let mut nearest = vec![end_after(steps.ceil())];
        if steps >= 1.0 {
            nearest.insert(0, end_after(steps.floor()));
        }
        expect(
            (steps - whole).abs() <= 1e-9 * whole.max(1.0),
            "[simulate] flexion_max_deg",
            self.flexion_max_deg,
            &format!(
                "a whole number of output steps (output_step_deg = {}): {}",
                self.output_step_deg,
                nearest
                    .iter()
                    .map(f64::to_string)
                    .collect::<Vec<_>>()
                    .join(" or ")
            ),
        )?;
        expect(
            (0.01..=10.0).contains(&self.increment_deg),
            "[simulate] increment_deg",
            self.increment_deg,
            "0.01 to 10",
        )?;
        expect(
            finite_positive(self.rate_deg_per_s),
            "[simulate] rate_deg_per_s",
            self.rate_deg_per_s,
            "a positive rate",
        )?;
        expect(
            self.max_halvings <= 10,
            "[simulate] max_halvings",
            self.max_halvings,
            "0 to 10",
        )?;
        expect(
            self.wedge_damping_n_s_per_mm >= 0.0 && self.wedge_damping_n_s_per_mm.is_finite(),
            "[simulate] wedge_damping_n_s_per_mm",
            self.wedge_damping_n_s_per_mm,
            "≥ 0",
        )?;
        expect(
            finite_positive(self.assessment_force_limit_n),
            "[simulate] assessment_force_limit_n",
            self.assessment_force_limit_n,
            "a positive force (N)",
        )?;
        let s = &self.statics;
        expect(
            finite_positive(s.force_tolerance_n),
            "[simulate.statics] force_tolerance_n",
            s.force_tolerance_n,
            "a positive force (N)",
        )?;
        expect(
            finite_positive(s.moment_tolerance_n_mm),
            "[simulate.statics] moment_tolerance_n_mm",
            s.moment_tolerance_n_mm,
            "a positive moment (N·mm)",
        )?;
        expect(
            s.max_iterations >= 1,
            "[simulate.statics] max_iterations",
            s.max_iterations,
            "at least 1",
        )?;
        // Below 1 the noise floor would be tighter than the tolerances it relaxes.
        expect(
            s.noise_floor_factor >= 1.0 && s.noise_floor_factor.is_finite(),
            "[simulate.statics] noise_floor_factor",
            s.noise_floor_factor,
            "a finite factor ≥ 1",
        )?;
        expect(
            s.bracket_step_mm >= 0.0 && s.bracket_step_mm.is_finite(),
            "[simulate.statics] bracket_step_mm",
            s.bracket_step_mm,
            "a finite length ≥ 0 (mm)",
        )?;
        // μ only ever changes by factors, so a zero start could never grow.
        expect(
            finite_positive(s.mu_start),
            "[simulate.statics] mu_start",
            s.mu_start,
            "a positive stiffness (N/mm)",
        )?;
        expect(
            s.mu_max >= s.mu_start && s.mu_max.is_finite(),
            "[simulate.statics] mu_max",
            s.mu_max,
            "a finite stiffness ≥ mu_start (N/mm)",
        )?;
        expect(
            finite_positive(s.max_step_mm),
            "[simulate.statics] max_step_mm",
            s.max_step_mm,
            "a positive length (mm)",
        )?;
        let d = &self.dynamic;
        expect(
            d.error_tolerance > 0.0 && d.error_tolerance <= 0.1,
            "[simulate.dynamic] error_tolerance",
            d.error_tolerance,
            "0 < tolerance ≤ 0.1",
        )?;
        expect(
            d.initial_step_s > 0.0 && d.initial_step_s <= 1.0,
            "[simulate.dynamic] initial_step_s",
            d.initial_step_s,
            "0 < step ≤ 1 s",
        )?;
        let c = &self.calibration;
        expect(
            finite_positive(c.tolerance_n),
            "[simulate.calibration] tolerance_n",
            c.tolerance_n,
            "a positive force (N)",
        )?;
        expect(
            c.max_percent > 0.0 && c.max_percent <= 50.0,
            "[simulate.calibration] max_percent",
            c.max_percent,
            "0 < percent ≤ 50",
        )?;
        expect(
            c.max_iterations >= 1,
            "[simulate.calibration] max_iterations",
            c.max_iterations,
            "at least 1",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_end_is_a_whole_number_of_output_steps() {
        let ending = |flexion_max_deg: f64, output_step_deg: f64| SimulateOptions {
            flexion_max_deg,
            output_step_deg,
            ..Default::default()
        };
        assert_eq!(ending(12.0, 2.0).validate(), Ok(()));
        assert_eq!(ending(130.0, 0.2).validate(), Ok(()));
        assert_eq!(ending(1.0, 0.05).validate(), Ok(()));
        assert_eq!(
            ending(12.5, 2.0).validate().unwrap_err(),
            "[simulate] flexion_max_deg is 12.5, expected a whole number of output steps \
             (output_step_deg = 2): 12 or 14"
        );
        assert!(ending(130.0, 0.3)
            .validate()
            .unwrap_err()
            .ends_with("(output_step_deg = 0.3): 129.9 or 130.2"));
        assert!(ending(1.0, 3.0)
            .validate()
            .unwrap_err()
            .ends_with("(output_step_deg = 3): 3"));
    }

    #[test]
    fn defaults_are_valid_and_bad_keys_are_named() {
        assert_eq!(SimulateOptions::default().validate(), Ok(()));
        // A finer output than the default increment is fine: one increment per interval.
        let fine = SimulateOptions {
            output_step_deg: 0.2,
            ..Default::default()
        };
        assert_eq!(fine.validate(), Ok(()));
        let zero_increment = SimulateOptions {
            increment_deg: 0.0,
            ..Default::default()
        };
        assert!(zero_increment
            .validate()
            .unwrap_err()
            .contains("[simulate] increment_deg is 0"));
        let no_output = SimulateOptions {
            output_step_deg: 0.0,
            ..Default::default()
        };
        assert!(no_output
            .validate()
            .unwrap_err()
            .contains("output_step_deg"));
    }
}
