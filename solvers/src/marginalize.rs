//! Marginalisation: eliminating parameter blocks into a linear prior factor.
//!
//! Given a [`Problem`] at its current estimate `x̄` and a set of blocks `m` to remove, every
//! residual block that touches a removed block is linearised (with its robust loss, using Ceres'
//! corrector) in the tangent spaces of the blocks it touches:
//!
//! ```text
//! rᵢ(x̄ ⊞ δ) ≈ rᵢ + Jᵢ δ,     H = Σ Jᵢᵀ Jᵢ,   b = Σ Jᵢᵀ rᵢ
//! ```
//!
//! The columns are the removed blocks (`m`) and the *kept* blocks `n` those residuals also touch.
//! Constant blocks are held fixed (no columns). The removed blocks are eliminated by the Schur
//! complement (with a pseudo-inverse of `H_mm` that drops tiny eigenvalues):
//!
//! ```text
//! H* = H_nn − H_nm H_mm⁺ H_mn,      b* = b_n − H_nm H_mm⁺ b_m
//! ```
//!
//! and `H* = V Λ Vᵀ` is factored, dropping tiny eigenvalues (VINS-Mono's `MarginalizationInfo`),
//! into a square-root form `J = Λ^{½} Vᵀ`, `r₀ = Λ^{-½} Vᵀ b*`, so that
//! `½‖r₀ + J δ‖² = ½ δᵀ H* δ + b*ᵀ δ + const`. The result, a [`MarginalPrior`], is an ordinary
//! [`CostFunction`] over the kept blocks:
//!
//! ```text
//! r(x) = r₀ + J · (x ⊟ x₀)      (x₀ = x̄ on the kept blocks, fixed: first-estimate linearisation)
//! ```
//!
//! where `⊟` is each kept block's manifold `minus` (stored with the prior). Its Jacobians are given
//! in the tangent spaces ([`CostFunction::tangent_sizes`] = the kept blocks' tangent sizes); see
//! [`PriorJacobian`] for exactly what they are away from `x₀`.
//!
//! Priors compose: a previous prior touching a removed block is a residual block like any other,
//! so it is linearised and marginalised into the next prior.
//!
//! # Sliding windows
//!
//! A prior refers to its blocks by [`ParameterBlockId`]. Ids are generational handles that stay
//! valid while *other* blocks are added to or removed from the problem, so a sliding window keeps
//! one `Problem` for its whole life and, at every step:
//!
//! 1. adds the new state's blocks and residuals;
//! 2. solves;
//! 3. marginalises the oldest state (and the landmarks anchored in it): [`marginalize_in_place`]
//!    computes the prior, removes the blocks (which removes every residual touching them,
//!    including the previous prior if it touched them) and adds the new prior over the kept
//!    blocks.
//!
//! ```
//! use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
//! use solvers::{marginalize_in_place, MarginalizationOptions};
//! /// r = (x₁ − x₀) − d: a 1-D odometry edge.
//! struct Step(f64);
//! impl CostFunctor for Step {
//!     const NUM_RESIDUALS: usize = 1;
//!     const PARAMETER_SIZES: &'static [usize] = &[1, 1];
//!     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
//!         r[0] = p[1][0] - p[0][0] - self.0;
//!         true
//!     }
//! }
//! /// r = x: anchors the first state.
//! struct Anchor;
//! impl CostFunctor for Anchor {
//!     const NUM_RESIDUALS: usize = 1;
//!     const PARAMETER_SIZES: &'static [usize] = &[1];
//!     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
//!         r[0] = p[0][0];
//!         true
//!     }
//! }
//! let mut problem = Problem::new();
//! let mut window = std::collections::VecDeque::new();
//! let first = problem.add_parameter_block(&[0.0]);
//! problem.add_residual_block(AutoDiffCostFunction::<_, 1>::new(Anchor), None, &[first]).unwrap();
//! window.push_back(first);
//! for _ in 0..20 {
//!     // 1. a new state and its edge to the newest one.
//!     let newest = *window.back().unwrap();
//!     let x = problem.add_parameter_block(&[0.0]);
//!     let edge = AutoDiffCostFunction::<_, 2>::new(Step(1.0));
//!     problem.add_residual_block(edge, None, &[newest, x]).unwrap();
//!     window.push_back(x);
//!     // 2. solve.
//!     solvers::solve(&mut problem, &solvers::Options::default()).unwrap();
//!     // 3. keep five states: marginalise the oldest into a prior on its neighbours.
//!     if window.len() > 5 {
//!         let oldest = window.pop_front().unwrap();
//!         marginalize_in_place(&mut problem, &[oldest], &MarginalizationOptions::default())
//!             .unwrap();
//!     }
//! }
//! solvers::solve(&mut problem, &solvers::Options::default()).unwrap();
//! let last = problem.parameter_values(*window.back().unwrap()).unwrap()[0];
//! assert!((last - 20.0).abs() < 1e-6);
//! assert_eq!(problem.num_parameter_blocks(), 5);
//! ```
//!
//! To build a fresh problem per step instead (VINS-Mono style), call [`marginalize`] and add the
//! prior with `problem.add_residual_block(prior.clone(), None, prior.kept_blocks())`: the ids
//! must then refer to the same blocks in the new problem (e.g. a problem cloned from the old one).

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use factorgraph::{
    CostFunction, Jacobians, Manifold, ParameterBlockId, Problem, ProblemError, ResidualBlockId,
};
use faer::{Mat, MatRef, Side};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How a [`MarginalPrior`] computes its Jacobians at `x ≠ x₀`.
///
/// The residual is `r = r₀ + J · (x ⊟ x₀)`; in the tangent space of block `k` at `x`,
/// `∂r/∂Δₖ = Jₖ · Dₖ` with `Dₖ = ∂((xₖ ⊞ Δ) ⊟ x₀ₖ)/∂Δ` at `Δ = 0`. `Dₖ = I` at `x = x₀` and for
/// every block without a manifold (Euclidean), whatever the option.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PriorJacobian {
    /// `Dₖ` by central differences of `Δ ↦ (xₖ ⊞ Δ) ⊟ x₀ₖ` (step `1e-6`, two `plus` and two
    /// `minus` per tangent direction): the Jacobian of the residual actually evaluated, to about
    /// `1e-9`, so that the solver's gradient is consistent with its cost.
    #[default]
    Numeric,
    /// `Dₖ = I`: the Jacobian at the linearisation point, kept fixed (VINS-Mono's
    /// `MarginalizationFactor`). Cheapest; the gradient is approximate away from `x₀`.
    FirstEstimate,
}

/// Options of [`marginalize`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MarginalizationOptions {
    /// Eigenvalues `λ ≤ relative_eigenvalue_tolerance · λ_max` are dropped, both when
    /// pseudo-inverting `H_mm` and when factoring the Schur complement. Default `1e-10`.
    pub relative_eigenvalue_tolerance: f64,
    /// Eigenvalues `λ ≤ min_eigenvalue` are dropped as well (VINS-Mono uses an absolute `1e-8`).
    /// Default `0`.
    pub min_eigenvalue: f64,
    /// The prior's Jacobians away from the linearisation point.
    pub prior_jacobian: PriorJacobian,
}

impl Default for MarginalizationOptions {
    fn default() -> Self {
        Self {
            relative_eigenvalue_tolerance: 1e-10,
            min_eigenvalue: 0.0,
            prior_jacobian: PriorJacobian::default(),
        }
    }
}

impl MarginalizationOptions {
    /// Checks the tolerances (finite, non-negative).
    pub fn validate(&self) -> Result<(), MarginalizationError> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.relative_eigenvalue_tolerance) || !ok(self.min_eigenvalue) {
            return Err(MarginalizationError::InvalidOption(format!(
                "tolerances must be finite and non-negative: relative {}, min {}",
                self.relative_eigenvalue_tolerance, self.min_eigenvalue
            )));
        }
        Ok(())
    }
}

/// Why a marginalisation failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MarginalizationError {
    /// An id is unknown, or the problem is otherwise malformed.
    #[error("invalid problem: {0}")]
    Problem(#[from] ProblemError),
    /// An option is out of range.
    #[error("invalid marginalisation option: {0}")]
    InvalidOption(String),
    /// A residual block could not be evaluated at the current estimate.
    #[error("residual block {0:?} cannot be evaluated at the current estimate")]
    EvaluationFailed(ResidualBlockId),
    /// A block's manifold failed (plus-Jacobian) at the current estimate.
    #[error("the manifold of parameter block {0:?} failed at the current estimate")]
    ManifoldFailed(ParameterBlockId),
    /// The linearised information contains NaN or infinity.
    #[error("the linearised information is not finite")]
    NonFinite,
    /// The eigen-decomposition failed.
    #[error("eigen-decomposition failed: {0}")]
    Decomposition(String),
}

/// A linear prior `r(x) = r₀ + J · (x ⊟ x₀)` on the kept blocks, the result of [`marginalize`].
///
/// An ordinary [`CostFunction`] with tangent-space Jacobians: add it with
/// `problem.add_residual_block(prior.clone(), None, prior.kept_blocks())`. Cloning is cheap
/// (the data is shared).
#[derive(Debug, Clone)]
pub struct MarginalPrior {
    inner: Arc<PriorData>,
}

#[derive(Debug)]
struct PriorData {
    kept: Vec<ParameterBlockId>,
    sizes: Vec<usize>,
    tangent_sizes: Vec<usize>,
    /// Start of each kept block in the columns of `jacobian`.
    tangent_offsets: Vec<usize>,
    manifolds: Vec<Option<Arc<dyn Manifold>>>,
    /// `x₀`, all kept blocks concatenated (ambient).
    x0: Vec<f64>,
    /// Start of each kept block in `x0`.
    ambient_offsets: Vec<usize>,
    /// `J`, `rank × tangent_dimension`, row-major.
    jacobian: Vec<f64>,
    r0: Vec<f64>,
    tangent_dimension: usize,
    removed_dimension: usize,
    mode: PriorJacobian,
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

/// Marginalises blocks with fixed options; see the [module documentation](self).
#[derive(Debug, Clone, Default)]
pub struct Marginalizer {
    /// The options used.
    pub options: MarginalizationOptions,
}

/// The result of [`marginalize_in_place`].
#[derive(Debug, Clone)]
pub struct MarginalizationStep {
    /// The prior that was formed.
    pub prior: MarginalPrior,
    /// Its residual block in the problem (`None` when the prior is empty and was not added).
    pub residual: Option<ResidualBlockId>,
}

impl Marginalizer {
    /// A marginaliser with `options`.
    pub fn new(options: MarginalizationOptions) -> Self {
        Self { options }
    }

    /// [`marginalize`] with these options.
    pub fn marginalize(
        &self,
        problem: &Problem,
        to_remove: &[ParameterBlockId],
    ) -> Result<MarginalPrior, MarginalizationError> {
        marginalize(problem, to_remove, &self.options)
    }

    /// [`marginalize_in_place`] with these options.
    pub fn marginalize_in_place(
        &self,
        problem: &mut Problem,
        to_remove: &[ParameterBlockId],
    ) -> Result<MarginalizationStep, MarginalizationError> {
        marginalize_in_place(problem, to_remove, &self.options)
    }
}

/// One sliding-window step: [`marginalize`] `to_remove`, remove those blocks from the problem
/// (with every residual block touching them, previous priors included), and add the prior over
/// the kept blocks (unless it is empty). Ids of all other blocks stay valid.
pub fn marginalize_in_place(
    problem: &mut Problem,
    to_remove: &[ParameterBlockId],
    options: &MarginalizationOptions,
) -> Result<MarginalizationStep, MarginalizationError> {
    let prior = marginalize(problem, to_remove, options)?;
    for &id in to_remove {
        if problem.has_parameter_block(id) {
            problem.remove_parameter_block(id)?;
        }
    }
    let residual = if prior.is_empty() {
        None
    } else {
        let kept = prior.kept_blocks().to_vec();
        Some(problem.add_residual_block(prior.clone(), None, &kept)?)
    };
    Ok(MarginalizationStep { prior, residual })
}

/// A column block of the linearised system.
struct Column {
    id: ParameterBlockId,
    offset: usize,
    tangent: usize,
}

/// Linearises the residual blocks touching `to_remove` at the problem's current values and
/// eliminates the removed blocks; see the [module documentation](self).
///
/// Constant blocks (removed or kept) are held fixed and get no columns. Duplicated ids in
/// `to_remove` are ignored.
pub fn marginalize(
    problem: &Problem,
    to_remove: &[ParameterBlockId],
    options: &MarginalizationOptions,
) -> Result<MarginalPrior, MarginalizationError> {
    options.validate()?;
    let mut removed: Vec<ParameterBlockId> = Vec::with_capacity(to_remove.len());
    for &id in to_remove {
        problem.parameter_block_size(id)?;
        if !removed.contains(&id) {
            removed.push(id);
        }
    }
    let removed_set: HashSet<ParameterBlockId> = removed.iter().copied().collect();
    let is_removed = |id: &ParameterBlockId| removed_set.contains(id);

    // Residual blocks touching a removed block, in slot order.
    let mut residuals = Vec::new();
    for r in problem.residual_block_ids() {
        let view = problem.residual_block(r)?;
        if view.blocks.iter().any(is_removed) {
            residuals.push(r);
        }
    }

    // Columns: removed (variable) blocks first, then the kept variable blocks in first-use order.
    let mut columns: Vec<Column> = Vec::new();
    let mut column_of: HashMap<ParameterBlockId, usize> = HashMap::new();
    let mut dim = 0;
    for &id in &removed {
        if !problem.is_constant(id)? && problem.num_residual_blocks_of(id)? > 0 {
            let tangent = problem.parameter_block_tangent_size(id)?;
            column_of.insert(id, columns.len());
            columns.push(Column {
                id,
                offset: dim,
                tangent,
            });
            dim += tangent;
        }
    }
    let removed_dim = dim;
    let num_removed_columns = columns.len();
    for &r in &residuals {
        for &id in problem.residual_block(r)?.blocks {
            if !is_removed(&id) && !column_of.contains_key(&id) && !problem.is_constant(id)? {
                let tangent = problem.parameter_block_tangent_size(id)?;
                column_of.insert(id, columns.len());
                columns.push(Column {
                    id,
                    offset: dim,
                    tangent,
                });
                dim += tangent;
            }
        }
    }

    // Accumulate H = Σ JᵀJ and b = Σ Jᵀr in the tangent spaces.
    let mut h = Mat::<f64>::zeros(dim, dim);
    let mut b = vec![0.0; dim];
    let mut scratch = Scratch::default();
    for &r in &residuals {
        accumulate(
            problem,
            r,
            &column_of,
            &columns,
            &mut scratch,
            &mut h,
            &mut b,
        )?;
    }
    if !(b.iter().all(|v| v.is_finite())
        && (0..dim).all(|c| h.col(c).iter().all(|v| v.is_finite())))
    {
        return Err(MarginalizationError::NonFinite);
    }

    // Schur complement onto the kept columns.
    let m = removed_dim;
    let n = dim - m;
    let mut h_star = Mat::<f64>::zeros(n, n);
    let mut b_star = b[m..].to_vec();
    for c in 0..n {
        for r in 0..n {
            h_star[(r, c)] = 0.5 * (h[(m + r, m + c)] + h[(m + c, m + r)]);
        }
    }
    if m > 0 && n > 0 {
        let h_mm = Mat::from_fn(m, m, |r, c| 0.5 * (h[(r, c)] + h[(c, r)]));
        // W = V_k Λ_k^{-½} so that H_mm⁺ = W Wᵀ.
        let (values, vectors) = eigen(&h_mm)?;
        let keep = kept_eigenvalues(&values, options);
        let w = Mat::from_fn(m, keep.len(), |r, c| {
            vectors[(r, keep[c])] / values[keep[c]].sqrt()
        });
        let h_nm = h.submatrix(m, 0, n, m);
        let a = h_nm * &w; // n × k
        h_star -= &a * a.transpose();
        let wt_bm: Vec<f64> = (0..keep.len())
            .map(|c| (0..m).map(|r| w[(r, c)] * b[r]).sum())
            .collect();
        for (r, bs) in b_star.iter_mut().enumerate() {
            *bs -= (0..keep.len()).map(|c| a[(r, c)] * wt_bm[c]).sum::<f64>();
        }
    }

    // Square-root form of H*.
    let (jacobian, r0) = if n == 0 {
        (Vec::new(), Vec::new())
    } else {
        let sym = Mat::from_fn(n, n, |r, c| 0.5 * (h_star[(r, c)] + h_star[(c, r)]));
        let (values, vectors) = eigen(&sym)?;
        let keep = kept_eigenvalues(&values, options);
        let rank = keep.len();
        let mut jacobian = vec![0.0; rank * n];
        let mut r0 = vec![0.0; rank];
        for (i, &e) in keep.iter().enumerate() {
            let s = values[e].sqrt();
            let v = vectors.col(e);
            for c in 0..n {
                jacobian[i * n + c] = s * v[c];
            }
            r0[i] = (0..n).map(|c| v[c] * b_star[c]).sum::<f64>() / s;
        }
        (jacobian, r0)
    };

    // The prior's blocks.
    let kept_columns = &columns[num_removed_columns..];
    let mut kept = Vec::with_capacity(kept_columns.len());
    let mut sizes = Vec::with_capacity(kept_columns.len());
    let mut tangent_sizes = Vec::with_capacity(kept_columns.len());
    let mut tangent_offsets = Vec::with_capacity(kept_columns.len());
    let mut ambient_offsets = Vec::with_capacity(kept_columns.len());
    let mut manifolds = Vec::with_capacity(kept_columns.len());
    let mut x0 = Vec::new();
    for col in kept_columns {
        kept.push(col.id);
        let values = problem.parameter_values(col.id)?;
        sizes.push(values.len());
        tangent_sizes.push(col.tangent);
        tangent_offsets.push(col.offset - m);
        ambient_offsets.push(x0.len());
        x0.extend_from_slice(values);
        manifolds.push(problem.manifold(col.id)?.cloned());
    }
    Ok(MarginalPrior {
        inner: Arc::new(PriorData {
            kept,
            sizes,
            tangent_sizes,
            tangent_offsets,
            manifolds,
            x0,
            ambient_offsets,
            jacobian,
            r0,
            tangent_dimension: n,
            removed_dimension: m,
            mode: options.prior_jacobian,
        }),
    })
}

/// Buffers reused across residual blocks.
#[derive(Default)]
struct Scratch {
    residuals: Vec<f64>,
    /// Per block: the raw Jacobian (ambient or tangent columns).
    raw: Vec<Vec<f64>>,
    plus_jacobian: Vec<f64>,
    /// The residual's tangent Jacobian over its column blocks, `m × width`, row-major.
    jacobian: Vec<f64>,
}

/// Linearises one residual block and adds its `JᵀJ`, `Jᵀr` to `h`, `b`.
fn accumulate(
    problem: &Problem,
    id: ResidualBlockId,
    column_of: &HashMap<ParameterBlockId, usize>,
    columns: &[Column],
    scratch: &mut Scratch,
    h: &mut Mat<f64>,
    b: &mut [f64],
) -> Result<(), MarginalizationError> {
    let view = problem.residual_block(id)?;
    let cost = view.cost;
    let num_residuals = cost.num_residuals();
    let tangent_given = cost.tangent_sizes();
    let blocks = view.blocks;
    let mut params: Vec<&[f64]> = Vec::with_capacity(blocks.len());
    for &pb in blocks {
        params.push(problem.parameter_values(pb)?);
    }
    // Jacobian widths as the cost function writes them; `None` for blocks without columns.
    let block_columns: Vec<Option<usize>> =
        blocks.iter().map(|pb| column_of.get(pb).copied()).collect();
    scratch.raw.resize_with(blocks.len(), Vec::new);
    for (k, pb) in blocks.iter().enumerate() {
        let width = match tangent_given {
            Some(t) => t[k],
            None => problem.parameter_block_size(*pb)?,
        };
        scratch.raw[k].clear();
        if block_columns[k].is_some() {
            scratch.raw[k].resize(num_residuals * width, 0.0);
        }
    }
    scratch.residuals.clear();
    scratch.residuals.resize(num_residuals, 0.0);
    let ok = {
        let mut slots: Vec<Option<&mut [f64]>> = scratch
            .raw
            .iter_mut()
            .zip(&block_columns)
            .map(|(raw, col)| col.map(|_| raw.as_mut_slice()))
            .collect();
        cost.evaluate(&params, &mut scratch.residuals, Some(&mut slots))
    };
    if !ok || !scratch.residuals.iter().all(|v| v.is_finite()) {
        return Err(MarginalizationError::EvaluationFailed(id));
    }

    // The residual's tangent Jacobian, blocks side by side.
    let width: usize = block_columns
        .iter()
        .flatten()
        .map(|&c| columns[c].tangent)
        .sum();
    if width == 0 {
        return Ok(());
    }
    scratch.jacobian.clear();
    scratch.jacobian.resize(num_residuals * width, 0.0);
    let mut start = 0;
    for (k, pb) in blocks.iter().enumerate() {
        let Some(c) = block_columns[k] else {
            continue;
        };
        let t = columns[c].tangent;
        let raw = &scratch.raw[k];
        let manifold = problem.manifold(*pb)?;
        match (tangent_given, manifold) {
            (None, Some(manifold)) => {
                let a = manifold.ambient_size();
                scratch.plus_jacobian.clear();
                scratch.plus_jacobian.resize(a * t, 0.0);
                if !manifold.plus_jacobian(params[k], &mut scratch.plus_jacobian) {
                    return Err(MarginalizationError::ManifoldFailed(*pb));
                }
                let p = &scratch.plus_jacobian;
                for i in 0..num_residuals {
                    for j in 0..t {
                        scratch.jacobian[i * width + start + j] =
                            (0..a).map(|l| raw[i * a + l] * p[l * t + j]).sum();
                    }
                }
            }
            _ => {
                for i in 0..num_residuals {
                    scratch.jacobian[i * width + start..i * width + start + t]
                        .copy_from_slice(&raw[i * t..(i + 1) * t]);
                }
            }
        }
        start += t;
    }
    if let Some(loss) = view.loss {
        let sq_norm: f64 = scratch.residuals.iter().map(|r| r * r).sum();
        correct_for_loss(
            sq_norm,
            loss.evaluate(sq_norm),
            &mut scratch.residuals,
            &mut scratch.jacobian,
            width,
        );
    }

    // JᵀJ and Jᵀr, scattered into the global system.
    let j = MatRef::from_row_major_slice(&scratch.jacobian, num_residuals, width);
    let jtj = j.transpose() * j;
    let global: Vec<usize> = block_columns
        .iter()
        .flatten()
        .flat_map(|&c| columns[c].offset..columns[c].offset + columns[c].tangent)
        .collect();
    for (q, &gq) in global.iter().enumerate() {
        let mut jtr = 0.0;
        for i in 0..num_residuals {
            jtr += scratch.jacobian[i * width + q] * scratch.residuals[i];
        }
        b[gq] += jtr;
        for (p, &gp) in global.iter().enumerate() {
            h[(gp, gq)] += jtj[(p, q)];
        }
    }
    Ok(())
}

/// Ceres' robust corrector (`ceres/corrector.cc`): rescales the residual and the Jacobian
/// (`m × width`, row-major) so that the Gauss-Newton model of `½ρ(‖r‖²)` is `½‖r̃ + J̃ δ‖²`.
fn correct_for_loss(
    sq_norm: f64,
    rho: [f64; 3],
    r: &mut [f64],
    jacobian: &mut [f64],
    width: usize,
) {
    let sqrt_rho1 = rho[1].max(0.0).sqrt();
    let (residual_scaling, alpha_sq_norm) = if sq_norm == 0.0 || rho[2] <= 0.0 || rho[1] <= 0.0 {
        (sqrt_rho1, 0.0)
    } else {
        let d = 1.0 + 2.0 * sq_norm * rho[2] / rho[1];
        let alpha = 1.0 - d.sqrt();
        (sqrt_rho1 / (1.0 - alpha), alpha / sq_norm)
    };
    let m = r.len();
    if alpha_sq_norm == 0.0 {
        jacobian.iter_mut().for_each(|v| *v *= sqrt_rho1);
    } else {
        // v = rᵀ J, then J ← √ρ' (J − α/s · r vᵀ).
        let mut v = vec![0.0; width];
        for i in 0..m {
            for j in 0..width {
                v[j] += r[i] * jacobian[i * width + j];
            }
        }
        for i in 0..m {
            for j in 0..width {
                let x = &mut jacobian[i * width + j];
                *x = sqrt_rho1 * (*x - alpha_sq_norm * r[i] * v[j]);
            }
        }
    }
    r.iter_mut().for_each(|v| *v *= residual_scaling);
}

/// Eigenvalues (ascending) and eigenvectors (columns) of a symmetric matrix.
fn eigen(a: &Mat<f64>) -> Result<(Vec<f64>, Mat<f64>), MarginalizationError> {
    let evd = a
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| MarginalizationError::Decomposition(format!("{e:?}")))?;
    let values: Vec<f64> = evd.S().column_vector().iter().copied().collect();
    Ok((values, evd.U().to_owned()))
}

/// Indices of the eigenvalues above both thresholds.
fn kept_eigenvalues(values: &[f64], options: &MarginalizationOptions) -> Vec<usize> {
    let max = values.iter().fold(0.0f64, |a, &v| a.max(v));
    let threshold = (options.relative_eigenvalue_tolerance * max).max(options.min_eigenvalue);
    values
        .iter()
        .enumerate()
        .filter(|(_, &v)| v > threshold && v > 0.0)
        .map(|(i, _)| i)
        .collect()
}
