//! Storage record of one parameter block.

use std::sync::Arc;

use crate::Manifold;

/// A parameter block's bookkeeping; its values live in the problem's contiguous buffer.
#[derive(Debug, Clone)]
pub(crate) struct ParameterBlock {
    /// Offset of the block's values in `Problem::values`.
    pub offset: usize,
    pub size: usize,
    pub manifold: Option<Arc<dyn Manifold>>,
    pub constant: bool,
    /// Per-coordinate bounds; `None` when the block has no bounds at all.
    pub bounds: Option<Box<[(f64, f64)]>>,
    /// Number of live residual blocks that use this block.
    pub num_residual_blocks: usize,
}

impl ParameterBlock {
    pub fn tangent_size(&self) -> usize {
        self.manifold
            .as_ref()
            .map_or(self.size, |m| m.tangent_size())
    }
}
