//! Scaling sweep on synthetic BAL problems: for each camera count, generate a problem
//! (`points_per_camera × cameras` points), solve it in a fresh process (so that the peak memory
//! is that size's own), and record the time per iteration and the peak memory. With
//! `--ceres PATH` (the `bal_ceres` peer of `benchmarks/peers/ceres/build.sh`) every size is also
//! written as a BAL file and solved by Ceres with the same linear solver, threads and iteration
//! limit, right after ours. Writes a CSV, a JSON file and two SVG plots against the number of
//! observations: time per iteration (`bal_scaling.svg`) and peak memory per observation
//! (`bal_scaling_memory.svg`).
//!
//! ```text
//! cargo run --release -p benchmarks --bin bal_scaling -- [--cameras 10,25,50,100,200,500,1000]
//!     [--points-per-camera 100] [--max-iterations 5] [--linear-solver sparse-schur]
//!     [--threads 2] [--out-dir target/bal_scaling] [--ceres target/peers/bal_ceres]
//! ```
//!
//! Time per iteration is the minimiser's time over its iterations (preprocessing excluded) for
//! both; the total solve time (preprocessing included) is in the table and the files too.
//!
//! The default sweep (up to 1000 cameras, ~1 million observations, ~1 GB peak) runs in about
//! 30 s on two cores with sparse-schur. The large end of the intended range —
//! 2000 cameras and ~5 million observations — is `--cameras 10,100,500,1000,2000
//! --points-per-camera 250` (expect minutes per size and several GB of memory with the direct
//! solvers).

use std::path::{Path, PathBuf};
use std::process::Command;

use benchmarks::bal_support::synthetic::{generate, SyntheticOptions};
use benchmarks::bal_support::{solve_bal, BalOrdering, BalRunReport};
use benchmarks::cli::LinearSolverArg;
use clap::Parser;
use clap::ValueEnum;
use factors::bal::{write_bal, BalCost};
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use solvers::Options;

/// Sweep synthetic BAL problem sizes and plot time per iteration against observations.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Camera counts of the sweep, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "10,25,50,100,200,500,1000"
    )]
    cameras: Vec<usize>,
    /// Points per camera (the problem has about `points_per_camera × cameras` points and
    /// roughly eight observations per point).
    #[arg(long, default_value_t = 100)]
    points_per_camera: usize,
    /// Iterations per solve (time per iteration is the mean over them).
    #[arg(long, default_value_t = 5)]
    max_iterations: usize,
    /// Linear solver.
    #[arg(long, value_enum, default_value = "sparse-schur")]
    linear_solver: LinearSolverArg,
    /// Threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Pixel noise of the synthetic observations.
    #[arg(long, default_value_t = 0.5)]
    noise_px: f64,
    /// RNG seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory for `bal_scaling.csv`, `bal_scaling.json` and `bal_scaling.svg`.
    #[arg(long, default_value = "target/bal_scaling")]
    out_dir: PathBuf,
    /// The Ceres peer `bal_ceres` (built by `benchmarks/peers/ceres/build.sh`): solve every
    /// size with it too, after ours.
    #[arg(long)]
    ceres: Option<PathBuf>,
    /// Internal: solve one size in this process and print its JSON row.
    #[arg(long, hide = true)]
    single: Option<usize>,
    /// Internal: with `--single`, also write the generated problem to this BAL file.
    #[arg(long, hide = true)]
    write_problem: Option<PathBuf>,
}

/// One row of the sweep.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Row {
    cameras: usize,
    points: usize,
    observations: usize,
    iterations: usize,
    time_per_iteration_s: f64,
    solve_time_s: f64,
    generate_time_s: f64,
    initial_cost: f64,
    final_cost: f64,
    peak_memory_mb: Option<f64>,
    termination: String,
    /// The same size solved by Ceres, when `--ceres` is given.
    #[serde(default)]
    ceres: Option<PeerRow>,
}

/// Ceres' figures for one size.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct PeerRow {
    iterations: usize,
    time_per_iteration_s: f64,
    solve_time_s: f64,
    final_cost: f64,
    peak_memory_mb: f64,
    termination: String,
}

/// The fields of `bal_ceres`' JSON line that the sweep uses.
#[derive(Debug, Deserialize)]
struct CeresReport {
    iterations: usize,
    total_time_s: f64,
    minimizer_time_s: f64,
    final_cost: f64,
    peak_memory_mb: f64,
    termination: String,
}

/// Solves the BAL file `problem` with the Ceres peer at the sweep's settings.
fn run_ceres(
    ceres: &Path,
    problem: &Path,
    args: &Args,
) -> Result<PeerRow, Box<dyn std::error::Error>> {
    let threads = if args.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        args.threads
    };
    let output = Command::new(ceres)
        .arg(problem)
        .arg("--linear-solver")
        .arg(linear_solver_name(args.linear_solver))
        .arg("--threads")
        .arg(threads.to_string())
        .arg("--max-iterations")
        .arg(args.max_iterations.to_string())
        .arg("--quiet")
        .output()
        .map_err(|e| format!("{}: {e}", ceres.display()))?;
    let stdout = String::from_utf8(output.stdout)?;
    let line = stdout.lines().last().unwrap_or_default();
    let report: CeresReport = serde_json::from_str(line).map_err(|e| {
        format!(
            "{}: no JSON report ({e}); stderr: {}",
            ceres.display(),
            String::from_utf8_lossy(&output.stderr)
        )
    })?;
    // Ceres counts the initial evaluation as iteration 0 (`Minimizer iterations` = steps + 1).
    let iterations = report.iterations.saturating_sub(1);
    Ok(PeerRow {
        iterations,
        time_per_iteration_s: report.minimizer_time_s / iterations.max(1) as f64,
        solve_time_s: report.total_time_s,
        final_cost: report.final_cost,
        peak_memory_mb: report.peak_memory_mb,
        termination: report.termination,
    })
}

fn run_single(args: &Args, cameras: usize) -> Result<Row, Box<dyn std::error::Error>> {
    let start = std::time::Instant::now();
    // Only the noisy problem is solved: the ground truth is dropped first, so that the peak
    // memory holds one copy of the observations, as the peer's (it reads the written file).
    let problem = generate(&SyntheticOptions {
        num_cameras: cameras,
        num_points: cameras * args.points_per_camera,
        seed: args.seed,
        noise_px: args.noise_px,
        ..Default::default()
    })?
    .problem;
    let generate_time_s = start.elapsed().as_secs_f64();
    if let Some(path) = &args.write_problem {
        write_bal(path, &problem)?;
    }
    let options = Options {
        linear_solver: args.linear_solver.into(),
        max_iterations: args.max_iterations,
        num_threads: args.threads,
        ..Default::default()
    };
    let run = solve_bal(
        "synthetic",
        &problem,
        &options,
        None,
        BalCost::Analytic,
        BalOrdering::Auto,
    )?;
    let r: BalRunReport = run.report;
    Ok(Row {
        cameras,
        points: r.num_points,
        observations: r.num_observations,
        iterations: r.iterations,
        time_per_iteration_s: r.time_per_iteration_s,
        solve_time_s: r.solve_time_s,
        generate_time_s,
        initial_cost: r.initial_cost,
        final_cost: r.final_cost,
        peak_memory_mb: r.peak_memory_mb,
        termination: r.termination,
        ceres: None,
    })
}

/// One line of a plot: label, colour and `(x, y)` points.
type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// A log–log plot of `series` against the number of observations.
fn plot(
    series: &[Series<'_>],
    path: &Path,
    title: &str,
    y_desc: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let xs: Vec<f64> = series
        .iter()
        .flat_map(|s| s.2.iter().map(|p| p.0))
        .collect();
    let ys: Vec<f64> = series
        .iter()
        .flat_map(|s| s.2.iter().map(|p| p.1))
        .collect();
    let (x_min, x_max) = bounds(&xs);
    let (y_min, y_max) = bounds(&ys);
    let root = SVGBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (x_min / 1.5..x_max * 1.5).log_scale(),
            (y_min / 1.5..y_max * 1.5).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("observations")
        .y_desc(y_desc)
        .draw()?;
    for (label, colour, points) in series {
        let colour = *colour;
        chart
            .draw_series(LineSeries::new(points.iter().copied(), colour))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        chart.draw_series(
            points
                .iter()
                .map(|&(x, y)| Circle::new((x, y), 4, colour.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn bounds(v: &[f64]) -> (f64, f64) {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(0.0, f64::max);
    if lo.is_finite() && lo > 0.0 && hi > 0.0 {
        (lo, hi)
    } else {
        (1e-6, 1.0)
    }
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(cameras) = args.single {
        let row = run_single(&args, cameras)?;
        println!("{}", serde_json::to_string(&row)?);
        return Ok(());
    }
    std::fs::create_dir_all(&args.out_dir)?;
    let exe = std::env::current_exe()?;
    let mut rows = Vec::new();
    if args.ceres.is_some() {
        println!(
            "cameras   points  observations  iters  s/iter     solve_s  peak_MB | Ceres: iters  s/iter     solve_s  peak_MB | ratio s/iter  MB"
        );
    } else {
        println!("cameras   points  observations  iters  s/iter     solve_s  peak_MB  termination");
    }
    for &cameras in &args.cameras {
        let problem_file = args
            .ceres
            .as_ref()
            .map(|_| args.out_dir.join(format!("synthetic-{cameras}.bal")));
        let mut command = Command::new(&exe);
        command
            .arg("--single")
            .arg(cameras.to_string())
            .arg("--points-per-camera")
            .arg(args.points_per_camera.to_string())
            .arg("--max-iterations")
            .arg(args.max_iterations.to_string())
            .arg("--linear-solver")
            .arg(linear_solver_name(args.linear_solver))
            .arg("--threads")
            .arg(args.threads.to_string())
            .arg("--noise-px")
            .arg(args.noise_px.to_string())
            .arg("--seed")
            .arg(args.seed.to_string());
        if let Some(file) = &problem_file {
            command.arg("--write-problem").arg(file);
        }
        let output = command.output()?;
        if !output.status.success() {
            return Err(format!(
                "size {cameras} failed: {}",
                String::from_utf8_lossy(&output.stderr)
            )
            .into());
        }
        let stdout = String::from_utf8(output.stdout)?;
        let line = stdout.lines().last().unwrap_or_default();
        let mut row: Row = serde_json::from_str(line)?;
        if let (Some(ceres), Some(file)) = (&args.ceres, &problem_file) {
            let peer = run_ceres(ceres, file, &args);
            let _ = std::fs::remove_file(file);
            row.ceres = Some(peer?);
        }
        let ours = format!(
            "{:7} {:8} {:13} {:6} {:9.4} {:9.3} {:8.1}",
            row.cameras,
            row.points,
            row.observations,
            row.iterations,
            row.time_per_iteration_s,
            row.solve_time_s,
            row.peak_memory_mb.unwrap_or(f64::NAN),
        );
        match &row.ceres {
            Some(c) => println!(
                "{ours} | {:12} {:9.4} {:9.3} {:8.1} | {:12.3} {:5.2}",
                c.iterations,
                c.time_per_iteration_s,
                c.solve_time_s,
                c.peak_memory_mb,
                row.time_per_iteration_s / c.time_per_iteration_s,
                row.peak_memory_mb.unwrap_or(f64::NAN) / c.peak_memory_mb,
            ),
            None => println!("{ours}  {}", row.termination),
        }
        rows.push(row);
    }
    let mut csv = String::from(
        "cameras,points,observations,iterations,time_per_iteration_s,solve_time_s,generate_time_s,initial_cost,final_cost,peak_memory_mb,termination,ceres_iterations,ceres_time_per_iteration_s,ceres_solve_time_s,ceres_final_cost,ceres_peak_memory_mb,ceres_termination\n",
    );
    for r in &rows {
        let peer = r.ceres.as_ref().map_or_else(
            || ",,,,,".to_string(),
            |c| {
                format!(
                    "{},{},{},{},{},{}",
                    c.iterations,
                    c.time_per_iteration_s,
                    c.solve_time_s,
                    c.final_cost,
                    c.peak_memory_mb,
                    c.termination
                )
            },
        );
        csv += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{peer}\n",
            r.cameras,
            r.points,
            r.observations,
            r.iterations,
            r.time_per_iteration_s,
            r.solve_time_s,
            r.generate_time_s,
            r.initial_cost,
            r.final_cost,
            r.peak_memory_mb.map_or(String::new(), |m| m.to_string()),
            r.termination
        );
    }
    std::fs::write(args.out_dir.join("bal_scaling.csv"), csv)?;
    std::fs::write(
        args.out_dir.join("bal_scaling.json"),
        serde_json::to_string_pretty(&rows)?,
    )?;
    let solver = linear_solver_name(args.linear_solver);
    let per_observation = |mb: f64, observations: usize| mb * 1e6 / observations.max(1) as f64;
    let mut time_series = vec![(
        "ours",
        BLUE,
        rows.iter()
            .map(|r| (r.observations as f64, r.time_per_iteration_s))
            .collect::<Vec<_>>(),
    )];
    let mut memory_series = vec![(
        "ours",
        BLUE,
        rows.iter()
            .filter_map(|r| {
                r.peak_memory_mb
                    .map(|mb| (r.observations as f64, per_observation(mb, r.observations)))
            })
            .collect::<Vec<_>>(),
    )];
    if rows.iter().any(|r| r.ceres.is_some()) {
        let peers = || rows.iter().filter_map(|r| r.ceres.as_ref().map(|c| (r, c)));
        time_series.push((
            "Ceres",
            RED,
            peers()
                .map(|(r, c)| (r.observations as f64, c.time_per_iteration_s))
                .collect(),
        ));
        memory_series.push((
            "Ceres",
            RED,
            peers()
                .map(|(r, c)| {
                    (
                        r.observations as f64,
                        per_observation(c.peak_memory_mb, r.observations),
                    )
                })
                .collect(),
        ));
    }
    plot(
        &time_series,
        &args.out_dir.join("bal_scaling.svg"),
        &format!("BAL scaling ({solver}, synthetic): time per iteration"),
        "time per iteration (s)",
    )?;
    plot(
        &memory_series,
        &args.out_dir.join("bal_scaling_memory.svg"),
        &format!("BAL scaling ({solver}, synthetic): peak memory"),
        "peak memory per observation (bytes)",
    )?;
    println!(
        "wrote {}/bal_scaling.{{csv,json,svg}} and bal_scaling_memory.svg",
        args.out_dir.display()
    );
    Ok(())
}

/// The command-line name of a linear solver (passed on to the per-size runs).
fn linear_solver_name(arg: LinearSolverArg) -> String {
    arg.to_possible_value()
        .map_or_else(String::new, |v| v.get_name().to_string())
}
