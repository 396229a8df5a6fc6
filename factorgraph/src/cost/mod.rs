//! Cost functions: residuals and their Jacobians.
//!
//! Three ways to write one:
//! - implement [`CostFunction`] directly, with analytic Jacobians (optionally given in the
//!   blocks' tangent spaces, see [`CostFunction::tangent_sizes`]), or [`SizedCostFunction`]
//!   (the same with compile-time sizes) wrapped in [`AnalyticCostFunction`];
//! - write a [`CostFunctor`] once, generically over [`Scalar`](crate::Scalar), and wrap it in
//!   [`AutoDiffCostFunction`] (dual numbers) or [`NumericDiffCostFunction`] (finite differences).

mod autodiff;
mod numeric_diff;
mod sized;

pub use autodiff::AutoDiffCostFunction;
pub use numeric_diff::{DynResidualFn, NumericDiffCostFunction, NumericDiffMethod};
pub use sized::{AnalyticCostFunction, SizedCostFunction};

use crate::{F64Ops, Scalar};

/// Jacobian output buffers, one per parameter block; `None` where the caller does not need it
/// (a constant block, or a block the solver eliminates differently).
///
/// Block `i` is row-major, `num_residuals × cols_i`, where `cols_i` is the block's ambient size,
/// or its tangent size when [`CostFunction::tangent_sizes`] returns `Some`.
pub type Jacobians<'a, 'b> = &'a mut [Option<&'b mut [f64]>];

/// A residual `r(x₁, …, x_k) ∈ ℝᵐ` over `k` parameter blocks, with its Jacobians.
///
/// Implementations must be pure (no interior mutation visible to callers): the solver evaluates
/// many residual blocks in parallel.
pub trait CostFunction: Send + Sync {
    /// `m`, the number of residuals.
    fn num_residuals(&self) -> usize;

    /// The ambient size of each parameter block, in order.
    fn parameter_block_sizes(&self) -> &[usize];

    /// `None` (the default): Jacobians are with respect to the ambient coordinates and the solver
    /// chains them through each block's [`Manifold::plus_jacobian`](crate::Manifold::plus_jacobian).
    ///
    /// `Some(sizes)`: Jacobians are given directly in each block's tangent space,
    /// `∂r(x ⊞ δ)/∂δ` at `δ = 0`, with `sizes[i]` columns; the sizes must equal the tangent sizes
    /// of the manifolds the blocks are given (checked when the residual is added and when a
    /// manifold is set). This skips the product with the plus-Jacobian, which dominates the cost of
    /// rotation-heavy problems, and is how GTSAM and g2o take Jacobians.
    fn tangent_sizes(&self) -> Option<&[usize]> {
        None
    }

    /// Computes the residuals and, where requested, the Jacobians.
    ///
    /// Returns `false` if the residual cannot be evaluated at these parameters (e.g. a point
    /// behind the camera); the solver then rejects the step. This is not an error.
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool;
}

impl<C: CostFunction + ?Sized> CostFunction for std::sync::Arc<C> {
    fn num_residuals(&self) -> usize {
        (**self).num_residuals()
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        (**self).parameter_block_sizes()
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        (**self).tangent_sizes()
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        (**self).evaluate(parameters, residuals, jacobians)
    }
}

impl<C: CostFunction + ?Sized> CostFunction for Box<C> {
    fn num_residuals(&self) -> usize {
        (**self).num_residuals()
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        (**self).parameter_block_sizes()
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        (**self).tangent_sizes()
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        (**self).evaluate(parameters, residuals, jacobians)
    }
}

/// A residual written once, generically over the scalar type, with its sizes known at compile
/// time (Ceres' templated functors with `SizedCostFunction` sizes).
///
/// ```
/// use factorgraph::{CostFunctor, Scalar};
/// /// r = y − exp(m·x + c) for one observation (x, y); blocks: m (1), c (1).
/// struct ExpResidual { x: f64, y: f64 }
/// impl CostFunctor for ExpResidual {
///     const NUM_RESIDUALS: usize = 1;
///     const PARAMETER_SIZES: &'static [usize] = &[1, 1];
///     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
///         r[0] = -(p[0][0] * self.x + p[1][0]).exp() + self.y;
///         true
///     }
/// }
/// ```
pub trait CostFunctor: Send + Sync {
    /// Number of residuals.
    const NUM_RESIDUALS: usize;
    /// Ambient size of each parameter block.
    const PARAMETER_SIZES: &'static [usize];
    /// The total parameter count, the sum of [`PARAMETER_SIZES`](Self::PARAMETER_SIZES): the jet
    /// size of an [`AutoDiffCostFunction`], which for a concrete functor type can be written
    /// `AutoDiffCostFunction::<MyFunctor, { MyFunctor::NUM_PARAMETERS }>` instead of summing by
    /// hand.
    const NUM_PARAMETERS: usize = const_sum(Self::PARAMETER_SIZES);
    /// Writes the residuals; returns `false` if they cannot be evaluated here.
    ///
    /// An implementation may repeat the `where f64: F64Ops<T>` clause to write `2.0 * x` (see
    /// [`Scalar`]); it is always satisfied.
    fn evaluate<T: Scalar>(&self, parameters: &[&[T]], residuals: &mut [T]) -> bool
    where
        f64: F64Ops<T>;
}

/// Sum of a slice in a `const` context (used for compile-time size checks).
pub(crate) const fn const_sum(sizes: &[usize]) -> usize {
    let mut total = 0;
    let mut i = 0;
    while i < sizes.len() {
        total += sizes[i];
        i += 1;
    }
    total
}
