//! FemCS (SPEC section 3): Y along the transepicondylar axis from the medial sulcus to the
//! lateral epicondyle; X along the long axis, from the centre of the most proximal available
//! femoral cross-section (cut perpendicular to the shaft) to the TEA midpoint, so pointing
//! distally; Z = X × Y (posterior on a right knee, anterior on a left); origin at the TEA
//! midpoint. Y is kept exactly (it is the flexion axis); X is made perpendicular to it. With
//! `flexion_axis = "condyle_spheres"` the two points Y joins are the condyles' sphere
//! centres ([`super::condyle_axis`]) instead of the TEA's landmarks.
//!
//! The shaft axis is the line through the centroids of sections 1 mm apart over the proximal
//! `shaft_fraction` of the femur (section centroids, unlike the surface points of a short
//! shaft, fix the axis even where the shaft is shorter than it is wide); sections smaller than
//! 80 % of the median, which cross the scan's tilted cut face, are left out. The first guess
//! of its direction is the major principal axis of the vertices projected onto the plane
//! perpendicular to the TEA (in 3-D the condyles' width competes with the length). The
//! proximal section is the first full one: stepping in from the proximal end by 0.5 mm, the
//! first whose area is at least 95 % of the section 3 mm further in.

use nalgebra::Point3;
use rayon::prelude::*;
use serde::Serialize;

use super::{Frame, LongAxis};
use crate::geometry::pca::principal_axes;
use crate::geometry::section::{Plane, Slicer};
use crate::mesh::TriMesh;

/// Why FemCS could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FemurFrameError {
    #[error("the femur mesh has too few vertices for a long axis")]
    TooSmall,
    #[error("the transepicondylar landmarks coincide")]
    DegenerateTea,
    #[error(
        "no femoral cross-section found {0:.1} mm from the proximal end; is the femur cut off?"
    )]
    NoSection(f64),
    #[error("[frames.femur] flexion_axis = \"condyle_spheres\": {0}")]
    CondyleSpheres(String),
}

/// Options for FemCS.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FemurFrameOptions {
    /// Part of the femur's length, from the proximal end, taken as shaft. Default 0.25.
    pub shaft_fraction: f64,
    /// How far inside the proximal end the proximal section is first tried (mm). Default 1.
    pub proximal_section_inset_mm: f64,
    /// Long-axis definition. Default `"protocol"`.
    pub long_axis: LongAxis,
    /// Flexion-axis (Y) definition. Default `"tea"`.
    pub flexion_axis: FlexionAxis,
    /// Farthest a given femoral landmark (epicondyles, medial sulcus) may lie from the smoothed
    /// femur surface (mm); one farther stops the run. Default 5: lenhart2015's lie within
    /// 0.2 mm of it and the phantom's within 0.3 mm; the phantom's in metres, 10.9 mm off.
    pub max_landmark_distance_mm: f64,
}

/// How FemCS Y, the axis the femur is flexed about, is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlexionAxis {
    /// The protocol's transepicondylar axis, medial sulcus → lateral epicondyle.
    #[default]
    Tea,
    /// Through the centres of spheres fitted to each condyle's posterior femoral cartilage
    /// ([`super::condyle_axis`]), medial → lateral; the origin at their midpoint. Needs the
    /// femoral cartilage.
    CondyleSpheres,
}

impl Default for FemurFrameOptions {
    fn default() -> Self {
        Self {
            shaft_fraction: 0.25,
            proximal_section_inset_mm: 1.0,
            long_axis: LongAxis::Protocol,
            flexion_axis: FlexionAxis::Tea,
            max_landmark_distance_mm: 5.0,
        }
    }
}

/// What was measured on the way, for `frames.json`.
#[derive(Debug, Clone, Serialize)]
pub struct FemurDiagnostics {
    /// The midpoint of the two points Y joins and their distance (mm): the TEA's landmarks,
    /// or with `flexion_axis = "condyle_spheres"` the spheres' centres.
    pub tea_midpoint_mm: [f64; 3],
    pub tea_length_mm: f64,
    pub shaft_axis: [f64; 3],
    pub shaft_sections: usize,
    pub proximal_section_centre_mm: [f64; 3],
    pub proximal_section_area_mm2: f64,
    /// Angle between the measured long axis and the TEA's perpendicular that X became (deg).
    pub long_axis_adjustment_deg: f64,
    /// Angle between X and the shaft axis (deg). On a scan cropped near the knee the TEA
    /// midpoint lies posterior of the shaft line, so X leans back from the shaft.
    pub x_to_shaft_axis_deg: f64,
}

/// Refine a distal-pointing `axis` into the line through the centroids of full sections 1 mm
/// apart over the proximal `fraction` of the bone, `passes` times; sections smaller than 80 %
/// of the median (across a tilted cut face) are left out. Returns the axis and how many
/// sections the last pass used.
pub(crate) fn shaft_line(
    bone: &TriMesh,
    origin: &Point3<f64>,
    mut axis: nalgebra::Vector3<f64>,
    fraction: f64,
    inset_mm: f64,
    passes: usize,
) -> (nalgebra::Vector3<f64>, usize) {
    let mut used = 0;
    for _ in 0..passes {
        let (proximal, length) = extent(bone, origin, &axis);
        // Sections every 1 mm from `inset_mm` in, independent of each other: in parallel, in
        // order.
        let count = ((fraction * length - inset_mm).max(0.0)).ceil() as usize;
        let slicer = Slicer::new(bone, axis);
        let found: Vec<(Point3<f64>, f64)> = (0..count)
            .into_par_iter()
            .map(|k| proximal + inset_mm + k as f64)
            .filter(|&s| s < proximal + fraction * length)
            .filter_map(|s| section_centre(&slicer, &Plane::new(origin + axis * s, axis)))
            .collect();
        let mut areas: Vec<f64> = found.iter().map(|c| c.1).collect();
        areas.sort_by(f64::total_cmp);
        let median = areas.get(areas.len() / 2).copied().unwrap_or(0.0);
        let centres: Vec<Point3<f64>> = found
            .iter()
            .filter(|c| c.1 >= 0.8 * median)
            .map(|c| c.0)
            .collect();
        used = centres.len();
        if let Some(line) = principal_axes(&centres) {
            axis = if line.axes[0].dot(&axis) < 0.0 {
                -line.axes[0]
            } else {
                line.axes[0]
            };
        }
    }
    (axis, used)
}

/// The most proximal projection of the femur on `axis` from `origin`, and its length (mm).
pub(crate) fn extent(
    femur: &TriMesh,
    origin: &Point3<f64>,
    axis: &nalgebra::Vector3<f64>,
) -> (f64, f64) {
    let t = femur.vertices.iter().map(|p| (p - origin).dot(axis));
    let (lo, hi) = t.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    (lo, hi - lo)
}

/// The centroid and area of the largest loop in `plane`.
fn section_centre(slicer: &Slicer, plane: &Plane) -> Option<(Point3<f64>, f64)> {
    let loops = slicer.section(plane);
    let largest = loops.first()?;
    Some((plane.lift(&largest.centroid()), largest.signed_area().abs()))
}

/// Build FemCS from the femur mesh (scanner mm) and the two TEA landmarks.
pub fn femur_frame(
    femur: &TriMesh,
    medial_sulcus: Point3<f64>,
    lateral_epicondyle: Point3<f64>,
    options: &FemurFrameOptions,
) -> Result<(Frame, FemurDiagnostics), FemurFrameError> {
    let tea = lateral_epicondyle - medial_sulcus;
    let y = tea
        .try_normalize(1e-9)
        .ok_or(FemurFrameError::DegenerateTea)?;
    let midpoint = nalgebra::center(&medial_sulcus, &lateral_epicondyle);
    // First guess: the major axis of the vertices projected onto the plane ⊥ TEA.
    let flat: Vec<Point3<f64>> = femur
        .vertices
        .iter()
        .map(|p| p - y * (p - midpoint).dot(&y))
        .collect();
    let pca = principal_axes(&flat).ok_or(FemurFrameError::TooSmall)?;
    let mut axis = pca.axes[0];
    if (midpoint - pca.centroid).dot(&axis) < 0.0 {
        axis = -axis; // distal
    }
    let (axis, sections) = shaft_line(
        femur,
        &midpoint,
        axis,
        options.shaft_fraction,
        options.proximal_section_inset_mm,
        2,
    );
    // The most proximal full section: stepping in from the proximal end, the first whose area
    // is at least 95 % of the section 3 mm further in (a section through the cut face is not).
    let (proximal, _) = extent(femur, &midpoint, &axis);
    let slicer = Slicer::new(femur, axis);
    let at = |s: f64| section_centre(&slicer, &Plane::new(midpoint + axis * s, axis));
    let mut inset = options.proximal_section_inset_mm;
    let (centre, area) = loop {
        let here = at(proximal + inset);
        let further = at(proximal + inset + 3.0);
        match (here, further) {
            (Some(h), Some(f)) if h.1 >= 0.95 * f.1 => break h,
            (_, None) => return Err(FemurFrameError::NoSection(inset)),
            _ => inset += 0.5,
        }
        if inset > 20.0 {
            return Err(FemurFrameError::NoSection(inset));
        }
    };
    let x0 = match options.long_axis {
        LongAxis::Protocol => (midpoint - centre).normalize(),
        LongAxis::Shaft => axis,
    };
    let z = x0.cross(&y).normalize();
    let x = y.cross(&z);
    let frame = Frame {
        origin: midpoint,
        x,
        y,
        z,
    };
    let diagnostics = FemurDiagnostics {
        tea_midpoint_mm: midpoint.coords.into(),
        tea_length_mm: tea.norm(),
        shaft_axis: axis.into(),
        shaft_sections: sections,
        proximal_section_centre_mm: centre.coords.into(),
        proximal_section_area_mm2: area,
        long_axis_adjustment_deg: x0.dot(&x).clamp(-1.0, 1.0).acos().to_degrees(),
        x_to_shaft_axis_deg: x.dot(&axis).clamp(-1.0, 1.0).acos().to_degrees(),
    };
    Ok((frame, diagnostics))
}
