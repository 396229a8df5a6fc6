//! Schur-complement solvers for problems with an independent set of eliminated blocks
//! (points in bundle adjustment): the reduced camera system
//! `S x_f = r`, `S = H_ff − H_fe H_ee⁻¹ H_ef`, solved densely, sparsely or by conjugate gradients
//! without forming `S`, followed by back-substitution for the eliminated blocks.

mod eliminator;
mod iterative;
mod kernels;
mod product;
mod sizes;
mod structure;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use factorgraph::program::{BlockSparseMatrix, BlockStructure};
use faer::Par;

use eliminator::{SchurEliminator, SchurTarget};
pub(crate) use iterative::IterativeSchurSolver;
use sizes::KernelChoice;
use structure::SchurStructure;

use super::block_csc;
use super::cholesky::SparseCholesky;
use super::{
    finite_solution, DenseLltInPlace, LinearSolver, LinearSolverError, LinearSolverSummary,
};
use crate::options::FillReducingOrdering;

/// How the reduced system is factorised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ReducedSolver {
    Dense,
    Sparse(FillReducingOrdering),
}

/// A sparse reduced system of at most this dimension whose lower triangle is at least
/// [`DENSE_REDUCED_MIN_FILL`] full is factorised densely (bundle adjustment with tens of cameras
/// that all share points: problem-49's S is 441 × 441 and full). The factor would be dense
/// anyway; the dense `LLᵀ` skips the supernodal bookkeeping and the permuted copy of S.
const DENSE_REDUCED_MAX_DIMENSION: usize = 1500;
/// See [`DENSE_REDUCED_MAX_DIMENSION`].
const DENSE_REDUCED_MIN_FILL: f64 = 0.6;
/// Dense reduced systems smaller than this are factorised on one thread.
const DENSE_REDUCED_PARALLEL_MIN_DIMENSION: usize = 1000;

/// Whether the sparse Schur solver factorises the reduced system of `pattern` densely.
fn is_nearly_dense(pattern: &block_csc::SymmetricBlockPattern) -> bool {
    let n = pattern.dim();
    n <= DENSE_REDUCED_MAX_DIMENSION
        && pattern.nnz() as f64 >= DENSE_REDUCED_MIN_FILL * (n * (n + 1) / 2) as f64
}

/// `DenseSchur` and `SparseSchur`.
pub(crate) struct SchurSolver {
    reduced: ReducedSolver,
    num_e_blocks: usize,
    num_threads: usize,
    par: Par,
    kernels: KernelChoice,
    /// A nearly dense sparse reduced system is factorised densely ([`is_nearly_dense`]).
    auto_dense: bool,
    state: Option<State>,
    ordering_name: &'static str,
}

struct State {
    jacobian_structure: Arc<BlockStructure>,
    eliminator: SchurEliminator,
    s_blocks: Vec<f64>,
    s_values: Vec<f64>,
    rhs: Vec<f64>,
    dense: Vec<f64>,
    /// The dense factorisation of S (its workspace kept between solves).
    dense_llt: DenseLltInPlace,
    /// Threads of the dense factorisation.
    dense_par: Par,
    /// The sparse factorisation of S; `None`: S is factorised densely.
    cholesky: Option<SparseCholesky>,
}

impl State {
    /// Factorises the S in `s_blocks` (over `pattern`) and overwrites `rhs` with the reduced
    /// step.
    fn factorize_and_solve(
        &mut self,
        pattern: &block_csc::SymmetricBlockPattern,
    ) -> Result<(), LinearSolverError> {
        match &mut self.cholesky {
            Some(c) => {
                pattern.blocks_to_csc(&self.s_blocks, &mut self.s_values);
                c.factorize_and_solve(pattern, &self.s_values, &mut self.rhs)
            }
            None => {
                pattern.blocks_to_dense_lower(&self.s_blocks, &mut self.dense);
                self.dense_llt.factorize_and_solve(
                    &mut self.dense,
                    pattern.dim(),
                    &mut self.rhs,
                    self.dense_par,
                )
            }
        }
    }
}

impl SchurSolver {
    pub fn new(reduced: ReducedSolver, num_e_blocks: usize, num_threads: usize) -> Self {
        Self {
            reduced,
            num_e_blocks,
            num_threads,
            par: if num_threads > 1 {
                Par::rayon(num_threads)
            } else {
                Par::Seq
            },
            kernels: KernelChoice::Specialized,
            auto_dense: true,
            state: None,
            ordering_name: "",
        }
    }

    /// The same solver running the kernels `kernels` (tests compare the instantiations).
    #[cfg(test)]
    pub fn with_kernels(mut self, kernels: KernelChoice) -> Self {
        self.kernels = kernels;
        self
    }

    /// The same solver always factorising a sparse reduced system sparsely (tests of the
    /// sparse path on small, dense patterns).
    #[cfg(test)]
    pub fn without_auto_dense(mut self) -> Self {
        self.auto_dense = false;
        self
    }

    fn prepare(&mut self, jacobian: &BlockSparseMatrix) -> Result<(), LinearSolverError> {
        if let Some(s) = &self.state {
            if Arc::ptr_eq(&s.jacobian_structure, &jacobian.structure) {
                return Ok(());
            }
        }
        let structure = Arc::new(SchurStructure::new(&jacobian.structure, self.num_e_blocks)?);
        let cholesky = match self.reduced {
            ReducedSolver::Sparse(_) if self.auto_dense && is_nearly_dense(&structure.pattern) => {
                self.ordering_name = "none (dense reduced system)";
                None
            }
            ReducedSolver::Sparse(ordering) => {
                let c = SparseCholesky::new(&structure.pattern, ordering, self.par)?;
                self.ordering_name = c.ordering_name();
                Some(c)
            }
            ReducedSolver::Dense => None,
        };
        // The CSC copy of S only feeds the sparse factorisation.
        let nnz = if cholesky.is_some() {
            structure.pattern.nnz()
        } else {
            0
        };
        let nf = structure.pattern.dim();
        let dense_par =
            if self.reduced == ReducedSolver::Dense || nf >= DENSE_REDUCED_PARALLEL_MIN_DIMENSION {
                self.par
            } else {
                Par::Seq
            };
        self.state = Some(State {
            jacobian_structure: Arc::clone(&jacobian.structure),
            eliminator: SchurEliminator::new(
                Arc::clone(&structure),
                self.num_threads,
                self.kernels,
            ),
            s_blocks: vec![0.0; structure.pattern.block_storage_len],
            s_values: vec![0.0; nnz],
            rhs: vec![0.0; nf],
            dense: Vec::new(),
            dense_llt: DenseLltInPlace::default(),
            dense_par,
            cholesky,
        });
        Ok(())
    }
}

impl LinearSolver for SchurSolver {
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError> {
        self.prepare(jacobian)?;
        let Some(state) = self.state.as_mut() else {
            return Err(LinearSolverError::Fatal(
                "Schur solver not initialised".into(),
            ));
        };
        let structure = Arc::clone(&state.eliminator.structure);
        let pattern = &structure.pattern;
        state.eliminator.eliminate(
            jacobian,
            b,
            d,
            SchurTarget::Full(pattern),
            &mut state.s_blocks,
            &mut state.rhs,
        )?;
        state.factorize_and_solve(pattern)?;
        x[structure.e_end..].copy_from_slice(&state.rhs);
        state.eliminator.back_substitute(jacobian, x);
        finite_solution(x, "Schur complement")?;
        Ok(LinearSolverSummary { iterations: 1 })
    }

    fn ordering(&self) -> &str {
        match self.reduced {
            ReducedSolver::Dense => "",
            ReducedSolver::Sparse(_) => self.ordering_name,
        }
    }
}

/// Conjugate-gradient iterations of [`SchurPhases::solve_iterative`].
const ITERATIVE_BENCH_ITERATIONS: usize = 10;

/// The phases of a sparse-Schur solve, separately (for benchmarks): elimination into S, then
/// factorisation of S and back-substitution; and whole direct and iterative Schur solves.
#[doc(hidden)]
pub struct SchurPhases {
    solver: SchurSolver,
    iterative: IterativeSchurSolver,
}

#[doc(hidden)]
impl SchurPhases {
    /// A sparse-Schur solver eliminating the first `num_e_blocks` column blocks.
    pub fn new(num_e_blocks: usize, num_threads: usize) -> Self {
        Self {
            solver: SchurSolver::new(
                ReducedSolver::Sparse(FillReducingOrdering::Automatic),
                num_e_blocks,
                num_threads,
            ),
            iterative: IterativeSchurSolver::new(
                num_e_blocks,
                num_threads,
                crate::options::Preconditioner::SchurJacobi,
                ITERATIVE_BENCH_ITERATIONS,
                ITERATIVE_BENCH_ITERATIONS,
                0.0,
            ),
        }
    }

    /// One whole sparse-Schur solve of `(JᵀJ + D²) x = Jᵀ b` into `x` (elimination,
    /// factorisation, back-substitution).
    pub fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        self.solver.solve(jacobian, b, d, x).map(|_| ())
    }

    /// One whole iterative-Schur solve (Schur-Jacobi preconditioner, exactly
    /// `ITERATIVE_BENCH_ITERATIONS` = 10 conjugate-gradient iterations, so that the work does
    /// not depend on rounding).
    pub fn solve_iterative(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        self.iterative.solve(jacobian, b, d, x).map(|_| ())
    }

    /// Forms S and the reduced right-hand side.
    pub fn eliminate(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
    ) -> Result<(), LinearSolverError> {
        self.solver.prepare(jacobian)?;
        let not_prepared = || LinearSolverError::Fatal("Schur phases not prepared".into());
        let state = self.solver.state.as_mut().ok_or_else(not_prepared)?;
        let structure = Arc::clone(&state.eliminator.structure);
        state.eliminator.eliminate(
            jacobian,
            b,
            d,
            SchurTarget::Full(&structure.pattern),
            &mut state.s_blocks,
            &mut state.rhs,
        )
    }

    /// Factorises the S formed by [`SchurPhases::eliminate`] and solves for the reduced step
    /// (the right-hand side is consumed).
    pub fn factorize(&mut self) -> Result<(), LinearSolverError> {
        let not_prepared = || LinearSolverError::Fatal("Schur phases not prepared".into());
        let state = self.solver.state.as_mut().ok_or_else(not_prepared)?;
        let structure = Arc::clone(&state.eliminator.structure);
        let pattern = &structure.pattern;
        pattern.blocks_to_csc(&state.s_blocks, &mut state.s_values);
        state.factorize_and_solve(pattern)
    }
}
