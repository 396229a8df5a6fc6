//! Solves a BAL bundle-adjustment problem and reports (Ceres' `bundle_adjuster`).
//!
//! ```text
//! cargo run --release -p benchmarks --bin bal -- FILE [--linear-solver sparse-schur]
//!     [--trust-region lm|dogleg] [--threads N] [--loss huber:1.0] [--max-iterations N]
//!     [--autodiff] [--normalize] [--json OUT] [--quiet]
//! ```

use std::path::PathBuf;
use std::time::Instant;

use benchmarks::bal_support::{solve_bal, BalOrdering};
use benchmarks::cli::{parse_loss_spec, LinearSolverArg, TrustRegionArg};
use clap::Parser;
use factorgraph::loss::LossSpec;
use factors::bal::{read_bal, BalCost};
use solvers::Options;

/// Solve a BAL problem (plain text or .bz2) and print the solver report.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The BAL file.
    file: PathBuf,
    /// Linear solver.
    #[arg(long, value_enum, default_value = "sparse-schur")]
    linear_solver: LinearSolverArg,
    /// Trust-region strategy.
    #[arg(long, value_enum, default_value = "lm")]
    trust_region: TrustRegionArg,
    /// Threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Robust loss, e.g. `huber:1.0`, `cauchy:0.5` (default: none).
    #[arg(long, value_parser = parse_loss_spec)]
    loss: Option<LossSpec>,
    /// Maximum number of iterations.
    #[arg(long, default_value_t = 50)]
    max_iterations: usize,
    /// Use the autodiff residual instead of the analytic one.
    #[arg(long)]
    autodiff: bool,
    /// Put points in the eliminated group and cameras in the second for the Schur solvers
    /// (as Ceres' bundle_adjuster); default: the solver's automatic independent set.
    #[arg(long)]
    points_first: bool,
    /// Normalise the scene first (median point at the origin, median distance 100).
    #[arg(long)]
    normalize: bool,
    /// Write a JSON summary here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No per-iteration lines and no full report (the one-line summary only).
    #[arg(long)]
    quiet: bool,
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
    let linear_solver = args.linear_solver.into();
    let loss = args.loss.map(|spec| (spec.build_arc(), spec.to_string()));
    let read_start = Instant::now();
    let mut bal = read_bal(&args.file)?;
    let read_time = read_start.elapsed().as_secs_f64();
    if args.normalize {
        bal.normalize();
    }
    if !args.quiet {
        println!(
            "{}: {} cameras, {} points, {} observations (read in {:.3} s)",
            args.file.display(),
            bal.num_cameras,
            bal.num_points,
            bal.num_observations(),
            read_time
        );
    }
    let options = Options {
        linear_solver,
        trust_region_strategy: args.trust_region.into(),
        num_threads: args.threads,
        max_iterations: args.max_iterations,
        progress_to_stdout: !args.quiet,
        ..Default::default()
    };
    let cost = if args.autodiff {
        BalCost::AutoDiff
    } else {
        BalCost::Analytic
    };
    let name = args.file.display().to_string();
    let ordering = if args.points_first {
        BalOrdering::PointsFirst
    } else {
        BalOrdering::Auto
    };
    let run = solve_bal(&name, &bal, &options, loss, cost, ordering)?;
    if args.quiet {
        println!("{}", run.summary);
    } else {
        println!("{}", run.summary.full_report());
        if let Some(mb) = run.report.peak_memory_mb {
            println!("Peak memory (VmHWM)           {mb:>10.1} MB");
        }
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&run.report)?)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
