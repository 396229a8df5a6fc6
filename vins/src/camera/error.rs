//! Errors of the camera models and their calibration-file readers.

use thiserror::Error;

/// Why a camera could not be built, read, or could not lift / project a point.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// A calibration file could not be read.
    #[error("{file}: {message}")]
    Io {
        /// The file.
        file: String,
        /// The operating system's message.
        message: String,
    },
    /// A calibration file is malformed at a line (syntax, missing key, bad value, unknown model).
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file (or `<string>` for text parsed from memory).
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Intrinsics that do not define a valid camera (wrong count, non-finite, zero focal length).
    #[error("invalid intrinsics for {model}: {message}")]
    InvalidIntrinsics {
        /// The camera model.
        model: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The point or pixel is outside the domain of the model (behind the camera, beyond the
    /// field of view, non-finite).
    #[error("outside the domain of the {model} model")]
    OutsideDomain {
        /// The camera model.
        model: &'static str,
    },
    /// The iterative undistortion of a pixel did not converge.
    #[error("{model}: undistortion did not converge (residual {residual_px:e} px)")]
    NotConverged {
        /// The camera model.
        model: &'static str,
        /// Remaining round-trip error (px) at the last iterate.
        residual_px: f64,
    },
}
