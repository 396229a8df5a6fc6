//! Every Schur solver's step equals the dense normal-equations step on random small
//! bundle-adjustment-like problems (points eliminated), with and without constant blocks and
//! robust losses; and every strategy × linear solver solves the same problem.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::loss::CauchyLoss;
use factorgraph::{
    AutoDiffCostFunction, CostFunctor, LossFunction, ParameterBlockId, Problem, Scalar,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::{
    DoglegKind, LinearSolverKind, Options, Preconditioner, Termination, TrustRegionStrategy,
};

/// A toy "projection": camera c = [t(3), s, k] (5), point p (3):
/// r = s · (p.xy + t.xy) / (1 + 0.1 (p.z + t.z)²) + k·p.x·0.01 − observed.
struct Toy {
    observed: [f64; 2],
}
impl CostFunctor for Toy {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[5, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (c, x) = (p[0], p[1]);
        let z = x[2] + c[2];
        let denom = z * z * 0.1 + 1.0;
        r[0] = c[3] * (x[0] + c[0]) / denom + c[4] * x[0] * 0.01 - self.observed[0];
        r[1] = c[3] * (x[1] + c[1]) / denom - self.observed[1];
        true
    }
}

/// The same with a 9-parameter camera (the BAL block size, exercising the fixed-size 3×9
/// kernels): c = [t(3), s, k, a(4)].
struct Toy9 {
    observed: [f64; 2],
}
impl CostFunctor for Toy9 {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[9, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (c, x) = (p[0], p[1]);
        let z = x[2] + c[2];
        let denom = z * z * 0.1 + 1.0;
        r[0] = c[3] * (x[0] + c[0]) / denom + c[4] * x[0] * 0.01 + c[5] * 0.1 + c[6] * x[1] * 0.05
            - self.observed[0];
        r[1] = c[3] * (x[1] + c[1]) / denom + c[7] * 0.1 + c[8] * x[0] * x[1] * 0.05
            - self.observed[1];
        true
    }
}

/// Cameras of size 9, points of size 3, each observation one row of two cells.
fn scene9(seed: u64, with_constant: bool) -> Problem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut problem = Problem::new();
    let cameras: Vec<_> = (0..4)
        .map(|_| {
            let v: Vec<f64> = (0..9)
                .map(|k| {
                    if k == 3 {
                        1.0 + rng.random_range(-0.1..0.1)
                    } else {
                        rng.random_range(-0.5..0.5)
                    }
                })
                .collect();
            problem.add_parameter_block(&v)
        })
        .collect();
    for k in 0..25 {
        let v: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let p = problem.add_parameter_block(&v);
        for j in 0..(2 + k % 3) {
            let observed = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 12>::new(Toy9 { observed }),
                    None,
                    &[cameras[(k + j) % 4], p],
                )
                .unwrap();
        }
    }
    if with_constant {
        problem.set_constant(cameras[3]).unwrap();
    }
    problem
}

#[test]
fn fixed_size_schur_kernels_match_the_dense_step() {
    for seed in 0..3 {
        for with_constant in [false, true] {
            let step = |options: &Options| {
                let mut problem = scene9(seed, with_constant);
                let options = Options {
                    max_iterations: 1,
                    initial_trust_region_radius: 0.5,
                    ..options.clone()
                };
                let start = problem.state().to_vec();
                let summary = solvers::solve(&mut problem, &options).unwrap();
                let state = problem.state().to_vec();
                assert_step_taken(&summary, &start, &state);
                state
            };
            let reference = step(&Options {
                linear_solver: LinearSolverKind::DenseQr,
                ..Default::default()
            });
            for linear_solver in [
                LinearSolverKind::DenseSchur,
                LinearSolverKind::SparseSchur,
                LinearSolverKind::IterativeSchur,
            ] {
                for num_threads in [1, 2] {
                    let state = step(&Options {
                        linear_solver,
                        num_threads,
                        eta: 1e-14,
                        max_linear_solver_iterations: 1000,
                        ..Default::default()
                    });
                    let tolerance = if linear_solver == LinearSolverKind::IterativeSchur {
                        1e-7
                    } else {
                        1e-9
                    };
                    for (a, b) in state.iter().zip(&reference) {
                        assert!(
                            (a - b).abs() <= tolerance * (1.0 + b.abs()),
                            "{linear_solver:?} seed {seed}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }
}

/// A prior tying two cameras (a row without an eliminated block).
struct CameraLink;
impl CostFunctor for CameraLink {
    const NUM_RESIDUALS: usize = 5;
    const PARAMETER_SIZES: &'static [usize] = &[5, 5];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        for i in 0..5 {
            r[i] = (p[0][i] - p[1][i]) * 0.3;
        }
        true
    }
}

struct Scene {
    problem: Problem,
    cameras: Vec<ParameterBlockId>,
    points: Vec<ParameterBlockId>,
}

fn scene(seed: u64, with_constant: bool, with_loss: bool) -> Scene {
    scene_with(seed, with_constant, with_loss, false)
}

/// With `consistent`, observations come from the true values plus small noise and the start is
/// perturbed from the truth (a problem with one clear minimum).
fn scene_with(seed: u64, with_constant: bool, with_loss: bool, consistent: bool) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut problem = Problem::new();
    let cameras: Vec<_> = (0..5)
        .map(|_| {
            let v: Vec<f64> = (0..5)
                .map(|k| {
                    if k == 3 {
                        1.0 + rng.random_range(-0.1..0.1)
                    } else {
                        rng.random_range(-0.5..0.5)
                    }
                })
                .collect();
            problem.add_parameter_block(&v)
        })
        .collect();
    let points: Vec<_> = (0..30)
        .map(|_| {
            let v: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
            problem.add_parameter_block(&v)
        })
        .collect();
    for (k, &p) in points.iter().enumerate() {
        // Each point seen by 2–4 cameras.
        let n = 2 + k % 3;
        let first = rng.random_range(0..5);
        for j in 0..n {
            let c = cameras[(first + 2 * j) % 5];
            let observed = if consistent {
                let cv = problem.parameter_values(c).unwrap().to_vec();
                let pv = problem.parameter_values(p).unwrap().to_vec();
                let mut r = [0.0; 2];
                Toy { observed: [0.0; 2] }.evaluate::<f64>(&[&cv, &pv], &mut r);
                [
                    r[0] + 0.01 * rng.random_range(-1.0..1.0),
                    r[1] + 0.01 * rng.random_range(-1.0..1.0),
                ]
            } else {
                [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
            };
            let loss: Option<Box<dyn LossFunction>> = if with_loss && rng.random::<bool>() {
                Some(Box::new(CauchyLoss::new(0.5)))
            } else {
                None
            };
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 8>::new(Toy { observed }),
                    loss,
                    &[c, p],
                )
                .unwrap();
        }
    }
    problem
        .add_residual_block(
            AutoDiffCostFunction::<_, 10>::new(CameraLink),
            None,
            &[cameras[0], cameras[1]],
        )
        .unwrap();
    if consistent {
        for &id in cameras.iter().chain(&points) {
            for v in problem.parameter_values_mut(id).unwrap() {
                *v += 0.05 * rng.random_range(-1.0..1.0);
            }
        }
    }
    if with_constant {
        problem.set_constant(cameras[4]).unwrap();
        problem.set_constant(points[3]).unwrap();
    }
    Scene {
        problem,
        cameras,
        points,
    }
}

fn one_step(seed: u64, with_constant: bool, with_loss: bool, options: &Options) -> Vec<f64> {
    let mut s = scene(seed, with_constant, with_loss);
    let options = Options {
        max_iterations: 1,
        initial_trust_region_radius: 0.5,
        ..options.clone()
    };
    let start = s.problem.state().to_vec();
    let summary = solvers::solve(&mut s.problem, &options).unwrap();
    assert_eq!(summary.iterations.len(), 2, "{}", summary.full_report());
    let state = s.problem.state().to_vec();
    assert_step_taken(&summary, &start, &state);
    state
}

/// The one step was computed, accepted and moved the state (so that agreeing solvers cannot
/// agree by all rejecting it).
fn assert_step_taken(summary: &solvers::Summary, start: &[f64], state: &[f64]) {
    assert_eq!(summary.num_successful_steps, 1, "{}", summary.full_report());
    assert!(summary.iterations[1].step_is_successful && summary.final_cost < summary.initial_cost);
    let moved = state
        .iter()
        .zip(start)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(moved > 1e-3, "the state moved by only {moved:e}");
}

#[test]
fn schur_steps_equal_the_dense_step() {
    for seed in 0..4 {
        for (with_constant, with_loss) in
            [(false, false), (true, false), (false, true), (true, true)]
        {
            let reference = one_step(
                seed,
                with_constant,
                with_loss,
                &Options {
                    linear_solver: LinearSolverKind::DenseQr,
                    ..Default::default()
                },
            );
            for linear_solver in [
                LinearSolverKind::DenseSchur,
                LinearSolverKind::SparseSchur,
                LinearSolverKind::IterativeSchur,
            ] {
                let options = Options {
                    linear_solver,
                    // CG to full accuracy for the comparison.
                    eta: 1e-14,
                    max_linear_solver_iterations: 1000,
                    ..Default::default()
                };
                let state = one_step(seed, with_constant, with_loss, &options);
                let tolerance = if linear_solver == LinearSolverKind::IterativeSchur {
                    1e-7
                } else {
                    1e-9
                };
                for (a, b) in state.iter().zip(&reference) {
                    assert!(
                        (a - b).abs() <= tolerance * (1.0 + b.abs()),
                        "{linear_solver:?} seed {seed} constant {with_constant} loss {with_loss}: {a} vs {b}"
                    );
                }
            }
        }
    }
}

#[test]
fn user_given_elimination_groups_are_used_and_checked() {
    let s = scene(9, false, false);
    let groups = vec![s.points.clone(), s.cameras.clone()];
    let mut problem = s.problem;
    let options = Options {
        linear_solver: LinearSolverKind::SparseSchur,
        linear_solver_ordering: Some(groups),
        ..Default::default()
    };
    let summary = solvers::solve(&mut problem, &options).unwrap();
    assert_eq!(summary.num_eliminated_blocks, 30);
    // Eliminating cameras 0 and 1 together is not an independent set (the link touches both).
    let s = scene(9, false, false);
    let bad = vec![vec![s.cameras[0], s.cameras[1]]];
    let mut problem = s.problem;
    let options = Options {
        linear_solver: LinearSolverKind::SparseSchur,
        linear_solver_ordering: Some(bad),
        ..Default::default()
    };
    assert!(solvers::solve(&mut problem, &options).is_err());
}

#[test]
fn every_strategy_and_linear_solver_reaches_the_same_minimum() {
    let mut costs = Vec::new();
    for linear_solver in LinearSolverKind::ALL {
        for (strategy, dogleg_kind) in [
            (
                TrustRegionStrategy::LevenbergMarquardt,
                DoglegKind::Traditional,
            ),
            (TrustRegionStrategy::Dogleg, DoglegKind::Traditional),
            (TrustRegionStrategy::Dogleg, DoglegKind::Subspace),
        ] {
            for preconditioner in [Preconditioner::Jacobi, Preconditioner::SchurJacobi] {
                if preconditioner == Preconditioner::Jacobi
                    && linear_solver != LinearSolverKind::IterativeSchur
                {
                    continue;
                }
                let mut s = scene_with(5, true, false, true);
                let options = Options {
                    linear_solver,
                    trust_region_strategy: strategy,
                    dogleg_kind,
                    preconditioner,
                    max_iterations: 200,
                    function_tolerance: 1e-12,
                    eta: 1e-3,
                    ..Default::default()
                };
                let summary = solvers::solve(&mut s.problem, &options).unwrap();
                assert!(summary.is_solution_usable(), "{}", summary.full_report());
                assert_ne!(summary.termination, Termination::Failure);
                costs.push((
                    format!("{linear_solver:?}/{strategy:?}/{dogleg_kind:?}/{preconditioner:?}"),
                    summary.final_cost,
                ));
            }
        }
    }
    let best = costs.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    for (name, cost) in &costs {
        assert!(
            (cost - best) <= 1e-6 * best.max(1e-12),
            "{name}: {cost} vs best {best}"
        );
    }
}
