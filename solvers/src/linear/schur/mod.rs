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

use super::cholesky::SparseCholesky;
use super::{DenseLltInPlace, LinearSolver, LinearSolverError, LinearSolverSummary};
use crate::options::FillReducingOrdering;

/// How the reduced system is factorised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ReducedSolver {
    Dense,
    Sparse(FillReducingOrdering),
}

/// `DenseSchur` and `SparseSchur`.
pub(crate) struct SchurSolver {
    reduced: ReducedSolver,
    num_e_blocks: usize,
    num_threads: usize,
    par: Par,
    kernels: KernelChoice,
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
    cholesky: Option<SparseCholesky>,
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

    fn prepare(&mut self, jacobian: &BlockSparseMatrix) -> Result<(), LinearSolverError> {
        if let Some(s) = &self.state {
            if Arc::ptr_eq(&s.jacobian_structure, &jacobian.structure) {
                return Ok(());
            }
        }
        let structure = Arc::new(SchurStructure::new(&jacobian.structure, self.num_e_blocks)?);
        let cholesky = match self.reduced {
            ReducedSolver::Sparse(ordering) => {
                let c = SparseCholesky::new(&structure.pattern, ordering, self.par)?;
                self.ordering_name = c.ordering_name();
                Some(c)
            }
            ReducedSolver::Dense => None,
        };
        let nnz = structure.pattern.nnz();
        let nf = structure.pattern.dim();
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
        let par = self.par;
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
        match &mut state.cholesky {
            Some(c) => {
                pattern.blocks_to_csc(&state.s_blocks, &mut state.s_values);
                c.factorize_and_solve(pattern, &state.s_values, &mut state.rhs)?
            }
            None => {
                pattern.blocks_to_dense_lower(&state.s_blocks, &mut state.dense);
                state.dense_llt.factorize_and_solve(
                    &mut state.dense,
                    pattern.dim(),
                    &mut state.rhs,
                    par,
                )?;
            }
        }
        x[structure.e_end..].copy_from_slice(&state.rhs);
        state.eliminator.back_substitute(jacobian, x);
        if x.iter().all(|v| v.is_finite()) {
            Ok(LinearSolverSummary { iterations: 1 })
        } else {
            Err(LinearSolverError::NonFiniteSolution {
                solver: "Schur complement",
            })
        }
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
        let cholesky = state
            .cholesky
            .as_mut()
            .ok_or_else(|| LinearSolverError::Fatal("no factorization".into()))?;
        cholesky.factorize_and_solve(pattern, &state.s_values, &mut state.rhs)
    }
}
