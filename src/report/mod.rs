//! Pictures and reports a person checks a run with.

mod baseline_text;
pub mod html;
pub mod knee_poses;
pub mod model_report;
pub mod plots;
pub mod render;
pub mod simulation_plots;
pub mod simulation_tables;
pub mod slices;
