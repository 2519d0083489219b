//! Passive flexion (SPEC section 7), quasi-static: the femur turned about the flexion axis from
//! full extension to `flexion_max_deg`, and at every `output_step_deg` the equilibrium of the
//! tibia (5 DOF), the wedges and the spheres solved from the previous angle's solution, linearly
//! extrapolated, in equal increments of at most `increment_deg` between output angles. A step
//! that does not converge is retried as two half steps, down to
//! `output_step_deg / 2^max_halvings`; if it still fails the sweep stops with the angle, the
//! residual and the largest forces. Above that smallest step a solve that stalls gives up early
//! (`StaticsOptions::stall_iterations`): the shorter step is the cheaper way on; at it the
//! solve has every iteration. Rows are only written for converged angles.
//!
//! The wedges are massless bodies whose motion the IMPACT contacts damp. With
//! `wedge_damping` = c (N·s/mm) each step solves the wedges' equilibrium with that damping
//! over the step's duration Δt = Δθ / rate: an implicit-Euler step of a massless damped body,
//! R(x) − (c/Δt)(x − x_prev) = 0 for their coordinates (rotations with c·(10 mm)²). It is the
//! overdamped continuation that carries the menisci through states where a wedge is barely
//! held; the tibia's equilibrium stays undamped.

use super::statics::{self, StaticsOptions};
use super::system::{Configuration, Evaluation, System, TibiaFreedom};
use crate::frames::grood_suntay::{coordinates, JointCoordinates};
use crate::frames::helical_axis::finite_helical_axis;
use nalgebra::Point3;
use serde::Serialize;

/// One output angle.
#[derive(Debug, Clone)]
pub struct FlexionRow {
    /// The femur's prescribed rotation (deg).
    pub flexion_deg: f64,
    pub coordinates: JointCoordinates,
    pub evaluation: Evaluation,
    pub configuration: Configuration,
    /// Newton iterations spent reaching this angle from the previous one, failed attempts at a
    /// larger increment included.
    pub iterations: usize,
    /// Full evaluations of the system spent the same way ([`statics::Equilibrium::evaluations`]).
    pub evaluations: usize,
    pub force_residual_n: f64,
    pub moment_residual_n_mm: f64,
    /// The smallest increment used on the way here (deg; dynamic method: the flexion over the
    /// smallest time step); `None` at extension, which is settled, not reached by a step.
    pub increment_deg: Option<f64>,
    pub last_step: f64,
    /// Accepted at the contact force's noise floor (see [`statics::StaticsOptions`]).
    pub noise_limited: bool,
    /// The steps on the way here that did not converge and were retried at half the increment
    /// (dynamic method: half the time step), in order: where, at what increment, and what
    /// the residual was made of.
    pub retried: Vec<FlexionError>,
}

/// A step that did not converge: the error that stops a sweep or, in
/// [`FlexionRow::retried`], one retried at half the increment. Its message is the stop's (it
/// says "in the smallest step"); a retried one is written by the tables in words of its own.
#[derive(Debug, Clone, thiserror::Error)]
#[error("passive flexion did not converge at {angle_deg:.3}° (residual {force_residual_n:.3} N, {moment_residual_n_mm:.3} N·mm, largest at {worst}, {}); largest forces: {}{}", step(*increment_deg), dominant.join(", "), newton_step(*newton_step_mm))]
pub struct FlexionError {
    pub angle_deg: f64,
    pub worst: String,
    pub force_residual_n: f64,
    pub moment_residual_n_mm: f64,
    /// The increment of the step that failed (deg; dynamic method: the flexion over its time
    /// step); `None` for the settle at extension, which flexes nothing.
    pub increment_deg: Option<f64>,
    pub dominant: Vec<String>,
    /// See [`statics::NotConverged::newton_step_mm`].
    pub newton_step_mm: Option<f64>,
}

/// A stop whose full Newton step is shorter than this (mm) is read as a steep change of the
/// contact force near an equilibrium, not as a snap-through. On lenhart2015 through the condyle
/// spheres with the wedges' damping at 3 N·s/mm the sweep stops at 119.9° with a step of
/// 0.013 mm (the step of the equation the increment solves, its wedges' damping included).
/// Before the contact force was continuous, stops had steps of 0.0003–0.0013 mm; the one
/// probed (0.0003 mm) sat on a jump of the force (`mechanics::merge_tree`). The bound lies well below the 0.5 mm a step is capped at.
pub const SHORT_STEP_MM: f64 = 0.05;

/// Whether the full Newton step of a stop (`newton_step_mm`) is short: an equilibrium near.
pub fn is_short(newton_step_mm: Option<f64>) -> bool {
    newton_step_mm.is_some_and(|d| d < SHORT_STEP_MM)
}

/// The step a stop was made in, for its message: a stop comes only at the smallest step.
fn step(increment_deg: Option<f64>) -> String {
    match increment_deg {
        Some(d) => format!("in the smallest step, {d:.4}°"),
        None => "settling the tibia in its five degrees of freedom at extension".into(),
    }
}

/// The Newton step of a stop, for its message: how far the equilibrium is, and what a short
/// step means.
fn newton_step(newton_step_mm: Option<f64>) -> String {
    match newton_step_mm {
        Some(d) if is_short(newton_step_mm) => format!(
            "; the full Newton step from there is {d:.4} mm (rotations at 10 mm): an \
             equilibrium lies that near, but the residual does not fall along the step — the \
             contact force changes steeply there"
        ),
        Some(d) => format!("; the full Newton step from there is {d:.3} mm (rotations at 10 mm)"),
        None => String::new(),
    }
}

impl FlexionRow {
    /// The row of equilibrium `eq` reached at `flexion_deg`.
    pub fn new(
        system: &System,
        eq: statics::Equilibrium,
        flexion_deg: f64,
        iterations: usize,
        evaluations: usize,
        increment_deg: Option<f64>,
        retried: Vec<FlexionError>,
    ) -> Self {
        FlexionRow {
            flexion_deg,
            coordinates: joint_coordinates(system, &eq.configuration),
            iterations,
            evaluations,
            force_residual_n: eq.force_residual_n,
            moment_residual_n_mm: eq.moment_residual_n_mm,
            increment_deg,
            last_step: eq.last_step,
            noise_limited: eq.noise_limited,
            evaluation: eq.evaluation,
            configuration: eq.configuration,
            retried,
        }
    }
}

impl FlexionError {
    /// The step to `angle_deg` in `increment_deg` (`None`: the settle at extension) failed
    /// because of `e`.
    pub fn new(angle_deg: f64, increment_deg: Option<f64>, e: statics::NotConverged) -> Self {
        FlexionError {
            angle_deg,
            worst: e.worst,
            force_residual_n: e.force_residual_n,
            moment_residual_n_mm: e.moment_residual_n_mm,
            increment_deg,
            dominant: e.dominant,
            newton_step_mm: e.newton_step_mm,
        }
    }
}

/// The Grood–Suntay coordinates of configuration `c`.
pub fn joint_coordinates(system: &System, c: &Configuration) -> JointCoordinates {
    let femcs_from_tibcs = system.model.joints.femcs_from_tibcs();
    let world_from_femcs = system.femur_pose(c.flexion_rad);
    let world_from_tibcs = System::tibia_pose(&c.tibia) * femcs_from_tibcs;
    coordinates(&world_from_femcs, &world_from_tibcs, system.model.side)
}

/// The line the femur turned about on the tibia between two rows: the finite helical axis
/// ([`finite_helical_axis`]) of its displacement relative to the tibia, in FemCS (the femur's
/// frame) at `from`, its direction taken along the model's flexion axis (FemCS ±Y), so that a
/// flexing turn is positive. With no other motion it is that axis itself, the one the femur is
/// driven about; the tibia's free turns tilt it, and its tilt is how far the line the knee
/// flexes about lies from the frame's flexion axis, against which the Grood–Suntay rotations
/// are read.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlexionAxis {
    /// Femur rotations the interval runs between (deg).
    pub from_deg: f64,
    pub to_deg: f64,
    /// The turn about the axis (deg; positive flexes).
    pub turn_deg: f64,
    /// Its angle from the flexion axis (deg).
    pub tilt_deg: f64,
    /// Its unit direction in FemCS.
    pub x: f64,
    pub y: f64,
    pub z: f64,
    /// Where it passes: its point nearest the FemCS origin, the TEA midpoint (mm, FemCS X
    /// and Z), and the femur's slide along it (mm).
    pub point_x_mm: f64,
    pub point_z_mm: f64,
    pub slide_mm: f64,
}

/// [`FlexionAxis`] from row `from` to row `to`; `None` when the femur did not turn on the tibia.
pub fn flexion_axis(system: &System, from: &FlexionRow, to: &FlexionRow) -> Option<FlexionAxis> {
    let tibia_from_femur = |r: &FlexionRow| {
        System::tibia_pose(&r.configuration.tibia).inverse()
            * system.femur_pose(r.configuration.flexion_rad)
    };
    let displacement = tibia_from_femur(from).inverse() * tibia_from_femur(to);
    let axis = finite_helical_axis(&displacement)?;
    let flexion_axis = nalgebra::Vector3::from(system.model.joints.flexion_axis);
    let (n, turn, slide) = axis.oriented_along(&flexion_axis);
    Some(FlexionAxis {
        from_deg: from.flexion_deg,
        to_deg: to.flexion_deg,
        turn_deg: turn.to_degrees(),
        tilt_deg: n.angle(&flexion_axis).to_degrees(),
        x: n.x,
        y: n.y,
        z: n.z,
        point_x_mm: axis.point_mm.x,
        point_z_mm: axis.point_mm.z,
        slide_mm: slide,
    })
}

/// How a sweep runs: the run's `[simulate]` options and the equilibrium solver's.
pub struct Sweep<'a> {
    /// The end (deg): a whole number of output steps, as
    /// [`SimulateOptions::validate`](super::options::SimulateOptions::validate) requires of
    /// `[simulate]` (the sweep writes a row every step and ends at the last one).
    pub flexion_max_deg: f64,
    pub output_step_deg: f64,
    /// Largest solution increment (deg; quasi-static only): each output interval is walked in
    /// equal increments no larger than this.
    pub increment_deg: f64,
    pub max_halvings: u32,
    pub rate_deg_per_s: f64,
    /// c (N·s/mm) of the wedges' damping; `None` for none.
    pub wedge_damping: Option<f64>,
    pub statics: &'a StaticsOptions,
}

/// Sweep from `start` (the calibrated extension state, flexion 0).
pub fn sweep(
    system: &System,
    start: &Configuration,
    sweep: &Sweep,
    progress: &dyn Fn(f64),
) -> Result<Vec<FlexionRow>, FlexionError> {
    let Sweep {
        flexion_max_deg,
        output_step_deg,
        increment_deg,
        max_halvings,
        rate_deg_per_s,
        wedge_damping,
        statics: statics_options,
    } = *sweep;
    let freedom = TibiaFreedom::Five;
    let first = statics::solve(system, start, freedom, statics_options)
        .map_err(|e| FlexionError::new(0.0, None, e))?;
    let mut rows = vec![FlexionRow::new(
        system,
        first.clone(),
        0.0,
        first.iterations,
        first.evaluations,
        None,
        vec![],
    )];
    let mut previous: Option<Configuration> = None;
    let mut current = first.configuration;
    // The last solve's Jacobian: the next angle's first iterations reuse it while it works.
    let mut hint: Option<nalgebra::DMatrix<f64>> = None;
    let steps = (flexion_max_deg / output_step_deg).round() as usize;
    for k in 1..=steps {
        let target = (k as f64 * output_step_deg).min(flexion_max_deg);
        // Walk to `target` from the current angle, halving on failure.
        let mut angle = target - output_step_deg;
        let mut increment =
            output_step_deg / (output_step_deg / increment_deg - 1e-9).ceil().max(1.0);
        let mut smallest = increment;
        let (mut iterations, mut evaluations) = (0, 0);
        let mut retried = vec![];
        let mut last = None;
        while angle < target - 1e-9 {
            let next = (angle + increment).min(target);
            let mut guess = current.clone();
            if let Some(p) = &previous {
                // Linear extrapolation from the last two solutions, per degree.
                let span = current.flexion_rad - p.flexion_rad;
                if span.abs() > 1e-12 {
                    let s = (next.to_radians() - current.flexion_rad) / span;
                    for i in 0..5 {
                        guess.tibia[i] += s * (current.tibia[i] - p.tibia[i]);
                    }
                    guess.bodies += (&current.bodies - &p.bodies) * s;
                }
            }
            guess.flexion_rad = next.to_radians();
            let damping = wedge_damping.map(|c| {
                let dt = (next - angle) / rate_deg_per_s;
                statics::Damping {
                    previous: system.pack(&current, freedom),
                    mu: system.wedge_damping(c / dt, freedom),
                }
            });
            let at_smallest =
                increment <= output_step_deg / f64::from(1u32 << max_halvings) * (1.0 + 1e-9);
            match statics::solve_with_step(
                system,
                &guess,
                freedom,
                statics_options,
                damping.as_ref().map(statics::Step::Damping),
                hint.take(),
                !at_smallest,
            ) {
                Ok(mut eq) => {
                    hint = eq.jacobian.take();
                    iterations += eq.iterations;
                    evaluations += eq.evaluations;
                    previous = Some(current.clone());
                    current = eq.configuration.clone();
                    angle = next;
                    last = Some(eq);
                }
                Err(e) => {
                    iterations += e.iterations;
                    evaluations += e.evaluations;
                    if at_smallest {
                        return Err(FlexionError::new(next, Some(increment), e));
                    }
                    retried.push(FlexionError::new(next, Some(increment), e));
                    increment /= 2.0;
                    smallest = smallest.min(increment);
                }
            }
        }
        let eq = last.expect("at least one step to each output angle");
        rows.push(FlexionRow::new(
            system,
            eq,
            target,
            iterations,
            evaluations,
            Some(smallest),
            retried,
        ));
        progress(target);
    }
    Ok(rows)
}

/// A structure's resultant at `evaluation`: |Σ over its fibres of the force on the second end|.
pub fn structure_forces(system: &System, evaluation: &Evaluation) -> Vec<(String, f64)> {
    let mut names: Vec<String> = vec![];
    for f in &system.model.fibres {
        if !names.contains(&f.structure) {
            names.push(f.structure.clone());
        }
    }
    names
        .into_iter()
        .map(|s| {
            let total = system
                .model
                .fibres
                .iter()
                .zip(&evaluation.fibre_force)
                .filter(|(f, _)| f.structure == s)
                .fold(nalgebra::Vector3::zeros(), |a, (_, v)| a + v);
            (s, total.norm())
        })
        .collect()
}

/// The centres of pressure of the medial and of the lateral tibiofemoral contacts at `row`
/// (their pairs' centres weighted by force), world frame (mm); `None` for a plateau carrying
/// no force.
pub fn tibiofemoral_centres(system: &System, row: &FlexionRow) -> [Option<Point3<f64>>; 2] {
    use crate::model::ContactKind;
    ["medial", "lateral"].map(|side| {
        let (mut weight, mut sum) = (0.0, nalgebra::Vector3::zeros());
        for (i, c) in system.model.contacts.iter().enumerate() {
            if c.kind != ContactKind::Tibiofemoral || c.side.as_deref() != Some(side) {
                continue;
            }
            if let Some(p) = row.evaluation.contact_point_mm[i] {
                let f = row.evaluation.contact_force_n[i];
                weight += f;
                sum += p.coords * f;
            }
        }
        (weight > 0.0).then(|| Point3::from(sum / weight))
    })
}

/// Where the femur bears on each tibial plateau at `row` ([`tibiofemoral_centres`]) in TibCS
/// as (anterior, lateral) mm — anterior positive on either side, lateral along TibCS Y. A
/// contact point moving posteriorly with flexion is the femur rolling back on that plateau;
/// the lateral one rolling back farther than the medial is what turns the tibia internally.
/// `None` for a plateau carrying no force.
pub fn tibiofemoral_contact_points(system: &System, row: &FlexionRow) -> [Option<[f64; 2]>; 2] {
    on_the_plateaus(system, row, tibiofemoral_centres(system, row))
}

/// A world point (mm) at `row` in TibCS as (anterior, lateral, proximal) mm: anterior
/// positive on either side, lateral along TibCS Y, proximal against TibCS X (which points
/// distally).
pub fn on_the_tibia(system: &System, row: &FlexionRow, world: Point3<f64>) -> [f64; 3] {
    let tibcs_from_world = (System::tibia_pose(&row.configuration.tibia)
        * system.model.joints.femcs_from_tibcs())
    .inverse();
    let anterior_sign = crate::frames::grood_suntay::side_sign(system.model.side);
    let p = tibcs_from_world * world;
    [anterior_sign * p.z, p.y, -p.x]
}

/// World points (mm) at `row` in TibCS as (anterior, lateral) mm ([`on_the_tibia`]).
fn on_the_plateaus(
    system: &System,
    row: &FlexionRow,
    points: [Option<Point3<f64>>; 2],
) -> [Option<[f64; 2]>; 2] {
    points.map(|point| {
        point.map(|world| {
            let [anterior, lateral, _] = on_the_tibia(system, row, world);
            [anterior, lateral]
        })
    })
}

/// Where each meniscus sits on the tibia at `row`: the centre of mass of its wedges in TibCS
/// as (anterior, lateral) mm, as [`tibiofemoral_contact_points`] gives the centres of
/// pressure — medial meniscus first; `None` for a model without that meniscus. Both menisci
/// of a natural knee move posteriorly as it flexes, carried back by the condyles rolling
/// back (Chen et al. 2014, kinematic MRI over 0–40°).
pub fn meniscus_centres(system: &System, row: &FlexionRow) -> [Option<[f64; 2]>; 2] {
    use crate::model::BodyKind;
    let poses = system.poses(&row.configuration);
    let centres = ["medial_meniscus", "lateral_meniscus"].map(|name| {
        let (mut mass, mut sum) = (0.0, nalgebra::Vector3::zeros());
        for (body, pose) in system.model.bodies.iter().zip(&poses) {
            if matches!(&body.kind, BodyKind::MeniscusWedge { meniscus, .. } if meniscus == name) {
                let centre = pose * Point3::from(body.centre_of_mass_mm);
                mass += body.mass_kg;
                sum += centre.coords * body.mass_kg;
            }
        }
        (mass > 0.0).then(|| Point3::from(sum / mass))
    });
    on_the_plateaus(system, row, centres)
}

/// Contact force totals by group: medial and lateral tibiofemoral, each meniscus (its wedges'
/// pairs with the femoral cartilage), the bone guard.
pub fn contact_groups(system: &System, evaluation: &Evaluation) -> Vec<(&'static str, f64)> {
    use crate::model::ContactKind as K;
    let sum = |kind: K, side: Option<&str>| {
        system
            .model
            .contacts
            .iter()
            .zip(&evaluation.contact_force_n)
            .filter(|(c, _)| c.kind == kind && (side.is_none() || c.side.as_deref() == side))
            .map(|(_, f)| f)
            .sum::<f64>()
    };
    vec![
        ("medial_tf_N", sum(K::Tibiofemoral, Some("medial"))),
        ("lateral_tf_N", sum(K::Tibiofemoral, Some("lateral"))),
        (
            "medial_meniscus_femoral_N",
            sum(K::MeniscusFemoralCartilage, Some("medial")),
        ),
        (
            "lateral_meniscus_femoral_N",
            sum(K::MeniscusFemoralCartilage, Some("lateral")),
        ),
        (
            "medial_meniscus_tibial_N",
            sum(K::MeniscusTibialCartilage, Some("medial")),
        ),
        (
            "lateral_meniscus_tibial_N",
            sum(K::MeniscusTibialCartilage, Some("lateral")),
        ),
        ("meniscus_femur_N", sum(K::MeniscusFemur, None)),
        ("bone_guard_N", sum(K::BoneGuard, None)),
    ]
}

#[cfg(test)]
mod tests {
    use super::FlexionError;

    #[test]
    fn a_stop_says_how_far_its_newton_step_would_go_and_what_a_short_one_means() {
        let stop = |newton_step_mm| {
            FlexionError {
                angle_deg: 116.547,
                worst: "tibia rotation about Z (-16.178)".into(),
                force_residual_n: 0.543,
                moment_residual_n_mm: 16.178,
                increment_deg: Some(0.015625),
                dominant: vec!["medial_tibiofemoral 214.1 N".into()],
                newton_step_mm,
            }
            .to_string()
        };
        let short = stop(Some(0.0126));
        assert!(
            short.ends_with(
                "largest forces: medial_tibiofemoral 214.1 N; the full Newton step from there \
                 is 0.0126 mm (rotations at 10 mm): an equilibrium lies that near, but the \
                 residual does not fall along the step — the contact force changes steeply \
                 there"
            ),
            "{short}"
        );
        let far = stop(Some(0.8));
        assert!(
            far.ends_with("the full Newton step from there is 0.800 mm (rotations at 10 mm)"),
            "{far}"
        );
        assert!(stop(None).ends_with("largest forces: medial_tibiofemoral 214.1 N"));
        assert!(
            short.contains(
                "largest at tibia rotation about Z (-16.178), in the smallest step, 0.0156°)"
            ),
            "{short}"
        );
        let not_converged = super::statics::NotConverged {
            iterations: 40,
            evaluations: 120,
            worst: "tibia x (0.7)".into(),
            force_residual_n: 0.7,
            moment_residual_n_mm: 3.0,
            dominant: vec!["PCL_4 61.4 N".into()],
            newton_step_mm: None,
        };
        let settle = FlexionError::new(0.0, None, not_converged).to_string();
        assert_eq!(
            settle,
            "passive flexion did not converge at 0.000° (residual 0.700 N, 3.000 N·mm, largest at \
             tibia x (0.7), settling the tibia in its five degrees of freedom at extension); \
             largest forces: PCL_4 61.4 N"
        );
    }
}
