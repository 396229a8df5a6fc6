//! Powell's function: four parameters, four residuals, singular Hessian at the minimum.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use solvers::{LinearSolverKind, Options, TrustRegionStrategy};

fn powell(options: &Options) -> (f64, solvers::Summary) {
    let (mut problem, _) = common::powell_problem();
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
