//! Synthetic bundle adjustment: from a perturbed start, the solver reaches a reprojection RMS at
//! the pixel-noise level, and the generated file round-trips through the BAL writer/reader.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use benchmarks::bal_support::synthetic::{generate, SyntheticOptions};
use benchmarks::bal_support::{solve_bal, BalOrdering};
use factors::bal::{read_bal, write_bal, BalCost};

#[test]
fn synthetic_ba_converges_to_noise_level() {
    converges_to_noise_level(30, 3000, solvers::LinearSolverKind::SparseSchur);
}

#[test]
fn synthetic_ba_converges_to_noise_level_with_every_linear_solver() {
    for kind in solvers::LinearSolverKind::ALL {
        // The dense solvers factor the full (or reduced) system densely: keep it small.
        let (cameras, points) = match kind {
            solvers::LinearSolverKind::DenseQr | solvers::LinearSolverKind::DenseNormalCholesky => {
                (8, 1000)
            }
            _ => (12, 800),
        };
        converges_to_noise_level(cameras, points, kind);
    }
}

fn converges_to_noise_level(
    num_cameras: usize,
    num_points: usize,
    linear_solver: solvers::LinearSolverKind,
) {
    converges_to_noise_level_spaced(
        num_cameras,
        num_points,
        linear_solver,
        SyntheticOptions::default().camera_spacing,
    );
}

/// `camera_spacing`: closely spaced cameras see each point many times (a well-determined small
/// problem for the dense solvers).
fn converges_to_noise_level_spaced(
    num_cameras: usize,
    num_points: usize,
    linear_solver: solvers::LinearSolverKind,
    camera_spacing: f64,
) {
    let noise_px = 0.7;
    let synthetic = generate(&SyntheticOptions {
        num_cameras,
        num_points,
        seed: 11,
        noise_px,
        camera_spacing,
        ..Default::default()
    })
    .unwrap();
    println!(
        "{} cameras, {} points, {} observations",
        synthetic.problem.num_cameras,
        synthetic.problem.num_points,
        synthetic.problem.num_observations()
    );
    let start_rms = synthetic.problem.reprojection_rms().unwrap();
    let truth_rms = synthetic.ground_truth.reprojection_rms().unwrap();
    let options = solvers::Options {
        max_iterations: 100,
        num_threads: 2,
        linear_solver,
        ..Default::default()
    };
    let run = solve_bal(
        "synthetic",
        &synthetic.problem,
        &options,
        None,
        BalCost::Analytic,
        BalOrdering::Auto,
    )
    .unwrap();
    let final_rms = run.solved.reprojection_rms().unwrap();
    println!(
        "{linear_solver:?} {}: start RMS {start_rms:.3}, ground truth {truth_rms:.3}, final {final_rms:.3} px",
        run.summary
    );
    assert!(
        run.summary.is_solution_usable(),
        "{}",
        run.summary.full_report()
    );
    assert!(start_rms > 5.0 * noise_px);
    // At the optimum the residuals are the noise projected onto the orthogonal complement of
    // the Jacobian's range: E[RMS²] = σ²·(m − r)/m with m residuals and r = parameters − 7
    // (the similarity gauge is unobservable).
    let m = 2.0 * synthetic.problem.num_observations() as f64;
    let parameters =
        9.0 * synthetic.problem.num_cameras as f64 + 3.0 * synthetic.problem.num_points as f64;
    let expected_rms = noise_px * ((m - (parameters - 7.0)) / m).sqrt();
    println!("expected final RMS {expected_rms:.3} px");
    assert!(
        final_rms <= truth_rms,
        "final {final_rms}, truth {truth_rms}"
    );
    assert!(
        (final_rms - expected_rms).abs() < 0.05 * expected_rms,
        "{linear_solver:?}: final {final_rms}, expected {expected_rms}"
    );
    assert_eq!(
        run.report.num_observations,
        synthetic.problem.num_observations()
    );
    assert!(run.report.iteration_list.len() == run.report.iterations + 1);
}

#[test]
fn synthetic_problem_round_trips_through_bal_files() {
    let synthetic = generate(&SyntheticOptions {
        num_cameras: 8,
        num_points: 300,
        ..Default::default()
    })
    .unwrap();
    let dir = std::env::temp_dir().join(format!("bal-synthetic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["s.txt", "s.txt.bz2"] {
        let path = dir.join(name);
        write_bal(&path, &synthetic.problem).unwrap();
        assert_eq!(read_bal(&path).unwrap(), synthetic.problem);
    }
}
