//! [`EvaluationCallback`]: user code run before every evaluation of a problem (Ceres'
//! `EvaluationCallback::PrepareForEvaluation`).
//!
//! A callback sees the point about to be evaluated (the trial values of every block, which are
//! not yet written to the problem during a solve) and may update state its cost functions share
//! with it — e.g. an IMU factor re-propagating its preintegration when the bias estimate moved,
//! without removing and re-adding residual blocks. Cost functions are then evaluated at that
//! point, in parallel; the callback runs once per evaluation, on the calling thread, before them.

use std::sync::Arc;

use super::ParameterBlockId;

/// Called before every residual (and Jacobian) evaluation: by the solver's evaluator at each
/// trial point and by [`Problem::evaluate`](crate::Problem::evaluate).
///
/// ```
/// use std::sync::atomic::{AtomicUsize, Ordering};
/// use std::sync::Arc;
/// use factorgraph::{EvaluationCallback, EvaluationPoint, EvaluateOptions, Problem};
/// struct Count(Arc<AtomicUsize>);
/// impl EvaluationCallback for Count {
///     fn prepare_for_evaluation(&self, _: &EvaluationPoint<'_>, _: bool, _: bool) {
///         self.0.fetch_add(1, Ordering::Relaxed);
///     }
/// }
/// let calls = Arc::new(AtomicUsize::new(0));
/// let mut problem = Problem::new();
/// problem.add_evaluation_callback(Box::new(Count(Arc::clone(&calls))));
/// problem.evaluate(&EvaluateOptions::default()).unwrap();
/// assert_eq!(calls.load(Ordering::Relaxed), 1);
/// ```
pub trait EvaluationCallback: Send + Sync {
    /// `point`: the values about to be evaluated; `evaluate_jacobians`: whether Jacobians are
    /// requested too; `new_point`: whether `point` differs from the previous evaluation's (it
    /// is `false` when a solver re-evaluates the accepted point for its Jacobian).
    fn prepare_for_evaluation(
        &self,
        point: &EvaluationPoint<'_>,
        evaluate_jacobians: bool,
        new_point: bool,
    );
}

/// Where a block's values live in a state vector.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockSlot {
    pub generation: u32,
    pub alive: bool,
    pub offset: usize,
    pub size: usize,
}

/// The point an evaluation is about to happen at: every block's current (trial) values.
#[derive(Clone, Copy)]
pub struct EvaluationPoint<'a> {
    pub(crate) state: &'a [f64],
    pub(crate) slots: &'a [BlockSlot],
}

impl std::fmt::Debug for EvaluationPoint<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvaluationPoint")
            .field("num_values", &self.state.len())
            .finish()
    }
}

impl<'a> EvaluationPoint<'a> {
    /// The values of block `id` at this point (constant blocks included); `None` for an id
    /// that is not in the problem.
    pub fn values(&self, id: ParameterBlockId) -> Option<&'a [f64]> {
        let slot = self.slots.get(id.index())?;
        (slot.alive && slot.generation == id.generation)
            .then(|| self.state.get(slot.offset..slot.offset + slot.size))
            .flatten()
    }
}

/// The callbacks of a problem, shared with the programs built from it.
pub(crate) type EvaluationCallbacks = Arc<[Arc<dyn EvaluationCallback>]>;
