//! `Options::jacobian_with_candidate`: the same iterates with fewer evaluations.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use solvers::{LinearSolverKind, Options, TrustRegionStrategy};

#[test]
fn jacobian_with_candidate_gives_the_same_iterates_with_fewer_evaluations() {
    for strategy in [
        TrustRegionStrategy::LevenbergMarquardt,
        TrustRegionStrategy::Dogleg,
    ] {
        let run = |jacobian_with_candidate: bool| {
            let (mut problem, blocks) = common::powell_problem();
            let options = Options {
                trust_region_strategy: strategy,
                linear_solver: LinearSolverKind::DenseQr,
                max_iterations: 30,
                jacobian_with_candidate,
                ..Default::default()
            };
            let summary = solvers::solve(&mut problem, &options).unwrap();
            let x: Vec<f64> = blocks
                .iter()
                .flat_map(|b| problem.parameter_values(*b).unwrap().to_vec())
                .collect();
            (summary, x)
        };
        let (plain, x_plain) = run(false);
        let (combined, x_combined) = run(true);
        assert_eq!(x_plain, x_combined, "{strategy:?}");
        assert_eq!(plain.final_cost, combined.final_cost);
        assert_eq!(plain.termination, combined.termination);
        let trace = |s: &solvers::Summary| -> Vec<(f64, f64, bool)> {
            s.iterations
                .iter()
                .map(|i| (i.cost, i.trust_region_radius, i.step_is_successful))
                .collect()
        };
        assert_eq!(trace(&plain), trace(&combined), "{strategy:?}");
        // One evaluation per step (plus the first) instead of one per step plus one per
        // accepted step.
        let evaluations =
            |s: &solvers::Summary| s.num_residual_evaluations + s.num_jacobian_evaluations;
        assert!(plain.num_successful_steps > 0);
        assert_eq!(combined.num_residual_evaluations, 0);
        assert_eq!(
            evaluations(&combined) + plain.num_successful_steps,
            evaluations(&plain),
            "{strategy:?}"
        );
    }
}
