//! "Wrap" (Mimics) in voxel space: one closed, cavity-free shell per tissue.
//!
//! The steps, in order, on a boolean mask cropped to the tissue with padding:
//! 1. **Islands**: face-connected components whose extent along every axis is below
//!    `smallest_detail_mm` are dropped (details the protocol's wrap cannot resolve).
//! 2. **Gap closing**: a morphological closing (dilation, then erosion) with a ball of radius
//!    `gap_closing_mm / 2`, so that gaps narrower than `gap_closing_mm` — which the ball cannot
//!    enter — are bridged, while convex shape is kept exactly (closing only adds). Both passes use
//!    the exact Euclidean distance transform, so the ball is exact at any voxel spacing.
//!    A voxel that the segmentation gives to another tissue is never claimed.
//! 3. **Cavities**: background not connected to the box border is filled.
//! 4. **Components**: only the largest face-connected component is kept, unless the tissue
//!    may have several (e.g. a tibial cartilage label holding both plates); the surface stage
//!    refuses a tissue whose other pieces hold more than
//!    [`super::MAX_DROPPED_PERCENT`] of it.
//!
//! Shrink-wrapping a mesh would do the same for gaps but can leave self-touching surfaces;
//! working in voxels keeps the later isosurface manifold by construction.

use serde::{Deserialize, Serialize};

use super::distance_transform::squared_distance;

/// Options of the wrap step. Defaults are the protocol's Mimics settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WrapOptions {
    /// Gaps narrower than this (mm) are closed. Default 3.0 (protocol: gap-closing distance).
    pub gap_closing_mm: f64,
    /// Islands smaller than this along every axis (mm) are dropped. Default 0.5 (protocol:
    /// smallest detail).
    pub smallest_detail_mm: f64,
    /// Fill enclosed cavities. Default true.
    pub fill_cavities: bool,
}

impl Default for WrapOptions {
    fn default() -> Self {
        Self {
            gap_closing_mm: 3.0,
            smallest_detail_mm: 0.5,
            fill_cavities: true,
        }
    }
}

/// What the wrap changed, in voxels of the input grid.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct WrapReport {
    pub islands_removed: usize,
    pub island_voxels_removed: usize,
    pub closing_voxels_added: usize,
    /// Voxels the closing would have added but that belong to another tissue.
    pub closing_voxels_refused: usize,
    pub cavity_voxels_filled: usize,
    pub components_removed: usize,
    pub component_voxels_removed: usize,
    pub voxels_after: usize,
    /// Voxels of the result that the segmentation gives to another tissue (from cavity
    /// filling, or overlapping input masks). Where this is 0 the surfaces cannot interpenetrate.
    pub shared_voxels: usize,
}

/// A boolean grid cropped from the segmentation (layout as in [`crate::volume`]).
pub struct MaskBox<'a> {
    pub dims: [usize; 3],
    pub spacing_mm: [f64; 3],
    /// The tissue.
    pub mask: &'a [bool],
    /// Voxels that belong to other tissues.
    pub others: &'a [bool],
}

/// Face-connected components of `mask`: per-voxel label (0 = background, 1.. = component)
/// and, per component, its voxel count and bounding-box extent in voxels.
pub fn components(mask: &[bool], dims: [usize; 3]) -> (Vec<u32>, Vec<(usize, [usize; 3])>) {
    let [nx, ny, _] = dims;
    let mut label = vec![0u32; mask.len()];
    let mut info = Vec::new();
    let mut stack = Vec::new();
    for seed in 0..mask.len() {
        if !mask[seed] || label[seed] != 0 {
            continue;
        }
        let id = info.len() as u32 + 1;
        label[seed] = id;
        stack.push(seed);
        let (mut count, mut lo, mut hi) = (0usize, [usize::MAX; 3], [0usize; 3]);
        while let Some(v) = stack.pop() {
            count += 1;
            let c = [v % nx, (v / nx) % ny, v / (nx * ny)];
            for a in 0..3 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
            for n in face_neighbours(v, dims) {
                if mask[n] && label[n] == 0 {
                    label[n] = id;
                    stack.push(n);
                }
            }
        }
        info.push((count, [0, 1, 2].map(|a| hi[a] - lo[a] + 1)));
    }
    (label, info)
}

/// The up to six voxels sharing a face with voxel `v`.
fn face_neighbours(v: usize, [nx, ny, nz]: [usize; 3]) -> impl Iterator<Item = usize> {
    let c = [v % nx, (v / nx) % ny, v / (nx * ny)];
    [
        (c[0] > 0).then(|| v - 1),
        (c[0] + 1 < nx).then(|| v + 1),
        (c[1] > 0).then(|| v - nx),
        (c[1] + 1 < ny).then(|| v + nx),
        (c[2] > 0).then(|| v - nx * ny),
        (c[2] + 1 < nz).then(|| v + nx * ny),
    ]
    .into_iter()
    .flatten()
}

/// Background voxels face-connected to the box border.
fn reachable_from_border(mask: &[bool], dims: [usize; 3]) -> Vec<bool> {
    let [nx, ny, nz] = dims;
    let mut reached = vec![false; mask.len()];
    let mut stack = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let on_border =
                    i == 0 || j == 0 || k == 0 || i + 1 == nx || j + 1 == ny || k + 1 == nz;
                let v = i + nx * (j + ny * k);
                if on_border && !mask[v] && !reached[v] {
                    reached[v] = true;
                    stack.push(v);
                }
            }
        }
    }
    while let Some(v) = stack.pop() {
        for n in face_neighbours(v, dims) {
            if !mask[n] && !reached[n] {
                reached[n] = true;
                stack.push(n);
            }
        }
    }
    reached
}

/// Wrap one tissue's mask (see the module docs). Returns the new mask and what changed.
pub fn wrap(
    input: &MaskBox<'_>,
    options: &WrapOptions,
    keep_all_components: bool,
) -> (Vec<bool>, WrapReport) {
    let dims = input.dims;
    let mut report = WrapReport::default();
    let mut mask = input.mask.to_vec();

    // 1. Islands below the smallest detail.
    let (label, info) = components(&mask, dims);
    let is_island: Vec<bool> = info
        .iter()
        .map(|(_, extent)| {
            (0..3).all(|a| extent[a] as f64 * input.spacing_mm[a] < options.smallest_detail_mm)
        })
        .collect();
    for (v, m) in mask.iter_mut().enumerate() {
        if *m && is_island[label[v] as usize - 1] {
            *m = false;
            report.island_voxels_removed += 1;
        }
    }
    report.islands_removed = is_island.iter().filter(|&&i| i).count();

    // 2. Closing with a ball of radius gap / 2.
    let radius = options.gap_closing_mm / 2.0;
    if radius > 0.0 {
        let r2 = (radius * radius) as f32;
        let to_tissue = squared_distance(&mask, dims, input.spacing_mm);
        let outside_dilated: Vec<bool> = to_tissue.iter().map(|&d| d > r2).collect();
        let to_outside = squared_distance(&outside_dilated, dims, input.spacing_mm);
        for v in 0..mask.len() {
            if !mask[v] && to_outside[v] > r2 {
                if input.others[v] {
                    report.closing_voxels_refused += 1;
                } else {
                    mask[v] = true;
                    report.closing_voxels_added += 1;
                }
            }
        }
    }

    // 3. Cavities: background that the box border cannot reach.
    if options.fill_cavities {
        let outside = reachable_from_border(&mask, dims);
        for (m, &o) in mask.iter_mut().zip(&outside) {
            if !*m && !o {
                *m = true;
                report.cavity_voxels_filled += 1;
            }
        }
    }

    // 4. Largest component only. Closing and filling only merge components, so when one
    //    survived step 1 there is nothing to do.
    let survivors = is_island.iter().filter(|&&i| !i).count();
    if !keep_all_components && survivors > 1 {
        let (label, info) = components(&mask, dims);
        if let Some(largest) = (0..info.len()).max_by_key(|&c| (info[c].0, std::cmp::Reverse(c))) {
            for (v, m) in mask.iter_mut().enumerate() {
                if *m && label[v] as usize != largest + 1 {
                    *m = false;
                    report.component_voxels_removed += 1;
                }
            }
            report.components_removed = info.len() - 1;
        }
    }
    report.voxels_after = mask.iter().filter(|&&m| m).count();
    report.shared_voxels = mask
        .iter()
        .zip(input.others)
        .filter(|(&m, &o)| m && o)
        .count();
    (mask, report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> bool) -> Vec<bool> {
        let mut v = vec![false; dims.iter().product()];
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    v[i + dims[0] * (j + dims[1] * k)] = f(i, j, k);
                }
            }
        }
        v
    }

    /// Two slabs separated by a slit of `slit` voxels at 0.5 mm spacing.
    fn slit_closes(slit: usize) -> bool {
        let dims = [40, 20, 20];
        let lo = 10;
        let hi = lo + 8 + slit;
        let mask = boxed(dims, |i, j, k| {
            (5..15).contains(&j)
                && (5..15).contains(&k)
                && ((lo..lo + 8).contains(&i) || (hi..hi + 8).contains(&i))
        });
        let others = vec![false; mask.len()];
        let (out, _) = wrap(
            &MaskBox {
                dims,
                spacing_mm: [0.5; 3],
                mask: &mask,
                others: &others,
            },
            &WrapOptions::default(),
            true,
        );
        (lo + 8..hi).all(|i| out[i + 40 * (10 + 20 * 10)])
    }

    #[test]
    fn narrow_slit_closes_wide_does_not() {
        assert!(slit_closes(4), "a 2 mm slit must close");
        assert!(!slit_closes(10), "a 5 mm slit must stay open");
    }

    #[test]
    fn refuses_other_tissue_voxels() {
        let dims = [40, 20, 20];
        let mask = boxed(dims, |i, j, k| {
            (5..15).contains(&j)
                && (5..15).contains(&k)
                && ((10..18).contains(&i) || (22..30).contains(&i))
        });
        let others = boxed(dims, |i, _, _| (18..22).contains(&i));
        let (out, report) = wrap(
            &MaskBox {
                dims,
                spacing_mm: [0.5; 3],
                mask: &mask,
                others: &others,
            },
            &WrapOptions::default(),
            true,
        );
        assert!(report.closing_voxels_refused > 0);
        assert!(!out[20 + 40 * (10 + 20 * 10)]);
    }
}
