//! Exponential curve fitting `y = exp(m x + c)` (Ceres' `curve_fitting` and
//! `robust_curve_fitting` examples), on data generated with a fixed seed.

use factorgraph::loss::CauchyLoss;
use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;
use solvers::{Options, SolveError, Summary};

/// The true slope of the generated data.
pub const TRUE_M: f64 = 0.3;
/// The true intercept of the generated data.
pub const TRUE_C: f64 = 0.1;

/// `r = y − exp(m x + c)` for one observation; blocks `m` (1) and `c` (1).
#[derive(Debug, Clone, Copy)]
pub struct ExponentialResidual {
    /// Abscissa.
    pub x: f64,
    /// Observed ordinate.
    pub y: f64,
}

impl CostFunctor for ExponentialResidual {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = -(p[0][0] * self.x + p[1][0]).exp() + self.y;
        true
    }
}

/// `n` samples of `exp(0.3 x + 0.1)` on `x ∈ [0, 5]` with Gaussian noise σ = 0.2; a fraction
/// `outlier_fraction` of them replaced by gross outliers (uniform in [0, 10]).
pub fn generate_data(n: usize, outlier_fraction: f64, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.2).unwrap_or_else(|_| unreachable!());
    (0..n)
        .map(|i| {
            let x = 5.0 * i as f64 / (n.max(2) - 1) as f64;
            let y = if rng.random::<f64>() < outlier_fraction {
                10.0 * rng.random::<f64>()
            } else {
                (TRUE_M * x + TRUE_C).exp() + rng.sample(noise)
            };
            (x, y)
        })
        .collect()
}

/// Result of a fit.
#[derive(Debug, Clone)]
pub struct Fit {
    /// Estimated slope.
    pub m: f64,
    /// Estimated intercept.
    pub c: f64,
    /// The solver's report.
    pub summary: Summary,
}

/// Fits `(m, c)` from `m = c = 0`, optionally with a Cauchy loss of scale 0.5.
pub fn fit(data: &[(f64, f64)], robust: bool, options: &Options) -> Result<Fit, SolveError> {
    let mut problem = Problem::new();
    let m = problem.add_parameter_block(&[0.0]);
    let c = problem.add_parameter_block(&[0.0]);
    for &(x, y) in data {
        let loss: Option<Box<dyn factorgraph::LossFunction>> =
            robust.then(|| Box::new(CauchyLoss::new(0.5)) as Box<dyn factorgraph::LossFunction>);
        problem.add_residual_block(
            AutoDiffCostFunction::<_, 2>::new(ExponentialResidual { x, y }),
            loss,
            &[m, c],
        )?;
    }
    let summary = solvers::solve(&mut problem, options)?;
    Ok(Fit {
        m: problem.parameter_values(m)?[0],
        c: problem.parameter_values(c)?[0],
        summary,
    })
}
