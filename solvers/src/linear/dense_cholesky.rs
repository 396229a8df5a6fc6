//! Dense Cholesky of the normal equations (small problems).

use factorgraph::program::BlockSparseMatrix;
use faer::prelude::*;
use faer::{Mat, Side};

use super::cholesky::dense_pivot;
use super::{LinearSolver, LinearSolverError, LinearSolverSummary};

/// `(JᵀJ + D²) = LLᵀ`, dense.
#[derive(Debug, Default)]
pub(crate) struct DenseNormalCholeskySolver {
    hessian: Vec<f64>,
}

impl LinearSolver for DenseNormalCholeskySolver {
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError> {
        let n = jacobian.num_cols();
        dense_normal_matrix(jacobian, &mut self.hessian);
        for j in 0..n {
            self.hessian[j * n + j] += d[j] * d[j];
        }
        let h = Mat::<f64>::from_fn(n, n, |i, j| self.hessian[i * n + j]);
        let mut g = vec![0.0; n];
        jacobian.transpose_multiply(b, &mut g);
        let mut rhs = Mat::<f64>::from_fn(n, 1, |i, _| g[i]);
        let llt = h
            .llt(Side::Lower)
            .map_err(|e| LinearSolverError::NotPositiveDefinite {
                solver: "dense normal Cholesky",
                pivot: dense_pivot(e),
            })?;
        llt.solve_in_place(rhs.as_mut());
        for (j, xj) in x.iter_mut().enumerate() {
            *xj = rhs[(j, 0)];
        }
        if x.iter().all(|v| v.is_finite()) {
            Ok(LinearSolverSummary { iterations: 1 })
        } else {
            Err(LinearSolverError::NonFiniteSolution {
                solver: "dense normal Cholesky",
            })
        }
    }
}

/// `H = JᵀJ` as a dense row-major `n × n` matrix (both triangles).
pub(crate) fn dense_normal_matrix(jacobian: &BlockSparseMatrix, h: &mut Vec<f64>) {
    let s = &*jacobian.structure;
    let n = s.num_cols();
    h.clear();
    h.resize(n * n, 0.0);
    for row in &s.rows {
        let m = row.block.size;
        for a in &row.cells {
            let ca = s.cols[a.col];
            let va = &jacobian.values[a.offset..a.offset + m * ca.size];
            for bcell in &row.cells {
                let cb = s.cols[bcell.col];
                let vb = &jacobian.values[bcell.offset..bcell.offset + m * cb.size];
                for k in 0..m {
                    let ra = &va[k * ca.size..(k + 1) * ca.size];
                    let rb = &vb[k * cb.size..(k + 1) * cb.size];
                    for (i, ai) in ra.iter().enumerate() {
                        let hrow = &mut h[(ca.position + i) * n + cb.position..][..cb.size];
                        for (hv, bj) in hrow.iter_mut().zip(rb) {
                            *hv += ai * bj;
                        }
                    }
                }
            }
        }
    }
}
