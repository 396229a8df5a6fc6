//! Sparse Cholesky of the normal equations `(JᵀJ + D²) x = Jᵀb` through faer, with a
//! fill-reducing ordering and the symbolic factorisation computed once and reused.

use std::sync::Arc;

use factorgraph::program::{BlockSparseMatrix, BlockStructure};
use faer::Par;

use super::cholesky::SparseCholesky;
use super::{LinearSolver, LinearSolverError, LinearSolverSummary, NormalEquations};
use crate::options::FillReducingOrdering;

/// `(JᵀJ + D²) = LLᵀ` with faer's sparse Cholesky (simplicial or supernodal, chosen by faer).
pub(crate) struct SparseNormalCholeskySolver {
    par: Par,
    ordering: FillReducingOrdering,
    ordering_name: &'static str,
    state: Option<(Arc<BlockStructure>, NormalEquations, SparseCholesky)>,
}

impl SparseNormalCholeskySolver {
    pub fn new(num_threads: usize, ordering: FillReducingOrdering) -> Self {
        Self {
            par: if num_threads > 1 {
                Par::rayon(num_threads)
            } else {
                Par::Seq
            },
            ordering,
            ordering_name: "",
            state: None,
        }
    }
}

impl LinearSolver for SparseNormalCholeskySolver {
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError> {
        let fresh = !matches!(&self.state, Some((s, _, _)) if Arc::ptr_eq(s, &jacobian.structure));
        if fresh {
            let normal = NormalEquations::new(&jacobian.structure);
            let cholesky = SparseCholesky::new(&normal.pattern, self.ordering, self.par)?;
            self.ordering_name = cholesky.ordering_name();
            self.state = Some((Arc::clone(&jacobian.structure), normal, cholesky));
        }
        let Some((_, normal, cholesky)) = self.state.as_mut() else {
            return Err(LinearSolverError::Fatal(
                "sparse Cholesky not initialised".into(),
            ));
        };
        normal.compute(jacobian, d);
        jacobian.transpose_multiply(b, x);
        cholesky.factorize_and_solve(&normal.pattern, &normal.values, x)?;
        Ok(LinearSolverSummary { iterations: 1 })
    }

    fn ordering(&self) -> &str {
        if self.ordering_name.is_empty() {
            match self.ordering {
                FillReducingOrdering::Amd => "AMD",
                FillReducingOrdering::NestedDissection => "nested dissection",
                FillReducingOrdering::Automatic => "automatic",
            }
        } else {
            self.ordering_name
        }
    }
}
