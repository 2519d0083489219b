//! kneeprep: knee MRI segmentations → a simulation-ready multibody knee model.
//!
//! Units inside: millimetres, newtons, seconds, radians. Frames are named in every type
//! that carries coordinates (`scanner_from_voxel`, …). See `ARCHITECTURE.md` for the stage chain.

pub mod config;
pub mod cut;
pub mod error;
pub mod frames;
pub mod geometry;
pub mod io;
pub mod mechanics;
pub mod mesh;
pub mod model;
pub mod phantom;
pub mod pipeline;
pub mod progress;
pub mod report;
pub mod simulate;
pub mod smooth;
pub mod surface;
pub mod tissue;
pub mod volume;

pub use error::Error;
