//! The linear system of a marginalisation: the residual blocks touching the removed blocks,
//! linearised by the solver's own evaluator over a program of just those residuals.
//!
//! ```text
//! rᵢ(x̄ ⊞ δ) ≈ rᵢ + Jᵢ δ,     H = Σ Jᵢᵀ Jᵢ,   b = Σ Jᵢᵀ rᵢ        (loss-corrected, tangent space)
//! ```

use std::collections::HashSet;

use factorgraph::program::{self, EvaluationFailure, Evaluator, Program, ProgramOptions};
use factorgraph::{ParameterBlockId, Problem};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

use super::MarginalizationError;
use crate::linear::all_finite;

/// Row blocks with `rows × width²` at least this go through one dense product (a prior).
const DENSE_ROW_WORK: usize = 4096;

/// `H`, `b` over the removed columns (first) and the kept ones.
pub(super) struct LinearSystem {
    /// Columns: the removed variable blocks, then the kept ones (in first-use order).
    pub program: Program,
    /// Number of removed column blocks.
    pub num_removed_blocks: usize,
    /// Tangent dimension of the removed blocks.
    pub removed_dimension: usize,
    /// `Σ JᵀJ`, dense.
    pub h: Mat<f64>,
    /// `Σ Jᵀr`.
    pub b: Vec<f64>,
}

/// Linearises every residual block touching a block of `removed` (distinct ids) at the
/// problem's current values.
pub(super) fn linearize(
    problem: &Problem,
    removed: &[ParameterBlockId],
) -> Result<LinearSystem, MarginalizationError> {
    let removed_set: HashSet<ParameterBlockId> = removed.iter().copied().collect();
    // Residual blocks touching a removed block, in slot order.
    let mut residuals = Vec::new();
    for r in problem.residual_block_ids() {
        if problem
            .residual_block(r)?
            .blocks
            .iter()
            .any(|b| removed_set.contains(b))
        {
            residuals.push(r);
        }
    }
    // Columns: removed blocks first, then the kept blocks in first-use order (the program
    // drops constant blocks).
    let mut order: Vec<ParameterBlockId> = removed.to_vec();
    let mut seen = removed_set.clone();
    for &r in &residuals {
        for &id in problem.residual_block(r)?.blocks {
            if seen.insert(id) {
                order.push(id);
            }
        }
    }
    let program = Program::new(
        problem,
        &ProgramOptions {
            parameter_order: Some(order),
            residual_blocks: Some(residuals),
            ..Default::default()
        },
    )?;
    let num_removed_blocks = program
        .blocks()
        .iter()
        .take_while(|b| removed_set.contains(&b.id()))
        .count();
    let removed_dimension: usize = program.blocks()[..num_removed_blocks]
        .iter()
        .map(|b| b.tangent_size())
        .sum();

    let mut evaluator = Evaluator::new(&program);
    let mut r = vec![0.0; program.num_residuals()];
    let mut jacobian = program.jacobian_structure().create_matrix();
    evaluator
        .evaluate(
            &program,
            program::state(problem),
            true,
            &mut r,
            Some(&mut jacobian),
        )
        .map_err(|failure| match failure {
            EvaluationFailure::Residual(k) => {
                MarginalizationError::EvaluationFailed(program.residual_block_id(k))
            }
            // The linearized information would not be finite.
            EvaluationFailure::Jacobian(_) => MarginalizationError::NonFinite,
            EvaluationFailure::Manifold(k) => {
                MarginalizationError::ManifoldFailed(program.blocks()[k].id())
            }
        })?;

    // H = Σ JᵢᵀJᵢ and b = Σ Jᵢᵀrᵢ. A small row block goes cell pair by cell pair (the lower
    // block triangle of its JᵢᵀJᵢ through a small row-major buffer, mirrored into H); a large one
    // (a previous prior: dense, rank × dimension) is gathered into one dense matrix whose AᵀA is
    // one sequential SIMD product.
    let dim = program.num_tangent();
    let mut h_values = vec![0.0; dim * dim];
    let mut b = vec![0.0; dim];
    let mut block = Vec::new();
    let structure = program.jacobian_structure();
    for (i, row) in structure.rows.iter().enumerate() {
        let m = row.block.size;
        let ri = &r[row.block.position..row.block.position + m];
        for (p, cp) in row.cells.iter().enumerate() {
            let col_p = &structure.cols[cp.col];
            let (sp, pp) = (col_p.size, col_p.position);
            let jp = jacobian.cell(i, p);
            for (k, &rk) in ri.iter().enumerate() {
                for (bv, jv) in b[pp..pp + sp].iter_mut().zip(&jp[k * sp..(k + 1) * sp]) {
                    *bv += jv * rk;
                }
            }
        }
        let width: usize = row.cells.iter().map(|c| structure.cols[c.col].size).sum();
        if m * width * width >= DENSE_ROW_WORK {
            // A = [J_1 … J_k] (m × width), AᵀA, scattered cell by cell.
            let mut a = Mat::<f64>::zeros(m, width);
            let mut offset = 0;
            for (p, cp) in row.cells.iter().enumerate() {
                let sp = structure.cols[cp.col].size;
                let jp = jacobian.cell(i, p);
                for c in 0..sp {
                    let column = a.col_as_slice_mut(offset + c);
                    for (k, v) in column.iter_mut().enumerate() {
                        *v = jp[k * sp + c];
                    }
                }
                offset += sp;
            }
            let mut g = Mat::<f64>::zeros(width, width);
            matmul(
                g.as_mut(),
                Accum::Replace,
                a.transpose(),
                a.as_ref(),
                1.0,
                Par::Seq,
            );
            let mut offset_q = 0;
            for cq in &row.cells {
                let col_q = &structure.cols[cq.col];
                let (sq, pq) = (col_q.size, col_q.position);
                let mut offset_p = 0;
                for cp in &row.cells {
                    let col_p = &structure.cols[cp.col];
                    let (sp, pp) = (col_p.size, col_p.position);
                    for c in 0..sq {
                        let column = &mut h_values[(pq + c) * dim + pp..(pq + c) * dim + pp + sp];
                        let source = &g.col_as_slice(offset_q + c)[offset_p..offset_p + sp];
                        for (v, s) in column.iter_mut().zip(source) {
                            *v += s;
                        }
                    }
                    offset_p += sp;
                }
                offset_q += sq;
            }
            continue;
        }
        for (p, cp) in row.cells.iter().enumerate() {
            let col_p = &structure.cols[cp.col];
            let (sp, pp) = (col_p.size, col_p.position);
            let jp = jacobian.cell(i, p);
            for (q, cq) in row.cells.iter().enumerate().take(p + 1) {
                let col_q = &structure.cols[cq.col];
                let (sq, pq) = (col_q.size, col_q.position);
                let jq = jacobian.cell(i, q);
                // block (sp × sq, row-major) = J_pᵀ J_q.
                block.clear();
                block.resize(sp * sq, 0.0);
                for k in 0..m {
                    let jpk = &jp[k * sp..(k + 1) * sp];
                    let jqk = &jq[k * sq..(k + 1) * sq];
                    for (a, &x) in jpk.iter().enumerate() {
                        for (o, y) in block[a * sq..(a + 1) * sq].iter_mut().zip(jqk) {
                            *o += x * y;
                        }
                    }
                }
                // H[pp + a, pq + c] (column-major: column pq + c) and its mirror.
                for a in 0..sp {
                    for c in 0..sq {
                        let v = block[a * sq + c];
                        h_values[(pq + c) * dim + pp + a] += v;
                        if p != q {
                            h_values[(pp + a) * dim + pq + c] += v;
                        }
                    }
                }
            }
        }
    }
    if !(all_finite(&b) && all_finite(&h_values)) {
        return Err(MarginalizationError::NonFinite);
    }
    let mut h = Mat::<f64>::zeros(dim, dim);
    for (c, column) in h_values.chunks_exact(dim.max(1)).enumerate().take(dim) {
        h.col_as_slice_mut(c).copy_from_slice(column);
    }
    Ok(LinearSystem {
        program,
        num_removed_blocks,
        removed_dimension,
        h,
        b,
    })
}
