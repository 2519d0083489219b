//! Pictures a person checks a run with.

pub mod slices;
