//! The linear system of a marginalisation: the residual blocks touching the removed blocks,
//! linearised by the solver's own evaluator over a program of just those residuals.
//!
//! ```text
//! rᵢ(x̄ ⊞ δ) ≈ rᵢ + Jᵢ δ,     H = Σ Jᵢᵀ Jᵢ,   b = Σ Jᵢᵀ rᵢ        (loss-corrected, tangent space)
//! ```

use std::collections::HashSet;

use factorgraph::program::{self, EvaluationFailure, Evaluator, Program, ProgramOptions};
use factorgraph::{ParameterBlockId, Problem};
use faer::Mat;

use super::MarginalizationError;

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

    // H = Σ JᵢᵀJᵢ and b = Σ Jᵢᵀrᵢ, cell pair by cell pair: the lower block triangle of each
    // row's JᵢᵀJᵢ through a small row-major buffer, mirrored into H (column-major).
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
    let h = Mat::<f64>::from_fn(dim, dim, |row, col| h_values[col * dim + row]);
    if !(b.iter().all(|v| v.is_finite())
        && (0..dim).all(|c| h.col(c).iter().all(|v| v.is_finite())))
    {
        return Err(MarginalizationError::NonFinite);
    }
    Ok(LinearSystem {
        program,
        num_removed_blocks,
        removed_dimension,
        h,
        b,
    })
}
