//! End-to-end behaviour of the trust-region solver on small problems with known answers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use factorgraph::loss::{CauchyLoss, HuberLoss};
use factorgraph::{
    AutoDiffCostFunction, CostFunction, CostFunctor, Jacobians, LossFunction, Problem,
    ProblemError, Scalar,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use solvers::{
    CallbackAction, DoglegKind, IterationSummary, LinearSolverKind, Options, SolveError,
    Termination, TrustRegionStrategy,
};

/// r = y − exp(m x + c).
struct Exponential {
    x: f64,
    y: f64,
}
impl CostFunctor for Exponential {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = -(p[0][0] * self.x + p[1][0]).exp() + self.y;
        true
    }
}

/// r = y − (a x + b), block [a, b].
struct Line {
    x: f64,
    y: f64,
}
impl CostFunctor for Line {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[2];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = -(p[0][0] * self.x + p[0][1]) + self.y;
        true
    }
}

fn all_solver_options() -> Vec<Options> {
    let mut out = Vec::new();
    for (strategy, dogleg_kind) in [
        (
            TrustRegionStrategy::LevenbergMarquardt,
            DoglegKind::Traditional,
        ),
        (TrustRegionStrategy::Dogleg, DoglegKind::Traditional),
        (TrustRegionStrategy::Dogleg, DoglegKind::Subspace),
    ] {
        for linear_solver in [
            LinearSolverKind::DenseQr,
            LinearSolverKind::DenseNormalCholesky,
            LinearSolverKind::SparseNormalCholesky,
        ] {
            out.push(Options {
                trust_region_strategy: strategy,
                dogleg_kind,
                linear_solver,
                ..Default::default()
            });
        }
    }
    out
}

#[test]
fn curve_fit_recovers_known_parameters_with_every_solver() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let noise = Normal::new(0.0, 0.01).unwrap();
    let data: Vec<(f64, f64)> = (0..60)
        .map(|i| {
            let x = i as f64 / 12.0;
            (x, (0.3 * x + 0.1f64).exp() + noise.sample(&mut rng))
        })
        .collect();
    for options in all_solver_options() {
        let mut problem = Problem::new();
        let m = problem.add_parameter_block(&[0.0]);
        let c = problem.add_parameter_block(&[0.0]);
        for &(x, y) in &data {
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 2>::new(Exponential { x, y }),
                    None,
                    &[m, c],
                )
                .unwrap();
        }
        let summary = solvers::solve(&mut problem, &options).unwrap();
        assert_eq!(
            summary.termination,
            Termination::Convergence,
            "{}",
            summary.full_report()
        );
        let (m, c) = (
            problem.parameter_values(m).unwrap()[0],
            problem.parameter_values(c).unwrap()[0],
        );
        assert!(
            (m - 0.3).abs() < 2e-3 && (c - 0.1).abs() < 5e-3,
            "{options:?}: m {m} c {c}"
        );
    }
}

fn line_fit(loss: Option<fn() -> Box<dyn LossFunction>>) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let mut problem = Problem::new();
    let ab = problem.add_parameter_block(&[0.0, 0.0]);
    for i in 0..100 {
        let x = i as f64 / 10.0;
        // 30 % gross outliers, all on one side, so that least squares is pulled away.
        let y = if i % 10 < 3 {
            2.0 * x + 1.0 + 20.0 + 10.0 * rng.random::<f64>()
        } else {
            2.0 * x + 1.0 + noise.sample(&mut rng)
        };
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 2>::new(Line { x, y }),
                loss.map(|f| f()),
                &[ab],
            )
            .unwrap();
    }
    solvers::solve(&mut problem, &Options::default()).unwrap();
    let v = problem.parameter_values(ab).unwrap();
    (v[0], v[1])
}

#[test]
fn robust_losses_reject_thirty_percent_outliers() {
    let (a, b) = line_fit(None);
    assert!(
        (b - 1.0).abs() > 3.0,
        "plain least squares should be pulled off: a {a} b {b}"
    );
    for loss in [
        (|| Box::new(HuberLoss::new(0.1)) as Box<dyn LossFunction>)
            as fn() -> Box<dyn LossFunction>,
        || Box::new(CauchyLoss::new(0.1)) as Box<dyn LossFunction>,
    ] {
        let (a, b) = line_fit(Some(loss));
        assert!(
            (a - 2.0).abs() < 0.05 && (b - 1.0).abs() < 0.3,
            "robust fit: a {a} b {b}"
        );
    }
}

/// r = [x + y − 2]: rank-deficient (one equation, two unknowns).
struct SumIsTwo;
impl CostFunctor for SumIsTwo {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[2];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = p[0][0] + p[0][1] - 2.0;
        true
    }
}

#[test]
fn rank_deficient_problem_terminates_sensibly() {
    for options in all_solver_options() {
        let mut problem = Problem::new();
        let x = problem.add_parameter_block(&[5.0, -1.0]);
        problem
            .add_residual_block(AutoDiffCostFunction::<_, 2>::new(SumIsTwo), None, &[x])
            .unwrap();
        let summary = solvers::solve(&mut problem, &options).unwrap();
        assert!(
            summary.is_solution_usable(),
            "{options:?}\n{}",
            summary.full_report()
        );
        let v = problem.parameter_values(x).unwrap();
        assert!((v[0] + v[1] - 2.0).abs() < 1e-6, "{options:?}: {v:?}");
        assert!(v.iter().all(|x| x.is_finite()));
    }
}

/// r = 1/x − 1/2 (minimum at x = 2), reported as not evaluable for x ≤ 0.
struct Reciprocal {
    calls_failed: Arc<AtomicUsize>,
}
impl CostFunction for Reciprocal {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &[1]
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
        let x = p[0][0];
        if x <= 0.0 {
            self.calls_failed.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        r[0] = 1.0 / x - 0.5;
        if let Some(j) = jacobians {
            if let Some(j0) = j[0].as_deref_mut() {
                j0[0] = -1.0 / (x * x);
            }
        }
        true
    }
}

#[test]
fn failing_cost_function_rejects_steps_without_aborting() {
    let failed = Arc::new(AtomicUsize::new(0));
    let mut problem = Problem::new();
    // From x = 5 the Gauss-Newton step (−7.5) overshoots into x < 0.
    let x = problem.add_parameter_block(&[5.0]);
    problem
        .add_residual_block(
            Reciprocal {
                calls_failed: Arc::clone(&failed),
            },
            None,
            &[x],
        )
        .unwrap();
    let summary = solvers::solve(&mut problem, &Options::default()).unwrap();
    assert!(
        failed.load(Ordering::Relaxed) > 0,
        "the test should provoke invalid steps"
    );
    assert!(summary.num_invalid_steps > 0);
    assert_eq!(
        summary.termination,
        Termination::Convergence,
        "{}",
        summary.full_report()
    );
    assert!((problem.parameter_values(x).unwrap()[0] - 2.0).abs() < 1e-6);
}

#[test]
fn nan_initial_values_and_size_mismatches_are_typed_errors() {
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[f64::NAN, 1.0]);
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 2>::new(SumIsTwo), None, &[x])
        .unwrap();
    match solvers::solve(&mut problem, &Options::default()) {
        Err(SolveError::Problem(ProblemError::NonFiniteValue { block, index })) => {
            assert_eq!(block, x);
            assert_eq!(index, 0);
        }
        other => panic!("expected NonFiniteValue, got {other:?}"),
    }
    let y = problem.add_parameter_block(&[1.0, 2.0, 3.0]);
    assert!(matches!(
        problem.add_residual_block(AutoDiffCostFunction::<_, 2>::new(SumIsTwo), None, &[y]),
        Err(ProblemError::WrongBlockSize {
            index: 0,
            expected: 2,
            actual: 3
        })
    ));
    assert!(matches!(
        problem.add_residual_block(AutoDiffCostFunction::<_, 2>::new(SumIsTwo), None, &[x, y]),
        Err(ProblemError::WrongNumberOfBlocks {
            expected: 1,
            actual: 2
        })
    ));
    let options = Options {
        max_iterations: 10,
        initial_trust_region_radius: -1.0,
        ..Default::default()
    };
    assert!(matches!(
        options.validate(),
        Err(SolveError::InvalidOption(_))
    ));
}

/// Random small problem: r_k = A_k [x_a; x_b] − b_k + 0.1 sin(x_a0) (mildly nonlinear).
struct RandomResidual {
    a: [[f64; 5]; 3],
    b: [f64; 3],
}
impl CostFunctor for RandomResidual {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[2, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let x = [p[0][0], p[0][1], p[1][0], p[1][1], p[1][2]];
        for i in 0..3 {
            let mut s = T::from_f64(-self.b[i]) + x[0].sin() * 0.1;
            for j in 0..5 {
                s += x[j] * self.a[i][j];
            }
            r[i] = s;
        }
        true
    }
}

fn random_problem(seed: u64) -> (Problem, Vec<factorgraph::ParameterBlockId>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut problem = Problem::new();
    let blocks: Vec<_> = (0..6)
        .map(|k| {
            let size = if k % 2 == 0 { 2 } else { 3 };
            let v: Vec<f64> = (0..size).map(|_| rng.random_range(-1.0..1.0)).collect();
            problem.add_parameter_block(&v)
        })
        .collect();
    for _ in 0..12 {
        let i = 2 * rng.random_range(0..3);
        let j = 2 * rng.random_range(0..3) + 1;
        let mut a = [[0.0; 5]; 3];
        for row in &mut a {
            for v in row.iter_mut() {
                *v = rng.random_range(-1.0..1.0);
            }
        }
        let b = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ];
        let loss: Option<Box<dyn LossFunction>> = if rng.random::<bool>() {
            Some(Box::new(HuberLoss::new(0.5)))
        } else {
            None
        };
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 5>::new(RandomResidual { a, b }),
                loss,
                &[blocks[i], blocks[j]],
            )
            .unwrap();
    }
    problem.set_constant(blocks[5]).unwrap();
    (problem, blocks)
}

#[test]
fn sparse_and_dense_linear_solvers_take_the_same_step() {
    for seed in 0..5 {
        let mut states = Vec::new();
        for linear_solver in [
            LinearSolverKind::DenseQr,
            LinearSolverKind::DenseNormalCholesky,
            LinearSolverKind::SparseNormalCholesky,
        ] {
            let (mut problem, _) = random_problem(seed);
            let options = Options {
                linear_solver,
                max_iterations: 1,
                initial_trust_region_radius: 1.0,
                ..Default::default()
            };
            let start = problem.state().to_vec();
            let summary = solvers::solve(&mut problem, &options).unwrap();
            // The step succeeded and moved the state: solvers that all rejected it would agree.
            assert_eq!(summary.num_successful_steps, 1, "{}", summary.full_report());
            assert!(summary.final_cost < summary.initial_cost);
            let moved = problem
                .state()
                .iter()
                .zip(&start)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(moved > 1e-3, "seed {seed}: moved by {moved:e}");
            states.push(problem.state().to_vec());
        }
        for s in &states[1..] {
            for (a, b) in s.iter().zip(&states[0]) {
                assert!(
                    (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                    "seed {seed}: {a} vs {b}"
                );
            }
        }
    }
}

/// A smoke test only: 12 residual blocks make one evaluator chunk, so both runs execute the same
/// serial code. `tests/determinism.rs` tests determinism where the parallelism starts.
#[test]
fn results_are_identical_for_one_and_two_threads() {
    let run = |threads| {
        let (mut problem, _) = random_problem(42);
        let options = Options {
            num_threads: threads,
            ..Default::default()
        };
        let summary = solvers::solve(&mut problem, &options).unwrap();
        (problem.state().to_vec(), summary.final_cost)
    };
    let (a, ca) = run(1);
    let (b, cb) = run(2);
    assert_eq!(ca.to_bits(), cb.to_bits());
    assert_eq!(a, b);
}

#[test]
fn callback_can_stop_early_and_sees_every_iteration() {
    let (mut problem, _) = random_problem(7);
    let mut seen = Vec::new();
    let mut callback = |it: &IterationSummary| {
        seen.push(it.iteration);
        if it.iteration == 2 {
            CallbackAction::Terminate
        } else {
            CallbackAction::Continue
        }
    };
    let summary = solvers::solve_with_callbacks(
        &mut problem,
        &Options {
            function_tolerance: 0.0,
            gradient_tolerance: 0.0,
            parameter_tolerance: 0.0,
            ..Default::default()
        },
        &mut [&mut callback],
    )
    .unwrap();
    assert_eq!(summary.termination, Termination::UserSuccess);
    assert_eq!(seen, vec![0, 1, 2]);
}

/// r = x − 3 with x bounded above by 1.
#[test]
fn bounds_are_respected_and_converge_to_the_active_bound() {
    struct Target;
    impl CostFunctor for Target {
        const NUM_RESIDUALS: usize = 2;
        const PARAMETER_SIZES: &'static [usize] = &[2];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            r[0] = p[0][0] - 3.0;
            r[1] = p[0][1] + 2.0;
            true
        }
    }
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[0.0, 0.0]);
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 2>::new(Target), None, &[x])
        .unwrap();
    problem.set_upper_bound(x, 0, 1.0).unwrap();
    problem.set_lower_bound(x, 1, -5.0).unwrap();
    let summary = solvers::solve(&mut problem, &Options::default()).unwrap();
    let v = problem.parameter_values(x).unwrap();
    assert!(
        (v[0] - 1.0).abs() < 1e-9,
        "{v:?}\n{}",
        summary.full_report()
    );
    assert!((v[1] + 2.0).abs() < 1e-6, "{v:?}");
    assert_eq!(summary.termination, Termination::Convergence);
    assert!((summary.final_cost - 2.0).abs() < 1e-8);
}

#[test]
fn summary_reports_are_complete() {
    let (mut problem, _) = random_problem(3);
    let summary = solvers::solve(
        &mut problem,
        &Options {
            num_threads: 2,
            ..Default::default()
        },
    )
    .unwrap();
    let report = summary.full_report();
    for needle in [
        "Parameter blocks",
        "Residuals",
        "sparse-cholesky",
        "Threads                       2",
        "Initial",
        "Final",
        "Termination",
    ] {
        assert!(report.contains(needle), "missing {needle} in\n{report}");
    }
    assert!(summary.iterations.len() >= 2);
    assert!(summary.final_cost <= summary.initial_cost);
    let json = serde_json::to_string(&summary).unwrap();
    assert!(json.contains("\"final_cost\""));
    assert!(format!("{summary}").contains("termination"));
}
