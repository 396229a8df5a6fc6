//! Error type shared by all solvers of [`crate::geometry`](super).

use std::fmt;

/// Errors reported by the multiple-view geometry solvers.
///
/// Solvers never panic on bad input; they return one of these variants instead.
#[derive(Debug, Clone, PartialEq)]
pub enum GeometryError {
    /// Fewer data than the method needs.
    NotEnoughData {
        /// Minimum number of data the method needs.
        needed: usize,
        /// Number of data that were given.
        got: usize,
    },
    /// Input slices that must be parallel have different lengths.
    LengthMismatch {
        /// Length of the first input.
        left: usize,
        /// Length of the second input.
        right: usize,
    },
    /// An input value is NaN / infinite or otherwise outside the domain of the method.
    InvalidInput(&'static str),
    /// The configuration is degenerate for this method (collinear / coplanar / coincident
    /// points, zero baseline, danger circle, ...): the answer would be arbitrary.
    Degenerate(&'static str),
    /// The rays of a triangulation (or the correspondences of a relative pose) have too
    /// little parallax: the depth is unobservable.
    InsufficientParallax {
        /// Parallax angle that was measured, in degrees.
        parallax_deg: f64,
        /// Minimum parallax angle that was required, in degrees.
        min_parallax_deg: f64,
    },
    /// A reconstructed point lies behind a camera (cheirality violated).
    NegativeDepth,
    /// The solver found no (real, physically valid) solution.
    NoSolution,
    /// A numerical routine (SVD, eigen-decomposition, linear solve) failed to converge or
    /// met a singular system.
    Numerical(&'static str),
}

impl fmt::Display for GeometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GeometryError::NotEnoughData { needed, got } => {
                write!(f, "not enough data: need at least {needed}, got {got}")
            }
            GeometryError::LengthMismatch { left, right } => {
                write!(f, "input length mismatch: {left} vs {right}")
            }
            GeometryError::InvalidInput(what) => write!(f, "invalid input: {what}"),
            GeometryError::Degenerate(what) => write!(f, "degenerate configuration: {what}"),
            GeometryError::InsufficientParallax {
                parallax_deg,
                min_parallax_deg,
            } => write!(
                f,
                "insufficient parallax: {parallax_deg:.4} deg < {min_parallax_deg:.4} deg"
            ),
            GeometryError::NegativeDepth => write!(f, "point behind a camera (negative depth)"),
            GeometryError::NoSolution => write!(f, "no valid solution"),
            GeometryError::Numerical(what) => write!(f, "numerical failure: {what}"),
        }
    }
}

impl std::error::Error for GeometryError {}

/// Result alias used throughout [`crate::geometry`](super).
pub type Result<T> = std::result::Result<T, GeometryError>;
