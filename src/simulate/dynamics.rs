//! Passive flexion by integrating the equations of motion (`[simulate] method = "dynamic"`):
//! a variable-step BDF of order 2 (order 1 for the first step), the family of ADAMS' GSTIFF,
//! with local-error control.
//!
//! The femur turns at the prescribed rate θ̇ (`rate_deg_per_s`). The tibia is a rigid body
//! with the model's mass and inertia: M(q) q̈ = R(q, q̇) in its five coordinates (the
//! velocity-squared terms are dropped: m θ̇² r is about 0.22 kg × (0.024 rad/s)² × 60 mm ≈
//! 7e-6 N for lenhart2015's tibia at 1.35 °/s). Every element's
//! protocol damping acts — the ligaments' c_d on their lengthening rate, the IMPACT contact
//! damping on the depth rate, the wedge joints' Table 2 damping — with the velocities of the
//! bodies. The meniscus wedges (1e-5 kg/m³) and the sMCL spheres (0.001 kg) are carried as
//! massless states: the wedges obey c q̇ = R(q, q̇) with the same drag c on their
//! coordinates as the quasi-static method (`wedge_damping_n_s_per_mm`, rotations × (10 mm)²),
//! so that both methods solve the same model; the spheres are algebraic (R = 0). The whole is
//! an index-1 DAE, which BDF integrates directly.
//!
//! Each step solves, for x at t_{n+1} = t_n + h, with the BDF derivative
//! ẋ = (α₀ x + α₁ x_n + α₂ x_{n−1}) / h, the tibia's v = ẋ_tibia and v̇ likewise,
//! R(x, ẋ) − c ⊙ ẋ − M v̇ = 0 by the equilibrium solver's damped Newton
//! ([`statics::solve_with_step`] with [`statics::Step::Bdf`]). Variable-step BDF2: ω = h / h_prev,
//! α₀ = (1 + 2ω)/(1 + ω), α₁ = −(1 + ω), α₂ = ω²/(1 + ω).
//!
//! Error control: the local truncation error of BDF2 is −(2/9) h³ x‴, x‴ estimated from the
//! third divided difference of the last four solutions (the first steps, without that history,
//! are limited to `initial_step_s`). A step is accepted when
//! max_i |LTE_i| ≤ `error_tolerance` (mm and rad, as ADAMS' ERROR); the next h is
//! 0.9 h (tolerance / error)^(1/3), within [0.2 h, 2 h], and never past the next output angle,
//! so that every output row is an integration point: a remainder up to 1.2 h before it is
//! taken in one step, one under 2 h in two equal ones (no slivers). A step whose Newton solve
//! fails is halved, up to 2^`max_halvings` × smaller than the output interval; a step of that
//! smallest size is accepted even when its error estimate exceeds the tolerance, and the row
//! is then marked `noise_limited` in `convergence.csv`.

use nalgebra::DVector;

use super::flexion::{FlexionError, FlexionRow, Sweep};
use super::statics::{self, BdfStep};
use super::system::{Configuration, System, TibiaFreedom};

/// `[simulate.dynamic]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamicOptions {
    /// Largest local truncation error per step and coordinate (mm, rad). Default 1e-3, the
    /// protocol's ADAMS integrator error.
    pub error_tolerance: f64,
    /// Step of the first integration steps (s). Default 0.05.
    pub initial_step_s: f64,
}

impl Default for DynamicOptions {
    fn default() -> Self {
        Self {
            error_tolerance: 1e-3,
            initial_step_s: 0.05,
        }
    }
}

/// One accepted integration point.
struct Point {
    t: f64,
    x: DVector<f64>,
    /// ẋ of the tibia's five coordinates.
    v: DVector<f64>,
}

/// Integrate from `start` (the calibrated extension state, at rest) to `flexion_max_deg`.
pub fn sweep(
    system: &System,
    start: &Configuration,
    sweep: &Sweep,
    options: &DynamicOptions,
    progress: &dyn Fn(f64),
) -> Result<Vec<FlexionRow>, FlexionError> {
    let freedom = TibiaFreedom::Five;
    let rate = sweep.rate_deg_per_s.to_radians();
    let output_interval = sweep.output_step_deg / sweep.rate_deg_per_s;
    let end = sweep.flexion_max_deg / sweep.rate_deg_per_s;
    let drag = system.wedge_damping(sweep.wedge_damping.unwrap_or(0.0), freedom);
    let first = statics::solve(system, start, freedom, sweep.statics)
        .map_err(|e| FlexionError::new(0.0, None, e))?;
    let mut history = vec![Point {
        t: 0.0,
        x: system.pack(&first.configuration, freedom),
        v: DVector::zeros(5),
    }];
    let mut current = first.configuration.clone();
    let (iterations_0, evaluations_0) = (first.iterations, first.evaluations);
    let mut rows = vec![FlexionRow::new(
        system,
        first,
        0.0,
        iterations_0,
        evaluations_0,
        None,
        vec![],
    )];
    let mut hint = None;
    let mut h = options.initial_step_s.min(output_interval);
    let smallest_allowed = output_interval / f64::from(1u32 << sweep.max_halvings);
    let (mut iterations, mut evaluations) = (0, 0);
    let (mut smallest, mut floor_accepted) = (f64::INFINITY, false);
    let mut retrying = false;
    let mut retried = vec![];
    let mut next_output = 1;
    while history.last().expect("history").t < end - 1e-9 {
        let last = history.last().expect("history");
        let output_t = (next_output as f64 * output_interval).min(end);
        // Land on the output angle without a sliver: stretch the step by up to 20 % over a
        // short remainder (not right after a rejection, which must shrink the step), split a
        // remainder under two steps in halves.
        let remaining = output_t - last.t;
        let stretch = if retrying { 1.0 } else { 1.2 };
        let h_step = if remaining <= stretch * h {
            remaining
        } else if remaining < 2.0 * h {
            remaining / 2.0
        } else {
            h
        };
        let t = last.t + h_step;
        let (alpha, previous) = match history.len() {
            1 => ([1.0, -1.0, 0.0], None),
            n => {
                let p = &history[n - 2];
                let w = h_step / (last.t - p.t);
                (
                    [(1.0 + 2.0 * w) / (1.0 + w), -(1.0 + w), w * w / (1.0 + w)],
                    Some(p),
                )
            }
        };
        let mut rate_offset = &last.x * (alpha[1] / h_step);
        let mut acceleration_offset = &last.v * (alpha[1] / h_step);
        if let Some(p) = previous {
            rate_offset += &p.x * (alpha[2] / h_step);
            acceleration_offset += &p.v * (alpha[2] / h_step);
        }
        let step = BdfStep {
            rate_per_coordinate: alpha[0] / h_step,
            rate_offset,
            acceleration_offset,
            mass: system.tibia_mass_matrix(&current),
            flexion_rate_rad_per_s: rate,
            drag: drag.clone(),
        };
        // Predictor: linear extrapolation of the last two points.
        let mut guess = current.clone();
        guess.flexion_rad = rate * t;
        if let Some(p) = previous {
            let s = h_step / (last.t - p.t);
            let x = &last.x + (&last.x - &p.x) * s;
            system.unpack(&x, &mut guess, freedom);
        }
        let at_smallest = h_step <= smallest_allowed * (1.0 + 1e-9);
        let solved = statics::solve_with_step(
            system,
            &guess,
            freedom,
            sweep.statics,
            Some(statics::Step::Bdf(&step)),
            hint.take(),
            !at_smallest,
        );
        let mut eq = match solved {
            Ok(eq) => eq,
            Err(e) => {
                iterations += e.iterations;
                evaluations += e.evaluations;
                if at_smallest {
                    return Err(FlexionError::new(
                        sweep.rate_deg_per_s * t,
                        Some(sweep.rate_deg_per_s * h_step),
                        e,
                    ));
                }
                retried.push(FlexionError::new(
                    sweep.rate_deg_per_s * t,
                    Some(sweep.rate_deg_per_s * h_step),
                    e,
                ));
                h = h_step / 2.0;
                retrying = true;
                continue;
            }
        };
        let x = system.pack(&eq.configuration, freedom);
        let v = (&x * step.rate_per_coordinate + &step.rate_offset)
            .rows(0, 5)
            .into_owned();
        let error = local_error(&history, t, &x);
        let tolerance = options.error_tolerance;
        let factor = match error {
            Some(e) if e > 0.0 => (0.9 * (tolerance / e).cbrt()).clamp(0.2, 2.0),
            _ => 2.0,
        };
        let over_tolerance = error.is_some_and(|e| e > tolerance);
        iterations += eq.iterations;
        evaluations += eq.evaluations;
        if over_tolerance && h_step > smallest_allowed {
            h = (h_step * factor).max(smallest_allowed);
            retrying = true;
            continue;
        }
        retrying = false;
        // A step at the smallest allowed size is taken even over the tolerance, and its row
        // says so.
        floor_accepted |= over_tolerance;
        hint = eq.jacobian.take();
        smallest = smallest.min(h_step);
        current = eq.configuration.clone();
        history.push(Point { t, x, v });
        if history.len() > 4 {
            history.remove(0);
        }
        // Until four points give the error estimate, keep to the initial step.
        h = if error.is_some() {
            (h_step * factor).min(output_interval)
        } else {
            options.initial_step_s.min(output_interval)
        };
        if (t - output_t).abs() < 1e-9 {
            let deg = (next_output as f64 * sweep.output_step_deg).min(sweep.flexion_max_deg);
            eq.noise_limited |= floor_accepted;
            rows.push(FlexionRow::new(
                system,
                eq,
                deg,
                iterations,
                evaluations,
                Some(sweep.rate_deg_per_s * smallest),
                std::mem::take(&mut retried),
            ));
            progress(deg);
            (iterations, evaluations) = (0, 0);
            (smallest, floor_accepted) = (f64::INFINITY, false);
            next_output += 1;
        }
    }
    Ok(rows)
}

/// max_i |LTE_i| of BDF2 for the new point (t, x): (2/9) h³ |x‴|, x‴ = 6 × the third divided
/// difference over the new point and the last three; `None` without three earlier points.
fn local_error(history: &[Point], t: f64, x: &DVector<f64>) -> Option<f64> {
    let n = history.len();
    if n < 3 {
        return None;
    }
    let points: Vec<(f64, &DVector<f64>)> = history[n - 3..]
        .iter()
        .map(|p| (p.t, &p.x))
        .chain(std::iter::once((t, x)))
        .collect();
    let first: Vec<DVector<f64>> = (0..3)
        .map(|i| (points[i + 1].1 - points[i].1) / (points[i + 1].0 - points[i].0))
        .collect();
    let second: Vec<DVector<f64>> = (0..2)
        .map(|i| (&first[i + 1] - &first[i]) / (points[i + 2].0 - points[i].0))
        .collect();
    let third = (&second[1] - &second[0]) / (points[3].0 - points[0].0);
    let h = t - history[n - 1].t;
    Some(2.0 / 9.0 * h.powi(3) * 6.0 * third.amax())
}
