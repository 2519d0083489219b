//! Geometry on meshes: plane sections, principal axes, ellipse fits.

pub mod ellipse;
pub mod pca;
pub mod section;
