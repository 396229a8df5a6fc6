//! [`Problem`]: parameter blocks, residual blocks, and their evaluation.
//!
//! The API is split by concern: `parameters.rs` (adding, removing and configuring parameter
//! blocks), `residuals.rs` (residual blocks), `evaluate.rs` (validation and
//! [`Problem::evaluate`]), `snapshot.rs` (saving and restoring the state) and
//! `evaluation_callback.rs`. Both block kinds live in one generational slot map (`slots.rs`).

mod evaluate;
mod evaluation_callback;
mod ids;
mod parameter_block;
mod parameters;
mod residual_block;
mod residuals;
mod slots;
mod snapshot;
mod typed;

use std::sync::Arc;

pub use evaluate::{EvaluateOptions, Evaluation};
pub use evaluation_callback::{EvaluationCallback, EvaluationPoint};
pub use ids::{ParameterBlockId, ResidualBlockId};
pub use residual_block::ResidualBlockRef;
pub use snapshot::StateSnapshot;

pub(crate) use evaluation_callback::{BlockSlot, EvaluationCallbacks};
pub(crate) use parameter_block::ParameterBlock;
pub(crate) use residual_block::ResidualBlock;
pub(crate) use slots::SlotMap;

/// A nonlinear least-squares problem: parameter blocks and residual blocks over them.
///
/// All parameter values live in one contiguous buffer; blocks are addressed by
/// [`ParameterBlockId`]. Blocks and residuals can be removed; ids of the others stay valid.
#[derive(Default, Clone)]
pub struct Problem {
    pub(crate) values: Vec<f64>,
    pub(crate) parameter_blocks: SlotMap<ParameterBlockId, ParameterBlock>,
    pub(crate) residual_blocks: SlotMap<ResidualBlockId, ResidualBlock>,
    /// Values in `values` that belong to removed blocks (compacted when it grows large).
    dead_values: usize,
    /// Run before every evaluation, in order.
    pub(crate) evaluation_callbacks: Vec<Arc<dyn EvaluationCallback>>,
    /// Bumped on every structural change; programs built earlier detect that they are stale.
    pub(crate) structure_version: u64,
    /// Bumped when blocks are added or removed (value offsets may move); snapshots check it.
    layout_version: u64,
}

impl std::fmt::Debug for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Problem")
            .field("num_parameter_blocks", &self.num_parameter_blocks())
            .field("num_parameters", &self.num_parameters())
            .field("num_residual_blocks", &self.num_residual_blocks())
            .field("num_residuals", &self.num_residuals())
            .field("num_evaluation_callbacks", &self.evaluation_callbacks.len())
            .finish()
    }
}

impl Problem {
    /// An empty problem.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reserves room for `parameter_blocks` more blocks holding `values` more numbers and for
    /// `residual_blocks` more residual blocks (avoids regrowing the storage when the size of a
    /// large problem is known up front).
    pub fn reserve(&mut self, parameter_blocks: usize, values: usize, residual_blocks: usize) {
        self.parameter_blocks.reserve(parameter_blocks);
        self.values.reserve(values);
        self.residual_blocks.reserve(residual_blocks);
    }

    /// Registers a callback run before every evaluation of this problem: by the solver at each
    /// trial point and by [`Problem::evaluate`] (Ceres' `Problem::Options::evaluation_callback`).
    /// Callbacks run in registration order. Programs built before this call are stale.
    pub fn add_evaluation_callback(&mut self, callback: Box<dyn EvaluationCallback>) {
        self.evaluation_callbacks.push(Arc::from(callback));
        self.structure_version += 1;
    }

    /// Number of registered evaluation callbacks.
    pub fn num_evaluation_callbacks(&self) -> usize {
        self.evaluation_callbacks.len()
    }

    /// The callbacks, shared (for programs).
    pub(crate) fn shared_evaluation_callbacks(&self) -> Option<EvaluationCallbacks> {
        (!self.evaluation_callbacks.is_empty()).then(|| self.evaluation_callbacks.clone().into())
    }

    /// Where every block slot's values live (for [`EvaluationPoint`]).
    pub(crate) fn block_slots(&self) -> Vec<BlockSlot> {
        self.parameter_blocks
            .slots()
            .map(|(generation, block)| BlockSlot {
                generation,
                alive: block.is_some(),
                offset: block.map_or(0, |b| b.offset),
                size: block.map_or(0, |b| b.size),
            })
            .collect()
    }

    // ---------------------------------------------------------------- counts

    /// Number of live parameter blocks.
    pub fn num_parameter_blocks(&self) -> usize {
        self.parameter_blocks.len()
    }

    /// Sum of the ambient sizes of the live parameter blocks.
    pub fn num_parameters(&self) -> usize {
        self.parameter_blocks.iter().map(|(_, b)| b.size).sum()
    }

    /// Number of live residual blocks.
    pub fn num_residual_blocks(&self) -> usize {
        self.residual_blocks.len()
    }

    /// Total number of residuals.
    pub fn num_residuals(&self) -> usize {
        self.residual_blocks
            .iter()
            .map(|(_, r)| r.cost.num_residuals())
            .sum()
    }

    /// Reclaims the storage of removed blocks when it exceeds half of the buffer.
    fn maybe_compact(&mut self) {
        if self.dead_values < 1024 || self.dead_values * 2 < self.values.len() {
            return;
        }
        let mut compacted = Vec::with_capacity(self.values.len() - self.dead_values);
        for block in self.parameter_blocks.values_mut() {
            let start = compacted.len();
            compacted.extend_from_slice(&self.values[block.offset..block.offset + block.size]);
            block.offset = start;
        }
        self.values = compacted;
        self.dead_values = 0;
    }
}
