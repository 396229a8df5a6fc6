//! The trust-region loop (Ceres' `TrustRegionMinimizer`), with its termination tests as small
//! named functions.

use std::time::Instant;

use factorgraph::program::{BlockSparseMatrix, EvaluationFailure, Evaluator, Program};
use factorgraph::ProblemError;

use crate::callback::{CallbackAction, IterationCallback};
use crate::linear::LinearSolver;
use crate::strategy::{StepOutcome, Strategy};
use crate::{IterationSummary, Options, SolveError, Summary, Termination};

/// Everything the loop works on.
pub(crate) struct Minimizer<'a, 'b> {
    pub program: &'a Program,
    pub options: &'a Options,
    pub evaluator: Evaluator,
    pub strategy: Box<dyn Strategy>,
    pub linear_solver: Box<dyn LinearSolver>,
    pub callbacks: &'a mut [&'b mut dyn IterationCallback],
    pub start: Instant,
}

fn to_problem_error(program: &Program, failure: EvaluationFailure) -> ProblemError {
    match failure {
        EvaluationFailure::Residual(k) | EvaluationFailure::Jacobian(k) => {
            ProblemError::EvaluationFailed(program.residual_block_id(k))
        }
        EvaluationFailure::Manifold(k) => ProblemError::ManifoldFailed(program.blocks()[k].id()),
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn max_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// `−(m(step) − m(0))` of the Gauss-Newton model `m(s) = ½‖J s + r‖²`: positive when the
/// step reduces the model.
fn model_decrease(
    jacobian: &BlockSparseMatrix,
    step: &[f64],
    residuals: &[f64],
    model: &mut [f64],
) -> f64 {
    jacobian.multiply(step, model);
    -model
        .iter()
        .zip(residuals)
        .map(|(mr, r)| mr * (r + 0.5 * mr))
        .sum::<f64>()
}

/// Zeroes the (already scaled) Jacobian columns, scales and column norms of newly held
/// coordinates (`held` and a non-zero scale).
fn hold_columns(
    held: &[bool],
    jacobian: &mut BlockSparseMatrix,
    scale: &mut [f64],
    column_norms: &mut [f64],
    mask: &mut [f64],
) {
    for (((h, s), c), m) in held
        .iter()
        .zip(scale.iter_mut())
        .zip(column_norms.iter_mut())
        .zip(mask.iter_mut())
    {
        *m = 1.0;
        if *h && *s != 0.0 {
            *m = 0.0;
            *s = 0.0;
            *c = 0.0;
        }
    }
    jacobian.scale_columns(mask);
}

/// The end of a solve: why, and a sentence.
struct Stop(Termination, String);

impl Minimizer<'_, '_> {
    /// Runs the loop from `x` (the problem state); leaves the best point in `x`.
    pub fn run(&mut self, x: &mut Vec<f64>, summary: &mut Summary) -> Result<(), SolveError> {
        let program = self.program;
        let n = program.num_tangent();
        let m = program.num_residuals();
        let mut residuals = vec![0.0; m];
        // Also the scratch of `model_decrease` (J·step), which runs before the candidate is
        // evaluated into it: one vector of the residual dimension less.
        let mut candidate_residuals = vec![0.0; m];
        let mut jacobian: BlockSparseMatrix = program.jacobian_structure().create_matrix();
        // The candidate's Jacobian, with `Options::jacobian_with_candidate`.
        let mut candidate_jacobian: Option<BlockSparseMatrix> = self
            .options
            .jacobian_with_candidate
            .then(|| program.jacobian_structure().create_matrix());
        let mut gradient = vec![0.0; n];
        let mut scale = vec![1.0; n];
        // diag(JᵀJ) of the scaled Jacobian, for the strategy.
        let mut column_norms = vec![0.0; n];
        let mut step = vec![0.0; n];
        let mut delta = vec![0.0; n];
        let mut x_new = vec![0.0; x.len()];
        let mut work = vec![0.0; x.len()];
        let mut held = vec![false; if program.has_bounds() { n } else { 0 }];
        let mut mask = vec![1.0; held.len()];
        let mut trial_step = vec![0.0; held.len()];

        let t = Instant::now();
        let mut cost = self
            .evaluator
            .evaluate(program, x, true, &mut residuals, Some(&mut jacobian))
            .map_err(|f| SolveError::InitialEvaluationFailed(to_problem_error(program, f)))?;
        summary.times.jacobian_evaluation_s += t.elapsed().as_secs_f64();
        summary.num_jacobian_evaluations += 1;
        summary.initial_cost = cost;
        summary.final_cost = cost;
        jacobian.transpose_multiply(&residuals, &mut gradient);
        let mut gradient_max_norm =
            self.projected_gradient_max_norm(x, &gradient, &mut work, &mut delta);
        self.compute_scale(&jacobian, &mut scale, &mut column_norms);
        self.hold_active_bounds(x, &gradient, &mut held, &mut scale, &mut column_norms);

        let mut iteration = IterationSummary {
            iteration: 0,
            cost,
            gradient_max_norm,
            gradient_norm: norm(&gradient),
            trust_region_radius: self.strategy.radius(),
            step_is_valid: true,
            step_is_successful: true,
            cumulative_time_s: self.start.elapsed().as_secs_f64(),
            ..Default::default()
        };
        if let Some(stop) = self.record(summary, &iteration) {
            return self.finish(summary, stop);
        }
        if gradient_max_norm <= self.options.gradient_tolerance {
            return self.finish(
                summary,
                Stop(
                    Termination::Convergence,
                    format!(
                        "Gradient tolerance reached. Gradient max norm: {gradient_max_norm:.3e} <= {:.3e}",
                        self.options.gradient_tolerance
                    ),
                ),
            );
        }
        let mut consecutive_invalid = 0;
        let mut jacobian_scaled = false;
        loop {
            let iteration_start = Instant::now();
            if let Some(stop) = self.limits_reached(summary) {
                return self.finish(summary, stop);
            }
            if !jacobian_scaled {
                jacobian.scale_columns(&scale);
                jacobian_scaled = true;
            }
            iteration = IterationSummary {
                iteration: iteration.iteration + 1,
                cost,
                gradient_max_norm,
                gradient_norm: norm(&gradient),
                ..Default::default()
            };
            let t = Instant::now();
            let outcome = loop {
                let outcome = self.strategy.compute_step(
                    &jacobian,
                    &residuals,
                    &column_norms,
                    self.linear_solver.as_mut(),
                    &mut step,
                );
                // Coordinates on a bound that this step would push out of the box join the
                // active set, and the step is recomputed on the remaining free coordinates.
                if held.is_empty() || !matches!(outcome, StepOutcome::Ok { .. }) {
                    break outcome;
                }
                for ((d, s), sc) in delta.iter_mut().zip(&step).zip(&scale) {
                    *d = s * sc;
                }
                if !program.plus_unprojected(x, &delta, &mut x_new)
                    || program.hold_blocked(x, &x_new, &mut held) == 0
                {
                    break outcome;
                }
                summary.num_linear_solves += 1;
                hold_columns(
                    &held,
                    &mut jacobian,
                    &mut scale,
                    &mut column_norms,
                    &mut mask,
                );
                self.strategy.structure_changed();
            };
            let solve_time = t.elapsed().as_secs_f64();
            summary.times.linear_solver_s += solve_time;
            summary.num_linear_solves += 1;
            iteration.step_solver_time_s = solve_time;
            let mut valid = match outcome {
                StepOutcome::Ok {
                    linear_solver_iterations,
                } => {
                    iteration.linear_solver_iterations = linear_solver_iterations;
                    step.iter().all(|v| v.is_finite())
                }
                StepOutcome::Failure(message) => {
                    log::debug!("linear solver failed, shrinking the trust region: {message}");
                    false
                }
                StepOutcome::Fatal(message) => {
                    return self.finish(
                        summary,
                        Stop(
                            Termination::Failure,
                            format!("Linear solver fatal error: {message}"),
                        ),
                    );
                }
            };
            let mut model_cost_change = 0.0;
            if valid {
                for ((d, s), sc) in delta.iter_mut().zip(&step).zip(&scale) {
                    *d = s * sc;
                }
                valid = program.plus(x, &delta, &mut x_new);
                if valid && program.has_bounds() {
                    // The projected step is what is actually taken: measure the model on it.
                    trial_step.copy_from_slice(&step);
                    valid = self.project_step(x, &x_new, &scale, &mut delta, &mut step);
                    if valid
                        && !(model_decrease(&jacobian, &step, &residuals, &mut candidate_residuals)
                            > 0.0)
                    {
                        // Clipping turned the step into a model increase (the bound is
                        // coupled to free coordinates): take the step back to where it
                        // first meets a bound instead. Along the segment the quadratic
                        // model decreases, since it is convex and the full step reduced it.
                        for ((d, s), sc) in delta.iter_mut().zip(&trial_step).zip(&scale) {
                            *d = s * sc;
                        }
                        valid = program.plus_unprojected(x, &delta, &mut work);
                        let alpha = program.feasible_fraction(x, &work);
                        valid &= alpha > 0.0;
                        if valid {
                            delta.iter_mut().for_each(|d| *d *= alpha);
                            valid = program.plus(x, &delta, &mut x_new)
                                && self.project_step(x, &x_new, &scale, &mut delta, &mut step);
                        }
                    }
                }
                if valid {
                    model_cost_change =
                        model_decrease(&jacobian, &step, &residuals, &mut candidate_residuals);
                    valid = model_cost_change > 0.0 && model_cost_change.is_finite();
                }
            }
            iteration.step_norm = if valid { norm(&delta) } else { 0.0 };
            if valid {
                let x_norm = program.state_norm(x);
                let tolerance =
                    self.options.parameter_tolerance * (x_norm + self.options.parameter_tolerance);
                if iteration.step_norm <= tolerance {
                    iteration.step_is_valid = true;
                    iteration.trust_region_radius = self.strategy.radius();
                    self.finish_iteration(summary, &mut iteration, iteration_start);
                    return self.finish(
                        summary,
                        Stop(
                            Termination::Convergence,
                            format!(
                                "Parameter tolerance reached. Relative step norm: {:.3e} <= {:.3e}",
                                iteration.step_norm / (x_norm + self.options.parameter_tolerance),
                                self.options.parameter_tolerance
                            ),
                        ),
                    );
                }
            }
            let mut new_cost = f64::NAN;
            if valid {
                let t = Instant::now();
                let result = self.evaluator.evaluate(
                    program,
                    &x_new,
                    true,
                    &mut candidate_residuals,
                    candidate_jacobian.as_mut(),
                );
                if candidate_jacobian.is_some() {
                    summary.times.jacobian_evaluation_s += t.elapsed().as_secs_f64();
                    summary.num_jacobian_evaluations += 1;
                } else {
                    summary.times.residual_evaluation_s += t.elapsed().as_secs_f64();
                    summary.num_residual_evaluations += 1;
                }
                match result {
                    Ok(c) if c.is_finite() => new_cost = c,
                    _ => valid = false,
                }
            }
            iteration.step_is_valid = valid;
            if !valid {
                consecutive_invalid += 1;
                summary.num_invalid_steps += 1;
                summary.num_unsuccessful_steps += 1;
                self.strategy.step_is_invalid();
                iteration.trust_region_radius = self.strategy.radius();
                if let Some(stop) = self.finish_iteration(summary, &mut iteration, iteration_start)
                {
                    return self.finish(summary, stop);
                }
                if consecutive_invalid > self.options.max_num_consecutive_invalid_steps {
                    return self.finish(
                        summary,
                        Stop(
                            Termination::Failure,
                            format!(
                                "Number of consecutive invalid steps more than max_num_consecutive_invalid_steps: {}",
                                self.options.max_num_consecutive_invalid_steps
                            ),
                        ),
                    );
                }
                if let Some(stop) = self.radius_too_small() {
                    return self.finish(summary, stop);
                }
                continue;
            }
            consecutive_invalid = 0;
            let actual = cost - new_cost;
            let quality = actual / model_cost_change;
            iteration.relative_decrease = quality;
            if quality > self.options.min_relative_decrease {
                // Accept: move, re-linearise.
                std::mem::swap(x, &mut x_new);
                let previous_cost = cost;
                let result = match candidate_jacobian.as_mut() {
                    // Residuals and Jacobian at x were evaluated with the candidate.
                    Some(candidate) => {
                        std::mem::swap(&mut jacobian, candidate);
                        std::mem::swap(&mut residuals, &mut candidate_residuals);
                        Ok(new_cost)
                    }
                    None => {
                        let t = Instant::now();
                        let result = self.evaluator.evaluate(
                            program,
                            x,
                            true,
                            &mut residuals,
                            Some(&mut jacobian),
                        );
                        summary.times.jacobian_evaluation_s += t.elapsed().as_secs_f64();
                        summary.num_jacobian_evaluations += 1;
                        result
                    }
                };
                match result {
                    Ok(c) => cost = c,
                    Err(f) => {
                        // The residuals evaluated a moment ago; the Jacobian did not.
                        std::mem::swap(x, &mut x_new);
                        return self.finish(
                            summary,
                            Stop(
                                Termination::Failure,
                                format!(
                                    "Jacobian evaluation failed: {}",
                                    to_problem_error(program, f)
                                ),
                            ),
                        );
                    }
                }
                jacobian_scaled = false;
                jacobian.transpose_multiply(&residuals, &mut gradient);
                self.compute_scale(&jacobian, &mut scale, &mut column_norms);
                self.hold_active_bounds(x, &gradient, &mut held, &mut scale, &mut column_norms);
                gradient_max_norm =
                    self.projected_gradient_max_norm(x, &gradient, &mut work, &mut delta);
                self.strategy.step_accepted(quality);
                summary.num_successful_steps += 1;
                summary.final_cost = cost;
                iteration.step_is_successful = true;
                iteration.cost = cost;
                iteration.cost_change = previous_cost - cost;
                iteration.gradient_max_norm = gradient_max_norm;
                iteration.gradient_norm = norm(&gradient);
                iteration.trust_region_radius = self.strategy.radius();
                if let Some(stop) = self.finish_iteration(summary, &mut iteration, iteration_start)
                {
                    return self.finish(summary, stop);
                }
                if gradient_max_norm <= self.options.gradient_tolerance {
                    return self.finish(
                        summary,
                        Stop(
                            Termination::Convergence,
                            format!(
                                "Gradient tolerance reached. Gradient max norm: {gradient_max_norm:.3e} <= {:.3e}",
                                self.options.gradient_tolerance
                            ),
                        ),
                    );
                }
                let relative_change = (previous_cost - cost).abs() / previous_cost;
                if relative_change <= self.options.function_tolerance {
                    return self.finish(
                        summary,
                        Stop(
                            Termination::Convergence,
                            format!(
                                "Function tolerance reached. |cost_change|/cost: {relative_change:.3e} <= {:.3e}",
                                self.options.function_tolerance
                            ),
                        ),
                    );
                }
            } else {
                self.strategy.step_rejected(quality);
                summary.num_unsuccessful_steps += 1;
                iteration.trust_region_radius = self.strategy.radius();
                if let Some(stop) = self.finish_iteration(summary, &mut iteration, iteration_start)
                {
                    return self.finish(summary, stop);
                }
                if let Some(stop) = self.radius_too_small() {
                    return self.finish(summary, stop);
                }
            }
        }
    }

    /// `‖x ⊟ Π(x ⊞ −g)‖∞`: the gradient's max norm, honouring bounds.
    fn projected_gradient_max_norm(
        &self,
        x: &[f64],
        gradient: &[f64],
        work: &mut [f64],
        delta: &mut [f64],
    ) -> f64 {
        if !self.program.has_bounds() {
            return max_norm(gradient);
        }
        let minus_g: Vec<f64> = gradient.iter().map(|g| -g).collect();
        if self.program.plus(x, &minus_g, work) && self.program.minus(work, x, delta) {
            max_norm(delta)
        } else {
            max_norm(gradient)
        }
    }

    /// `δ = x_new ⊟ x` and the scaled step `δ / s` it corresponds to (0 where a coordinate is
    /// held: its column of the scaled Jacobian is zero, so it does not enter the model).
    fn project_step(
        &self,
        x: &[f64],
        x_new: &[f64],
        scale: &[f64],
        delta: &mut [f64],
        step: &mut [f64],
    ) -> bool {
        if !self.program.minus(x_new, x, delta) {
            return false;
        }
        for ((s, d), sc) in step.iter_mut().zip(delta.iter()).zip(scale) {
            *s = if *sc == 0.0 { 0.0 } else { d / sc };
        }
        true
    }

    /// Active set for bounds (a projected Newton step, Bertsekas 1982): the tangent coordinates
    /// sitting on a bound that the gradient pushes outward ([`Program::held_by_bounds`]) get a
    /// zero column scale, so the scaled Jacobian has zero columns there and the step is computed
    /// on the free coordinates only (LM's and dogleg's diagonal keep the system regular, and the
    /// held step is exactly 0). The step is still projected onto the box afterwards for the
    /// coordinates that are free. Without this, a bound coupled to free coordinates makes every
    /// step try to cross it; the clipped steps creep along the face and the solver stops short
    /// of the constrained minimum.
    fn hold_active_bounds(
        &self,
        x: &[f64],
        gradient: &[f64],
        held: &mut [bool],
        scale: &mut [f64],
        column_norms: &mut [f64],
    ) {
        if held.is_empty() || self.program.held_by_bounds(x, gradient, held) == 0 {
            return;
        }
        for ((h, s), c) in held
            .iter()
            .zip(scale.iter_mut())
            .zip(column_norms.iter_mut())
        {
            if *h {
                *s = 0.0;
                *c = 0.0;
            }
        }
    }

    /// Jacobi scaling `sⱼ = 1 / (1 + ‖Jⱼ‖)` (or ones), and `diag((JS)ᵀ(JS)) = sⱼ² ‖Jⱼ‖²`.
    fn compute_scale(
        &self,
        jacobian: &BlockSparseMatrix,
        scale: &mut [f64],
        column_norms: &mut [f64],
    ) {
        jacobian.squared_column_norms(column_norms);
        if !self.options.jacobi_scaling {
            scale.fill(1.0);
            return;
        }
        for (s, c) in scale.iter_mut().zip(column_norms.iter_mut()) {
            *s = 1.0 / (1.0 + c.sqrt());
            *c *= *s * *s;
        }
    }

    fn limits_reached(&self, summary: &Summary) -> Option<Stop> {
        let iterations = summary.iterations.len().saturating_sub(1);
        if iterations >= self.options.max_iterations {
            return Some(Stop(
                Termination::NoConvergence,
                format!(
                    "Maximum number of iterations reached. Number of iterations: {iterations}."
                ),
            ));
        }
        let elapsed = self.start.elapsed().as_secs_f64();
        if elapsed >= self.options.max_solver_time_s {
            return Some(Stop(
                Termination::NoConvergence,
                format!("Maximum solver time reached. Total solver time: {elapsed:.3} s."),
            ));
        }
        None
    }

    fn radius_too_small(&self) -> Option<Stop> {
        let radius = self.strategy.radius();
        (radius < self.options.min_trust_region_radius).then(|| {
            Stop(
                Termination::Convergence,
                format!(
                    "Minimum trust region radius reached. Trust region radius: {radius:.3e} <= {:.3e}",
                    self.options.min_trust_region_radius
                ),
            )
        })
    }

    fn finish_iteration(
        &mut self,
        summary: &mut Summary,
        iteration: &mut IterationSummary,
        start: Instant,
    ) -> Option<Stop> {
        iteration.iteration_time_s = start.elapsed().as_secs_f64();
        iteration.cumulative_time_s = self.start.elapsed().as_secs_f64();
        self.record(summary, iteration)
    }

    /// Logs the iteration, stores it and runs the callbacks.
    fn record(&mut self, summary: &mut Summary, iteration: &IterationSummary) -> Option<Stop> {
        if self.options.progress_to_stdout {
            if iteration.iteration == 0 {
                println!("{}", IterationSummary::log_header());
            }
            println!("{}", iteration.log_line());
        }
        log::debug!("{}", iteration.log_line());
        summary.iterations.push(iteration.clone());
        for callback in self.callbacks.iter_mut() {
            match callback.on_iteration(iteration) {
                CallbackAction::Continue => {}
                CallbackAction::Terminate => {
                    return Some(Stop(
                        Termination::UserSuccess,
                        "User callback asked to terminate.".into(),
                    ))
                }
                CallbackAction::Abort => {
                    return Some(Stop(
                        Termination::UserFailure,
                        "User callback aborted the solve.".into(),
                    ))
                }
            }
        }
        None
    }

    fn finish(&self, summary: &mut Summary, stop: Stop) -> Result<(), SolveError> {
        summary.termination = stop.0;
        summary.message = stop.1;
        Ok(())
    }
}
