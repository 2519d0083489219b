//! Stage 1 — masks → closed surfaces (`kneeprep segment-to-mesh`).
//!
//! Per tissue: crop the mask with padding, [`wrap`] it, anti-alias it with a small
//! [`gaussian`] blur, extract the 0.5 isosurface by [`marching_cubes`], and map the vertices to
//! scanner millimetres. Padding outside the volume counts as background, so a bone cut by the
//! scan's edge gets a flat cap and a closed surface. A left–right flip in the affine
//! (negative determinant) reverses the winding, which is undone here.
//!
//! Neighbouring tissues: where two wrapped masks are disjoint, their blurred indicators sum to
//! at most 1, so no grid point is above 0.5 in both and the two surfaces can touch (they share
//! vertices' positions along common edges) but never cross. The wrap reports any voxel it gives
//! a tissue that the segmentation gave to another (`shared_voxels`), and the stage warns.

pub mod distance_transform;
pub mod gaussian;
pub mod marching_cubes;
pub mod resample;
pub mod wrap;

use nalgebra::{Matrix4, Point3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::mesh::{measure, topology, TriMesh};
use crate::tissue::Tissue;
use wrap::{MaskBox, WrapOptions, WrapReport};

/// Which tissues each voxel belongs to, on one grid.
#[derive(Debug, Clone)]
pub struct Segmentation {
    pub dims: [usize; 3],
    /// Voxel index → scanner mm.
    pub scanner_from_voxel: Matrix4<f64>,
    /// The tissues present, in output order; bit `n` of `membership` is `tissues[n]`.
    pub tissues: Vec<Tissue>,
    /// Per voxel, the set of tissues (bit mask); layout as in [`crate::volume`].
    pub membership: Vec<u16>,
    /// The label value of each tissue when the input was a label map.
    pub labels: Vec<Option<i32>>,
}

impl Segmentation {
    /// From a label volume and the label of each tissue. Fails with the first tissue whose
    /// label no voxel has.
    pub fn from_labels<T: Copy + Into<i64>>(
        volume: &crate::volume::Volume<T>,
        tissues: &std::collections::BTreeMap<Tissue, i32>,
    ) -> Result<Self, (Tissue, i32)> {
        let order: Vec<(Tissue, i32)> = tissues.iter().map(|(&t, &l)| (t, l)).collect();
        let mut counts = vec![0usize; order.len()];
        let membership: Vec<u16> = volume
            .data
            .iter()
            .map(|&label| {
                let label: i64 = label.into();
                match order.iter().position(|&(_, l)| i64::from(l) == label) {
                    Some(n) => {
                        counts[n] += 1;
                        1 << n
                    }
                    None => 0,
                }
            })
            .collect();
        if let Some(n) = counts.iter().position(|&c| c == 0) {
            return Err(order[n]);
        }
        Ok(Self {
            dims: volume.dims,
            scanner_from_voxel: volume.scanner_from_voxel,
            tissues: order.iter().map(|&(t, _)| t).collect(),
            membership,
            labels: order.iter().map(|&(_, l)| Some(l)).collect(),
        })
    }

    /// Length in mm of one voxel step along each index axis.
    pub fn spacing_mm(&self) -> [f64; 3] {
        self.volume_view().spacing_mm()
    }

    fn volume_view(&self) -> crate::volume::Volume<()> {
        crate::volume::Volume {
            dims: self.dims,
            data: Vec::new(),
            scanner_from_voxel: self.scanner_from_voxel,
        }
    }
}

/// Options of the surface stage (`[mesh]` and `[wrap]` in a pipeline file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfaceOptions {
    /// Format of the written STL files. Default `"ascii"`, as the protocol; `"binary"` is
    /// about five times smaller.
    pub stl: crate::io::stl::StlFormat,
    /// Gaussian σ (voxels, per axis) applied to each wrapped mask before the isosurface.
    /// Default 0.5: enough to remove the voxel staircase, small enough that a 2-voxel-thick
    /// sheet survives (its blurred peak stays above 0.5).
    pub presmooth_sigma_voxels: f64,
    /// Tissues that may consist of several pieces. Default `["tibial_cartilage"]`.
    pub multi_component_tissues: Vec<Tissue>,
    /// The spacing (mm) of the grid the isosurface is extracted on, the same along every axis:
    /// the blurred mask is resampled onto it (trilinear), and `presmooth_sigma_voxels` counts
    /// its steps. Coarser, it gives fewer, larger triangles of the same regular shapes (the
    /// contact's cost grows with their number). Default 0: the mask's own voxel grid.
    pub grid_mm: f64,
}

impl Default for SurfaceOptions {
    fn default() -> Self {
        Self {
            stl: crate::io::stl::StlFormat::Ascii,
            presmooth_sigma_voxels: 0.5,
            multi_component_tissues: vec![Tissue::TibialCartilage],
            grid_mm: 0.0,
        }
    }
}

/// One tissue's surface and what was measured on the way.
#[derive(Debug, Clone)]
pub struct TissueSurface {
    pub tissue: Tissue,
    /// Closed, outward mesh in scanner mm.
    pub mesh: TriMesh,
    pub report: SurfaceReport,
}

/// Per-tissue numbers written to `mesh_report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SurfaceReport {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label: Option<i32>,
    pub voxels: usize,
    pub mask_volume_mm3: f64,
    pub wrap: WrapReport,
    pub wrapped_volume_mm3: f64,
    pub triangles: usize,
    pub vertices: usize,
    pub watertight: bool,
    pub manifold: bool,
    pub consistently_oriented: bool,
    pub components: usize,
    pub volume_mm3: f64,
    pub area_mm2: f64,
    pub bounds_mm: [[f64; 3]; 2],
}

/// Why the surface stage failed.
#[derive(Debug, thiserror::Error)]
pub enum SurfaceError {
    #[error("tissue {tissue}: the mask is empty after wrapping (it had {voxels} voxels); check [wrap] smallest_detail_mm")]
    EmptyAfterWrap { tissue: Tissue, voxels: usize },
    #[error("tissue {tissue}: it falls into separate pieces, and keeping only the largest would drop {pieces} other piece(s) holding {dropped_percent:.1} % of its voxels (at most {MAX_DROPPED_PERCENT} % may go); list it in [mesh] multi_component_tissues to keep every piece, or check the segmentation")]
    PiecesDropped {
        tissue: Tissue,
        pieces: usize,
        dropped_percent: f64,
    },
    #[error("tissue {tissue}: no surface is left after the presmoothing (σ = {sigma_voxels} voxels) of its {voxels} voxel(s), expected a structure a few voxels across; check the label, or lower [mesh] presmooth_sigma_voxels")]
    NoSurface {
        tissue: Tissue,
        voxels: usize,
        sigma_voxels: f64,
    },
    #[error("tissue {tissue}: the extracted surface is not a closed manifold ({check:?}); this is a bug, please report it")]
    NotClosed {
        tissue: Tissue,
        check: topology::MeshCheck,
    },
}

/// A tissue expected in one piece may lose at most this share of its voxels (%) to the pieces
/// other than its largest: a segmentation's stray blobs (lenhart2015: at most 0.4 %, femoral
/// and tibial cartilage) go; half a femoral cartilage whose condyles were segmented apart is
/// an error, not a silently missing compartment.
pub const MAX_DROPPED_PERCENT: f64 = 5.0;

/// Extract one closed surface per tissue, in parallel over tissues; output order is
/// `segmentation.tissues`. `on_done` is called as each tissue finishes (for progress).
pub fn extract_surfaces(
    segmentation: &Segmentation,
    wrap_options: &WrapOptions,
    options: &SurfaceOptions,
    on_done: &(dyn Fn(Tissue) + Sync),
) -> Result<Vec<TissueSurface>, SurfaceError> {
    (0..segmentation.tissues.len())
        .into_par_iter()
        .map(|n| {
            let s = extract_one(segmentation, n, wrap_options, options);
            on_done(segmentation.tissues[n]);
            s
        })
        .collect()
}

fn extract_one(
    seg: &Segmentation,
    n: usize,
    wrap_options: &WrapOptions,
    options: &SurfaceOptions,
) -> Result<TissueSurface, SurfaceError> {
    let tissue = seg.tissues[n];
    let bit = 1u16 << n;
    let view = seg.volume_view();
    let spacing = view.spacing_mm();
    let [nx, ny, nz] = seg.dims;

    let mut lo = [usize::MAX; 3];
    let mut hi = [0usize; 3];
    let mut voxels = 0usize;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if seg.membership[i + nx * (j + ny * k)] & bit != 0 {
                    voxels += 1;
                    for (a, c) in [i, j, k].into_iter().enumerate() {
                        lo[a] = lo[a].min(c);
                        hi[a] = hi[a].max(c);
                    }
                }
            }
        }
    }
    if voxels == 0 {
        return Err(SurfaceError::EmptyAfterWrap { tissue, voxels });
    }

    // The extraction grid's step in mask voxels, per axis (1 on the mask's own grid).
    let step: [f64; 3] = std::array::from_fn(|a| {
        if options.grid_mm > 0.0 {
            options.grid_mm / spacing[a]
        } else {
            1.0
        }
    });
    let sigma = options.presmooth_sigma_voxels;
    // Padding: room for the closing ball, the blur kernel and one empty layer of either grid.
    let pad: [i64; 3] = std::array::from_fn(|a| {
        ((wrap_options.gap_closing_mm / 2.0) / spacing[a]).ceil() as i64
            + (3.0 * sigma * step[a]).ceil() as i64
            + 2 * step[a].ceil() as i64
    });
    let origin: [i64; 3] = std::array::from_fn(|a| lo[a] as i64 - pad[a]);
    let bdims: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a] + 1 + 2 * pad[a] as usize);
    let count = bdims.iter().product::<usize>();
    let mut mask = vec![false; count];
    let mut others = vec![false; count];
    for k in 0..bdims[2] {
        let gk = origin[2] + k as i64;
        if gk < 0 || gk >= nz as i64 {
            continue;
        }
        for j in 0..bdims[1] {
            let gj = origin[1] + j as i64;
            if gj < 0 || gj >= ny as i64 {
                continue;
            }
            for i in 0..bdims[0] {
                let gi = origin[0] + i as i64;
                if gi < 0 || gi >= nx as i64 {
                    continue;
                }
                let m = seg.membership[gi as usize + nx * (gj as usize + ny * gk as usize)];
                let b = i + bdims[0] * (j + bdims[1] * k);
                mask[b] = m & bit != 0;
                others[b] = m & !bit != 0;
            }
        }
    }

    let keep_all = options.multi_component_tissues.contains(&tissue);
    let (wrapped, wrap_report) = wrap::wrap(
        &MaskBox {
            dims: bdims,
            spacing_mm: spacing,
            mask: &mask,
            others: &others,
        },
        wrap_options,
        keep_all,
    );
    if wrap_report.voxels_after == 0 {
        return Err(SurfaceError::EmptyAfterWrap { tissue, voxels });
    }
    let dropped_percent = 100.0 * wrap_report.component_voxels_removed as f64
        / (wrap_report.voxels_after + wrap_report.component_voxels_removed) as f64;
    if dropped_percent > MAX_DROPPED_PERCENT {
        return Err(SurfaceError::PiecesDropped {
            tissue,
            pieces: wrap_report.components_removed,
            dropped_percent,
        });
    }
    drop((mask, others));

    let mut field: Vec<f32> = wrapped.iter().map(|&m| f32::from(u8::from(m))).collect();
    gaussian::blur(&mut field, bdims, step.map(|s| sigma * s));
    let (dims, values) = if options.grid_mm > 0.0 {
        resample::trilinear(&field, bdims, step)
    } else {
        (bdims, field)
    };
    let mut mesh = marching_cubes::marching_cubes(
        &marching_cubes::Field {
            dims,
            values: &values,
        },
        0.5,
    );
    let offset = nalgebra::Vector3::new(origin[0] as f64, origin[1] as f64, origin[2] as f64);
    // On the mask's own grid every step is 1, and the scaling leaves a vertex as it is.
    mesh.map_vertices(|p| {
        let on_mask_grid = Point3::new(p.x * step[0], p.y * step[1], p.z * step[2]);
        seg.scanner_from_voxel
            .transform_point(&(on_mask_grid + offset))
    });
    if mesh.triangles.is_empty() {
        // A speck thinner than the blur: nowhere does the blurred mask reach the half level.
        return Err(SurfaceError::NoSurface {
            tissue,
            voxels,
            sigma_voxels: sigma,
        });
    }
    if view.linear().determinant() < 0.0 {
        mesh.flip();
    }
    if !keep_all {
        mesh = topology::largest_component(&mesh);
    }

    let check = topology::check(&mesh);
    if !check.is_closed_manifold() {
        return Err(SurfaceError::NotClosed { tissue, check });
    }
    let voxel_volume = view.voxel_volume_mm3();
    let [bmin, bmax] = measure::bounds(&mesh).unwrap_or([Point3::origin(); 2]);
    let report = SurfaceReport {
        label: seg.labels[n],
        voxels,
        mask_volume_mm3: voxels as f64 * voxel_volume,
        wrapped_volume_mm3: wrap_report.voxels_after as f64 * voxel_volume,
        wrap: wrap_report,
        triangles: mesh.triangles.len(),
        vertices: mesh.vertices.len(),
        watertight: check.watertight,
        manifold: check.manifold,
        consistently_oriented: check.consistently_oriented,
        components: check.components,
        volume_mm3: measure::signed_volume(&mesh),
        area_mm2: measure::area(&mesh),
        bounds_mm: [bmin.coords.into(), bmax.coords.into()],
    };
    Ok(TissueSurface {
        tissue,
        mesh,
        report,
    })
}
