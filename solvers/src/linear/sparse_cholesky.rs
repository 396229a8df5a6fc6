//! Sparse Cholesky of the normal equations through faer, with an AMD fill-reducing ordering and
//! the symbolic factorisation computed once and reused.

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use factorgraph::program::{BlockSparseMatrix, BlockStructure};

use super::{LinearSolver, LinearSolverError, LinearSolverSummary, NormalEquations};

/// `(JᵀJ + D²) = LLᵀ` with faer's sparse Cholesky (simplicial or supernodal, chosen by faer).
pub(crate) struct SparseNormalCholeskySolver {
    par: Par,
    state: Option<State>,
}

struct State {
    structure: Arc<BlockStructure>,
    normal: NormalEquations,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    buffer: MemBuffer,
}

impl SparseNormalCholeskySolver {
    pub fn new(num_threads: usize) -> Self {
        Self {
            par: if num_threads > 1 {
                Par::rayon(num_threads)
            } else {
                Par::Seq
            },
            state: None,
        }
    }

    fn prepare(&mut self, structure: &Arc<BlockStructure>) -> Result<(), LinearSolverError> {
        if let Some(state) = &self.state {
            if Arc::ptr_eq(&state.structure, structure) {
                return Ok(());
            }
        }
        let normal = NormalEquations::new(structure);
        let n = normal.dim();
        let symbolic_h = SymbolicSparseColMatRef::new_checked(n, n, &normal.col_ptr, None, &normal.row_idx);
        let symbolic = factorize_symbolic_cholesky(
            symbolic_h,
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| LinearSolverError::Fatal(format!("symbolic Cholesky failed: {e:?}")))?;
        let req = symbolic
            .factorize_numeric_llt_scratch::<f64>(self.par, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, self.par));
        let buffer = MemBuffer::try_new(req)
            .map_err(|e| LinearSolverError::Fatal(format!("cannot allocate Cholesky workspace: {e:?}")))?;
        self.state = Some(State {
            structure: Arc::clone(structure),
            l_values: vec![0.0; symbolic.len_val()],
            normal,
            symbolic,
            buffer,
        });
        Ok(())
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
        self.prepare(&jacobian.structure)?;
        let par = self.par;
        let Some(state) = self.state.as_mut() else {
            return Err(LinearSolverError::Fatal("sparse Cholesky not initialised".into()));
        };
        state.normal.compute(jacobian, d);
        jacobian.transpose_multiply(b, x);
        let n = state.normal.dim();
        let h = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(n, n, &state.normal.col_ptr, None, &state.normal.row_idx),
            &state.normal.values,
        );
        let stack = MemStack::new(&mut state.buffer);
        let llt = state
            .symbolic
            .factorize_numeric_llt(
                &mut state.l_values,
                h,
                Side::Lower,
                LltRegularization::default(),
                par,
                stack,
                Default::default(),
            )
            .map_err(|e| LinearSolverError::Failure(format!("sparse Cholesky failed: {e:?}")))?;
        let rhs = MatMut::from_column_major_slice_mut(x, n, 1);
        llt.solve_in_place_with_conj(Conj::No, rhs, par, MemStack::new(&mut state.buffer));
        if x.iter().all(|v| v.is_finite()) {
            Ok(LinearSolverSummary { iterations: 1 })
        } else {
            Err(LinearSolverError::Failure("sparse Cholesky produced a non-finite solution".into()))
        }
    }

    fn ordering(&self) -> &str {
        "AMD"
    }
}
