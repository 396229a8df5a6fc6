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
mod strategy;
mod summary;

use std::time::Instant;

use factorgraph::program::{Evaluator, Program, ProgramOptions};
use factorgraph::Problem;

pub use callback::{CallbackAction, IterationCallback};
pub use covariance::{Covariance, CovarianceAlgorithm, CovarianceError, CovarianceOptions};
pub use error::SolveError;
pub use marginalize::{
    marginalize, marginalize_in_place, MarginalPrior, MarginalizationError, MarginalizationOptions,
    MarginalizationStep, Marginalizer, PriorJacobian,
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

    /// The program a Schur solver works on (eliminated blocks first, rows grouped by them) and
    /// the number of eliminated blocks.
    pub fn schur_program(
        problem: &factorgraph::Problem,
        options: &crate::Options,
    ) -> Result<(factorgraph::program::Program, usize), crate::SolveError> {
        let (order, num_e) =
            crate::ordering::schur_ordering(problem, options.linear_solver_ordering.as_deref())?;
        let program = factorgraph::program::Program::new(
            problem,
            &factorgraph::program::ProgramOptions {
                parameter_order: Some(order),
                sort_residuals_by_first_column: true,
            },
        )?;
        Ok((program, num_e))
    }
}

/// A rayon pool with `num_threads` threads, created once per thread count and reused by every
/// solve (a sliding-window estimator solves many small problems per second).
fn thread_pool(num_threads: usize) -> Result<std::sync::Arc<rayon::ThreadPool>, SolveError> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let pools = POOLS.get_or_init(|| Mutex::new(HashMap::new()));
    let mut pools = pools
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(pool) = pools.get(&num_threads) {
        return Ok(Arc::clone(pool));
    }
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(num_threads)
            .build()
            .map_err(|e| SolveError::ThreadPool(e.to_string()))?,
    );
    pools.insert(num_threads, Arc::clone(&pool));
    Ok(pool)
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
    let pool = thread_pool(num_threads)?;
    pool.install(|| {
        let mut num_e_blocks = 0;
        let program = if options.linear_solver.is_schur() {
            let (order, num_e) =
                ordering::schur_ordering(problem, options.linear_solver_ordering.as_deref())?;
            num_e_blocks = num_e;
            Program::new(
                problem,
                &ProgramOptions {
                    parameter_order: Some(order),
                    sort_residuals_by_first_column: true,
                },
            )?
        } else {
            Program::new(problem, &ProgramOptions::default())?
        };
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
        let linear_solver = linear::create(options, num_threads, num_e_blocks);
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
        let mut x = problem.state().to_vec();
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
        problem.set_state(&x)?;
        summary.times.postprocessor_s = post.elapsed().as_secs_f64();
        summary.times.total_s = start.elapsed().as_secs_f64();
        Ok(summary)
    })
}
