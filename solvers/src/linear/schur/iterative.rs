//! `IterativeSchur`: preconditioned conjugate gradients on the reduced camera system without
//! forming it. `S p` is applied as `(H_ff + D_f²) p − H_fe H_ee⁻¹ H_ef p` chunk by chunk.
//! Preconditioners: Jacobi (block diagonal of `H_ff + D_f²`) and Schur-Jacobi (block diagonal
//! of `S`). Terminates on Ceres' inexact-Newton criterion: with `Q(x) = ½xᵀSx − rᵀx`, stop when
//! `i (Q_i − Q_{i−1}) / Q_i < η`.

use std::sync::Arc;

use factorgraph::program::{BlockSparseMatrix, BlockStructure};

use super::eliminator::{SchurEliminator, SchurTarget};
use super::kernels::{add_a_v, add_at_b, invert_spd};
use super::product::schur_product;
use super::sizes::{with_table_dim, KernelChoice};
use super::structure::SchurStructure;
use crate::linear::{finite_solution, LinearSolver, LinearSolverError, LinearSolverSummary};
use crate::options::Preconditioner;

/// Conjugate gradients on the implicit Schur complement.
pub(crate) struct IterativeSchurSolver {
    num_e_blocks: usize,
    num_threads: usize,
    preconditioner: Preconditioner,
    max_iterations: usize,
    min_iterations: usize,
    eta: f64,
    kernels: KernelChoice,
    state: Option<State>,
}

struct State {
    jacobian_structure: Arc<BlockStructure>,
    eliminator: SchurEliminator,
    /// Offsets of the f-blocks' square diagonal blocks.
    diag_offsets: Vec<usize>,
    diag: Vec<f64>,
    rhs: Vec<f64>,
    groups: Vec<std::ops::Range<usize>>,
    /// Per-group partial sums of the product.
    partials: Vec<Vec<f64>>,
}

impl IterativeSchurSolver {
    pub fn new(
        num_e_blocks: usize,
        num_threads: usize,
        preconditioner: Preconditioner,
        max_iterations: usize,
        min_iterations: usize,
        eta: f64,
    ) -> Self {
        Self {
            num_e_blocks,
            num_threads,
            preconditioner,
            max_iterations,
            min_iterations,
            eta,
            kernels: KernelChoice::Specialized,
            state: None,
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
        let mut diag_offsets = Vec::with_capacity(structure.pattern.sizes.len());
        let mut acc = 0;
        for &s in &structure.pattern.sizes {
            diag_offsets.push(acc);
            acc += s * s;
        }
        let groups = structure.partition(self.num_threads);
        self.state = Some(State {
            jacobian_structure: Arc::clone(&jacobian.structure),
            eliminator: SchurEliminator::new(
                Arc::clone(&structure),
                self.num_threads,
                self.kernels,
            ),
            diag: vec![0.0; acc],
            rhs: vec![0.0; structure.pattern.dim()],
            diag_offsets,
            groups,
            partials: Vec::new(),
        });
        Ok(())
    }
}

impl LinearSolver for IterativeSchurSolver {
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError> {
        self.prepare(jacobian)?;
        let (preconditioner, max_it, min_it, eta) = (
            self.preconditioner,
            self.max_iterations,
            self.min_iterations,
            self.eta,
        );
        let Some(state) = self.state.as_mut() else {
            return Err(LinearSolverError::Fatal(
                "iterative Schur not initialised".into(),
            ));
        };
        let structure = Arc::clone(&state.eliminator.structure);
        // H_ee⁻¹, g_e, the reduced right-hand side and the Schur-Jacobi blocks in one pass.
        state.eliminator.eliminate(
            jacobian,
            b,
            d,
            SchurTarget::Diagonal(&state.diag_offsets),
            &mut state.diag,
            &mut state.rhs,
        )?;
        if preconditioner == Preconditioner::Jacobi {
            jacobi_blocks(
                &structure,
                jacobian,
                d,
                &state.diag_offsets,
                &mut state.diag,
            );
        }
        invert_blocks(&structure, &state.diag_offsets, &mut state.diag)?;
        let nf = structure.pattern.dim();
        let State {
            eliminator,
            diag,
            diag_offsets,
            rhs,
            groups,
            partials,
            ..
        } = state;
        let op = |p: &[f64], out: &mut [f64]| {
            schur_product(eliminator, groups, jacobian, d, p, out, partials)
        };
        let precondition = |r: &[f64], z: &mut [f64]| {
            for (f, &size) in structure.pattern.sizes.iter().enumerate() {
                let pos = structure.pattern.positions[f];
                let blk = &diag[diag_offsets[f]..diag_offsets[f] + size * size];
                let zf = &mut z[pos..pos + size];
                zf.fill(0.0);
                with_table_dim!(size, |n| add_a_v(
                    1.0,
                    blk,
                    &r[pos..pos + size],
                    zf,
                    size,
                    n
                ));
            }
        };
        let mut xf = vec![0.0; nf];
        let iterations = conjugate_gradients(op, precondition, rhs, &mut xf, max_it, min_it, eta);
        x[structure.e_end..].copy_from_slice(&xf);
        eliminator.back_substitute(jacobian, x);
        finite_solution(x, "iterative Schur")?;
        Ok(LinearSolverSummary { iterations })
    }
}

/// Preconditioned CG for `A x = b` from `x = 0`; returns the iteration count.
fn conjugate_gradients(
    mut op: impl FnMut(&[f64], &mut [f64]),
    precondition: impl Fn(&[f64], &mut [f64]),
    b: &[f64],
    x: &mut [f64],
    max_iterations: usize,
    min_iterations: usize,
    eta: f64,
) -> usize {
    let n = b.len();
    let dot = |a: &[f64], c: &[f64]| a.iter().zip(c).map(|(p, q)| p * q).sum::<f64>();
    let b_norm = dot(b, b).sqrt();
    x.fill(0.0);
    if b_norm == 0.0 {
        return 0;
    }
    let mut r = b.to_vec();
    let mut z = vec![0.0; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut q = vec![0.0; n];
    let mut rho = dot(&r, &z);
    let mut q0 = 0.0;
    for i in 1..=max_iterations.max(1) {
        op(&p, &mut q);
        let pq = dot(&p, &q);
        if !(pq > 0.0) || !pq.is_finite() {
            return i - 1;
        }
        let alpha = rho / pq;
        for k in 0..n {
            x[k] += alpha * p[k];
            r[k] -= alpha * q[k];
        }
        // Q(x) = ½xᵀAx − bᵀx = −½ xᵀ(b + r).
        let q1 = -0.5
            * x.iter()
                .zip(b.iter().zip(&r))
                .map(|(xi, (bi, ri))| xi * (bi + ri))
                .sum::<f64>();
        let zeta = i as f64 * (q1 - q0) / q1;
        if i >= min_iterations && zeta < eta {
            return i;
        }
        q0 = q1;
        if dot(&r, &r).sqrt() <= 1e-14 * b_norm {
            return i;
        }
        precondition(&r, &mut z);
        let rho_new = dot(&r, &z);
        let beta = rho_new / rho;
        rho = rho_new;
        for k in 0..n {
            p[k] = z[k] + beta * p[k];
        }
    }
    max_iterations
}

/// Replaces `diag` with the block diagonal of `H_ff + D_f²` (the Jacobi preconditioner).
fn jacobi_blocks(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    d: &[f64],
    offsets: &[usize],
    diag: &mut [f64],
) {
    diag.fill(0.0);
    let cols = &jacobian.structure.cols;
    for rb in &jacobian.structure.rows {
        let m = rb.block.size;
        for cell in &rb.cells {
            if cell.col < st.num_e_blocks {
                continue;
            }
            let f = cell.col - st.num_e_blocks;
            let s = cols[cell.col].size;
            let vals = &jacobian.values[cell.offset..cell.offset + m * s];
            let out = &mut diag[offsets[f]..offsets[f] + s * s];
            with_table_dim!(s, |n| add_at_b(1.0, vals, vals, out, m, n, n));
        }
    }
    for (f, &size) in st.pattern.sizes.iter().enumerate() {
        let pos = st.pattern.positions[f];
        for i in 0..size {
            let di = d[st.e_end + pos + i];
            diag[offsets[f] + i * size + i] += di * di;
        }
    }
}

/// Inverts every diagonal block in place.
fn invert_blocks(
    st: &SchurStructure,
    offsets: &[usize],
    diag: &mut [f64],
) -> Result<(), LinearSolverError> {
    for (f, &size) in st.pattern.sizes.iter().enumerate() {
        let block = &mut diag[offsets[f]..offsets[f] + size * size];
        if !with_table_dim!(size, |n| invert_spd(block, n)) {
            return Err(LinearSolverError::SingularPreconditionerBlock { block: f });
        }
    }
    Ok(())
}
