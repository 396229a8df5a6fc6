//! The residual-block half of [`Problem`]'s API.

use std::sync::Arc;

use super::{ParameterBlockId, Problem, ResidualBlock, ResidualBlockId, ResidualBlockRef};
use crate::{CostFunction, LossFunction, ProblemError};

impl Problem {
    /// Adds a residual block `ρ(‖r(x_1, …, x_k)‖²)`; `loss = None` is plain least squares.
    ///
    /// Checks the number and sizes of the blocks, tangent sizes for tangent-space cost functions,
    /// unknown ids and duplicates.
    pub fn add_residual_block(
        &mut self,
        cost: impl CostFunction + 'static,
        loss: Option<Box<dyn LossFunction>>,
        blocks: &[ParameterBlockId],
    ) -> Result<ResidualBlockId, ProblemError> {
        self.add_residual_block_arc(Arc::new(cost), loss.map(Arc::from), blocks)
    }

    /// [`Problem::add_residual_block`] with shared cost and loss objects.
    pub fn add_residual_block_arc(
        &mut self,
        cost: Arc<dyn CostFunction>,
        loss: Option<Arc<dyn LossFunction>>,
        blocks: &[ParameterBlockId],
    ) -> Result<ResidualBlockId, ProblemError> {
        let sizes = cost.parameter_block_sizes();
        if sizes.len() != blocks.len() {
            return Err(ProblemError::WrongNumberOfBlocks {
                expected: sizes.len(),
                actual: blocks.len(),
            });
        }
        let tangent_sizes = cost.tangent_sizes();
        if let Some(t) = tangent_sizes {
            if t.len() != blocks.len() {
                return Err(ProblemError::WrongNumberOfBlocks {
                    expected: t.len(),
                    actual: blocks.len(),
                });
            }
        }
        for (k, &id) in blocks.iter().enumerate() {
            let block = self.block(id)?;
            if block.size != sizes[k] {
                return Err(ProblemError::WrongBlockSize {
                    index: k,
                    expected: sizes[k],
                    actual: block.size,
                });
            }
            if let Some(t) = tangent_sizes {
                if t[k] != block.tangent_size() {
                    return Err(ProblemError::WrongTangentSize {
                        index: k,
                        expected: t[k],
                        actual: block.tangent_size(),
                    });
                }
            }
            if blocks[..k].contains(&id) {
                return Err(ProblemError::DuplicateBlock(id));
            }
        }
        for &id in blocks {
            self.block_mut(id)?.num_residual_blocks += 1;
        }
        self.structure_version += 1;
        Ok(self.residual_blocks.insert(ResidualBlock {
            cost,
            loss,
            blocks: blocks.into(),
        }))
    }

    /// Removes a residual block.
    pub fn remove_residual_block(&mut self, id: ResidualBlockId) -> Result<(), ProblemError> {
        let residual = self
            .residual_blocks
            .remove(id)
            .ok_or(ProblemError::UnknownResidualBlock(id))?;
        for &b in residual.blocks.iter() {
            self.block_mut(b)?.num_residual_blocks -= 1;
        }
        self.structure_version += 1;
        Ok(())
    }

    /// A view of a residual block.
    pub fn residual_block(
        &self,
        id: ResidualBlockId,
    ) -> Result<ResidualBlockRef<'_>, ProblemError> {
        let r = self.residual(id)?;
        Ok(ResidualBlockRef {
            cost: &r.cost,
            loss: r.loss.as_ref(),
            blocks: &r.blocks,
        })
    }

    /// Ids of all live residual blocks, in slot order.
    pub fn residual_block_ids(&self) -> impl Iterator<Item = ResidualBlockId> + '_ {
        self.residual_blocks.iter().map(|(id, _)| id)
    }

    /// Residual blocks that use the parameter block.
    pub fn residual_blocks_of(
        &self,
        id: ParameterBlockId,
    ) -> Result<Vec<ResidualBlockId>, ProblemError> {
        self.block(id)?;
        Ok(self
            .residual_blocks
            .iter()
            .filter(|(_, r)| r.blocks.contains(&id))
            .map(|(rid, _)| rid)
            .collect())
    }

    pub(crate) fn residual(&self, id: ResidualBlockId) -> Result<&ResidualBlock, ProblemError> {
        self.residual_blocks
            .get(id)
            .ok_or(ProblemError::UnknownResidualBlock(id))
    }
}
