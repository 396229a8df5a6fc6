//! Checkers shared by every manifold and factor test in the project.
//!
//! - [`assert_manifold_invariants`]: `x ⊞ 0 = x`, `(x ⊞ δ) ⊟ x = δ`, plus/minus Jacobians against
//!   numeric differentiation (Ceres' manifold test matchers).
//! - [`check_cost_function_jacobians`] / [`GradientChecker`]: a cost function's Jacobians, mapped to
//!   the tangent spaces, against numeric differentiation (Ceres' `GradientChecker`).
//! - [`shared_data`] / [`bundled_data`]: paths to test data, and how data-driven tests skip.

mod data;
mod gradient_check;
mod manifold_check;

pub use data::{
    bundled_data, shared_data, shared_data_available, shared_data_root, workspace_root,
};
pub use gradient_check::{check_cost_function_jacobians, GradientCheckReport, GradientChecker};
pub use manifold_check::{
    assert_manifold_invariants, check_manifold_invariants, ManifoldCheckOptions,
};
