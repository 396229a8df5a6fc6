//! Errors that prevent a solve from starting.

use factorgraph::ProblemError;
use thiserror::Error;

/// Why [`solve`](crate::solve) could not run. Failures *during* the solve (a linear solver that
/// breaks down, steps that cannot be evaluated) are not errors: they end the solve with
/// [`Termination::Failure`](crate::Termination::Failure) and a message in the summary.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SolveError {
    /// An option is out of range.
    #[error("invalid solver option: {0}")]
    InvalidOption(String),
    /// The problem is malformed (non-finite values, infeasible bounds, …).
    #[error("invalid problem: {0}")]
    Problem(#[from] ProblemError),
    /// The cost could not be evaluated at the initial values.
    #[error("the cost cannot be evaluated at the initial values: {0}")]
    InitialEvaluationFailed(ProblemError),
    /// The thread pool could not be created.
    #[error("cannot create a thread pool: {0}")]
    ThreadPool(String),
}
