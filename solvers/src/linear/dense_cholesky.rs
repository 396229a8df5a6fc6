//! Dense Cholesky of the normal equations (small problems).

use factorgraph::program::BlockSparseMatrix;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::prelude::*;
use faer::{Mat, MatMut, Par, Side};

use super::cholesky::dense_pivot;
use super::{finite_solution, LinearSolver, LinearSolverError, LinearSolverSummary};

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
        finite_solution(x, "dense normal Cholesky")?;
        Ok(LinearSolverSummary { iterations: 1 })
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

/// Dense `A x = b` for a symmetric positive definite `A`, factorised in place (`A = L Lᵀ` into
/// the lower triangle of `A`'s storage) with a workspace kept between solves: the reduced
/// system of the dense Schur solver, solved every iteration without allocating or copying `A`.
#[derive(Default)]
pub(crate) struct DenseLltInPlace {
    /// Workspace of `cholesky_in_place` and the dimension it was sized for.
    workspace: Option<(usize, MemBuffer)>,
}

impl std::fmt::Debug for DenseLltInPlace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseLltInPlace")
            .field("dim", &self.workspace.as_ref().map(|w| w.0))
            .finish()
    }
}

impl DenseLltInPlace {
    /// Overwrites `rhs` with `A⁻¹ rhs` for the `n × n` symmetric `a`, of which only the lower
    /// triangle (column-major: `a[j n + i]`, `i ≥ j`) is read; `a` is overwritten with the
    /// factor.
    pub(crate) fn factorize_and_solve(
        &mut self,
        a: &mut [f64],
        n: usize,
        rhs: &mut [f64],
        par: Par,
    ) -> Result<(), LinearSolverError> {
        let solver = "dense Cholesky";
        if a.len() != n * n || rhs.len() != n {
            return Err(LinearSolverError::Fatal(format!(
                "dense Cholesky: a {} × {n} system with {} matrix and {} right-hand side entries",
                n,
                a.len(),
                rhs.len()
            )));
        }
        if self.workspace.as_ref().is_none_or(|w| w.0 != n) {
            let req = llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default());
            let buffer = MemBuffer::try_new(req).map_err(|e| {
                LinearSolverError::Fatal(format!("dense Cholesky workspace: {e:?}"))
            })?;
            self.workspace = Some((n, buffer));
        }
        let Some((_, buffer)) = self.workspace.as_mut() else {
            return Err(LinearSolverError::Fatal(
                "dense Cholesky workspace missing".into(),
            ));
        };
        let mut l = MatMut::from_column_major_slice_mut(a, n, n);
        llt::factor::cholesky_in_place(
            l.as_mut(),
            Default::default(),
            par,
            MemStack::new(buffer),
            Default::default(),
        )
        .map_err(|e| LinearSolverError::NotPositiveDefinite {
            solver,
            pivot: dense_pivot(e),
        })?;
        let x = MatMut::from_column_major_slice_mut(rhs, n, 1);
        llt::solve::solve_in_place(l.as_ref(), x, par, MemStack::new(&mut []));
        finite_solution(rhs, solver)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn in_place_llt_solves_a_dense_spd_system_and_reuses_its_workspace() {
        let mut solver = DenseLltInPlace::default();
        for n in [1, 7, 40, 165, 40] {
            // A = BᵀB + n I for a fixed non-symmetric B; x_true known, b = A x_true.
            let b: Vec<f64> = (0..n * n)
                .map(|k| ((k * 13 + 5) % 17) as f64 / 17.0 - 0.5)
                .collect();
            let mut a = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    a[i * n + j] = (0..n).map(|k| b[k * n + i] * b[k * n + j]).sum::<f64>();
                }
                a[i * n + i] += n as f64;
            }
            let x_true: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
            let mut rhs: Vec<f64> = (0..n)
                .map(|i| (0..n).map(|j| a[i * n + j] * x_true[j]).sum())
                .collect();
            // Only the lower triangle is read: poison the strict upper one.
            for j in 0..n {
                for i in 0..j {
                    a[j * n + i] = f64::NAN;
                }
            }
            solver
                .factorize_and_solve(&mut a, n, &mut rhs, Par::Seq)
                .unwrap();
            for (x, t) in rhs.iter().zip(&x_true) {
                assert!((x - t).abs() < 1e-10, "n {n}: {x} vs {t}");
            }
        }
        let mut indefinite = vec![1.0, 2.0, 2.0, 1.0];
        let mut rhs = vec![1.0, 1.0];
        assert!(matches!(
            solver.factorize_and_solve(&mut indefinite, 2, &mut rhs, Par::Seq),
            Err(LinearSolverError::NotPositiveDefinite { .. })
        ));
    }
}
