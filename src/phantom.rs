//! Procedural specimens with known geometry: analytic test shapes and a simple knee.
//!
//! Shapes are given as inside-tests in scanner millimetres and voxelised at voxel centres,
//! so any grid — anisotropic, oblique, mirrored — can be used.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Point3, Rotation3, Vector3};
use rayon::prelude::*;

use crate::config::Side;
use crate::tissue::Tissue;
use crate::volume::Volume;

/// Label every voxel centre with `classify(scanner position)`.
pub fn voxelize(
    dims: [usize; 3],
    scanner_from_voxel: Matrix4<f64>,
    classify: impl Fn(&Point3<f64>) -> u8 + Sync,
) -> Volume<u8> {
    let [nx, ny, _] = dims;
    let mut volume = Volume::filled(dims, 0u8, scanner_from_voxel);
    volume
        .data
        .par_chunks_mut(nx * ny)
        .enumerate()
        .for_each(|(k, slab)| {
            for j in 0..ny {
                for i in 0..nx {
                    let p = scanner_from_voxel
                        .transform_point(&Point3::new(i as f64, j as f64, k as f64));
                    slab[i + nx * j] = classify(&p);
                }
            }
        });
    volume
}

/// A grid of `spacing_mm` voxels covering the box `[lo, hi]` (mm, in a local frame) whose
/// axes are rotated by `rotation` and optionally mirrored in x, placed in the scanner frame.
/// Returns the dims and `scanner_from_voxel`.
pub fn grid(
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    spacing_mm: [f64; 3],
    rotation: Rotation3<f64>,
    mirror_x: bool,
) -> ([usize; 3], Matrix4<f64>) {
    let dims: [usize; 3] =
        std::array::from_fn(|a| ((hi[a] - lo[a]) / spacing_mm[a]).ceil() as usize + 1);
    let flip = if mirror_x { -1.0 } else { 1.0 };
    let scale = Matrix3::from_diagonal(&Vector3::new(
        flip * spacing_mm[0],
        spacing_mm[1],
        spacing_mm[2],
    ));
    let linear = rotation.matrix() * scale;
    // Start at lo (or hi in x when mirrored) of the local box.
    let start = Vector3::new(if mirror_x { hi.x } else { lo.x }, lo.y, lo.z);
    (dims, crate::volume::affine(&linear, &(rotation * start)))
}

/// The label numbers shared with the real knees in the test data.
pub fn standard_labels() -> BTreeMap<Tissue, i32> {
    BTreeMap::from([
        (Tissue::FemoralCartilage, 1),
        (Tissue::MedialTibialCartilage, 2),
        (Tissue::LateralTibialCartilage, 3),
        (Tissue::PatellarCartilage, 4),
        (Tissue::Femur, 5),
        (Tissue::Tibia, 6),
        (Tissue::Patella, 7),
        (Tissue::Fibula, 8),
        (Tissue::LateralMeniscus, 9),
        (Tissue::MedialMeniscus, 10),
    ])
}

fn in_ellipsoid(p: &Vector3<f64>, c: Vector3<f64>, r: Vector3<f64>) -> bool {
    let d = (p - c).component_div(&r);
    d.norm_squared() <= 1.0
}

/// Options of the demo phantom (`kneeprep phantom`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhantomOptions {
    /// Which knee. Default right.
    pub side: Side,
    /// In-plane voxel size (mm); slices are 1.2 × thicker, so that the grid is anisotropic.
    /// Default 0.6.
    pub spacing_mm: f64,
    /// The voxel grid is tilted by this angle about the scanner's R axis (oblique-sagittal
    /// acquisitions), so that nothing downstream can assume axis-aligned input. Default 0.
    pub oblique_deg: f64,
    /// 0 gives the nominal sizes; any other seed scales each dimension by a factor in
    /// [0.95, 1.05], deterministically. Default 0.
    pub seed: u64,
    /// The whole specimen turned by this angle (deg) about the scanner axis (0.3, 1, 0.2)
    /// (about the offset point), so that the knee does not sit square in the scanner.
    /// Default 0.
    pub pose_deg: f64,
}

impl Default for PhantomOptions {
    fn default() -> Self {
        Self {
            side: Side::Right,
            spacing_mm: 0.6,
            oblique_deg: 0.0,
            pose_deg: 0.0,
            seed: 0,
        }
    }
}

/// The phantom's dimensions (mm), in its anatomical frame: x lateral (patient right on a
/// right knee), y anterior, z superior; the femoral condyles' distal ends at z = −20.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Dimensions {
    pub medial_condyle_radius: f64,
    pub lateral_condyle_radius: f64,
    pub condyle_offset: f64,
    pub femoral_shaft_radius: f64,
    pub femoral_cartilage: f64,
    /// Plateau semi-axes at their widest (medial–lateral, anterior–posterior).
    pub plateau_semi_ml: f64,
    pub plateau_semi_ap: f64,
    /// Height of the widest plateau section (z).
    pub plateau_widest_z: f64,
    pub plateau_top_z: f64,
    pub tibial_cartilage: f64,
}

impl Dimensions {
    fn from_seed(seed: u64) -> Self {
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut jitter = || {
            if seed == 0 {
                return 1.0;
            }
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            0.95 + 0.1 * (state % 10_000) as f64 / 10_000.0
        };
        Self {
            medial_condyle_radius: 21.0 * jitter(),
            lateral_condyle_radius: 19.5 * jitter(),
            condyle_offset: 21.75 * jitter(),
            femoral_shaft_radius: 13.0 * jitter(),
            femoral_cartilage: 2.5,
            plateau_semi_ml: 38.0 * jitter(),
            plateau_semi_ap: 25.0 * jitter(),
            plateau_widest_z: -28.0,
            plateau_top_z: -25.5,
            tibial_cartilage: 2.0,
        }
    }

    fn condyles(&self) -> [(Vector3<f64>, f64); 2] {
        let (rm, rl) = (self.medial_condyle_radius, self.lateral_condyle_radius);
        [
            (
                Vector3::new(-self.condyle_offset - 0.25, 0.0, rm - 20.0),
                rm,
            ),
            (Vector3::new(self.condyle_offset - 0.25, 0.0, rl - 20.0), rl),
        ]
    }

    /// Plateau semi-axes at height z: widest at `plateau_widest_z`, narrowing by 0.3 and
    /// 0.2 mm per mm above and below — a rim sharp enough that the most contoured slice is
    /// well defined at 0.3 mm steps.
    fn plateau(&self, z: f64) -> (f64, f64) {
        let d = (z - self.plateau_widest_z).abs();
        (
            self.plateau_semi_ml - 0.3 * d,
            self.plateau_semi_ap - 0.2 * d,
        )
    }
}

/// Radius of the epicondyles' bony prominences (mm), centred 1 mm inside each condyle's widest
/// point so that they stand 3 mm proud of it on the flexion axis.
const EPICONDYLE_BUMP_RADIUS: f64 = 4.0;

/// Centres of the medial and lateral epicondyle prominences.
fn epicondyle_bumps(d: &Dimensions) -> [Vector3<f64>; 2] {
    let [(cm, rm), (cl, rl)] = d.condyles();
    [
        cm - Vector3::x() * (rm - 1.0),
        cl + Vector3::x() * (rl - 1.0),
    ]
}

/// The distal femoral metaphysis: an ellipsoid above the condyles, set anterior enough that
/// the posterior condyles stand proud of it behind, as on a real femur — the tibial plateau's
/// rim passes there in deep flexion (at 130° some 20 mm above the condyles' centres). With
/// the metaphysis flush with the condyles and cartilage on their distal caps only, the
/// phantom's femur met the tibial bone from about 100° of flexion.
const METAPHYSIS_CENTRE: Vector3<f64> = Vector3::new(0.0, 2.0, 14.0);
const METAPHYSIS_SEMI_AXES: Vector3<f64> = Vector3::new(38.0, 18.0, 22.0);

/// The intercondylar fossa, open behind between the condyles (mm): half its width about the
/// notch, its front (y) and roof (z). The tibial spines and the cruciates lie in it in deep
/// flexion.
const FOSSA_HALF_WIDTH: f64 = 9.0;
const FOSSA_FRONT_Y: f64 = -2.0;
const FOSSA_ROOF_Z: f64 = 24.0;

/// The femoral shaft's axis lies this far anterior of the condyles' centres (mm), as on a real
/// femur, whose posterior condyles stand out behind the shaft.
const FEMORAL_SHAFT_Y: f64 = 4.0;

/// How high up the back of each condyle its cartilage reaches, above the condyle's centre, as
/// a fraction of its radius: 0.8 is an arc of some 145° from the distal end, so that the tibia
/// still runs on cartilage at 130° of flexion (the distal cap alone ends near 98°).
const POSTERIOR_CARTILAGE_HEIGHT: f64 = 0.8;

/// Top of the femoral shaft and bottom of the tibial shaft (z, mm): inside any grid, so the
/// proximal femoral section is a full circle on the shaft axis.
pub const FEMORAL_SHAFT_TOP: f64 = 55.0;
const TIBIAL_SHAFT_BOTTOM: f64 = -110.0;

/// The label (standard numbering) at a point of the anatomical frame of a right knee.
/// Sizes are adult (plateau 76 × 50 mm, condyles 42 and 39 mm across, cartilage 2–2.5 mm);
/// the medial condyle is the larger, a notch separates the condyles and opens behind into the
/// intercondylar fossa, their cartilage reaches up their backs, the menisci are C-shaped
/// wedges 13–17 mm from each plateau centre (the lateral one more closed), the patella lies
/// anterior with its cartilage behind, the fibular head posterolateral. A trochlear groove
/// with its cartilage, a concave medial and a flat lateral plateau, and two tibial spines.
pub fn knee_label(p: &Vector3<f64>, d: &Dimensions) -> u8 {
    let labels = standard_labels();
    let l = |t: Tissue| labels[&t] as u8;
    let condyles = d.condyles();
    let [(cm, rm), (cl, rl)] = condyles;
    let notch_x = (cm.x + rm + cl.x - rl) / 2.0;
    let in_fossa =
        (p.x - notch_x).abs() < FOSSA_HALF_WIDTH && p.y < FOSSA_FRONT_Y && p.z < FOSSA_ROOF_Z;
    let femur_raw = condyles.iter().any(|(c, r)| (p - c).norm() <= *r)
        || epicondyle_bumps(d)
            .iter()
            .any(|b| (p - b).norm() <= EPICONDYLE_BUMP_RADIUS)
        || (!in_fossa
            && (in_ellipsoid(p, METAPHYSIS_CENTRE, METAPHYSIS_SEMI_AXES)
                || (p.z >= 10.0
                    && p.z <= FEMORAL_SHAFT_TOP
                    && Vector3::new(p.x, p.y - FEMORAL_SHAFT_Y, 0.0).norm()
                        <= d.femoral_shaft_radius)));
    // The trochlear groove: a cylinder along z, 12 mm in radius, 27 mm anterior of the notch,
    // carved into the front of the femur; its outer 2.5 mm is trochlear cartilage.
    let groove = Vector3::new(p.x - notch_x, p.y - 27.0, 0.0).norm();
    let in_groove = p.y > 10.0 && (-12.0..=30.0).contains(&p.z) && groove < 12.0;
    if femur_raw && !in_groove {
        return l(Tissue::Femur);
    }
    if femur_raw && groove >= 12.0 - d.femoral_cartilage {
        return l(Tissue::FemoralCartilage);
    }
    // The medial plateau is a dish 1 mm deep over the cartilage's 13 mm radius; the lateral
    // one is flat; two tibial spines (cones 3 mm in radius, 5 mm high) stand between them.
    let medial_rho = Vector3::new(p.x + 20.0, p.y, 0.0).norm();
    let top_here = d.plateau_top_z
        - if medial_rho < 13.0 {
            1.0 * (1.0 - medial_rho * medial_rho / 169.0)
        } else {
            0.0
        };
    let spine = [-4.0, 4.0]
        .iter()
        .map(|x| Vector3::new(p.x - x, p.y, 0.0).norm())
        .any(|rho| {
            rho < 3.0 && p.z > d.plateau_top_z && p.z <= d.plateau_top_z + 5.0 * (1.0 - rho / 3.0)
        });
    let in_tibia = spine
        || if p.z <= top_here && p.z >= -45.0 {
            let (a, b) = d.plateau(p.z);
            (p.x / a).powi(2) + (p.y / b).powi(2) <= 1.0
        } else {
            p.z < -45.0
                && p.z >= TIBIAL_SHAFT_BOTTOM
                && Vector3::new(p.x, p.y, 0.0).norm() <= 14.0 + 0.107 * (p.z - TIBIAL_SHAFT_BOTTOM)
        };
    if in_tibia {
        return l(Tissue::Tibia);
    }
    let fibula_axis = Vector3::new(p.x - 36.0, p.y + 18.0, 0.0).norm();
    if (p.z < -42.0 && p.z >= TIBIAL_SHAFT_BOTTOM && fibula_axis <= 5.0)
        || Vector3::new(p.x - 36.0, p.y + 18.0, p.z + 42.0).norm() <= 7.0
    {
        return l(Tissue::Fibula);
    }
    let patella_c = Vector3::new(0.0, 40.0, 12.0);
    if in_ellipsoid(p, patella_c, Vector3::new(20.0, 8.0, 18.0)) {
        return l(Tissue::Patella);
    }
    if p.y < patella_c.y && in_ellipsoid(p, patella_c, Vector3::new(21.0, 10.0, 19.0)) {
        return l(Tissue::PatellarCartilage);
    }
    if condyles.iter().any(|(c, r)| {
        (p - c).norm() <= r + d.femoral_cartilage
            && (p.z <= 4.0 || (p.y < c.y && p.z - c.z <= POSTERIOR_CARTILAGE_HEIGHT * r))
    }) {
        return l(Tissue::FemoralCartilage);
    }
    let top = d.plateau_top_z;
    for (x, cartilage, meniscus, opening_cos) in [
        (
            -20.0,
            Tissue::MedialTibialCartilage,
            Tissue::MedialMeniscus,
            0.6,
        ),
        (
            20.0,
            Tissue::LateralTibialCartilage,
            Tissue::LateralMeniscus,
            0.9,
        ),
    ] {
        let r = Vector3::new(p.x - x, p.y, 0.0);
        let ring = r.norm();
        let base = if x < 0.0 { top_here } else { top };
        if p.z > base && p.z <= base + d.tibial_cartilage && ring <= 13.0 {
            return l(cartilage);
        }
        let towards_notch = -x.signum() * r.x / ring.max(1e-9) > opening_cos;
        let height = (ring - 13.0) / 4.0 * 5.0;
        if (13.0..=17.0).contains(&ring)
            && !towards_notch
            && p.z > top
            && p.z <= top + height.max(0.0)
        {
            return l(meniscus);
        }
    }
    0
}

/// What `truth.json` holds: what the pipeline should recover, in scanner mm.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Truth {
    pub side: Side,
    pub dimensions: Dimensions,
    /// Volumes (mm³): closed forms for the tibial plates, menisci, patella and patellar
    /// cartilage; for the femur, tibia, fibula and femoral cartilage (unions of primitives),
    /// voxels on a label boundary sampled 4 × 4 × 4 and the others whole (within 1 % for these
    /// large or thick tissues at the default spacing).
    pub volumes_mm3: BTreeMap<Tissue, f64>,
    /// Surface areas (mm²) where the shape has a closed form: the tibial plates (the medial
    /// one's dish by quadrature), the menisci, the patella (Knud Thomsen's ellipsoid formula,
    /// within 1.1 %). The unions of primitives (femur, tibia, fibula, cartilage shells) have
    /// none and are left out.
    pub areas_mm2: BTreeMap<Tissue, f64>,
    pub femur_frame: TruthFrame,
    pub tibia_frame: TruthFrame,
    /// The most contoured tibial ellipse's full axes (mm).
    pub tibial_ellipse_axes_mm: [f64; 2],
    /// Femoral cartilage split plane: point and normal (the notch's mid-plane).
    pub cartilage_split_point_mm: [f64; 3],
    pub cartilage_split_normal: [f64; 3],
    /// The centres of the medial and the lateral condyle's sphere, which their cartilage
    /// shells share (scanner mm): `flexion_axis = "condyle_spheres"` should find them.
    pub condyle_centres_mm: [[f64; 3]; 2],
}

/// A frame's origin and axes in scanner mm.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct TruthFrame {
    pub origin_mm: [f64; 3],
    pub x: [f64; 3],
    pub y: [f64; 3],
    pub z: [f64; 3],
}

/// A generated specimen.
pub struct Specimen {
    pub labels: Volume<u8>,
    pub landmarks: BTreeMap<String, nalgebra::Point3<f64>>,
    /// Two ends for each of the protocol's 45 fibres, scanner mm.
    pub insertions: Vec<crate::io::points::Insertion>,
    pub truth: Truth,
}

/// Generate the phantom knee.
pub fn knee(options: &PhantomOptions) -> Specimen {
    let d = Dimensions::from_seed(options.seed);
    let mirror = if options.side == Side::Left {
        -1.0
    } else {
        1.0
    };
    // Anatomical → scanner: the left knee is the mirror image in x, then a fixed offset.
    let offset = Vector3::new(4.0, -11.0, 23.0);
    let pose = Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(0.3, 1.0, 0.2)),
        options.pose_deg.to_radians(),
    );
    let to_scanner =
        |a: Vector3<f64>| Point3::from(pose * Vector3::new(mirror * a.x, a.y, a.z) + offset);
    let to_anatomical = |p: &Point3<f64>| {
        let q = pose.inverse() * (p.coords - offset);
        Vector3::new(mirror * q.x, q.y, q.z)
    };
    // An oblique, anisotropic grid covering the anatomical box with 3 mm to spare.
    let tilt = Rotation3::from_axis_angle(&Vector3::x_axis(), options.oblique_deg.to_radians());
    let spacing = [
        options.spacing_mm,
        options.spacing_mm,
        1.2 * options.spacing_mm,
    ];
    let (lo, hi) = (
        Vector3::new(-46.0, -34.0, -113.0),
        Vector3::new(46.0, 51.0, 58.0),
    );
    let corners: Vec<Vector3<f64>> = (0..8)
        .map(|c| {
            let a = Vector3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            );
            tilt.inverse() * to_scanner(a).coords
        })
        .collect();
    let (glo, ghi) = corners.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(l, h), c| (l.inf(c), h.sup(c)),
    );
    let (dims, affine) = grid(glo, ghi, spacing, tilt, false);
    let labels = voxelize(dims, affine, |p| knee_label(&to_anatomical(p), &d));

    // Landmarks, analytic, in the anatomical frame then the scanner's.
    let [(cm, rm), (cl, rl)] = d.condyles();
    let medial_epicondyle = cm - Vector3::x() * (rm + EPICONDYLE_BUMP_RADIUS - 1.0);
    let lateral_epicondyle = cl + Vector3::x() * (rl + EPICONDYLE_BUMP_RADIUS - 1.0);
    let sulcus_dir = (medial_epicondyle + Vector3::new(0.0, -4.8, 3.2) - cm).normalize();
    let medial_sulcus = cm + sulcus_dir * rm;
    let shaft_top = Vector3::new(0.0, FEMORAL_SHAFT_Y, FEMORAL_SHAFT_TOP - 1.0);
    let landmarks: BTreeMap<String, Point3<f64>> = [
        ("medial_sulcus", medial_sulcus),
        ("medial_epicondyle", medial_epicondyle),
        ("lateral_epicondyle", lateral_epicondyle),
        ("femoral_shaft_center_proximal", shaft_top),
        (
            "tibial_shaft_center_distal",
            Vector3::new(0.0, 0.0, TIBIAL_SHAFT_BOTTOM + 1.0),
        ),
        ("fibular_head_tip", Vector3::new(36.0, -18.0, -35.0)),
    ]
    .into_iter()
    .map(|(n, a)| (n.to_string(), to_scanner(a)))
    .collect();

    // Frames by the protocol's definitions, from the analytic geometry.
    let s = |a: Vector3<f64>| pose * Vector3::new(mirror * a.x, a.y, a.z);
    let y = (lateral_epicondyle - medial_sulcus).normalize();
    let midpoint = (lateral_epicondyle + medial_sulcus) / 2.0;
    let x0 = (midpoint - shaft_top).normalize();
    let z = x0.cross(&y).normalize();
    let x = y.cross(&z);
    // Mirroring flips handedness, so Z = X × Y is recomputed in the scanner frame.
    let frame = |origin: Vector3<f64>, x: Vector3<f64>, y: Vector3<f64>| {
        let (xs, ys) = (s(x), s(y));
        TruthFrame {
            origin_mm: to_scanner(origin).coords.into(),
            x: xs.into(),
            y: ys.into(),
            z: xs.cross(&ys).into(),
        }
    };
    let (a, b) = d.plateau(d.plateau_widest_z);
    // Volumes: interior voxels whole, voxels on a label boundary by 4 × 4 × 4 sub-samples.
    let sub = 4u32;
    let whole = spacing[0] * spacing[1] * spacing[2];
    let part = whole / f64::from(sub * sub * sub);
    let [nx, ny, nz] = dims;
    let per_slab: Vec<[f64; 11]> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let mut v = [0.0; 11];
            for j in 0..ny {
                for i in 0..nx {
                    let here = labels.get(i, j, k);
                    let neighbours = [
                        (i > 0).then(|| labels.get(i - 1, j, k)),
                        (i + 1 < nx).then(|| labels.get(i + 1, j, k)),
                        (j > 0).then(|| labels.get(i, j - 1, k)),
                        (j + 1 < ny).then(|| labels.get(i, j + 1, k)),
                        (k > 0).then(|| labels.get(i, j, k - 1)),
                        (k + 1 < nz).then(|| labels.get(i, j, k + 1)),
                    ];
                    if neighbours.iter().flatten().all(|&n| n == here) {
                        v[here as usize] += whole;
                        continue;
                    }
                    for n in 0..sub * sub * sub {
                        let o = |m: u32| (f64::from(m) + 0.5) / f64::from(sub) - 0.5;
                        let q = Point3::new(
                            i as f64 + o(n % sub),
                            j as f64 + o((n / sub) % sub),
                            k as f64 + o(n / (sub * sub)),
                        );
                        v[knee_label(&to_anatomical(&affine.transform_point(&q)), &d) as usize] +=
                            part;
                    }
                }
            }
            v
        })
        .collect();
    let mut totals = [0.0; 11];
    for slab in per_slab {
        for (t, v) in slab.iter().enumerate() {
            totals[t] += v;
        }
    }
    let mut volumes_mm3: BTreeMap<Tissue, f64> = standard_labels()
        .into_iter()
        .map(|(t, l)| (t, totals[l as usize]))
        .collect();
    // Closed forms where the shape has one: the plates (cylinders), the menisci (wedges
    // rising 5 mm over the ring 13–17 mm, 156.67 mm³ per radian of span), the patella and its
    // cartilage (an ellipsoid; half an ellipsoidal shell).
    let plate = std::f64::consts::PI * 13.0 * 13.0 * d.tibial_cartilage;
    let wedge = |opening_cos: f64| {
        (2.0 * std::f64::consts::PI - 2.0 * f64::acos(opening_cos))
            * 1.25
            * ((17f64.powi(3) - 13f64.powi(3)) / 3.0 - 13.0 * (17f64.powi(2) - 13f64.powi(2)) / 2.0)
    };
    let ellipsoid = |a: f64, b: f64, c: f64| 4.0 / 3.0 * std::f64::consts::PI * a * b * c;
    for (tissue, v) in [
        (Tissue::MedialTibialCartilage, plate),
        (Tissue::LateralTibialCartilage, plate),
        (Tissue::MedialMeniscus, wedge(0.6)),
        (Tissue::LateralMeniscus, wedge(0.9)),
        (Tissue::Patella, ellipsoid(20.0, 8.0, 18.0)),
        (
            Tissue::PatellarCartilage,
            (ellipsoid(21.0, 10.0, 19.0) - ellipsoid(20.0, 8.0, 18.0)) / 2.0,
        ),
    ] {
        volumes_mm3.insert(tissue, v);
    }
    let areas_mm2 = closed_form_areas(&d);
    let truth = Truth {
        side: options.side,
        dimensions: d,
        volumes_mm3,
        areas_mm2,
        femur_frame: frame(midpoint, x, y),
        tibia_frame: frame(
            Vector3::new(0.0, 0.0, d.plateau_widest_z),
            -Vector3::z(),
            Vector3::x(),
        ),
        tibial_ellipse_axes_mm: [2.0 * a, 2.0 * b],
        // Midway between the condyles' inner edges: the notch.
        cartilage_split_point_mm: to_scanner(Vector3::new((cm.x + rm + cl.x - rl) / 2.0, 0.0, 0.0))
            .coords
            .into(),
        cartilage_split_normal: s(Vector3::x()).into(),
        condyle_centres_mm: [cm, cl].map(|c| to_scanner(c).coords.into()),
    };
    let rules = insertion_rules(&d);
    let label_of = |body: Tissue| standard_labels()[&body] as u8;
    let is_junction = |fiber: &str, i: usize| {
        (fiber.starts_with("sMCL_Prox") && i % 2 == 1)
            || (fiber.starts_with("sMCL_Dist") && i.is_multiple_of(2))
    };
    // The sMCL's two parts meet 1.5 mm off the bone, on the soft tissue over the medial
    // tibial flank: on the bone itself both straight parts would cut the plateau's rim.
    let mut points: Vec<Vector3<f64>> = rules
        .iter()
        .enumerate()
        .map(|(i, (fiber, body, seed, direction))| {
            let p = surface_point(&d, label_of(*body), *seed, *direction);
            if is_junction(fiber, i) {
                p + direction.normalize() * 1.5
            } else {
                p
            }
        })
        .collect();
    // Where a straight fibre cuts through the bone one of its ends is on, that end is moved to
    // where the line towards the other end leaves the bone (the ray from 1 mm inside the first
    // point), so no fibre passes through its own bone.
    let crosses = |a: Vector3<f64>, b: Vector3<f64>, label: u8| {
        let length = (b - a).norm();
        let steps = (length / 0.1) as usize;
        (5..steps.saturating_sub(5))
            .any(|k| knee_label(&(a + (b - a) * (k as f64 / steps as f64)), &d) == label)
    };
    for _ in 0..2 {
        for i in 0..rules.len() {
            let (fiber, body, _, direction) = rules[i];
            let other = points[i ^ 1];
            if is_junction(fiber, i)
                || !body.is_bone()
                || !crosses(points[i], other, label_of(body))
            {
                continue;
            }
            let inner = points[i] - direction.normalize();
            points[i] = surface_point(&d, label_of(body), inner, other - inner);
        }
    }
    let insertions = rules
        .iter()
        .zip(points)
        .map(|((fiber, body, ..), p)| crate::io::points::Insertion {
            fiber: fiber.to_string(),
            body: body.name().to_string(),
            point_mm: to_scanner(p),
            extra: Vec::new(),
        })
        .collect();
    Specimen {
        labels,
        landmarks,
        insertions,
        truth,
    }
}

/// The closed-form areas listed in [`Truth::areas_mm2`].
fn closed_form_areas(d: &Dimensions) -> BTreeMap<Tissue, f64> {
    use std::f64::consts::{PI, TAU};
    let (r, t) = (13.0, d.tibial_cartilage);
    let side = TAU * r * t;
    let flat = PI * r * r;
    // The dish z = −c (1 − ρ²/r²): ∫ √(1 + (2cρ/r²)²) 2πρ dρ, midpoint rule (10⁴ steps).
    let c = 1.0;
    let n = 10_000;
    let dish: f64 = (0..n)
        .map(|i| {
            let rho = r * (i as f64 + 0.5) / n as f64;
            (1.0 + (2.0 * c * rho / (r * r)).powi(2)).sqrt() * TAU * rho * (r / n as f64)
        })
        .sum();
    let wedge = |opening_cos: f64| {
        let span = TAU - 2.0 * f64::acos(opening_cos);
        let annulus = span * (17f64.powi(2) - 13f64.powi(2)) / 2.0;
        let slope = (1.0 + (5.0f64 / 4.0).powi(2)).sqrt();
        // bottom + sloped top + outer wall (5 mm) + two triangular ends (4 × 5 / 2 each)
        annulus + slope * annulus + span * 17.0 * 5.0 + 2.0 * 10.0
    };
    let thomsen = |a: f64, b: f64, c: f64| {
        let p = 1.6075f64;
        4.0 * PI * (((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0).powf(1.0 / p)
    };
    BTreeMap::from([
        (Tissue::LateralTibialCartilage, 2.0 * flat + side),
        (Tissue::MedialTibialCartilage, 2.0 * dish + side),
        (Tissue::MedialMeniscus, wedge(0.6)),
        (Tissue::LateralMeniscus, wedge(0.9)),
        (Tissue::Patella, thomsen(20.0, 8.0, 18.0)),
    ])
}

/// Where the ray from `seed` along `direction` leaves the body labelled `label` (found to
/// 1 µm by bisection; a seed outside the body is first walked back into it).
fn surface_point(
    d: &Dimensions,
    label: u8,
    seed: Vector3<f64>,
    direction: Vector3<f64>,
) -> Vector3<f64> {
    let dir = direction.normalize();
    let inside = |p: &Vector3<f64>| knee_label(p, d) == label;
    let mut a = seed;
    let mut walked = 0.0;
    while !inside(&a) && walked < 60.0 {
        a -= dir * 0.25;
        walked += 0.25;
    }
    let mut b = a;
    while inside(&b) {
        b += dir * 0.25;
    }
    for _ in 0..40 {
        let m = (a + b) / 2.0;
        if inside(&m) {
            a = m;
        } else {
            b = m;
        }
    }
    a
}

/// The fibre ends of the phantom, by the protocol's anatomical descriptions, as (fibre, body,
/// seed point, outward direction) in the right knee's anatomical frame: each end is where the
/// ray leaves its body. Cruciates in the notch and the intercondylar areas; collaterals from
/// the epicondyles (sMCL in two parts, through a proximal tibial point 10 mm below the
/// plateau, to the tibial shaft); the posterior capsule and oblique ligament behind the
/// condyles; meniscal horns to the intercondylar tibia; coronaries from the menisci's outer
/// walls to the plateau rim 5 mm below.
fn insertion_rules(d: &Dimensions) -> Vec<(&'static str, Tissue, Vector3<f64>, Vector3<f64>)> {
    use Tissue::{Femur, Fibula, LateralMeniscus as Lm, MedialMeniscus as Mm, Tibia};
    let [(cm, _), (cl, _)] = d.condyles();
    let [bump_m, bump_l] = epicondyle_bumps(d);
    let v = Vector3::new;
    let top = d.plateau_top_z;
    let mut rules = vec![];
    // ACL: the lower notch wall of the lateral condyle, facing the tibia → far anterior
    // intercondylar area (25–28 mm long).
    for (n, (y, z, tx, ty)) in [
        (-4.0, -10.0, 1.0, 19.0),
        (-6.0, -11.0, 4.0, 18.0),
        (-5.0, -10.5, 2.0, 20.0),
        (-7.0, -12.5, 3.5, 15.5),
        (-8.5, -13.5, 5.0, 16.5),
        (-6.5, -14.0, 2.5, 14.0),
    ]
    .into_iter()
    .enumerate()
    {
        let name = ["ACL_1", "ACL_2", "ACL_3", "ACL_4", "ACL_5", "ACL_6"][n];
        rules.push((name, Femur, v(cl.x - 5.0, y, z), v(-1.0, 0.0, 0.0)));
        rules.push((name, Tibia, v(tx, ty, top - 2.0), v(0.0, 0.0, 1.0)));
    }
    // PCL: medial condyle's notch wall, anterior → posterior intercondylar area.
    for (n, (y, z, tx, ty)) in [
        (4.0, -9.0, -2.0, -19.0),
        (6.0, -10.0, -1.0, -20.0),
        (2.0, -11.0, 0.0, -21.0),
        (8.0, -12.0, 1.0, -19.5),
        (0.0, -9.5, -1.5, -22.0),
        (-2.0, -11.5, 0.5, -22.5),
        (3.0, -13.5, 1.5, -21.5),
    ]
    .into_iter()
    .enumerate()
    {
        let name = [
            "PCL_1", "PCL_2", "PCL_3", "PCL_4", "PCL_5", "PCL_6", "PCL_7",
        ][n];
        rules.push((name, Femur, v(cm.x + 5.0, y, z), v(1.0, 0.0, 0.0)));
        rules.push((name, Tibia, v(tx, ty, top - 2.0), v(0.0, 0.0, 1.0)));
    }
    // sMCL: medial epicondyle → proximal tibial point (10 mm below the plateau) → shaft.
    for (n, y) in [4.0, 0.0, -4.0].into_iter().enumerate() {
        let (prox, dist) = (
            ["sMCL_Prox_A", "sMCL_Prox_C", "sMCL_Prox_P"][n],
            ["sMCL_Dist_A", "sMCL_Dist_C", "sMCL_Dist_P"][n],
        );
        let middle = (v(-20.0, y, top - 10.0), v(-1.0, 0.0, 0.0));
        // On the lower face of the epicondyle, close to the flexion axis, so that flexion
        // keeps the sMCL nearly isometric, as it is.
        rules.push((
            prox,
            Femur,
            bump_m + v(0.0, y * 0.5, 0.0),
            v(-1.0, y * 0.05, -0.25),
        ));
        rules.push((prox, Tibia, middle.0, middle.1));
        rules.push((dist, Tibia, middle.0, middle.1));
        rules.push((dist, Tibia, v(-5.0, y * 0.6, -85.0), v(-1.0, 0.0, 0.0)));
    }
    // POL: posterior of the medial epicondyle → the posteromedial rim of the plateau, the
    // anterior fibre just behind sMCL_Prox_P's tibial end, the others about 8 and 16 mm
    // further back along the rim (the plateau's ellipse at 16°, 34° and 49° from its medial
    // end). Seeded 3 mm below the top, they end on the rim: the rule below lifts them to
    // where the line to the femur leaves the bone.
    for (n, (a, rim_deg)) in [(0.3, 16.0), (0.5, 34.0), (0.7, 49.0)]
        .into_iter()
        .enumerate()
    {
        let name = ["POL_A", "POL_C", "POL_P"][n];
        rules.push((name, Femur, cm, v(-1.0, -a, 0.4)));
        let (sin, cos) = f64::to_radians(rim_deg).sin_cos();
        let (semi_ml, semi_ap) = (d.plateau_semi_ml, d.plateau_semi_ap);
        rules.push((
            name,
            Tibia,
            v(-0.7 * semi_ml * cos, -0.7 * semi_ap * sin, top - 3.0),
            v(-cos / semi_ml, -sin / semi_ap, 0.0),
        ));
    }
    // Lateral side: the LCL from the lateral epicondyle's prominence, the ALL from just
    // anterior of it, the FFL from behind the condyle. The protocol has the LCL slightly
    // proximal and posterior of the epicondyle, but from there a straight line to the fibular
    // head cuts the prominence and the spherical condyle below it, and the rule below moves
    // the end distal of the epicondyle anyway. The ALL to the lateral rim of the plateau,
    // between Gerdy's tubercle (anterolateral) and the fibular head, about 22 mm behind the
    // tubercle (lifted to the rim like the POL's).
    rules.push(("LCL", Femur, bump_l, v(1.0, 0.0, -1.0)));
    rules.push(("LCL", Fibula, v(36.0, -18.0, -42.0), v(0.3, 0.2, 1.0)));
    rules.push(("ALL", Femur, bump_l, v(1.0, 0.3, -1.0)));
    rules.push(("ALL", Tibia, v(25.0, -4.0, top - 5.0), v(1.0, 0.0, 0.0)));
    rules.push(("FFL", Femur, cl, v(0.6, -1.0, -0.3)));
    rules.push(("FFL", Fibula, v(36.0, -18.0, -42.0), v(0.2, -1.0, 0.5)));
    // Posterior capsule: behind each condyle, up the femur → posterior plateau rim.
    // The oblique popliteal ligament runs from behind the lateral condyle across to the medial
    // and central tibia.
    for (name, femoral_x, tibial_x, tibial_drop) in [
        ("PMC_M", -30.0, -30.0, 2.0),
        ("PMC_C", -22.0, -22.0, 2.0),
        ("PMC_L", -12.0, -12.0, 2.0),
        ("PLC_M", 12.0, 12.0, 2.0),
        ("PLC_C", 21.0, 21.0, 2.0),
        ("PLC_L", 30.0, 30.0, 2.0),
        ("OPL_PL", 21.0, -22.0, 2.0),
        ("OPL_DL", 21.0, -5.0, 4.0),
    ] {
        let femoral_z = if name.starts_with("OPL") { 12.0 } else { 14.0 };
        rules.push((name, Femur, v(femoral_x, 0.0, femoral_z), v(0.0, -1.0, 0.3)));
        rules.push((
            name,
            Tibia,
            v(tibial_x, -15.0, top - tibial_drop),
            v(0.0, -1.0, 0.0),
        ));
    }
    // Menisci: horns towards the intercondylar tibia; coronaries from the outer wall, low, to
    // the rim 5 mm below the plateau, radially outward from the plateau's centre.
    let ring = |centre_x: f64, angle_deg: f64, rho: f64| {
        let a = angle_deg.to_radians();
        v(centre_x + rho * a.cos(), rho * a.sin(), 0.0)
    };
    for (name, body, centre, angle, tibia_at) in [
        ("MM_AntHorn", Mm, -20.0, 60.0, v(-6.0, 16.0, 0.0)),
        ("MM_PostHorn", Mm, -20.0, -60.0, v(-6.0, -16.0, 0.0)),
        ("LM_AntHorn", Lm, 20.0, 150.0, v(4.0, 11.0, 0.0)),
        ("LM_PostHorn", Lm, 20.0, -150.0, v(4.0, -11.0, 0.0)),
    ] {
        let p = ring(centre, angle, 15.5);
        rules.push((name, body, p + v(0.0, 0.0, top + 0.5), v(0.0, 0.0, 1.0)));
        rules.push((
            name,
            Tibia,
            tibia_at + v(0.0, 0.0, top - 2.0),
            v(0.0, 0.0, 1.0),
        ));
    }
    for (name, angle) in [
        ("MM_AntMeniscLat", 80.0),
        ("MM_AntMeniscMed", 110.0),
        ("MM_MedMeniscAnt", 140.0),
        ("MM_MedMeniscCent", 180.0),
        ("MM_MedMeniscPost", 220.0),
        ("MM_PostMeniscMed", 250.0),
        ("MM_PostMeniscLat", 280.0),
    ] {
        let p = ring(-20.0, angle, 16.0);
        let radial = (ring(-20.0, angle, 1.0) - v(-20.0, 0.0, 0.0)).normalize();
        rules.push((name, Mm, p + v(0.0, 0.0, top + 0.6), radial));
        let below = v(p.x, p.y, 0.0) * 0.8 + v(0.0, 0.0, top - 5.0);
        rules.push((name, Tibia, below, v(p.x, p.y, 0.0)));
    }
    let p = ring(20.0, -45.0, 16.0);
    rules.push((
        "LM_LatCoron",
        Lm,
        p + v(0.0, 0.0, top + 0.6),
        v(1.0, -1.0, 0.0),
    ));
    rules.push((
        "LM_LatCoron",
        Fibula,
        v(36.0, -18.0, -42.0),
        v(-0.2, 0.3, 1.0),
    ));
    rules
}

/// Write a specimen directory: `labels.nii.gz`, `landmarks.csv`, `truth.json` and a
/// `pipeline.toml` pointing at them.
pub fn write_specimen(dir: &Path, name: &str, specimen: &Specimen) -> std::io::Result<()> {
    crate::io::nifti::write_label_volume(&dir.join("labels.nii.gz"), &specimen.labels)?;
    crate::io::atomic::write_bytes(
        &dir.join("landmarks.csv"),
        crate::io::points::landmarks_csv(&specimen.landmarks).as_bytes(),
    )?;
    let truth = serde_json::to_vec_pretty(&specimen.truth).expect("truth serialises");
    crate::io::atomic::write_bytes(&dir.join("truth.json"), &truth)?;
    let header: Vec<String> = ["fiber", "body", "x_mm", "y_mm", "z_mm"]
        .map(String::from)
        .to_vec();
    crate::io::atomic::write_bytes(
        &dir.join("insertions.csv"),
        crate::io::points::insertions_csv(&header, &specimen.insertions).as_bytes(),
    )?;
    let side_name = match specimen.truth.side {
        Side::Left => "left",
        Side::Right => "right",
    };
    let mut text = format!(
        "[specimen]\nname = \"{name}\"\nside = \"{side_name}\"\n\n[input]\nlabels = \"labels.nii.gz\"\nlandmarks = \"landmarks.csv\"\ninsertions = \"insertions.csv\"\n\n[input.tissues]\n"
    );
    for (tissue, label) in standard_labels() {
        text.push_str(&format!("{tissue} = {label}\n"));
    }
    crate::io::atomic::write_bytes(&dir.join("pipeline.toml"), text.as_bytes())
}
