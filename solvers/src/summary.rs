//! What a solve did: Ceres-like brief and full reports.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::options::{LinearSolverKind, TrustRegionStrategy};

/// Why the solver stopped (Ceres' `TerminationType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Termination {
    /// A tolerance (function, gradient or parameter) was met.
    Convergence,
    /// The iteration or time limit was hit first.
    #[default]
    NoConvergence,
    /// The solver could not make progress (linear solver failure, invalid steps, tiny radius).
    Failure,
    /// A callback asked to stop and keep the result.
    UserSuccess,
    /// A callback aborted.
    UserFailure,
}

impl Termination {
    /// Ceres' spelling (`CONVERGENCE`, `NO_CONVERGENCE`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Convergence => "CONVERGENCE",
            Self::NoConvergence => "NO_CONVERGENCE",
            Self::Failure => "FAILURE",
            Self::UserSuccess => "USER_SUCCESS",
            Self::UserFailure => "USER_FAILURE",
        }
    }

    /// Whether the final parameters are usable (everything but `Failure` / `UserFailure`).
    pub fn is_usable(&self) -> bool {
        !matches!(self, Self::Failure | Self::UserFailure)
    }
}

/// One iteration of the trust-region loop (Ceres' `IterationSummary`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationSummary {
    /// Iteration number (0 is the initial point).
    pub iteration: usize,
    /// Cost after the iteration (at the accepted point).
    pub cost: f64,
    /// Decrease of the cost in this iteration (0 if the step was rejected).
    pub cost_change: f64,
    /// `‖g‖∞` of the (unscaled) gradient at the accepted point.
    pub gradient_max_norm: f64,
    /// `‖g‖₂`.
    pub gradient_norm: f64,
    /// `‖δ‖₂` of the step tried.
    pub step_norm: f64,
    /// Gain ratio: actual / predicted decrease.
    pub relative_decrease: f64,
    /// Trust-region radius after the update.
    pub trust_region_radius: f64,
    /// Whether the step could be evaluated.
    pub step_is_valid: bool,
    /// Whether the step was accepted.
    pub step_is_successful: bool,
    /// Iterations of the linear solver (1 for direct solvers).
    pub linear_solver_iterations: usize,
    /// Wall time of this iteration, seconds.
    pub iteration_time_s: f64,
    /// Wall time of the linear solve, seconds.
    pub step_solver_time_s: f64,
    /// Wall time since the solve started, seconds.
    pub cumulative_time_s: f64,
}

impl IterationSummary {
    /// The column header matching [`IterationSummary::log_line`].
    pub fn log_header() -> &'static str {
        "iter      cost      cost_change  |gradient|   |step|    tr_ratio  tr_radius  ls_iter  iter_time  total_time"
    }

    /// A Ceres-style progress line.
    pub fn log_line(&self) -> String {
        format!(
            "{:4} {} {:>11} {:>11} {:>10} {:>10} {:>10} {:>7} {:>10} {:>10}",
            self.iteration,
            Sci(self.cost, 6),
            Sci(self.cost_change, 2),
            Sci(self.gradient_max_norm, 2),
            Sci(self.step_norm, 2),
            Sci(self.relative_decrease, 2),
            Sci(self.trust_region_radius, 2),
            self.linear_solver_iterations,
            Sci(self.iteration_time_s, 2),
            Sci(self.cumulative_time_s, 2),
        )
    }
}

/// Scientific notation with a fixed number of digits and a two-digit exponent (`1.23e+04`).
struct Sci(f64, usize);

impl fmt::Display for Sci {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = format!("{:.*e}", self.1, self.0);
        match s.split_once('e') {
            Some((mantissa, exp)) => {
                let (sign, digits) = match exp.strip_prefix('-') {
                    Some(d) => ('-', d),
                    None => ('+', exp),
                };
                f.pad(&format!("{mantissa}e{sign}{digits:0>2}"))
            }
            None => f.pad(&s),
        }
    }
}

/// Wall times of the solver's phases, seconds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseTimes {
    /// Validation, program construction, symbolic analysis.
    pub preprocessor_s: f64,
    /// Residual-only evaluations (candidate points).
    pub residual_evaluation_s: f64,
    /// Residual and Jacobian evaluations.
    pub jacobian_evaluation_s: f64,
    /// Linear solves (including forming the normal equations).
    pub linear_solver_s: f64,
    /// The whole minimiser loop.
    pub minimizer_s: f64,
    /// Writing the result back.
    pub postprocessor_s: f64,
    /// From the call to its return.
    pub total_s: f64,
}

/// The report of a solve (Ceres' `Solver::Summary`). `Display` prints the brief report;
/// [`Summary::full_report`] the full one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Why the solver stopped.
    pub termination: Termination,
    /// A sentence saying which criterion ended the solve.
    pub message: String,
    /// Cost at the start, `½ Σ ρ(‖r‖²)`.
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// Every iteration, starting with iteration 0 (the initial point).
    pub iterations: Vec<IterationSummary>,
    /// Accepted steps.
    pub num_successful_steps: usize,
    /// Rejected steps (including invalid ones).
    pub num_unsuccessful_steps: usize,
    /// Steps whose evaluation failed.
    pub num_invalid_steps: usize,
    /// Residual-only evaluations.
    pub num_residual_evaluations: usize,
    /// Jacobian evaluations.
    pub num_jacobian_evaluations: usize,
    /// Linear solves.
    pub num_linear_solves: usize,
    /// Phase times.
    pub times: PhaseTimes,
    /// Parameter blocks in the problem.
    pub num_parameter_blocks: usize,
    /// Parameters (ambient) in the problem.
    pub num_parameters: usize,
    /// Variable parameter blocks after removing constant ones.
    pub num_variable_parameter_blocks: usize,
    /// Tangent dimension of the variable blocks.
    pub num_effective_parameters: usize,
    /// Residual blocks.
    pub num_residual_blocks: usize,
    /// Residuals.
    pub num_residuals: usize,
    /// Linear solver used.
    pub linear_solver: LinearSolverKind,
    /// Trust-region strategy used.
    pub trust_region_strategy: TrustRegionStrategy,
    /// Threads used.
    pub num_threads: usize,
    /// Blocks eliminated by the Schur solvers.
    pub num_eliminated_blocks: usize,
    /// Fill-reducing ordering used by the linear solver (e.g. `AMD`), if any.
    pub ordering: String,
    /// Whether some block has bounds.
    pub is_constrained: bool,
}

impl Summary {
    /// Number of iterations performed (excluding iteration 0), as Ceres counts them.
    pub fn num_iterations(&self) -> usize {
        self.iterations.len().saturating_sub(1)
    }

    /// Whether the result is usable.
    pub fn is_solution_usable(&self) -> bool {
        self.termination.is_usable()
    }

    /// A full report in the layout of Ceres' `Summary::FullReport`.
    pub fn full_report(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "\nSolver Summary\n");
        let _ = writeln!(s, "{:<30}{:>14}{:>14}", "", "Original", "Reduced");
        let _ = writeln!(
            s,
            "{:<30}{:>14}{:>14}",
            "Parameter blocks", self.num_parameter_blocks, self.num_variable_parameter_blocks
        );
        let _ = writeln!(
            s,
            "{:<30}{:>14}{:>14}",
            "Parameters", self.num_parameters, self.num_effective_parameters
        );
        let _ = writeln!(
            s,
            "{:<30}{:>14}{:>14}",
            "Residual blocks", self.num_residual_blocks, self.num_residual_blocks
        );
        let _ = writeln!(
            s,
            "{:<30}{:>14}{:>14}",
            "Residuals", self.num_residuals, self.num_residuals
        );
        let _ = writeln!(s);
        let _ = writeln!(s, "Minimizer                     TRUST_REGION");
        let _ = writeln!(
            s,
            "Trust region strategy         {:?}",
            self.trust_region_strategy
        );
        let _ = writeln!(
            s,
            "Linear solver                 {}",
            self.linear_solver.name()
        );
        if self.linear_solver.is_schur() {
            let _ = writeln!(
                s,
                "Schur structure               {} eliminated, {} reduced blocks",
                self.num_eliminated_blocks,
                self.num_variable_parameter_blocks - self.num_eliminated_blocks
            );
        }
        if !self.ordering.is_empty() {
            let _ = writeln!(s, "Fill-reducing ordering        {}", self.ordering);
        }
        let _ = writeln!(s, "Threads                       {}", self.num_threads);
        let _ = writeln!(
            s,
            "Bounds constraints            {}",
            if self.is_constrained { "yes" } else { "no" }
        );
        let _ = writeln!(s);
        let _ = writeln!(s, "Cost:");
        let _ = writeln!(
            s,
            "Initial                       {}",
            Sci(self.initial_cost, 6)
        );
        let _ = writeln!(
            s,
            "Final                         {}",
            Sci(self.final_cost, 6)
        );
        let _ = writeln!(
            s,
            "Change                        {}",
            Sci(self.initial_cost - self.final_cost, 6)
        );
        let _ = writeln!(s);
        let _ = writeln!(s, "Minimizer iterations          {}", self.num_iterations());
        let _ = writeln!(
            s,
            "Successful steps              {}",
            self.num_successful_steps
        );
        let _ = writeln!(
            s,
            "Unsuccessful steps            {}",
            self.num_unsuccessful_steps
        );
        if self.num_invalid_steps > 0 {
            let _ = writeln!(
                s,
                "Invalid steps                 {}",
                self.num_invalid_steps
            );
        }
        let _ = writeln!(s);
        let t = &self.times;
        let _ = writeln!(s, "Time (in seconds):");
        let _ = writeln!(
            s,
            "Preprocessor                  {:>10.6}",
            t.preprocessor_s
        );
        let _ = writeln!(
            s,
            "  Residual only evaluation    {:>10.6} ({})",
            t.residual_evaluation_s, self.num_residual_evaluations
        );
        let _ = writeln!(
            s,
            "  Jacobian & residual eval.   {:>10.6} ({})",
            t.jacobian_evaluation_s, self.num_jacobian_evaluations
        );
        let _ = writeln!(
            s,
            "  Linear solver               {:>10.6} ({})",
            t.linear_solver_s, self.num_linear_solves
        );
        let _ = writeln!(s, "Minimizer                     {:>10.6}", t.minimizer_s);
        let _ = writeln!(
            s,
            "Postprocessor                 {:>10.6}",
            t.postprocessor_s
        );
        let _ = writeln!(s, "Total                         {:>10.6}", t.total_s);
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "Termination:                  {} ({})",
            self.termination.name(),
            self.message
        );
        s
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Solver report: iterations: {}, initial cost: {}, final cost: {}, time: {:.4} s, termination: {}",
            self.num_iterations(),
            Sci(self.initial_cost, 6),
            Sci(self.final_cost, 6),
            self.times.total_s,
            self.termination.name()
        )
    }
}
