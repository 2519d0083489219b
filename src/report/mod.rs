//! Pictures and reports a person checks a run with.

pub mod html;
pub mod model_report;
pub mod plots;
pub mod render;
pub mod slices;
