//! Errors of the `traj-eval` runner.

use std::path::PathBuf;

use thiserror::Error;
use vins::eval::EvalError;

/// What can fail in `traj-eval` beyond the evaluation itself.
#[derive(Debug, Error)]
pub enum TrajEvalError {
    /// Reading, associating, aligning or evaluating.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// Drawing an SVG plot.
    #[error("plot {path}: {message}")]
    Plot {
        /// The SVG file.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
    /// Writing an output file or creating a folder.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// Serialising the JSON report.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// A command-line value is not valid.
    #[error("{0}")]
    Usage(String),
}
