//! The wrap closes narrow gaps, keeps wide ones, fills cavities and drops specks — checked on
//! the final surfaces and on what the report says.

mod common;

use kneeprep::mesh::measure;
use kneeprep::phantom;
use kneeprep::surface::TissueSurface;
use kneeprep::tissue::Tissue;
use nalgebra::{Matrix3, Point3, Vector3};

fn extract(
    spacing: f64,
    dims: [usize; 3],
    inside: impl Fn(&Point3<f64>) -> bool + Sync,
) -> TissueSurface {
    let affine =
        kneeprep::volume::affine(&Matrix3::from_diagonal_element(spacing), &Vector3::zeros());
    let labels = phantom::voxelize(dims, affine, |p| u8::from(inside(p)));
    common::single_surface(&labels, Tissue::Tibia)
}

/// A 20 × 20 × 20 mm block with a slot of `width` mm cut 10 mm deep into its top. Every face
/// lies midway between voxel centres (0.25 mm grid), so the voxelised shape is exact.
fn slotted_block(width: f64) -> TissueSurface {
    extract(0.25, [100, 100, 100], move |p| {
        let side = |v: f64| (2.625..22.625).contains(&v);
        let in_block = side(p.x) && side(p.y) && side(p.z);
        let in_slot = (p.x - 12.625).abs() < width / 2.0 && p.z > 12.625;
        in_block && !in_slot
    })
}

#[test]
fn a_2mm_slot_is_closed_and_a_5mm_slot_is_not() {
    let block = 20.0f64.powi(3);
    let narrow = slotted_block(2.0);
    let v = measure::signed_volume(&narrow.mesh);
    assert!(
        (v - block).abs() / block < 0.01,
        "2 mm slot: volume {v:.0} mm³, expected the full block {block:.0}"
    );
    assert!(narrow.report.wrap.closing_voxels_added > 0);

    // The 1.5 mm closing ball cannot reach the slot's two inner corners, and rounds them:
    // (1 − π/4) r² of section each, along the 20 mm slot.
    let wide = slotted_block(5.0);
    let v = measure::signed_volume(&wide.mesh);
    let rounding = 2.0 * (1.0 - std::f64::consts::FRAC_PI_4) * 1.5 * 1.5 * 20.0;
    let expected = block - 5.0 * 20.0 * 10.0 + rounding;
    assert!(
        (v - expected).abs() / expected < 0.005,
        "5 mm slot: volume {v:.0} mm³, expected {expected:.0}"
    );
}

#[test]
fn a_cavity_is_filled_and_reported() {
    let s = extract(0.5, [50, 50, 50], |p| {
        let d = (p - Point3::new(12.5, 12.5, 12.5)).norm();
        d <= 10.0 && d > 5.0
    });
    assert!(
        s.report.wrap.cavity_voxels_filled > 3000,
        "{:?}",
        s.report.wrap
    );
    let v = measure::signed_volume(&s.mesh);
    let full = 4.0 / 3.0 * std::f64::consts::PI * 1000.0;
    assert!(
        (v - full).abs() / full < 0.015,
        "volume {v:.0}, expected the full ball {full:.0}"
    );
}

#[test]
fn a_0p3mm_speck_is_dropped_and_reported() {
    // A 4 mm ball and, 5 mm away, a speck of 3 × 3 × 3 voxels of 0.1 mm.
    let s = extract(0.1, [120, 60, 60], |p| {
        let ball = (p - Point3::new(3.0, 3.0, 3.0)).norm() <= 2.0;
        let speck =
            (p.x - 9.0).abs() < 0.15 && (p.y - 3.0).abs() < 0.15 && (p.z - 3.0).abs() < 0.15;
        ball || speck
    });
    assert_eq!(s.report.wrap.islands_removed, 1, "{:?}", s.report.wrap);
    assert_eq!(s.report.wrap.island_voxels_removed, 27);
    let [_, hi] = measure::bounds(&s.mesh).unwrap();
    assert!(
        hi.x < 5.5,
        "the speck must be gone from the surface (max x {})",
        hi.x
    );
}

/// Two separate balls of one tissue: keeping only the larger would drop 39 % of it, so
/// the stage refuses and says which option keeps both; with the tissue listed in
/// `multi_component_tissues` both pieces come out.
#[test]
fn a_tissue_in_two_large_pieces_is_an_error_unless_it_may_have_several() {
    use kneeprep::surface::{extract_surfaces, wrap::WrapOptions, Segmentation, SurfaceOptions};
    let affine = kneeprep::volume::affine(&Matrix3::from_diagonal_element(0.25), &Vector3::zeros());
    let labels = phantom::voxelize([80, 40, 40], affine, |p| {
        let larger = (p - Point3::new(5.0, 5.0, 5.0)).norm() <= 2.2;
        let smaller = (p - Point3::new(14.0, 5.0, 5.0)).norm() <= 1.9;
        u8::from(larger || smaller)
    });
    let segmentation = Segmentation::from_labels(
        &labels,
        &std::collections::BTreeMap::from([(Tissue::FemoralCartilage, 1)]),
    )
    .unwrap();
    let run = |options: &SurfaceOptions| {
        extract_surfaces(&segmentation, &WrapOptions::default(), options, &|_| {})
    };
    let error = run(&SurfaceOptions::default()).unwrap_err();
    let message = error.to_string();
    for needed in [
        "femoral_cartilage",
        "1 other piece",
        "multi_component_tissues",
    ] {
        assert!(message.contains(needed), "{needed:?} in {message}");
    }
    // The smaller ball's share: 1.9³ / (1.9³ + 2.2³) = 39.2 %, within 1 % on the 0.25 mm grid.
    let kneeprep::surface::SurfaceError::PiecesDropped {
        dropped_percent, ..
    } = error
    else {
        panic!("{message}");
    };
    let share = 100.0 * 1.9f64.powi(3) / (1.9f64.powi(3) + 2.2f64.powi(3));
    assert!(
        (dropped_percent - share).abs() < 1.0,
        "{dropped_percent} vs {share}"
    );
    let kept = run(&SurfaceOptions {
        multi_component_tissues: vec![Tissue::FemoralCartilage],
        ..Default::default()
    })
    .unwrap()
    .remove(0);
    let [lo, hi] = measure::bounds(&kept.mesh).unwrap();
    assert!(
        lo.x < 3.0 && hi.x > 15.5,
        "both balls: x from {} to {}",
        lo.x,
        hi.x
    );
}
