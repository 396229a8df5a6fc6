//! Storage record of one residual block.

use std::sync::Arc;

use crate::{CostFunction, LossFunction, ParameterBlockId};

/// A cost function, an optional loss, and the parameter blocks it reads.
#[derive(Clone)]
pub(crate) struct ResidualBlock {
    pub generation: u32,
    pub alive: bool,
    pub cost: Arc<dyn CostFunction>,
    pub loss: Option<Arc<dyn LossFunction>>,
    pub blocks: Box<[ParameterBlockId]>,
}
