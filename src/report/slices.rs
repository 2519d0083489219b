//! `qc/<tissue>_slices.png`: three slices of the label map through a tissue's centre — one
//! across each voxel axis — with the tissue's voxels dark grey, other tissues' light grey, and
//! the tissue's surface cut by the same plane drawn in red over them. A surface that follows
//! its mask runs along the edge of the dark region. The picture says so above the slices,
//! and names each slice's voxel plane and the axes across and up it.

use image::{Rgb, RgbImage};
use nalgebra::{Point3, Vector3};

use crate::geometry::section::{section, Plane};
use crate::io::picture;
use crate::mesh::TriMesh;
use crate::surface::Segmentation;

/// The tissue's own voxels.
pub const TISSUE: Rgb<u8> = Rgb([90, 90, 90]);
/// Other tissues' voxels.
pub const OTHER: Rgb<u8> = Rgb([215, 215, 215]);

/// Pixels per voxel so that the longest slice side is about 320 px.
fn zoom(extent: usize) -> u32 {
    ((320 / extent.max(1)) as u32).clamp(1, 16)
}

/// The picture for tissue number `n` of `segmentation` and its `mesh` (scanner mm).
pub fn slice_overlay(segmentation: &Segmentation, n: usize, mesh: &TriMesh) -> RgbImage {
    let bit = 1u16 << n;
    let [nx, ny, nz] = segmentation.dims;
    let index = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    // The tissue's centre in voxels.
    let (mut sum, mut count) = (Vector3::zeros(), 0.0);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if segmentation.membership[index(i, j, k)] & bit != 0 {
                    sum += Vector3::new(i as f64, j as f64, k as f64);
                    count += 1.0;
                }
            }
        }
    }
    let centre = if count > 0.0 {
        sum / count
    } else {
        Vector3::new(nx as f64, ny as f64, nz as f64) / 2.0
    };
    let scanner_from_voxel = segmentation.scanner_from_voxel;
    let voxel_from_scanner = scanner_from_voxel
        .try_inverse()
        .unwrap_or_else(nalgebra::Matrix4::identity);
    // Each panel: the fixed axis, and the two axes across (columns, rows).
    let panels = [(0usize, 1usize, 2usize), (1, 0, 2), (2, 0, 1)];
    let zooms: Vec<u32> = panels
        .iter()
        .map(|&(_, u, v)| zoom(segmentation.dims[u].max(segmentation.dims[v])))
        .collect();
    let axis = ["i", "j", "k"];
    let layers: Vec<usize> = panels
        .iter()
        .map(|&(fixed, _, _)| (centre[fixed].round() as usize).min(segmentation.dims[fixed] - 1))
        .collect();
    let labels: Vec<String> = panels
        .iter()
        .zip(&layers)
        .map(|(&(fixed, u, v), layer)| {
            format!(
                "{} = {layer} ({} across, {} up)",
                axis[fixed], axis[u], axis[v]
            )
        })
        .collect();
    // Each slice's slot is as wide as the slice or its label, whichever is wider, and the
    // picture as wide as its slots or its heading: no text runs past the edge or into the
    // next slice's.
    let slots: Vec<u32> = panels
        .iter()
        .zip(&zooms)
        .zip(&labels)
        .map(|((&(_, u, _), z), label)| {
            (segmentation.dims[u] as u32 * z).max(super::baseline_text::width_px(label, LABEL_PX))
        })
        .collect();
    let tissue = segmentation.tissues.get(n).map_or("tissue", |t| t.name());
    let heading = [
        (
            format!("the {} through its centre", tissue.replace('_', " ")),
            13,
        ),
        (
            "dark grey: its voxels; light grey: other tissues'; red: its surface's section".into(),
            LABEL_PX,
        ),
    ];
    let heading_px = heading
        .iter()
        .map(|(text, px)| super::baseline_text::width_px(text, *px))
        .max()
        .unwrap_or(0);
    let width = (slots.iter().map(|w| w + 10).sum::<u32>() + 10).max(heading_px + 20);
    let height: u32 = panels
        .iter()
        .zip(&zooms)
        .map(|(&(_, _, v), z)| segmentation.dims[v] as u32 * z)
        .max()
        .unwrap_or(1)
        + TOP_PX
        + 10;
    let mut image = RgbImage::from_pixel(width, height, picture::WHITE);
    let mut lines: Vec<(String, (i32, i32), u32)> = heading
        .into_iter()
        .zip([6, 24])
        .map(|((text, px), top)| (text, (10, top), px))
        .collect();
    let mut left = 10u32;
    for (k, (&(fixed, u, v), &z)) in panels.iter().zip(&zooms).enumerate() {
        let layer = layers[k];
        let (nu, nv) = (segmentation.dims[u], segmentation.dims[v]);
        for b in 0..nv {
            for a in 0..nu {
                let mut c = [0usize; 3];
                c[fixed] = layer;
                c[u] = a;
                c[v] = b;
                let m = segmentation.membership[index(c[0], c[1], c[2])];
                let colour = if m & bit != 0 {
                    TISSUE
                } else if m != 0 {
                    OTHER
                } else {
                    continue;
                };
                for dy in 0..z {
                    for dx in 0..z {
                        // Rows grow downwards; voxel index v grows upwards in the picture.
                        let (px, py) = (
                            left + a as u32 * z + dx,
                            TOP_PX + (nv - 1 - b) as u32 * z + dy,
                        );
                        image.put_pixel(px, py, colour);
                    }
                }
            }
        }
        // The voxel plane `fixed = layer`, in scanner mm.
        let mut at = Point3::new(centre.x, centre.y, centre.z);
        at[fixed] = layer as f64;
        let origin = scanner_from_voxel.transform_point(&at);
        let linear = scanner_from_voxel.fixed_view::<3, 3>(0, 0).into_owned();
        let normal = linear
            .try_inverse()
            .map(|inv| inv.transpose().column(fixed).into_owned())
            .unwrap_or_else(Vector3::z);
        let plane = Plane::new(origin, normal);
        for lap in section(mesh, &plane) {
            let pixels: Vec<(f64, f64)> = lap
                .points
                .iter()
                .chain(lap.points.first())
                .map(|q| {
                    let p = voxel_from_scanner.transform_point(&plane.lift(q));
                    // Voxel centres sit at the middle of their z × z pixel block.
                    (
                        f64::from(left) + (p[u] + 0.5) * f64::from(z),
                        f64::from(TOP_PX) + (nv as f64 - 0.5 - p[v]) * f64::from(z),
                    )
                })
                .collect();
            draw_polyline(&mut image, &pixels, picture::RED);
        }
        lines.push((labels[k].clone(), (left as i32, 44), LABEL_PX));
        left += slots[k] + 10;
    }
    super::baseline_text::write_onto(&mut image, &lines);
    image
}

/// The band above the slices for the picture's text (px).
const TOP_PX: u32 = 64;

/// The size (px) of the key and of the slices' labels.
const LABEL_PX: u32 = 12;

fn draw_polyline(image: &mut RgbImage, points: &[(f64, f64)], colour: Rgb<u8>) {
    for w in points.windows(2) {
        let steps = ((w[1].0 - w[0].0).abs().max((w[1].1 - w[0].1).abs()).ceil() as usize).max(1);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (
                w[0].0 + (w[1].0 - w[0].0) * t,
                w[0].1 + (w[1].1 - w[0].1) * t,
            );
            if x >= 0.0 && y >= 0.0 && (x as u32) < image.width() && (y as u32) < image.height() {
                image.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}
