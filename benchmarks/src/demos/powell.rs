//! Powell's function (Ceres' `powell` example): four parameters, four residuals, a singular
//! Hessian at the minimum `x = 0`.

use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use solvers::{Options, SolveError, Summary};

/// `r = [x₁ + 10x₂, √5(x₃ − x₄), (x₂ − 2x₃)², √10(x₁ − x₄)²]` over four 1-D blocks.
#[derive(Debug, Clone, Copy)]
pub struct PowellResidual;

impl CostFunctor for PowellResidual {
    const NUM_RESIDUALS: usize = 4;
    const PARAMETER_SIZES: &'static [usize] = &[1, 1, 1, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (x1, x2, x3, x4) = (p[0][0], p[1][0], p[2][0], p[3][0]);
        r[0] = x1 + x2 * 10.0;
        r[1] = (x3 - x4) * 5f64.sqrt();
        r[2] = (x2 - x3 * 2.0).powi(2);
        r[3] = (x1 - x4).powi(2) * 10f64.sqrt();
        true
    }
}

/// Solves from Ceres' start `(3, −1, 0, 1)`; returns the final point and the report.
pub fn solve(options: &Options) -> Result<([f64; 4], Summary), SolveError> {
    let mut problem = Problem::new();
    let ids: Vec<_> = [3.0, -1.0, 0.0, 1.0]
        .iter()
        .map(|v| problem.add_parameter_block(&[*v]))
        .collect();
    problem.add_residual_block(
        AutoDiffCostFunction::<_, 4>::new(PowellResidual),
        None,
        &ids,
    )?;
    let summary = solvers::solve(&mut problem, options)?;
    let mut x = [0.0; 4];
    for (xi, id) in x.iter_mut().zip(&ids) {
        *xi = problem.parameter_values(*id)?[0];
    }
    Ok((x, summary))
}

/// Options that let LM run to Powell's true minimum (Ceres' example tightens them the same way).
pub fn tight_options(verbose: bool) -> Options {
    Options {
        max_iterations: 100,
        function_tolerance: 1e-30,
        gradient_tolerance: 1e-16,
        parameter_tolerance: 1e-30,
        progress_to_stdout: verbose,
        ..Default::default()
    }
}
