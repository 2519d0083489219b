//! `[simulate]`: the setting-up and passive-flexion run (SPEC sections 6–7).

use serde::{Deserialize, Serialize};

use super::calibration::CalibrationOptions;
use super::dynamics::DynamicOptions;
use super::statics::StaticsOptions;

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
    /// meniscus stopped converging at 117°.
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
        if !(self.flexion_max_deg > 0.0 && self.flexion_max_deg <= 160.0) {
            return Err(format!(
                "[simulate] flexion_max_deg is {}, expected 0 < angle ≤ 160",
                self.flexion_max_deg
            ));
        }
        if !(self.output_step_deg >= 0.05 && self.output_step_deg <= 10.0) {
            return Err(format!(
                "[simulate] output_step_deg is {}, expected 0.05 to 10",
                self.output_step_deg
            ));
        }
        if !(self.increment_deg >= 0.01 && self.increment_deg <= 10.0) {
            return Err(format!(
                "[simulate] increment_deg is {}, expected 0.01 to 10",
                self.increment_deg
            ));
        }
        if !(self.rate_deg_per_s > 0.0 && self.rate_deg_per_s.is_finite()) {
            return Err(format!(
                "[simulate] rate_deg_per_s is {}, expected a positive rate",
                self.rate_deg_per_s
            ));
        }
        if self.max_halvings > 10 {
            return Err(format!(
                "[simulate] max_halvings is {}, expected 0 to 10",
                self.max_halvings
            ));
        }
        if !(self.wedge_damping_n_s_per_mm >= 0.0 && self.wedge_damping_n_s_per_mm.is_finite()) {
            return Err("[simulate] wedge_damping_n_s_per_mm: expected ≥ 0".into());
        }
        let s = &self.statics;
        if !(s.force_tolerance_n > 0.0 && s.moment_tolerance_n_mm > 0.0 && s.max_step_mm > 0.0) {
            return Err("[simulate.statics] expected positive tolerances and max_step_mm".into());
        }
        let d = &self.dynamic;
        if !(d.error_tolerance > 0.0 && d.error_tolerance <= 0.1) {
            return Err(format!(
                "[simulate.dynamic] error_tolerance is {}, expected 0 < tolerance ≤ 0.1",
                d.error_tolerance
            ));
        }
        if !(d.initial_step_s > 0.0 && d.initial_step_s <= 1.0) {
            return Err(format!(
                "[simulate.dynamic] initial_step_s is {}, expected 0 < step ≤ 1 s",
                d.initial_step_s
            ));
        }
        let c = &self.calibration;
        if !(c.tolerance_n > 0.0 && c.max_percent > 0.0 && c.max_percent <= 50.0) {
            return Err(
                "[simulate.calibration] expected tolerance_n > 0 and 0 < max_percent ≤ 50".into(),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
