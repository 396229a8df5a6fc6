//! The extension points a sliding-window estimator needs: evaluation callbacks run before every
//! evaluation, and user linear solvers with a user ordering.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::sync::{Arc, Mutex};

use factorgraph::{
    BlockSparseMatrix, CostFunction, EvaluateOptions, EvaluationCallback, EvaluationPoint,
    Jacobians, ParameterBlockId, Problem,
};
use nalgebra::{DMatrix, DVector};
use solvers::{
    CustomLinearSolver, LinearSolver, LinearSolverContext, LinearSolverError, LinearSolverKind,
    LinearSolverSummary, Options,
};

/// The measurement `m(b) = b³ + b`, "preintegrated" at a bias estimate `b̄`: `(b̄, m(b̄), m'(b̄))`.
type Preintegrated = (f64, f64, f64);

fn preintegrate(b: f64) -> Preintegrated {
    (b, b * b * b + b, 3.0 * b * b + 1.0)
}

/// `r = x − (m(b̄) + m'(b̄)(b − b̄))`: the first-order bias correction of a cached
/// measurement, as an IMU factor corrects its preintegrated deltas. Only re-propagating the cache
/// when the bias estimate moves (the callback) makes the solution exact.
struct CachedMeasurement {
    cache: Arc<Mutex<Preintegrated>>,
}

impl CostFunction for CachedMeasurement {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &[1, 1]
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], j: Option<Jacobians<'_, '_>>) -> bool {
        let (b_bar, m_bar, slope) = *self.cache.lock().unwrap();
        r[0] = p[0][0] - (m_bar + slope * (p[1][0] - b_bar));
        if let Some(j) = j {
            if let Some(j0) = j[0].as_deref_mut() {
                j0[0] = 1.0;
            }
            if let Some(j1) = j[1].as_deref_mut() {
                j1[0] = -slope;
            }
        }
        true
    }
}

/// `r = b − 1`.
struct Anchor;
impl CostFunction for Anchor {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &[1]
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], j: Option<Jacobians<'_, '_>>) -> bool {
        r[0] = p[0][0] - 1.0;
        if let Some(j) = j {
            if let Some(j0) = j[0].as_deref_mut() {
                j0[0] = 1.0;
            }
        }
        true
    }
}

/// Re-propagates the measurement at every evaluation point's bias and records its calls.
struct Repropagate {
    bias: ParameterBlockId,
    removed: ParameterBlockId,
    cache: Arc<Mutex<Preintegrated>>,
    calls: Arc<Mutex<Vec<(f64, bool, bool)>>>,
}

impl EvaluationCallback for Repropagate {
    fn prepare_for_evaluation(&self, point: &EvaluationPoint<'_>, jacobians: bool, new: bool) {
        let b = point.values(self.bias).map_or(f64::NAN, |v| v[0]);
        assert!(
            point.values(self.removed).is_none(),
            "stale ids have no values"
        );
        *self.cache.lock().unwrap() = preintegrate(b);
        self.calls.lock().unwrap().push((b, jacobians, new));
    }
}

/// What the callback saw: (bias, evaluate_jacobians, new_point) per call.
type Calls = Arc<Mutex<Vec<(f64, bool, bool)>>>;

fn callback_problem() -> (Problem, ParameterBlockId, ParameterBlockId, Calls) {
    let mut problem = Problem::new();
    let removed = problem.add_parameter_block(&[0.0]);
    problem.remove_parameter_block(removed).unwrap();
    let x = problem.add_parameter_block(&[0.0]);
    let b = problem.add_parameter_block(&[0.0]);
    let cache = Arc::new(Mutex::new(preintegrate(0.0)));
    let calls = Arc::new(Mutex::new(Vec::new()));
    problem
        .add_residual_block(
            CachedMeasurement {
                cache: Arc::clone(&cache),
            },
            None,
            &[x, b],
        )
        .unwrap();
    problem.add_residual_block(Anchor, None, &[b]).unwrap();
    problem.add_evaluation_callback(Box::new(Repropagate {
        bias: b,
        removed,
        cache,
        calls: Arc::clone(&calls),
    }));
    (problem, x, b, calls)
}

#[test]
fn evaluation_callback_runs_before_every_evaluation_at_the_trial_point() {
    let (mut problem, x, b, calls) = callback_problem();
    // Problem::evaluate runs it too, at the current values.
    let eval = problem.evaluate(&EvaluateOptions::default()).unwrap();
    assert_eq!(eval.cost, 0.5);
    assert_eq!(calls.lock().unwrap().as_slice(), &[(0.0, false, true)]);
    calls.lock().unwrap().clear();

    let options = Options {
        function_tolerance: 1e-12,
        ..Default::default()
    };
    let summary = solvers::solve(&mut problem, &options).unwrap();
    assert!(summary.is_solution_usable(), "{}", summary.full_report());
    let b_final = problem.parameter_values(b).unwrap()[0];
    let x_final = problem.parameter_values(x).unwrap()[0];
    assert!((b_final - 1.0).abs() < 1e-6, "b = {b_final}");
    // x follows the measurement re-propagated at the bias estimate, m(1) = 2 (a cache kept at
    // b̄ = 0 would give x = 1).
    assert!((x_final - 2.0).abs() < 1e-6, "x = {x_final}");

    let calls = calls.lock().unwrap();
    let evaluations = summary.num_residual_evaluations + summary.num_jacobian_evaluations;
    assert_eq!(calls.len(), evaluations, "one call per evaluation");
    assert_eq!(
        calls[0],
        (0.0, true, true),
        "the initial point, with Jacobians"
    );
    // A candidate is evaluated without Jacobians at a new point; once accepted, its Jacobian is
    // evaluated at the same point (not new).
    assert!(calls.windows(2).any(|w| {
        let ((b0, j0, n0), (b1, j1, n1)) = (w[0], w[1]);
        !j0 && n0 && j1 && !n1 && b0 == b1
    }));
    // Every point seen is a trial value of the bias, ending at the solution.
    assert!(calls.iter().any(|c| (c.0 - b_final).abs() < 1e-12));
}

#[test]
fn programs_built_before_a_callback_is_added_are_stale() {
    let (mut problem, _, _, _) = callback_problem();
    let snapshot = problem.snapshot();
    let (program, _) = solvers::internals::build_program(&problem, &Options::default()).unwrap();
    assert!(program.check(&problem).is_ok());
    let first = problem.parameter_block_ids().next().unwrap();
    problem.add_evaluation_callback(Box::new(Repropagate {
        bias: first,
        removed: first,
        cache: Arc::new(Mutex::new(preintegrate(0.0))),
        calls: Arc::new(Mutex::new(Vec::new())),
    }));
    assert!(program.check(&problem).is_err());
    // Values did not move: the snapshot still restores.
    problem.restore(&snapshot).unwrap();
}

/// A dense normal-equations solver written against the public trait (nalgebra Cholesky).
struct DenseNormal {
    calls: Arc<Mutex<usize>>,
}

impl LinearSolver for DenseNormal {
    fn solve(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        x: &mut [f64],
    ) -> Result<LinearSolverSummary, LinearSolverError> {
        *self.calls.lock().unwrap() += 1;
        let (m, n) = (jacobian.num_rows(), jacobian.num_cols());
        let j = DMatrix::from_row_slice(m, n, &jacobian.to_dense());
        let mut h = j.transpose() * &j;
        for k in 0..n {
            h[(k, k)] += d[k] * d[k];
        }
        let rhs = j.transpose() * DVector::from_column_slice(b);
        let chol = h
            .cholesky()
            .ok_or_else(|| LinearSolverError::Custom("not positive definite".into()))?;
        x.copy_from_slice(chol.solve(&rhs).as_slice());
        Ok(LinearSolverSummary::default())
    }
}

#[test]
fn a_user_linear_solver_with_a_user_ordering_matches_dense_qr() {
    let calls = Arc::new(Mutex::new(0));
    let contexts: Arc<Mutex<Vec<LinearSolverContext>>> = Arc::new(Mutex::new(Vec::new()));
    let custom = {
        let calls = Arc::clone(&calls);
        let contexts = Arc::clone(&contexts);
        CustomLinearSolver::new("dense-normal-nalgebra", move |context| {
            contexts.lock().unwrap().push(context.clone());
            Box::new(DenseNormal {
                calls: Arc::clone(&calls),
            })
        })
    };
    let run = |linear_solver, ordering: bool| {
        let (mut problem, ids) = common::powell_problem();
        let options = Options {
            linear_solver,
            custom_linear_solver: Some(custom.clone()),
            linear_solver_ordering: ordering
                .then(|| vec![vec![ids[3], ids[2], ids[1]], vec![ids[0]]]),
            num_threads: 1,
            ..Default::default()
        };
        let summary = solvers::solve(&mut problem, &options).unwrap();
        assert!(summary.is_solution_usable(), "{}", summary.full_report());
        problem.snapshot().values().to_vec()
    };
    let reference = run(LinearSolverKind::DenseQr, false);
    for ordering in [false, true] {
        let got = run(LinearSolverKind::Custom, ordering);
        for (a, b) in got.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-9, "ordering {ordering}: {a} vs {b}");
        }
    }
    assert!(*calls.lock().unwrap() > 0);
    let contexts = contexts.lock().unwrap();
    assert_eq!(contexts.len(), 2);
    assert!(contexts[0].group_sizes.is_empty());
    assert_eq!(contexts[1].group_sizes, vec![3, 1]);
    assert_eq!(contexts[1].num_threads, 1);
}

#[test]
fn custom_without_a_solver_is_an_invalid_option() {
    let (mut problem, _) = common::powell_problem();
    let options = Options {
        linear_solver: LinearSolverKind::Custom,
        ..Default::default()
    };
    assert!(matches!(
        solvers::solve(&mut problem, &options),
        Err(solvers::SolveError::InvalidOption(_))
    ));
}

#[test]
fn an_ordering_that_misses_a_block_is_rejected_for_every_solver() {
    let (mut problem, ids) = common::powell_problem();
    let options = Options {
        linear_solver: LinearSolverKind::DenseQr,
        linear_solver_ordering: Some(vec![vec![ids[0], ids[1], ids[2]]]),
        ..Default::default()
    };
    assert!(solvers::solve(&mut problem, &options).is_err());
}
