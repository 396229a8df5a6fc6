//! Linear solvers for the trust-region subproblem
//! `min ‖J x − b‖² + ‖D x‖²  ⇔  (JᵀJ + D²) x = Jᵀ b`.

mod block_cholesky;
mod block_csc;
mod cholesky;
mod dense_cholesky;
mod dense_qr;
mod nested_dissection;
mod normal_equations;
pub(crate) mod schur;
mod sparse_cholesky;

use std::sync::Arc;

use factorgraph::BlockSparseMatrix;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub(crate) use dense_cholesky::{DenseLltInPlace, DenseNormalCholeskySolver};
pub(crate) use dense_qr::DenseQrSolver;
pub(crate) use normal_equations::NormalEquations;
pub(crate) use sparse_cholesky::SparseNormalCholeskySolver;

use crate::options::{LinearSolverKind, Options};

/// Whether every value is finite, without an early exit (so that it vectorises: values are
/// nearly always all finite).
#[inline]
pub(crate) fn all_finite(values: &[f64]) -> bool {
    values.iter().fold(true, |ok, v| ok & v.is_finite())
}

/// `Ok` when the solution `x` of `solver` is finite, else
/// [`LinearSolverError::NonFiniteSolution`].
pub(crate) fn finite_solution(x: &[f64], solver: &'static str) -> Result<(), LinearSolverError> {
    if all_finite(x) {
        Ok(())
    } else {
        Err(LinearSolverError::NonFiniteSolution { solver })
    }
}

/// Why a linear solve did not succeed.
///
/// Every variant but [`LinearSolverError::Fatal`] is recoverable
/// ([`LinearSolverError::is_recoverable`]): the system could not be solved at this
/// regularisation, so the strategy shrinks the trust region (raising the diagonal `D`) and
/// retries.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LinearSolverError {
    /// A Cholesky factorisation met a non-positive pivot: `JᵀJ + D²` is not numerically
    /// positive definite (rank-deficient Jacobian, too small a diagonal).
    #[error(
        "{solver}: the normal equations are not positive definite{}; the trust region shrinks \
         and the step is retried (a rank-deficient Jacobian: fix a gauge or add a prior)",
        pivot.map(|p| format!(" (pivot {p})")).unwrap_or_default()
    )]
    NotPositiveDefinite {
        /// The solver or factorisation that failed.
        solver: &'static str,
        /// The failing pivot (column of the factorised matrix), when the factorisation says.
        pivot: Option<usize>,
    },
    /// The Schur complement could not be formed: the eliminated block `H_ee` of one chunk is
    /// singular (a point seen too few times, or a zero diagonal).
    #[error(
        "Schur elimination: the eliminated block H_ee of chunk {chunk} is singular; the trust \
         region shrinks and the step is retried (check that every eliminated block is observed)"
    )]
    SingularEliminatedBlock {
        /// The elimination chunk.
        chunk: usize,
    },
    /// A block of the block-Jacobi preconditioner of the iterative Schur solver is not
    /// positive definite.
    #[error(
        "iterative Schur: preconditioner block {block} is not positive definite; the trust \
         region shrinks and the step is retried"
    )]
    SingularPreconditionerBlock {
        /// The f-block.
        block: usize,
    },
    /// The solve finished but its solution has a NaN or infinite entry.
    #[error(
        "{solver} produced a non-finite solution; the trust region shrinks and the step is retried"
    )]
    NonFiniteSolution {
        /// The solver that produced it.
        solver: &'static str,
    },
    /// A user linear solver's own recoverable failure.
    #[error("custom linear solver failed: {0}; the trust region shrinks and the step is retried")]
    Custom(String),
    /// An unrecoverable error; the solve terminates.
    #[error("linear solver failed fatally: {0}")]
    Fatal(String),
}

impl LinearSolverError {
    /// Whether a retry with a larger regularisation may succeed (every variant but
    /// [`LinearSolverError::Fatal`]).
    pub fn is_recoverable(&self) -> bool {
        !matches!(self, LinearSolverError::Fatal(_))
    }
}

/// Statistics of a successful solve.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinearSolverSummary {
    /// Iterations of an iterative solver (`0` for a direct one).
    pub iterations: usize,
}

/// Solves the trust-region subproblem of every step,
///
/// ```text
/// min ‖J x − b‖² + ‖D x‖²   ⇔   (JᵀJ + D²) x = Jᵀ b
/// ```
///
/// with `J` the block-sparse Jacobian (rows: residual blocks; columns: the variable blocks'
/// tangent spaces, in the program's column order — see [`LinearSolverContext`]) and `D` a
/// diagonal (`d`, one entry per column; zero for a Gauss-Newton step). Plug one in with
/// [`LinearSolverKind::Custom`] and [`Options::custom_linear_solver`].
pub trait LinearSolver: Send {
    /// Writes the solution into `x` (length: columns).
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError>;

    /// Name of the fill-reducing ordering, if the solver uses one (reported in the summary).
    fn ordering(&self) -> &str {
        ""
    }
}

/// What a custom linear solver is created with, once per solve.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinearSolverContext {
    /// Threads of the solve (the solver runs inside a rayon pool of this size).
    pub num_threads: usize,
    /// With [`Options::linear_solver_ordering`], the number of column blocks of each group in
    /// column order (the columns follow the groups, first group first); empty otherwise (slot
    /// order).
    pub group_sizes: Vec<usize>,
}

/// Creates a custom linear solver for each solve.
type LinearSolverFactory = dyn Fn(&LinearSolverContext) -> Box<dyn LinearSolver> + Send + Sync;

/// A user-provided linear solver for [`LinearSolverKind::Custom`]: a name and a factory called
/// once per solve. Cloning shares the factory; it is not serialised.
///
/// ```
/// use factorgraph::BlockSparseMatrix;
/// use solvers::{CustomLinearSolver, LinearSolver, LinearSolverError, LinearSolverSummary};
/// /// Jacobi iterations on the normal equations (an illustration, not a good solver).
/// struct Jacobi;
/// impl LinearSolver for Jacobi {
///     fn solve(&mut self, j: &BlockSparseMatrix, b: &[f64], d: &[f64], x: &mut [f64])
///         -> Result<LinearSolverSummary, LinearSolverError> {
///         let mut norms = vec![0.0; x.len()];
///         j.squared_column_norms(&mut norms);
///         let mut jtb = vec![0.0; x.len()];
///         j.transpose_multiply(b, &mut jtb);
///         for k in 0..x.len() {
///             x[k] = jtb[k] / (norms[k] + d[k] * d[k]);
///         }
///         Ok(LinearSolverSummary { iterations: 1 })
///     }
/// }
/// let custom = CustomLinearSolver::new("jacobi", |_| Box::new(Jacobi));
/// assert_eq!(custom.name(), "jacobi");
/// ```
#[derive(Clone)]
pub struct CustomLinearSolver {
    name: String,
    factory: Arc<LinearSolverFactory>,
}

impl CustomLinearSolver {
    /// A custom solver called `name`, built by `factory` at the start of every solve.
    pub fn new(
        name: impl Into<String>,
        factory: impl Fn(&LinearSolverContext) -> Box<dyn LinearSolver> + Send + Sync + 'static,
    ) -> Self {
        Self {
            name: name.into(),
            factory: Arc::new(factory),
        }
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    pub(crate) fn create(&self, context: &LinearSolverContext) -> Box<dyn LinearSolver> {
        (self.factory)(context)
    }
}

impl std::fmt::Debug for CustomLinearSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CustomLinearSolver")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl PartialEq for CustomLinearSolver {
    /// Equal when they share the factory.
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.factory, &other.factory)
    }
}

/// The solver `options` select; Schur solvers eliminate the first `num_e_blocks` column blocks.
pub(crate) fn create(
    options: &Options,
    num_threads: usize,
    num_e_blocks: usize,
    group_sizes: Vec<usize>,
) -> Result<Box<dyn LinearSolver>, crate::SolveError> {
    use schur::{IterativeSchurSolver, ReducedSolver, SchurSolver};
    Ok(match options.linear_solver {
        LinearSolverKind::DenseQr => Box::new(DenseQrSolver),
        LinearSolverKind::DenseNormalCholesky => Box::new(DenseNormalCholeskySolver::default()),
        LinearSolverKind::SparseNormalCholesky => Box::new(SparseNormalCholeskySolver::new(
            num_threads,
            options.fill_reducing_ordering,
        )),
        LinearSolverKind::DenseSchur => Box::new(SchurSolver::new(
            ReducedSolver::Dense,
            num_e_blocks,
            num_threads,
        )),
        LinearSolverKind::SparseSchur => Box::new(SchurSolver::new(
            ReducedSolver::Sparse(options.fill_reducing_ordering),
            num_e_blocks,
            num_threads,
        )),
        LinearSolverKind::IterativeSchur => Box::new(IterativeSchurSolver::new(
            num_e_blocks,
            num_threads,
            options.preconditioner,
            options.max_linear_solver_iterations,
            options.min_linear_solver_iterations,
            options.eta,
        )),
        LinearSolverKind::Custom => match &options.custom_linear_solver {
            Some(custom) => custom.create(&LinearSolverContext {
                num_threads,
                group_sizes,
            }),
            None => {
                return Err(crate::SolveError::InvalidOption(
                    "linear_solver is Custom but custom_linear_solver is None".into(),
                ))
            }
        },
    })
}
