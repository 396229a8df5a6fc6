//! Errors of trajectory evaluation: reading and writing files, association, alignment and metrics.

use std::path::PathBuf;

use thiserror::Error;

use crate::geometry::GeometryError;

/// Everything that can go wrong while reading, associating, aligning or evaluating trajectories.
///
/// Parsers name the file and the 1-based line of a malformed row.
#[derive(Debug, Error)]
pub enum EvalError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
    /// A row of a trajectory file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file (or the name given to in-memory text).
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the row.
        message: String,
    },
    /// The format could not be detected from the header and the columns.
    #[error("{path}: cannot detect the trajectory format ({reason}); force it with a format name")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// Why detection failed.
        reason: String,
    },
    /// A format name (for example on the command line) is not one of the known ones.
    #[error("unknown trajectory format {0:?} (expected tum, euroc-gt, euroc-pose, kitti, rpg-id or openvins)")]
    UnknownFormatName(String),
    /// A trajectory is empty or too short for the requested operation.
    #[error("{what}: needs at least {needed} poses, got {got}")]
    NotEnoughPoses {
        /// The operation.
        what: &'static str,
        /// Minimum number of poses.
        needed: usize,
        /// Number of poses available.
        got: usize,
    },
    /// No estimate pose could be associated with a reference pose.
    #[error("no matching timestamps between reference and estimate (max. difference {max_time_difference} s, offset {time_offset} s)")]
    NoMatches {
        /// The association tolerance (s).
        max_time_difference: f64,
        /// The time offset added to the estimate (s).
        time_offset: f64,
    },
    /// Two trajectories that must have the same length do not.
    #[error("trajectories have {reference} and {estimate} poses; they must be associated first")]
    LengthMismatch {
        /// Reference length.
        reference: usize,
        /// Estimate length.
        estimate: usize,
    },
    /// An option is out of range.
    #[error("invalid option: {0}")]
    InvalidOption(String),
    /// A value is not finite or otherwise invalid (non-unit quaternion, unsorted stamps, …).
    #[error("invalid trajectory: {0}")]
    InvalidTrajectory(String),
    /// The alignment problem is degenerate (for example a straight-line trajectory for SE(3)).
    #[error("alignment failed: {0}")]
    Alignment(#[from] GeometryError),
    /// The format cannot hold what is asked of it.
    #[error("cannot write {format}: {reason}")]
    UnsupportedWrite {
        /// The format name.
        format: &'static str,
        /// Why.
        reason: &'static str,
    },
}
