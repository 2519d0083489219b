//! The CSV tables of a simulated passive flexion, one row per output angle (their columns are
//! listed in [`crate::pipeline::simulate`]). Pure: the pipeline writes them.

use std::fmt::Write as _;

use crate::frames::grood_suntay::TABLE_HEADER;
use crate::simulate::flexion::{self, FlexionRow};
use crate::simulate::system::System;

pub fn slack_lengths(system: &System, extension: &[f64], slack: &[f64]) -> String {
    let mut s = String::from("fiber,structure,l_e_mm,l0_mm,percent_of_le\n");
    for (i, f) in system.model.fibres.iter().enumerate() {
        let _ = writeln!(
            s,
            "{},{},{:.6},{:.6},{:.4}",
            f.name,
            f.structure,
            extension[i],
            slack[i],
            100.0 * slack[i] / extension[i]
        );
    }
    s
}

/// `poses.csv`: per output angle the time (s, flexing at `rate_deg_per_s`) and every body's
/// pose, world ← body as a 4×4 row by row (mm; both frames FemCS at extension, in which the
/// meshes of `model/` are given) — the table `kneeprep kinematics` reads, and with those
/// meshes enough to animate the run.
pub fn poses(system: &System, rows: &[FlexionRow], rate_deg_per_s: f64) -> String {
    let mut s = String::from("time");
    for body in &system.model.bodies {
        for (i, j) in (1..=4).flat_map(|i| (1..=4).map(move |j| (i, j))) {
            let _ = write!(s, ",{}_T{i}{j}", body.name);
        }
    }
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{:.6}", r.flexion_deg / rate_deg_per_s);
        for pose in system.poses(&r.configuration) {
            let m = pose.to_homogeneous();
            for i in 0..4 {
                for j in 0..4 {
                    let _ = write!(s, ",{:.9}", m[(i, j)]);
                }
            }
        }
        s.push('\n');
    }
    s
}

pub fn kinematics(rows: &[FlexionRow]) -> String {
    let mut s = format!("{TABLE_HEADER},femur_rotation_deg\n");
    for r in rows {
        let _ = writeln!(s, "{},{}", r.coordinates.table_row(6), r.flexion_deg);
    }
    s
}

pub fn ligament_forces(system: &System, rows: &[FlexionRow]) -> String {
    let names: Vec<String> = flexion::structure_forces(system, &rows[0].evaluation)
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    // The sMCL's column is its proximal part's, or the distal one's with the proximal resected.
    let smcl = ["sMCL_Prox", "sMCL_Dist"]
        .into_iter()
        .find_map(|part| names.iter().position(|n| n == part));
    let mut s = String::from("flexion_deg");
    if smcl.is_some() {
        s.push_str(",sMCL_N");
    }
    for n in &names {
        let _ = write!(s, ",{n}_N");
    }
    s.push('\n');
    for r in rows {
        let forces = flexion::structure_forces(system, &r.evaluation);
        let _ = write!(s, "{}", r.flexion_deg);
        if let Some(k) = smcl {
            let _ = write!(s, ",{:.6}", forces[k].1);
        }
        for (_, f) in forces {
            let _ = write!(s, ",{f:.6}");
        }
        s.push('\n');
    }
    s
}

/// One column per fibre, `<fibre>_<unit>`, of `value` (a row's per-fibre quantity).
pub fn per_fibre(
    system: &System,
    rows: &[FlexionRow],
    unit: &str,
    value: impl Fn(&FlexionRow) -> &[f64],
) -> String {
    let mut s = String::from("flexion_deg");
    for f in &system.model.fibres {
        let _ = write!(s, ",{}_{unit}", f.name);
    }
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{}", r.flexion_deg);
        for v in value(r) {
            let _ = write!(s, ",{v:.6}");
        }
        s.push('\n');
    }
    s
}

pub fn contact_forces(system: &System, rows: &[FlexionRow]) -> String {
    let mut s = String::from("flexion_deg");
    for (n, _) in flexion::contact_groups(system, &rows[0].evaluation) {
        let _ = write!(s, ",{n}");
    }
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{}", r.flexion_deg);
        for (_, f) in flexion::contact_groups(system, &r.evaluation) {
            let _ = write!(s, ",{f:.6}");
        }
        s.push('\n');
    }
    s
}

pub fn contact_points(system: &System, rows: &[FlexionRow]) -> String {
    plateau_points(rows, |r| flexion::tibiofemoral_contact_points(system, r))
}

pub fn meniscus_positions(system: &System, rows: &[FlexionRow]) -> String {
    plateau_points(rows, |r| flexion::meniscus_centres(system, r))
}

/// A medial and a lateral point on the tibia per row, (anterior, lateral) mm in TibCS; empty
/// fields where one is missing.
fn plateau_points(
    rows: &[FlexionRow],
    points: impl Fn(&FlexionRow) -> [Option<[f64; 2]>; 2],
) -> String {
    let mut s = String::from(
        "flexion_deg,medial_anterior_mm,medial_lateral_mm,lateral_anterior_mm,lateral_lateral_mm\n",
    );
    for r in rows {
        let _ = write!(s, "{}", r.flexion_deg);
        for point in points(r) {
            match point {
                Some([ap, ml]) => {
                    let _ = write!(s, ",{ap:.6},{ml:.6}");
                }
                None => s.push_str(",,"),
            }
        }
        s.push('\n');
    }
    s
}

pub fn convergence(rows: &[FlexionRow]) -> String {
    let mut s = String::from(
        "flexion_deg,force_residual_n,moment_residual_n_mm,iterations,evaluations,increment_deg,last_newton_step,noise_limited,retried_steps,last_retried\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{},{},{},{:.3e},{},{},\"{}\"",
            r.flexion_deg,
            r.force_residual_n,
            r.moment_residual_n_mm,
            r.iterations,
            r.evaluations,
            r.increment_deg.map_or(String::new(), |d| d.to_string()),
            r.last_step,
            r.noise_limited,
            r.retried.len(),
            r.retried
                .last()
                .map_or(String::new(), retried_step)
                .replace('"', "'")
        );
    }
    s
}

/// A retried step in a sentence: where, at what increment, the coordinate with the largest
/// residual, the largest forces then and how far the full Newton step from there went.
fn retried_step(e: &flexion::FlexionError) -> String {
    let newton = e
        .newton_step_mm
        .map_or(String::new(), |d| format!("; full Newton step {d:.2e} mm"));
    let increment = e
        .increment_deg
        .map_or(String::new(), |d| format!(" in {d:.4}°"));
    format!(
        "at {:.4}°{increment}: {:.3} N, {:.3} N·mm, largest at {}; largest forces {}{newton}",
        e.angle_deg,
        e.force_residual_n,
        e.moment_residual_n_mm,
        e.worst,
        e.dominant.join("; ")
    )
}

#[cfg(test)]
mod tests {
    use super::retried_step;
    use crate::simulate::flexion::FlexionError;

    #[test]
    fn a_retried_step_names_its_newton_step_when_there_was_one() {
        let mut e = FlexionError {
            angle_deg: 119.875,
            worst: "tibia x (0.6)".into(),
            force_residual_n: 0.6,
            moment_residual_n_mm: 15.4,
            increment_deg: Some(0.25),
            dominant: vec!["PCL_4 61.4 N".into(), "LCL 20.0 N".into()],
            newton_step_mm: Some(8.1e-4),
        };
        assert_eq!(
            retried_step(&e),
            "at 119.8750° in 0.2500°: 0.600 N, 15.400 N·mm, largest at tibia x (0.6); largest \
             forces PCL_4 61.4 N; LCL 20.0 N; full Newton step 8.10e-4 mm"
        );
        e.newton_step_mm = None;
        assert!(retried_step(&e).ends_with("LCL 20.0 N"));
    }
}
