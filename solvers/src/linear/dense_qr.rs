//! Dense QR of the augmented Jacobian `[J; D] x ≈ [b; 0]` (most accurate; small problems).

use factorgraph::program::BlockSparseMatrix;
use faer::prelude::*;
use faer::Mat;

use super::{finite_solution, LinearSolver, LinearSolverError, LinearSolverSummary};

/// Householder QR of the dense augmented Jacobian.
#[derive(Debug, Default)]
pub(crate) struct DenseQrSolver;

impl LinearSolver for DenseQrSolver {
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError> {
        let m = jacobian.num_rows();
        let n = jacobian.num_cols();
        let dense = jacobian.to_dense();
        let a = Mat::<f64>::from_fn(m + n, n, |i, j| {
            if i < m {
                dense[i * n + j]
            } else if i - m == j {
                d[j]
            } else {
                0.0
            }
        });
        let mut rhs = Mat::<f64>::from_fn(m + n, 1, |i, _| if i < m { b[i] } else { 0.0 });
        let qr = a.col_piv_qr();
        qr.solve_lstsq_in_place(rhs.as_mut());
        for (j, xj) in x.iter_mut().enumerate() {
            *xj = rhs[(j, 0)];
        }
        finite_solution(x, "dense QR")?;
        Ok(LinearSolverSummary { iterations: 1 })
    }
}
