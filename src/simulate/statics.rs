//! Static equilibrium of the free coordinates, R(x) = 0, by damped Newton
//! (Levenberg–Marquardt) with a backtracking line search.
//!
//! Each iteration solves (J − μ W) δ = −R (by [`bordered::solve`]: the wedges' coordinates
//! couple only to their neighbours and to the tibia and spheres, so the matrix is a band
//! bordered by a few dense rows and columns), J = ∂R/∂x by locality-aware forward differences
//! with every contact's penetrating set frozen ([`System::jacobian_at`]; differentiated in
//! full once when the frozen one makes no progress; kept for the next iteration after a full
//! step that halved the residual norm or better — and handed on to the next flexion angle's
//! solve — recomputed otherwise or when the kept one makes no progress), W = diag(1 N/mm for a translation, (10 mm)² N/mm for a rotation) so
//! that μ (N/mm) means the same for both. μ is the proximal (overdamped) term that carries the
//! solve through near-singular states — a meniscus wedge touching nothing, a slack ligament: it
//! only shapes the step, so a converged solution is a true equilibrium (R ≈ 0, not R = μ W δ).
//! μ starts at `mu_start`, shrinks ×0.3 after an accepted full step and grows ×10 (up to
//! `mu_max`) when the line search fails; the line search halves the step down to 1/32 (in a
//! retriable solve only at the iteration's first μ; at the larger ones it tries the full
//! step). A full step that does not increase the residual is accepted: across a gap,
//! where nothing touches yet, the residual is flat and the proximal step is what closes it —
//! unless it is shorter than `bracket_step_mm`, which is no progress (nor is a larger μ, which
//! only shortens it). Steps are capped at `max_step_mm` (translations) and `max_step_mm / 10 mm`
//! (rotations). Converged when every force residual is below `force_tolerance_n` and every
//! moment residual below `moment_tolerance_n_mm` — or, when no step reduces the residual any
//! more, the iterations run out or a retriable solve stalls (`stall_iterations`), within
//! `noise_floor_factor` of them (marked `noise_limited`).

use nalgebra::{DMatrix, DVector};

use super::bordered;
use super::system::{Configuration, ContactDerivative, Evaluation, System, TibiaFreedom};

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
    /// a surface; two patches joining, which fade into one over 0.1 mm), so its force has a
    /// granularity of a few hundredths of a newton. Default 10.
    pub noise_floor_factor: f64,
    /// A point is also accepted (and marked noise-limited) when the full Newton step from it is
    /// shorter than this (mm; rotations × 10 mm) and every residual entry beyond its tolerance
    /// changes sign across that step: the root is then bracketed within the step — on a steep
    /// change of the contact force (two patches fading into one) there may be no point with a
    /// smaller residual — and the configuration is known to this precision. Default 1e-4.
    pub bracket_step_mm: f64,
    /// Initial proximal term μ (N/mm). Default 0.01.
    pub mu_start: f64,
    /// Largest proximal term μ (N/mm): a line search that fails at it ends the iteration as
    /// failed (the Jacobian is then recomputed, or the solve stops). Default 1000: there a
    /// 1 N residual moves a coordinate by about a micrometre, and on lenhart2015 no solve that
    /// raised μ past it reached the tolerances (they climbed to 1e4–1e5 N/mm, at six
    /// evaluations a rung, and stopped at the iteration limit or the noise floor): with it the
    /// sweep took 1797 evaluations instead of 1936 (with the dense LU of the time), its
    /// kinematics byte-identical.
    pub mu_max: f64,
    /// Largest translation per iteration (mm). Default 0.5.
    pub max_step_mm: f64,
    /// A continuation step that its caller can still retry with a shorter one gives up when
    /// this many accepted iterations have not halved the merit (the squared residual norm,
    /// moments scaled by 10 mm) — accepted as noise-limited if within the noise floor.
    /// Newton from a good predictor cuts it by far more per iteration; a solve that does not
    /// is creeping along a kink of the vertex-based contact (a patch's deepest vertex
    /// changing), and on lenhart2015 such solves crept for 20–40 iterations, then failed and
    /// were retried anyway: giving up after 3 took the sweep from 1850 to 1604 evaluations,
    /// the path within 0.038° and 0.031 mm of before. After 2 (2026-12-25) the sweep took
    /// 1218 evaluations instead of 1368, but through the condyle spheres it stopped at 123.9°
    /// in the smallest step; after 1 the default one stopped at 119.8°. 0 never gives up
    /// early. Default 3.
    pub stall_iterations: usize,
}

impl Default for StaticsOptions {
    fn default() -> Self {
        Self {
            force_tolerance_n: 0.05,
            moment_tolerance_n_mm: 1.0,
            max_iterations: 40,
            noise_floor_factor: 10.0,
            bracket_step_mm: 1e-4,
            mu_start: 0.01,
            mu_max: 1e3,
            max_step_mm: 0.5,
            stall_iterations: 3,
        }
    }
}

/// A converged equilibrium.
#[derive(Debug, Clone)]
pub struct Equilibrium {
    pub configuration: Configuration,
    pub evaluation: Evaluation,
    pub iterations: usize,
    /// Full evaluations of the system (its residual at a point: the starting one and every
    /// line-search trial; the Jacobian's columns, which re-evaluate only the elements a
    /// coordinate moves, are not counted).
    pub evaluations: usize,
    /// Largest force and moment residuals (N, N·mm).
    pub force_residual_n: f64,
    pub moment_residual_n_mm: f64,
    /// Norm of the last Newton step (mm, rad mixed as in W).
    pub last_step: f64,
    /// No step could reduce the residual further, and it was within `noise_floor_factor` ×
    /// the tolerances, or the root was bracketed within `bracket_step_mm`: accepted as
    /// limited by the contact force's granularity.
    pub noise_limited: bool,
    /// ∂R/∂x (without damping) of the last iteration, for a nearby solve to start from.
    pub jacobian: Option<DMatrix<f64>>,
}

/// A solve that did not converge.
#[derive(Debug, Clone)]
pub struct NotConverged {
    pub iterations: usize,
    /// As [`Equilibrium::evaluations`].
    pub evaluations: usize,
    /// The coordinate with the largest residual.
    pub worst: String,
    pub force_residual_n: f64,
    pub moment_residual_n_mm: f64,
    pub dominant: Vec<String>,
    /// How far the full Newton step from where the solve stopped would go (mm; its largest
    /// entry, rotations × 10 mm); `None` where its matrix is singular. Short, an equilibrium
    /// lies that near but the residual does not fall along the step: the contact force changes
    /// steeply there. Long, none lies near.
    pub newton_step_mm: Option<f64>,
}

/// The largest entry of a step in x (mm), rotations counted at `ROTATION_SCALE_MM`.
fn longest(delta: &DVector<f64>, rotational: &[bool]) -> f64 {
    delta
        .iter()
        .zip(rotational)
        .map(|(d, rot)| {
            if *rot {
                d.abs() * ROTATION_SCALE_MM
            } else {
                d.abs()
            }
        })
        .fold(0.0, f64::max)
}

/// The length a rotation (rad) counts as in a step and a moment (N·mm) in the merit: its
/// motion or force 10 mm from the axis.
const ROTATION_SCALE_MM: f64 = 10.0;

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
    solve_with_step(system, start, freedom, options, None, None, false)
}

/// Viscous resistance of some coordinates to moving from where they were one time step ago:
/// the residual gains −μ_i (x_i − x_i^prev) (an implicit-Euler step of a massless damped body).
#[derive(Debug, Clone)]
pub struct Damping {
    pub previous: DVector<f64>,
    /// μ_i (N/mm, or N·mm/rad), 0 for undamped coordinates.
    pub mu: DVector<f64>,
}

/// One implicit BDF step of the equations of motion, as a root-finding problem in the
/// configuration x at the new time (see `simulate::dynamics`): the rates are the BDF
/// derivative ẋ = a x + ẋ₀, the tibia's accelerations v̇ = a ẋ_tibia + v̇₀.
#[derive(Debug, Clone)]
pub struct BdfStep {
    /// a = α₀ / h (1/s).
    pub rate_per_coordinate: f64,
    /// ẋ₀ (per packed coordinate, mm/s or rad/s).
    pub rate_offset: DVector<f64>,
    /// v̇₀ of the tibia's five coordinates (mm/s², rad/s²).
    pub acceleration_offset: DVector<f64>,
    /// The tibia's generalised mass matrix (N·s²/mm, N·mm·s², mixed as its coordinates).
    pub mass: DMatrix<f64>,
    /// The femur's flexion rate (rad/s).
    pub flexion_rate_rad_per_s: f64,
    /// Viscous drag c_i of each coordinate on its own rate (N·s/mm, N·mm·s/rad).
    pub drag: DVector<f64>,
}

/// What turns the equilibrium R(x) = 0 into one step of a continuation in flexion.
#[derive(Debug, Clone, Copy)]
pub enum Step<'a> {
    /// R(x) − μ ⊙ (x − x_prev): an implicit-Euler step of massless damped coordinates.
    Damping(&'a Damping),
    /// R(x, ẋ) − c ⊙ ẋ − M v̇ (tibia rows), ẋ and v̇ from the BDF formula.
    Bdf(&'a BdfStep),
}

impl Step<'_> {
    /// The step's rates at x (`None` for the quasi-static step).
    fn rates(
        &self,
        system: &System,
        x: &DVector<f64>,
        freedom: TibiaFreedom,
    ) -> Option<Configuration> {
        match self {
            Step::Damping(_) => None,
            Step::Bdf(b) => {
                let v = x * b.rate_per_coordinate + &b.rate_offset;
                let mut rates = system.reference(b.flexion_rate_rad_per_s);
                system.unpack(&v, &mut rates, freedom);
                Some(rates)
            }
        }
    }

    /// The step's residual from the system's residual `r` at x.
    fn residual(&self, r: DVector<f64>, x: &DVector<f64>) -> DVector<f64> {
        match self {
            Step::Damping(d) => r - d.mu.component_mul(&(x - &d.previous)),
            Step::Bdf(b) => {
                let v = x * b.rate_per_coordinate + &b.rate_offset;
                let mut r = r - b.drag.component_mul(&v);
                let n = b.acceleration_offset.len();
                let a = v.rows(0, n) * b.rate_per_coordinate + &b.acceleration_offset;
                let inertia = &b.mass * a;
                let mut head = r.rows_mut(0, n);
                head -= inertia;
                r
            }
        }
    }

    /// The step's Jacobian from the system's `j` (taken with the step's rate derivative).
    fn jacobian(&self, j: &DMatrix<f64>) -> DMatrix<f64> {
        match self {
            Step::Damping(d) => j - DMatrix::from_diagonal(&d.mu),
            Step::Bdf(b) => {
                let a = b.rate_per_coordinate;
                let mut j = j - DMatrix::from_diagonal(&(&b.drag * a));
                let n = b.acceleration_offset.len();
                let mut block = j.view_mut((0, 0), (n, n));
                block -= &b.mass * (a * a);
                j
            }
        }
    }

    fn rate_per_coordinate(&self) -> f64 {
        match self {
            Step::Damping(_) => 0.0,
            Step::Bdf(b) => b.rate_per_coordinate,
        }
    }
}

/// [`solve`] with a continuation `step`'s terms when given, starting from the Jacobian `hint`
/// (a nearby solve's) when given: it is kept only while it works. `retriable`: the caller
/// answers a failure with a shorter step, so a stalled solve gives up early
/// ([`StaticsOptions::stall_iterations`]).
pub fn solve_with_step(
    system: &System,
    start: &Configuration,
    freedom: TibiaFreedom,
    options: &StaticsOptions,
    step: Option<Step>,
    hint: Option<DMatrix<f64>>,
    retriable: bool,
) -> Result<Equilibrium, NotConverged> {
    let rot = rotational(system, freedom);
    let interior = system.wedge_coordinates(freedom);
    let with_step = |r: DVector<f64>, c: &Configuration| match step {
        Some(s) => s.residual(r, &system.pack(c, freedom)),
        None => r,
    };
    let evaluations = std::cell::Cell::new(0usize);
    let linearise = |c: &Configuration| {
        evaluations.set(evaluations.get() + 1);
        let rates = step.and_then(|s| s.rates(system, &system.pack(c, freedom), freedom));
        system.linearise(c, freedom, rates.as_ref())
    };
    let rate_per_coordinate = step.map_or(0.0, |s| s.rate_per_coordinate());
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
    let within_floor = |r: &DVector<f64>| {
        let (f, m) = residual_sizes(r, &rot);
        let floor = options.noise_floor_factor;
        f <= floor * options.force_tolerance_n && m <= floor * options.moment_tolerance_n_mm
    };
    let finish = |configuration: Configuration,
                  evaluation: Evaluation,
                  iterations: usize,
                  r: &DVector<f64>,
                  last_step: f64,
                  noise_limited: bool,
                  jacobian: Option<DMatrix<f64>>| {
        let (force_residual_n, moment_residual_n_mm) = residual_sizes(r, &rot);
        Equilibrium {
            configuration,
            evaluation,
            iterations,
            evaluations: evaluations.get(),
            force_residual_n,
            moment_residual_n_mm,
            last_step,
            noise_limited,
            jacobian,
        }
    };
    let not_converged = |r: &DVector<f64>,
                         evaluation: &Evaluation,
                         iterations: usize,
                         jacobian: Option<&DMatrix<f64>>| {
        let (force_residual_n, moment_residual_n_mm) = residual_sizes(r, &rot);
        let newton_step_mm = jacobian.and_then(|j| {
            let j = match step {
                Some(s) => s.jacobian(j),
                None => j.clone(),
            };
            bordered::solve(&j, &(-r), &interior).map(|delta| longest(&delta, &rot))
        });
        NotConverged {
            newton_step_mm,
            worst: worst(system, r, &rot, freedom),
            iterations,
            evaluations: evaluations.get(),
            force_residual_n,
            moment_residual_n_mm,
            dominant: system.dominant_elements(evaluation, 4),
        }
    };
    // Where the solve ends without meeting the tolerances: accepted as noise-limited within
    // the noise floor, not converged beyond it.
    let stop = |configuration: Configuration,
                evaluation: Evaluation,
                iterations: usize,
                r: &DVector<f64>,
                last_step: f64,
                jacobian: Option<DMatrix<f64>>| {
        if within_floor(r) {
            let noise_limited = !tolerance_met(r);
            Ok(finish(
                configuration,
                evaluation,
                iterations,
                r,
                last_step,
                noise_limited,
                jacobian,
            ))
        } else {
            Err(not_converged(r, &evaluation, iterations, jacobian.as_ref()))
        }
    };
    // Whether every residual entry beyond its tolerance changes sign from `r` to `after`.
    let bracketed = |r: &DVector<f64>, after: &DVector<f64>| {
        (0..r.len()).all(|k| {
            let tolerance = if rot[k] {
                options.moment_tolerance_n_mm
            } else {
                options.force_tolerance_n
            };
            r[k].abs() <= tolerance || r[k] * after[k] < 0.0
        })
    };
    // ∂R/∂x without the damping term; reused while full Newton steps cut the merit by 4× or
    // more, the residual norm by 2× (a chord step), recomputed otherwise.
    let mut jacobian: Option<DMatrix<f64>> = hint;
    // The residual, evaluation and linearisation at `c`, kept from the line search's
    // accepted trial.
    let mut at_c = None;
    // Set after a fresh frozen-contact Jacobian failed to make progress: the next one
    // differentiates the contacts in full.
    let mut derivative = ContactDerivative::Frozen;
    // The merit at the start and after every accepted step.
    let mut merits: Vec<f64> = vec![];
    let mut moved = true;
    for iteration in 0..options.max_iterations {
        let stale = jacobian.is_some();
        let (r, evaluation, linearisation) = at_c.take().unwrap_or_else(|| linearise(&c));
        let used = derivative;
        let j_undamped = match jacobian.take() {
            Some(j) => j,
            None => {
                let j = system.jacobian_at(
                    &linearisation,
                    &r,
                    freedom,
                    derivative,
                    rate_per_coordinate,
                );
                derivative = ContactDerivative::Frozen;
                j
            }
        };
        let r_undamped = r.clone();
        let r = with_step(r, &c);
        let j = match step {
            Some(s) => s.jacobian(&j_undamped),
            None => j_undamped.clone(),
        };
        if tolerance_met(&r) {
            return Ok(finish(
                c,
                evaluation,
                iteration,
                &r,
                last_step,
                false,
                Some(j_undamped),
            ));
        }
        let x = system.pack(&c, freedom);
        let current = merit(&r);
        if moved {
            moved = false;
            merits.push(current);
            let window = options.stall_iterations;
            if retriable
                && window > 0
                && merits.len() > window
                && current > 0.5 * merits[merits.len() - 1 - window]
            {
                return stop(c, evaluation, iteration, &r, last_step, Some(j_undamped));
            }
        }
        let mut accepted = false;
        let mut merit_after = current;
        for attempt in 0..8 {
            let a = &j
                - DMatrix::from_diagonal(&DVector::from_iterator(
                    weights.len(),
                    weights.iter().map(|w| mu * w),
                ));
            let Some(delta) = bordered::solve(&a, &(-&r), &interior) else {
                if mu >= options.mu_max {
                    break;
                }
                mu = (mu * 10.0).min(options.mu_max);
                continue;
            };
            // Cap the step.
            let largest = longest(&delta, &rot);
            let cap = (options.max_step_mm / largest.max(1e-300)).min(1.0);
            let delta = delta * cap;
            // A step this short that does not reduce the residual is no progress, and a larger
            // μ would only shorten it: μ had grown past 1e15 N/mm on lenhart2015, with 30
            // "accepted" steps of 1e-15 mm before the iteration limit.
            let negligible = largest * cap <= options.bracket_step_mm;
            // Halving down to 1/32 at every μ: a rule that gave up after one halving (9 % fewer
            // evaluations on lenhart2015) left the extension settle stalled at the iteration
            // limit, its medial meniscus 0.7 mm from the converged state; halving only at an
            // iteration's first μ (1936 → 1526 evaluations) stalled it at the noise floor, and
            // in flexion steps only, it moved the 120° snap by 0.08 mm between 0.5° and 0.25°
            // increments. A retriable solve, which gives up once it stalls, halves only at the
            // first μ and tries the full step alone at the larger ones (a rung of μ then costs
            // one evaluation, not six): on lenhart2015 1420 evaluations instead of 1604 with
            // the stall rule alone, the path within 0.004° of it, and halving the increment
            // moves it by 0.029° and 0.017 mm (0.038° and 0.014 mm with the meshes in the
            // single precision of their STL files).
            let shortest = if retriable && attempt > 0 {
                1.0
            } else {
                1.0 / 32.0
            };
            let mut alpha = 1.0;
            while alpha >= shortest {
                let trial_x = &x + &delta * alpha;
                let mut trial = c.clone();
                system.unpack(&trial_x, &mut trial, freedom);
                let (trial_undamped, trial_evaluation, trial_linearisation) = linearise(&trial);
                let trial_r = with_step(trial_undamped.clone(), &trial);
                if alpha == 1.0
                    && largest * cap <= options.bracket_step_mm
                    && bracketed(&r, &trial_r)
                {
                    return Ok(finish(
                        c,
                        evaluation,
                        iteration,
                        &r,
                        last_step,
                        true,
                        Some(j_undamped),
                    ));
                }
                // Non-increasing is enough: across a gap (nothing touching yet) the residual is
                // flat and the proximal step is what closes it.
                let m = merit(&trial_r);
                if m < current * (1.0 - 1e-4 * alpha)
                    || (alpha == 1.0 && m <= current && !negligible)
                {
                    merit_after = m;
                    c = trial;
                    at_c = Some((trial_undamped, trial_evaluation, trial_linearisation));
                    last_step = (&delta * alpha).norm();
                    accepted = true;
                    moved = true;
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
            if stale || negligible || mu >= options.mu_max {
                break;
            }
            mu = (mu * 10.0).min(options.mu_max);
        }
        if !accepted && stale {
            // The reused Jacobian could not make progress: a fresh one next, from the
            // evaluation already made at this point.
            at_c = Some((r_undamped, evaluation, linearisation));
            continue;
        }
        if !accepted && used == ContactDerivative::Frozen {
            derivative = ContactDerivative::Full;
            at_c = Some((r_undamped, evaluation, linearisation));
            continue;
        }
        if !accepted {
            return stop(c, evaluation, iteration, &r, last_step, Some(j_undamped));
        }
    }
    let (r, evaluation) = match at_c {
        Some((r, evaluation, _)) => (r, evaluation),
        None => {
            let (r, evaluation, _) = linearise(&c);
            (r, evaluation)
        }
    };
    let r = with_step(r, &c);
    stop(
        c,
        evaluation,
        options.max_iterations,
        &r,
        last_step,
        jacobian.take(),
    )
}
