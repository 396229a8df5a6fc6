//! The pose-graph runner's engine: load a g2o file, initialise, solve, report, plot.

mod plot;

use std::path::Path;
use std::time::Instant;

use factorgraph::loss::LossSpec;
use factorgraph::Problem;
use factors::pose_graph::g2o::{read_g2o, write_g2o};
use factors::pose_graph::{
    build_problem, chordal_initialization, g2o_chi2, odometry_initialization, sesync_objective,
    values_from_file, BuildOptions, Dimension, Initialization, Objective, PoseGraph, PoseValues,
};
use serde::Serialize;

pub use plot::trajectory_svg;

/// What to run.
#[derive(Clone, Debug)]
pub struct RunConfig {
    /// The edges optimised.
    pub objective: Objective,
    /// The initialisation.
    pub init: Initialization,
    /// Solver options (strategy, linear solver, iterations, threads, progress).
    pub solver: solvers::Options,
    /// Robust loss on every edge.
    pub loss: Option<LossSpec>,
    /// Use the group retraction (`T·Exp(ξ)`, the default: 25–40 % fewer iterations on
    /// parking-garage, sphere2500 and M3500) instead of the decoupled one (`p + δp`,
    /// `q ⊗ Exp(δθ)`) for the pose blocks.
    pub group_retraction: bool,
}

/// Largest growth of Levenberg–Marquardt's trust region per step for pose graphs (GTSAM's λ
/// factor; the library default is Ceres' 3): the same final costs in 0–45 % fewer iterations
/// on `../shared/data/g2o` (see `solvers::Options::max_radius_increase`).
pub const MAX_RADIUS_INCREASE: f64 = 10.0;

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            objective: Objective::G2o,
            init: Initialization::File,
            solver: solvers::Options {
                max_iterations: 100,
                max_radius_increase: MAX_RADIUS_INCREASE,
                ..Default::default()
            },
            loss: None,
            group_retraction: true,
        }
    }
}

/// The machine-readable outcome (`--json`).
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// The input file.
    pub file: String,
    /// `2` or `3`.
    pub dimension: u8,
    /// Number of poses (vertices and edge endpoints).
    pub num_poses: usize,
    /// Number of edges.
    pub num_edges: usize,
    /// `g2o` or `sesync`.
    pub objective: String,
    /// The initialisation actually used.
    pub init: String,
    /// Why the initialisation differs from the requested one, if it does.
    pub init_note: Option<String>,
    /// Trust-region strategy.
    pub solver: String,
    /// Linear solver.
    pub linear_solver: String,
    /// Loss, if any.
    pub loss: Option<String>,
    /// `½Σ‖r‖²` of the optimised edges at the start.
    pub initial_cost: f64,
    /// `½Σ‖r‖²` of the optimised edges at the end.
    pub final_cost: f64,
    /// `½χ²` of the standard (g2o) edges at the end, whichever edges were optimised.
    pub final_g2o_cost: f64,
    /// Number of iterations.
    pub iterations: usize,
    /// Seconds spent in the solver.
    pub solve_time_s: f64,
    /// Seconds spent initialising.
    pub init_time_s: f64,
    /// Termination type.
    pub termination: String,
    /// The solver's message.
    pub message: String,
    /// SE-Sync's objective `F` (no ½) of the initial poses.
    pub initial_sesync_objective: f64,
    /// SE-Sync's objective `F` (no ½) of the final poses.
    pub sesync_objective: f64,
}

/// Everything a run produces.
pub struct RunOutput {
    /// The graph read.
    pub graph: PoseGraph,
    /// Initial values.
    pub initial: PoseValues,
    /// Final values.
    pub solution: PoseValues,
    /// The solver summary.
    pub summary: solvers::Summary,
    /// The report.
    pub report: Report,
}

/// The options of the linear solves of the chordal initialisation (Gauss-Newton steps).
pub fn linear_solve_options(threads: usize) -> solvers::Options {
    solvers::Options {
        max_iterations: 3,
        initial_trust_region_radius: 1e15,
        max_trust_region_radius: 1e16,
        function_tolerance: 1e-12,
        num_threads: threads,
        ..Default::default()
    }
}

/// Initial values by `init`; falls back to odometry when the file has no values. Returns the
/// values, the initialisation used and a note when it differs.
pub fn initialize(
    graph: &PoseGraph,
    init: Initialization,
    threads: usize,
) -> Result<(PoseValues, Initialization, Option<String>), String> {
    let chordal = || {
        let options = linear_solve_options(threads);
        chordal_initialization(graph, &mut |p: &mut Problem| {
            solvers::solve(p, &options)
                .map(|_| ())
                .map_err(|e| e.to_string())
        })
        .map_err(|e| e.to_string())
    };
    match init {
        Initialization::File => match values_from_file(graph) {
            Some(v) => Ok((v, Initialization::File, None)),
            None => Ok((
                odometry_initialization(graph).map_err(|e| e.to_string())?,
                Initialization::Odometry,
                Some(
                    "the file has no initial values for every vertex: initialised by composing \
                     odometry edges along a spanning tree"
                        .into(),
                ),
            )),
        },
        Initialization::Odometry => Ok((
            odometry_initialization(graph).map_err(|e| e.to_string())?,
            init,
            None,
        )),
        Initialization::Chordal => Ok((chordal()?, init, None)),
    }
}

/// The name of an initialisation.
pub fn init_name(init: Initialization) -> &'static str {
    match init {
        Initialization::File => "file",
        Initialization::Odometry => "odometry",
        Initialization::Chordal => "chordal",
    }
}

/// Loads, initialises and solves.
pub fn run(path: &Path, config: &RunConfig) -> Result<RunOutput, String> {
    let graph = read_g2o(path).map_err(|e| e.to_string())?;
    run_graph(graph, &path.display().to_string(), config)
}

/// Initialises and solves a graph already read.
pub fn run_graph(graph: PoseGraph, file: &str, config: &RunConfig) -> Result<RunOutput, String> {
    let dimension = graph
        .dimension()
        .map_err(|e| e.to_string())?
        .ok_or("empty graph")?;
    let t0 = Instant::now();
    let threads = config.solver.resolved_threads();
    let (initial, init_used, init_note) = initialize(&graph, config.init, threads)?;
    let init_time_s = t0.elapsed().as_secs_f64();
    let mut options = BuildOptions {
        objective: config.objective,
        loss: config.loss,
        ..Default::default()
    };
    if config.group_retraction {
        options.se2_retraction = factorgraph::manifold::Se2Retraction::Group;
        options.se3_retraction = factorgraph::manifold::Se3Retraction::Group;
    }
    let mut built = build_problem(&graph, &initial, &options).map_err(|e| e.to_string())?;
    let summary = solvers::solve(&mut built.problem, &config.solver).map_err(|e| e.to_string())?;
    let solution = built.values().map_err(|e| e.to_string())?;
    let report = Report {
        file: file.to_string(),
        dimension: match dimension {
            Dimension::Two => 2,
            Dimension::Three => 3,
        },
        num_poses: graph.node_ids().len(),
        num_edges: graph.edges.len(),
        objective: match config.objective {
            Objective::G2o => "g2o".into(),
            Objective::SeSync => "sesync".into(),
        },
        init: init_name(init_used).into(),
        init_note,
        solver: match config.solver.trust_region_strategy {
            solvers::TrustRegionStrategy::LevenbergMarquardt => "lm".into(),
            solvers::TrustRegionStrategy::Dogleg => "dogleg".into(),
        },
        linear_solver: config.solver.linear_solver.name().into(),
        loss: config.loss.map(|l| l.to_string()),
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        final_g2o_cost: 0.5 * g2o_chi2(&graph, &solution).map_err(|e| e.to_string())?,
        iterations: summary.num_iterations(),
        solve_time_s: summary.times.total_s,
        init_time_s,
        termination: summary.termination.name().into(),
        message: summary.message.clone(),
        initial_sesync_objective: sesync_objective(&graph, &initial).map_err(|e| e.to_string())?,
        sesync_objective: sesync_objective(&graph, &solution).map_err(|e| e.to_string())?,
    };
    Ok(RunOutput {
        graph,
        initial,
        solution,
        summary,
        report,
    })
}

/// Writes the optimised graph.
pub fn write_solution(output: &RunOutput, path: &Path) -> Result<(), String> {
    write_g2o(&output.graph.with_values(&output.solution), path).map_err(|e| e.to_string())
}
