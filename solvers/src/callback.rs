//! Iteration callbacks: observe every iteration and stop early (Ceres' `IterationCallback`).

use crate::IterationSummary;

/// What a callback asks the solver to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CallbackAction {
    /// Carry on.
    Continue,
    /// Stop now and report [`Termination::UserSuccess`](crate::Termination::UserSuccess).
    Terminate,
    /// Stop now and report [`Termination::UserFailure`](crate::Termination::UserFailure).
    Abort,
}

/// Called after every iteration (including iteration 0) with its summary.
pub trait IterationCallback: Send {
    /// Observe the iteration; return what to do next.
    fn on_iteration(&mut self, summary: &IterationSummary) -> CallbackAction;
}

impl<F: FnMut(&IterationSummary) -> CallbackAction + Send> IterationCallback for F {
    fn on_iteration(&mut self, summary: &IterationSummary) -> CallbackAction {
        self(summary)
    }
}
