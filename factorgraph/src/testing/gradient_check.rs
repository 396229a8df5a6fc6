//! Checks a cost function's Jacobians against numeric differentiation in the tangent spaces of
//! its parameter blocks (Ceres' `GradientChecker`).

use std::fmt;

use crate::program::linearize::{
    linearize_residual_block, scratch_len, BlockColumn, LinearizationFailure,
};
use crate::{CostFunction, Manifold};

/// Default relative step of the numeric reference.
const DEFAULT_RELATIVE_STEP_SIZE: f64 = 1e-6;
/// Default tolerance on the per-entry error.
const DEFAULT_RELATIVE_PRECISION: f64 = 1e-6;

/// Compares a [`CostFunction`]'s Jacobians, mapped to the tangent spaces of the blocks'
/// manifolds, with central differences taken in those tangent spaces.
///
/// For block `k` with manifold `M` (or ℝⁿ when `None`):
/// - **analytic**: if [`CostFunction::tangent_sizes`] is `Some`, the Jacobian the cost function
///   returns (`m × tangent_size`); otherwise its ambient Jacobian times
///   [`Manifold::plus_jacobian`] (`m × n · n × t`);
/// - **numeric**: column `j` is `(r(x ⊞ h e_j) − r(x ⊞ −h e_j)) / 2h` (for a Euclidean block
///   `x ± h e_j`, divided by the representable step). The step is
///   `h = relative_step_size · max(1, s_j)`; for a Euclidean block `s_j = |x_j|` (Ceres' rule),
///   on a manifold `s_j = max_i |x_i| / max_i |P_ij|` over the ambient coordinates `i` that
///   tangent direction `j` moves (`P` = plus-Jacobian), which keeps the ambient change well
///   above the rounding of large coordinates;
/// - **error** of an entry: `|J − N| / max(|J|, |N|, 1)`: relative for entries of magnitude
///   above one, absolute below (so that entries which are zero up to rounding are not flagged).
///   Non-finite entries (including Jacobian entries the cost function did not write) have
///   infinite error.
///
/// The check passes when the cost function evaluates and every block's worst error is at most
/// [`relative_precision`](Self::relative_precision).
///
/// ```
/// use factorgraph::testing::GradientChecker;
/// use factorgraph::{AutoDiffCostFunction, CostFunctor, Scalar};
/// struct Circle;
/// impl CostFunctor for Circle {
///     const NUM_RESIDUALS: usize = 1;
///     const PARAMETER_SIZES: &'static [usize] = &[2];
///     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
///         r[0] = (p[0][0] * p[0][0] + p[0][1] * p[0][1]).sqrt() - 1.0;
///         true
///     }
/// }
/// let cost = AutoDiffCostFunction::<_, 2>::new(Circle);
/// let report = GradientChecker::new(&cost, &[None]).check(&[&[0.3, -2.0]]);
/// assert!(report.ok, "{report}");
/// ```
pub struct GradientChecker<'a> {
    cost: &'a dyn CostFunction,
    manifolds: Vec<Option<&'a dyn Manifold>>,
    /// Relative step of the numeric reference (default `1e-6`).
    pub relative_step_size: f64,
    /// Largest accepted per-entry error (default `1e-6`).
    pub relative_precision: f64,
}

/// The outcome of a [`GradientChecker::check`].
///
/// The per-block vectors have one entry per parameter block when the comparison was carried
/// out, and are empty when it was not (invalid setup or failed evaluation, see `message`).
#[derive(Clone, Debug, PartialEq)]
pub struct GradientCheckReport {
    /// No evaluation failed and every block's worst error is within the tolerance.
    pub ok: bool,
    /// Per block, the largest entry error `|J − N| / max(|J|, |N|, 1)`.
    pub worst_relative_error: Vec<f64>,
    /// Per block, the `(row, column)` of that entry (`(0, 0)` for an empty block).
    pub worst_entry: Vec<(usize, usize)>,
    /// Per block, the analytic Jacobian in the tangent space, row-major `m × tangent_size`.
    pub analytic: Vec<Vec<f64>>,
    /// Per block, the numeric Jacobian in the tangent space, row-major `m × tangent_size`.
    pub numeric: Vec<Vec<f64>>,
    /// The cost function or a manifold operation returned `false`.
    pub evaluation_failed: bool,
    /// A human-readable summary (the reason when the check did not pass).
    pub message: String,
}

impl GradientCheckReport {
    fn not_run(message: String, evaluation_failed: bool) -> Self {
        Self {
            ok: false,
            worst_relative_error: Vec::new(),
            worst_entry: Vec::new(),
            analytic: Vec::new(),
            numeric: Vec::new(),
            evaluation_failed,
            message,
        }
    }
}

impl fmt::Display for GradientCheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "gradient check {}",
            if self.ok { "passed" } else { "FAILED" }
        )?;
        for (k, (error, (row, col))) in self
            .worst_relative_error
            .iter()
            .zip(&self.worst_entry)
            .enumerate()
        {
            writeln!(f, "  block {k}: worst error {error:.3e} at ({row}, {col})")?;
        }
        write!(f, "{}", self.message)
    }
}

impl<'a> GradientChecker<'a> {
    /// A checker for `cost`, with one manifold per parameter block (`None` = Euclidean).
    ///
    /// A wrong number of manifolds is reported by [`check`](Self::check), not here.
    pub fn new(cost: &'a dyn CostFunction, manifolds: &[Option<&'a dyn Manifold>]) -> Self {
        Self {
            cost,
            manifolds: manifolds.to_vec(),
            relative_step_size: DEFAULT_RELATIVE_STEP_SIZE,
            relative_precision: DEFAULT_RELATIVE_PRECISION,
        }
    }

    /// Sets [`relative_precision`](Self::relative_precision).
    pub fn with_relative_precision(mut self, relative_precision: f64) -> Self {
        self.relative_precision = relative_precision;
        self
    }

    /// Sets [`relative_step_size`](Self::relative_step_size).
    pub fn with_relative_step_size(mut self, relative_step_size: f64) -> Self {
        self.relative_step_size = relative_step_size;
        self
    }

    /// Runs the comparison at `parameters` (one slice per block, ambient coordinates).
    pub fn check(&self, parameters: &[&[f64]]) -> GradientCheckReport {
        let sizes = self.cost.parameter_block_sizes();
        let nb = sizes.len();
        let m = self.cost.num_residuals();

        // ---- setup validation -------------------------------------------------------------
        if self.manifolds.len() != nb {
            return GradientCheckReport::not_run(
                format!(
                    "{} manifolds given for {nb} parameter blocks",
                    self.manifolds.len()
                ),
                false,
            );
        }
        if parameters.len() != nb {
            return GradientCheckReport::not_run(
                format!(
                    "{} parameter blocks given, the cost function has {nb}",
                    parameters.len()
                ),
                false,
            );
        }
        let mut tangent = Vec::with_capacity(nb);
        for k in 0..nb {
            if parameters[k].len() != sizes[k] {
                return GradientCheckReport::not_run(
                    format!(
                        "block {k}: {} values given, the cost function expects {}",
                        parameters[k].len(),
                        sizes[k]
                    ),
                    false,
                );
            }
            match self.manifolds[k] {
                Some(manifold) if manifold.ambient_size() != sizes[k] => {
                    return GradientCheckReport::not_run(
                        format!(
                            "block {k}: manifold ambient size {} differs from block size {}",
                            manifold.ambient_size(),
                            sizes[k]
                        ),
                        false,
                    );
                }
                Some(manifold) => tangent.push(manifold.tangent_size()),
                None => tangent.push(sizes[k]),
            }
        }
        let given_tangent = self.cost.tangent_sizes();
        if let Some(ts) = given_tangent {
            if ts != tangent.as_slice() {
                return GradientCheckReport::not_run(
                    format!(
                        "cost function tangent sizes {ts:?} differ from the manifolds' {tangent:?}"
                    ),
                    false,
                );
            }
        }

        // ---- analytic Jacobians -----------------------------------------------------------
        // Plus-Jacobians (ambient × tangent) of the manifold blocks.
        let mut plus_jacobians: Vec<Option<Vec<f64>>> = Vec::with_capacity(nb);
        for k in 0..nb {
            match self.manifolds[k] {
                Some(manifold) => {
                    let mut p = vec![0.0; sizes[k] * tangent[k]];
                    if !manifold.plus_jacobian(parameters[k], &mut p) {
                        return GradientCheckReport::not_run(
                            format!("block {k}: plus_jacobian returned false"),
                            true,
                        );
                    }
                    plus_jacobians.push(Some(p));
                }
                None => plus_jacobians.push(None),
            }
        }
        // The solver's own linearisation (without a loss): tangent cells side by side.
        let column = |k: usize| {
            Some(BlockColumn {
                tangent_size: tangent[k],
                plus_jacobian: plus_jacobians[k].as_deref(),
            })
        };
        let mut residuals = vec![0.0; m];
        // NaN sentinels: entries the cost function leaves unwritten are flagged.
        let mut cells = vec![f64::NAN; m * tangent.iter().sum::<usize>()];
        let mut scratch = vec![f64::NAN; scratch_len(self.cost, column)];
        match linearize_residual_block(
            self.cost,
            None,
            parameters,
            column,
            &mut residuals,
            Some(&mut cells),
            &mut scratch,
        ) {
            // Non-finite Jacobian entries are reported per entry below.
            Ok(_) | Err(LinearizationFailure::NonFiniteJacobian) => {}
            Err(LinearizationFailure::CostFunction) => {
                return GradientCheckReport::not_run(
                    "the cost function returned false at the given parameters".to_string(),
                    true,
                );
            }
            Err(_) => {
                return GradientCheckReport::not_run(
                    "the cost function returned non-finite residuals at the given parameters"
                        .to_string(),
                    true,
                );
            }
        }
        let mut analytic: Vec<Vec<f64>> = Vec::with_capacity(nb);
        let mut start = 0;
        for &t in &tangent {
            analytic.push(cells[start..start + m * t].to_vec());
            start += m * t;
        }

        // ---- numeric Jacobians in the tangent spaces ---------------------------------------
        let mut numeric: Vec<Vec<f64>> = Vec::with_capacity(nb);
        let mut r_plus = vec![0.0; m];
        let mut r_minus = vec![0.0; m];
        for k in 0..nb {
            let (n, t) = (sizes[k], tangent[k]);
            let x = parameters[k];
            let mut block = vec![0.0; m * t];
            let mut x_plus = vec![0.0; n];
            let mut x_minus = vec![0.0; n];
            let mut delta = vec![0.0; t];
            for j in 0..t {
                let denominator = match (self.manifolds[k], &plus_jacobians[k]) {
                    (Some(manifold), Some(p)) => {
                        let h = self.relative_step_size * manifold_step_scale(x, p, t, j);
                        delta[j] = h;
                        let plus_ok = manifold.plus(x, &delta, &mut x_plus);
                        delta[j] = -h;
                        let minus_ok = manifold.plus(x, &delta, &mut x_minus);
                        delta[j] = 0.0;
                        if !(plus_ok && minus_ok) {
                            return GradientCheckReport::not_run(
                                format!("block {k}: plus returned false for tangent step {j}"),
                                true,
                            );
                        }
                        2.0 * h
                    }
                    _ => {
                        let h = self.relative_step_size * x[j].abs().max(1.0);
                        x_plus.copy_from_slice(x);
                        x_minus.copy_from_slice(x);
                        x_plus[j] = x[j] + h;
                        x_minus[j] = x[j] - h;
                        x_plus[j] - x_minus[j]
                    }
                };
                if !self.residuals_with(parameters, k, &x_plus, &mut r_plus)
                    || !self.residuals_with(parameters, k, &x_minus, &mut r_minus)
                {
                    return GradientCheckReport::not_run(
                        format!(
                            "the cost function returned false at a perturbed point \
                             (block {k}, tangent coordinate {j})"
                        ),
                        true,
                    );
                }
                for i in 0..m {
                    block[i * t + j] = (r_plus[i] - r_minus[i]) / denominator;
                }
            }
            numeric.push(block);
        }

        // ---- comparison --------------------------------------------------------------------
        let mut worst_relative_error = Vec::with_capacity(nb);
        let mut worst_entry = Vec::with_capacity(nb);
        let mut failures = Vec::new();
        for k in 0..nb {
            let t = tangent[k];
            let mut worst = 0.0;
            let mut at = (0, 0);
            for (idx, (&a, &n)) in analytic[k].iter().zip(&numeric[k]).enumerate() {
                let error = entry_error(a, n);
                if error > worst {
                    worst = error;
                    at = (idx / t, idx % t);
                }
            }
            if worst > self.relative_precision {
                let idx = at.0 * t + at.1;
                failures.push(format!(
                    "block {k}: error {worst:.3e} at ({}, {}): analytic {:.12e}, numeric {:.12e}",
                    at.0, at.1, analytic[k][idx], numeric[k][idx]
                ));
            }
            worst_relative_error.push(worst);
            worst_entry.push(at);
        }

        let ok = failures.is_empty();
        let message = if ok {
            format!(
                "all {nb} blocks within tolerance {:.1e}",
                self.relative_precision
            )
        } else {
            format!(
                "tolerance {:.1e} exceeded:\n  {}",
                self.relative_precision,
                failures.join("\n  ")
            )
        };
        GradientCheckReport {
            ok,
            worst_relative_error,
            worst_entry,
            analytic,
            numeric,
            evaluation_failed: false,
            message,
        }
    }

    /// Residuals with block `k` replaced by `x`, no Jacobians.
    fn residuals_with(&self, parameters: &[&[f64]], k: usize, x: &[f64], out: &mut [f64]) -> bool {
        let mut blocks = parameters.to_vec();
        blocks[k] = x;
        self.cost.evaluate(&blocks, out, None)
    }
}

/// Checks `cost`'s Jacobians at `parameters` with [`GradientChecker`], accepting per-entry errors
/// up to `tolerance` (default step size).
///
/// ```
/// use factorgraph::manifold::Euclidean;
/// use factorgraph::testing::check_cost_function_jacobians;
/// use factorgraph::{Manifold, NumericDiffCostFunction, NumericDiffMethod};
/// let cost = NumericDiffCostFunction::from_fn(1, vec![2], NumericDiffMethod::Central, |p, r| {
///     r[0] = p[0][0].exp() * p[0][1];
///     true
/// });
/// let plane = Euclidean::new(2);
/// let report = check_cost_function_jacobians(&cost, &[Some(&plane as &dyn Manifold)], &[&[0.1, 2.0]], 1e-6);
/// assert!(report.ok, "{report}");
/// ```
pub fn check_cost_function_jacobians(
    cost: &dyn CostFunction,
    manifolds: &[Option<&dyn Manifold>],
    parameters: &[&[f64]],
    tolerance: f64,
) -> GradientCheckReport {
    GradientChecker::new(cost, manifolds)
        .with_relative_precision(tolerance)
        .check(parameters)
}

/// `|a − n| / max(|a|, |n|, 1)`, infinite when either is not finite.
fn entry_error(a: f64, n: f64) -> f64 {
    if !(a.is_finite() && n.is_finite()) {
        return f64::INFINITY;
    }
    (a - n).abs() / a.abs().max(n.abs()).max(1.0)
}

/// `max(1, max_i |x_i| / max_i |P_ij|)` over the rows `i` with `P_ij ≠ 0` (1 for a zero column).
fn manifold_step_scale(x: &[f64], p: &[f64], t: usize, j: usize) -> f64 {
    let mut column_max: f64 = 0.0;
    let mut x_max: f64 = 0.0;
    for (i, &xi) in x.iter().enumerate() {
        let pij = p[i * t + j].abs();
        if pij > 0.0 {
            column_max = column_max.max(pij);
            x_max = x_max.max(xi.abs());
        }
    }
    if column_max > 0.0 && column_max.is_finite() {
        (x_max / column_max).max(1.0)
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifold::Euclidean;
    use crate::{AutoDiffCostFunction, CostFunctor, Jacobians, Scalar};

    /// r = [a0·a1 + b0², sin(a0)·b0] over blocks a (2), b (1), with analytic Jacobians;
    /// `wrong_b` corrupts ∂r1/∂b.
    struct Analytic {
        wrong_b: bool,
        skip_entry: bool,
    }
    impl CostFunction for Analytic {
        fn num_residuals(&self) -> usize {
            2
        }
        fn parameter_block_sizes(&self) -> &[usize] {
            &[2, 1]
        }
        fn evaluate(
            &self,
            p: &[&[f64]],
            r: &mut [f64],
            jacobians: Option<Jacobians<'_, '_>>,
        ) -> bool {
            let (a0, a1, b0) = (p[0][0], p[0][1], p[1][0]);
            r[0] = a0 * a1 + b0 * b0;
            r[1] = a0.sin() * b0;
            if let Some(jacobians) = jacobians {
                if let Some(ja) = jacobians[0].as_deref_mut() {
                    ja[0] = a1;
                    ja[1] = a0;
                    ja[2] = a0.cos() * b0;
                    if !self.skip_entry {
                        ja[3] = 0.0;
                    }
                }
                if let Some(jb) = jacobians[1].as_deref_mut() {
                    jb[0] = 2.0 * b0;
                    jb[1] = if self.wrong_b {
                        2.0 * a0.sin()
                    } else {
                        a0.sin()
                    };
                }
            }
            true
        }
    }

    const GOOD: Analytic = Analytic {
        wrong_b: false,
        skip_entry: false,
    };

    #[test]
    fn gradient_check_correct_jacobians_pass() {
        let a = [0.7, -1.3];
        let b = [2.5];
        let report = GradientChecker::new(&GOOD, &[None, None]).check(&[&a, &b]);
        assert!(report.ok, "{report}");
        assert!(!report.evaluation_failed);
        assert_eq!(report.worst_relative_error.len(), 2);
        assert!(report.worst_relative_error.iter().all(|&e| e < 1e-8));
        assert_eq!(report.analytic[0], vec![-1.3, 0.7, 0.7f64.cos() * 2.5, 0.0]);
        assert_eq!(report.analytic[1], vec![5.0, 0.7f64.sin()]);
        for (x, y) in report.analytic[0].iter().zip(&report.numeric[0]) {
            assert!((x - y).abs() < 1e-8);
        }
        assert!(report.to_string().contains("passed"));

        // Explicit Euclidean manifolds give the same verdict.
        let plane = Euclidean::new(2);
        let line = Euclidean::new(1);
        let report2 = check_cost_function_jacobians(
            &GOOD,
            &[Some(&plane as &dyn Manifold), Some(&line as &dyn Manifold)],
            &[&a, &b],
            1e-6,
        );
        assert!(report2.ok, "{report2}");
        assert_eq!(report2.analytic, report.analytic);
    }

    #[test]
    fn gradient_check_flags_wrong_block_only() {
        let cost = Analytic {
            wrong_b: true,
            skip_entry: false,
        };
        let a = [0.7, -1.3];
        let b = [2.5];
        let report = GradientChecker::new(&cost, &[None, None]).check(&[&a, &b]);
        assert!(!report.ok);
        assert!(!report.evaluation_failed);
        assert!(report.worst_relative_error[0] < 1e-8, "{report}");
        // analytic 2·sin(0.7) ≈ 1.29 vs numeric sin(0.7): error |J − N| / |J| = 0.5
        assert!(
            (report.worst_relative_error[1] - 0.5).abs() < 1e-6,
            "{report}"
        );
        assert_eq!(report.worst_entry[1], (1, 0));
        let text = report.to_string();
        assert!(
            text.contains("FAILED") && text.contains("block 1"),
            "{text}"
        );
    }

    #[test]
    fn gradient_check_flags_unwritten_entries() {
        let cost = Analytic {
            wrong_b: false,
            skip_entry: true,
        };
        let report = GradientChecker::new(&cost, &[None, None]).check(&[&[0.7, -1.3], &[2.5]]);
        assert!(!report.ok);
        assert!(report.worst_relative_error[0].is_infinite());
        assert_eq!(report.worst_entry[0], (1, 1));
        assert!(report.worst_relative_error[1] < 1e-8);
    }

    #[test]
    fn gradient_check_setup_errors_are_reported() {
        let a = [0.7, -1.3];
        let b = [2.5];
        let report = GradientChecker::new(&GOOD, &[None]).check(&[&a, &b]);
        assert!(!report.ok && !report.evaluation_failed);
        assert!(report.message.contains("manifolds"), "{}", report.message);
        assert!(report.worst_relative_error.is_empty());

        let report = GradientChecker::new(&GOOD, &[None, None]).check(&[&a]);
        assert!(!report.ok && !report.evaluation_failed);

        let report = GradientChecker::new(&GOOD, &[None, None]).check(&[&a, &[1.0, 2.0]]);
        assert!(!report.ok && !report.evaluation_failed);

        let wrong = Euclidean::new(3);
        let report =
            GradientChecker::new(&GOOD, &[Some(&wrong as &dyn Manifold), None]).check(&[&a, &b]);
        assert!(!report.ok && !report.evaluation_failed);
        assert!(report.message.contains("ambient"), "{}", report.message);
    }

    /// Fails whenever x0 > 1.
    struct Partial;
    impl CostFunction for Partial {
        fn num_residuals(&self) -> usize {
            1
        }
        fn parameter_block_sizes(&self) -> &[usize] {
            &[1]
        }
        fn evaluate(
            &self,
            p: &[&[f64]],
            r: &mut [f64],
            jacobians: Option<Jacobians<'_, '_>>,
        ) -> bool {
            r[0] = p[0][0];
            if let Some(j) = jacobians.and_then(|j| j[0].as_deref_mut()) {
                j[0] = 1.0;
            }
            p[0][0] <= 1.0
        }
    }

    #[test]
    fn gradient_check_reports_evaluation_failures() {
        let report = GradientChecker::new(&Partial, &[None]).check(&[&[2.0]]);
        assert!(!report.ok && report.evaluation_failed);
        // Base point fine, +h perturbation fails.
        let report = GradientChecker::new(&Partial, &[None]).check(&[&[1.0]]);
        assert!(!report.ok && report.evaluation_failed, "{report}");
        assert!(report.message.contains("perturbed"));
        let report = GradientChecker::new(&Partial, &[None]).check(&[&[0.0]]);
        assert!(report.ok, "{report}");
    }

    /// The unit circle in ℝ²: `x ⊞ δ = R(δ) x` (tangent size 1).
    #[derive(Debug)]
    struct Circle;
    impl Manifold for Circle {
        fn ambient_size(&self) -> usize {
            2
        }
        fn tangent_size(&self) -> usize {
            1
        }
        fn plus(&self, x: &[f64], delta: &[f64], out: &mut [f64]) -> bool {
            let (s, c) = delta[0].sin_cos();
            out[0] = c * x[0] - s * x[1];
            out[1] = s * x[0] + c * x[1];
            true
        }
        fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
            jacobian[0] = -x[1];
            jacobian[1] = x[0];
            true
        }
        fn minus(&self, y: &[f64], x: &[f64], out: &mut [f64]) -> bool {
            out[0] = (x[0] * y[1] - x[1] * y[0]).atan2(x[0] * y[0] + x[1] * y[1]);
            true
        }
        fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
            jacobian[0] = -x[1];
            jacobian[1] = x[0];
            true
        }
    }

    /// r = [x0 + 2·x1, x0·x1] on the circle, with Jacobians given in the tangent space:
    /// ∂r/∂δ = J_ambient · (−x1, x0)ᵀ = [2x0 − x1, x0² − x1²].
    struct TangentCost {
        wrong: bool,
    }
    impl CostFunction for TangentCost {
        fn num_residuals(&self) -> usize {
            2
        }
        fn parameter_block_sizes(&self) -> &[usize] {
            &[2]
        }
        fn tangent_sizes(&self) -> Option<&[usize]> {
            Some(&[1])
        }
        fn evaluate(
            &self,
            p: &[&[f64]],
            r: &mut [f64],
            jacobians: Option<Jacobians<'_, '_>>,
        ) -> bool {
            let (x0, x1) = (p[0][0], p[0][1]);
            r[0] = x0 + 2.0 * x1;
            r[1] = x0 * x1;
            if let Some(j) = jacobians.and_then(|j| j[0].as_deref_mut()) {
                j[0] = 2.0 * x0 - x1;
                j[1] = x0 * x0 - x1 * x1 + if self.wrong { 0.1 } else { 0.0 };
            }
            true
        }
    }

    /// The same residual as an autodiff functor (ambient Jacobians).
    struct AmbientCost;
    impl CostFunctor for AmbientCost {
        const NUM_RESIDUALS: usize = 2;
        const PARAMETER_SIZES: &'static [usize] = &[2];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            r[0] = p[0][0] + p[0][1] * 2.0;
            r[1] = p[0][0] * p[0][1];
            true
        }
    }

    #[test]
    fn gradient_check_tangent_space_jacobians() {
        let angle: f64 = 0.8;
        let x = [angle.cos(), angle.sin()];
        let circle = Circle;
        let manifolds = [Some(&circle as &dyn Manifold)];
        let expected = [2.0 * x[0] - x[1], x[0] * x[0] - x[1] * x[1]];

        let report = GradientChecker::new(&TangentCost { wrong: false }, &manifolds).check(&[&x]);
        assert!(report.ok, "{report}");
        assert_eq!(report.analytic[0], expected.to_vec());
        assert_eq!(report.numeric[0].len(), 2);
        for (n, e) in report.numeric[0].iter().zip(&expected) {
            assert!((n - e).abs() < 1e-9, "{n} vs {e}");
        }

        let report = GradientChecker::new(&TangentCost { wrong: true }, &manifolds).check(&[&x]);
        assert!(!report.ok);
        assert!(
            (report.worst_relative_error[0] - 0.1).abs() < 1e-6,
            "{report}"
        );
        assert_eq!(report.worst_entry[0], (1, 0));

        // Tangent-size Jacobians need the manifold: without it the sizes disagree.
        let report = GradientChecker::new(&TangentCost { wrong: false }, &[None]).check(&[&x]);
        assert!(!report.ok && report.message.contains("tangent sizes"));

        // Ambient Jacobians are mapped through the plus-Jacobian.
        let ambient = AutoDiffCostFunction::<_, 2>::new(AmbientCost);
        let report = GradientChecker::new(&ambient, &manifolds).check(&[&x]);
        assert!(report.ok, "{report}");
        for (a, e) in report.analytic[0].iter().zip(&expected) {
            assert!((a - e).abs() < 1e-15);
        }
    }

    #[test]
    fn gradient_check_large_coordinates_and_tolerance() {
        // r = x0² − 3·x0·x1 at x0 = 1e6: the step scales with |x|.
        let cost = AutoDiffCostFunction::<_, 2>::new(Quadratic);
        let report = GradientChecker::new(&cost, &[None]).check(&[&[1e6, -250.0]]);
        assert!(report.ok, "{report}");
        let checker = GradientChecker::new(&cost, &[None])
            .with_relative_step_size(1e-4)
            .with_relative_precision(1e-9);
        assert_eq!(checker.relative_step_size, 1e-4);
        assert_eq!(checker.relative_precision, 1e-9);
        let report = checker.check(&[&[0.5, 0.25]]);
        assert!(report.ok, "{report}"); // quadratic: central differences are exact up to rounding
    }

    struct Quadratic;
    impl CostFunctor for Quadratic {
        const NUM_RESIDUALS: usize = 1;
        const PARAMETER_SIZES: &'static [usize] = &[2];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            r[0] = p[0][0] * p[0][0] - p[0][0] * p[0][1] * 3.0;
            true
        }
    }

    #[test]
    fn gradient_check_manifold_step_scale() {
        // Identity plus-Jacobian: Ceres' |x_j| rule.
        let p = [1.0, 0.0, 0.0, 1.0];
        assert_eq!(manifold_step_scale(&[1e6, 0.5], &p, 2, 0), 1e6);
        assert_eq!(manifold_step_scale(&[1e6, 0.5], &p, 2, 1), 1.0);
        // Column scaled with the coordinates: scale 1.
        let q = [1e3, 0.0, 0.0, 0.0];
        assert_eq!(manifold_step_scale(&[1e3, 5.0], &q, 2, 0), 1.0);
        // Zero column.
        assert_eq!(manifold_step_scale(&[1e3, 5.0], &q, 2, 1), 1.0);
    }
}
