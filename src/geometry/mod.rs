//! Geometry on meshes: plane sections, principal axes, ellipse and sphere fits.

pub mod ellipse;
pub mod pca;
pub mod section;
pub mod sphere;
