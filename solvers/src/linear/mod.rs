//! Linear solvers for the trust-region subproblem
//! `min ‖J x − b‖² + ‖D x‖²  ⇔  (JᵀJ + D²) x = Jᵀ b`.

mod block_csc;
mod cholesky;
mod dense_cholesky;
mod dense_qr;
mod nested_dissection;
mod normal_equations;
pub(crate) mod schur;
mod sparse_cholesky;

use factorgraph::program::BlockSparseMatrix;

pub(crate) use dense_cholesky::DenseNormalCholeskySolver;
pub(crate) use dense_qr::DenseQrSolver;
pub(crate) use normal_equations::NormalEquations;
pub(crate) use sparse_cholesky::SparseNormalCholeskySolver;

use crate::options::{LinearSolverKind, Options};

/// Outcome of a linear solve that did not succeed.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum LinearSolverError {
    /// The system could not be solved at this regularisation (e.g. not positive definite);
    /// the strategy should shrink the radius and retry.
    Failure(String),
    /// An unrecoverable error; the solve terminates.
    Fatal(String),
}

/// Statistics of a successful solve.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinearSolverSummary {
    pub iterations: usize,
}

/// Solves `(JᵀJ + D²) x = Jᵀ b`.
pub(crate) trait LinearSolver: Send {
    /// `d` is the diagonal `D` (length: columns); `x` receives the solution.
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError>;

    /// Name of the fill-reducing ordering, if the solver uses one.
    fn ordering(&self) -> &str {
        ""
    }
}

/// The solver `options` select; Schur solvers eliminate the first `num_e_blocks` column blocks.
pub(crate) fn create(
    options: &Options,
    num_threads: usize,
    num_e_blocks: usize,
) -> Box<dyn LinearSolver> {
    use schur::{IterativeSchurSolver, ReducedSolver, SchurSolver};
    match options.linear_solver {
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
    }
}
