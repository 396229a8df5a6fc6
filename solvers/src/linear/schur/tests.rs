//! Every Schur solver and kernel instantiation against the dense normal equations, on random
//! Jacobians with the layouts the dispatch table distinguishes: a VINS window (e = 1, f-blocks
//! of sizes 6, 9 and 1 mixed, rows without an e-block), bundle adjustment (e = 3, f = 9) and
//! mixed e sizes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;

use factorgraph::program::{BlockSparseMatrix, BlockStructure};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::sizes::KernelChoice;
use super::{IterativeSchurSolver, ReducedSolver, SchurSolver};
use crate::linear::LinearSolver;
use crate::options::{FillReducingOrdering, Preconditioner};

/// Column sizes (e-blocks first) and rows `(size, cells)` of a Jacobian.
struct Layout {
    cols: Vec<usize>,
    num_e: usize,
    rows: Vec<(usize, Vec<usize>)>,
}

/// 11 frames (pose 6, speed-bias 9), extrinsic (6), time offset (1), 60 inverse depths seen by
/// 3–10 frames through rows `[pose_i, pose_j, extrinsic, depth, time offset]`, IMU-shaped rows
/// between consecutive frames, a prior on the first frame and a tall dense prior (40 rows) on
/// two frames and the extrinsic.
fn vins_layout() -> Layout {
    let frames = 11;
    let landmarks = 60;
    let mut cols = vec![1; landmarks];
    let pose = |k: usize| landmarks + 2 * k;
    let speed_bias = |k: usize| landmarks + 2 * k + 1;
    for _ in 0..frames {
        cols.extend([6, 9]);
    }
    let extrinsic = cols.len();
    let time_offset = extrinsic + 1;
    cols.extend([6, 1]);
    let mut rows = Vec::new();
    for l in 0..landmarks {
        let seen = 3 + l % 8;
        let anchor = l % (frames - seen + 1);
        for j in anchor + 1..anchor + seen {
            rows.push((2, vec![pose(anchor), pose(j), extrinsic, l, time_offset]));
        }
    }
    rows.push((15, vec![pose(0), speed_bias(0)]));
    // A marginal prior: tall and dense over several frames (the eliminator's dense path).
    rows.push((
        40,
        vec![pose(1), speed_bias(1), pose(2), speed_bias(2), extrinsic],
    ));
    for k in 0..frames - 1 {
        rows.push((
            15,
            vec![pose(k), speed_bias(k), pose(k + 1), speed_bias(k + 1)],
        ));
    }
    Layout {
        cols,
        num_e: landmarks,
        rows,
    }
}

/// 5 cameras (9) and 30 points (3), each seen by 2–4 cameras, one 2-row cell pair per
/// observation.
fn bal_layout() -> Layout {
    let (cameras, points) = (5, 30);
    let mut cols = vec![3; points];
    cols.extend(std::iter::repeat_n(9, cameras));
    let mut rows = Vec::new();
    for p in 0..points {
        for j in 0..2 + p % 3 {
            rows.push((2, vec![p, points + (p + j) % cameras]));
        }
    }
    Layout {
        cols,
        num_e: points,
        rows,
    }
}

/// E-blocks of sizes 1, 2 and 3 mixed, f-blocks of sizes 4 and 6 (not in the size table),
/// 3-row residuals, and a row between two f-blocks.
fn mixed_e_layout() -> Layout {
    let (num_f, num_e) = (4, 20);
    let mut cols: Vec<usize> = (0..num_e).map(|k| 1 + k % 3).collect();
    cols.extend([4, 6, 4, 6]);
    let mut rows = Vec::new();
    for e in 0..num_e {
        for j in 0..2 + e % 2 {
            rows.push((
                3,
                vec![num_e + (e + j) % num_f, e, num_e + (e + j + 1) % num_f],
            ));
        }
    }
    rows.push((5, vec![num_e, num_e + 3]));
    Layout { cols, num_e, rows }
}

/// The layout with random values (diagonally dominant enough for every `H_ee` to be regular).
fn random_system(layout: &Layout, seed: u64) -> (BlockSparseMatrix, Vec<f64>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let structure = Arc::new(BlockStructure::new(
        &layout.cols,
        layout
            .rows
            .iter()
            .map(|(m, cells)| (*m, cells.iter().copied())),
    ));
    let mut jacobian = structure.create_matrix();
    for v in &mut jacobian.values {
        *v = rng.random_range(-1.0..1.0);
    }
    let b = (0..structure.num_rows())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let d = (0..structure.num_cols())
        .map(|_| rng.random_range(0.1..0.5))
        .collect();
    (jacobian, b, d)
}

/// `(JᵀJ + D²)⁻¹ Jᵀ b`, densely.
fn dense_step(jacobian: &BlockSparseMatrix, b: &[f64], d: &[f64]) -> Vec<f64> {
    let s = &*jacobian.structure;
    let mut j = DMatrix::<f64>::zeros(s.num_rows(), s.num_cols());
    for row in &s.rows {
        for cell in &row.cells {
            let col = s.cols[cell.col];
            for r in 0..row.block.size {
                for c in 0..col.size {
                    j[(row.block.position + r, col.position + c)] =
                        jacobian.values[cell.offset + r * col.size + c];
                }
            }
        }
    }
    let mut h = j.transpose() * &j;
    for (i, di) in d.iter().enumerate() {
        h[(i, i)] += di * di;
    }
    let g = j.transpose() * DVector::from_column_slice(b);
    h.cholesky()
        .expect("positive definite")
        .solve(&g)
        .as_slice()
        .to_vec()
}

fn solvers(
    num_e: usize,
    threads: usize,
    kernels: KernelChoice,
) -> Vec<(String, Box<dyn LinearSolver>)> {
    vec![
        (
            "sparse".into(),
            Box::new(
                SchurSolver::new(
                    ReducedSolver::Sparse(FillReducingOrdering::Automatic),
                    num_e,
                    threads,
                )
                .with_kernels(kernels),
            ),
        ),
        (
            "sparse, never dense".into(),
            Box::new(
                SchurSolver::new(
                    ReducedSolver::Sparse(FillReducingOrdering::Automatic),
                    num_e,
                    threads,
                )
                .with_kernels(kernels)
                .without_auto_dense(),
            ),
        ),
        (
            "dense".into(),
            Box::new(SchurSolver::new(ReducedSolver::Dense, num_e, threads).with_kernels(kernels)),
        ),
        (
            "iterative".into(),
            Box::new(
                IterativeSchurSolver::new(
                    num_e,
                    threads,
                    Preconditioner::SchurJacobi,
                    2000,
                    1,
                    1e-16,
                )
                .with_kernels(kernels),
            ),
        ),
    ]
}

fn assert_close(a: &[f64], b: &[f64], tolerance: f64, what: &str) {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tolerance * scale,
            "{what}: entry {k}: {x} vs {y}"
        );
    }
}

/// Steps of every solver × kernel choice × thread count equal the dense step, and the
/// specialised kernels' steps equal the dynamic ones.
fn check(layout: &Layout) {
    for seed in 0..2 {
        let (jacobian, b, d) = random_system(layout, seed);
        let reference = dense_step(&jacobian, &b, &d);
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut steps = Vec::new();
            for kernels in [KernelChoice::Specialized, KernelChoice::Dynamic] {
                for (name, mut solver) in solvers(layout.num_e, threads, kernels) {
                    let mut x = vec![0.0; jacobian.num_cols()];
                    pool.install(|| solver.solve(&jacobian, &b, &d, &mut x))
                        .unwrap();
                    // Twice: the second solve reuses the prepared structure.
                    let mut again = vec![0.0; x.len()];
                    pool.install(|| solver.solve(&jacobian, &b, &d, &mut again))
                        .unwrap();
                    assert_eq!(x, again, "{name} {kernels:?}: repeated solve differs");
                    let tolerance = if name == "iterative" { 1e-7 } else { 1e-9 };
                    let what = format!("{name} {kernels:?} seed {seed} threads {threads}");
                    assert_close(&x, &reference, tolerance, &what);
                    steps.push((name, kernels, x));
                }
            }
            let half = steps.len() / 2;
            for (specialized, dynamic) in steps[..half].iter().zip(&steps[half..]) {
                // The dense product of tall rows rounds differently from the scalar loop, and
                // conjugate gradients carry that through the preconditioner to its own accuracy.
                let tolerance = if specialized.0 == "iterative" {
                    1e-7
                } else {
                    1e-12
                };
                assert_close(&specialized.2, &dynamic.2, tolerance, &specialized.0);
            }
        }
    }
}

#[test]
fn mixed_f_sizes_of_a_vins_window_match_dynamic_kernels_and_the_dense_step() {
    check(&vins_layout());
}

#[test]
fn bundle_adjustment_sizes_match_dynamic_kernels_and_the_dense_step() {
    check(&bal_layout());
}

#[test]
fn mixed_e_sizes_match_dynamic_kernels_and_the_dense_step() {
    check(&mixed_e_layout());
}

#[test]
fn a_singular_eliminated_block_is_a_recoverable_failure() {
    let layout = bal_layout();
    let (mut jacobian, b, mut d) = random_system(&layout, 7);
    // Point 0's E cells are zero and its damping is zero: H_ee = 0.
    for row in &jacobian.structure.rows.clone() {
        for cell in &row.cells {
            if cell.col == 0 {
                jacobian.values[cell.offset..cell.offset + 6].fill(0.0);
            }
        }
    }
    d[..3].fill(0.0);
    for kernels in [KernelChoice::Specialized, KernelChoice::Dynamic] {
        for (name, mut solver) in solvers(layout.num_e, 1, kernels) {
            let mut x = vec![0.0; jacobian.num_cols()];
            let result = solver.solve(&jacobian, &b, &d, &mut x);
            assert!(
                matches!(
                    result,
                    Err(crate::linear::LinearSolverError::SingularEliminatedBlock { .. })
                ),
                "{name} {kernels:?}: {result:?}"
            );
        }
    }
}
