//! Every way a solve can end, each provoked on purpose and asserted with its message: the
//! iteration and time limits, too many invalid steps, a failing Jacobian, a callback's abort
//! and stop, and the four convergence tests (gradient, function, parameter, trust-region radius).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use factorgraph::{AutoDiffCostFunction, CostFunction, CostFunctor, Jacobians, Problem, Scalar};
use solvers::{
    CallbackAction, IterationSummary, Options, Summary, Termination, TrustRegionStrategy,
};

/// Options that never stop on a tolerance.
fn no_tolerances() -> Options {
    Options {
        function_tolerance: 0.0,
        gradient_tolerance: 0.0,
        parameter_tolerance: 0.0,
        ..Default::default()
    }
}

fn assert_ended(summary: &Summary, termination: Termination, message: &str) {
    assert_eq!(
        summary.termination,
        termination,
        "{}",
        summary.full_report()
    );
    assert!(
        summary.message.contains(message),
        "message {:?} lacks {message:?}",
        summary.message
    );
}

#[test]
fn iteration_limit_is_no_convergence() {
    let (mut problem, _) = common::powell_problem();
    let summary = solvers::solve(
        &mut problem,
        &Options {
            max_iterations: 2,
            ..no_tolerances()
        },
    )
    .unwrap();
    assert_ended(
        &summary,
        Termination::NoConvergence,
        "Maximum number of iterations",
    );
    assert_eq!(summary.num_iterations(), 2);
    assert!(summary.is_solution_usable());
    assert!(summary.final_cost < summary.initial_cost);
}

#[test]
fn time_limit_is_no_convergence() {
    let (mut problem, _) = common::powell_problem();
    // Any solve takes longer than a picosecond: the limit is hit before the first step.
    let summary = solvers::solve(
        &mut problem,
        &Options {
            max_solver_time_s: 1e-12,
            ..no_tolerances()
        },
    )
    .unwrap();
    assert_ended(&summary, Termination::NoConvergence, "Maximum solver time");
    assert_eq!(summary.num_iterations(), 0);
    assert_eq!(summary.final_cost, summary.initial_cost);
}

/// r = x − 10, evaluable only at the start value `x = 1`; `jacobian_only` fails only Jacobian
/// evaluations away from the start (the residual evaluates everywhere).
struct OnlyAtStart {
    jacobian_only: bool,
}
impl CostFunction for OnlyAtStart {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &[1]
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
        let at_start = p[0][0] == 1.0;
        if !at_start && (!self.jacobian_only || jacobians.is_some()) {
            return false;
        }
        r[0] = p[0][0] - 10.0;
        if let Some(j) = jacobians {
            if let Some(j0) = j[0].as_deref_mut() {
                j0[0] = 1.0;
            }
        }
        true
    }
}

fn only_at_start(jacobian_only: bool) -> (Problem, factorgraph::ParameterBlockId) {
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[1.0]);
    problem
        .add_residual_block(OnlyAtStart { jacobian_only }, None, &[x])
        .unwrap();
    (problem, x)
}

#[test]
fn too_many_consecutive_invalid_steps_is_failure() {
    for strategy in [
        TrustRegionStrategy::LevenbergMarquardt,
        TrustRegionStrategy::Dogleg,
    ] {
        let (mut problem, x) = only_at_start(false);
        let summary = solvers::solve(
            &mut problem,
            &Options {
                trust_region_strategy: strategy,
                max_num_consecutive_invalid_steps: 3,
                ..Default::default()
            },
        )
        .unwrap();
        assert_ended(&summary, Termination::Failure, "consecutive invalid steps");
        assert_eq!(summary.num_invalid_steps, 4, "{strategy:?}");
        assert!(!summary.is_solution_usable());
        assert_eq!(problem.parameter_values(x).unwrap(), &[1.0]);
    }
}

#[test]
fn failing_jacobian_after_an_accepted_step_is_failure_at_the_last_good_point() {
    let (mut problem, x) = only_at_start(true);
    let summary = solvers::solve(&mut problem, &Options::default()).unwrap();
    assert_ended(&summary, Termination::Failure, "Jacobian evaluation failed");
    // The residuals at the new point evaluated but its Jacobian did not: the solver keeps the
    // point where everything evaluated.
    assert_eq!(problem.parameter_values(x).unwrap(), &[1.0]);
}

#[test]
fn callback_abort_is_user_failure() {
    let (mut problem, _) = common::powell_problem();
    let mut seen = Vec::new();
    let mut abort = |it: &IterationSummary| {
        seen.push(it.iteration);
        if it.iteration == 1 {
            CallbackAction::Abort
        } else {
            CallbackAction::Continue
        }
    };
    let summary =
        solvers::solve_with_callbacks(&mut problem, &no_tolerances(), &mut [&mut abort]).unwrap();
    assert_ended(&summary, Termination::UserFailure, "aborted");
    assert!(!summary.is_solution_usable());
    assert_eq!(seen, vec![0, 1]);
}

#[test]
fn callback_stop_at_iteration_zero_is_user_success() {
    let (mut problem, ids) = common::powell_problem();
    let mut stop = |_: &IterationSummary| CallbackAction::Terminate;
    let summary =
        solvers::solve_with_callbacks(&mut problem, &no_tolerances(), &mut [&mut stop]).unwrap();
    assert_ended(&summary, Termination::UserSuccess, "terminate");
    assert!(summary.is_solution_usable());
    assert_eq!(summary.num_iterations(), 0);
    assert_eq!(problem.parameter_values(ids[0]).unwrap(), &[3.0]);
}

/// r = A x − b with A = [[1, 2], [3, 4], [5, 7]]: linear least squares.
struct Linear;
impl CostFunctor for Linear {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[2];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (x, y) = (p[0][0], p[0][1]);
        r[0] = x + y * 2.0 - 1.0;
        r[1] = x * 3.0 + y * 4.0 - 2.0;
        r[2] = x * 5.0 + y * 7.0 - 2.0;
        true
    }
}

#[test]
fn zero_gradient_at_the_start_is_gradient_convergence() {
    // Start at the least-squares solution of the linear problem, (AᵀA)⁻¹Aᵀb by Cramer's rule:
    // AᵀA = [[35, 49], [49, 69]], Aᵀb = [17, 24].
    let det = 35.0 * 69.0 - 49.0 * 49.0;
    let x = [
        (69.0 * 17.0 - 49.0 * 24.0) / det,
        (35.0 * 24.0 - 49.0 * 17.0) / det,
    ];
    let mut problem = Problem::new();
    let b = problem.add_parameter_block(&x);
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 2>::new(Linear), None, &[b])
        .unwrap();
    let summary = solvers::solve(
        &mut problem,
        &Options {
            gradient_tolerance: 1e-10,
            ..Default::default()
        },
    )
    .unwrap();
    assert_ended(&summary, Termination::Convergence, "Gradient tolerance");
    assert_eq!(summary.num_iterations(), 0);
}

/// r_i = y_i − exp(a t_i) on inconsistent data: a non-zero cost at the minimum, so the cost
/// change and the steps go to zero while the cost and `a` do not.
struct Exponential {
    t: f64,
    y: f64,
}
impl CostFunctor for Exponential {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = -(p[0][0] * self.t).exp() + self.y;
        true
    }
}

fn exponential_fit() -> Problem {
    let mut problem = Problem::new();
    let a = problem.add_parameter_block(&[0.0]);
    for (t, y) in [(0.0, 1.2), (0.5, 1.3), (1.0, 2.0), (1.5, 2.1), (2.0, 3.3)] {
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 1>::new(Exponential { t, y }),
                None,
                &[a],
            )
            .unwrap();
    }
    problem
}

#[test]
fn small_relative_decrease_is_function_convergence() {
    let mut problem = exponential_fit();
    let summary = solvers::solve(
        &mut problem,
        &Options {
            function_tolerance: 1e-6,
            ..no_tolerances()
        },
    )
    .unwrap();
    assert_ended(&summary, Termination::Convergence, "Function tolerance");
    let last = summary.iterations.last().unwrap();
    assert!(last.step_is_successful);
    assert!(last.cost_change <= 1e-6 * (last.cost + last.cost_change));
    assert!(summary.final_cost > 0.01);
}

#[test]
fn small_step_is_parameter_convergence() {
    let mut problem = exponential_fit();
    let summary = solvers::solve(
        &mut problem,
        &Options {
            parameter_tolerance: 1e-6,
            max_iterations: 200,
            ..no_tolerances()
        },
    )
    .unwrap();
    assert_ended(&summary, Termination::Convergence, "Parameter tolerance");
    assert!(summary.is_solution_usable());
}

#[test]
fn shrinking_radius_is_radius_convergence() {
    // Every step is invalid: LM divides the radius by 2, then by 4: 1 → 0.5 → 0.125 < 0.3.
    let (mut problem, _) = only_at_start(false);
    let summary = solvers::solve(
        &mut problem,
        &Options {
            initial_trust_region_radius: 1.0,
            min_trust_region_radius: 0.3,
            max_num_consecutive_invalid_steps: 100,
            ..Default::default()
        },
    )
    .unwrap();
    assert_ended(
        &summary,
        Termination::Convergence,
        "Minimum trust region radius",
    );
    assert_eq!(summary.num_invalid_steps, 2);
}
