//! Options of [`marginalize`](super::marginalize).

use serde::{Deserialize, Serialize};

use super::MarginalizationError;

/// How a [`MarginalPrior`](super::MarginalPrior) computes its Jacobians at `x ≠ x₀`.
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

/// Options of [`marginalize`](super::marginalize).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MarginalizationOptions {
    /// Eigenvalues `λ ≤ relative_eigenvalue_tolerance · λ_max` are dropped, both when
    /// pseudo-inverting `H_mm` and when factoring the Schur complement. Default `1e-10`.
    /// For `H_mm`, which is pseudo-inverted block by block where its blocks do not couple,
    /// `λ_max` is its largest diagonal entry (a lower bound of its largest eigenvalue within a
    /// factor of its dimension).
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
