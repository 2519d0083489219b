//! Slack-length calibration (SPEC section 6). At full extension, the tibia free only along its
//! long axis under the compression, every wedge and sphere free: find for each group g the x_g
//! (−10 ≤ x_g ≤ 10 %, l₀ = l_e (100 − x_g)/100 for its fibres) at which the magnitude of the
//! group's resultant |Σ_j F_gj| equals its target F_g^e.
//!
//! l_e is each fibre's length in the settled extension state the contact assessment leaves
//! (decision): the segmented pose has the joint open by the cartilage gap of the scan (0.9 mm
//! on the demo phantom), and a percentage of a length the knee never has under load would
//! calibrate the gap, not the ligament. The fixed rules (ALL 115 %, PCL AL 110 %) use the same
//! l_e.
//!
//! With every target met the protocol's objective Σ_g (|Σ_j F_gj| − F_g^e)⁴ is zero, its
//! minimum; we solve the ten equations directly. Method: a projected secant–Newton iteration
//! on each x_g, the system re-solved to equilibrium after every update. The first slope of a
//! group is the derivative of its force with the geometry held (from the force law); later ones
//! are secants through the last two iterates, which include the equilibrium's response (the
//! sMCL's two parts pull on each other through their spheres), while the force changed by more
//! than 0.2 N between them (closer, the equilibrium's own tolerance would make them noisy). A slack group (no force, no
//! slope) jumps to the x at which its first fibre engages. The sMCL's proximal and distal parts
//! each have their own x and each meet 4 N (decision: one shared x cannot meet both in general).
//! Converged when every group is within `tolerance_n`; a group whose target lies outside the
//! bounds is reported, not hidden.

use serde::Serialize;

use super::statics::{self, Equilibrium, NotConverged, StaticsOptions};
use super::system::{Configuration, Evaluation, System, TibiaFreedom};
use crate::model::SlackRule;

/// Options of the calibration.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationOptions {
    /// Largest |achieved − target| of a calibrated group (N). Default 0.01 (the protocol asks
    /// for 0.05).
    pub tolerance_n: f64,
    /// Bound on |x| (%). Default 10.
    pub max_percent: f64,
    /// Iterations before giving up. Default 60.
    pub max_iterations: usize,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            tolerance_n: 0.01,
            max_percent: 10.0,
            max_iterations: 60,
        }
    }
}

/// One group's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupResult {
    pub group: String,
    pub fibres: Vec<String>,
    pub target_n: f64,
    pub achieved_n: f64,
    /// x (%): l₀ = l_e (100 − x)/100.
    pub percent: f64,
    pub met: bool,
}

/// The calibration's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub groups: Vec<GroupResult>,
    pub iterations: usize,
    /// Σ_g (|F_g| − F_g^e)⁴ (N⁴).
    pub objective_n4: f64,
    pub largest_error_n: f64,
    pub converged: bool,
    /// Every fibre's slack length (mm), model order.
    #[serde(skip)]
    pub slack_lengths_mm: Vec<f64>,
    #[serde(skip)]
    pub equilibrium: Option<Equilibrium>,
}

/// Why the calibration stopped.
#[derive(Debug, Clone, thiserror::Error)]
pub enum CalibrationError {
    #[error("the equilibrium at full extension did not converge (residual {:.3} N, {:.3} N·mm; largest forces {})", .0.force_residual_n, .0.moment_residual_n_mm, .0.dominant.join(", "))]
    Equilibrium(NotConverged),
}

/// The magnitude of each group's resultant at `evaluation`.
pub fn group_forces(system: &System, evaluation: &Evaluation) -> Vec<f64> {
    let model = &system.model;
    model
        .calibration_groups
        .iter()
        .map(|g| {
            g.fibres
                .iter()
                .filter_map(|n| model.fibres.iter().position(|f| &f.name == n))
                .fold(nalgebra::Vector3::zeros(), |a, i| {
                    a + evaluation.fibre_force[i]
                })
                .norm()
        })
        .collect()
}

/// Calibrate from the settled extension state `start`. Sets the system's slack lengths.
pub fn calibrate(
    system: &mut System,
    start: &Configuration,
    statics_options: &StaticsOptions,
    options: &CalibrationOptions,
) -> Result<Calibration, CalibrationError> {
    let axis = nalgebra::Vector3::from(system.model.loads.compression_direction);
    let freedom = TibiaFreedom::Along(axis);
    let groups = system.model.calibration_groups.clone();
    let members: Vec<Vec<usize>> = groups
        .iter()
        .map(|g| {
            g.fibres
                .iter()
                .filter_map(|n| system.model.fibres.iter().position(|f| &f.name == n))
                .collect()
        })
        .collect();
    // l_e: each fibre's length in the settled extension state.
    let extension = system.evaluate(start).fibre_length_mm;
    let mut base_slack: Vec<f64> = system
        .model
        .fibres
        .iter()
        .map(|f| f.slack_length_mm)
        .collect();
    for (i, f) in system.model.fibres.iter().enumerate() {
        if let SlackRule::PercentOfExtension { percent } = f.slack_rule {
            base_slack[i] = extension[i] * percent / 100.0;
        }
    }
    let slack_for = |x: &[f64]| {
        let mut slack = base_slack.clone();
        for (g, members) in members.iter().enumerate() {
            for &i in members {
                slack[i] = extension[i] * (100.0 - x[g]) / 100.0;
            }
        }
        slack
    };
    let bound = options.max_percent;
    let mut x = vec![0.0; groups.len()];
    let mut previous: Vec<Option<(f64, f64)>> = vec![None; groups.len()];
    let mut c = start.clone();
    let mut iterations = 0;
    let (equilibrium, forces) = loop {
        system.set_slack_lengths(&slack_for(&x));
        let eq = statics::solve(system, &c, freedom, statics_options)
            .map_err(CalibrationError::Equilibrium)?;
        c = eq.configuration.clone();
        let forces = group_forces(system, &eq.evaluation);
        let done = forces
            .iter()
            .zip(&groups)
            .all(|(f, g)| (f - g.target_n).abs() <= options.tolerance_n);
        if done || iterations >= options.max_iterations {
            break (eq, forces);
        }
        iterations += 1;
        let mut changed = false;
        for (g, group) in groups.iter().enumerate() {
            let error = forces[g] - group.target_n;
            if error.abs() <= options.tolerance_n {
                previous[g] = Some((x[g], forces[g]));
                continue;
            }
            let slope = match previous[g] {
                Some((x0, f0)) if (x[g] - x0).abs() > 1e-9 && (forces[g] - f0).abs() > 0.2 => {
                    (forces[g] - f0) / (x[g] - x0)
                }
                _ => held_slope(system, &eq.evaluation, &extension, &members[g], x[g]),
            };
            let next = if slope > 1e-9 {
                x[g] - error / slope
            } else {
                engage_percent(&eq.evaluation, &extension, &members[g]) + 0.3
            };
            // At most 1.5 % per iteration: a ligament pulled much tighter at once can pull the
            // knee far from the last equilibrium, and the solve from there is the slow part.
            let next = next.clamp(x[g] - 1.5, x[g] + 1.5).clamp(-bound, bound);
            previous[g] = Some((x[g], forces[g]));
            if (next - x[g]).abs() > 1e-12 {
                changed = true;
            }
            x[g] = next;
        }
        if !changed {
            // Every unmet group sits at a bound: nothing more to do.
            break (eq, forces);
        }
    };
    let results: Vec<GroupResult> = groups
        .iter()
        .zip(&forces)
        .zip(&x)
        .map(|((g, f), x)| GroupResult {
            group: g.name.clone(),
            fibres: g.fibres.clone(),
            target_n: g.target_n,
            achieved_n: *f,
            percent: *x,
            met: (f - g.target_n).abs() <= options.tolerance_n,
        })
        .collect();
    // A fold from +0: with every group fixed, `sum` would start from −0 and write "-0.0".
    let objective = results
        .iter()
        .fold(0.0, |sum, r| sum + (r.achieved_n - r.target_n).powi(4));
    let largest = results
        .iter()
        .map(|r| (r.achieved_n - r.target_n).abs())
        .fold(0.0, f64::max);
    Ok(Calibration {
        converged: results.iter().all(|r| r.met),
        groups: results,
        iterations,
        objective_n4: objective,
        largest_error_n: largest,
        slack_lengths_mm: slack_for(&x),
        equilibrium: Some(equilibrium),
    })
}

/// d|group force|/dx (N per %) with the geometry held, from the force law.
fn held_slope(
    system: &System,
    evaluation: &Evaluation,
    extension: &[f64],
    fibres: &[usize],
    x: f64,
) -> f64 {
    let h = 1e-3;
    let force = |x: f64| {
        fibres
            .iter()
            .map(|&i| {
                let f = &system.model.fibres[i];
                let l0 = extension[i] * (100.0 - x) / 100.0;
                let t = f
                    .law_with_slack(l0)
                    .force(evaluation.fibre_length_mm[i], 0.0)
                    .force_n;
                let direction = evaluation.fibre_force[i]
                    .try_normalize(1e-12)
                    .unwrap_or_else(nalgebra::Vector3::zeros);
                direction * t
            })
            .fold(nalgebra::Vector3::zeros(), |a, v| a + v)
            .norm()
    };
    (force(x + h) - force(x - h)) / (2.0 * h)
}

/// The x (%) at which the first of `fibres` becomes taut at its current length.
fn engage_percent(evaluation: &Evaluation, extension: &[f64], fibres: &[usize]) -> f64 {
    fibres
        .iter()
        .map(|&i| 100.0 * (1.0 - evaluation.fibre_length_mm[i] / extension[i]))
        .fold(f64::INFINITY, f64::min)
}
