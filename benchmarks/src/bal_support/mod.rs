//! Shared code of the BAL runners: solving a [`factors::bal::BalProblem`] with given
//! options, the JSON run report, peak memory, and the synthetic generator.

pub mod synthetic;

use std::sync::Arc;

use factorgraph::LossFunction;
use factors::bal::{BalBuildError, BalCost, BalProblem};
use serde::{Deserialize, Serialize};
use solvers::{IterationSummary, Options, PhaseTimes, SolveError, Summary};

/// Peak resident set size of this process (`VmHWM` in `/proc/self/status`), in MB (10⁶ bytes),
/// or `None` where it is not available.
pub fn peak_memory_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0 / 1e6)
}

/// Errors of [`solve_bal`].
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The problem could not be built.
    #[error(transparent)]
    Build(#[from] BalBuildError),
    /// The solver refused to start.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// Reading back the solution failed.
    #[error(transparent)]
    Problem(#[from] factorgraph::ProblemError),
}

/// The JSON summary of one BAL solve.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BalRunReport {
    /// Input file (or a description of a synthetic problem).
    pub problem: String,
    /// Cameras.
    pub num_cameras: usize,
    /// Points.
    pub num_points: usize,
    /// Observations.
    pub num_observations: usize,
    /// Linear solver name.
    pub linear_solver: String,
    /// Trust-region strategy.
    pub trust_region: String,
    /// Residual implementation (`analytic` or `autodiff`).
    pub cost_function: String,
    /// Loss specification (`trivial` when none).
    pub loss: String,
    /// Threads used by the solver.
    pub threads: usize,
    /// Cost at the start.
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// Iterations (Ceres' count: excluding iteration 0).
    pub iterations: usize,
    /// Solve time (the solver's total; reading the file and building the problem excluded), s.
    pub solve_time_s: f64,
    /// Time to build the `Problem` from the BAL data, s.
    pub build_time_s: f64,
    /// Mean wall time per iteration (`minimizer_s / iterations`), s.
    pub time_per_iteration_s: f64,
    /// Termination type (Ceres' spelling).
    pub termination: String,
    /// The solver's termination message.
    pub message: String,
    /// Per-phase times of the solver.
    pub times: PhaseTimes,
    /// Peak resident memory of the process after the solve, MB (`VmHWM`).
    pub peak_memory_mb: Option<f64>,
    /// Every iteration, starting with iteration 0.
    pub iteration_list: Vec<IterationSummary>,
}

/// The result of [`solve_bal`]: the solver summary, the report, and the optimised problem.
pub struct BalRun {
    /// The solver's summary.
    pub summary: Summary,
    /// The JSON-ready report.
    pub report: BalRunReport,
    /// The BAL problem with the optimised values.
    pub solved: BalProblem,
}

/// How the runners order the blocks for the Schur solvers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum BalOrdering {
    /// Leave [`Options::linear_solver_ordering`] as given (`None`: the solver picks an
    /// independent set automatically).
    #[default]
    Auto,
    /// Points in the first (eliminated) group, cameras in the second, as Ceres'
    /// `bundle_adjuster` does.
    PointsFirst,
}

/// Builds the problem from `bal` (with `loss` and the chosen residual implementation), solves it
/// with `options` (and the block ordering `ordering`) and reports.
pub fn solve_bal(
    name: &str,
    bal: &BalProblem,
    options: &Options,
    loss: Option<(Arc<dyn LossFunction>, String)>,
    cost: BalCost,
    ordering: BalOrdering,
) -> Result<BalRun, RunError> {
    let build_start = std::time::Instant::now();
    let (loss, loss_name) = match loss {
        Some((l, name)) => (Some(l), name),
        None => (None, "trivial".to_string()),
    };
    let (mut problem, cameras, points) = bal.build_problem_with(loss, cost)?;
    let build_time_s = build_start.elapsed().as_secs_f64();
    let summary = match ordering {
        BalOrdering::Auto => solvers::solve(&mut problem, options)?,
        BalOrdering::PointsFirst => {
            let options = Options {
                linear_solver_ordering: Some(vec![points.clone(), cameras.clone()]),
                ..options.clone()
            };
            solvers::solve(&mut problem, &options)?
        }
    };
    let mut solved = bal.clone();
    solved.update_from_problem(&problem, &cameras, &points)?;
    let iterations = summary.num_iterations();
    let report = BalRunReport {
        problem: name.to_string(),
        num_cameras: bal.num_cameras,
        num_points: bal.num_points,
        num_observations: bal.num_observations(),
        linear_solver: summary.linear_solver.name().to_string(),
        trust_region: format!("{:?}", summary.trust_region_strategy),
        cost_function: match cost {
            BalCost::Analytic => "analytic",
            BalCost::AutoDiff => "autodiff",
        }
        .to_string(),
        loss: loss_name,
        threads: summary.num_threads,
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        iterations,
        solve_time_s: summary.times.total_s,
        build_time_s,
        time_per_iteration_s: summary.times.minimizer_s / iterations.max(1) as f64,
        termination: summary.termination.name().to_string(),
        message: summary.message.clone(),
        times: summary.times.clone(),
        peak_memory_mb: peak_memory_mb(),
        iteration_list: summary.iterations.clone(),
    };
    Ok(BalRun {
        summary,
        report,
        solved,
    })
}
