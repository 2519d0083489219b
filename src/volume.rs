//! Voxel grids with their voxel → scanner transform.
//!
//! Layout: `data[i + nx * (j + ny * k)]` for voxel index `(i, j, k)`, x fastest — the
//! on-disk order of NIfTI. The transform maps a voxel *centre* `(i, j, k)` to scanner
//! millimetres: `p_scanner = scanner_from_voxel * [i, j, k, 1]`.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};

/// A 3-D grid of values in scanner space.
#[derive(Debug, Clone, PartialEq)]
pub struct Volume<T> {
    /// Number of voxels along i, j, k.
    pub dims: [usize; 3],
    /// Values, x fastest (see the module docs).
    pub data: Vec<T>,
    /// Voxel index → scanner millimetres (affine, last row `0 0 0 1`).
    pub scanner_from_voxel: Matrix4<f64>,
}

impl<T: Copy> Volume<T> {
    /// A volume filled with `value`.
    pub fn filled(dims: [usize; 3], value: T, scanner_from_voxel: Matrix4<f64>) -> Self {
        Self {
            dims,
            data: vec![value; dims[0] * dims[1] * dims[2]],
            scanner_from_voxel,
        }
    }

    /// Linear index of voxel `(i, j, k)`.
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> T {
        self.data[self.index(i, j, k)]
    }

    /// The 3×3 linear part of the voxel → scanner transform (columns are the voxel axes in mm).
    pub fn linear(&self) -> Matrix3<f64> {
        self.scanner_from_voxel
            .fixed_view::<3, 3>(0, 0)
            .into_owned()
    }

    /// Length in mm of one voxel step along each index axis.
    pub fn spacing_mm(&self) -> [f64; 3] {
        let m = self.linear();
        [m.column(0).norm(), m.column(1).norm(), m.column(2).norm()]
    }

    /// Volume of one voxel in mm³ (|det| of the linear part).
    pub fn voxel_volume_mm3(&self) -> f64 {
        self.linear().determinant().abs()
    }

    /// Scanner position (mm) of a point given in continuous voxel coordinates.
    pub fn to_scanner(&self, ijk: &Point3<f64>) -> Point3<f64> {
        self.scanner_from_voxel.transform_point(ijk)
    }
}

/// Build an affine from its linear part and translation.
pub fn affine(linear: &Matrix3<f64>, translation: &Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(linear);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(translation);
    m
}
