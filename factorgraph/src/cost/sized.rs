//! Analytic cost functions with compile-time sizes.

use super::{CostFunction, Jacobians};

/// An analytic cost function whose residual count and block sizes are compile-time constants
/// (Ceres' `SizedCostFunction<R, N0, N1, …>`): the sizes live in the type, not in per-instance
/// vectors, and implementations can use fixed-size arrays throughout. Wrap it in [`AnalyticCostFunction`] to
/// add it to a problem.
///
/// ```
/// use factorgraph::{AnalyticCostFunction, Jacobians, Problem, SizedCostFunction};
/// /// r = x − target for a 2-vector, Jacobian I (given in the tangent space, which is ℝ² here).
/// struct Prior2 { target: [f64; 2] }
/// impl SizedCostFunction for Prior2 {
///     const NUM_RESIDUALS: usize = 2;
///     const PARAMETER_SIZES: &'static [usize] = &[2];
///     fn evaluate(&self, p: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
///         r[0] = p[0][0] - self.target[0];
///         r[1] = p[0][1] - self.target[1];
///         if let Some(Some(j)) = jacobians.map(|j| j[0].as_deref_mut()) {
///             j.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
///         }
///         true
///     }
/// }
/// let mut problem = Problem::new();
/// let x = problem.add_parameter_block(&[0.0, 0.0]);
/// problem.add_residual_block(AnalyticCostFunction(Prior2 { target: [1.0, 2.0] }), None, &[x]).unwrap();
/// assert_eq!(problem.evaluate(&Default::default()).unwrap().cost, 2.5);
/// ```
pub trait SizedCostFunction: Send + Sync {
    /// Number of residuals.
    const NUM_RESIDUALS: usize;
    /// Ambient size of each parameter block.
    const PARAMETER_SIZES: &'static [usize];
    /// `Some(sizes)` when the Jacobians are given in the blocks' tangent spaces (see
    /// [`CostFunction::tangent_sizes`]).
    const TANGENT_SIZES: Option<&'static [usize]> = None;
    /// Residuals and, where requested, Jacobians; `false` if not evaluable here.
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool;
}

/// Adapts a [`SizedCostFunction`] to [`CostFunction`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalyticCostFunction<C>(pub C);

impl<C: SizedCostFunction> CostFunction for AnalyticCostFunction<C> {
    #[inline]
    fn num_residuals(&self) -> usize {
        C::NUM_RESIDUALS
    }
    #[inline]
    fn parameter_block_sizes(&self) -> &[usize] {
        C::PARAMETER_SIZES
    }
    #[inline]
    fn tangent_sizes(&self) -> Option<&[usize]> {
        C::TANGENT_SIZES
    }
    #[inline]
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        self.0.evaluate(parameters, residuals, jacobians)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifold::Se2Manifold;
    use crate::testing::check_cost_function_jacobians;
    use crate::Manifold;

    /// Range from an SE(2) pose `[x, y, θ]` to a fixed landmark, Jacobian in the tangent space of
    /// the decoupled retraction (which is the ambient one here).
    struct Range {
        landmark: [f64; 2],
    }

    impl SizedCostFunction for Range {
        const NUM_RESIDUALS: usize = 1;
        const PARAMETER_SIZES: &'static [usize] = &[3];
        const TANGENT_SIZES: Option<&'static [usize]> = Some(&[3]);
        fn evaluate(
            &self,
            p: &[&[f64]],
            r: &mut [f64],
            jacobians: Option<Jacobians<'_, '_>>,
        ) -> bool {
            let (dx, dy) = (p[0][0] - self.landmark[0], p[0][1] - self.landmark[1]);
            let d = (dx * dx + dy * dy).sqrt();
            if d == 0.0 {
                return false;
            }
            r[0] = d;
            if let Some(Some(j)) = jacobians.map(|j| j[0].as_deref_mut()) {
                j.copy_from_slice(&[dx / d, dy / d, 0.0]);
            }
            true
        }
    }

    #[test]
    fn sized_cost_function_reports_its_constants_and_passes_the_gradient_check() {
        let cost = AnalyticCostFunction(Range {
            landmark: [1.0, -2.0],
        });
        assert_eq!(cost.num_residuals(), 1);
        assert_eq!(cost.parameter_block_sizes(), &[3]);
        assert_eq!(cost.tangent_sizes(), Some(&[3usize][..]));
        let manifold = Se2Manifold::decoupled();
        let pose = [0.3, 0.4, 0.2];
        let report = check_cost_function_jacobians(
            &cost,
            &[Some(&manifold as &dyn Manifold)],
            &[&pose],
            1e-7,
        );
        assert!(report.ok, "{report}");
        let mut r = [0.0];
        assert!(!cost.evaluate(&[&[1.0, -2.0, 0.0]], &mut r, None));
    }
}
