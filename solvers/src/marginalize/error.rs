//! Why a marginalisation failed.

use factorgraph::{ParameterBlockId, ProblemError, ResidualBlockId};
use thiserror::Error;

/// Why a marginalisation failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MarginalizationError {
    /// An id is unknown, or the problem is otherwise malformed.
    #[error("invalid problem: {0}")]
    Problem(#[from] ProblemError),
    /// An option is out of range.
    #[error("invalid marginalisation option: {0}")]
    InvalidOption(String),
    /// A residual block could not be evaluated at the current estimate.
    #[error("residual block {0:?} cannot be evaluated at the current estimate")]
    EvaluationFailed(ResidualBlockId),
    /// A block's manifold failed (plus-Jacobian) at the current estimate.
    #[error("the manifold of parameter block {0:?} failed at the current estimate")]
    ManifoldFailed(ParameterBlockId),
    /// The linearised information contains NaN or infinity.
    #[error("the linearised information is not finite")]
    NonFinite,
    /// The eigen-decomposition failed.
    #[error("eigen-decomposition failed: {0}")]
    Decomposition(String),
}
