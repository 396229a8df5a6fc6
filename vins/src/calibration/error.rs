//! Errors of camera calibration.

use crate::camera::CameraError;
use crate::geometry::GeometryError;
use thiserror::Error;

/// Why a calibration could not be run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CalibrationError {
    /// A corner file could not be read.
    #[error("{file}: {message}")]
    Io {
        /// The file.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// A corner file is malformed at a line.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Too few usable views or corners.
    #[error("not enough data: {0}")]
    NotEnoughData(String),
    /// An option is out of range.
    #[error("invalid option: {0}")]
    InvalidOption(String),
    /// The closed-form start failed (degenerate views).
    #[error("closed-form initialisation failed: {0}")]
    Initialization(String),
    /// A geometry routine failed.
    #[error("geometry: {0}")]
    Geometry(#[from] GeometryError),
    /// A camera model rejected the intrinsics.
    #[error("camera: {0}")]
    Camera(#[from] CameraError),
    /// The solver could not run.
    #[error("solver: {0}")]
    Solver(String),
    /// The covariance could not be computed (e.g. unobservable intrinsics).
    #[error("covariance: {0}")]
    Covariance(String),
}
