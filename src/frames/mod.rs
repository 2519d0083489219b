//! Stage 3 — bone coordinate systems (`kneeprep coords`) and the Grood–Suntay joint
//! coordinates.

pub mod anatomy;
pub mod condyle_axis;
pub mod femur;
pub mod grood_suntay;
pub mod helical_axis;
pub mod imaged_pose;
pub mod landmark_names;
pub mod landmarks;
pub mod menisci;
pub mod placement;
pub mod tibia;

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

/// How a bone's long axis (X) is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LongAxis {
    /// As the protocol defines it: femur, from the proximal section's centre to the TEA
    /// midpoint; tibia, the principal axis of its vertices.
    #[default]
    Protocol,
    /// The line through shaft section centroids. On scans cropped close to the joint the
    /// protocol's axes lean with the condyles and the plateau (lenhart2015: 31° between the
    /// two at full extension); the shaft axes do not.
    Shaft,
}

/// A right-handed orthonormal frame given in scanner coordinates (mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub origin: Point3<f64>,
    pub x: Vector3<f64>,
    pub y: Vector3<f64>,
    pub z: Vector3<f64>,
}

impl Frame {
    /// Frame coordinates → scanner coordinates.
    pub fn scanner_from_frame(&self) -> Isometry3<f64> {
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[self.x, self.y, self.z]));
        Isometry3::from_parts(
            Translation3::from(self.origin.coords),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// Scanner coordinates → frame coordinates (the protocol's SCN2FemCS / SCN2TibCS).
    pub fn frame_from_scanner(&self) -> Isometry3<f64> {
        self.scanner_from_frame().inverse()
    }

    /// Row-major 4×4 of `frame_from_scanner`.
    pub fn frame_from_scanner_rows(&self) -> [[f64; 4]; 4] {
        let m: Matrix4<f64> = self.frame_from_scanner().to_homogeneous();
        std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
    }
}
