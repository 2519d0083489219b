//! Automatic femoral landmarks: the epicondyles and the medial sulcus, from the femur mesh.
//!
//! 1. Long axis: starting from each principal axis of the femur's vertices and each pairwise
//!    bisector (on a cropped distal femur the principal axes mix length and width), a line
//!    fitted through shaft-section centroids; of these, the one that best shows a shaft at one
//!    end — sections over the first fifth of the length steady in area (min/max), the section
//!    at 90 % (the condyles, distal) much larger than the one at 10 %.
//! 2. Epicondyles: over the distal 45 mm, the major principal axis of the vertices projected
//!    onto the plane perpendicular to the long axis gives the medial–lateral direction; the
//!    extreme vertices along it are taken, and the direction replaced by the line joining them,
//!    until it settles (the clinical transepicondylar axis).
//! 3. Which end is lateral: the one most of these that the label map has point to — the
//!    fibula (the end nearer it), the lateral meniscus's side of the medial one, the lateral
//!    tibial cartilage's side of the medial one; with none, or a tie, the NIfTI convention
//!    that the scanner's +x points to the patient's right (lateral on a right knee).
//!    Anterior: towards the patella; else, with lateral from the anatomy, from lateral and the
//!    side (FemCS Z = X × Y is posterior on a right knee); else the scanner's +y.
//! 4. Medial sulcus: 3.2 mm proximal and 4.8 mm posterior of the medial epicondyle (the sMCL
//!    footprint offset of LaPrade et al. 2007), moved onto the nearest femur surface. The
//!    depression search some tools add is not done: the offset is what it reports.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use super::femur::shaft_line;
use crate::config::Side;
use crate::geometry::pca::principal_axes;
use crate::geometry::section::{Plane, Slicer};
use crate::mesh::distance::DistanceField;
use crate::mesh::TriMesh;

/// Landmarks found on a femur, in scanner mm, with how they were found.
#[derive(Debug, Clone, Serialize)]
pub struct FoundLandmarks {
    pub medial_epicondyle: [f64; 3],
    pub lateral_epicondyle: [f64; 3],
    pub medial_sulcus: [f64; 3],
    /// Distal direction of the long axis.
    pub long_axis: [f64; 3],
    /// The tissues whose majority told lateral ("fibula, menisci, tibial cartilages" or
    /// fewer), or "scanner +x (NIfTI RAS)".
    pub lateral_from: String,
    /// "patella", "lateral and side" or "scanner +y (NIfTI RAS)".
    pub anterior_from: &'static str,
    pub iterations: usize,
}

/// What the label map says of the knee's directions: vertex centroids of the tissues it has
/// (scanner mm).
#[derive(Debug, Clone, Copy, Default)]
pub struct Hints {
    pub fibula: Option<Point3<f64>>,
    pub patella: Option<Point3<f64>>,
    /// (medial, lateral) meniscus.
    pub menisci: Option<(Point3<f64>, Point3<f64>)>,
    /// (medial, lateral) tibial cartilage.
    pub tibial_cartilages: Option<(Point3<f64>, Point3<f64>)>,
}

/// `lateral_from` when the label map had nothing to tell lateral by.
const LATERAL_BY_SCANNER: &str = "scanner +x (NIfTI RAS)";

/// Why landmarks could not be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LandmarkError {
    #[error("the femur mesh is too small to find landmarks on")]
    TooSmall,
}

fn section_area(slicer: &Slicer, plane: &Plane) -> f64 {
    slicer
        .section(plane)
        .iter()
        .map(|l| l.signed_area().abs())
        .sum()
}

/// Find the epicondyles and the medial sulcus. `surface` is `femur`'s distance field (the
/// caller's: a femur's takes about a second to build, and the insertions are measured on it
/// too). `hints` settle lateral and anterior.
pub fn find(
    femur: &TriMesh,
    surface: &DistanceField,
    side: Side,
    hints: &Hints,
) -> Result<FoundLandmarks, LandmarkError> {
    let pca = principal_axes(&femur.vertices).ok_or(LandmarkError::TooSmall)?;
    let extent = |axis: &Vector3<f64>| {
        let t = femur.vertices.iter().map(|p| (p - pca.centroid).dot(axis));
        t.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
    };
    // 1. Candidates: the principal axes and their pairwise bisectors (the principal axes of a
    //    cropped distal femur mix length and width), each refined on shaft-section centroids;
    //    the one whose end sections differ most in area wins, distal at the larger end.
    let mut candidates: Vec<Vector3<f64>> = pca.axes.to_vec();
    for i in 0..3 {
        for j in i + 1..3 {
            candidates.push((pca.axes[i] + pca.axes[j]).normalize());
            candidates.push((pca.axes[i] - pca.axes[j]).normalize());
        }
    }
    let starts: Vec<Vector3<f64>> = candidates.iter().flat_map(|c| [*c, -*c]).collect();
    let scored: Vec<(f64, Vector3<f64>)> = starts
        .par_iter()
        .map(|start| {
            let (axis, _) = shaft_line(femur, &pca.centroid, *start, 0.25, 1.0, 2);
            let (lo, hi) = extent(&axis);
            let slicer = Slicer::new(femur, axis);
            let at = |f: f64| {
                section_area(
                    &slicer,
                    &Plane::new(pca.centroid + axis * (lo + f * (hi - lo)), axis),
                )
            };
            // A shaft keeps its section along the first fifth; a corner's tip does not.
            let shaft: Vec<f64> = [0.05, 0.1, 0.15, 0.2].iter().map(|&f| at(f)).collect();
            let steadiness = shaft.iter().copied().fold(f64::INFINITY, f64::min)
                / shaft.iter().copied().fold(0.0, f64::max).max(1e-9);
            (steadiness * at(0.9) / shaft[1].max(1e-9), axis)
        })
        .collect();
    // The first best, in candidate order: the same answer whatever the thread count.
    let best = scored.iter().fold(
        (0.0, Vector3::z()),
        |best, s| if s.0 > best.0 { *s } else { best },
    );
    let (axis, _) = shaft_line(femur, &pca.centroid, best.1, 0.25, 1.0, 4);
    // 2. Epicondyles over the distal 45 mm.
    let (_, distal_end) = extent(&axis);
    let distal: Vec<Point3<f64>> = femur
        .vertices
        .iter()
        .copied()
        .filter(|p| (p - pca.centroid).dot(&axis) > distal_end - 45.0)
        .collect();
    let flat: Vec<Point3<f64>> = distal
        .iter()
        .map(|p| p - axis * (p - pca.centroid).dot(&axis))
        .collect();
    let mut ml = principal_axes(&flat).ok_or(LandmarkError::TooSmall)?.axes[0];
    // Each tissue pair the label map has votes for the end it lies towards; the majority
    // decides, the scanner's convention only where there is none (no pair, or a tie: one of
    // two pairs' labels swapped, which the anatomy check then names).
    let pair = |(medial, lateral): (Point3<f64>, Point3<f64>)| lateral - medial;
    let votes: Vec<(bool, &str)> = [
        hints.fibula.map(|f| (f - pca.centroid, "fibula")),
        hints.menisci.map(|m| (pair(m), "menisci")),
        hints
            .tibial_cartilages
            .map(|c| (pair(c), "tibial cartilages")),
    ]
    .into_iter()
    .flatten()
    .map(|(towards, name)| (ml.dot(&towards) > 0.0, name))
    .collect();
    let along = votes.iter().filter(|(along, _)| *along).count();
    let lateral_from = if 2 * along == votes.len() {
        let scanner_lateral = Vector3::x() * if side == Side::Right { 1.0 } else { -1.0 };
        if ml.dot(&scanner_lateral) < 0.0 {
            ml = -ml;
        }
        LATERAL_BY_SCANNER.to_string()
    } else {
        let majority = 2 * along > votes.len();
        if !majority {
            ml = -ml;
        }
        let names: Vec<&str> = votes
            .iter()
            .filter(|(along, _)| *along == majority)
            .map(|(_, name)| *name)
            .collect();
        names.join(", ")
    };
    let extreme = |dir: &Vector3<f64>| {
        distal
            .iter()
            .copied()
            .max_by(|a, b| a.coords.dot(dir).total_cmp(&b.coords.dot(dir)))
            .expect("distal vertices")
    };
    let (mut medial, mut lateral) = (extreme(&-ml), extreme(&ml));
    let mut iterations = 0;
    for _ in 0..20 {
        iterations += 1;
        let dir = (lateral - medial).normalize();
        let (m, l) = (extreme(&-dir), extreme(&dir));
        let settled = m == medial && l == lateral;
        (medial, lateral) = (m, l);
        if settled {
            break;
        }
    }
    // 4. The medial sulcus: the LaPrade offset, onto the surface.
    let tea = (lateral - medial).normalize();
    // Lateral × distal is −Z: anterior on a right knee, posterior on a left one.
    let mut anterior = tea.cross(&axis).normalize();
    let by_side = anterior * if side == Side::Right { 1.0 } else { -1.0 };
    let anterior_hint = match hints.patella {
        Some(p) => (p - pca.centroid, "patella"),
        None if lateral_from != LATERAL_BY_SCANNER => (by_side, "lateral and side"),
        None => (Vector3::y(), "scanner +y (NIfTI RAS)"),
    };
    if anterior.dot(&anterior_hint.0) < 0.0 {
        anterior = -anterior;
    }
    let guess = medial - axis * 3.2 - anterior * 4.8;
    let sulcus = surface.closest_point(&guess);
    Ok(FoundLandmarks {
        medial_epicondyle: medial.coords.into(),
        lateral_epicondyle: lateral.coords.into(),
        medial_sulcus: sulcus.coords.into(),
        long_axis: axis.into(),
        lateral_from,
        anterior_from: anterior_hint.1,
        iterations,
    })
}
