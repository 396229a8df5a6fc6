//! Schur-complement linear solves on two shapes of problem, at one thread:
//!
//! - a VINS sliding window: 11 frames (pose `[p, q_xyzw]`, 7 stored / 6 tangent, and 9-D speed
//!   and biases), one camera-to-body extrinsic (7/6) and one camera–IMU time offset (1), 200
//!   inverse-depth landmarks (e = 1) each seen by 3–10 frames through a 2-D projection residual
//!   over `(pose_i, pose_j, extrinsic, depth, time offset)`, 15-D IMU-shaped constraints between
//!   consecutive frames and a prior on the first frame — f-blocks of sizes 6, 9 and 1 mixed;
//! - the real BAL problem `problem-21-11315` (e = 3, f = 9), from `../shared/data/bal` (skipped
//!   when absent).
//!
//! Each is measured as elimination only (`eliminate`: S and the reduced right-hand side), a
//! whole sparse-Schur solve (`sparse_schur`: elimination, sparse Cholesky of S,
//! back-substitution) and a whole iterative-Schur solve (`iterative_schur`: 10 conjugate-gradient
//! iterations on the implicit S with the Schur-Jacobi preconditioner), on the Jacobian at a
//! perturbed state, Jacobi-scaled, with a Levenberg–Marquardt diagonal of radius 1e4.
//!
//! `cargo bench -p solvers --bench schur`
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use factorgraph::manifold::Se3Manifold;
use factorgraph::program::{BlockSparseMatrix, Evaluator};
use factorgraph::{AutoDiffCostFunction, CostFunctor, ParameterBlockId, Problem, Scalar};
use nalgebra::{UnitQuaternion, Vector3};
use solvers::internals::SchurPhases;

mod common;

use common::window::{inverse_transform, pose_at, transform, Relative, DT};

const FRAMES: usize = 11;
const LANDMARKS: usize = 200;

/// A prior on the first pose and its speed and biases (the marginalisation prior's place).
struct FirstPrior {
    pose: [f64; 7],
}

impl CostFunctor for FirstPrior {
    const NUM_RESIDUALS: usize = 15;
    const PARAMETER_SIZES: &'static [usize] = &[7, 9];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        for k in 0..6 {
            r[k] = (p[0][k] - self.pose[k]) * 100.0;
        }
        for k in 0..9 {
            r[6 + k] = (p[1][k] - [3.0, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][k]) * 10.0;
        }
        true
    }
}

/// VINS-Mono's projection with time offset: a landmark at inverse depth `ρ` along the bearing
/// `b` (moving at `v` on the image plane) in anchor camera `i`, observed at `uv` in camera `j`:
/// `p_c_j = T_bcᵀ T_wb_jᵀ T_wb_i T_bc ((b + t_d v) / ρ)`, `r = (p_c_j.xy / p_c_j.z − uv) · 460`.
/// Blocks: pose_i, pose_j, extrinsic `T_bc`, inverse depth, time offset.
struct Projection {
    bearing: [f64; 3],
    velocity: [f64; 2],
    uv: [f64; 2],
}

impl CostFunctor for Projection {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[7, 7, 7, 1, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (xi, xj, ex, rho, td) = (p[0], p[1], p[2], p[3][0], p[4][0]);
        let b = self.bearing.map(T::from_f64);
        let v = self.velocity.map(T::from_f64);
        let ci = [
            (b[0] + td * v[0]) / rho,
            (b[1] + td * v[1]) / rho,
            b[2] / rho,
        ];
        let w = transform(xi, transform(ex, ci));
        let cj = inverse_transform(ex, inverse_transform(xj, w));
        r[0] = (cj[0] / cj[2] - self.uv[0]) * 460.0;
        r[1] = (cj[1] / cj[2] - self.uv[1]) * 460.0;
        true
    }
}

fn stored(q: &UnitQuaternion<f64>, p: &Vector3<f64>) -> [f64; 7] {
    let c = q.coords;
    [p.x, p.y, p.z, c[0], c[1], c[2], c[3]]
}

/// The sliding window described in the module header, at a slightly perturbed state.
fn vins_window() -> Problem {
    let mut problem = Problem::new();
    let truth: Vec<_> = (0..FRAMES).map(|k| pose_at(k as f64)).collect();
    let add_pose = |problem: &mut Problem, x: &[f64; 7]| -> ParameterBlockId {
        problem
            .add_parameter_block_on(x, Se3Manifold::decoupled())
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let mut poses = Vec::new();
    let mut speed_biases = Vec::new();
    for (k, (q, p)) in truth.iter().enumerate() {
        let mut x = stored(q, p);
        x[0] += 0.01 * (k as f64).sin();
        poses.push(add_pose(&mut problem, &x));
        speed_biases
            .push(problem.add_parameter_block(&[3.0, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    }
    let (q_bc, p_bc) = (
        UnitQuaternion::from_euler_angles(-1.57, 0.0, -1.57),
        Vector3::new(0.05, -0.02, 0.01),
    );
    let extrinsic = add_pose(&mut problem, &stored(&q_bc, &p_bc));
    let time_offset = problem.add_parameter_block(&[0.001]);
    let (q0, p0) = truth[0];
    problem
        .add_residual_block(
            AutoDiffCostFunction::<_, 16>::new(FirstPrior {
                pose: stored(&q0, &p0),
            }),
            None,
            &[poses[0], speed_biases[0]],
        )
        .unwrap_or_else(|e| panic!("{e}"));
    for k in 0..FRAMES - 1 {
        let (qi, pi) = truth[k];
        let (_, pj) = truth[k + 1];
        let dp = qi.inverse() * (pj - pi - Vector3::new(3.0, 0.1, 0.1) * DT);
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 32>::new(Relative {
                    dp: [dp.x + 0.01, dp.y, dp.z],
                    dv: [0.0, 0.0, 0.01],
                }),
                None,
                &[poses[k], speed_biases[k], poses[k + 1], speed_biases[k + 1]],
            )
            .unwrap_or_else(|e| panic!("{e}"));
    }
    for l in 0..LANDMARKS {
        // Seen by 3..=10 frames, anchored in the first of them.
        let seen = 3 + l % 8;
        let anchor = l % (FRAMES - seen + 1);
        let (qa, pa) = truth[anchor];
        let camera_a = (qa * q_bc, pa + qa * p_bc);
        let point = camera_a.1
            + camera_a.0
                * Vector3::new(
                    (l as f64 * 0.37).sin() * 2.0,
                    (l as f64 * 0.73).cos(),
                    4.0 + (l % 7) as f64,
                );
        let local = camera_a.0.inverse() * (point - camera_a.1);
        let bearing = local / local.z;
        let depth = local.z;
        let id = problem.add_parameter_block(&[1.0 / depth * 1.05]);
        for j in anchor + 1..anchor + seen {
            let (qj, pj) = truth[j];
            let c = q_bc.inverse() * (qj.inverse() * (point - pj) - p_bc);
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 23>::new(Projection {
                        bearing: [bearing.x, bearing.y, bearing.z],
                        velocity: [0.01, -0.02],
                        uv: [c.x / c.z + 0.001, c.y / c.z - 0.001],
                    }),
                    None,
                    &[poses[anchor], poses[j], extrinsic, id, time_offset],
                )
                .unwrap_or_else(|e| panic!("{e}"));
        }
    }
    problem
}

/// The Schur program's Jacobian at the problem's state, Jacobi-scaled, with `b = −r` and the
/// Levenberg–Marquardt diagonal for radius 1e4; and the number of eliminated blocks.
fn linear_system(problem: &Problem) -> (BlockSparseMatrix, Vec<f64>, Vec<f64>, usize) {
    let options = solvers::Options {
        linear_solver: solvers::LinearSolverKind::SparseSchur,
        ..Default::default()
    };
    let (program, num_e) =
        solvers::internals::build_program(problem, &options).unwrap_or_else(|e| panic!("{e}"));
    let mut evaluator = Evaluator::new(&program);
    let mut residuals = vec![0.0; program.num_residuals()];
    let mut jacobian = program.jacobian_structure().create_matrix();
    let state = factorgraph::program::state(problem).to_vec();
    evaluator
        .evaluate(&program, &state, true, &mut residuals, Some(&mut jacobian))
        .unwrap_or_else(|e| panic!("{e:?}"));
    let mut norms = vec![0.0; jacobian.num_cols()];
    jacobian.squared_column_norms(&mut norms);
    let scale: Vec<f64> = norms.iter().map(|n| 1.0 / (1.0 + n.sqrt())).collect();
    jacobian.scale_columns(&scale);
    jacobian.squared_column_norms(&mut norms);
    let d: Vec<f64> = norms.iter().map(|n| (n.max(1e-6) / 1e4).sqrt()).collect();
    let b: Vec<f64> = residuals.iter().map(|r| -r).collect();
    (jacobian, b, d, num_e)
}

fn bench_system(c: &mut Criterion, name: &str, problem: &Problem) {
    let (jacobian, b, d, num_e) = linear_system(problem);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap_or_else(|e| panic!("{e}"));
    let mut phases = SchurPhases::new(num_e, 1);
    let mut x = vec![0.0; jacobian.num_cols()];
    pool.install(|| phases.solve(&jacobian, &b, &d, &mut x))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut group = c.benchmark_group(format!("schur/{name}"));
    group.bench_function("eliminate", |bench| {
        bench.iter(|| pool.install(|| phases.eliminate(black_box(&jacobian), &b, &d)))
    });
    group.bench_function("sparse_schur", |bench| {
        bench.iter(|| pool.install(|| phases.solve(black_box(&jacobian), &b, &d, &mut x)))
    });
    group.bench_function("iterative_schur", |bench| {
        bench.iter(|| pool.install(|| phases.solve_iterative(black_box(&jacobian), &b, &d, &mut x)))
    });
    group.finish();
}

fn bench_vins_window(c: &mut Criterion) {
    faer::set_global_parallelism(faer::Par::Seq);
    let problem = vins_window();
    eprintln!(
        "vins window: {} parameter blocks, {} residual blocks",
        problem.num_parameter_blocks(),
        problem.num_residual_blocks()
    );
    bench_system(c, "vins_window", &problem);
}

fn bench_bal(c: &mut Criterion) {
    faer::set_global_parallelism(faer::Par::Seq);
    if !factorgraph::testing::shared_data_available() {
        eprintln!("schur/problem-21-11315: needs ../shared/data");
        return;
    }
    let path = factorgraph::testing::shared_data("bal/problem-21-11315-pre.txt");
    let bal = factors::bal::read_bal(&path).unwrap_or_else(|e| panic!("{e}"));
    let (problem, _, _) = bal.build_problem(None).unwrap_or_else(|e| panic!("{e}"));
    bench_system(c, "problem-21-11315", &problem);
}

criterion_group!(benches, bench_vins_window, bench_bal);
criterion_main!(benches);
