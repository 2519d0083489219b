//! Analytic shapes voxelised on isotropic, anisotropic, oblique and mirrored grids: the
//! surfaces must be closed, outward and measure what the shape measures.
//!
//! Tolerances: a shape voxelised at spacing h carries a voxelisation error in volume of about
//! (area × h) / √(voxels on the surface) — well under 1 % here — plus the bias of the
//! σ = 0.5-voxel anti-aliasing blur, which moves a surface of curvature κ by ≈ σ²κ/2
//! (< 0.02 mm for these radii). Volume: 1.5 %. Area: the raw isosurface of a voxelised shape
//! keeps part of the voxel staircase, which adds area but no volume: measured +3.5 % at
//! 0.5 mm isotropic and up to +7.6 % with 0.7 mm slices, so 8 %. Smoothing removes it later.

mod common;

use std::f64::consts::PI;

use kneeprep::mesh::{measure, topology};
use kneeprep::phantom;
use kneeprep::surface::{extract_surfaces, wrap::WrapOptions, Segmentation, SurfaceOptions};
use kneeprep::tissue::Tissue;
use kneeprep::volume::Volume;
use nalgebra::{Point3, Rotation3, Vector3};

struct Case {
    name: &'static str,
    spacing: [f64; 3],
    rotation: Rotation3<f64>,
    mirror: bool,
}

fn cases() -> Vec<Case> {
    let oblique = Rotation3::from_euler_angles(0.3, -0.2, 0.5);
    vec![
        Case {
            name: "isotropic",
            spacing: [0.5; 3],
            rotation: Rotation3::identity(),
            mirror: false,
        },
        Case {
            name: "anisotropic",
            spacing: [0.4, 0.5, 0.7],
            rotation: Rotation3::identity(),
            mirror: false,
        },
        Case {
            name: "oblique anisotropic",
            spacing: [0.365, 0.365, 0.7],
            rotation: oblique,
            mirror: false,
        },
        Case {
            name: "oblique mirrored",
            spacing: [0.365, 0.365, 0.7],
            rotation: oblique,
            mirror: true,
        },
    ]
}

/// Voxelise `inside` (a test in the shape's own frame, centred at the origin) on the case's
/// grid, shifted away from the scanner origin, and extract its surface.
fn surface_of(
    case: &Case,
    half_extent: f64,
    inside: impl Fn(&Vector3<f64>) -> bool + Sync,
) -> kneeprep::mesh::TriMesh {
    let centre = Vector3::new(31.0, -17.0, 45.0);
    let lo = Vector3::repeat(-half_extent);
    let hi = Vector3::repeat(half_extent);
    let (dims, mut affine) = phantom::grid(lo, hi, case.spacing, case.rotation, case.mirror);
    let shifted = affine.fixed_view::<3, 1>(0, 3) + case.rotation * centre;
    affine.fixed_view_mut::<3, 1>(0, 3).copy_from(&shifted);
    let labels: Volume<u8> = phantom::voxelize(dims, affine, |p| {
        u8::from(inside(
            &(case.rotation.inverse() * (p.coords - case.rotation * centre)),
        ))
    });
    common::single_surface(&labels, Tissue::Femur).mesh
}

fn assert_shape(case: &Case, what: &str, mesh: &kneeprep::mesh::TriMesh, volume: f64, area: f64) {
    let check = topology::check(mesh);
    assert!(
        check.is_closed_manifold(),
        "{what} {}: {check:?}",
        case.name
    );
    assert_eq!(check.components, 1, "{what} {}", case.name);
    let v = measure::signed_volume(mesh);
    let a = measure::area(mesh);
    let dv = (v - volume) / volume * 100.0;
    let da = (a - area) / area * 100.0;
    eprintln!(
        "{what:>10} {:<20} volume {dv:+.2} %  area {da:+.2} %",
        case.name
    );
    assert!(v > 0.0, "{what} {}: inward", case.name);
    assert!(
        dv.abs() < 1.5,
        "{what} {}: volume off by {dv:.2} %",
        case.name
    );
    assert!(
        da.abs() < 8.0,
        "{what} {}: area off by {da:.2} %",
        case.name
    );
}

#[test]
fn sphere() {
    let r = 10.0;
    for case in cases() {
        let mesh = surface_of(&case, 13.0, |p| p.norm() <= r);
        assert_shape(
            &case,
            "sphere",
            &mesh,
            4.0 / 3.0 * PI * r.powi(3),
            4.0 * PI * r * r,
        );
    }
}

/// Area of an ellipsoid by Knud Thomsen's formula (error < 1.1 %; here, with axes this close,
/// far less — checked against numerical quadrature at 0.05 %).
fn ellipsoid_area(a: f64, b: f64, c: f64) -> f64 {
    let p = 1.6075;
    4.0 * PI * (((a * b).powf(p) + (a * c).powf(p) + (b * c).powf(p)) / 3.0).powf(1.0 / p)
}

#[test]
fn ellipsoid() {
    let (a, b, c) = (12.0, 9.0, 7.0);
    for case in cases() {
        let mesh = surface_of(&case, 15.0, |p| {
            (p.x / a).powi(2) + (p.y / b).powi(2) + (p.z / c).powi(2) <= 1.0
        });
        assert_shape(
            &case,
            "ellipsoid",
            &mesh,
            4.0 / 3.0 * PI * a * b * c,
            ellipsoid_area(a, b, c),
        );
    }
}

/// A spherical cup 2.5 mm thick cut by the plane z = z0, like cartilage on a condyle. The
/// plane lies midway between voxel centres of both axis-aligned grids (0.5 and 0.7 mm in z).
#[test]
fn hollow_cup() {
    let (outer, inner, z0) = (12.0, 9.5, 0.75);
    // Volume and curved area of the part of a ball of radius r below z = z0.
    let segment = |r: f64| {
        let h = r + z0;
        (PI * h * h * (3.0 * r - h) / 3.0, 2.0 * PI * r * h)
    };
    let ((vo, ao), (vi, ai)) = (segment(outer), segment(inner));
    for case in cases() {
        let mesh = surface_of(&case, 15.0, |p| {
            p.z <= z0 && p.norm() <= outer && p.norm() > inner
        });
        let ring = PI * (outer * outer - inner * inner);
        assert_shape(&case, "cup", &mesh, vo - vi, ao + ai + ring);
    }
}

#[test]
fn sphere_with_cavity_is_filled() {
    let case = &cases()[2];
    let mesh = surface_of(case, 13.0, |p| p.norm() <= 10.0 && p.norm() > 6.0);
    assert_shape(
        case,
        "filled",
        &mesh,
        4.0 / 3.0 * PI * 1000.0,
        4.0 * PI * 100.0,
    );
}

#[test]
fn disjoint_touching_tissues_do_not_interpenetrate() {
    // A ball of "bone" under a cap of "cartilage" sharing its boundary.
    let dims = [60, 60, 60];
    let affine = kneeprep::volume::affine(
        &nalgebra::Matrix3::from_diagonal_element(0.5),
        &Vector3::zeros(),
    );
    let centre = Point3::new(15.0, 15.0, 15.0);
    let labels = phantom::voxelize(dims, affine, |p| {
        let d = (p - centre).norm();
        if d <= 9.0 {
            1
        } else if d <= 11.5 && p.z < 15.0 {
            2
        } else {
            0
        }
    });
    let segmentation = Segmentation {
        dims,
        scanner_from_voxel: affine,
        tissues: vec![Tissue::Femur, Tissue::FemoralCartilage],
        membership: labels
            .data
            .iter()
            .map(|&l| if l == 0 { 0 } else { 1u16 << (l - 1) })
            .collect(),
        labels: vec![Some(1), Some(2)],
    };
    let s = extract_surfaces(
        &segmentation,
        &WrapOptions::default(),
        &SurfaceOptions::default(),
        &|_| {},
    )
    .unwrap();
    // Cartilage vertices inside the bone: none deeper than a quarter voxel (0.125 mm).
    let bone = kneeprep::mesh::distance::DistanceField::new(&s[0].mesh).unwrap();
    let deepest = bone.max_penetration(&s[1].mesh, 1.0);
    assert_eq!(
        s[0].report.wrap.shared_voxels + s[1].report.wrap.shared_voxels,
        0
    );
    eprintln!("deepest cartilage vertex inside bone: {deepest:.4} mm");
    assert!(deepest < 0.125, "cartilage penetrates bone by {deepest} mm");
}
