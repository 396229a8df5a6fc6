//! Powell's function: four parameters, four residuals, singular Hessian at the minimum.
#![allow(clippy::unwrap_used, clippy::expect_used)]
use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use solvers::{LinearSolverKind, Options, TrustRegionStrategy};

/// r = [x1 + 10 x2, √5 (x3 − x4), (x2 − 2 x3)², √10 (x1 − x4)²] over four 1-D blocks.
struct Powell;
impl CostFunctor for Powell {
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

fn powell(options: &Options) -> (f64, solvers::Summary) {
    let mut problem = Problem::new();
    let ids: Vec<_> = [3.0, -1.0, 0.0, 1.0]
        .iter()
        .map(|v| problem.add_parameter_block(&[*v]))
        .collect();
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 4>::new(Powell), None, &ids)
        .unwrap();
    let summary = solvers::solve(&mut problem, options).unwrap();
    (summary.final_cost, summary)
}

#[test]
fn powell_reaches_tiny_cost_with_every_solver() {
    for strategy in [
        TrustRegionStrategy::LevenbergMarquardt,
        TrustRegionStrategy::Dogleg,
    ] {
        for linear_solver in [
            LinearSolverKind::DenseQr,
            LinearSolverKind::DenseNormalCholesky,
            LinearSolverKind::SparseNormalCholesky,
        ] {
            let options = Options {
                trust_region_strategy: strategy,
                linear_solver,
                max_iterations: 200,
                function_tolerance: 1e-16,
                gradient_tolerance: 1e-30,
                parameter_tolerance: 1e-30,
                ..Default::default()
            };
            let (cost, summary) = powell(&options);
            assert!(
                cost < 1e-20,
                "{strategy:?} {linear_solver:?}: cost {cost}\n{}",
                summary.full_report()
            );
        }
    }
}
