//! `pose-graph`: optimise a g2o pose graph and report.
//!
//! ```text
//! cargo run --release -p benchmarks --bin pose-graph -- FILE.g2o [--objective g2o|sesync]
//!     [--init file|odometry|chordal] [--solver lm|dogleg] [--linear-solver sparse-cholesky|…]
//!     [--loss huber:1] [--out OPTIMISED.g2o] [--plot trajectory.svg] [--json OUT.json]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use benchmarks::cli::{
    parse_loss_spec, InitializationArg, LinearSolverArg, ObjectiveArg, OrderingArg, RetractionArg,
    TrustRegionArg,
};
use benchmarks::pose_graph_support::{
    run, trajectory_svg, write_solution, RunConfig, MAX_RADIUS_INCREASE,
};
use clap::Parser;
use factorgraph::loss::LossSpec;

#[derive(Parser, Debug)]
#[command(
    name = "pose-graph",
    about = "Optimise a g2o pose graph (SE(2)/SE(3))."
)]
struct Args {
    /// The g2o file.
    file: PathBuf,
    /// `g2o` (full-information edges, g2o's χ²) or `sesync` (isotropic chordal edges).
    #[arg(long, value_enum, default_value = "g2o")]
    objective: ObjectiveArg,
    /// Initial values.
    #[arg(long, value_enum, default_value = "file")]
    init: InitializationArg,
    /// Trust-region strategy.
    #[arg(long, value_enum, default_value = "lm")]
    solver: TrustRegionArg,
    /// Linear solver (`sparse-cholesky`, `dense-cholesky` or `dense-qr` suit pose graphs).
    #[arg(long, value_enum, default_value = "sparse-cholesky")]
    linear_solver: LinearSolverArg,
    /// Fill-reducing ordering of the sparse factorisation (`nd`: nested dissection).
    #[arg(long, value_enum, default_value = "auto")]
    ordering: OrderingArg,
    /// Pose retraction: `group` (T · Exp(ξ), as GTSAM; fewer iterations on 3-D graphs) or
    /// `decoupled` (p + δp, q ⊗ Exp(δθ), as VINS-Mono).
    #[arg(long, value_enum, default_value = "group")]
    retraction: RetractionArg,
    /// Robust loss on every edge, e.g. `huber:1`, `cauchy:0.5`.
    #[arg(long, value_parser = parse_loss_spec)]
    loss: Option<LossSpec>,
    /// Maximum iterations.
    #[arg(long, default_value_t = 100)]
    max_iterations: usize,
    /// Largest growth of Levenberg–Marquardt's trust region after one step. 10 (GTSAM's λ
    /// factor) reaches the Gauss–Newton step sooner on pose graphs, to the same final cost:
    /// 0–45 % fewer iterations on ../shared/data/g2o. The library default is Ceres' 3 (see
    /// `solvers::Options::max_radius_increase`).
    #[arg(long, default_value_t = MAX_RADIUS_INCREASE)]
    max_radius_increase: f64,
    /// Threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Write the optimised graph here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write an SVG of the trajectory before and after.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write the JSON report here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No per-iteration lines or full report.
    #[arg(long)]
    quiet: bool,
}

fn config(args: &Args) -> Result<RunConfig, String> {
    let objective = args.objective.into();
    let init = args.init.into();
    let trust_region_strategy = args.solver.into();
    let linear_solver = args.linear_solver.into();
    let loss = args.loss;
    let fill_reducing_ordering = args.ordering.into();
    let group_retraction = args.retraction == RetractionArg::Group;
    Ok(RunConfig {
        group_retraction,
        objective,
        init,
        solver: solvers::Options {
            trust_region_strategy,
            linear_solver,
            fill_reducing_ordering,
            max_iterations: args.max_iterations,
            max_radius_increase: args.max_radius_increase,
            num_threads: args.threads,
            progress_to_stdout: !args.quiet,
            ..Default::default()
        },
        loss,
    })
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = config(&args).and_then(|config| {
        let output = run(&args.file, &config)?;
        let r = &output.report;
        if let Some(note) = &r.init_note {
            println!("note: {note}");
        }
        if !args.quiet {
            println!("{}", output.summary.full_report());
        }
        println!(
            "{}: {} poses, {} edges, {}-D, objective {}, init {} ({:.3} s)",
            r.file, r.num_poses, r.num_edges, r.dimension, r.objective, r.init, r.init_time_s
        );
        println!(
            "cost {:.6e} -> {:.6e} in {} iterations, {:.3} s, {}; g2o cost (½χ²) {:.6e}; \
             SE-Sync objective {:.6e} -> {:.6e}",
            r.initial_cost,
            r.final_cost,
            r.iterations,
            r.solve_time_s,
            r.termination,
            r.final_g2o_cost,
            r.initial_sesync_objective,
            r.sesync_objective
        );
        if let Some(path) = &args.out {
            write_solution(&output, path)?;
            println!("wrote {}", path.display());
        }
        if let Some(path) = &args.plot {
            let title = format!("{} — initial ({}) and optimised", r.file, r.init);
            std::fs::write(
                path,
                trajectory_svg(&output.graph, &output.initial, &output.solution, &title),
            )
            .map_err(|e| format!("{}: {e}", path.display()))?;
            println!("wrote {}", path.display());
        }
        if let Some(path) = &args.json {
            let json = serde_json::to_string_pretty(r).map_err(|e| e.to_string())?;
            std::fs::write(path, json).map_err(|e| format!("{}: {e}", path.display()))?;
            println!("wrote {}", path.display());
        }
        Ok(())
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pose-graph: {e}");
            ExitCode::FAILURE
        }
    }
}
