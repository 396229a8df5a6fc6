//! Trust-region strategies: how a step is computed from the (scaled) Jacobian, and how the radius
//! reacts to the gain ratio.

mod dogleg;
mod levenberg_marquardt;

use factorgraph::program::BlockSparseMatrix;

pub(crate) use dogleg::DoglegStrategy;
pub(crate) use levenberg_marquardt::LevenbergMarquardtStrategy;

use crate::linear::LinearSolver;
use crate::options::{Options, TrustRegionStrategy as Kind};

/// Outcome of a step computation.
#[derive(Debug, Clone)]
pub(crate) enum StepOutcome {
    /// A step was computed.
    Ok { linear_solver_iterations: usize },
    /// The linear solver failed at this radius: treat as an invalid step.
    Failure(String),
    /// Unrecoverable.
    Fatal(String),
}

/// A trust-region strategy (Ceres' `TrustRegionStrategy`).
pub(crate) trait Strategy: Send {
    /// Computes `step` (in the scaled coordinates of `jacobian`) for the model
    /// `½‖J step + r‖²` within the current radius. `column_norms` holds `diag(JᵀJ)` of the
    /// (scaled) Jacobian.
    fn compute_step(
        &mut self,
        jacobian: &BlockSparseMatrix,
        residuals: &[f64],
        column_norms: &[f64],
        linear_solver: &mut dyn LinearSolver,
        step: &mut [f64],
    ) -> StepOutcome;
    /// The step was accepted with gain ratio `quality`.
    fn step_accepted(&mut self, quality: f64);
    /// The step was rejected with gain ratio `quality`.
    fn step_rejected(&mut self, quality: f64);
    /// The step could not be evaluated (or the linear solver failed).
    fn step_is_invalid(&mut self);
    /// The Jacobian's columns changed without a new linearisation (bound constraints joined
    /// the active set): drop anything cached from the previous step computation.
    fn structure_changed(&mut self) {}
    /// Current radius.
    fn radius(&self) -> f64;
}

pub(crate) fn create(options: &Options) -> Box<dyn Strategy> {
    match options.trust_region_strategy {
        Kind::LevenbergMarquardt => Box::new(LevenbergMarquardtStrategy::new(options)),
        Kind::Dogleg => Box::new(DoglegStrategy::new(options)),
    }
}
