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
//! complement (with a pseudo-inverse of `H_mm` that drops tiny eigenvalues, computed block by
//! block where the removed blocks do not couple, see the `eigen` module of this crate's
//! marginalisation):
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

mod eigen;
mod error;
mod linearization;
mod options;
mod prior;

use std::sync::Arc;

use factorgraph::{ParameterBlockId, Problem, ResidualBlockId};

pub use error::MarginalizationError;
pub use options::{MarginalizationOptions, PriorJacobian};
pub use prior::MarginalPrior;

use prior::PriorData;

/// The result of [`marginalize_in_place`].
#[derive(Debug, Clone)]
pub struct MarginalizationStep {
    /// The prior that was formed.
    pub prior: MarginalPrior,
    /// Its residual block in the problem (`None` when the prior is empty and was not added).
    pub residual: Option<ResidualBlockId>,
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
    let present: Vec<ParameterBlockId> = to_remove
        .iter()
        .copied()
        .filter(|&id| problem.has_parameter_block(id))
        .collect();
    problem.remove_parameter_blocks(&present)?;
    let residual = if prior.is_empty() {
        None
    } else {
        let kept = prior.kept_blocks().to_vec();
        Some(problem.add_residual_block(prior.clone(), None, &kept)?)
    };
    Ok(MarginalizationStep { prior, residual })
}

/// Linearises the residual blocks touching `to_remove` at the problem's current values (exactly
/// as the solver does: the same evaluator, loss correction and plus-Jacobians) and eliminates
/// the removed blocks; see the formulas above `marginalize` in this crate's marginalization module.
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
    let system = linearization::linearize(problem, &removed)?;
    let m = system.removed_dimension;
    let removed_blocks: Vec<(usize, usize)> = system.program.blocks()[..system.num_removed_blocks]
        .iter()
        .map(|b| (b.tangent_offset(), b.tangent_size()))
        .collect();
    let (h_star, b_star) = eigen::schur_complement(&system.h, &system.b, &removed_blocks, options)?;
    let (jacobian, r0) = eigen::square_root(&h_star, &b_star, options)?;

    // The prior's blocks.
    let kept_blocks = &system.program.blocks()[system.num_removed_blocks..];
    let mut kept = Vec::with_capacity(kept_blocks.len());
    let mut sizes = Vec::with_capacity(kept_blocks.len());
    let mut tangent_sizes = Vec::with_capacity(kept_blocks.len());
    let mut tangent_offsets = Vec::with_capacity(kept_blocks.len());
    let mut ambient_offsets = Vec::with_capacity(kept_blocks.len());
    let mut manifolds = Vec::with_capacity(kept_blocks.len());
    let mut x0 = Vec::new();
    for block in kept_blocks {
        kept.push(block.id());
        let values = problem.parameter_values(block.id())?;
        sizes.push(values.len());
        tangent_sizes.push(block.tangent_size());
        tangent_offsets.push(block.tangent_offset() - m);
        ambient_offsets.push(x0.len());
        x0.extend_from_slice(values);
        manifolds.push(problem.manifold(block.id())?.cloned());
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
            tangent_dimension: b_star.len(),
            removed_dimension: m,
            mode: options.prior_jacobian,
        }),
    })
}
