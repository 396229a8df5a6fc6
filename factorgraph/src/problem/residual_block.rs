//! Storage record of one residual block, and its public read-only view.

use std::sync::Arc;

use crate::{CostFunction, LossFunction, ParameterBlockId};

/// A cost function, an optional loss, and the parameter blocks it reads.
#[derive(Clone)]
pub(crate) struct ResidualBlock {
    pub cost: Arc<dyn CostFunction>,
    pub loss: Option<Arc<dyn LossFunction>>,
    pub blocks: Box<[ParameterBlockId]>,
}

/// Read-only view of a residual block ([`Problem::residual_block`](crate::Problem::residual_block)).
#[derive(Clone, Copy)]
pub struct ResidualBlockRef<'a> {
    /// Its cost function.
    pub cost: &'a Arc<dyn CostFunction>,
    /// Its loss, if any.
    pub loss: Option<&'a Arc<dyn LossFunction>>,
    /// The parameter blocks it reads, in order.
    pub blocks: &'a [ParameterBlockId],
}

impl std::fmt::Debug for ResidualBlockRef<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ResidualBlockRef")
            .field("num_residuals", &self.cost.num_residuals())
            .field("loss", &self.loss)
            .field("blocks", &self.blocks)
            .finish()
    }
}
