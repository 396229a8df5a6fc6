//! Errors raised while building or evaluating a problem.

use thiserror::Error;

/// What went wrong when building or evaluating a [`Problem`](crate::Problem).
///
/// Every variant names the offending block or residual so the caller can act on it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ProblemError {
    /// A parameter block id that is not (or no longer) in the problem.
    #[error("unknown parameter block {0:?} (never added, or removed)")]
    UnknownParameterBlock(crate::ParameterBlockId),
    /// A residual block id that is not (or no longer) in the problem.
    #[error("unknown residual block {0:?} (never added, or removed)")]
    UnknownResidualBlock(crate::ResidualBlockId),
    /// The cost function expects a different number of parameter blocks.
    #[error("cost function takes {expected} parameter blocks but {actual} were given")]
    WrongNumberOfBlocks {
        /// Blocks the cost function declares.
        expected: usize,
        /// Blocks passed.
        actual: usize,
    },
    /// A parameter block's size differs from what the cost function declares.
    #[error("parameter block {index} of the residual has size {actual}, the cost function expects {expected}")]
    WrongBlockSize {
        /// Position of the block in the residual's block list.
        index: usize,
        /// Size the cost function declares.
        expected: usize,
        /// Size of the block passed.
        actual: usize,
    },
    /// A cost function with tangent-space Jacobians does not match the block's manifold.
    #[error("cost function gives tangent Jacobians with {expected} columns for block {index}, but its manifold has tangent size {actual}")]
    WrongTangentSize {
        /// Position of the block in the residual's block list.
        index: usize,
        /// Tangent size the cost function declares.
        expected: usize,
        /// Tangent size of the block's manifold.
        actual: usize,
    },
    /// The same parameter block appears twice in one residual block.
    #[error("parameter block {0:?} appears more than once in the same residual block")]
    DuplicateBlock(crate::ParameterBlockId),
    /// A manifold whose ambient size differs from the block's size.
    #[error("manifold has ambient size {manifold}, the parameter block has size {block}")]
    ManifoldSizeMismatch {
        /// Ambient size of the manifold.
        manifold: usize,
        /// Size of the parameter block.
        block: usize,
    },
    /// Values of the wrong length were passed for a block.
    #[error("{actual} values given for a parameter block of size {expected}")]
    WrongValueCount {
        /// Size of the block.
        expected: usize,
        /// Number of values given.
        actual: usize,
    },
    /// A coordinate index outside the block (bounds).
    #[error("coordinate {index} is out of range for a parameter block of size {size}")]
    CoordinateOutOfRange {
        /// The index given.
        index: usize,
        /// Size of the block.
        size: usize,
    },
    /// A parameter value is NaN or infinite.
    #[error("parameter block {block:?} has a non-finite value at coordinate {index}")]
    NonFiniteValue {
        /// The block.
        block: crate::ParameterBlockId,
        /// The coordinate.
        index: usize,
    },
    /// A parameter block of size zero.
    #[error("parameter block {0:?} has size zero")]
    EmptyBlock(crate::ParameterBlockId),
    /// A value lies outside its bounds, or a lower bound exceeds the upper bound.
    #[error("parameter block {block:?} coordinate {index}: value {value} is outside the bounds [{lower}, {upper}]")]
    InfeasibleValue {
        /// The block.
        block: crate::ParameterBlockId,
        /// The coordinate.
        index: usize,
        /// Its value.
        value: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// A cost function could not be evaluated (returned `false` or non-finite values).
    #[error("residual block {0:?} could not be evaluated at the current parameters (returned false or non-finite values)")]
    EvaluationFailed(crate::ResidualBlockId),
    /// A block's manifold could not compute its plus-Jacobian at the current values.
    #[error("the manifold of parameter block {0:?} failed at the current values")]
    ManifoldFailed(crate::ParameterBlockId),
    /// An ordering that is not a permutation of the variable parameter blocks.
    #[error("invalid ordering: {0}")]
    InvalidOrdering(String),
    /// A block's values are not a valid value of the requested type (see
    /// [`BlockValue`](crate::value::BlockValue)).
    #[error("parameter block {block:?} does not hold a valid value: {source}")]
    InvalidValue {
        /// The block.
        block: crate::ParameterBlockId,
        /// Why.
        source: crate::value::ValueError,
    },
    /// The problem's structure changed after a program was built from it.
    #[error("the problem's structure changed after the program was built; rebuild it")]
    StaleProgram,
    /// A [`StateSnapshot`](crate::StateSnapshot) taken before parameter blocks were added or
    /// removed.
    #[error("the snapshot was taken before parameter blocks were added or removed")]
    StaleSnapshot,
}
