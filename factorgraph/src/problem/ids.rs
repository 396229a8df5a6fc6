//! Typed handles to parameter and residual blocks.

use serde::{Deserialize, Serialize};

use super::slots::SlotId;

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

impl SlotId for ParameterBlockId {
    #[inline]
    fn from_parts(index: u32, generation: u32) -> Self {
        Self { index, generation }
    }
    #[inline]
    fn slot(self) -> u32 {
        self.index
    }
    #[inline]
    fn generation(self) -> u32 {
        self.generation
    }
}

impl SlotId for ResidualBlockId {
    #[inline]
    fn from_parts(index: u32, generation: u32) -> Self {
        Self { index, generation }
    }
    #[inline]
    fn slot(self) -> u32 {
        self.index
    }
    #[inline]
    fn generation(self) -> u32 {
        self.generation
    }
}
