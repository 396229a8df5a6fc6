//! Checkers shared by every manifold and factor test in the project.
//!
//! - [`assert_manifold_invariants`]: `x ⊞ 0 = x`, `(x ⊞ δ) ⊟ x = δ`, plus/minus Jacobians against
//!   numeric differentiation (Ceres' manifold test matchers).
//! - [`check_cost_function_jacobians`] / [`GradientChecker`]: a cost function's Jacobians, mapped to
//!   the tangent spaces, against numeric differentiation (Ceres' `GradientChecker`).
//! - [`shared_data`] / [`bundled_data`]: paths to test data, and how data-driven tests skip.
//! - [`gaussian`], [`gaussian_vector3`], [`gaussian_array`]: seeded Gaussian noise for synthetic
//!   test scenes (one helper, drawn through `rand_distr::Normal`).

mod data;
mod gaussian;
mod gradient_check;
mod manifold_check;

pub use data::{
    bundled_data, shared_data, shared_data_available, shared_data_root, workspace_root,
};
pub use gaussian::{gaussian, gaussian_array, gaussian_vector3};
pub use gradient_check::{check_cost_function_jacobians, GradientCheckReport, GradientChecker};
pub use manifold_check::{
    assert_manifold_invariants, check_manifold_invariants, ManifoldCheckOptions,
};
