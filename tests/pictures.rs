//! The QC slice overlay: the surface's red contour runs along the edge of its mask.

mod common;

use kneeprep::phantom;
use kneeprep::report::slices::{slice_overlay, TISSUE};
use kneeprep::surface::Segmentation;
use kneeprep::tissue::Tissue;
use nalgebra::{Matrix3, Point3, Vector3};

#[test]
fn the_contour_of_a_sphere_lies_on_its_mask_boundary() {
    let affine = kneeprep::volume::affine(
        &Matrix3::from_diagonal(&Vector3::new(0.5, 0.6, 0.7)),
        &Vector3::new(3.0, -2.0, 1.0),
    );
    let labels = phantom::voxelize([60, 50, 44], affine, |p| {
        u8::from((p - Point3::new(18.0, 13.0, 16.0)).norm() <= 10.0)
    });
    let surface = common::single_surface(&labels, Tissue::Femur);
    let segmentation = Segmentation::from_labels(
        &labels,
        &std::collections::BTreeMap::from([(Tissue::Femur, 1)]),
    )
    .unwrap();
    let image = slice_overlay(&segmentation, 0, &surface.mesh);
    let red = image::Rgb([214, 39, 40]);
    let (w, h) = image.dimensions();
    let zoom = 5i64; // 320 px / 60 voxels
    let (mut red_pixels, mut off_edge) = (0, 0);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            if *image.get_pixel(x as u32, y as u32) != red {
                continue;
            }
            red_pixels += 1;
            // Within one voxel (zoom px) there must be mask and non-mask (ignoring red).
            let (mut inside, mut outside) = (false, false);
            for dy in -zoom..=zoom {
                for dx in -zoom..=zoom {
                    let (px, py) = (x + dx, y + dy);
                    if px < 0 || py < 0 || px >= w as i64 || py >= h as i64 {
                        continue;
                    }
                    let c = *image.get_pixel(px as u32, py as u32);
                    if c == TISSUE {
                        inside = true;
                    } else if c != red {
                        outside = true;
                    }
                }
            }
            if !(inside && outside) {
                off_edge += 1;
            }
        }
    }
    eprintln!("{red_pixels} contour pixels, {off_edge} more than a voxel from the mask's edge");
    assert!(red_pixels > 500, "the three contours are drawn");
    assert_eq!(off_edge, 0);
    // The band above the slices holds their text (black, anti-aliased), and no slice.
    let written = (0..w)
        .flat_map(|x| (0..60).map(move |y| (x, y)))
        .filter(|&(x, y)| {
            let c = image.get_pixel(x, y).0;
            c[0] < 100 && c[0] == c[1] && c[1] == c[2] && *image.get_pixel(x, y) != TISSUE
        })
        .count();
    assert!(written > 300, "{written} text pixels above the slices");
    // Not blank: the mask shows.
    let dark = image.pixels().filter(|p| **p == TISSUE).count();
    assert!(dark > 3 * 2000);
}

/// The columns (x) of `image` with text ink — dark grey, not the tissue's colour — in the
/// rows `rows`.
fn inked_columns(image: &image::RgbImage, rows: std::ops::Range<u32>) -> Vec<u32> {
    (0..image.width())
        .filter(|&x| {
            rows.clone().any(|y| {
                let c = image.get_pixel(x, y).0;
                c[0] < 160 && c[0] == c[1] && c[1] == c[2] && *image.get_pixel(x, y) != TISSUE
            })
        })
        .collect()
}

/// The text above the slices stays inside the picture and each slice's label clear of the
/// next one's, however small the map: a map 6 voxels across once gave a 328 px picture under
/// a 428 px line of text, and a slice 6 voxels wide a label three times its width.
#[test]
fn the_text_above_the_slices_fits_however_small_the_map() {
    let affine = kneeprep::volume::affine(&Matrix3::identity(), &Vector3::zeros());
    for dims in [[6, 6, 6], [60, 6, 60]] {
        let labels = phantom::voxelize(dims, affine, |p| {
            u8::from((1.5..4.5).contains(&p.y) && (1.5..4.5).contains(&p.x.min(p.z)))
        });
        let segmentation = Segmentation::from_labels(
            &labels,
            &std::collections::BTreeMap::from([(Tissue::Femur, 1)]),
        )
        .unwrap();
        let image = slice_overlay(&segmentation, 0, &kneeprep::mesh::TriMesh::default());
        let heading = inked_columns(&image, 0..40);
        assert!(
            heading.last().is_some_and(|&x| x + 5 < image.width()),
            "{dims:?}: the heading reaches column {:?} of {}",
            heading.last(),
            image.width()
        );
        // The labels' row: three runs of ink, apart by more than a word's space.
        let labels_row = inked_columns(&image, 42..62);
        let runs = 1 + labels_row.windows(2).filter(|p| p[1] - p[0] > 8).count();
        assert_eq!(runs, 3, "{dims:?}: {labels_row:?}");
        assert!(labels_row.last().is_some_and(|&x| x + 5 < image.width()));
    }
}
