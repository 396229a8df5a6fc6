//! Runs the bundled demos and prints their solver reports: small classic problems, a real
//! bundle-adjustment problem (Schur complement) and a real pose graph (with an SVG plot of the
//! trajectory before and after, written to `target/demo/`).
//!
//! `cargo run --release -p benchmarks --bin demo`

use std::path::PathBuf;

use benchmarks::demos::{self, curve_fitting, localization_2d, powell, registration_3d};
use benchmarks::pose_graph_support::{self, trajectory_svg, RunConfig};
use factors::bal::read_bal;
use solvers::{LinearSolverKind, Options};

/// The repository's `data/` folder.
fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("data")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("=== Curve fitting y = exp(m x + c), 30 % outliers, plain least squares");
    let data = curve_fitting::generate_data(67, 0.3, 7);
    let plain = curve_fitting::fit(&data, false, &demos::demo_options(true))?;
    println!("{}", plain.summary.full_report());
    println!(
        "m = {:.4}, c = {:.4} (true {}, {})\n",
        plain.m,
        plain.c,
        curve_fitting::TRUE_M,
        curve_fitting::TRUE_C
    );

    println!("=== Same data with a Cauchy loss (scale 0.5)");
    let robust = curve_fitting::fit(&data, true, &demos::demo_options(true))?;
    println!("{}", robust.summary.full_report());
    println!(
        "m = {:.4}, c = {:.4} (true {}, {})\n",
        robust.m,
        robust.c,
        curve_fitting::TRUE_M,
        curve_fitting::TRUE_C
    );

    println!("=== Powell's function");
    let (x, summary) = powell::solve(&powell::tight_options(true))?;
    println!("{}", summary.full_report());
    println!("x = {x:?}\n");

    println!("=== 2-D localisation: 60 poses, odometry + range/bearing to 5 landmarks");
    let loc = localization_2d::solve(60, 3, &demos::demo_options(true))?;
    println!("{}", loc.summary.full_report());
    println!(
        "position RMS error: dead reckoning {:.3} m -> optimised {:.3} m\n",
        loc.initial_rms, loc.final_rms
    );

    println!("=== 3-D point-set registration: 500 points, rotation on the quaternion manifold");
    let reg = registration_3d::solve(500, 11, &demos::demo_options(true))?;
    println!("{}", reg.summary.full_report());
    println!(
        "rotation error {:.2e} rad, translation error {:.2e}\n",
        reg.rotation_error, reg.translation_error
    );

    let bal_path = data_dir().join("bal").join("gtsam-dubrovnik-3-7-pre.txt");
    println!(
        "=== Bundle adjustment (BAL, real data): {}",
        bal_path.display()
    );
    let bal = read_bal(&bal_path)?;
    let (mut problem, _, _) = bal.build_problem(None)?;
    // 19 observations of 7 points: more parameters than the data fix, so LM creeps to a zero
    // residual; Ceres needs the same ~90 iterations.
    let options = Options {
        linear_solver: LinearSolverKind::SparseSchur,
        max_iterations: 200,
        progress_to_stdout: true,
        ..Default::default()
    };
    let summary = solvers::solve(&mut problem, &options)?;
    println!("{}", summary.full_report());

    let g2o_path = data_dir().join("g2o").join("intel.g2o");
    println!("=== Pose graph (g2o, real data): {}", g2o_path.display());
    let mut config = RunConfig::default();
    config.solver.progress_to_stdout = true;
    let output = pose_graph_support::run(&g2o_path, &config)?;
    println!("{}", output.summary.full_report());
    println!(
        "{} poses, {} edges; SE-Sync objective of this g2o optimum: {:.4} (SE-Sync's own isotropic objective has its global optimum at 52.3482: run the pose-graph binary with --objective sesync --init chordal)",
        output.report.num_poses, output.report.num_edges, output.report.sesync_objective
    );
    let out_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("target")
        .join("demo");
    std::fs::create_dir_all(&out_dir)?;
    let svg_path = out_dir.join("intel_trajectory.svg");
    std::fs::write(
        &svg_path,
        trajectory_svg(
            &output.graph,
            &output.initial,
            &output.solution,
            "intel.g2o: before / after",
        ),
    )?;
    println!("trajectory plot written to {}", svg_path.display());
    Ok(())
}
