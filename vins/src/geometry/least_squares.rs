//! Glue between the geometry refinements and the project's solver: solver options for the
//! tiny dense problems of the toolkit (one pose, one point, one relative pose), the error
//! mapping, the normalised-plane projection with its Jacobian and the quaternion storage of
//! [`Se3`] rotations.
//!
//! Every nonlinear refinement of the toolkit ([`refine_pose`](super::refine_pose),
//! [`refine_point`](super::refine_point),
//! [`refine_relative_pose`](super::essential::refine_relative_pose)) builds a
//! [`factorgraph::Problem`] and minimises it with [`solvers::solve`]; none carries its own
//! Gauss–Newton / LM loop.

use super::error::{GeometryError, Result};
use nalgebra::{Matrix2x3, Vector2, Vector3};
use solvers::{LinearSolverKind, Options, Summary, Termination};

/// Stopping rules of a refinement, mapped one-to-one onto [`solvers::Options`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Tolerances {
    /// `max_iterations`.
    pub max_iterations: usize,
    /// `function_tolerance`: relative cost decrease.
    pub function: f64,
    /// `parameter_tolerance`: `‖δ‖ ≤ tol (‖x‖ + tol)`.
    pub parameter: f64,
    /// `gradient_tolerance`: max norm of `Jᵀr`.
    pub gradient: f64,
    /// `initial_trust_region_radius` (`1/μ₀` for an initial Marquardt damping `μ₀`).
    pub initial_radius: f64,
}

impl Tolerances {
    /// Tight tolerances: the problems are tiny, so iterate to machine precision (a
    /// noise-free problem must end at the exact solution, not at `1e-6` relative cost).
    pub(crate) fn tight(max_iterations: usize) -> Self {
        Self {
            max_iterations,
            function: 1e-14,
            parameter: 1e-12,
            gradient: 1e-16,
            initial_radius: 1e4,
        }
    }
}

/// Solver options for a tiny problem: Levenberg–Marquardt over dense QR, one thread.
pub(crate) fn dense_options(tolerances: &Tolerances) -> Options {
    Options {
        linear_solver: LinearSolverKind::DenseQr,
        max_iterations: tolerances.max_iterations,
        function_tolerance: tolerances.function,
        parameter_tolerance: tolerances.parameter,
        gradient_tolerance: tolerances.gradient,
        initial_trust_region_radius: tolerances.initial_radius,
        max_trust_region_radius: tolerances.initial_radius.max(1e16),
        // Steps that push a point behind a camera cannot be evaluated; let the trust region
        // shrink far enough before giving up.
        max_num_consecutive_invalid_steps: 20,
        num_threads: 1,
        ..Options::default()
    }
}

/// Runs [`solvers::solve`]; a solve that cannot start becomes a [`GeometryError`].
pub(crate) fn solve(problem: &mut factorgraph::Problem, options: &Options) -> Result<Summary> {
    solvers::solve(problem, options).map_err(|e| match e {
        solvers::SolveError::InvalidOption(_) => {
            GeometryError::InvalidInput("refinement options out of range")
        }
        solvers::SolveError::InitialEvaluationFailed(_) => {
            GeometryError::Numerical("residual not evaluable at the initial estimate")
        }
        solvers::SolveError::Problem(_) => {
            GeometryError::InvalidInput("non-finite initial estimate")
        }
        solvers::SolveError::ThreadPool(_) => GeometryError::Numerical("solver thread pool"),
    })
}

/// `true` when the solver stopped on a tolerance.
pub(crate) fn converged(summary: &Summary) -> bool {
    summary.termination == Termination::Convergence
}

/// `π(p) = (p_x/p_z, p_y/p_z)` and `∂π/∂p = [[1/z, 0, −x/z²], [0, 1/z, −y/z²]]`; `None` for
/// `p_z ≤ 0` or a non-finite result.
pub(crate) fn project_with_jacobian(p: &Vector3<f64>) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
    if p.z.is_nan() || p.z <= 0.0 {
        return None;
    }
    let iz = 1.0 / p.z;
    let uv = Vector2::new(p.x * iz, p.y * iz);
    let d = Matrix2x3::new(iz, 0.0, -uv.x * iz, 0.0, iz, -uv.y * iz);
    (uv.x.is_finite() && uv.y.is_finite()).then_some((uv, d))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_options() {
        let (uv, d) = project_with_jacobian(&Vector3::new(1.0, -2.0, 4.0)).unwrap();
        assert_eq!(uv, Vector2::new(0.25, -0.5));
        assert_eq!(d, Matrix2x3::new(0.25, 0.0, -0.0625, 0.0, 0.25, 0.125));
        assert!(project_with_jacobian(&Vector3::new(1.0, 0.0, 0.0)).is_none());
        assert!(dense_options(&Tolerances::tight(5)).validate().is_ok());
    }
}
