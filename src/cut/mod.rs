//! Stage 4 — cutting (SPEC section 4), in FemCS: the femoral cartilage (and a tibial
//! cartilage given as one label) into medial and lateral parts by a plane normal to Y, and
//! each meniscus into wedges between half-planes through an axis parallel to X.
//!
//! - Split plane: at the Y where the cartilage's section perpendicular to Y is smallest over
//!   the middle 40 % of its medial–lateral extent (the intercondylar notch), unless
//!   `cartilage_split_y_mm` places it.
//! - Wedges: the axis passes `center_offset_mm` from the meniscus's centroid (in the YZ plane)
//!   towards the knee's midline (FemCS Y = 0): medially for the lateral meniscus, as the
//!   protocol says, and laterally for the medial one **(decision)** — moved medially, the
//!   medial meniscus's axis lands on its own rim (lenhart2015: 0.5 mm from it) and its wedges
//!   fan out from a point. Its radius is the meniscus's inner radius about it. Half-planes every
//!   `wedge_angle_deg`, starting at the anterior horn (the edge of the largest angular gap
//!   that faces anterior) and going round to the posterior horn. An end wedge with less than
//!   `sliver_fraction` of the median wedge volume is merged into its neighbour.
//! - Nothing is lost: the pieces' volumes must add up to the whole within 0.5 %.

pub mod plane_cut;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::section::{Plane, Slicer};
use crate::mesh::{measure, TriMesh};
use plane_cut::{cut, half_plane, CutError};

/// `[cut]` options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CutOptions {
    /// FemCS Y (mm) of the cartilage split plane. Default: found at the notch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cartilage_split_y_mm: Option<f64>,
    /// Offset of the wedge axis from the meniscus centroid towards the midline (mm). Default 3.
    pub center_offset_mm: f64,
    /// Angle between wedge half-planes (deg). Default 10.
    pub wedge_angle_deg: f64,
    /// End wedges smaller than this fraction of the median wedge merge. Default 0.3.
    pub sliver_fraction: f64,
    /// Vertices this close to a cutting plane are moved onto it (mm). Default 0.001.
    pub snap_mm: f64,
}

impl Default for CutOptions {
    fn default() -> Self {
        Self {
            cartilage_split_y_mm: None,
            center_offset_mm: 3.0,
            wedge_angle_deg: 10.0,
            sliver_fraction: 0.3,
            snap_mm: 1e-3,
        }
    }
}

/// Why a cut failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CuttingError {
    #[error("{what}: {source}")]
    Cut { what: String, source: CutError },
    #[error("{what}: the pieces' volumes add up to {pieces:.1} mm³, the whole is {whole:.1} mm³ ({percent:+.2} %, allowed ±0.5 %)")]
    Balance {
        what: String,
        pieces: f64,
        whole: f64,
        percent: f64,
    },
    #[error("{what}: the mesh is empty or has no section to cut at")]
    Empty { what: String },
    #[error("the wedges' axis sees the {what} over {span_deg:.0}° only, expected at least 180°: the axis, [cut] center_offset_mm = {offset_mm} from its centroid towards the midline, lies outside the meniscus's ring")]
    AxisOutside {
        what: String,
        span_deg: f64,
        offset_mm: f64,
    },
    #[error("[cut] cartilage_split_y_mm is {y_mm}, outside the {what} (FemCS Y {low_mm:.1} to {high_mm:.1} mm): expected a plane through it, leaving a medial and a lateral part")]
    SplitOutside {
        what: String,
        y_mm: f64,
        low_mm: f64,
        high_mm: f64,
    },
}

/// A medial/lateral split.
#[derive(Debug, Clone, Serialize)]
pub struct Split {
    pub point_mm: [f64; 3],
    pub normal: [f64; 3],
    /// "notch" (found) or "configured".
    pub placed: &'static str,
    pub medial_volume_mm3: f64,
    pub lateral_volume_mm3: f64,
    pub whole_volume_mm3: f64,
    /// (medial + lateral − whole) / whole (%).
    pub volume_balance_percent: f64,
    #[serde(skip)]
    pub medial: TriMesh,
    #[serde(skip)]
    pub lateral: TriMesh,
}

/// The least angle a meniscus may span about the wedges' axis (rad): half a turn. A
/// meniscus is a ring open between its horns (lenhart2015: 258° and 291°; the demo 269° and
/// 308°); an axis that sees it over less lies outside it, and its sectors are no wedges
/// (an offset of 50 mm: 42° in 5 pieces).
const MIN_MENISCUS_SPAN: f64 = std::f64::consts::PI;

fn check_balance(what: &str, pieces: f64, whole: f64) -> Result<(), CuttingError> {
    let percent = (pieces - whole) / whole * 100.0;
    if percent.abs() > 0.5 {
        return Err(CuttingError::Balance {
            what: what.into(),
            pieces,
            whole,
            percent,
        });
    }
    Ok(())
}

/// Split `mesh` (FemCS) into medial (Y < split) and lateral parts.
pub fn split_medial_lateral(
    what: &str,
    mesh: &TriMesh,
    options: &CutOptions,
) -> Result<Split, CuttingError> {
    let empty = || CuttingError::Empty { what: what.into() };
    let [lo, hi] = measure::bounds(mesh).ok_or_else(empty)?;
    let (y, placed) = match options.cartilage_split_y_mm {
        Some(y) if !(lo.y < y && y < hi.y) => {
            return Err(CuttingError::SplitOutside {
                what: what.into(),
                y_mm: y,
                low_mm: lo.y,
                high_mm: hi.y,
            })
        }
        Some(y) => (y, "configured"),
        None => {
            let (a, b) = (lo.y + 0.3 * (hi.y - lo.y), lo.y + 0.7 * (hi.y - lo.y));
            let slicer = Slicer::new(mesh, Vector3::y());
            let area = |y: f64| {
                slicer
                    .section(&Plane::new(Point3::new(0.0, y, 0.0), Vector3::y()))
                    .iter()
                    .map(|l| l.signed_area().abs())
                    .sum::<f64>()
            };
            let steps = ((b - a) / 0.5).ceil() as usize;
            // Each section once, in parallel; the first smallest wins, as before.
            let areas: Vec<(f64, f64)> = (0..=steps)
                .into_par_iter()
                .map(|i| a + (b - a) * i as f64 / steps.max(1) as f64)
                .map(|y| (y, area(y)))
                .collect();
            let (y, _) = areas
                .into_iter()
                .min_by(|p, q| p.1.total_cmp(&q.1))
                .ok_or_else(empty)?;
            (y, "notch")
        }
    };
    let plane = Plane::new(Point3::new(0.0, y, 0.0), Vector3::y());
    let piece = |keep: bool| {
        cut(mesh, &plane, keep, options.snap_mm).map_err(|source| CuttingError::Cut {
            what: what.into(),
            source,
        })
    };
    let (lateral, medial) = (piece(true)?, piece(false)?);
    let (vm, vl, v) = (
        measure::signed_volume(&medial),
        measure::signed_volume(&lateral),
        measure::signed_volume(mesh),
    );
    check_balance(what, vm + vl, v)?;
    Ok(Split {
        point_mm: [0.0, y, 0.0],
        normal: [0.0, 1.0, 0.0],
        placed,
        medial_volume_mm3: vm,
        lateral_volume_mm3: vl,
        whole_volume_mm3: v,
        volume_balance_percent: (vm + vl - v) / v * 100.0,
        medial,
        lateral,
    })
}

/// One meniscus wedge.
#[derive(Debug, Clone, Serialize)]
pub struct Wedge {
    /// 1-based, from the anterior horn.
    pub number: usize,
    /// Angular span about the axis, from the anterior horn's edge (deg).
    pub start_deg: f64,
    pub end_deg: f64,
    pub volume_mm3: f64,
    pub centroid_mm: [f64; 3],
    pub neighbours: Vec<usize>,
    #[serde(skip)]
    pub mesh: TriMesh,
}

/// A meniscus's wedges and how they were cut.
#[derive(Debug, Clone, Serialize)]
pub struct Wedges {
    pub axis_point_mm: [f64; 3],
    pub axis_direction: [f64; 3],
    /// Inner radius of the meniscus about the axis (mm).
    pub radius_mm: f64,
    pub wedge_angle_deg: f64,
    /// Angular extent of the meniscus about the axis (deg).
    pub span_deg: f64,
    pub count: usize,
    pub merged_slivers: usize,
    pub whole_volume_mm3: f64,
    /// (Σ wedges − whole) / whole (%).
    pub volume_balance_percent: f64,
    pub wedges: Vec<Wedge>,
    /// The frame of each joint between neighbouring wedges (for the 6×6 wedge joints).
    pub joints: Vec<WedgeJointFrame>,
}

/// Where two neighbouring wedges meet: on their shared half-plane, at the midpoint of their
/// centroids projected onto it; x circumferential (towards the higher-numbered wedge), y
/// radial (outward from the axis), z axial — the axes of the protocol's Table 2 — right-handed.
#[derive(Debug, Clone, Serialize)]
pub struct WedgeJointFrame {
    /// The two wedges' numbers.
    pub between: [usize; 2],
    pub origin_mm: [f64; 3],
    pub circumferential: [f64; 3],
    pub radial: [f64; 3],
    pub axial: [f64; 3],
}

/// Cut a meniscus (FemCS) into wedges. `anterior` is the anterior unit direction in FemCS.
pub fn wedges(
    what: &str,
    meniscus: &TriMesh,
    anterior: Vector3<f64>,
    options: &CutOptions,
) -> Result<Wedges, CuttingError> {
    let empty = || CuttingError::Empty { what: what.into() };
    if meniscus.vertices.is_empty() {
        return Err(empty());
    }
    let n = meniscus.vertices.len() as f64;
    let centroid = Point3::from(
        meniscus
            .vertices
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / n,
    );
    let towards_midline = Vector3::new(0.0, -centroid.y.signum(), 0.0);
    let axis_point =
        Point3::new(0.0, centroid.y, centroid.z) + towards_midline * options.center_offset_mm;
    let radial = |p: &Point3<f64>| Vector3::new(0.0, p.y - axis_point.y, p.z - axis_point.z);
    let radius = meniscus
        .vertices
        .iter()
        .map(|p| radial(p).norm())
        .fold(f64::INFINITY, f64::min);
    // Angles about +X from `anterior`; the largest gap is the opening between the horns.
    let mut axis = Vector3::x();
    let angle = |p: &Point3<f64>, axis: &Vector3<f64>| {
        let r = radial(p);
        axis.cross(&anterior)
            .dot(&r)
            .atan2(anterior.dot(&r))
            .rem_euclid(std::f64::consts::TAU)
    };
    let mut angles: Vec<f64> = meniscus.vertices.iter().map(|p| angle(p, &axis)).collect();
    angles.sort_by(f64::total_cmp);
    let (mut gap, mut gap_end) = (
        angles[0] + std::f64::consts::TAU - angles[angles.len() - 1],
        angles[0],
    );
    for w in angles.windows(2) {
        if w[1] - w[0] > gap {
            (gap, gap_end) = (w[1] - w[0], w[1]);
        }
    }
    let gap_start = (gap_end - gap).rem_euclid(std::f64::consts::TAU);
    // Number from the anterior horn: the gap edge nearer the anterior direction.
    let closeness = |a: f64| a.cos(); // anterior is angle 0
    let mut start = gap_end;
    if closeness(gap_start) > closeness(gap_end) {
        axis = -axis; // go the other way round: the anterior horn's edge becomes the start
        start = (std::f64::consts::TAU - gap_start).rem_euclid(std::f64::consts::TAU);
    }
    let span = std::f64::consts::TAU - gap;
    if span < MIN_MENISCUS_SPAN {
        return Err(CuttingError::AxisOutside {
            what: what.into(),
            span_deg: span.to_degrees(),
            offset_mm: options.center_offset_mm,
        });
    }
    let step = options.wedge_angle_deg.to_radians();
    let count = (span / step).ceil().max(1.0) as usize;
    let mut bounds: Vec<f64> = (0..=count).map(|k| start + step * k as f64).collect();
    // The last boundary goes a little past the meniscus.
    *bounds.last_mut().expect("two bounds at least") = start + span + 1e-3;
    bounds[0] = start - 1e-3;
    let cut_sector = |a: f64, b: f64| -> Result<TriMesh, CuttingError> {
        let err = |source| CuttingError::Cut {
            what: what.into(),
            source,
        };
        let reference = anterior;
        let lower = half_plane(axis_point, &axis, &reference, a);
        let upper = half_plane(axis_point, &axis, &reference, b);
        let first = cut(meniscus, &lower, true, options.snap_mm).map_err(err)?;
        if first.triangles.is_empty() {
            return Ok(first);
        }
        cut(&first, &upper, false, options.snap_mm).map_err(err)
    };
    let mut pieces: Vec<TriMesh> = bounds
        .windows(2)
        .map(|w| cut_sector(w[0], w[1]))
        .collect::<Result<_, _>>()?;
    let mut merged = 0;
    let median = |pieces: &[TriMesh]| {
        let mut v: Vec<f64> = pieces.iter().map(measure::signed_volume).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for end in [true, false] {
        if pieces.len() < 3 {
            break;
        }
        let (i, j) = if end {
            (0, 1)
        } else {
            (pieces.len() - 1, pieces.len() - 2)
        };
        if measure::signed_volume(&pieces[i]) < options.sliver_fraction * median(&pieces) {
            let (a, b) = if end {
                (bounds[0], bounds[2])
            } else {
                (bounds[bounds.len() - 3], bounds[bounds.len() - 1])
            };
            pieces[j] = cut_sector(a, b)?;
            pieces.remove(i);
            bounds.remove(if end { 1 } else { bounds.len() - 2 });
            merged += 1;
        }
    }
    let whole = measure::signed_volume(meniscus);
    let total: f64 = pieces.iter().map(measure::signed_volume).sum();
    check_balance(what, total, whole)?;
    let k = pieces.len();
    let wedges = pieces
        .into_iter()
        .enumerate()
        .map(|(i, mesh)| {
            let c = mesh
                .vertices
                .iter()
                .fold(Vector3::zeros(), |a, p| a + p.coords)
                / mesh.vertices.len().max(1) as f64;
            Wedge {
                number: i + 1,
                start_deg: (bounds[i] - start).to_degrees().max(0.0),
                end_deg: ((bounds[i + 1] - start).to_degrees()).min(span.to_degrees()),
                volume_mm3: measure::signed_volume(&mesh),
                centroid_mm: c.into(),
                neighbours: [i.checked_sub(1), (i + 1 < k).then_some(i + 1)]
                    .into_iter()
                    .flatten()
                    .map(|j| j + 1)
                    .collect(),
                mesh,
            }
        })
        .collect::<Vec<_>>();
    let joints = wedges
        .windows(2)
        .map(|w| {
            let theta = bounds[w[0].number];
            let plane = half_plane(axis_point, &axis, &anterior, theta);
            let mid = Point3::from(
                (Vector3::from(w[0].centroid_mm) + Vector3::from(w[1].centroid_mm)) / 2.0,
            );
            let origin = mid - plane.normal * (mid - axis_point).dot(&plane.normal);
            let radial = plane_cut::direction(&axis, &anterior, theta);
            // Circumferential = the plane's normal (towards increasing angle); the axial axis
            // completes a right-handed frame (normal × radial = −axis, so it points against it).
            WedgeJointFrame {
                between: [w[0].number, w[1].number],
                origin_mm: origin.coords.into(),
                circumferential: plane.normal.into(),
                radial: radial.into(),
                axial: plane.normal.cross(&radial).into(),
            }
        })
        .collect();
    Ok(Wedges {
        axis_point_mm: axis_point.coords.into(),
        axis_direction: axis.into(),
        radius_mm: radius,
        wedge_angle_deg: options.wedge_angle_deg,
        span_deg: span.to_degrees(),
        count: wedges.len(),
        merged_slivers: merged,
        whole_volume_mm3: whole,
        volume_balance_percent: (total - whole) / whole * 100.0,
        wedges,
        joints,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology;

    /// A torus section (a "C": 270° of a ring of radius 15 mm, tube 2 mm) about FemCS X
    /// through (0, 0, 20), its opening towards −Y, with flat end caps.
    fn c_ring() -> TriMesh {
        let (n, m) = (135u32, 24u32);
        let (start, span) = (-45f64.to_radians(), 270f64.to_radians());
        let centre = Vector3::new(0.0, 0.0, 20.0);
        // Angle φ about +X from +Z: direction (0, −sin φ, cos φ)... chosen so that φ = 270°
        // (the middle of the gap at −45°…−135°) points to −Y.
        let dir = |phi: f64| Vector3::new(0.0, phi.sin(), phi.cos());
        let mut mesh = TriMesh::default();
        for i in 0..=n {
            let phi = start + span * f64::from(i) / f64::from(n);
            for j in 0..m {
                let v = f64::from(j) / f64::from(m) * std::f64::consts::TAU;
                let p = centre + dir(phi) * (15.0 + 2.0 * v.cos()) + Vector3::x() * (2.0 * v.sin());
                mesh.vertices.push(Point3::from(p));
            }
        }
        let id = |i: u32, j: u32| i * m + (j % m);
        for i in 0..n {
            for j in 0..m {
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                mesh.triangles.push([a, c, b]);
                mesh.triangles.push([a, d, c]);
            }
        }
        for (i, flip) in [(0, true), (n, false)] {
            let c = mesh.vertices.len() as u32;
            mesh.vertices.push(Point3::from(
                centre + dir(start + span * f64::from(i) / f64::from(n)) * 15.0,
            ));
            for j in 0..m {
                let (a, b) = (id(i, j), id(i, j + 1));
                mesh.triangles
                    .push(if flip { [c, b, a] } else { [c, a, b] });
            }
        }
        if measure::signed_volume(&mesh) < 0.0 {
            mesh.flip();
        }
        mesh
    }

    #[test]
    fn a_configured_split_must_pass_through_the_cartilage() {
        let ball = crate::mesh::shapes::icosphere(Point3::origin(), 10.0, 3);
        let at = |y: f64| CutOptions {
            cartilage_split_y_mm: Some(y),
            ..Default::default()
        };
        let split = split_medial_lateral("ball", &ball, &at(2.0)).unwrap();
        assert!(split.medial_volume_mm3 > split.lateral_volume_mm3);
        assert_eq!(split.placed, "configured");
        let outside = split_medial_lateral("ball", &ball, &at(12.0)).unwrap_err();
        assert_eq!(
            outside.to_string(),
            "[cut] cartilage_split_y_mm is 12, outside the ball (FemCS Y -10.0 to 10.0 mm): \
             expected a plane through it, leaving a medial and a lateral part"
        );
    }

    #[test]
    fn an_axis_outside_the_meniscus_ring_is_refused() {
        let ring = c_ring();
        let anterior = Vector3::new(0.0, 0.0, -1.0);
        let offset = |mm: f64| CutOptions {
            center_offset_mm: mm,
            ..Default::default()
        };
        let error = wedges("ring", &ring, anterior, &offset(60.0)).unwrap_err();
        let message = error.to_string();
        assert!(
            matches!(error, CuttingError::AxisOutside { span_deg, .. } if span_deg < 180.0)
                && message.contains("center_offset_mm = 60"),
            "{message}"
        );
    }

    #[test]
    fn wedges_of_a_torus_section_close_and_add_up() {
        let c = c_ring();
        assert!(topology::check(&c).is_closed_manifold());
        let whole = measure::signed_volume(&c);
        // The centroid of a 270° arc lies R sin(135°)/(3π/4) from the ring's centre, away from
        // the gap (+Y); this offset (towards the midline, −Y) puts the axis on the centre.
        let half = 135f64.to_radians();
        let options = CutOptions {
            center_offset_mm: 15.0 * half.sin() / half,
            ..Default::default()
        };
        let w = wedges("c", &c, Vector3::z(), &options).unwrap();
        let total: f64 = w.wedges.iter().map(|x| x.volume_mm3).sum();
        assert!((total - whole).abs() < 1e-6 * whole);
        for x in &w.wedges {
            let check = topology::check(&x.mesh);
            assert!(
                check.watertight && check.manifold && check.consistently_oriented,
                "wedge {}: {check:?}",
                x.number
            );
        }
        eprintln!(
            "span {:.1}°, {} wedges, {} merged",
            w.span_deg, w.count, w.merged_slivers
        );
        assert!((w.span_deg - 270.0).abs() < 1.0, "{}", w.span_deg);
        assert_eq!(w.count, 27);
        for (angle, expected) in [(5.0, 2.0), (10.0, 1.0), (15.0, 2.0 / 3.0)] {
            let o = CutOptions {
                wedge_angle_deg: angle,
                ..options.clone()
            };
            let n = wedges("c", &c, Vector3::z(), &o).unwrap().count as f64;
            let at10 = w.count as f64;
            assert!(
                (n - at10 * expected).abs() <= 2.0,
                "{angle}°: {n} wedges vs {at10} at 10°"
            );
        }
        // Joints between neighbours: right-handed frames on the ring's centre circle (15 mm).
        assert_eq!(w.joints.len(), w.count - 1);
        for j in &w.joints {
            let (x, y, z) = (
                Vector3::from(j.circumferential),
                Vector3::from(j.radial),
                Vector3::from(j.axial),
            );
            assert!((x.cross(&y) - z).norm() < 1e-9, "{:?}", j.between);
            let r = Vector3::from(j.origin_mm) - Vector3::from(w.axis_point_mm);
            assert!(
                (r.dot(&y) - 15.0).abs() < 0.3 && r.dot(&x).abs() < 1e-9,
                "{:?}: {r}",
                j.between
            );
        }
        // Neighbours: a chain.
        assert_eq!(w.wedges[0].neighbours, vec![2]);
        assert_eq!(w.wedges[1].neighbours, vec![1, 3]);
    }
}
