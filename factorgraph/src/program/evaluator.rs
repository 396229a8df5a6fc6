//! Parallel evaluation of residuals and the block-sparse Jacobian, with the robust-loss
//! correction (Ceres' `ProgramEvaluator` + `Corrector`).

use std::ops::Range;

use rayon::prelude::*;

use super::linearize::{linearize_residual_block, scratch_len, BlockColumn, LinearizationFailure};
use super::{BlockSparseMatrix, Program};

/// Residual blocks with at most this many parameter blocks use stack slices.
const STACK_BLOCKS: usize = 8;

/// Why an evaluation failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvaluationFailure {
    /// Program residual `k` returned `false` or non-finite residuals (or its loss failed).
    Residual(usize),
    /// Program residual `k` returned a non-finite Jacobian entry.
    Jacobian(usize),
    /// The manifold of program block `k` could not compute its plus-Jacobian.
    Manifold(usize),
}

#[derive(Debug, Clone)]
struct Chunk {
    residuals: Range<usize>,
    rows: Range<usize>,
    values: Range<usize>,
}

/// Evaluates a [`Program`]: cost, residuals and Jacobian, in parallel over fixed chunks of
/// residual blocks (the chunking does not depend on the thread count, so results are identical
/// for any number of threads).
#[derive(Debug, Clone)]
pub struct Evaluator {
    chunks: Vec<Chunk>,
    plus_jacobians: Vec<f64>,
    /// Per program block: offset into `plus_jacobians`, or `usize::MAX` (no manifold).
    plus_jacobian_offsets: Vec<usize>,
    scratch_len: usize,
    /// The last point evaluated, kept only when the program has evaluation callbacks (to tell
    /// them whether a point is new).
    last_point: Option<Vec<f64>>,
}

impl Evaluator {
    /// Prepares the chunking and scratch space for `program`.
    pub fn new(program: &Program) -> Self {
        let residuals = program.residuals();
        let structure = program.jacobian_structure();
        let n = residuals.len();
        let num_chunks = (n / 64).clamp(1, 512).min(n.max(1));
        let mut chunks = Vec::with_capacity(num_chunks);
        for c in 0..num_chunks {
            let start = c * n / num_chunks;
            let end = (c + 1) * n / num_chunks;
            if start == end {
                continue;
            }
            let rows = residuals[start].row_offset
                ..residuals[end - 1].row_offset + residuals[end - 1].num_residuals;
            let values = structure.row_values_start(start)..structure.row_values_end(end - 1);
            chunks.push(Chunk {
                residuals: start..end,
                rows,
                values,
            });
        }
        let mut plus_jacobian_offsets = Vec::with_capacity(program.blocks().len());
        let mut len = 0;
        for b in program.blocks() {
            if b.manifold.is_some() {
                plus_jacobian_offsets.push(len);
                len += b.size * b.tangent_size;
            } else {
                plus_jacobian_offsets.push(usize::MAX);
            }
        }
        // Only whether a plus-Jacobian exists matters for the scratch size.
        let no_values: &[f64] = &[];
        let scratch_len = residuals
            .iter()
            .map(|r| {
                scratch_len(r.cost.as_ref(), |j| {
                    r.parameters[j].column().map(|c| BlockColumn {
                        tangent_size: program.blocks()[c].tangent_size,
                        plus_jacobian: program.blocks()[c].manifold.as_ref().map(|_| no_values),
                    })
                })
            })
            .max()
            .unwrap_or(0);
        Self {
            chunks,
            plus_jacobians: vec![0.0; len],
            plus_jacobian_offsets,
            scratch_len,
            last_point: None,
        }
    }

    /// Evaluates at `state` (the problem's state layout). Fills `residuals` (length
    /// `program.num_residuals()`) and, if given, the Jacobian values; returns the cost
    /// `½ Σ ρ(‖rᵢ‖²)` (or `½ Σ ‖rᵢ‖²` without `apply_loss`).
    ///
    /// With `apply_loss`, residuals and Jacobian are corrected as Ceres does so that the
    /// Gauss-Newton model of the robustified cost is `½‖J̃δ + r̃‖²`.
    ///
    /// The problem's [`EvaluationCallback`](crate::EvaluationCallback)s run first, told whether
    /// `state` differs from the previous call's.
    pub fn evaluate(
        &mut self,
        program: &Program,
        state: &[f64],
        apply_loss: bool,
        residuals: &mut [f64],
        jacobian: Option<&mut BlockSparseMatrix>,
    ) -> Result<f64, EvaluationFailure> {
        let want_jacobian = jacobian.is_some();
        if program.has_callbacks() {
            let new_point = self.last_point.as_deref() != Some(state);
            program.prepare_for_evaluation(state, want_jacobian, new_point);
            if new_point {
                let last = self.last_point.get_or_insert_with(Vec::new);
                last.clear();
                last.extend_from_slice(state);
            }
        }
        if want_jacobian {
            self.compute_plus_jacobians(program, state)?;
        }
        // Split the outputs into per-chunk disjoint slices.
        let mut res_slices: Vec<&mut [f64]> = Vec::with_capacity(self.chunks.len());
        let mut rest: &mut [f64] = residuals;
        let mut consumed = 0;
        for c in &self.chunks {
            let tail = std::mem::take(&mut rest);
            let (_, tail) = tail.split_at_mut(c.rows.start - consumed);
            let (mine, tail) = tail.split_at_mut(c.rows.len());
            res_slices.push(mine);
            rest = tail;
            consumed = c.rows.end;
        }
        let mut jac_slices: Vec<Option<&mut [f64]>> = Vec::with_capacity(self.chunks.len());
        match jacobian {
            Some(j) => {
                let mut rest: &mut [f64] = &mut j.values;
                let mut consumed = 0;
                for c in &self.chunks {
                    let tail = std::mem::take(&mut rest);
                    let (_, tail) = tail.split_at_mut(c.values.start - consumed);
                    let (mine, tail) = tail.split_at_mut(c.values.len());
                    jac_slices.push(Some(mine));
                    rest = tail;
                    consumed = c.values.end;
                }
            }
            None => jac_slices.resize_with(self.chunks.len(), || None),
        }
        let plus_jacobians = &self.plus_jacobians;
        let offsets = &self.plus_jacobian_offsets;
        let scratch_len = self.scratch_len;
        let costs: Vec<Result<f64, EvaluationFailure>> = self
            .chunks
            .par_iter()
            .zip(res_slices.into_par_iter())
            .zip(jac_slices.into_par_iter())
            .map(|((chunk, res), jac)| {
                let mut scratch = vec![0.0; scratch_len];
                evaluate_chunk(
                    program,
                    state,
                    apply_loss,
                    chunk,
                    res,
                    jac,
                    plus_jacobians,
                    offsets,
                    &mut scratch,
                )
            })
            .collect();
        let mut cost = 0.0;
        for c in costs {
            cost += c?;
        }
        Ok(cost)
    }

    fn compute_plus_jacobians(
        &mut self,
        program: &Program,
        state: &[f64],
    ) -> Result<(), EvaluationFailure> {
        let mut slices: Vec<(usize, &mut [f64])> = Vec::new();
        let mut rest: &mut [f64] = &mut self.plus_jacobians;
        for (k, b) in program.blocks().iter().enumerate() {
            if b.manifold.is_some() {
                let tail = std::mem::take(&mut rest);
                let (mine, tail) = tail.split_at_mut(b.size * b.tangent_size);
                slices.push((k, mine));
                rest = tail;
            }
        }
        let blocks = program.blocks();
        let failed = slices
            .par_iter_mut()
            .with_min_len(64)
            .filter_map(|(k, out)| {
                let b = &blocks[*k];
                let x = &state[b.state_offset..b.state_offset + b.size];
                let ok = b.manifold.as_ref().is_some_and(|m| m.plus_jacobian(x, out))
                    && out.iter().all(|v| v.is_finite());
                (!ok).then_some(*k)
            })
            .min();
        match failed {
            Some(k) => Err(EvaluationFailure::Manifold(k)),
            None => Ok(()),
        }
    }
}

/// Evaluates one chunk of consecutive residual blocks; returns its cost.
#[allow(clippy::too_many_arguments)]
fn evaluate_chunk(
    program: &Program,
    state: &[f64],
    apply_loss: bool,
    chunk: &Chunk,
    residuals: &mut [f64],
    mut jacobian: Option<&mut [f64]>,
    plus_jacobians: &[f64],
    plus_jacobian_offsets: &[usize],
    scratch: &mut [f64],
) -> Result<f64, EvaluationFailure> {
    let structure = program.jacobian_structure();
    let blocks = program.blocks();
    let mut cost = 0.0;
    let mut params_vec: Vec<&[f64]> = Vec::new();
    for k in chunk.residuals.clone() {
        let res = &program.residuals()[k];
        let m = res.num_residuals;
        let r_start = res.row_offset - chunk.rows.start;
        let r = &mut residuals[r_start..r_start + m];
        let np = res.parameters.len();
        // Parameter slices.
        let mut params_stack: [&[f64]; STACK_BLOCKS] = [&[]; STACK_BLOCKS];
        let params: &[&[f64]] = if np <= STACK_BLOCKS {
            for (slot, p) in params_stack.iter_mut().zip(&res.parameters) {
                *slot = &state[p.state_offset..p.state_offset + p.size()];
            }
            &params_stack[..np]
        } else {
            params_vec.clear();
            params_vec.extend(
                res.parameters
                    .iter()
                    .map(|p| &state[p.state_offset..p.state_offset + p.size()]),
            );
            &params_vec
        };
        let row = jacobian.as_deref_mut().map(|jac| {
            let row_start = structure.row_values_start(k) - chunk.values.start;
            let row_end = structure.row_values_end(k) - chunk.values.start;
            &mut jac[row_start..row_end]
        });
        let column = |j: usize| {
            res.parameters[j].column().map(|c| BlockColumn {
                tangent_size: blocks[c].tangent_size,
                plus_jacobian: match plus_jacobian_offsets[c] {
                    usize::MAX => None,
                    offset => Some(
                        &plus_jacobians[offset..offset + blocks[c].size * blocks[c].tangent_size],
                    ),
                },
            })
        };
        let loss = if apply_loss {
            res.loss.as_deref()
        } else {
            None
        };
        cost += linearize_residual_block(res.cost.as_ref(), loss, params, column, r, row, scratch)
            .map_err(|failure| match failure {
                LinearizationFailure::NonFiniteJacobian => EvaluationFailure::Jacobian(k),
                _ => EvaluationFailure::Residual(k),
            })?;
    }
    Ok(cost)
}
