//! TibCS (SPEC section 3, after Amirtharaj et al. 2018): X along the tibial long axis (the
//! principal axis of the tibia's vertices closest to the femoral long axis, pointing
//! distally); slices perpendicular to X every `slice_step_mm` from the proximal end; a direct
//! least-squares ellipse fit to each slice's outer contour; the "most contoured" slice is the
//! one with the largest sum of major and minor axes. Its major axis is Y (pointing laterally,
//! as the femoral Y), its minor axis Z (so that X = Y × Z), its centre the origin.
//!
//! Guard: only slices within `search_depth_mm` of the proximal end are searched, and none
//! within `cut_margin_mm` of the distal end of the mesh — so neither a full tibia's ankle nor
//! a scan's cut face can be taken for the plateau.

use nalgebra::{Point3, Vector2, Vector3};
use rayon::prelude::*;
use serde::Serialize;

use super::{Frame, LongAxis};
use crate::geometry::ellipse::{fit, Ellipse};
use crate::geometry::pca::principal_axes;
use crate::geometry::section::{Plane, Slicer};
use crate::mesh::TriMesh;

/// Options for TibCS.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TibiaFrameOptions {
    /// Slice spacing (mm). Default 0.3 (protocol).
    pub slice_step_mm: f64,
    /// Depth below the proximal end searched for the most contoured slice (mm). Default 30.
    pub search_depth_mm: f64,
    /// Slices this close to the distal end of the mesh are skipped (mm). Default 5.
    pub cut_margin_mm: f64,
    /// Long-axis definition. Default `"protocol"`; `"shaft"` fits a line through the
    /// centroids of sections 1 mm apart over the distal 40 % of the tibia.
    pub long_axis: LongAxis,
}

impl Default for TibiaFrameOptions {
    fn default() -> Self {
        Self {
            slice_step_mm: 0.3,
            search_depth_mm: 30.0,
            cut_margin_mm: 5.0,
            long_axis: LongAxis::Protocol,
        }
    }
}

/// Why TibCS could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TibiaFrameError {
    #[error("the tibia mesh has too few vertices for a long axis")]
    TooSmall,
    #[error("no slice within {0} mm of the proximal tibia gave an ellipse")]
    NoEllipse(f64),
}

/// One slice's fit.
#[derive(Debug, Clone, Serialize)]
pub struct SliceFit {
    /// Distance below the proximal end (mm).
    pub depth_mm: f64,
    pub centre_mm: [f64; 3],
    pub semi_major_mm: f64,
    pub semi_minor_mm: f64,
    pub rms_residual_mm: f64,
    pub contour_points: usize,
}

/// What was measured, for `frames.json` and the picture.
#[derive(Debug, Clone, Serialize)]
pub struct TibiaDiagnostics {
    pub long_axis: [f64; 3],
    pub slices: Vec<SliceFit>,
    pub chosen: usize,
    /// The chosen slice's contour, in (Y, Z) of TibCS (mm).
    #[serde(skip)]
    pub chosen_contour: Vec<[f64; 2]>,
    #[serde(skip)]
    pub chosen_ellipse: Option<Ellipse>,
}

/// Build TibCS from the tibia mesh (scanner mm), given FemCS for the axis choice and signs.
pub fn tibia_frame(
    tibia: &TriMesh,
    femur: &Frame,
    options: &TibiaFrameOptions,
) -> Result<(Frame, TibiaDiagnostics), TibiaFrameError> {
    let pca = principal_axes(&tibia.vertices).ok_or(TibiaFrameError::TooSmall)?;
    let best = (0..3)
        .max_by(|&a, &b| {
            pca.axes[a]
                .dot(&femur.x)
                .abs()
                .total_cmp(&pca.axes[b].dot(&femur.x).abs())
        })
        .unwrap_or(0);
    let mut x = pca.axes[best];
    if x.dot(&femur.x) < 0.0 {
        x = -x;
    }
    if options.long_axis == LongAxis::Shaft {
        x = shaft_axis(tibia, &pca.centroid, x, options.cut_margin_mm);
    }
    let t: Vec<f64> = tibia
        .vertices
        .iter()
        .map(|p| (p - pca.centroid).dot(&x))
        .collect();
    let proximal = t.iter().copied().fold(f64::INFINITY, f64::min);
    let distal = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let last = (proximal + options.search_depth_mm).min(distal - options.cut_margin_mm);
    // The slices are independent: fitted in parallel, kept in depth order.
    let depths: Vec<f64> = (1..)
        .map(|k| k as f64 * options.slice_step_mm)
        .take_while(|depth| proximal + depth <= last)
        .collect();
    let slicer = Slicer::new(tibia, x);
    let fits: Vec<(Plane, Ellipse, SliceFit, Vec<[f64; 2]>)> = depths
        .into_par_iter()
        .filter_map(|depth| {
            let plane = Plane::new(pca.centroid + x * (proximal + depth), x);
            let loops = slicer.section(&plane);
            let outer = loops.first()?;
            let e = fit(&outer.points)?;
            let centre = plane.lift(&nalgebra::Point2::from(Vector2::from(e.centre)));
            Some((
                plane,
                e,
                SliceFit {
                    depth_mm: depth,
                    centre_mm: centre.coords.into(),
                    semi_major_mm: e.semi_major,
                    semi_minor_mm: e.semi_minor,
                    rms_residual_mm: e.rms_residual,
                    contour_points: outer.points.len(),
                },
                outer.points.iter().map(|p| [p.x, p.y]).collect(),
            ))
        })
        .collect();
    let chosen = (0..fits.len())
        .max_by(|&a, &b| {
            (fits[a].1.semi_major + fits[a].1.semi_minor)
                .total_cmp(&(fits[b].1.semi_major + fits[b].1.semi_minor))
                .then(b.cmp(&a))
        })
        .ok_or(TibiaFrameError::NoEllipse(options.search_depth_mm))?;
    let (plane, ellipse, _, _) = &fits[chosen];
    let major = Vector2::from(ellipse.major_direction);
    let mut y: Vector3<f64> = plane.u * major.x + plane.v * major.y;
    if y.dot(&femur.y) < 0.0 {
        y = -y;
    }
    let mut z = x.cross(&y);
    z /= z.norm();
    let origin = plane.lift(&nalgebra::Point2::from(Vector2::from(ellipse.centre)));
    let frame = Frame {
        origin,
        x: y.cross(&z),
        y,
        z,
    };
    // The chosen contour in TibCS (Y, Z).
    let contour = fits[chosen]
        .3
        .iter()
        .map(|q| {
            let p: Point3<f64> = plane.lift(&nalgebra::Point2::new(q[0], q[1]));
            let d = p - origin;
            [d.dot(&frame.y), d.dot(&frame.z)]
        })
        .collect();
    let chosen_ellipse = Some(*ellipse);
    let diagnostics = TibiaDiagnostics {
        long_axis: x.into(),
        slices: fits.into_iter().map(|f| f.2).collect(),
        chosen,
        chosen_contour: contour,
        chosen_ellipse,
    };
    Ok((frame, diagnostics))
}

/// The line through the centroids of sections 1 mm apart over the distal 40 % of the tibia
/// (short of the cut margin), oriented like `guess`.
fn shaft_axis(
    tibia: &TriMesh,
    centre: &Point3<f64>,
    guess: Vector3<f64>,
    cut_margin_mm: f64,
) -> Vector3<f64> {
    let mut axis = guess;
    for _ in 0..2 {
        let t = tibia.vertices.iter().map(|p| (p - centre).dot(&axis));
        let (lo, hi) = t.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        let mut centres = Vec::new();
        let slicer = Slicer::new(tibia, axis);
        let mut s = hi - cut_margin_mm;
        while s > hi - 0.4 * (hi - lo) {
            let plane = Plane::new(centre + axis * s, axis);
            if let Some(outer) = slicer.section(&plane).first() {
                centres.push(plane.lift(&outer.centroid()));
            }
            s -= 1.0;
        }
        if let Some(line) = principal_axes(&centres) {
            axis = if line.axes[0].dot(&axis) < 0.0 {
                -line.axes[0]
            } else {
                line.axes[0]
            };
        }
    }
    axis
}
