//! Solves real BAL problems end to end with the default solver.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use factors::bal::{read_bal, BalCost};

/// gtsam-dubrovnik-3-7 has 38 residuals and 48 parameters: the solver drives the cost to
/// (numerically) zero; measured 9.1e-20 when this test was written.
const DUBROVNIK_3_7_MAX_FINAL_COST: f64 = 1e-8;

/// Final cost of problem-21-11315 (LM, sparse Cholesky, Ceres' default tolerances), measured
/// when this test was written (8 iterations, 3.037864e+04).
const PROBLEM_21_11315_FINAL_COST: f64 = 3.037864e4;

fn solve_file(path: &Path, cost: BalCost) -> (f64, f64, solvers::Summary) {
    let bal = read_bal(path).unwrap();
    let (mut problem, cameras, points) = bal.build_problem_with(None, cost).unwrap();
    let options = solvers::Options {
        max_iterations: 100,
        ..Default::default()
    };
    let summary = solvers::solve(&mut problem, &options).unwrap();
    let mut solved = bal.clone();
    solved
        .update_from_problem(&problem, &cameras, &points)
        .unwrap();
    let recomputed = solved.cost().unwrap();
    println!("{}: {summary}", path.display());
    (summary.final_cost, recomputed, summary)
}

#[test]
fn dubrovnik_3_7_solves_to_recorded_cost() {
    let path = factorgraph::testing::bundled_data("bal/gtsam-dubrovnik-3-7-pre.txt");
    for kind in [BalCost::Analytic, BalCost::AutoDiff] {
        let (final_cost, recomputed, summary) = solve_file(&path, kind);
        assert!(summary.is_solution_usable(), "{}", summary.full_report());
        assert!((summary.initial_cost - 2.764220e3).abs() < 1e-3);
        assert!(
            final_cost <= DUBROVNIK_3_7_MAX_FINAL_COST,
            "{kind:?}: final cost {final_cost:e}"
        );
        assert!(recomputed <= DUBROVNIK_3_7_MAX_FINAL_COST);
    }
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn problem_21_11315_solves_to_recorded_cost() {
    let path = factorgraph::testing::shared_data("bal/problem-21-11315-pre.txt");
    let (final_cost, recomputed, summary) = solve_file(&path, BalCost::Analytic);
    assert_eq!(summary.termination, solvers::Termination::Convergence);
    assert!(((summary.initial_cost - 4.413239e6) / 4.413239e6).abs() < 1e-6);
    assert!(((recomputed - final_cost) / final_cost).abs() < 1e-9);
    assert!(
        ((final_cost - PROBLEM_21_11315_FINAL_COST) / PROBLEM_21_11315_FINAL_COST).abs() < 1e-3,
        "final cost {final_cost:e}, recorded {PROBLEM_21_11315_FINAL_COST:e}"
    );
}
