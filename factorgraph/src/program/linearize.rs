//! The one linearisation of a residual block (Ceres' `ResidualBlock::Evaluate` + `Corrector`).
//!
//! For a residual block `ρ(‖r(x₁, …, x_k)‖²)` at `x`, with block `j` on a manifold `Mⱼ`:
//!
//! ```text
//! Jⱼ = ∂r/∂xⱼ · ∂(xⱼ ⊞ δ)/∂δ |δ=0        (ambient Jacobian × plus-Jacobian: tangent space)
//! ```
//!
//! unless the cost function gives tangent-space Jacobians itself
//! ([`CostFunction::tangent_sizes`]), and then the robust-loss correction rescales `r` and `J` so
//! that the Gauss-Newton model of `½ρ(‖r‖²)` is `½‖J̃δ + r̃‖²`.
//!
//! The solver's evaluator, the marginaliser (through the evaluator) and the gradient checker all
//! call [`linearize_residual_block`], so a marginalisation prior linearises exactly as the solver
//! does.

use crate::{CostFunction, LossFunction};

/// Residual blocks with at most this many parameter blocks use stack buffers.
const STACK_BLOCKS: usize = 8;

/// How one parameter block of a residual block enters the Jacobian.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockColumn<'a> {
    /// Width of its Jacobian cell (the block's tangent size).
    pub tangent_size: usize,
    /// Its plus-Jacobian (`ambient × tangent`, row-major) when the block has a manifold.
    pub plus_jacobian: Option<&'a [f64]>,
}

/// Why a residual block could not be linearised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LinearizationFailure {
    /// The cost function returned `false`.
    CostFunction,
    /// A residual is NaN or infinite.
    NonFiniteResidual,
    /// A Jacobian entry is NaN or infinite (the cells are filled, before any loss correction).
    NonFiniteJacobian,
    /// The loss returned a NaN or infinite value.
    NonFiniteLoss,
}

/// Length of the scratch buffer [`linearize_residual_block`] needs: the ambient Jacobians of the
/// blocks whose Jacobian goes through a plus-Jacobian.
pub(crate) fn scratch_len<'a>(
    cost: &dyn CostFunction,
    column: impl Fn(usize) -> Option<BlockColumn<'a>>,
) -> usize {
    if cost.tangent_sizes().is_some() {
        return 0;
    }
    let m = cost.num_residuals();
    cost.parameter_block_sizes()
        .iter()
        .enumerate()
        .filter(|(k, _)| column(*k).is_some_and(|c| c.plus_jacobian.is_some()))
        .map(|(_, size)| size * m)
        .sum()
}

/// Evaluates one residual block at `parameters` and linearises it in the tangent spaces.
///
/// - `column(k)`: how parameter block `k` enters the Jacobian; `None` for a block without
///   columns (constant), which gets no cell.
/// - `jacobian`: if given, the cells of the blocks with columns, in parameter order, each
///   `num_residuals × tangent_size` row-major and side by side (the layout of a row block of
///   the program's Jacobian).
/// - `scratch`: at least [`scratch_len`] values; it receives the ambient Jacobians of manifold
///   blocks (entries a cost function does not write keep their previous value).
/// - `loss`: applied with Ceres' corrector when given.
///
/// Returns the block's cost `½ρ(‖r‖²)` (`½‖r‖²` without a loss). Residuals (and, with a loss,
/// the Jacobian) are corrected in place.
pub(crate) fn linearize_residual_block<'a>(
    cost: &dyn CostFunction,
    loss: Option<&dyn LossFunction>,
    parameters: &[&[f64]],
    column: impl Fn(usize) -> Option<BlockColumn<'a>>,
    residuals: &mut [f64],
    mut jacobian: Option<&mut [f64]>,
    scratch: &mut [f64],
) -> Result<f64, LinearizationFailure> {
    // The columns once (the closure looks them up in the program).
    let np = parameters.len();
    let mut columns_stack: [Option<BlockColumn<'a>>; STACK_BLOCKS] = [None; STACK_BLOCKS];
    let mut columns_vec: Vec<Option<BlockColumn<'a>>> = Vec::new();
    let columns: &[Option<BlockColumn<'a>>] = if np <= STACK_BLOCKS {
        for (k, slot) in columns_stack.iter_mut().take(np).enumerate() {
            *slot = column(k);
        }
        &columns_stack[..np]
    } else {
        columns_vec.extend((0..np).map(&column));
        &columns_vec
    };
    let ok = match jacobian.as_deref_mut() {
        None => cost.evaluate(parameters, residuals, None),
        Some(cells) => {
            evaluate_tangent_jacobians(cost, parameters, columns, residuals, cells, scratch)
        }
    };
    if !ok {
        return Err(LinearizationFailure::CostFunction);
    }
    if !all_finite(residuals) {
        return Err(LinearizationFailure::NonFiniteResidual);
    }
    if let Some(cells) = jacobian.as_deref() {
        if !all_finite(cells) {
            return Err(LinearizationFailure::NonFiniteJacobian);
        }
    }
    let sq_norm: f64 = residuals.iter().map(|v| v * v).sum();
    let Some(loss) = loss else {
        return Ok(0.5 * sq_norm);
    };
    let rho = loss.evaluate(sq_norm);
    if !rho.iter().all(|v| v.is_finite()) {
        return Err(LinearizationFailure::NonFiniteLoss);
    }
    let widths = columns.iter().flatten().map(|c| c.tangent_size);
    correct_for_loss(sq_norm, rho, residuals, jacobian, widths);
    Ok(0.5 * rho[0])
}

/// Whether every value is finite, without an early exit (so that it vectorises: a residual
/// block's values are nearly always all finite).
#[inline]
fn all_finite(values: &[f64]) -> bool {
    values.iter().fold(true, |ok, v| ok & v.is_finite())
}

/// Calls the cost function with Jacobian buffers and maps ambient Jacobians to tangent space.
fn evaluate_tangent_jacobians(
    cost: &dyn CostFunction,
    parameters: &[&[f64]],
    columns: &[Option<BlockColumn<'_>>],
    residuals: &mut [f64],
    cells: &mut [f64],
    scratch: &mut [f64],
) -> bool {
    let m = residuals.len();
    let np = parameters.len();
    let tangent_given = cost.tangent_sizes().is_some();
    // The plus-Jacobian of parameter `k` when its ambient Jacobian needs the product.
    let product = |c: &BlockColumn<'_>| !tangent_given && c.plus_jacobian.is_some();
    {
        let mut jac_stack: [Option<&mut [f64]>; STACK_BLOCKS] = Default::default();
        let mut jac_vec: Vec<Option<&mut [f64]>> = Vec::new();
        let jacs: &mut [Option<&mut [f64]>] = if np <= STACK_BLOCKS {
            &mut jac_stack[..np]
        } else {
            jac_vec.resize_with(np, || None);
            &mut jac_vec
        };
        let mut rest_cells: &mut [f64] = &mut *cells;
        let mut amb: &mut [f64] = &mut *scratch;
        for (k, slot) in jacs.iter_mut().enumerate() {
            let Some(c) = &columns[k] else { continue };
            let (cell, rest) = std::mem::take(&mut rest_cells).split_at_mut(m * c.tangent_size);
            rest_cells = rest;
            if product(c) {
                let size = parameters[k].len();
                let (a, rest) = std::mem::take(&mut amb).split_at_mut(m * size);
                amb = rest;
                *slot = Some(a);
            } else {
                *slot = Some(cell);
            }
        }
        if !cost.evaluate(parameters, residuals, Some(jacs)) {
            return false;
        }
    }
    if tangent_given {
        return true;
    }
    // Ambient Jacobians (in scratch, in parameter order) times plus-Jacobians into the cells.
    let mut cell_start = 0;
    let mut amb_start = 0;
    for k in 0..np {
        let Some(c) = &columns[k] else { continue };
        let width = c.tangent_size;
        if let (true, Some(pj)) = (product(c), c.plus_jacobian) {
            let size = parameters[k].len();
            let a = &scratch[amb_start..amb_start + m * size];
            let cell = &mut cells[cell_start..cell_start + m * width];
            for i in 0..m {
                let a_row = &a[i * size..(i + 1) * size];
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
            amb_start += m * size;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loss::CauchyLoss;
    use crate::{CostFunction, Jacobians};

    /// r = (x₀ − 1, x₀ x₁): 2 residuals over one block of size 2.
    struct Quad;
    impl CostFunction for Quad {
        fn num_residuals(&self) -> usize {
            2
        }
        fn parameter_block_sizes(&self) -> &[usize] {
            &[2]
        }
        fn evaluate(&self, p: &[&[f64]], r: &mut [f64], j: Option<Jacobians<'_, '_>>) -> bool {
            let x = p[0];
            r[0] = x[0] - 1.0;
            r[1] = x[0] * x[1];
            if let Some(j) = j {
                if let Some(j0) = j[0].as_deref_mut() {
                    j0.copy_from_slice(&[1.0, 0.0, x[1], x[0]]);
                }
            }
            true
        }
    }

    #[test]
    fn plus_jacobian_chain_and_loss_correction() {
        // A 2 × 1 plus-Jacobian P = [1, 2]ᵀ: the tangent Jacobian is J P.
        let p = [1.0, 2.0];
        let column = |_| {
            Some(BlockColumn {
                tangent_size: 1,
                plus_jacobian: Some(&p[..]),
            })
        };
        let x = [3.0, 0.5];
        let mut r = [0.0; 2];
        let mut cells = [0.0; 2];
        let mut scratch = vec![0.0; scratch_len(&Quad, column)];
        assert_eq!(scratch.len(), 4);
        let cost = linearize_residual_block(
            &Quad,
            None,
            &[&x],
            column,
            &mut r,
            Some(&mut cells),
            &mut scratch,
        )
        .unwrap();
        assert_eq!(r, [2.0, 1.5]);
        assert!((cost - 0.5 * (4.0 + 2.25)).abs() < 1e-15);
        assert_eq!(cells, [1.0, 0.5 + 2.0 * 3.0]);

        // With a loss: the corrected model's gradient J̃ᵀr̃ equals ρ' Jᵀr (Ceres' invariant).
        let loss = CauchyLoss::new(1.0);
        let mut rl = [0.0; 2];
        let mut cl = [0.0; 2];
        let cost_l = linearize_residual_block(
            &Quad,
            Some(&loss),
            &[&x],
            column,
            &mut rl,
            Some(&mut cl),
            &mut scratch,
        )
        .unwrap();
        let rho = loss.evaluate(6.25);
        assert!((cost_l - 0.5 * rho[0]).abs() < 1e-15);
        let g = cl[0] * rl[0] + cl[1] * rl[1];
        let g_ref = rho[1] * (cells[0] * r[0] + cells[1] * r[1]);
        assert!((g - g_ref).abs() < 1e-12 * g_ref.abs());
    }

    #[test]
    fn failures_are_named() {
        struct Bad(f64);
        impl CostFunction for Bad {
            fn num_residuals(&self) -> usize {
                1
            }
            fn parameter_block_sizes(&self) -> &[usize] {
                &[1]
            }
            fn evaluate(&self, _: &[&[f64]], r: &mut [f64], j: Option<Jacobians<'_, '_>>) -> bool {
                r[0] = 1.0;
                if let Some(j) = j {
                    if let Some(j0) = j[0].as_deref_mut() {
                        j0[0] = self.0;
                    }
                }
                self.0 != 0.0
            }
        }
        let column = |_| {
            Some(BlockColumn {
                tangent_size: 1,
                plus_jacobian: None,
            })
        };
        let run = |cost: &Bad| {
            let mut r = [0.0];
            let mut c = [0.0];
            linearize_residual_block(cost, None, &[&[0.0]], column, &mut r, Some(&mut c), &mut [])
        };
        assert_eq!(run(&Bad(0.0)), Err(LinearizationFailure::CostFunction));
        assert_eq!(
            run(&Bad(f64::NAN)),
            Err(LinearizationFailure::NonFiniteJacobian)
        );
        assert_eq!(run(&Bad(2.0)), Ok(0.5));
    }
}
