//! Degenerate inputs end cleanly: empty problems, all-constant problems, and Schur solvers on
//! problems without a useful independent set.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use solvers::{LinearSolverKind, Options, Termination};

#[test]
fn empty_problem_solves_trivially_with_every_solver() {
    for linear_solver in LinearSolverKind::ALL {
        let mut problem = Problem::new();
        let summary = solvers::solve(
            &mut problem,
            &Options {
                linear_solver,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(summary.termination, Termination::Convergence);
        assert_eq!(summary.final_cost, 0.0);
        // Blocks without residuals are left alone.
        let x = problem.add_parameter_block(&[1.0, 2.0]);
        solvers::solve(
            &mut problem,
            &Options {
                linear_solver,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(problem.parameter_values(x).unwrap(), &[1.0, 2.0]);
    }
}

#[test]
fn all_constant_problem_reports_its_cost() {
    let (mut problem, ids) = common::powell_problem();
    for id in &ids {
        problem.set_constant(*id).unwrap();
    }
    let summary = solvers::solve(&mut problem, &Options::default()).unwrap();
    assert_eq!(summary.termination, Termination::Convergence);
    assert!((summary.final_cost - 107.5).abs() < 1e-12);
    assert_eq!(summary.num_iterations(), 0);
}

#[test]
fn schur_solvers_handle_a_single_dense_residual() {
    for linear_solver in [
        LinearSolverKind::DenseSchur,
        LinearSolverKind::SparseSchur,
        LinearSolverKind::IterativeSchur,
    ] {
        let (mut problem, _) = common::powell_problem();
        let options = Options {
            linear_solver,
            max_iterations: 100,
            eta: 1e-6,
            ..Default::default()
        };
        let summary = solvers::solve(&mut problem, &options).unwrap();
        assert!(
            summary.is_solution_usable(),
            "{linear_solver:?}\n{}",
            summary.full_report()
        );
        assert_eq!(summary.num_eliminated_blocks, 1);
        assert!(
            summary.final_cost < 1e-8,
            "{linear_solver:?}: {}",
            summary.final_cost
        );
    }
}

/// r = 1/√x − ½ (minimum at x = 4): NaN for x < 0, which must reject the step, not the solve.
struct InverseSqrt;
impl CostFunctor for InverseSqrt {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = T::one() / p[0][0].sqrt() - 0.5;
        true
    }
}

#[test]
fn nan_residuals_reject_the_step() {
    let mut problem = Problem::new();
    // From x = 16 the Gauss-Newton step (−32) overshoots below zero, where the residual is NaN.
    let x = problem.add_parameter_block(&[16.0]);
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 1>::new(InverseSqrt), None, &[x])
        .unwrap();
    let summary = solvers::solve(&mut problem, &Options::default()).unwrap();
    assert!(summary.num_invalid_steps > 0, "{}", summary.full_report());
    assert_eq!(summary.termination, Termination::Convergence);
    assert!((problem.parameter_values(x).unwrap()[0] - 4.0).abs() < 1e-5);
}
