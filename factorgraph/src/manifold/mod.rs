//! Manifolds: how a parameter block is updated by a step in its tangent space.
//!
//! A parameter block of *ambient* size `n` (the numbers stored, e.g. 4 for a quaternion) may live
//! on a manifold of *tangent* size `m ≤ n` (its degrees of freedom, 3 for a rotation). The
//! solver computes steps `δ ∈ ℝᵐ` and applies them with [`Manifold::plus`]; Jacobians are
//! mapped to the tangent space with [`Manifold::plus_jacobian`].
//!
//! The six methods are those of Ceres' `Manifold`. Every implementation must satisfy
//! (checked by [`crate::testing::assert_manifold_invariants`]):
//! - `plus(x, 0) = x`,
//! - `minus(plus(x, δ), x) = δ` for small `δ`,
//! - `plus_jacobian(x) = ∂ plus(x, δ) / ∂δ` at `δ = 0`, `minus_jacobian(x) = ∂ minus(y, x) / ∂y`
//!   at `y = x`, and `minus_jacobian · plus_jacobian = I`.

use std::fmt::Debug;

mod euclidean;
mod product;
mod quaternion;
mod se2;
mod se3;
mod sphere;
mod subset;

pub use euclidean::Euclidean;
pub use product::ProductManifold;
pub use quaternion::{Perturbation, QuaternionManifold, QuaternionOrder};
pub use se2::{Se2Manifold, Se2Retraction};
pub use se3::{Se3Manifold, Se3Retraction};
pub use sphere::SphereManifold;
pub use subset::SubsetManifold;

/// A smooth manifold on which a parameter block lives.
///
/// All matrices are dense and row-major. Methods return `false` when the operation cannot be
/// carried out at the given point (the solver then rejects the step instead of failing).
pub trait Manifold: Send + Sync + Debug {
    /// Size of the stored representation (e.g. 4 for a quaternion).
    fn ambient_size(&self) -> usize;
    /// Degrees of freedom (e.g. 3 for a rotation).
    fn tangent_size(&self) -> usize;
    /// `x_plus_delta = x ⊞ δ`.
    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool;
    /// `∂(x ⊞ δ)/∂δ` at `δ = 0`: ambient × tangent, row-major.
    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool;
    /// `y_minus_x = y ⊟ x`, the tangent vector δ with `x ⊞ δ = y`.
    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool;
    /// `∂(y ⊟ x)/∂y` at `y = x`: tangent × ambient, row-major.
    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool;
}

impl<M: Manifold + ?Sized> Manifold for std::sync::Arc<M> {
    fn ambient_size(&self) -> usize {
        (**self).ambient_size()
    }
    fn tangent_size(&self) -> usize {
        (**self).tangent_size()
    }
    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        (**self).plus(x, delta, x_plus_delta)
    }
    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        (**self).plus_jacobian(x, jacobian)
    }
    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        (**self).minus(y, x, y_minus_x)
    }
    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        (**self).minus_jacobian(x, jacobian)
    }
}

impl<M: Manifold + ?Sized> Manifold for Box<M> {
    fn ambient_size(&self) -> usize {
        (**self).ambient_size()
    }
    fn tangent_size(&self) -> usize {
        (**self).tangent_size()
    }
    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        (**self).plus(x, delta, x_plus_delta)
    }
    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        (**self).plus_jacobian(x, jacobian)
    }
    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        (**self).minus(y, x, y_minus_x)
    }
    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        (**self).minus_jacobian(x, jacobian)
    }
}
