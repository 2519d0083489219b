//! Static equilibrium of the free coordinates, R(x) = 0, by damped Newton
//! (Levenberg–Marquardt) with a backtracking line search.
//!
//! Each iteration solves (J − μ W) δ = −R, J = ∂R/∂x by locality-aware forward differences
//! ([`System::jacobian`]; kept for the next iteration after a full step that cut the residual
//! by 4× or more — and handed on to the next flexion angle's solve — recomputed otherwise or
//! when the kept one makes no progress), W = diag(1 N/mm for a translation, (10 mm)² N/mm for a rotation) so
//! that μ (N/mm) means the same for both. μ is the proximal (overdamped) term that carries the
//! solve through near-singular states — a meniscus wedge touching nothing, a slack ligament: it
//! only shapes the step, so a converged solution is a true equilibrium (R ≈ 0, not R = μ W δ).
//! μ starts at `mu_start`, shrinks ×0.3 after an accepted full step and grows ×10 when the line
//! search fails. A full step that does not increase the residual is accepted: across a gap,
//! where nothing touches yet, the residual is flat and the proximal step is what closes it. Steps are capped at `max_step_mm` (translations) and `max_step_mm / 10 mm`
//! (rotations). Converged when every force residual is below `force_tolerance_n` and every
//! moment residual below `moment_tolerance_n_mm` — or, when no step reduces the residual any
//! more or the iterations run out, within `noise_floor_factor` of them (marked
//! `noise_limited`).

use nalgebra::{DMatrix, DVector};

use super::system::{Configuration, Evaluation, System, TibiaFreedom};

/// Options of the equilibrium solve.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StaticsOptions {
    /// Largest force residual of a converged solution (N). Default 0.05: the vertex-based
    /// contact's force moves in steps of about 0.01 N as vertices cross a surface, so a
    /// tighter tolerance would chase that noise.
    pub force_tolerance_n: f64,
    /// Largest moment residual (N·mm). Default 1.
    pub moment_tolerance_n_mm: f64,
    /// Newton iterations before giving up. Default 40.
    pub max_iterations: usize,
    /// When no step reduces the residual, a solution within this many tolerances is accepted
    /// and marked noise-limited: the vertex-based contact is piecewise smooth (a vertex crossing
    /// a surface, two contact groups merging into one patch), so its force has a granularity
    /// of a few hundredths of a newton. Default 4.
    pub noise_floor_factor: f64,
    /// Initial proximal term μ (N/mm). Default 0.01.
    pub mu_start: f64,
    /// Largest translation per iteration (mm). Default 0.5.
    pub max_step_mm: f64,
}

impl Default for StaticsOptions {
    fn default() -> Self {
        Self {
            force_tolerance_n: 0.05,
            moment_tolerance_n_mm: 1.0,
            max_iterations: 40,
            noise_floor_factor: 10.0,
            mu_start: 0.01,
            max_step_mm: 0.5,
        }
    }
}

/// A converged equilibrium.
#[derive(Debug, Clone)]
pub struct Equilibrium {
    pub configuration: Configuration,
    pub evaluation: Evaluation,
    pub iterations: usize,
    /// Largest force and moment residuals (N, N·mm).
    pub force_residual_n: f64,
    pub moment_residual_n_mm: f64,
    /// Norm of the last Newton step (mm, rad mixed as in W).
    pub last_step: f64,
    /// No step could reduce the residual further, and it was within `noise_floor_factor` ×
    /// the tolerances: accepted as limited by the contact force's granularity.
    pub noise_limited: bool,
    /// ∂R/∂x (without damping) of the last iteration, for a nearby solve to start from.
    pub jacobian: Option<DMatrix<f64>>,
}

/// A solve that did not converge.
#[derive(Debug, Clone)]
pub struct NotConverged {
    pub iterations: usize,
    /// The coordinate with the largest residual.
    pub worst: String,
    pub force_residual_n: f64,
    pub moment_residual_n_mm: f64,
    pub dominant: Vec<String>,
}

/// Which entries of x and R are rotations / moments.
fn rotational(system: &System, freedom: TibiaFreedom) -> Vec<bool> {
    let mut mask = match freedom {
        TibiaFreedom::Five => vec![true, true, false, false, false],
        TibiaFreedom::Along(_) => vec![false],
    };
    mask.extend(system.dof_kinds());
    mask
}

fn worst(system: &System, r: &DVector<f64>, rotational: &[bool], freedom: TibiaFreedom) -> String {
    let scaled = |i: usize| {
        if rotational[i] {
            r[i].abs() / 10.0
        } else {
            r[i].abs()
        }
    };
    let i = (0..r.len())
        .max_by(|&a, &b| scaled(a).total_cmp(&scaled(b)))
        .unwrap_or(0);
    format!("{} ({:.3})", system.dof_name(i, freedom), r[i])
}

fn residual_sizes(r: &DVector<f64>, rotational: &[bool]) -> (f64, f64) {
    r.iter()
        .zip(rotational)
        .fold((0.0, 0.0), |(f, m), (v, rot)| {
            if *rot {
                (f, f64::max(m, v.abs()))
            } else {
                (f64::max(f, v.abs()), m)
            }
        })
}

/// Solve for equilibrium from `start`.
pub fn solve(
    system: &System,
    start: &Configuration,
    freedom: TibiaFreedom,
    options: &StaticsOptions,
) -> Result<Equilibrium, NotConverged> {
    solve_damped(system, start, freedom, options, None, None)
}

/// Viscous resistance of some coordinates to moving from where they were one time step ago:
/// the residual gains −μ_i (x_i − x_i^prev) (an implicit-Euler step of a massless damped body).
#[derive(Debug, Clone)]
pub struct Damping {
    pub previous: DVector<f64>,
    /// μ_i (N/mm, or N·mm/rad), 0 for undamped coordinates.
    pub mu: DVector<f64>,
}

/// [`solve`] with the residual R(x) − μ ⊙ (x − x_prev) when `damping` is given, starting
/// from the Jacobian `hint` (a nearby solve's) when given: it is kept only while it works.
pub fn solve_damped(
    system: &System,
    start: &Configuration,
    freedom: TibiaFreedom,
    options: &StaticsOptions,
    damping: Option<&Damping>,
    hint: Option<DMatrix<f64>>,
) -> Result<Equilibrium, NotConverged> {
    const ROTATION_SCALE_MM: f64 = 10.0;
    let rot = rotational(system, freedom);
    let damped = |r: DVector<f64>, c: &Configuration| match damping {
        Some(d) => r - d.mu.component_mul(&(system.pack(c, freedom) - &d.previous)),
        None => r,
    };
    let weights: Vec<f64> = rot
        .iter()
        .map(|r| {
            if *r {
                ROTATION_SCALE_MM * ROTATION_SCALE_MM
            } else {
                1.0
            }
        })
        .collect();
    let mut c = start.clone();
    let mut mu = options.mu_start;
    let mut last_step = 0.0;
    let tolerance_met = |r: &DVector<f64>| {
        let (f, m) = residual_sizes(r, &rot);
        f <= options.force_tolerance_n && m <= options.moment_tolerance_n_mm
    };
    // Scaled residual norm for the line search: moments divided by the rotation scale.
    let merit = |r: &DVector<f64>| {
        r.iter()
            .zip(&rot)
            .map(|(v, rot)| if *rot { v / ROTATION_SCALE_MM } else { *v })
            .map(|v| v * v)
            .sum::<f64>()
    };
    // ∂R/∂x without the damping term; reused while full Newton steps cut the residual by 4×
    // or more (a chord step), recomputed otherwise.
    let mut jacobian: Option<DMatrix<f64>> = hint;
    for iteration in 0..options.max_iterations {
        let stale = jacobian.is_some();
        let (j_undamped, r, evaluation) = match jacobian.take() {
            Some(j) => {
                let (r, e) = system.residual_at(&c, freedom);
                (j, r, e)
            }
            None => system.jacobian(&c, freedom),
        };
        let r = damped(r, &c);
        let j = match damping {
            Some(d) => &j_undamped - DMatrix::from_diagonal(&d.mu),
            None => j_undamped.clone(),
        };
        if tolerance_met(&r) {
            let (f, m) = residual_sizes(&r, &rot);
            return Ok(Equilibrium {
                configuration: c,
                evaluation,
                iterations: iteration,
                force_residual_n: f,
                moment_residual_n_mm: m,
                last_step,
                noise_limited: false,
                jacobian: Some(j_undamped),
            });
        }
        let x = system.pack(&c, freedom);
        let current = merit(&r);
        let mut accepted = false;
        let mut merit_after = current;
        for _attempt in 0..8 {
            let a = &j
                - DMatrix::from_diagonal(&DVector::from_iterator(
                    weights.len(),
                    weights.iter().map(|w| mu * w),
                ));
            let Some(delta) = a.lu().solve(&(-&r)) else {
                mu *= 10.0;
                continue;
            };
            // Cap the step.
            let largest = delta
                .iter()
                .zip(&rot)
                .map(|(d, rot)| {
                    if *rot {
                        d.abs() * ROTATION_SCALE_MM
                    } else {
                        d.abs()
                    }
                })
                .fold(0.0, f64::max);
            let cap = (options.max_step_mm / largest.max(1e-300)).min(1.0);
            let delta = delta * cap;
            let mut alpha = 1.0;
            while alpha > 1.0 / 64.0 {
                let trial_x = &x + &delta * alpha;
                let mut trial = c.clone();
                system.unpack(&trial_x, &mut trial, freedom);
                let trial_r = damped(system.residual_at(&trial, freedom).0, &trial);
                // Non-increasing is enough: across a gap (nothing touching yet) the residual is
                // flat and the proximal step is what closes it.
                let m = merit(&trial_r);
                if m < current * (1.0 - 1e-4 * alpha) || (alpha == 1.0 && m <= current) {
                    merit_after = m;
                    c = trial;
                    last_step = (&delta * alpha).norm();
                    accepted = true;
                    break;
                }
                alpha /= 2.0;
            }
            if accepted {
                if alpha == 1.0 && cap == 1.0 {
                    mu = (mu * 0.3).max(1e-6);
                }
                if alpha == 1.0 && merit_after < 0.25 * current {
                    jacobian = Some(j_undamped.clone());
                }
                break;
            }
            if stale {
                break;
            }
            mu *= 10.0;
        }
        if !accepted && stale {
            // The reused Jacobian could not make progress: a fresh one next.
            continue;
        }
        if !accepted {
            let (f, m) = residual_sizes(&r, &rot);
            let floor = options.noise_floor_factor;
            if f <= floor * options.force_tolerance_n && m <= floor * options.moment_tolerance_n_mm
            {
                return Ok(Equilibrium {
                    configuration: c,
                    evaluation,
                    iterations: iteration,
                    force_residual_n: f,
                    moment_residual_n_mm: m,
                    last_step,
                    noise_limited: true,
                    jacobian: Some(j_undamped),
                });
            }
            return Err(NotConverged {
                worst: worst(system, &r, &rot, freedom),
                iterations: iteration,
                force_residual_n: f,
                moment_residual_n_mm: m,
                dominant: system.dominant_elements(&evaluation, 4),
            });
        }
    }
    let (r, evaluation) = system.residual_at(&c, freedom);
    let r = damped(r, &c);
    let (f, m) = residual_sizes(&r, &rot);
    let floor = options.noise_floor_factor;
    if f <= floor * options.force_tolerance_n && m <= floor * options.moment_tolerance_n_mm {
        return Ok(Equilibrium {
            configuration: c,
            evaluation,
            iterations: options.max_iterations,
            force_residual_n: f,
            moment_residual_n_mm: m,
            last_step,
            noise_limited: !tolerance_met(&r),
            jacobian: jacobian.take(),
        });
    }
    Err(NotConverged {
        worst: worst(system, &r, &rot, freedom),
        iterations: options.max_iterations,
        force_residual_n: f,
        moment_residual_n_mm: m,
        dominant: system.dominant_elements(&evaluation, 4),
    })
}
