//! [`MarginalPrior`]: the linear prior a marginalisation leaves, an ordinary cost function.

use std::sync::Arc;

use factorgraph::{CostFunction, Jacobians, Manifold, ParameterBlockId};
use faer::MatRef;

use super::PriorJacobian;

/// A linear prior `r(x) = r₀ + J · (x ⊟ x₀)` on the kept blocks, the result of [`marginalize`](super::marginalize).
///
/// An ordinary [`CostFunction`] with tangent-space Jacobians: add it with
/// `problem.add_residual_block(prior.clone(), None, prior.kept_blocks())`. Cloning is cheap
/// (the data is shared).
#[derive(Debug, Clone)]
pub struct MarginalPrior {
    pub(super) inner: Arc<PriorData>,
}

#[derive(Debug)]
pub(super) struct PriorData {
    pub kept: Vec<ParameterBlockId>,
    pub sizes: Vec<usize>,
    pub tangent_sizes: Vec<usize>,
    /// Start of each kept block in the columns of `jacobian`.
    pub tangent_offsets: Vec<usize>,
    pub manifolds: Vec<Option<Arc<dyn Manifold>>>,
    /// `x₀`, all kept blocks concatenated (ambient).
    pub x0: Vec<f64>,
    /// Start of each kept block in `x0`.
    pub ambient_offsets: Vec<usize>,
    /// `J`, `rank × tangent_dimension`, row-major.
    pub jacobian: Vec<f64>,
    pub r0: Vec<f64>,
    pub tangent_dimension: usize,
    pub removed_dimension: usize,
    pub mode: PriorJacobian,
}

impl MarginalPrior {
    /// The blocks the prior is over, in the order of its parameter blocks.
    pub fn kept_blocks(&self) -> &[ParameterBlockId] {
        &self.inner.kept
    }

    /// `x₀` of kept block `k` (ambient values at marginalisation time).
    pub fn linearization_point(&self, k: usize) -> Option<&[f64]> {
        let d = &self.inner;
        let start = *d.ambient_offsets.get(k)?;
        Some(&d.x0[start..start + d.sizes[k]])
    }

    /// `J`, row-major `num_residuals × tangent_dimension`.
    pub fn sqrt_information(&self) -> &[f64] {
        &self.inner.jacobian
    }

    /// `r₀`, the residual at the linearisation point.
    pub fn residual_at_linearization_point(&self) -> &[f64] {
        &self.inner.r0
    }

    /// `Σ` of the kept blocks' tangent sizes (the columns of `J`).
    pub fn tangent_dimension(&self) -> usize {
        self.inner.tangent_dimension
    }

    /// The rank of the Schur complement kept (the residual count).
    pub fn rank(&self) -> usize {
        self.inner.r0.len()
    }

    /// Tangent dimension of the blocks eliminated to form this prior.
    pub fn removed_dimension(&self) -> usize {
        self.inner.removed_dimension
    }

    /// `JᵀJ`, the information of the prior in the kept blocks' tangent spaces
    /// (`tangent_dimension²`, row-major).
    pub fn information(&self) -> Vec<f64> {
        let d = &self.inner;
        let n = d.tangent_dimension;
        let j = MatRef::from_row_major_slice(&d.jacobian, d.r0.len(), n);
        let h = j.transpose() * j;
        let mut out = vec![0.0; n * n];
        for r in 0..n {
            for c in 0..n {
                out[r * n + c] = h[(r, c)];
            }
        }
        out
    }

    /// `Jᵀ r₀`, the gradient of the prior's cost at the linearisation point.
    pub fn gradient_at_linearization_point(&self) -> Vec<f64> {
        let d = &self.inner;
        let n = d.tangent_dimension;
        let mut g = vec![0.0; n];
        for (i, &ri) in d.r0.iter().enumerate() {
            for c in 0..n {
                g[c] += d.jacobian[i * n + c] * ri;
            }
        }
        g
    }

    /// Whether the prior has no residuals (nothing kept, or zero information).
    pub fn is_empty(&self) -> bool {
        self.inner.r0.is_empty() || self.inner.kept.is_empty()
    }
}

/// Central-difference step of [`PriorJacobian::Numeric`].
const NUMERIC_STEP: f64 = 1e-6;

impl CostFunction for MarginalPrior {
    fn num_residuals(&self) -> usize {
        self.inner.r0.len()
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &self.inner.sizes
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&self.inner.tangent_sizes)
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let d = &*self.inner;
        let n = d.tangent_dimension;
        let rank = d.r0.len();
        let mut delta = vec![0.0; n];
        for (k, x) in parameters.iter().enumerate() {
            let x0 = &d.x0[d.ambient_offsets[k]..d.ambient_offsets[k] + d.sizes[k]];
            let out = &mut delta[d.tangent_offsets[k]..d.tangent_offsets[k] + d.tangent_sizes[k]];
            match &d.manifolds[k] {
                Some(m) => {
                    if !m.minus(x, x0, out) {
                        return false;
                    }
                }
                None => {
                    for ((o, a), b) in out.iter_mut().zip(x.iter()).zip(x0) {
                        *o = a - b;
                    }
                }
            }
        }
        for i in 0..rank {
            let row = &d.jacobian[i * n..(i + 1) * n];
            residuals[i] = d.r0[i] + row.iter().zip(&delta).map(|(a, b)| a * b).sum::<f64>();
        }
        if !residuals.iter().all(|r| r.is_finite()) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        for (k, slot) in jacobians.iter_mut().enumerate() {
            let Some(out) = slot.as_deref_mut() else {
                continue;
            };
            let t = d.tangent_sizes[k];
            let off = d.tangent_offsets[k];
            let tangent_map = match (&d.manifolds[k], d.mode) {
                (Some(m), PriorJacobian::Numeric) => {
                    let x0 = &d.x0[d.ambient_offsets[k]..d.ambient_offsets[k] + d.sizes[k]];
                    match numeric_minus_derivative(m.as_ref(), parameters[k], x0) {
                        Some(map) => Some(map),
                        None => return false,
                    }
                }
                _ => None,
            };
            for i in 0..rank {
                let row = &d.jacobian[i * n + off..i * n + off + t];
                let dst = &mut out[i * t..(i + 1) * t];
                match &tangent_map {
                    None => dst.copy_from_slice(row),
                    Some(map) => {
                        for (c, v) in dst.iter_mut().enumerate() {
                            *v = (0..t).map(|j| row[j] * map[j * t + c]).sum();
                        }
                    }
                }
            }
        }
        true
    }
}

/// `D = ∂((x ⊞ Δ) ⊟ x₀)/∂Δ` at `Δ = 0` (`t × t`, row-major) by central differences.
fn numeric_minus_derivative(m: &dyn Manifold, x: &[f64], x0: &[f64]) -> Option<Vec<f64>> {
    let t = m.tangent_size();
    let mut map = vec![0.0; t * t];
    let mut step = vec![0.0; t];
    let mut y = vec![0.0; m.ambient_size()];
    let mut plus_d = vec![0.0; t];
    let mut minus_d = vec![0.0; t];
    for j in 0..t {
        step[j] = NUMERIC_STEP;
        if !(m.plus(x, &step, &mut y) && m.minus(&y, x0, &mut plus_d)) {
            return None;
        }
        step[j] = -NUMERIC_STEP;
        if !(m.plus(x, &step, &mut y) && m.minus(&y, x0, &mut minus_d)) {
            return None;
        }
        step[j] = 0.0;
        for i in 0..t {
            map[i * t + j] = (plus_d[i] - minus_d[i]) / (2.0 * NUMERIC_STEP);
        }
    }
    map.iter().all(|v| v.is_finite()).then_some(map)
}
