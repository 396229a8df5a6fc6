//! # solvers — trust-region minimisers for `factorgraph` problems
//!
//! ```
//! use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
//! /// r = 10 − x
//! struct Quadratic;
//! impl CostFunctor for Quadratic {
//!     const NUM_RESIDUALS: usize = 1;
//!     const PARAMETER_SIZES: &'static [usize] = &[1];
//!     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
//!         r[0] = -p[0][0] + 10.0;
//!         true
//!     }
//! }
//! let mut problem = Problem::new();
//! let x = problem.add_parameter_block(&[0.5]);
//! problem.add_residual_block(AutoDiffCostFunction::<_, 1>::new(Quadratic), None, &[x]).unwrap();
//! let summary = solvers::solve(&mut problem, &solvers::Options::default()).unwrap();
//! assert!((problem.parameter_values(x).unwrap()[0] - 10.0).abs() < 1e-6);
//! println!("{summary}");
//! ```
//!
//! The pipeline: [`solve`] validates the problem, builds a [`Program`](factorgraph::program::Program)
//! (variable blocks as columns), and runs the trust-region minimiser with the chosen strategy
//! (Levenberg-Marquardt or dogleg) over the chosen linear solver.
#![warn(missing_docs)]

mod callback;
mod covariance;
mod error;
mod linear;
mod marginalize;
mod minimizer;
mod options;
mod ordering;
mod preprocess;
mod strategy;
mod summary;

use std::time::Instant;

use factorgraph::program::{self, Evaluator};
use factorgraph::Problem;

pub use callback::{CallbackAction, IterationCallback};
pub use covariance::{Covariance, CovarianceAlgorithm, CovarianceError, CovarianceOptions};
pub use error::SolveError;
pub use linear::{
    CustomLinearSolver, LinearSolver, LinearSolverContext, LinearSolverError, LinearSolverSummary,
};
pub use marginalize::{
    marginalize, marginalize_in_place, MarginalPrior, MarginalizationError, MarginalizationOptions,
    MarginalizationStep, PriorJacobian,
};
pub use options::{
    DoglegKind, FillReducingOrdering, LinearSolverKind, Options, Preconditioner,
    TrustRegionStrategy,
};
pub use summary::{IterationSummary, PhaseTimes, Summary, Termination};

/// Building blocks exposed for benchmarks and custom minimisers; not a stable API.
#[doc(hidden)]
pub mod internals {
    pub use crate::linear::schur::SchurPhases;
    pub use crate::preprocess::build_program;
}

/// Minimises `problem` from its current values and writes the result back.
///
/// Returns an error only when the solve cannot start (invalid options or problem, cost not
/// evaluable at the start); otherwise the [`Summary`] says how it ended.
pub fn solve(problem: &mut Problem, options: &Options) -> Result<Summary, SolveError> {
    solve_with_callbacks(problem, options, &mut [])
}

/// [`solve`] with iteration callbacks (called after every iteration, in order).
pub fn solve_with_callbacks(
    problem: &mut Problem,
    options: &Options,
    callbacks: &mut [&mut dyn IterationCallback],
) -> Result<Summary, SolveError> {
    let start = Instant::now();
    options.validate()?;
    problem.validate()?;
    let num_threads = options.resolved_threads();
    let pool =
        program::thread_pool(num_threads).map_err(|e| SolveError::ThreadPool(e.to_string()))?;
    pool.install(|| {
        let (program, num_e_blocks) = preprocess::build_program(problem, options)?;
        let mut summary = Summary {
            num_parameter_blocks: problem.num_parameter_blocks(),
            num_parameters: problem.num_parameters(),
            num_variable_parameter_blocks: program.blocks().len(),
            num_effective_parameters: program.num_tangent(),
            num_residual_blocks: problem.num_residual_blocks(),
            num_residuals: problem.num_residuals(),
            linear_solver: options.linear_solver,
            trust_region_strategy: options.trust_region_strategy,
            num_threads,
            is_constrained: program.has_bounds(),
            ..Default::default()
        };
        let group_sizes = preprocess::group_sizes(&program, options);
        let linear_solver = linear::create(options, num_threads, num_e_blocks, group_sizes)?;
        summary.num_eliminated_blocks = num_e_blocks;
        let mut minimizer = minimizer::Minimizer {
            program: &program,
            options,
            evaluator: Evaluator::new(&program),
            strategy: strategy::create(options),
            linear_solver,
            callbacks,
            start,
        };
        summary.times.preprocessor_s = start.elapsed().as_secs_f64();
        let minimizer_start = Instant::now();
        let mut x = program::state(problem).to_vec();
        if program.num_tangent() == 0 {
            // Nothing to optimise: report the cost.
            let mut residuals = vec![0.0; program.num_residuals()];
            let cost = minimizer
                .evaluator
                .evaluate(&program, &x, true, &mut residuals, None)
                .map_err(|_| {
                    SolveError::InitialEvaluationFailed(
                        factorgraph::ProblemError::EvaluationFailed(program.residual_block_id(0)),
                    )
                })?;
            summary.initial_cost = cost;
            summary.final_cost = cost;
            summary.termination = Termination::Convergence;
            summary.message = "No variable parameters: nothing to optimise.".into();
        } else {
            minimizer.run(&mut x, &mut summary)?;
        }
        summary.ordering = minimizer.linear_solver.ordering().to_string();
        summary.times.minimizer_s = minimizer_start.elapsed().as_secs_f64();
        let post = Instant::now();
        program::set_state(problem, &x)?;
        summary.times.postprocessor_s = post.elapsed().as_secs_f64();
        summary.times.total_s = start.elapsed().as_secs_f64();
        Ok(summary)
    })
}
