//! Parallel evaluation of residuals and the block-sparse Jacobian, with the robust-loss
//! correction (Ceres' `ProgramEvaluator` + `Corrector`).

use std::ops::Range;

use rayon::prelude::*;

use super::{BlockSparseMatrix, Program};

/// Residual blocks with at most this many parameter blocks use stack buffers.
const STACK_BLOCKS: usize = 8;

/// Why an evaluation failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvaluationFailure {
    /// Program residual `k` returned `false` or non-finite values.
    Residual(usize),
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
        let scratch_len = residuals
            .iter()
            .map(|r| {
                if r.cost.tangent_sizes().is_some() {
                    return 0;
                }
                r.parameters
                    .iter()
                    .filter(|p| {
                        p.column()
                            .is_some_and(|c| program.blocks()[c].manifold.is_some())
                    })
                    .map(|p| p.size() * r.num_residuals)
                    .sum::<usize>()
            })
            .max()
            .unwrap_or(0);
        Self {
            chunks,
            plus_jacobians: vec![0.0; len],
            plus_jacobian_offsets,
            scratch_len,
        }
    }

    /// Evaluates at `state` (the problem's state layout). Fills `residuals` (length
    /// `program.num_residuals()`) and, if given, the Jacobian values; returns the cost
    /// `½ Σ ρ(‖rᵢ‖²)` (or `½ Σ ‖rᵢ‖²` without `apply_loss`).
    ///
    /// With `apply_loss`, residuals and Jacobian are corrected as Ceres does so that the
    /// Gauss-Newton model of the robustified cost is `½‖J̃δ + r̃‖²`.
    pub fn evaluate(
        &mut self,
        program: &Program,
        state: &[f64],
        apply_loss: bool,
        residuals: &mut [f64],
        jacobian: Option<&mut BlockSparseMatrix>,
    ) -> Result<f64, EvaluationFailure> {
        let want_jacobian = jacobian.is_some();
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

        let ok = match jacobian.as_deref_mut() {
            None => res.cost.evaluate(params, r, None),
            Some(jac) => {
                let row_start = structure.row_values_start(k) - chunk.values.start;
                let row_end = structure.row_values_end(k) - chunk.values.start;
                let row_vals = &mut jac[row_start..row_end];
                let ok = evaluate_with_jacobians(
                    program,
                    res,
                    params,
                    r,
                    row_vals,
                    plus_jacobians,
                    plus_jacobian_offsets,
                    scratch,
                );
                ok && row_vals.iter().all(|v| v.is_finite())
            }
        };
        if !ok || !r.iter().all(|v| v.is_finite()) {
            return Err(EvaluationFailure::Residual(k));
        }
        let sq_norm: f64 = r.iter().map(|v| v * v).sum();
        match (&res.loss, apply_loss) {
            (Some(loss), true) => {
                let rho = loss.evaluate(sq_norm);
                if !rho.iter().all(|v| v.is_finite()) {
                    return Err(EvaluationFailure::Residual(k));
                }
                cost += 0.5 * rho[0];
                let row = jacobian.as_deref_mut().map(|jac| {
                    let row_start = structure.row_values_start(k) - chunk.values.start;
                    let row_end = structure.row_values_end(k) - chunk.values.start;
                    &mut jac[row_start..row_end]
                });
                let widths = res
                    .parameters
                    .iter()
                    .filter_map(|p| p.column().map(|c| blocks[c].tangent_size));
                correct_for_loss(sq_norm, rho, r, row, widths);
            }
            _ => cost += 0.5 * sq_norm,
        }
    }
    Ok(cost)
}

/// Calls the cost function with Jacobian buffers and maps ambient Jacobians to tangent space.
#[allow(clippy::too_many_arguments)]
fn evaluate_with_jacobians(
    program: &Program,
    res: &super::ProgramResidual,
    params: &[&[f64]],
    r: &mut [f64],
    row_vals: &mut [f64],
    plus_jacobians: &[f64],
    plus_jacobian_offsets: &[usize],
    scratch: &mut [f64],
) -> bool {
    let blocks = program.blocks();
    let m = res.num_residuals;
    let np = res.parameters.len();
    let tangent_given = res.cost.tangent_sizes().is_some();
    // Which parameters need the ambient → tangent product, and where their ambient Jacobian goes.
    let needs_product = |p: &super::ProgramParameter| -> bool {
        !tangent_given && p.column().is_some_and(|c| blocks[c].manifold.is_some())
    };
    {
        let mut jac_stack: [Option<&mut [f64]>; STACK_BLOCKS] = Default::default();
        let mut jac_vec: Vec<Option<&mut [f64]>> = Vec::new();
        let jacs: &mut [Option<&mut [f64]>] = if np <= STACK_BLOCKS {
            &mut jac_stack[..np]
        } else {
            jac_vec.resize_with(np, || None);
            &mut jac_vec
        };
        let mut cells: &mut [f64] = &mut *row_vals;
        let mut amb: &mut [f64] = &mut *scratch;
        for (slot, p) in jacs.iter_mut().zip(&res.parameters) {
            let Some(c) = p.column() else { continue };
            let width = blocks[c].tangent_size;
            let (cell, rest) = std::mem::take(&mut cells).split_at_mut(m * width);
            cells = rest;
            if needs_product(p) {
                let (a, rest) = std::mem::take(&mut amb).split_at_mut(m * p.size());
                amb = rest;
                *slot = Some(a);
            } else {
                *slot = Some(cell);
            }
        }
        if !res.cost.evaluate(params, r, Some(jacs)) {
            return false;
        }
    }
    // Ambient Jacobians (in scratch, in parameter order) times plus-Jacobians into the cells.
    let mut cell_start = 0;
    let mut amb_start = 0;
    for p in &res.parameters {
        let Some(c) = p.column() else { continue };
        let width = blocks[c].tangent_size;
        if needs_product(p) {
            let a = &scratch[amb_start..amb_start + m * p.size()];
            let pj_off = plus_jacobian_offsets[c];
            let pj = &plus_jacobians[pj_off..pj_off + p.size() * width];
            let cell = &mut row_vals[cell_start..cell_start + m * width];
            for i in 0..m {
                let a_row = &a[i * p.size()..(i + 1) * p.size()];
                let out = &mut cell[i * width..(i + 1) * width];
                out.fill(0.0);
                for (l, &a_il) in a_row.iter().enumerate() {
                    if a_il != 0.0 {
                        let pj_row = &pj[l * width..(l + 1) * width];
                        for (o, v) in out.iter_mut().zip(pj_row) {
                            *o += a_il * v;
                        }
                    }
                }
            }
            amb_start += m * p.size();
        }
        cell_start += m * width;
    }
    true
}

/// Ceres' `Corrector`: rescales residual and Jacobian so that the Gauss-Newton model of
/// `½ρ(‖r‖²)` is `½‖J̃δ + r̃‖²` (Triggs et al., "Bundle adjustment — a modern synthesis", §4.3).
///
/// With `s = ‖r‖²`, `α` the smaller root of `½α² − α − (ρ''/ρ')s = 0`:
/// `r̃ = √ρ' / (1 − α) · r`, `J̃ = √ρ' (I − α r rᵀ/s) J`. When `s = 0` or `ρ'' ≤ 0` the correction
/// reduces to scaling by `√ρ'` (as in Ceres).
fn correct_for_loss(
    sq_norm: f64,
    rho: [f64; 3],
    r: &mut [f64],
    row: Option<&mut [f64]>,
    widths: impl Iterator<Item = usize>,
) {
    let sqrt_rho1 = rho[1].max(0.0).sqrt();
    let (residual_scaling, alpha_sq_norm) = if sq_norm == 0.0 || rho[2] <= 0.0 || rho[1] <= 0.0 {
        (sqrt_rho1, 0.0)
    } else {
        let d = 1.0 + 2.0 * sq_norm * rho[2] / rho[1];
        let alpha = 1.0 - d.sqrt();
        (sqrt_rho1 / (1.0 - alpha), alpha / sq_norm)
    };
    if let Some(row) = row {
        let m = r.len();
        let mut start = 0;
        for width in widths {
            let cell = &mut row[start..start + m * width];
            if alpha_sq_norm == 0.0 {
                cell.iter_mut().for_each(|v| *v *= sqrt_rho1);
            } else {
                // v = rᵀ J (length width), then J ← √ρ' (J − α/s · r vᵀ).
                let mut v = [0.0; 16];
                let mut v_heap = Vec::new();
                let v: &mut [f64] = if width <= 16 {
                    &mut v[..width]
                } else {
                    v_heap.resize(width, 0.0);
                    &mut v_heap
                };
                for i in 0..m {
                    for j in 0..width {
                        v[j] += r[i] * cell[i * width + j];
                    }
                }
                for i in 0..m {
                    for j in 0..width {
                        let x = &mut cell[i * width + j];
                        *x = sqrt_rho1 * (*x - alpha_sq_norm * r[i] * v[j]);
                    }
                }
            }
            start += m * width;
        }
    }
    r.iter_mut().for_each(|v| *v *= residual_scaling);
}
