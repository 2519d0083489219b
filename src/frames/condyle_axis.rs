//! A landmark-free femoral flexion axis: the line through the centres of spheres fitted to the
//! posterior articular surface of each condyle, after Kurosawa et al. (1985, J Biomech
//! 18:487), who found the posterior condyles close to spheres whose centres the knee flexes
//! about. The surface is the femoral cartilage's articular face (`geometry::sphere`).
//!
//! A first frame built on the TEA picks the cartilage's vertices posterior of the TEA and makes
//! the first split, medial or lateral of its midpoint. The first fit takes all of a side's
//! vertices, both faces of the layer and its rim; every later one only those whose normal points
//! away from the last centre (within 30°: the articular face), and each vertex goes to the
//! sphere it lies nearer the surface of, as the condyles may nearly touch at the notch. Rounds
//! repeat until no vertex changes sides and the centres stay within 1 µm (at most
//! `MAX_ROUNDS`). On the demo phantom, whose condyles are spheres, the centres come within
//! 0.15 mm of the true ones and the axis within 0.06° (tested).
//!
//! The epicondyles the TEA joins sit on flat domes, where a landmark is good to a few
//! millimetres (lenhart2015's, by the data's own note): there the TEA lies 11.2° from the knee
//! axis of the OpenSim model the knee comes from, the line through the condyle spheres 0.31°
//! (tested).

use nalgebra::{Point3, Vector3};
use serde::Serialize;

use super::Frame;
use crate::config::Side;
use crate::geometry::sphere::{self, Sphere};
use crate::mesh::TriMesh;

/// Fewest cartilage vertices a condyle's sphere is fitted to.
const MIN_POINTS: usize = 100;

/// Most rounds of re-sorting the vertices between the two spheres and refitting.
const MAX_ROUNDS: usize = 20;

/// A vertex is on a condyle's articular face when its normal lies within 30° of the direction
/// away from the condyle's centre.
const ARTICULAR_COS: f64 = 0.866;

/// One condyle's fitted sphere, for `frames.json` (scanner mm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CondyleSphere {
    pub centre_mm: [f64; 3],
    pub radius_mm: f64,
    pub rms_residual_mm: f64,
    /// The cartilage vertices the sphere was fitted to.
    pub points: usize,
}

/// Both condyles' spheres: medial, lateral.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CondyleSpheres {
    pub medial: CondyleSphere,
    pub lateral: CondyleSphere,
}

impl CondyleSpheres {
    /// The axis's ends: the medial and the lateral centre (scanner mm).
    pub fn centres(&self) -> (Point3<f64>, Point3<f64>) {
        (
            Point3::from(self.medial.centre_mm),
            Point3::from(self.lateral.centre_mm),
        )
    }
}

/// Fit a sphere to each condyle's posterior `cartilage` (the femoral cartilage mesh, scanner
/// mm), its vertices sorted by `first` (a FemCS built on the TEA) of a `side` knee. The message
/// of an error names the condyle and what was expected.
pub fn condyle_spheres(
    cartilage: &TriMesh,
    first: &Frame,
    side: Side,
) -> Result<CondyleSpheres, String> {
    let frame_from_scanner = first.frame_from_scanner();
    // FemCS Z is posterior on a right knee and anterior on a left one.
    let posterior = -crate::frames::grood_suntay::side_sign(side);
    let normals = crate::mesh::adjacency::vertex_normals(cartilage);
    // Each vertex posterior of the TEA, its outward normal and whether it is on the medial
    // condyle: first by the TEA's midpoint.
    let mut sorted: Vec<(Point3<f64>, Vector3<f64>, bool)> = cartilage
        .vertices
        .iter()
        .zip(&normals)
        .map(|(p, n)| (*p, *n, frame_from_scanner * p))
        .filter(|(_, _, q)| posterior * q.z > 0.0)
        .map(|(p, n, q)| (p, n, q.y < 0.0))
        .collect();
    // The vertices of one condyle; once its sphere is known, only those of the articular face,
    // whose normal points away from the centre: the face against the bone and the layer's rim
    // walls would bias the fit.
    let on =
        |medial: bool, around: Option<&Sphere>, sorted: &[(Point3<f64>, Vector3<f64>, bool)]| {
            sorted
                .iter()
                .filter(|(p, n, m)| {
                    *m == medial
                        && around.is_none_or(|s| {
                            n.dot(&(p - s.centre)) > ARTICULAR_COS * (p - s.centre).norm()
                        })
                })
                .map(|(p, ..)| *p)
                .collect::<Vec<_>>()
        };
    let mut round = 0;
    let mut spheres: Option<(Sphere, Sphere)> = None;
    let described = |points: &[Point3<f64>], condyle: &str| {
        fit_condyle(points, condyle).map(|s| {
            let described = CondyleSphere {
                centre_mm: s.centre.coords.into(),
                radius_mm: s.radius,
                rms_residual_mm: s.rms_residual_mm,
                points: points.len(),
            };
            (s, described)
        })
    };
    let (medial, lateral) = loop {
        let around = spheres.as_ref();
        let (medial, medial_described) =
            described(&on(true, around.map(|s| &s.0), &sorted), "medial")?;
        let (lateral, lateral_described) =
            described(&on(false, around.map(|s| &s.1), &sorted), "lateral")?;
        let off = |p: &Point3<f64>, s: &Sphere| ((p - s.centre).norm() - s.radius).abs();
        let resorted: Vec<(Point3<f64>, Vector3<f64>, bool)> = sorted
            .iter()
            .map(|(p, n, _)| (*p, *n, off(p, &medial) <= off(p, &lateral)))
            .collect();
        let moved = spheres.map_or(f64::INFINITY, |(m, l)| {
            (m.centre - medial.centre)
                .norm()
                .max((l.centre - lateral.centre).norm())
        });
        round += 1;
        if (resorted == sorted && moved < 1e-6) || round > MAX_ROUNDS {
            break (medial_described, lateral_described);
        }
        sorted = resorted;
        spheres = Some((medial, lateral));
    };
    Ok(CondyleSpheres { medial, lateral })
}

/// The sphere of one condyle's vertices; the message names the condyle.
fn fit_condyle(points: &[Point3<f64>], condyle: &str) -> Result<Sphere, String> {
    if points.len() < MIN_POINTS {
        return Err(format!(
            "the {condyle} condyle has {} posterior femoral cartilage vertices to fit, \
             expected at least {MIN_POINTS}",
            points.len()
        ));
    }
    sphere::fit(points).ok_or_else(|| {
        format!("no sphere fits the {condyle} condyle's posterior femoral cartilage")
    })
}
