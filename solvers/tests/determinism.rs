//! Determinism where the parallelism really starts.
//!
//! What the design promises (read from the code, tested exactly):
//! - The evaluator splits the residual blocks into fixed chunks (64 blocks each, independent of
//!   the thread count) and sums the chunk costs in chunk order; the normal equations are formed
//!   per column block; sparse Cholesky runs sequentially below dimension 2000. So a
//!   sparse-Cholesky solve of a problem with more than 128 residual blocks (two chunks or more)
//!   and fewer than 2000 tangent dimensions is **bit-identical for 1, 2 and 4 threads**, and so
//!   is `Problem::evaluate` (cost, residuals, gradient).
//! - The Schur eliminator splits its chunks into one group per thread and adds the groups' partial
//!   sums in group order: **bit-identical across repeated runs at one thread count**, equal to
//!   rounding (not bit-for-bit) across thread counts.
//! - Above dimension 2000, faer's sparse Cholesky runs in parallel: again bit-identical across
//!   repeated runs at one thread count, equal to rounding across thread counts.
//!
//! A witness cost function proves that the evaluations really ran on more than one thread.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use factorgraph::loss::HuberLoss;
use factorgraph::{
    AutoDiffCostFunction, CostFunction, CostFunctor, Jacobians, LossFunction, ParameterBlockId,
    Problem, Scalar,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::{DoglegKind, LinearSolverKind, Options, Summary, TrustRegionStrategy};

/// A mildly nonlinear edge between two 3-D blocks:
/// `r = x_j − x_i − d + 0.2 sin(x_i) ⊙ (1 + x_j²)·0.1` (elementwise).
struct Edge {
    d: [f64; 3],
}
impl CostFunctor for Edge {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[3, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        for k in 0..3 {
            let (xi, xj) = (p[0][k], p[1][k]);
            r[k] = xj - xi - self.d[k] + xi.sin() * 0.2 + xj * xj * 0.01;
        }
        true
    }
}

/// Records which rayon worker evaluated it; the first evaluation of the `wait` block holds its
/// worker until another worker has evaluated something (a liveness wait with a generous
/// deadline, not a timing assertion), so that a serial evaluation cannot pass for a parallel one.
struct Witness {
    target: f64,
    wait: bool,
    state: Arc<WitnessState>,
}

#[derive(Default)]
struct WitnessState {
    /// Bit k set: rayon worker k evaluated a witness.
    workers: AtomicU64,
    /// The waiting block has waited once.
    waited: AtomicBool,
    /// Another worker was seen while waiting.
    saw_concurrency: AtomicBool,
}

impl CostFunction for Witness {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &[3]
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
        let me = rayon::current_thread_index().map_or(63, |k| k.min(62));
        self.state.workers.fetch_or(1 << me, Ordering::SeqCst);
        if self.wait
            && rayon::current_num_threads() > 1
            && !self.state.waited.swap(true, Ordering::SeqCst)
        {
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline {
                if self.state.workers.load(Ordering::SeqCst) & !(1 << me) != 0 {
                    self.state.saw_concurrency.store(true, Ordering::SeqCst);
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        r[0] = p[0][0] + p[0][1] + p[0][2] - self.target;
        if let Some(j) = jacobians {
            if let Some(j0) = j[0].as_deref_mut() {
                j0.copy_from_slice(&[1.0, 1.0, 1.0]);
            }
        }
        true
    }
}

struct Grid {
    problem: Problem,
    blocks: Vec<ParameterBlockId>,
    witness: Arc<WitnessState>,
}

/// A `w × h` grid of 3-D blocks, edges to the right and down neighbours (some with a Huber
/// loss), a weak witness residual on every block (the first one waits for company); random start.
fn grid(w: usize, h: usize, seed: u64) -> Grid {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut problem = Problem::new();
    let blocks: Vec<_> = (0..w * h)
        .map(|_| {
            let v: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            problem.add_parameter_block(&v)
        })
        .collect();
    let witness = Arc::new(WitnessState::default());
    for (k, &b) in blocks.iter().enumerate() {
        problem
            .add_residual_block(
                Witness {
                    target: rng.random_range(-1.0..1.0),
                    wait: k == 0,
                    state: Arc::clone(&witness),
                },
                None,
                &[b],
            )
            .unwrap();
    }
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            for j in [(x + 1 < w).then(|| i + 1), (y + 1 < h).then(|| i + w)]
                .into_iter()
                .flatten()
            {
                let d: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.5..0.5));
                let loss: Option<Box<dyn LossFunction>> = if rng.random_range(0..4) == 0 {
                    Some(Box::new(HuberLoss::new(0.3)))
                } else {
                    None
                };
                problem
                    .add_residual_block(
                        AutoDiffCostFunction::<_, 6>::new(Edge { d }),
                        loss,
                        &[blocks[i], blocks[j]],
                    )
                    .unwrap();
            }
        }
    }
    problem.set_constant(blocks[w * h - 1]).unwrap();
    Grid {
        problem,
        blocks,
        witness,
    }
}

/// Every block's values, in block order.
fn values(problem: &Problem, blocks: &[ParameterBlockId]) -> Vec<f64> {
    blocks
        .iter()
        .flat_map(|&b| problem.parameter_values(b).unwrap().to_vec())
        .collect()
}

/// The final values, the final cost and every iteration's cost, as bits.
fn fingerprint(problem: &Problem, blocks: &[ParameterBlockId], summary: &Summary) -> Vec<u64> {
    values(problem, blocks)
        .iter()
        .chain([summary.final_cost].iter())
        .chain(summary.iterations.iter().map(|it| &it.cost))
        .map(|v| v.to_bits())
        .collect()
}

struct Run {
    fingerprint: Vec<u64>,
    values: Vec<f64>,
    summary: Summary,
    saw_concurrency: bool,
}

fn run_grid(w: usize, h: usize, options: &Options) -> Run {
    let mut g = grid(w, h, 17);
    let summary = solvers::solve(&mut g.problem, options).unwrap();
    Run {
        fingerprint: fingerprint(&g.problem, &g.blocks, &summary),
        values: values(&g.problem, &g.blocks),
        summary,
        saw_concurrency: g.witness.saw_concurrency.load(Ordering::SeqCst),
    }
}

fn assert_solved(run: &Run, what: &str) {
    assert!(
        run.summary.is_solution_usable() && run.summary.num_successful_steps >= 2,
        "{what}\n{}",
        run.summary.full_report()
    );
    assert!(
        run.summary.final_cost < 0.5 * run.summary.initial_cost,
        "{what}"
    );
}

fn assert_close(a: &[f64], b: &[f64], tolerance: f64, what: &str) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!(
            (x - y).abs() <= tolerance * (1.0 + y.abs()),
            "{what}: {x} vs {y}"
        );
    }
}

#[test]
fn sparse_cholesky_solve_is_bit_identical_for_one_two_and_four_threads() {
    // 20 × 20 blocks of size 3: 1197 tangent dimensions (< 2000, sequential factorisation),
    // 400 + 760 = 1160 residual blocks: 18 evaluator chunks.
    for (strategy, dogleg_kind) in [
        (
            TrustRegionStrategy::LevenbergMarquardt,
            DoglegKind::Traditional,
        ),
        (TrustRegionStrategy::Dogleg, DoglegKind::Subspace),
    ] {
        let options = |num_threads| Options {
            trust_region_strategy: strategy,
            dogleg_kind,
            linear_solver: LinearSolverKind::SparseNormalCholesky,
            max_iterations: 8,
            num_threads,
            ..Default::default()
        };
        let one = run_grid(20, 20, &options(1));
        assert_solved(&one, "1 thread");
        assert!(one.summary.num_residual_blocks > 2 * 64);
        for threads in [2, 4, 4] {
            let other = run_grid(20, 20, &options(threads));
            assert!(
                other.saw_concurrency,
                "{threads} threads: the evaluation never ran on two workers at once"
            );
            assert_eq!(
                other.fingerprint, one.fingerprint,
                "{strategy:?}: {threads} threads differ from 1 thread"
            );
        }
    }
}

/// Cameras `[t(3), s, k]` and points (3), the toy projection of `schur.rs`.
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

/// 12 cameras, 600 points each seen by 3–5 cameras (2400 residual blocks, 38 evaluator
/// chunks, 600 Schur chunks split into one group per thread); observations from a perturbed
/// truth so that the problem has a clear minimum.
fn bundle(seed: u64) -> (Problem, Vec<ParameterBlockId>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut problem = Problem::new();
    let truth_cameras: Vec<[f64; 5]> = (0..12)
        .map(|_| {
            std::array::from_fn(|k| {
                if k == 3 {
                    1.0 + rng.random_range(-0.1..0.1)
                } else {
                    rng.random_range(-0.5..0.5)
                }
            })
        })
        .collect();
    let cameras: Vec<_> = truth_cameras
        .iter()
        .map(|c| {
            let v: Vec<f64> = c
                .iter()
                .map(|x| x + 0.02 * rng.random_range(-1.0..1.0))
                .collect();
            problem.add_parameter_block(&v)
        })
        .collect();
    let mut blocks = cameras.clone();
    for k in 0..600 {
        let truth: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let start: Vec<f64> = truth
            .iter()
            .map(|x| x + 0.05 * rng.random_range(-1.0..1.0))
            .collect();
        let p = problem.add_parameter_block(&start);
        blocks.push(p);
        let first = rng.random_range(0..12);
        for j in 0..(3 + k % 3) {
            let c = (first + 5 * j) % 12;
            let mut r = [0.0; 2];
            Toy { observed: [0.0; 2] }.evaluate::<f64>(&[&truth_cameras[c], &truth], &mut r);
            let observed = [
                r[0] + 0.01 * rng.random_range(-1.0..1.0),
                r[1] + 0.01 * rng.random_range(-1.0..1.0),
            ];
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 8>::new(Toy { observed }),
                    None,
                    &[cameras[c], p],
                )
                .unwrap();
        }
    }
    problem.set_constant(cameras[0]).unwrap();
    (problem, blocks)
}

#[test]
fn schur_solves_are_bit_identical_at_one_thread_count_and_agree_across_counts() {
    for linear_solver in [
        LinearSolverKind::DenseSchur,
        LinearSolverKind::SparseSchur,
        LinearSolverKind::IterativeSchur,
    ] {
        let solve = |num_threads| {
            let (mut problem, blocks) = bundle(3);
            let summary = solvers::solve(
                &mut problem,
                &Options {
                    linear_solver,
                    num_threads,
                    max_iterations: 6,
                    eta: 1e-12,
                    max_linear_solver_iterations: 2000,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(
                summary.num_successful_steps >= 2
                    && summary.final_cost < 0.5 * summary.initial_cost,
                "{linear_solver:?} {num_threads} threads\n{}",
                summary.full_report()
            );
            assert_eq!(summary.num_eliminated_blocks, 600);
            (
                fingerprint(&problem, &blocks, &summary),
                values(&problem, &blocks),
            )
        };
        let mut by_threads = Vec::new();
        for num_threads in [1, 2, 4] {
            let (first, first_values) = solve(num_threads);
            let (again, _) = solve(num_threads);
            assert_eq!(
                first, again,
                "{linear_solver:?}: two runs at {num_threads} threads differ"
            );
            by_threads.push(first_values);
        }
        let tolerance = if linear_solver == LinearSolverKind::IterativeSchur {
            1e-7
        } else {
            1e-9
        };
        for other in &by_threads[1..] {
            assert_close(
                other,
                &by_threads[0],
                tolerance,
                &format!("{linear_solver:?} across thread counts"),
            );
        }
    }
}

#[test]
fn parallel_sparse_cholesky_is_bit_identical_at_one_thread_count() {
    // 25 × 28 blocks of size 3: 2097 tangent dimensions, above the parallel-factorisation
    // threshold of 2000.
    let options = |num_threads| Options {
        linear_solver: LinearSolverKind::SparseNormalCholesky,
        max_iterations: 5,
        num_threads,
        ..Default::default()
    };
    let reference = run_grid(25, 28, &options(1));
    assert_solved(&reference, "1 thread");
    for threads in [2, 4] {
        let first = run_grid(25, 28, &options(threads));
        let again = run_grid(25, 28, &options(threads));
        assert_solved(&first, "parallel");
        assert_eq!(
            first.fingerprint, again.fingerprint,
            "two runs at {threads} threads differ"
        );
        assert_close(
            &first.values,
            &reference.values,
            1e-9,
            &format!("{threads} threads vs 1"),
        );
    }
}

#[test]
fn problem_evaluate_is_bit_identical_for_one_two_and_four_threads() {
    use factorgraph::EvaluateOptions;
    let g = grid(20, 20, 5);
    let evaluate = |num_threads| {
        let e = g
            .problem
            .evaluate(&EvaluateOptions {
                apply_loss: true,
                residuals: true,
                gradient: true,
                jacobian: false,
                num_threads,
            })
            .unwrap();
        let mut bits = vec![e.cost.to_bits()];
        bits.extend(e.residuals.iter().chain(&e.gradient).map(|v| v.to_bits()));
        bits
    };
    let one = evaluate(1);
    assert!(one.len() > 2000);
    for threads in [2, 4] {
        assert_eq!(evaluate(threads), one, "{threads} threads differ from 1");
    }
}
