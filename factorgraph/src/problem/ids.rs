//! Typed handles to parameter and residual blocks.

use serde::{Deserialize, Serialize};

/// Handle to a parameter block of a [`Problem`](crate::Problem).
///
/// Ids stay valid while other blocks are added or removed (a sliding window keeps its ids);
/// an id of a removed block is detected (its slot's generation changed) and reported as
/// [`ProblemError::UnknownParameterBlock`](crate::ProblemError::UnknownParameterBlock).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ParameterBlockId {
    pub(crate) index: u32,
    pub(crate) generation: u32,
}

impl ParameterBlockId {
    /// The slot index (stable for the block's lifetime; reused after removal).
    pub fn index(&self) -> usize {
        self.index as usize
    }
}

/// Handle to a residual block of a [`Problem`](crate::Problem); same validity rules as
/// [`ParameterBlockId`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ResidualBlockId {
    pub(crate) index: u32,
    pub(crate) generation: u32,
}

impl ResidualBlockId {
    /// The slot index (stable for the block's lifetime; reused after removal).
    pub fn index(&self) -> usize {
        self.index as usize
    }
}
