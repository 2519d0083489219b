//! NIfTI-1 reading and writing (`.nii`, `.nii.gz`, and `.hdr` headers).
//!
//! The voxel → scanner transform follows the NIfTI-1 standard (`nifti1.h`, method 3 then 2
//! then 1): the sform when `sform_code > 0`, else the qform when `qform_code > 0`, else a plain
//! pixdim scaling — the last with a warning, because such a file has no scanner frame.
//! The `nifti` crate parses the header and data; the transform is computed here because the
//! crate's own `affine()` takes any non-zero code and its `qform_affine()` panics on bad pixdim.

use std::io::{Cursor, Read};
use std::path::{Path, PathBuf};

use flate2::read::MultiGzDecoder;
use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};
use nifti::volume::ndarray::IntoNdArray;
use nifti::{InMemNiftiObject, NiftiHeader, NiftiObject};

use crate::volume::Volume;

/// Why a NIfTI file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct NiftiReadError {
    /// The file that failed.
    pub path: PathBuf,
    /// What was wrong, naming the header field and what was expected.
    pub message: String,
}

fn fail(path: &Path, message: impl Into<String>) -> NiftiReadError {
    NiftiReadError {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Which header fields gave the voxel → scanner transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TransformSource {
    Sform,
    Qform,
    /// No transform code was set: only pixdim scaling (no scanner frame).
    Pixdim,
}

/// A scalar volume as read from disk, with `scl_slope`/`scl_inter` applied.
#[derive(Debug, Clone)]
pub struct NiftiVolume {
    pub volume: Volume<f64>,
    pub header: NiftiHeader,
    pub transform_source: TransformSource,
    /// Things a user should know but that do not stop the read.
    pub warnings: Vec<String>,
}

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

fn read_file(path: &Path) -> Result<Vec<u8>, NiftiReadError> {
    std::fs::read(path).map_err(|e| unreadable(path, &e.to_string()))
}

/// The error for a file that could not be read, with the I/O error's text.
pub fn unreadable(path: &Path, why: &str) -> NiftiReadError {
    fail(path, format!("cannot read file: {why}"))
}

/// The file's bytes, gunzipped when they are gzip (detected by content).
/// Most voxels a volume may have: 2²⁹ (5.4·10⁸), above a 0.2 mm isotropic scan of a 15 cm
/// cube (4.2·10⁸); a knee MRI has 10⁷–10⁸. Decoded as f64 they take 4 GiB.
const MAX_VOXELS: usize = 1 << 29;

/// Most bytes a gzip stream may inflate to: the header and extensions, then `MAX_VOXELS` of
/// the widest common datatype (8 bytes) — so that a stream of zeros (a "gzip bomb", or a
/// wrong header) cannot take all memory.
const MAX_INFLATED_BYTES: u64 = 1 << 20 | (MAX_VOXELS as u64 * 8);

fn decompress<'b>(
    path: &Path,
    raw: &'b [u8],
) -> Result<std::borrow::Cow<'b, [u8]>, NiftiReadError> {
    if raw.starts_with(&GZIP_MAGIC) {
        Ok(inflate_at_most(path, raw, MAX_INFLATED_BYTES)?.into())
    } else {
        Ok(raw.into())
    }
}

fn inflate_at_most(path: &Path, gz: &[u8], most: u64) -> Result<Vec<u8>, NiftiReadError> {
    let mut out = Vec::with_capacity(gz.len() * 8);
    MultiGzDecoder::new(gz)
        .take(most + 1)
        .read_to_end(&mut out)
        .map_err(|e| fail(path, format!("gzip stream is corrupt or truncated: {e}")))?;
    if out.len() as u64 > most {
        return Err(fail(
            path,
            format!(
                "gzip stream inflates to more than {most} bytes, expected a volume of at most \
                 {MAX_VOXELS} voxels"
            ),
        ));
    }
    Ok(out)
}

/// Check what the `nifti` crate cannot tell us clearly: the format version and the magic.
fn check_preamble(path: &Path, bytes: &[u8]) -> Result<(), NiftiReadError> {
    if bytes.len() < 348 {
        return Err(fail(
            path,
            format!(
                "file is {} bytes, shorter than a NIfTI-1 header (348 bytes)",
                bytes.len()
            ),
        ));
    }
    let sizeof_hdr_le = i32::from_le_bytes(bytes[0..4].try_into().expect("4 bytes"));
    let sizeof_hdr_be = i32::from_be_bytes(bytes[0..4].try_into().expect("4 bytes"));
    if sizeof_hdr_le == 540 || sizeof_hdr_be == 540 {
        return Err(fail(
            path,
            "NIfTI-2 (sizeof_hdr = 540) is not supported; convert to NIfTI-1 (e.g. nibabel's Nifti1Image)",
        ));
    }
    if sizeof_hdr_le != 348 && sizeof_hdr_be != 348 {
        return Err(fail(
            path,
            format!("header field sizeof_hdr is {sizeof_hdr_le}, expected 348: not a NIfTI-1 file"),
        ));
    }
    let magic = &bytes[344..348];
    if magic != b"n+1\0" && magic != b"ni1\0" {
        return Err(fail(
            path,
            format!(
                "header field magic is {:?}, expected \"n+1\" (single file) or \"ni1\" (header/image pair)",
                String::from_utf8_lossy(&magic[..3])
            ),
        ));
    }
    Ok(())
}

/// Read only the header of a `.nii`, `.nii.gz` or `.hdr` file.
pub fn read_header(path: &Path) -> Result<NiftiHeader, NiftiReadError> {
    let raw = read_file(path)?;
    let bytes = decompress(path, &raw)?;
    check_preamble(path, &bytes)?;
    NiftiHeader::from_reader(Cursor::new(&bytes))
        .map_err(|e| fail(path, format!("invalid header: {e}")))
}

/// Why `dim[index]` is no size, if it is not: NIfTI-1 stores it as a signed short, which the
/// nifti crate reads unsigned (−5 as 65531).
fn nonpositive_dim(index: usize, value: u16) -> Option<String> {
    let signed = value as i16;
    (signed <= 0)
        .then(|| format!("header field dim[{index}] is {signed}, expected a positive size"))
}

/// Spatial dimensions of a header, refusing what is not a single 3-D volume.
pub fn spatial_dims(path: &Path, h: &NiftiHeader) -> Result<[usize; 3], NiftiReadError> {
    let rank = h.dim[0] as usize;
    if !(1..=7).contains(&rank) {
        return Err(fail(
            path,
            format!("header field dim[0] is {rank}, expected 1..7"),
        ));
    }
    let mut dims = [1usize; 3];
    for (axis, d) in dims.iter_mut().enumerate().take(rank.min(3)) {
        let value = h.dim[axis + 1];
        if let Some(message) = nonpositive_dim(axis + 1, value) {
            return Err(fail(path, message));
        }
        *d = value as usize;
    }
    let extra: usize = (4..=rank).map(|a| h.dim[a].max(1) as usize).product();
    if extra > 1 {
        return Err(fail(
            path,
            format!(
                "volume is {rank}-D with {extra} volumes (dim = {:?}), expected one 3-D volume",
                &h.dim[1..=rank]
            ),
        ));
    }
    Ok(dims)
}

/// The voxel → scanner transform by the NIfTI-1 rules (see the module docs).
pub fn scanner_from_voxel(
    path: &Path,
    h: &NiftiHeader,
) -> Result<(Matrix4<f64>, TransformSource, Vec<String>), NiftiReadError> {
    let mut warnings = Vec::new();
    let (m, source) = if h.sform_code > 0 {
        let r = |row: [f32; 4]| row.map(f64::from);
        let (x, y, z) = (r(h.srow_x), r(h.srow_y), r(h.srow_z));
        #[rustfmt::skip]
        let m = Matrix4::new(
            x[0], x[1], x[2], x[3],
            y[0], y[1], y[2], y[3],
            z[0], z[1], z[2], z[3],
            0.0, 0.0, 0.0, 1.0,
        );
        (m, TransformSource::Sform)
    } else if h.qform_code > 0 {
        (qform(h, &mut warnings), TransformSource::Qform)
    } else {
        warnings.push(
            "neither sform_code nor qform_code is set: using pixdim scaling only, the volume has no scanner frame"
                .to_string(),
        );
        let s = Vector3::new(h.pixdim[1], h.pixdim[2], h.pixdim[3]).map(|v| f64::from(v).abs());
        (
            crate::volume::affine(&Matrix3::from_diagonal(&s), &Vector3::zeros()),
            TransformSource::Pixdim,
        )
    };
    let det = m.fixed_view::<3, 3>(0, 0).determinant();
    if !m.iter().all(|v| v.is_finite()) || det.abs() < 1e-12 {
        let field = match source {
            TransformSource::Sform => "srow_x/srow_y/srow_z",
            TransformSource::Qform => "quatern_*/pixdim",
            TransformSource::Pixdim => "pixdim",
        };
        return Err(fail(
            path,
            format!("header fields {field} give a singular or non-finite voxel → scanner transform (det = {det}), expected an invertible affine"),
        ));
    }
    Ok((m, source, warnings))
}

/// NIfTI-1 method 2: quaternion rotation, qfac and pixdim, as `nifti1_io`'s
/// `quatern_to_mat44` does it (non-positive spacings become 1 there; here with a warning).
fn qform(h: &NiftiHeader, warnings: &mut Vec<String>) -> Matrix4<f64> {
    let (b, c, d) = (
        f64::from(h.quatern_b),
        f64::from(h.quatern_c),
        f64::from(h.quatern_d),
    );
    let a2 = 1.0 - (b * b + c * c + d * d);
    let a = if a2 < 1e-7 { 0.0 } else { a2.sqrt() };
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(a, b, c, d));
    let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
    let mut spacing = [0.0; 3];
    for (axis, s) in spacing.iter_mut().enumerate() {
        let v = f64::from(h.pixdim[axis + 1]);
        *s = if v > 0.0 {
            v
        } else {
            warnings.push(format!(
                "header field pixdim[{}] is {v}, expected > 0: using 1.0 as nifti1_io does",
                axis + 1
            ));
            1.0
        };
    }
    let scale = Matrix3::from_diagonal(&Vector3::new(spacing[0], spacing[1], spacing[2] * qfac));
    let linear = rotation.to_rotation_matrix().matrix() * scale;
    crate::volume::affine(
        &linear,
        &Vector3::new(
            f64::from(h.quatern_x),
            f64::from(h.quatern_y),
            f64::from(h.quatern_z),
        ),
    )
}

/// Every voxel of a single-file NIfTI-1 image of any rank, scaled, first index fastest.
#[derive(Debug, Clone)]
pub struct NiftiData {
    pub header: NiftiHeader,
    /// `dim[1..=dim[0]]`.
    pub shape: Vec<usize>,
    /// Values with `scl_slope`/`scl_inter` applied (when the slope is non-zero).
    pub values: Vec<f64>,
}

/// Read a single-file NIfTI-1 image (`.nii` / `.nii.gz`, gzip detected by content) of any
/// rank. [`read_nifti`] is the 3-D form with its scanner transform.
pub fn read_nifti_data(path: &Path) -> Result<NiftiData, NiftiReadError> {
    parse_nifti_data(path, &read_file(path)?)
}

/// [`read_nifti_data`] of the file's bytes (`raw`, as read from `path`).
fn parse_nifti_data(path: &Path, raw: &[u8]) -> Result<NiftiData, NiftiReadError> {
    let bytes = decompress(path, raw)?;
    check_preamble(path, &bytes)?;
    let header = NiftiHeader::from_reader(Cursor::new(&bytes))
        .map_err(|e| fail(path, format!("invalid header: {e}")))?;
    if &header.magic == b"ni1\0" {
        return Err(fail(
            path,
            "header field magic is \"ni1\" (separate .hdr/.img pair), expected a single-file \"n+1\" volume",
        ));
    }
    let rank = header.dim[0] as usize;
    if !(1..=7).contains(&rank) {
        return Err(fail(
            path,
            format!("header field dim[0] is {rank}, expected 1..7"),
        ));
    }
    let shape: Vec<usize> = header.dim[1..=rank].iter().map(|&d| d as usize).collect();
    if let Some(message) = (1..=rank).find_map(|a| nonpositive_dim(a, header.dim[a])) {
        return Err(fail(path, message));
    }
    let voxel_count = shape.iter().product::<usize>();
    if voxel_count > MAX_VOXELS {
        return Err(fail(
            path,
            format!("dim {shape:?} holds {voxel_count} voxels, expected at most {MAX_VOXELS}"),
        ));
    }
    let bytes_per_voxel = (header.bitpix.max(8) as usize) / 8;
    let needed = header.vox_offset as usize + voxel_count * bytes_per_voxel;
    if bytes.len() < needed {
        return Err(fail(
            path,
            format!(
                "data is truncated: {} bytes, expected at least {needed} for dim {shape:?} and bitpix {}",
                bytes.len(),
                header.bitpix
            ),
        ));
    }
    let object = InMemNiftiObject::from_reader(Cursor::new(&bytes))
        .map_err(|e| fail(path, format!("cannot decode voxel data: {e}")))?;
    let array = object.into_volume().into_ndarray::<f64>().map_err(|e| {
        fail(
            path,
            format!(
                "cannot decode voxel data (datatype {}): {e}",
                header.datatype
            ),
        )
    })?;
    // `.t()` iterates the [i, j, k, …] array with i fastest, the layout of `Volume`.
    let values: Vec<f64> = array.t().iter().copied().collect();
    if values.len() != voxel_count {
        return Err(fail(
            path,
            format!("decoded {} voxels, expected {voxel_count}", values.len()),
        ));
    }
    Ok(NiftiData {
        header,
        shape,
        values,
    })
}

/// Read a single 3-D volume with its voxel → scanner transform.
pub fn read_nifti(path: &Path) -> Result<NiftiVolume, NiftiReadError> {
    parse_nifti(path, &read_file(path)?)
}

/// [`read_nifti`] of the file's bytes (`raw`, as read from `path`).
fn parse_nifti(path: &Path, raw: &[u8]) -> Result<NiftiVolume, NiftiReadError> {
    let data = parse_nifti_data(path, raw)?;
    let dims = spatial_dims(path, &data.header)?;
    let (scanner_from_voxel, transform_source, warnings) = scanner_from_voxel(path, &data.header)?;
    Ok(NiftiVolume {
        volume: Volume {
            dims,
            data: data.values,
            scanner_from_voxel,
        },
        header: data.header,
        transform_source,
        warnings,
    })
}

/// Read a label map or binary mask: every value must be a finite integer.
pub fn read_label_volume(path: &Path) -> Result<(Volume<i32>, Vec<String>), NiftiReadError> {
    parse_label_volume(path, &read_file(path)?)
}

/// [`read_label_volume`] of the file's bytes (`raw`, as read from `path`; `path` names it in
/// errors).
pub fn parse_label_volume(
    path: &Path,
    raw: &[u8],
) -> Result<(Volume<i32>, Vec<String>), NiftiReadError> {
    let v = parse_nifti(path, raw)?;
    let mut data = Vec::with_capacity(v.volume.data.len());
    for (n, &x) in v.volume.data.iter().enumerate() {
        if !x.is_finite() || x.fract() != 0.0 || x < i32::MIN as f64 || x > i32::MAX as f64 {
            let [nx, ny, _] = v.volume.dims;
            return Err(fail(
                path,
                format!(
                    "voxel ({}, {}, {}) holds {x}, expected an integer label (datatype {}, scl_slope {}, scl_inter {})",
                    n % nx,
                    (n / nx) % ny,
                    n / (nx * ny),
                    v.header.datatype,
                    v.header.scl_slope,
                    v.header.scl_inter
                ),
            ));
        }
        data.push(x as i32);
    }
    Ok((
        Volume {
            dims: v.volume.dims,
            data,
            scanner_from_voxel: v.volume.scanner_from_voxel,
        },
        v.warnings,
    ))
}

/// Write a `u8` label volume as NIfTI-1 with sform = qform = the volume's transform (code 2,
/// aligned anatomy), millimetre units and the label intent. Gzip when `path` ends in `.gz`.
/// Written atomically: a temp file beside `path`, then a rename.
pub fn write_label_volume(path: &Path, volume: &Volume<u8>) -> std::io::Result<()> {
    // The nifti crate's quaternion extraction panics on a NaN matrix.
    if !volume.scanner_from_voxel.iter().all(|v| v.is_finite()) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "the voxel → scanner transform is not finite",
        ));
    }
    let [nx, ny, nz] = volume.dims;
    let array = ndarray::Array3::from_shape_fn((nx, ny, nz), |(i, j, k)| volume.get(i, j, k));
    let mut header = NiftiHeader::default();
    header.set_sform(&volume.scanner_from_voxel, nifti::XForm::AlignedAnat);
    header.set_qform(&volume.scanner_from_voxel, nifti::XForm::AlignedAnat);
    header.xyzt_units = 2;
    header.intent_code = 1002;
    let gz = path.extension().is_some_and(|e| e == "gz");
    crate::io::atomic::write_with(path, |tmp| {
        nifti::writer::WriterOptions::new(tmp)
            .reference_header(&header)
            .compress(gz)
            .write_nifti(&array)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

/// What `kneeprep nifti-info` prints: the header as kneeprep reads it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NiftiInfo {
    pub shape: Vec<usize>,
    pub datatype: i16,
    pub big_endian: bool,
    pub transform_source: TransformSource,
    /// Voxel → scanner mm, row-major 4×4.
    pub scanner_from_voxel: [[f64; 4]; 4],
    pub spacing_mm: [f64; 3],
    /// Scaled values (only for files with voxel data).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nan_count: Option<usize>,
    pub warnings: Vec<String>,
}

/// Describe a NIfTI-1 file: header, transform and (for single files) value range.
pub fn describe(path: &Path) -> Result<NiftiInfo, NiftiReadError> {
    let header = read_header(path)?;
    let rank = (header.dim[0] as usize).clamp(1, 7);
    let (affine, transform_source, warnings) = scanner_from_voxel(path, &header)?;
    let values = if &header.magic == b"n+1\0" {
        Some(read_nifti_data(path)?.values)
    } else {
        None
    };
    let finite = values
        .as_ref()
        .map(|v| v.iter().copied().filter(|x| !x.is_nan()));
    let linear = affine.fixed_view::<3, 3>(0, 0);
    Ok(NiftiInfo {
        shape: header.dim[1..=rank].iter().map(|&d| d as usize).collect(),
        datatype: header.datatype,
        big_endian: header.endianness == nifti::Endianness::Big,
        transform_source,
        scanner_from_voxel: std::array::from_fn(|r| std::array::from_fn(|c| affine[(r, c)])),
        spacing_mm: std::array::from_fn(|c| linear.column(c).norm()),
        min: finite.clone().map(|f| f.fold(f64::INFINITY, f64::min)),
        max: finite.map(|f| f.fold(f64::NEG_INFINITY, f64::max)),
        nan_count: values
            .as_ref()
            .map(|v| v.iter().filter(|x| x.is_nan()).count()),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_stream_inflating_past_the_bound_is_refused_without_reading_on() {
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
        gz.write_all(&vec![0u8; 10_000]).unwrap();
        let gz = gz.finish().unwrap();
        let path = Path::new("zeros.nii.gz");
        assert_eq!(inflate_at_most(path, &gz, 10_000).unwrap().len(), 10_000);
        let why = inflate_at_most(path, &gz, 9_999).unwrap_err().to_string();
        assert!(
            why.contains("zeros.nii.gz") && why.contains("inflates to more than 9999 bytes"),
            "{why}"
        );
    }
}
