//! The one error type the command line reports. Each stage has its own error; this joins
//! them and decides the exit code: 2 for bad input, 1 for an internal failure.

use std::path::PathBuf;

use crate::config::ConfigError;
use crate::io::segmentation::SegmentationError;
use crate::smooth::SmoothError;
use crate::surface::SurfaceError;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Segmentation(#[from] SegmentationError),
    #[error(transparent)]
    Surface(#[from] SurfaceError),
    #[error(transparent)]
    Smooth(#[from] SmoothError),
    #[error(transparent)]
    Points(#[from] crate::io::points::PointsError),
    #[error("coordinate systems: {0}")]
    Frame(#[from] FrameError),
    #[error(transparent)]
    PoseTable(#[from] crate::io::poses::PoseTableError),
    #[error("cutting: {0}")]
    Cutting(#[from] crate::cut::CuttingError),
    #[error(transparent)]
    Kinematics(#[from] crate::pipeline::kinematics::KinematicsError),
    #[error("model: {0}")]
    Model(#[from] crate::model::ModelError),
    #[error("simulation: {0}")]
    Simulation(#[from] crate::pipeline::simulate::SimulationError),
    #[error("cannot write {}: {source}", path.display())]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl Error {
    /// 2 when the input is at fault, 1 when kneeprep or the machine is.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Config(_)
            | Error::Segmentation(_)
            | Error::Smooth(_)
            | Error::Points(_)
            | Error::Frame(_)
            | Error::PoseTable(_)
            | Error::Kinematics(_)
            | Error::Model(_) => 2,
            Error::Surface(SurfaceError::EmptyAfterWrap { .. })
            | Error::Surface(SurfaceError::NoSurface { .. })
            | Error::Surface(SurfaceError::PiecesDropped { .. }) => 2,
            Error::Cutting(crate::cut::CuttingError::Empty { .. }) => 2,
            Error::Cutting(_) => 1,
            Error::Simulation(crate::pipeline::simulate::SimulationError::Model(_)) => 2,
            Error::Simulation(_) => 1,
            Error::Output { source, .. } if chosen_badly(source) => 2,
            Error::Surface(SurfaceError::NotClosed { .. }) | Error::Output { .. } => 1,
        }
    }
}

/// Whether an output could not be written for where the user asked for it (`--out` under a
/// file, a path that cannot exist, a directory they may not write), not for the machine
/// (a full disk, a failing device).
fn chosen_badly(source: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(
        source.kind(),
        NotFound | PermissionDenied | NotADirectory | ReadOnlyFilesystem | IsADirectory
    )
}

/// A bone frame that could not be built from the geometry.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("femur: {0}")]
    Femur(#[from] crate::frames::femur::FemurFrameError),
    #[error("tibia: {0}")]
    Tibia(#[from] crate::frames::tibia::TibiaFrameError),
    #[error("landmarks: {0}")]
    Landmarks(#[from] crate::frames::landmarks::LandmarkError),
}

/// Attach the path to an I/O error while writing outputs.
pub fn output(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Output {
        path: path.to_path_buf(),
        source,
    }
}
