//! The solver-facing view of a problem: an ordered, reduced [`Program`] (constant blocks removed,
//! tangent offsets assigned), the block-sparse Jacobian layout, and a parallel [`Evaluator`].
//!
//! Users state problems with [`Problem`](crate::Problem); solver implementations (the
//! `solvers` crate, or your own) work through this module.

mod block_structure;
mod evaluator;

use std::sync::Arc;

pub use block_structure::{Block, BlockSparseMatrix, BlockStructure, Cell, RowBlock};
pub use evaluator::{EvaluationFailure, Evaluator};

use crate::{
    CostFunction, LossFunction, Manifold, ParameterBlockId, Problem, ProblemError, ResidualBlockId,
};

/// How to order the program's columns and rows.
#[derive(Debug, Clone, Default)]
pub struct ProgramOptions {
    /// Order of the variable parameter blocks (the Jacobian's column blocks). Must contain every
    /// variable block used by a residual exactly once; constant or unused blocks in it are ignored.
    /// `None`: slot order.
    pub parameter_order: Option<Vec<ParameterBlockId>>,
    /// Sort residual blocks (stably) by the first column block they touch — the row order the
    /// Schur eliminator wants (all rows of one eliminated block together).
    pub sort_residuals_by_first_column: bool,
}

/// A variable parameter block as the program sees it.
#[derive(Debug, Clone)]
pub struct ProgramBlock {
    /// The block's id in the problem.
    pub id: ParameterBlockId,
    /// Offset of its values in the problem state.
    pub state_offset: usize,
    /// Ambient size.
    pub size: usize,
    /// Tangent size (the column block width).
    pub tangent_size: usize,
    /// Offset of its tangent coordinates in the step vector.
    pub tangent_offset: usize,
    /// Its manifold (`None`: Euclidean).
    pub manifold: Option<Arc<dyn Manifold>>,
    /// Per-coordinate bounds, if any.
    pub bounds: Option<Box<[(f64, f64)]>>,
}

/// One parameter of a program residual (16 bytes: there are two per observation in bundle
/// adjustment).
#[derive(Debug, Clone, Copy)]
pub struct ProgramParameter {
    /// Offset of the block's values in the problem state.
    pub state_offset: usize,
    size: u32,
    /// Column block, `u32::MAX` for a constant block.
    column: u32,
}

impl ProgramParameter {
    /// Ambient size.
    #[inline]
    pub fn size(&self) -> usize {
        self.size as usize
    }

    /// Column block, or `None` for a constant block.
    #[inline]
    pub fn column(&self) -> Option<usize> {
        (self.column != u32::MAX).then_some(self.column as usize)
    }
}

/// A residual block as the program sees it.
#[derive(Clone)]
pub struct ProgramResidual {
    /// Its id in the problem.
    pub id: ResidualBlockId,
    /// Cost function.
    pub cost: Arc<dyn CostFunction>,
    /// Loss, if any.
    pub loss: Option<Arc<dyn LossFunction>>,
    /// Its parameters in the cost function's order.
    pub parameters: Vec<ProgramParameter>,
    /// Number of residuals.
    pub num_residuals: usize,
    /// Offset of its first residual.
    pub row_offset: usize,
}

/// A reduced, ordered view of a [`Problem`]: the variable blocks as columns (in tangent space),
/// every residual block as a row block, and the Jacobian layout.
///
/// The program stores offsets, not borrows; it is tied to the problem's structure version and
/// [`Program::check`] detects a structural change made after it was built.
#[derive(Clone)]
pub struct Program {
    structure_version: u64,
    blocks: Vec<ProgramBlock>,
    residuals: Vec<ProgramResidual>,
    num_residuals: usize,
    num_tangent: usize,
    state_len: usize,
    jacobian_structure: Arc<BlockStructure>,
    has_bounds: bool,
}

impl std::fmt::Debug for Program {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Program")
            .field("num_blocks", &self.blocks.len())
            .field("num_residual_blocks", &self.residuals.len())
            .field("num_residuals", &self.num_residuals)
            .field("num_tangent", &self.num_tangent)
            .finish()
    }
}

impl Program {
    /// Builds the program of `problem`'s current structure.
    pub fn new(problem: &Problem, options: &ProgramOptions) -> Result<Self, ProblemError> {
        let variable = problem.variable_parameter_blocks();
        let order: Vec<ParameterBlockId> = match &options.parameter_order {
            None => variable,
            Some(order) => {
                let mut column_of = vec![usize::MAX; problem.parameter_blocks.len()];
                let mut filtered = Vec::with_capacity(variable.len());
                for &id in order {
                    let block = problem.block(id)?;
                    if block.constant || block.num_residual_blocks == 0 {
                        continue;
                    }
                    if column_of[id.index()] != usize::MAX {
                        return Err(ProblemError::InvalidOrdering(format!(
                            "parameter block {id:?} appears twice"
                        )));
                    }
                    column_of[id.index()] = filtered.len();
                    filtered.push(id);
                }
                if filtered.len() != variable.len() {
                    return Err(ProblemError::InvalidOrdering(format!(
                        "the ordering names {} of the {} variable parameter blocks",
                        filtered.len(),
                        variable.len()
                    )));
                }
                filtered
            }
        };
        let mut column_of = vec![usize::MAX; problem.parameter_blocks.len()];
        let mut blocks = Vec::with_capacity(order.len());
        let mut tangent_offset = 0;
        let mut has_bounds = false;
        for (col, id) in order.iter().enumerate() {
            let b = problem.block(*id)?;
            column_of[id.index()] = col;
            let tangent_size = b.tangent_size();
            has_bounds |= b.bounds.is_some();
            blocks.push(ProgramBlock {
                id: *id,
                state_offset: b.offset,
                size: b.size,
                tangent_size,
                tangent_offset,
                manifold: b.manifold.clone(),
                bounds: b.bounds.clone(),
            });
            tangent_offset += tangent_size;
        }
        // Exact capacity: the residual list is the largest structure of a big problem.
        let mut residuals: Vec<ProgramResidual> = Vec::with_capacity(problem.num_residual_blocks());
        residuals.extend(problem.residual_block_ids().map(|rid| {
            let r = &problem.residual_blocks[rid.index()];
            let parameters = r
                .blocks
                .iter()
                .map(|pid| {
                    let b = &problem.parameter_blocks[pid.index()];
                    let col = column_of[pid.index()];
                    ProgramParameter {
                        state_offset: b.offset,
                        size: b.size as u32,
                        column: if col == usize::MAX {
                            u32::MAX
                        } else {
                            col as u32
                        },
                    }
                })
                .collect();
            ProgramResidual {
                id: rid,
                cost: Arc::clone(&r.cost),
                loss: r.loss.clone(),
                parameters,
                num_residuals: r.cost.num_residuals(),
                row_offset: 0,
            }
        }));
        if options.sort_residuals_by_first_column {
            residuals.sort_by_key(|r| {
                r.parameters
                    .iter()
                    .filter_map(|p| p.column())
                    .min()
                    .unwrap_or(usize::MAX)
            });
        }
        let mut row = 0;
        for r in &mut residuals {
            r.row_offset = row;
            row += r.num_residuals;
        }
        let col_sizes: Vec<usize> = blocks.iter().map(|b| b.tangent_size).collect();
        let rows = residuals.iter().map(|r| {
            (
                r.num_residuals,
                r.parameters.iter().filter_map(|p| p.column()),
            )
        });
        let jacobian_structure = Arc::new(BlockStructure::new(&col_sizes, rows));
        Ok(Self {
            structure_version: problem.structure_version,
            blocks,
            residuals,
            num_residuals: row,
            num_tangent: tangent_offset,
            state_len: problem.values.len(),
            jacobian_structure,
            has_bounds,
        })
    }

    /// Fails with [`ProblemError::StaleProgram`] if the problem's structure changed since.
    pub fn check(&self, problem: &Problem) -> Result<(), ProblemError> {
        if problem.structure_version == self.structure_version {
            Ok(())
        } else {
            Err(ProblemError::StaleProgram)
        }
    }

    /// The variable blocks (columns), in order.
    pub fn blocks(&self) -> &[ProgramBlock] {
        &self.blocks
    }

    /// The residual blocks (rows), in order.
    pub fn residuals(&self) -> &[ProgramResidual] {
        &self.residuals
    }

    /// The problem id of program residual `k`.
    pub fn residual_block_id(&self, k: usize) -> ResidualBlockId {
        self.residuals[k].id
    }

    /// Total number of residuals (rows).
    pub fn num_residuals(&self) -> usize {
        self.num_residuals
    }

    /// Total tangent dimension (columns).
    pub fn num_tangent(&self) -> usize {
        self.num_tangent
    }

    /// Length of the problem state vector.
    pub fn state_len(&self) -> usize {
        self.state_len
    }

    /// Whether any variable block has bounds.
    pub fn has_bounds(&self) -> bool {
        self.has_bounds
    }

    /// The Jacobian's block layout (rows: residual blocks; columns: variable blocks).
    pub fn jacobian_structure(&self) -> &Arc<BlockStructure> {
        &self.jacobian_structure
    }

    /// `x_new = x ⊞ δ` block by block, projected onto the bounds. Constant blocks are copied.
    /// Returns `false` if a manifold could not apply the step.
    pub fn plus(&self, x: &[f64], delta: &[f64], x_new: &mut [f64]) -> bool {
        x_new.copy_from_slice(x);
        for b in &self.blocks {
            let xs = &x[b.state_offset..b.state_offset + b.size];
            let d = &delta[b.tangent_offset..b.tangent_offset + b.tangent_size];
            let out = &mut x_new[b.state_offset..b.state_offset + b.size];
            match &b.manifold {
                Some(m) => {
                    if !m.plus(xs, d, out) {
                        return false;
                    }
                }
                None => {
                    for ((o, a), d) in out.iter_mut().zip(xs).zip(d) {
                        *o = a + d;
                    }
                }
            }
            if let Some(bounds) = &b.bounds {
                for (v, (lo, hi)) in out.iter_mut().zip(bounds.iter()) {
                    *v = v.clamp(*lo, *hi);
                }
            }
        }
        true
    }

    /// `δ = y ⊟ x` block by block (tangent vector). Returns `false` if a manifold failed.
    pub fn minus(&self, y: &[f64], x: &[f64], delta: &mut [f64]) -> bool {
        for b in &self.blocks {
            let ys = &y[b.state_offset..b.state_offset + b.size];
            let xs = &x[b.state_offset..b.state_offset + b.size];
            let out = &mut delta[b.tangent_offset..b.tangent_offset + b.tangent_size];
            match &b.manifold {
                Some(m) => {
                    if !m.minus(ys, xs, out) {
                        return false;
                    }
                }
                None => {
                    for ((o, a), c) in out.iter_mut().zip(ys).zip(xs) {
                        *o = a - c;
                    }
                }
            }
        }
        true
    }

    /// Euclidean norm of the variable part of the state (used by the parameter tolerance).
    pub fn state_norm(&self, x: &[f64]) -> f64 {
        self.blocks
            .iter()
            .flat_map(|b| x[b.state_offset..b.state_offset + b.size].iter())
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
    }
}
