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

/// A simple knee in an anatomical frame (x lateral, y anterior, z superior, mm), joint line at
/// z ≈ −24 mm. Dimensions (adult-sized): femoral condyles two spheres of radius 20 mm, 42 mm
/// apart with a notch between; shaft radius 13 mm; cartilage 2.5 mm (femur), 2 mm (tibia,
/// patella); tibial plateau 76 × 50 mm; menisci C-shaped rings 12–17 mm from each plateau
/// centre, open towards the notch; patella anterior; fibular head posterolateral.
/// Returns the label (standard numbering) at a point.
pub fn simple_knee_label(p: &Vector3<f64>) -> u8 {
    let labels = standard_labels();
    let l = |t: Tissue| labels[&t] as u8;
    let condyle = |x: f64| Vector3::new(x, 0.0, 0.0);
    let (med, lat) = (condyle(-21.0), condyle(21.0));
    let in_femur = (p - med).norm() <= 20.0
        || (p - lat).norm() <= 20.0
        || in_ellipsoid(
            p,
            Vector3::new(0.0, -2.0, 14.0),
            Vector3::new(38.0, 20.0, 22.0),
        )
        || (p.z >= 10.0 && p.z <= 75.0 && Vector3::new(p.x, p.y, 0.0).norm() <= 13.0);
    if in_femur {
        return l(Tissue::Femur);
    }
    let tibia_top = -25.5;
    let in_tibia = (p.z <= tibia_top
        && p.z >= -45.0
        && in_ellipsoid(
            &Vector3::new(p.x, p.y, 0.0),
            Vector3::zeros(),
            Vector3::new(38.0, 25.0, 1.0),
        ))
        || (p.z < -45.0
            && p.z >= -85.0
            && Vector3::new(p.x, p.y + 2.0, 0.0).norm() <= 14.0 + (p.z + 85.0).max(0.0) * 0.3);
    if in_tibia {
        return l(Tissue::Tibia);
    }
    let in_fibula = {
        let axis = Vector3::new(p.x - 33.0, p.y + 14.0, 0.0).norm();
        (p.z < -40.0 && p.z >= -85.0 && axis <= 6.0)
            || (Vector3::new(p.x - 33.0, p.y + 14.0, p.z + 42.0).norm() <= 8.5)
    };
    if in_fibula {
        return l(Tissue::Fibula);
    }
    let patella_c = Vector3::new(0.0, 40.0, 12.0);
    if in_ellipsoid(p, patella_c, Vector3::new(20.0, 8.0, 18.0)) {
        return l(Tissue::Patella);
    }
    if p.y < patella_c.y && in_ellipsoid(p, patella_c, Vector3::new(21.0, 10.0, 19.0)) {
        return l(Tissue::PatellarCartilage);
    }
    let near_condyle = |c: Vector3<f64>| (p - c).norm() <= 22.5 && p.z <= 4.0;
    if near_condyle(med) || near_condyle(lat) {
        return l(Tissue::FemoralCartilage);
    }
    for (x, cartilage, meniscus, open_sign) in [
        (
            -20.0,
            Tissue::MedialTibialCartilage,
            Tissue::MedialMeniscus,
            1.0,
        ),
        (
            20.0,
            Tissue::LateralTibialCartilage,
            Tissue::LateralMeniscus,
            -1.0,
        ),
    ] {
        let r = Vector3::new(p.x - x, p.y, 0.0);
        let ring = r.norm();
        if p.z > tibia_top && p.z <= tibia_top + 2.0 && ring <= 13.0 {
            return l(cartilage);
        }
        // Wedge: 0 mm high at the inner radius, 5 mm at the outer; open towards the notch.
        let towards_notch = open_sign * r.x / ring.max(1e-9) > 0.6;
        let height = (ring - 13.0) / 4.0 * 5.0;
        if (13.0..=17.0).contains(&ring)
            && !towards_notch
            && p.z > tibia_top
            && p.z <= tibia_top + height.max(0.0)
        {
            return l(meniscus);
        }
    }
    0
}

/// The simple knee voxelised for `side` at `spacing_mm`, in a scanner frame whose axes are
/// the anatomical ones (mirrored in x for a left knee so that lateral stays lateral).
pub fn simple_knee(side: Side, spacing_mm: f64) -> Volume<u8> {
    let mirror = side == Side::Left;
    let lo = Vector3::new(-48.0, -32.0, -82.0);
    let hi = Vector3::new(48.0, 52.0, 60.0);
    let (dims, affine) = grid(lo, hi, [spacing_mm; 3], Rotation3::identity(), false);
    voxelize(dims, affine, |p| {
        let anatomical = if mirror {
            Vector3::new(-p.x, p.y, p.z)
        } else {
            p.coords
        };
        simple_knee_label(&anatomical)
    })
}

/// Write a specimen directory: `labels.nii.gz` and a `pipeline.toml` pointing at it.
pub fn write_specimen(
    dir: &Path,
    name: &str,
    side: Side,
    labels: &Volume<u8>,
) -> std::io::Result<()> {
    crate::io::nifti::write_label_volume(&dir.join("labels.nii.gz"), labels)?;
    let side_name = match side {
        Side::Left => "left",
        Side::Right => "right",
    };
    let mut text = format!(
        "[specimen]\nname = \"{name}\"\nside = \"{side_name}\"\n\n[input]\nlabels = \"labels.nii.gz\"\n\n[input.tissues]\n"
    );
    for (tissue, label) in standard_labels() {
        text.push_str(&format!("{tissue} = {label}\n"));
    }
    crate::io::atomic::write_bytes(&dir.join("pipeline.toml"), text.as_bytes())
}
