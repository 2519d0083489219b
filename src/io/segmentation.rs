//! Loading a segmentation (one label map, or one mask per tissue) into a [`Segmentation`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::config::SegmentationSource;
use crate::io::digest::ReadFiles;
use crate::io::nifti::{parse_label_volume, unreadable, NiftiReadError};
use crate::surface::Segmentation;
use crate::tissue::Tissue;
use crate::volume::Volume;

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

/// The segmentation, parsed from the bytes `files` read of its file(s), and the warnings the
/// reader raised.
pub fn load(
    source: &SegmentationSource,
    files: &ReadFiles,
) -> Result<(Segmentation, Vec<String>), SegmentationError> {
    match source {
        SegmentationSource::LabelMap { path, tissues } => load_label_map(path, tissues, files),
        SegmentationSource::Masks(masks) => load_masks(masks, files),
    }
}

fn label_volume(
    path: &Path,
    files: &ReadFiles,
) -> Result<(Volume<i32>, Vec<String>), NiftiReadError> {
    let raw = files.bytes(path).map_err(|why| unreadable(path, &why))?;
    parse_label_volume(path, &raw)
}

fn load_label_map(
    path: &Path,
    tissues: &BTreeMap<Tissue, i32>,
    files: &ReadFiles,
) -> Result<(Segmentation, Vec<String>), SegmentationError> {
    let (volume, warnings) = label_volume(path, files)?;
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
    files: &ReadFiles,
) -> Result<(Segmentation, Vec<String>), SegmentationError> {
    let mut grid: Option<(PathBuf, [usize; 3], nalgebra::Matrix4<f64>)> = None;
    let mut membership: Vec<u16> = Vec::new();
    let mut warnings = Vec::new();
    for (n, (&tissue, path)) in masks.iter().enumerate() {
        let (volume, w) = label_volume(path, files)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The label map is parsed from the bytes read at the start, not from the file as it is
    /// later: a file overwritten in between still loads as it was read (and digested).
    #[test]
    fn the_bytes_read_are_the_bytes_parsed() {
        let path = std::env::temp_dir().join(format!("kneeprep-labels-{}.nii", std::process::id()));
        let mut data = vec![0u8; 64];
        data[21] = 1;
        let volume = Volume {
            dims: [4, 4, 4],
            data,
            scanner_from_voxel: nalgebra::Matrix4::identity(),
        };
        crate::io::nifti::write_label_volume(&path, &volume).unwrap();
        let files = ReadFiles::read(&[("labels".into(), path.clone())]);
        std::fs::write(&path, b"not a NIfTI file").unwrap();
        let source = SegmentationSource::LabelMap {
            path: path.clone(),
            tissues: [(Tissue::Femur, 1)].into(),
        };
        let (segmentation, _) = load(&source, &files).unwrap();
        assert_eq!(segmentation.tissues, vec![Tissue::Femur]);
        assert_eq!(
            segmentation.membership.iter().filter(|&&m| m != 0).count(),
            1
        );
        let now = load(&source, &ReadFiles::default())
            .unwrap_err()
            .to_string();
        assert!(now.contains("shorter than a NIfTI-1 header"), "{now}");
        std::fs::remove_file(&path).unwrap();
    }
}
