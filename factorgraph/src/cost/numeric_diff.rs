//! Finite-difference Jacobians (Ceres' `NumericDiffCostFunction` and
//! `DynamicNumericDiffCostFunction`).

use std::fmt;

use super::{CostFunction, CostFunctor, Jacobians};

/// Per-block parameter slices live in a stack array of this length when the block count fits.
const MAX_STACK_BLOCKS: usize = 16;

/// The default relative step size (Ceres' `NumericDiffOptions::relative_step_size`).
const DEFAULT_RELATIVE_STEP_SIZE: f64 = 1e-6;

/// Finite-difference scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum NumericDiffMethod {
    /// `(r(x + h) − r(x − h)) / 2h`: error `O(h²)`, two evaluations per coordinate.
    #[default]
    Central,
    /// `(r(x + h) − r(x)) / h`: error `O(h)`, one evaluation per coordinate.
    Forward,
}

/// A boxed residual closure, the source type of [`NumericDiffCostFunction::from_fn`]:
/// `f(parameters, residuals) -> success`.
pub type DynResidualFn = Box<dyn Fn(&[&[f64]], &mut [f64]) -> bool + Send + Sync>;

/// A [`CostFunction`] whose Jacobians are computed by finite differences of a residual
/// evaluated in `f64`.
///
/// Two sources are supported:
/// - `NumericDiffCostFunction<F>` for a [`CostFunctor`] `F` (sizes known at compile time), built
///   with [`NumericDiffCostFunction::new`];
/// - `NumericDiffCostFunction<DynResidualFn>` for a closure with sizes given at run time, built
///   with [`NumericDiffCostFunction::from_fn`] (use this for residuals that cannot be written
///   generically, e.g. calls into external code).
///
/// Coordinate `j` of a block is perturbed by `h = max(relative_step_size · |x_j|,
/// relative_step_size)` (default `relative_step_size = 1e-6`, see
/// [`with_relative_step_size`](Self::with_relative_step_size)); the step actually used is the
/// representable difference `(x_j + h) − x_j`. Jacobians are with respect to the ambient
/// coordinates. If the residual cannot be evaluated at a perturbed point, `evaluate` returns
/// `false`. Central differences are accurate to about `1e-8` relative, forward differences to
/// about `1e-5` (for well-scaled residuals).
///
/// ```
/// use factorgraph::{CostFunction, NumericDiffCostFunction, NumericDiffMethod};
/// // r = [x0·x1, sin(x0)] over one 2-vector block.
/// let cost = NumericDiffCostFunction::from_fn(2, vec![2], NumericDiffMethod::Central, |p, r| {
///     r[0] = p[0][0] * p[0][1];
///     r[1] = p[0][0].sin();
///     true
/// });
/// let x = [0.5, 2.0];
/// let mut r = [0.0; 2];
/// let mut j = [0.0; 4];
/// assert!(cost.evaluate(&[&x], &mut r, Some(&mut [Some(&mut j[..])])));
/// let expected = [2.0, 0.5, 0.5f64.cos(), 0.0];
/// for (a, b) in j.iter().zip(&expected) {
///     assert!((a - b).abs() < 1e-8);
/// }
/// ```
pub struct NumericDiffCostFunction<F> {
    source: F,
    num_residuals: usize,
    parameter_sizes: Vec<usize>,
    method: NumericDiffMethod,
    relative_step_size: f64,
}

impl<F: CostFunctor> NumericDiffCostFunction<F> {
    /// Differentiates `functor` (evaluated with `T = f64`) by `method`.
    pub fn new(functor: F, method: NumericDiffMethod) -> Self {
        Self {
            source: functor,
            num_residuals: F::NUM_RESIDUALS,
            parameter_sizes: F::PARAMETER_SIZES.to_vec(),
            method,
            relative_step_size: DEFAULT_RELATIVE_STEP_SIZE,
        }
    }

    /// The wrapped functor.
    pub fn functor(&self) -> &F {
        &self.source
    }
}

impl NumericDiffCostFunction<DynResidualFn> {
    /// Differentiates a closure `f(parameters, residuals) -> success` with `num_residuals`
    /// residuals over blocks of ambient sizes `parameter_sizes`.
    pub fn from_fn<G>(
        num_residuals: usize,
        parameter_sizes: Vec<usize>,
        method: NumericDiffMethod,
        f: G,
    ) -> Self
    where
        G: Fn(&[&[f64]], &mut [f64]) -> bool + Send + Sync + 'static,
    {
        Self {
            source: Box::new(f),
            num_residuals,
            parameter_sizes,
            method,
            relative_step_size: DEFAULT_RELATIVE_STEP_SIZE,
        }
    }
}

impl<F> NumericDiffCostFunction<F> {
    /// Sets the relative step size (default `1e-6`); the step for a coordinate `x` is
    /// `max(s·|x|, s)`.
    pub fn with_relative_step_size(mut self, relative_step_size: f64) -> Self {
        self.relative_step_size = relative_step_size;
        self
    }

    /// The relative step size.
    pub fn relative_step_size(&self) -> f64 {
        self.relative_step_size
    }

    /// The finite-difference scheme.
    pub fn method(&self) -> NumericDiffMethod {
        self.method
    }

    /// Residuals and, where requested, finite-difference Jacobians of `f`.
    fn evaluate_with(
        &self,
        f: impl Fn(&[&[f64]], &mut [f64]) -> bool,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let m = self.num_residuals;
        let sizes = &self.parameter_sizes;
        if parameters.len() < sizes.len() {
            return false;
        }
        let Some(residuals) = residuals.get_mut(..m) else {
            return false;
        };
        if !f(parameters, residuals) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        if !jacobians.iter().any(Option::is_some) {
            return true;
        }

        let s = self.relative_step_size;
        let mut r_plus = vec![0.0; m];
        let mut r_minus = match self.method {
            NumericDiffMethod::Central => vec![0.0; m],
            NumericDiffMethod::Forward => Vec::new(),
        };
        for (k, jacobian) in jacobians.iter_mut().enumerate().take(sizes.len()) {
            let Some(jacobian) = jacobian else {
                continue;
            };
            let size = sizes[k];
            let x0 = &parameters[k][..size];
            let mut x = x0.to_vec();
            for j in 0..size {
                let xj = x0[j];
                let h = (s * xj.abs()).max(s);
                x[j] = xj + h;
                let x_plus = x[j];
                if !evaluate_perturbed(&f, parameters, k, &x, &mut r_plus) {
                    return false;
                }
                match self.method {
                    NumericDiffMethod::Central => {
                        x[j] = xj - h;
                        let x_minus = x[j];
                        if !evaluate_perturbed(&f, parameters, k, &x, &mut r_minus) {
                            return false;
                        }
                        let inv = 1.0 / (x_plus - x_minus);
                        for i in 0..m {
                            jacobian[i * size + j] = (r_plus[i] - r_minus[i]) * inv;
                        }
                    }
                    NumericDiffMethod::Forward => {
                        let inv = 1.0 / (x_plus - xj);
                        for i in 0..m {
                            jacobian[i * size + j] = (r_plus[i] - residuals[i]) * inv;
                        }
                    }
                }
                x[j] = xj;
            }
        }
        true
    }
}

/// Evaluates `f` with block `k` replaced by `x`.
fn evaluate_perturbed(
    f: &impl Fn(&[&[f64]], &mut [f64]) -> bool,
    parameters: &[&[f64]],
    k: usize,
    x: &[f64],
    out: &mut [f64],
) -> bool {
    if parameters.len() <= MAX_STACK_BLOCKS {
        let mut blocks: [&[f64]; MAX_STACK_BLOCKS] = [&[]; MAX_STACK_BLOCKS];
        blocks[..parameters.len()].copy_from_slice(parameters);
        blocks[k] = x;
        f(&blocks[..parameters.len()], out)
    } else {
        let mut blocks = parameters.to_vec();
        blocks[k] = x;
        f(&blocks, out)
    }
}

impl<F> fmt::Debug for NumericDiffCostFunction<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("NumericDiffCostFunction")
            .field("num_residuals", &self.num_residuals)
            .field("parameter_sizes", &self.parameter_sizes)
            .field("method", &self.method)
            .field("relative_step_size", &self.relative_step_size)
            .finish_non_exhaustive()
    }
}

impl<F: CostFunctor> CostFunction for NumericDiffCostFunction<F> {
    fn num_residuals(&self) -> usize {
        self.num_residuals
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &self.parameter_sizes
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        self.evaluate_with(
            |p, r| self.source.evaluate::<f64>(p, r),
            parameters,
            residuals,
            jacobians,
        )
    }
}

impl CostFunction for NumericDiffCostFunction<DynResidualFn> {
    fn num_residuals(&self) -> usize {
        self.num_residuals
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &self.parameter_sizes
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        self.evaluate_with(&self.source, parameters, residuals, jacobians)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scalar;

    fn max_relative_error(a: &[f64], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(1.0))
            .fold(0.0, f64::max)
    }

    /// r = [x0·y0 + exp(x1), sin(x0)·y0², 1000·x1], blocks x (2), y (1).
    struct Mixed;
    impl CostFunctor for Mixed {
        const NUM_RESIDUALS: usize = 3;
        const PARAMETER_SIZES: &'static [usize] = &[2, 1];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            let (x0, x1, y0) = (p[0][0], p[0][1], p[1][0]);
            r[0] = x0 * y0 + x1.exp();
            r[1] = x0.sin() * y0 * y0;
            r[2] = x1 * 1000.0;
            true
        }
    }

    fn mixed_analytic(x: [f64; 2], y: f64) -> (Vec<f64>, Vec<f64>) {
        let jx = vec![y, x[1].exp(), x[0].cos() * y * y, 0.0, 0.0, 1000.0];
        let jy = vec![x[0], 2.0 * x[0].sin() * y, 0.0];
        (jx, jy)
    }

    fn run(cost: &dyn CostFunction, x: [f64; 2], y: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut r = vec![0.0; 3];
        let mut jx = vec![0.0; 6];
        let mut jy = vec![0.0; 3];
        {
            let mut jac = [Some(&mut jx[..]), Some(&mut jy[..])];
            assert!(cost.evaluate(&[&x, &[y]], &mut r, Some(&mut jac)));
        }
        (r, jx, jy)
    }

    const POINTS: [([f64; 2], f64); 3] =
        [([0.5, -0.3], 2.0), ([-1.2, 0.8], -0.7), ([0.0, 0.0], 0.0)];

    #[test]
    fn numeric_diff_central_matches_analytic() {
        let cost = NumericDiffCostFunction::new(Mixed, NumericDiffMethod::Central);
        assert_eq!(cost.method(), NumericDiffMethod::Central);
        assert_eq!(cost.relative_step_size(), 1e-6);
        assert_eq!(cost.num_residuals(), 3);
        assert_eq!(cost.parameter_block_sizes(), &[2, 1]);
        assert!(cost.tangent_sizes().is_none());
        for (x, y) in POINTS {
            let (r, jx, jy) = run(&cost, x, y);
            let mut r_exact = [0.0; 3];
            assert!(Mixed.evaluate::<f64>(&[&x, &[y]], &mut r_exact));
            assert_eq!(r, r_exact);
            let (ax, ay) = mixed_analytic(x, y);
            let ex = max_relative_error(&jx, &ax);
            let ey = max_relative_error(&jy, &ay);
            assert!(ex < 1e-8, "central x-block error {ex}");
            assert!(ey < 1e-8, "central y-block error {ey}");
        }
    }

    #[test]
    fn numeric_diff_forward_matches_analytic() {
        let cost = NumericDiffCostFunction::new(Mixed, NumericDiffMethod::Forward);
        for (x, y) in POINTS {
            let (_, jx, jy) = run(&cost, x, y);
            let (ax, ay) = mixed_analytic(x, y);
            let ex = max_relative_error(&jx, &ax);
            let ey = max_relative_error(&jy, &ay);
            assert!(ex < 1e-5, "forward x-block error {ex}");
            assert!(ey < 1e-5, "forward y-block error {ey}");
        }
    }

    #[test]
    fn numeric_diff_step_size_is_relative_and_settable() {
        // r = x²: forward difference error is exactly h, with h = max(s|x|, s).
        let forward = |s: f64| {
            NumericDiffCostFunction::from_fn(1, vec![1], NumericDiffMethod::Forward, |p, r| {
                r[0] = p[0][0] * p[0][0];
                true
            })
            .with_relative_step_size(s)
        };
        let derivative = |cost: &dyn CostFunction, x: f64| {
            let mut r = [0.0];
            let mut j = [0.0];
            assert!(cost.evaluate(&[&[x]], &mut r, Some(&mut [Some(&mut j[..])])));
            j[0]
        };
        let coarse = forward(1e-3);
        assert_eq!(coarse.relative_step_size(), 1e-3);
        // at x = 100: h = 0.1, derivative ≈ 200 + 0.1
        assert!((derivative(&coarse, 100.0) - 200.1).abs() < 1e-9);
        // at x = 0: h = s = 1e-3
        assert!((derivative(&coarse, 0.0) - 1e-3).abs() < 1e-12);
        let fine = forward(1e-6);
        assert!((derivative(&fine, 100.0) - 200.0).abs() < 2e-4);
    }

    #[test]
    fn numeric_diff_closure_matches_functor() {
        let closure = NumericDiffCostFunction::from_fn(
            3,
            vec![2, 1],
            NumericDiffMethod::Central,
            |p: &[&[f64]], r: &mut [f64]| Mixed.evaluate::<f64>(p, r),
        );
        let functor = NumericDiffCostFunction::new(Mixed, NumericDiffMethod::Central);
        assert_eq!(closure.parameter_block_sizes(), &[2, 1]);
        assert_eq!(closure.num_residuals(), 3);
        let (x, y) = POINTS[1];
        let a = run(&closure, x, y);
        let b = run(&functor, x, y);
        assert_eq!(a, b);
        assert!(format!("{closure:?}").contains("NumericDiffCostFunction"));
    }

    #[test]
    fn numeric_diff_partial_requests() {
        let cost = NumericDiffCostFunction::new(Mixed, NumericDiffMethod::Central);
        let (x, y) = POINTS[0];
        let (r_full, jx_full, jy_full) = run(&cost, x, y);
        let mut r = vec![0.0; 3];
        let mut jy = vec![9.0; 3];
        {
            let mut jac = [None, Some(&mut jy[..])];
            assert!(cost.evaluate(&[&x, &[y]], &mut r, Some(&mut jac)));
        }
        assert_eq!(r, r_full);
        assert_eq!(jy, jy_full);
        let mut jx = vec![9.0; 6];
        {
            let mut jac = [Some(&mut jx[..]), None];
            assert!(cost.evaluate(&[&x, &[y]], &mut r, Some(&mut jac)));
        }
        assert_eq!(jx, jx_full);
        let mut r2 = vec![0.0; 3];
        assert!(cost.evaluate(&[&x, &[y]], &mut r2, None));
        assert_eq!(r2, r_full);
    }

    #[test]
    fn numeric_diff_fails_when_perturbed_point_fails() {
        // Defined only for x ≤ 1.
        let make = |method| {
            NumericDiffCostFunction::from_fn(1, vec![1], method, |p, r| {
                r[0] = (1.0 - p[0][0]).sqrt();
                p[0][0] <= 1.0
            })
        };
        for method in [NumericDiffMethod::Central, NumericDiffMethod::Forward] {
            let cost = make(method);
            let mut r = [0.0];
            let mut j = [0.0];
            // Value is fine, the +h perturbation is not.
            assert!(cost.evaluate(&[&[1.0]], &mut r, None));
            assert_eq!(r[0], 0.0);
            assert!(!cost.evaluate(&[&[1.0]], &mut r, Some(&mut [Some(&mut j[..])])));
            // Base point fails.
            assert!(!cost.evaluate(&[&[2.0]], &mut r, None));
            // Well inside the domain: d/dx √(1−x) = −1/(2√(1−x)).
            assert!(cost.evaluate(&[&[0.0]], &mut r, Some(&mut [Some(&mut j[..])])));
            assert!((j[0] + 0.5).abs() < 1e-5);
        }
    }

    #[test]
    fn numeric_diff_many_blocks() {
        // 20 scalar blocks (heap slice path), 20 residuals: r_k = k·x_k² + x_{k+1}.
        let cost = NumericDiffCostFunction::from_fn(
            20,
            vec![1; 20],
            NumericDiffMethod::Central,
            |p, r| {
                for k in 0..20 {
                    r[k] = k as f64 * p[k][0] * p[k][0] + p[(k + 1) % 20][0];
                }
                true
            },
        );
        let values: Vec<[f64; 1]> = (0..20).map(|k| [0.1 + 0.05 * k as f64]).collect();
        let params: Vec<&[f64]> = values.iter().map(|v| &v[..]).collect();
        let mut jbuf = vec![[0.0; 20]; 20];
        let mut r = [0.0; 20];
        {
            let mut jac: Vec<Option<&mut [f64]>> =
                jbuf.iter_mut().map(|b| Some(&mut b[..])).collect();
            assert!(cost.evaluate(&params, &mut r, Some(&mut jac)));
        }
        for k in 0..20 {
            let mut exact = [0.0; 20];
            exact[k] = 2.0 * k as f64 * values[k][0];
            exact[(k + 19) % 20] = 1.0;
            let error = max_relative_error(&jbuf[k], &exact);
            assert!(error < 1e-8, "block {k}: {error}");
        }
    }
}
