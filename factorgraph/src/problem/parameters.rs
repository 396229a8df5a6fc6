//! The parameter-block half of [`Problem`]'s API: adding, removing, manifolds, constancy,
//! bounds and values.

use std::sync::Arc;

use super::{ParameterBlock, ParameterBlockId, Problem, ResidualBlockId};
use crate::{Manifold, ProblemError};

impl Problem {
    /// Adds a parameter block holding a copy of `values`; returns its id.
    ///
    /// Values are validated (finite, non-empty) when the problem is evaluated or solved.
    pub fn add_parameter_block(&mut self, values: &[f64]) -> ParameterBlockId {
        self.structure_version += 1;
        self.maybe_compact();
        let offset = self.values.len();
        self.values.extend_from_slice(values);
        self.layout_version += 1;
        self.parameter_blocks.insert(ParameterBlock {
            offset,
            size: values.len(),
            manifold: None,
            constant: false,
            bounds: None,
            num_residual_blocks: 0,
        })
    }

    /// Adds a parameter block living on `manifold`.
    pub fn add_parameter_block_on(
        &mut self,
        values: &[f64],
        manifold: impl Manifold + 'static,
    ) -> Result<ParameterBlockId, ProblemError> {
        if manifold.ambient_size() != values.len() {
            return Err(ProblemError::ManifoldSizeMismatch {
                manifold: manifold.ambient_size(),
                block: values.len(),
            });
        }
        let id = self.add_parameter_block(values);
        self.block_mut(id)?.manifold = Some(Arc::new(manifold));
        Ok(id)
    }

    /// Removes a parameter block and every residual block that uses it (as Ceres does).
    ///
    /// Finding those residual blocks scans every residual block (there is no per-block
    /// adjacency): to remove many blocks, [`Problem::remove_parameter_blocks`] scans once.
    pub fn remove_parameter_block(&mut self, id: ParameterBlockId) -> Result<(), ProblemError> {
        if self.block(id)?.num_residual_blocks > 0 {
            for r in self.residual_blocks_of(id)? {
                self.remove_residual_block(r)?;
            }
        }
        let block = self
            .parameter_blocks
            .remove(id)
            .ok_or(ProblemError::UnknownParameterBlock(id))?;
        self.dead_values += block.size;
        self.structure_version += 1;
        self.layout_version += 1;
        Ok(())
    }

    /// Removes the parameter blocks `ids` and every residual block that uses one of them, with
    /// one scan over the residual blocks (`O(residuals + ids)`, where removing them one by one
    /// with [`Problem::remove_parameter_block`] costs `O(residuals · ids)`).
    ///
    /// Every id is checked first: on an unknown id nothing is removed. Duplicated ids are
    /// removed once.
    pub fn remove_parameter_blocks(
        &mut self,
        ids: &[ParameterBlockId],
    ) -> Result<(), ProblemError> {
        let mut doomed = vec![false; self.parameter_blocks.num_slots()];
        let mut any_residual = false;
        for &id in ids {
            any_residual |= self.block(id)?.num_residual_blocks > 0;
            doomed[id.index()] = true;
        }
        if any_residual {
            let residuals: Vec<ResidualBlockId> = self
                .residual_blocks
                .iter()
                .filter(|(_, r)| r.blocks.iter().any(|b| doomed[b.index()]))
                .map(|(rid, _)| rid)
                .collect();
            for r in residuals {
                self.remove_residual_block(r)?;
            }
        }
        for &id in ids {
            if let Some(block) = self.parameter_blocks.remove(id) {
                self.dead_values += block.size;
            }
        }
        self.structure_version += 1;
        self.layout_version += 1;
        Ok(())
    }

    /// Gives a block a manifold (replacing any previous one).
    pub fn set_manifold(
        &mut self,
        id: ParameterBlockId,
        manifold: impl Manifold + 'static,
    ) -> Result<(), ProblemError> {
        self.set_manifold_arc(id, Some(Arc::new(manifold)))
    }

    /// Sets or clears (with `None`) a block's manifold, sharing the manifold object.
    pub fn set_manifold_arc(
        &mut self,
        id: ParameterBlockId,
        manifold: Option<Arc<dyn Manifold>>,
    ) -> Result<(), ProblemError> {
        let size = self.block(id)?.size;
        if let Some(m) = &manifold {
            if m.ambient_size() != size {
                return Err(ProblemError::ManifoldSizeMismatch {
                    manifold: m.ambient_size(),
                    block: size,
                });
            }
        }
        let tangent = manifold.as_ref().map_or(size, |m| m.tangent_size());
        // Residuals with tangent-space Jacobians must agree with the new tangent size.
        for (_, r) in self.residual_blocks.iter() {
            if let Some(sizes) = r.cost.tangent_sizes() {
                for (k, b) in r.blocks.iter().enumerate() {
                    if *b == id && sizes[k] != tangent {
                        return Err(ProblemError::WrongTangentSize {
                            index: k,
                            expected: sizes[k],
                            actual: tangent,
                        });
                    }
                }
            }
        }
        self.block_mut(id)?.manifold = manifold;
        self.structure_version += 1;
        Ok(())
    }

    /// The block's manifold, if any.
    pub fn manifold(
        &self,
        id: ParameterBlockId,
    ) -> Result<Option<&Arc<dyn Manifold>>, ProblemError> {
        Ok(self.block(id)?.manifold.as_ref())
    }

    /// Holds a block constant during optimisation.
    pub fn set_constant(&mut self, id: ParameterBlockId) -> Result<(), ProblemError> {
        self.block_mut(id)?.constant = true;
        self.structure_version += 1;
        Ok(())
    }

    /// Lets a constant block vary again.
    pub fn set_variable(&mut self, id: ParameterBlockId) -> Result<(), ProblemError> {
        self.block_mut(id)?.constant = false;
        self.structure_version += 1;
        Ok(())
    }

    /// Whether the block is held constant.
    pub fn is_constant(&self, id: ParameterBlockId) -> Result<bool, ProblemError> {
        Ok(self.block(id)?.constant)
    }

    /// Sets the lower bound of one coordinate (`-∞` removes it).
    pub fn set_lower_bound(
        &mut self,
        id: ParameterBlockId,
        index: usize,
        lower: f64,
    ) -> Result<(), ProblemError> {
        let bounds = self.bounds_mut(id, index)?;
        bounds.0 = lower;
        Ok(())
    }

    /// Sets the upper bound of one coordinate (`+∞` removes it).
    pub fn set_upper_bound(
        &mut self,
        id: ParameterBlockId,
        index: usize,
        upper: f64,
    ) -> Result<(), ProblemError> {
        let bounds = self.bounds_mut(id, index)?;
        bounds.1 = upper;
        Ok(())
    }

    /// `(lower, upper)` of one coordinate (infinite where unbounded).
    pub fn bounds(&self, id: ParameterBlockId, index: usize) -> Result<(f64, f64), ProblemError> {
        let block = self.block(id)?;
        if index >= block.size {
            return Err(ProblemError::CoordinateOutOfRange {
                index,
                size: block.size,
            });
        }
        Ok(block
            .bounds
            .as_ref()
            .map_or((f64::NEG_INFINITY, f64::INFINITY), |b| b[index]))
    }

    fn bounds_mut(
        &mut self,
        id: ParameterBlockId,
        index: usize,
    ) -> Result<&mut (f64, f64), ProblemError> {
        let block = self.block_mut(id)?;
        let size = block.size;
        if index >= size {
            return Err(ProblemError::CoordinateOutOfRange { index, size });
        }
        let bounds = block.bounds.get_or_insert_with(|| {
            vec![(f64::NEG_INFINITY, f64::INFINITY); size].into_boxed_slice()
        });
        Ok(&mut bounds[index])
    }

    /// The block's current values.
    pub fn parameter_values(&self, id: ParameterBlockId) -> Result<&[f64], ProblemError> {
        let block = self.block(id)?;
        Ok(&self.values[block.offset..block.offset + block.size])
    }

    /// Mutable access to the block's values (e.g. to set a new initial guess).
    pub fn parameter_values_mut(
        &mut self,
        id: ParameterBlockId,
    ) -> Result<&mut [f64], ProblemError> {
        let (offset, size) = {
            let block = self.block(id)?;
            (block.offset, block.size)
        };
        Ok(&mut self.values[offset..offset + size])
    }

    /// Overwrites the block's values.
    pub fn set_parameter_values(
        &mut self,
        id: ParameterBlockId,
        values: &[f64],
    ) -> Result<(), ProblemError> {
        let dst = self.parameter_values_mut(id)?;
        if dst.len() != values.len() {
            return Err(ProblemError::WrongValueCount {
                expected: dst.len(),
                actual: values.len(),
            });
        }
        dst.copy_from_slice(values);
        Ok(())
    }

    /// Ambient size of a block.
    pub fn parameter_block_size(&self, id: ParameterBlockId) -> Result<usize, ProblemError> {
        Ok(self.block(id)?.size)
    }

    /// Tangent size of a block (its ambient size without a manifold).
    pub fn parameter_block_tangent_size(
        &self,
        id: ParameterBlockId,
    ) -> Result<usize, ProblemError> {
        Ok(self.block(id)?.tangent_size())
    }

    /// Whether the id refers to a live block.
    pub fn has_parameter_block(&self, id: ParameterBlockId) -> bool {
        self.block(id).is_ok()
    }

    /// Ids of all live parameter blocks, in slot order.
    pub fn parameter_block_ids(&self) -> impl Iterator<Item = ParameterBlockId> + '_ {
        self.parameter_blocks.iter().map(|(id, _)| id)
    }

    /// Ids of the live, non-constant parameter blocks that at least one residual uses, in slot
    /// order: the columns of [`Problem::evaluate`]'s Jacobian.
    pub fn variable_parameter_blocks(&self) -> Vec<ParameterBlockId> {
        self.parameter_blocks
            .iter()
            .filter(|(_, b)| !b.constant && b.num_residual_blocks > 0)
            .map(|(id, _)| id)
            .collect()
    }

    /// Number of live residual blocks using the parameter block.
    pub fn num_residual_blocks_of(&self, id: ParameterBlockId) -> Result<usize, ProblemError> {
        Ok(self.block(id)?.num_residual_blocks)
    }

    pub(crate) fn block(&self, id: ParameterBlockId) -> Result<&ParameterBlock, ProblemError> {
        self.parameter_blocks
            .get(id)
            .ok_or(ProblemError::UnknownParameterBlock(id))
    }

    pub(crate) fn block_mut(
        &mut self,
        id: ParameterBlockId,
    ) -> Result<&mut ParameterBlock, ProblemError> {
        self.parameter_blocks
            .get_mut(id)
            .ok_or(ProblemError::UnknownParameterBlock(id))
    }
}
