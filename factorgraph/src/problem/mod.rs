//! [`Problem`]: parameter blocks, residual blocks, and their evaluation.

mod ids;
mod parameter_block;
mod residual_block;
mod typed;

use std::sync::Arc;

pub use ids::{ParameterBlockId, ResidualBlockId};
pub(crate) use parameter_block::ParameterBlock;
pub(crate) use residual_block::ResidualBlock;

use serde::{Deserialize, Serialize};

use crate::program::{EvaluationFailure, Evaluator, Program, ProgramOptions};
use crate::{CostFunction, LossFunction, Manifold, ProblemError, SparseMatrix};

/// A nonlinear least-squares problem: parameter blocks and residual blocks over them.
///
/// All parameter values live in one contiguous buffer; blocks are addressed by
/// [`ParameterBlockId`]. Blocks and residuals can be removed; ids of the others stay valid.
#[derive(Default, Clone)]
pub struct Problem {
    pub(crate) values: Vec<f64>,
    pub(crate) parameter_blocks: Vec<ParameterBlock>,
    free_parameter_slots: Vec<u32>,
    pub(crate) residual_blocks: Vec<ResidualBlock>,
    free_residual_slots: Vec<u32>,
    /// Values in `values` that belong to removed blocks (compacted when it grows large).
    dead_values: usize,
    num_live_parameter_blocks: usize,
    num_live_residual_blocks: usize,
    /// Bumped on every structural change; programs built earlier detect that they are stale.
    pub(crate) structure_version: u64,
}

impl std::fmt::Debug for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Problem")
            .field("num_parameter_blocks", &self.num_parameter_blocks())
            .field("num_parameters", &self.num_parameters())
            .field("num_residual_blocks", &self.num_residual_blocks())
            .field("num_residuals", &self.num_residuals())
            .finish()
    }
}

/// What [`Problem::evaluate`] computes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvaluateOptions {
    /// Apply robust losses (with Ceres' residual/Jacobian correction). Default `true`.
    pub apply_loss: bool,
    /// Compute the residual vector.
    pub residuals: bool,
    /// Compute the gradient `Jᵀ r` in the tangent space of the variable blocks.
    pub gradient: bool,
    /// Compute the Jacobian (tangent space, variable blocks only).
    pub jacobian: bool,
    /// Threads for the evaluation; `0` uses rayon's current pool.
    pub num_threads: usize,
}

impl Default for EvaluateOptions {
    fn default() -> Self {
        Self {
            apply_loss: true,
            residuals: true,
            gradient: true,
            jacobian: true,
            num_threads: 0,
        }
    }
}

/// The quantities Ceres' `Problem::Evaluate` returns.
///
/// Columns of the gradient and Jacobian follow [`Problem::variable_parameter_blocks`] (constant
/// blocks have no columns), each block taking its tangent size. Rows follow the residual blocks
/// in [`Problem::residual_block_ids`] order.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Evaluation {
    /// `½ Σ ρ(‖rᵢ‖²)`.
    pub cost: f64,
    /// Residuals (after the loss correction when `apply_loss`).
    pub residuals: Vec<f64>,
    /// `Jᵀ r`, tangent space.
    pub gradient: Vec<f64>,
    /// The Jacobian, tangent space.
    pub jacobian: SparseMatrix,
}

/// Read-only view of a residual block.
#[derive(Clone, Copy)]
pub struct ResidualBlockRef<'a> {
    /// Its cost function.
    pub cost: &'a Arc<dyn CostFunction>,
    /// Its loss, if any.
    pub loss: Option<&'a Arc<dyn LossFunction>>,
    /// The parameter blocks it reads, in order.
    pub blocks: &'a [ParameterBlockId],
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

    // ---------------------------------------------------------------- parameter blocks

    /// Adds a parameter block holding a copy of `values`; returns its id.
    ///
    /// Values are validated (finite, non-empty) when the problem is evaluated or solved.
    pub fn add_parameter_block(&mut self, values: &[f64]) -> ParameterBlockId {
        self.structure_version += 1;
        self.maybe_compact();
        let offset = self.values.len();
        self.values.extend_from_slice(values);
        let block = ParameterBlock {
            generation: 0,
            alive: true,
            offset,
            size: values.len(),
            manifold: None,
            constant: false,
            bounds: None,
            num_residual_blocks: 0,
        };
        self.num_live_parameter_blocks += 1;
        if let Some(slot) = self.free_parameter_slots.pop() {
            let generation = self.parameter_blocks[slot as usize].generation + 1;
            self.parameter_blocks[slot as usize] = ParameterBlock {
                generation,
                ..block
            };
            ParameterBlockId {
                index: slot,
                generation,
            }
        } else {
            self.parameter_blocks.push(block);
            ParameterBlockId {
                index: (self.parameter_blocks.len() - 1) as u32,
                generation: 0,
            }
        }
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
        self.parameter_blocks[id.index()].manifold = Some(Arc::new(manifold));
        Ok(id)
    }

    /// Removes a parameter block and every residual block that uses it (as Ceres does).
    pub fn remove_parameter_block(&mut self, id: ParameterBlockId) -> Result<(), ProblemError> {
        self.block(id)?;
        let dependent: Vec<ResidualBlockId> = self
            .residual_block_ids()
            .filter(|&r| self.residual_blocks[r.index()].blocks.contains(&id))
            .collect();
        for r in dependent {
            self.remove_residual_block(r)?;
        }
        let block = &mut self.parameter_blocks[id.index()];
        block.alive = false;
        block.manifold = None;
        block.bounds = None;
        self.dead_values += block.size;
        self.free_parameter_slots.push(id.index);
        self.num_live_parameter_blocks -= 1;
        self.structure_version += 1;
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
        for r in self.residual_blocks.iter().filter(|r| r.alive) {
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
        self.parameter_blocks[id.index()].manifold = manifold;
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
        self.block(id)?;
        self.parameter_blocks[id.index()].constant = true;
        self.structure_version += 1;
        Ok(())
    }

    /// Lets a constant block vary again.
    pub fn set_variable(&mut self, id: ParameterBlockId) -> Result<(), ProblemError> {
        self.block(id)?;
        self.parameter_blocks[id.index()].constant = false;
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
        let size = self.block(id)?.size;
        if index >= size {
            return Err(ProblemError::CoordinateOutOfRange { index, size });
        }
        let block = &mut self.parameter_blocks[id.index()];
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
        self.parameter_blocks
            .iter()
            .enumerate()
            .filter(|(_, b)| b.alive)
            .map(|(i, b)| ParameterBlockId {
                index: i as u32,
                generation: b.generation,
            })
    }

    /// Ids of the live, non-constant parameter blocks that at least one residual uses, in slot
    /// order: the columns of [`Problem::evaluate`]'s Jacobian.
    pub fn variable_parameter_blocks(&self) -> Vec<ParameterBlockId> {
        self.parameter_block_ids()
            .filter(|id| {
                let b = &self.parameter_blocks[id.index()];
                !b.constant && b.num_residual_blocks > 0
            })
            .collect()
    }

    /// Number of live residual blocks using the parameter block.
    pub fn num_residual_blocks_of(&self, id: ParameterBlockId) -> Result<usize, ProblemError> {
        Ok(self.block(id)?.num_residual_blocks)
    }

    pub(crate) fn block(&self, id: ParameterBlockId) -> Result<&ParameterBlock, ProblemError> {
        match self.parameter_blocks.get(id.index()) {
            Some(b) if b.alive && b.generation == id.generation => Ok(b),
            _ => Err(ProblemError::UnknownParameterBlock(id)),
        }
    }

    // ---------------------------------------------------------------- residual blocks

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
            self.parameter_blocks[id.index()].num_residual_blocks += 1;
        }
        self.structure_version += 1;
        self.num_live_residual_blocks += 1;
        let record = ResidualBlock {
            generation: 0,
            alive: true,
            cost,
            loss,
            blocks: blocks.into(),
        };
        if let Some(slot) = self.free_residual_slots.pop() {
            let generation = self.residual_blocks[slot as usize].generation + 1;
            self.residual_blocks[slot as usize] = ResidualBlock {
                generation,
                ..record
            };
            Ok(ResidualBlockId {
                index: slot,
                generation,
            })
        } else {
            self.residual_blocks.push(record);
            Ok(ResidualBlockId {
                index: (self.residual_blocks.len() - 1) as u32,
                generation: 0,
            })
        }
    }

    /// Removes a residual block.
    pub fn remove_residual_block(&mut self, id: ResidualBlockId) -> Result<(), ProblemError> {
        self.residual(id)?;
        let blocks = std::mem::take(&mut self.residual_blocks[id.index()].blocks);
        for b in blocks.iter() {
            self.parameter_blocks[b.index()].num_residual_blocks -= 1;
        }
        let r = &mut self.residual_blocks[id.index()];
        r.alive = false;
        r.loss = None;
        self.free_residual_slots.push(id.index);
        self.num_live_residual_blocks -= 1;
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
        self.residual_blocks
            .iter()
            .enumerate()
            .filter(|(_, r)| r.alive)
            .map(|(i, r)| ResidualBlockId {
                index: i as u32,
                generation: r.generation,
            })
    }

    /// Residual blocks that use the parameter block.
    pub fn residual_blocks_of(
        &self,
        id: ParameterBlockId,
    ) -> Result<Vec<ResidualBlockId>, ProblemError> {
        self.block(id)?;
        Ok(self
            .residual_block_ids()
            .filter(|r| self.residual_blocks[r.index()].blocks.contains(&id))
            .collect())
    }

    pub(crate) fn residual(&self, id: ResidualBlockId) -> Result<&ResidualBlock, ProblemError> {
        match self.residual_blocks.get(id.index()) {
            Some(r) if r.alive && r.generation == id.generation => Ok(r),
            _ => Err(ProblemError::UnknownResidualBlock(id)),
        }
    }

    // ---------------------------------------------------------------- counts

    /// Number of live parameter blocks.
    pub fn num_parameter_blocks(&self) -> usize {
        self.num_live_parameter_blocks
    }

    /// Sum of the ambient sizes of the live parameter blocks.
    pub fn num_parameters(&self) -> usize {
        self.parameter_blocks
            .iter()
            .filter(|b| b.alive)
            .map(|b| b.size)
            .sum()
    }

    /// Number of live residual blocks.
    pub fn num_residual_blocks(&self) -> usize {
        self.num_live_residual_blocks
    }

    /// Total number of residuals.
    pub fn num_residuals(&self) -> usize {
        self.residual_blocks
            .iter()
            .filter(|r| r.alive)
            .map(|r| r.cost.num_residuals())
            .sum()
    }

    // ---------------------------------------------------------------- validation & evaluation

    /// Checks that every block is non-empty, finite and within its bounds.
    pub fn validate(&self) -> Result<(), ProblemError> {
        for id in self.parameter_block_ids() {
            let block = &self.parameter_blocks[id.index()];
            if block.size == 0 {
                return Err(ProblemError::EmptyBlock(id));
            }
            let values = &self.values[block.offset..block.offset + block.size];
            for (index, &value) in values.iter().enumerate() {
                if !value.is_finite() {
                    return Err(ProblemError::NonFiniteValue { block: id, index });
                }
                if let Some(bounds) = &block.bounds {
                    let (lower, upper) = bounds[index];
                    if !(lower <= value && value <= upper) {
                        return Err(ProblemError::InfeasibleValue {
                            block: id,
                            index,
                            value,
                            lower,
                            upper,
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// Evaluates cost, residuals, gradient and Jacobian at the current values (Ceres'
    /// `Problem::Evaluate`). See [`Evaluation`] for the layout.
    pub fn evaluate(&self, options: &EvaluateOptions) -> Result<Evaluation, ProblemError> {
        self.validate()?;
        let program = Program::new(self, &ProgramOptions::default())?;
        let mut evaluator = Evaluator::new(&program);
        let mut residuals = vec![0.0; program.num_residuals()];
        let mut jacobian = program.jacobian_structure().create_matrix();
        let mut gradient = vec![0.0; program.num_tangent()];
        let want_jacobian = options.jacobian || options.gradient;
        let mut run = |evaluator: &mut Evaluator| {
            evaluator.evaluate(
                &program,
                &self.values,
                options.apply_loss,
                &mut residuals,
                if want_jacobian {
                    Some(&mut jacobian)
                } else {
                    None
                },
            )
        };
        let result = if options.num_threads > 0 {
            match rayon::ThreadPoolBuilder::new()
                .num_threads(options.num_threads)
                .build()
            {
                Ok(pool) => pool.install(|| run(&mut evaluator)),
                Err(_) => run(&mut evaluator),
            }
        } else {
            run(&mut evaluator)
        };
        let cost = result.map_err(|failure| match failure {
            EvaluationFailure::Residual(k) => {
                ProblemError::EvaluationFailed(program.residual_block_id(k))
            }
            EvaluationFailure::Manifold(k) => ProblemError::ManifoldFailed(program.blocks()[k].id),
        })?;
        if options.gradient {
            jacobian.transpose_multiply(&residuals, &mut gradient);
        }
        Ok(Evaluation {
            cost,
            residuals: if options.residuals {
                residuals
            } else {
                Vec::new()
            },
            gradient: if options.gradient {
                gradient
            } else {
                Vec::new()
            },
            jacobian: if options.jacobian {
                jacobian.to_csr()
            } else {
                SparseMatrix::default()
            },
        })
    }

    /// The whole parameter state, every block at its offset (for solver implementations, which
    /// iterate on copies of it and write the result back with
    /// [`Problem::set_state`]).
    pub fn state(&self) -> &[f64] {
        &self.values
    }

    /// Overwrites the whole parameter state (same layout as [`Problem::state`]).
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), ProblemError> {
        if state.len() != self.values.len() {
            return Err(ProblemError::WrongValueCount {
                expected: self.values.len(),
                actual: state.len(),
            });
        }
        self.values.copy_from_slice(state);
        Ok(())
    }

    /// Offset of a block's values in [`Problem::state`].
    pub fn state_offset(&self, id: ParameterBlockId) -> Result<usize, ProblemError> {
        Ok(self.block(id)?.offset)
    }

    /// Reclaims the storage of removed blocks when it exceeds half of the buffer.
    fn maybe_compact(&mut self) {
        if self.dead_values < 1024 || self.dead_values * 2 < self.values.len() {
            return;
        }
        let mut compacted = Vec::with_capacity(self.values.len() - self.dead_values);
        for block in self.parameter_blocks.iter_mut().filter(|b| b.alive) {
            let start = compacted.len();
            compacted.extend_from_slice(&self.values[block.offset..block.offset + block.size]);
            block.offset = start;
        }
        self.values = compacted;
        self.dead_values = 0;
    }
}
