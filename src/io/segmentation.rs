//! Loading a segmentation (one label map, or one mask per tissue) into a [`Segmentation`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::config::SegmentationSource;
use crate::io::nifti::{read_label_volume, NiftiReadError};
use crate::surface::Segmentation;
use crate::tissue::Tissue;

/// A segmentation that read but does not make sense.
#[derive(Debug, thiserror::Error)]
pub enum SegmentationError {
    #[error(transparent)]
    Nifti(#[from] NiftiReadError),
    #[error("{}: {message}", path.display())]
    Content { path: PathBuf, message: String },
}

fn content(path: &Path, message: String) -> SegmentationError {
    SegmentationError::Content {
        path: path.to_path_buf(),
        message,
    }
}

/// Read the segmentation and the warnings the reader raised.
pub fn load(source: &SegmentationSource) -> Result<(Segmentation, Vec<String>), SegmentationError> {
    match source {
        SegmentationSource::LabelMap { path, tissues } => load_label_map(path, tissues),
        SegmentationSource::Masks(masks) => load_masks(masks),
    }
}

fn load_label_map(
    path: &Path,
    tissues: &BTreeMap<Tissue, i32>,
) -> Result<(Segmentation, Vec<String>), SegmentationError> {
    let (volume, warnings) = read_label_volume(path)?;
    let segmentation = Segmentation::from_labels(&volume, tissues).map_err(|(tissue, label)| {
        content(
            path,
            format!("[input.tissues] {tissue} = {label}, but no voxel has label {label}"),
        )
    })?;
    Ok((segmentation, warnings))
}

fn load_masks(
    masks: &BTreeMap<Tissue, PathBuf>,
) -> Result<(Segmentation, Vec<String>), SegmentationError> {
    let mut grid: Option<(PathBuf, [usize; 3], nalgebra::Matrix4<f64>)> = None;
    let mut membership: Vec<u16> = Vec::new();
    let mut warnings = Vec::new();
    for (n, (&tissue, path)) in masks.iter().enumerate() {
        let (volume, w) = read_label_volume(path)?;
        warnings.extend(w.into_iter().map(|w| format!("{}: {w}", path.display())));
        match &grid {
            None => {
                membership = vec![0; volume.data.len()];
                grid = Some((path.clone(), volume.dims, volume.scanner_from_voxel));
            }
            Some((first, dims, affine)) => {
                let max_diff = (volume.scanner_from_voxel - affine).abs().max();
                if volume.dims != *dims || max_diff > 1e-4 {
                    return Err(content(
                        path,
                        format!(
                            "mask grid (dim {:?}) differs from {} (dim {:?}) by up to {max_diff:.2e} mm in the affine, expected all masks on one grid",
                            volume.dims,
                            first.display(),
                            dims
                        ),
                    ));
                }
            }
        }
        let mut count = 0;
        for (m, &v) in membership.iter_mut().zip(&volume.data) {
            if v != 0 {
                *m |= 1 << n;
                count += 1;
            }
        }
        if count == 0 {
            return Err(content(
                path,
                format!("[input.masks] {tissue}: the mask is empty, expected non-zero voxels"),
            ));
        }
    }
    let (_, dims, scanner_from_voxel) = grid.expect("validated: at least one mask");
    Ok((
        Segmentation {
            dims,
            scanner_from_voxel,
            tissues: masks.keys().copied().collect(),
            membership,
            labels: vec![None; masks.len()],
        },
        warnings,
    ))
}
