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

/// The state after `step` with every Schur solver at 1 and 2 threads equals `reference` (1e-9
/// relative; 1e-7 for the iterative solver, run to `eta = 1e-14` within `max_iterations` CG
/// iterations).
fn assert_schur_steps_match(
    step: &dyn Fn(&Options) -> Vec<f64>,
    reference: &[f64],
    max_iterations: usize,
    label: &str,
) {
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
                max_linear_solver_iterations: max_iterations,
                ..Default::default()
            });
            let tolerance = if linear_solver == LinearSolverKind::IterativeSchur {
                1e-7
            } else {
                1e-9
            };
            for (a, b) in state.iter().zip(reference) {
                assert!(
                    (a - b).abs() <= tolerance * (1.0 + b.abs()),
                    "{linear_solver:?} {num_threads} threads {label}: {a} vs {b}"
                );
            }
        }
    }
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
                let start = problem.snapshot().values().to_vec();
                let summary = solvers::solve(&mut problem, &options).unwrap();
                let state = problem.snapshot().values().to_vec();
                assert_step_taken(&summary, &start, &state);
                state
            };
            let reference = step(&Options {
                linear_solver: LinearSolverKind::DenseQr,
                ..Default::default()
            });
            assert_schur_steps_match(&step, &reference, 1000, &format!("seed {seed}"));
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
    let start = s.problem.snapshot().values().to_vec();
    let summary = solvers::solve(&mut s.problem, &options).unwrap();
    assert_eq!(summary.iterations.len(), 2, "{}", summary.full_report());
    let state = s.problem.snapshot().values().to_vec();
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

/// A VINS-window-shaped problem: poses `[p, q_xyzw]` on SE(3) (tangent 6), 9-D speed and
/// biases, a 1-D time offset and 1-D inverse depths, so the Schur kernels run with e = 1 and
/// mixed f-block sizes 6, 9 and 1. Residuals: `(pose_i, pose_j, depth, time offset)`
/// point-transfer terms and `(pose_i, speed_bias_i, pose_j, speed_bias_j)` relative terms.
mod window {
    use factorgraph::manifold::Se3Manifold;
    use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rotate<T: Scalar>(x: &[T], v: [T; 3]) -> [T; 3] {
        // q = x[3..7] (xyzw); v + 2w (u × v) + 2 u × (u × v).
        let (u, w) = ([x[3], x[4], x[5]], x[6]);
        let c = |a: [T; 3], b: [T; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = c(u, v);
        let t = [t[0] * 2.0, t[1] * 2.0, t[2] * 2.0];
        let s = c(u, t);
        [
            v[0] + t[0] * w + s[0],
            v[1] + t[1] * w + s[1],
            v[2] + t[2] * w + s[2],
        ]
    }

    struct Transfer {
        bearing: [f64; 3],
        observed: [f64; 2],
    }
    impl CostFunctor for Transfer {
        const NUM_RESIDUALS: usize = 2;
        const PARAMETER_SIZES: &'static [usize] = &[7, 7, 1, 1];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            let (xi, xj, rho, td) = (p[0], p[1], p[2][0], p[3][0]);
            let b = self.bearing.map(T::from_f64);
            let local = [(b[0] + td) / rho, b[1] / rho, b[2] / rho];
            let w = rotate(xi, local);
            let d = [
                w[0] + xi[0] - xj[0],
                w[1] + xi[1] - xj[1],
                w[2] + xi[2] - xj[2],
            ];
            let inv = [xj[0], xj[1], xj[2], -xj[3], -xj[4], -xj[5], xj[6]];
            let c = rotate(&inv, d);
            r[0] = c[0] / c[2] - self.observed[0];
            r[1] = c[1] / c[2] - self.observed[1];
            true
        }
    }

    struct Relative;
    impl CostFunctor for Relative {
        const NUM_RESIDUALS: usize = 12;
        const PARAMETER_SIZES: &'static [usize] = &[7, 9, 7, 9];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            let (xi, si, xj, sj) = (p[0], p[1], p[2], p[3]);
            for k in 0..3 {
                r[k] = xj[k] - xi[k] - si[k] * 0.1;
                r[3 + k] = (xj[3 + k] - xi[3 + k]) * 2.0;
                r[6 + k] = sj[k] - si[k];
                r[9 + k] = (sj[3 + k] - si[3 + k]) + (sj[6 + k] - si[6 + k]) * 0.5;
            }
            true
        }
    }

    struct Prior {
        values: Vec<f64>,
    }
    impl CostFunctor for Prior {
        const NUM_RESIDUALS: usize = 16;
        const PARAMETER_SIZES: &'static [usize] = &[7, 9];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            for k in 0..7 {
                r[k] = (p[0][k] - self.values[k]) * 10.0;
            }
            for k in 0..9 {
                r[7 + k] = p[1][k] - self.values[7 + k];
            }
            true
        }
    }

    pub fn problem(seed: u64) -> Problem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut problem = Problem::new();
        let frames = 6;
        let mut poses = Vec::new();
        let mut speed_biases = Vec::new();
        for k in 0..frames {
            let half = 0.02 * k as f64 + rng.random_range(-0.01..0.01);
            let x = [
                0.3 * k as f64,
                rng.random_range(-0.05..0.05),
                0.0,
                0.0,
                half.sin(),
                0.0,
                half.cos(),
            ];
            poses.push(
                problem
                    .add_parameter_block_on(&x, Se3Manifold::decoupled())
                    .unwrap(),
            );
            let s: Vec<f64> = (0..9).map(|_| rng.random_range(-0.1..0.1)).collect();
            speed_biases.push(problem.add_parameter_block(&s));
        }
        let time_offset = problem.add_parameter_block(&[0.002]);
        let mut values = problem.parameter_values(poses[0]).unwrap().to_vec();
        values.extend(problem.parameter_values(speed_biases[0]).unwrap());
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 16>::new(Prior { values }),
                None,
                &[poses[0], speed_biases[0]],
            )
            .unwrap();
        for k in 0..frames - 1 {
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 32>::new(Relative),
                    None,
                    &[poses[k], speed_biases[k], poses[k + 1], speed_biases[k + 1]],
                )
                .unwrap();
        }
        for l in 0..40 {
            let anchor = l % 3;
            let depth: f64 = rng.random_range(3.0..8.0);
            let rho = problem.add_parameter_block(&[1.0 / depth]);
            let bearing = [
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                1.0,
            ];
            for j in anchor + 1..(anchor + 2 + l % 4).min(frames) {
                let observed = [rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)];
                problem
                    .add_residual_block(
                        AutoDiffCostFunction::<_, 16>::new(Transfer { bearing, observed }),
                        None,
                        &[poses[anchor], poses[j], rho, time_offset],
                    )
                    .unwrap();
            }
        }
        problem
    }
}

#[test]
fn mixed_size_schur_kernels_of_a_vins_window_match_dense_qr() {
    for seed in 0..2 {
        let step = |options: &Options| {
            let mut problem = window::problem(seed);
            let options = Options {
                max_iterations: 1,
                initial_trust_region_radius: 1e-2,
                ..options.clone()
            };
            solvers::solve(&mut problem, &options).unwrap();
            problem.snapshot().values().to_vec()
        };
        let reference = step(&Options {
            linear_solver: LinearSolverKind::DenseQr,
            ..Default::default()
        });
        let start = window::problem(seed).snapshot().values().to_vec();
        assert!(
            reference.iter().zip(&start).any(|(a, b)| a != b),
            "seed {seed}: the reference step was not taken"
        );
        assert_schur_steps_match(&step, &reference, 2000, &format!("seed {seed}"));
    }
}
