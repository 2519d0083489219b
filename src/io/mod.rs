//! Everything that touches the file system. Stages never do I/O themselves.

pub mod atomic;
pub mod digest;
pub mod nifti;
pub mod picture;
pub mod points;
pub mod poses;
pub mod segmentation;
pub mod stl;
