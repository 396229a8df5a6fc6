//! The solver engine: an ordered, reduced [`Program`] (constant blocks removed, tangent offsets
//! assigned), the block-sparse Jacobian layout, a parallel [`Evaluator`], raw state access and
//! the shared thread pools.
//!
//! Users state problems with [`Problem`](crate::Problem) and never need this module; it is
//! public (and hidden from the documentation) only because the `solvers` crate drives the
//! engine from outside this crate. Its surface is kept narrow: programs expose accessors, not
//! fields, and the raw state is reachable only through [`state`] / [`set_state`] here, not on
//! `Problem`. It is not a stable API. The public Jacobian types ([`BlockSparseMatrix`],
//! [`BlockStructure`]) are re-exported at the crate root for custom linear solvers.

mod block_structure;
mod evaluator;
pub(crate) mod linearize;

use std::sync::Arc;

pub use block_structure::{Block, BlockSparseMatrix, BlockStructure, Cell, RowBlock};
pub use evaluator::{EvaluationFailure, Evaluator};

use crate::problem::{BlockSlot, EvaluationCallbacks};
use crate::{
    CostFunction, EvaluationPoint, LossFunction, Manifold, ParameterBlockId, Problem, ProblemError,
    ResidualBlockId,
};

/// The problem's whole parameter state: every block's values at its offset, the vector a
/// [`Program`]'s offsets index. Solvers iterate on a copy and write it back with [`set_state`].
pub fn state(problem: &Problem) -> &[f64] {
    &problem.values
}

/// Overwrites the whole parameter state (same layout as [`state`]).
pub fn set_state(problem: &mut Problem, state: &[f64]) -> Result<(), ProblemError> {
    if state.len() != problem.values.len() {
        return Err(ProblemError::WrongValueCount {
            expected: problem.values.len(),
            actual: state.len(),
        });
    }
    problem.values.copy_from_slice(state);
    Ok(())
}

/// A rayon pool with `num_threads` threads, created once per thread count and shared by every
/// solve and [`Problem::evaluate`] (a sliding-window estimator solves many small problems per
/// second).
pub fn thread_pool(
    num_threads: usize,
) -> Result<Arc<rayon::ThreadPool>, rayon::ThreadPoolBuildError> {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let pools = POOLS.get_or_init(|| Mutex::new(HashMap::new()));
    let mut pools = pools
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(pool) = pools.get(&num_threads) {
        return Ok(Arc::clone(pool));
    }
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(num_threads)
            .build()?,
    );
    pools.insert(num_threads, Arc::clone(&pool));
    Ok(pool)
}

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
    /// Only these residual blocks (in this order), e.g. the ones a marginalisation linearises;
    /// the columns are then the variable blocks they touch. `None`: every residual block.
    pub residual_blocks: Option<Vec<ResidualBlockId>>,
}

/// A variable parameter block as the program sees it.
#[derive(Debug, Clone)]
pub struct ProgramBlock {
    /// The block's id in the problem.
    pub(crate) id: ParameterBlockId,
    /// Offset of its values in the problem state.
    pub(crate) state_offset: usize,
    /// Ambient size.
    pub(crate) size: usize,
    /// Tangent size (the column block width).
    pub(crate) tangent_size: usize,
    /// Offset of its tangent coordinates in the step vector.
    pub(crate) tangent_offset: usize,
    /// Its manifold (`None`: Euclidean).
    pub(crate) manifold: Option<Arc<dyn Manifold>>,
    /// Per-coordinate bounds, if any.
    pub(crate) bounds: Option<Box<[(f64, f64)]>>,
}

/// One parameter of a program residual (16 bytes: there are two per observation in bundle
/// adjustment).
#[derive(Debug, Clone, Copy)]
pub(crate) struct ProgramParameter {
    /// Offset of the block's values in the problem state.
    pub(crate) state_offset: usize,
    size: u32,
    /// Column block, `u32::MAX` for a constant block.
    column: u32,
}

impl ProgramBlock {
    /// The block's id in the problem.
    #[inline]
    pub fn id(&self) -> ParameterBlockId {
        self.id
    }

    /// Ambient size.
    #[inline]
    pub fn size(&self) -> usize {
        self.size
    }

    /// Tangent size (the column block width).
    #[inline]
    pub fn tangent_size(&self) -> usize {
        self.tangent_size
    }

    /// Offset of its tangent coordinates in the step vector.
    #[inline]
    pub fn tangent_offset(&self) -> usize {
        self.tangent_offset
    }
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
pub(crate) struct ProgramResidual {
    /// Its id in the problem.
    pub(crate) id: ResidualBlockId,
    /// Cost function.
    pub(crate) cost: Arc<dyn CostFunction>,
    /// Loss, if any.
    pub(crate) loss: Option<Arc<dyn LossFunction>>,
    /// Its parameters in the cost function's order.
    pub(crate) parameters: Vec<ProgramParameter>,
    /// Number of residuals.
    pub(crate) num_residuals: usize,
    /// Offset of its first residual.
    pub(crate) row_offset: usize,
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
    /// The problem's evaluation callbacks and where each block's values live in the state.
    callbacks: Option<(EvaluationCallbacks, Arc<[BlockSlot]>)>,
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
        if let Some(ids) = &options.residual_blocks {
            for &rid in ids {
                problem.residual(rid)?;
            }
        }
        // The variable blocks: all of the problem's, or those the chosen residuals touch.
        let (variable, used): (Vec<ParameterBlockId>, Option<Vec<bool>>) =
            match &options.residual_blocks {
                None => (problem.variable_parameter_blocks(), None),
                Some(_) => {
                    let mut used = vec![false; problem.parameter_blocks.num_slots()];
                    let mut variable = Vec::new();
                    for &rid in options.residual_blocks.iter().flatten() {
                        for &pid in problem.residual(rid)?.blocks.iter() {
                            if !used[pid.index()] {
                                used[pid.index()] = true;
                                if !problem.block(pid)?.constant {
                                    variable.push(pid);
                                }
                            }
                        }
                    }
                    (variable, Some(used))
                }
            };
        let order: Vec<ParameterBlockId> = match &options.parameter_order {
            None => variable,
            Some(order) => {
                let mut column_of = vec![usize::MAX; problem.parameter_blocks.num_slots()];
                let mut filtered = Vec::with_capacity(variable.len());
                for &id in order {
                    let block = problem.block(id)?;
                    let unused = match &used {
                        Some(used) => !used[id.index()],
                        None => block.num_residual_blocks == 0,
                    };
                    if block.constant || unused {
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
        let mut column_of = vec![usize::MAX; problem.parameter_blocks.num_slots()];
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
        let (num_residual_blocks, residual_ids): (usize, Box<dyn Iterator<Item = _>>) =
            match &options.residual_blocks {
                Some(ids) => (ids.len(), Box::new(ids.iter().copied())),
                None => (
                    problem.num_residual_blocks(),
                    Box::new(problem.residual_block_ids()),
                ),
            };
        let mut residuals: Vec<ProgramResidual> = Vec::with_capacity(num_residual_blocks);
        for rid in residual_ids {
            let r = problem.residual(rid)?;
            let mut parameters = Vec::with_capacity(r.blocks.len());
            for pid in r.blocks.iter() {
                let b = problem.block(*pid)?;
                let col = column_of[pid.index()];
                parameters.push(ProgramParameter {
                    state_offset: b.offset,
                    size: b.size as u32,
                    column: if col == usize::MAX {
                        u32::MAX
                    } else {
                        col as u32
                    },
                });
            }
            residuals.push(ProgramResidual {
                id: rid,
                cost: Arc::clone(&r.cost),
                loss: r.loss.clone(),
                parameters,
                num_residuals: r.cost.num_residuals(),
                row_offset: 0,
            });
        }
        if options.sort_residuals_by_first_column {
            // Keys computed once per residual (not per comparison); stable.
            residuals.sort_by_cached_key(|r| {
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
            callbacks: problem
                .shared_evaluation_callbacks()
                .map(|callbacks| (callbacks, problem.block_slots().into())),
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
    pub(crate) fn residuals(&self) -> &[ProgramResidual] {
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

    /// Runs the problem's evaluation callbacks at `state` (nothing when there are none).
    pub(crate) fn prepare_for_evaluation(
        &self,
        state: &[f64],
        evaluate_jacobians: bool,
        new_point: bool,
    ) {
        if let Some((callbacks, slots)) = &self.callbacks {
            let point = EvaluationPoint { state, slots };
            for callback in callbacks.iter() {
                callback.prepare_for_evaluation(&point, evaluate_jacobians, new_point);
            }
        }
    }

    /// Whether the problem has evaluation callbacks.
    pub(crate) fn has_callbacks(&self) -> bool {
        self.callbacks.is_some()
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
        self.plus_with(x, delta, x_new, true)
    }

    /// `x_new = x ⊞ δ` block by block, not projected onto the bounds (to see where a step
    /// leaves the box).
    pub fn plus_unprojected(&self, x: &[f64], delta: &[f64], x_new: &mut [f64]) -> bool {
        self.plus_with(x, delta, x_new, false)
    }

    fn plus_with(&self, x: &[f64], delta: &[f64], x_new: &mut [f64], project: bool) -> bool {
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
            if let (true, Some(bounds)) = (project, &b.bounds) {
                for (v, (lo, hi)) in out.iter_mut().zip(bounds.iter()) {
                    *v = v.clamp(*lo, *hi);
                }
            }
        }
        true
    }

    /// The tangent coordinates held by an active bound (the active set of a projected
    /// Newton method, Bertsekas 1982): `held[j]` is set when an ambient coordinate `xᵢ` sits on
    /// its bound (`xᵢ ≤ lᵢ` or `xᵢ ≥ uᵢ`, as [`Program::plus`] leaves it after clamping) and the
    /// steepest-descent direction `−∂xᵢ/∂δ · g` points out of the box, for every tangent
    /// coordinate `j` that moves `xᵢ` to first order (`(∂x/∂δ)ᵢⱼ ≠ 0`, from the manifold's
    /// `plus_jacobian`; the identity for Euclidean blocks and for the translation of a decoupled
    /// SE(3) block). Holding those coordinates fixed for a step lets the free ones reach the
    /// minimum on the face of the box instead of creeping along the bound with clipped steps.
    /// Clears `held` first; returns how many coordinates are held.
    pub fn held_by_bounds(&self, x: &[f64], gradient: &[f64], held: &mut [bool]) -> usize {
        held.fill(false);
        self.hold_where(x, held, |b, i, row| {
            let g = &gradient[b.tangent_offset..b.tangent_offset + b.tangent_size];
            // First-order change of xᵢ along the descent direction −g.
            match row {
                Some(row) => -row.iter().zip(g).map(|(a, g)| a * g).sum::<f64>(),
                None => -g[i],
            }
        })
    }

    /// Adds to `held` the tangent coordinates of every ambient coordinate that sits on its
    /// bound while the trial point `x_trial = x ⊞ δ` (unprojected, see
    /// [`Program::plus_unprojected`]) leaves the box through it: the step has to be recomputed
    /// with them held. Returns how many were added.
    pub fn hold_blocked(&self, x: &[f64], x_trial: &[f64], held: &mut [bool]) -> usize {
        self.hold_where(x, held, |b, i, _| {
            x_trial[b.state_offset + i] - x[b.state_offset + i]
        })
    }

    /// Marks, for every bounded ambient coordinate `xᵢ` on its bound whose `motion(block, i,
    /// plus_jacobian row)` points out of the box, the tangent coordinates that move it.
    fn hold_where(
        &self,
        x: &[f64],
        held: &mut [bool],
        motion: impl Fn(&ProgramBlock, usize, Option<&[f64]>) -> f64,
    ) -> usize {
        let mut count = 0;
        let mut plus_jacobian = Vec::new();
        for b in &self.blocks {
            let Some(bounds) = &b.bounds else { continue };
            let xs = &x[b.state_offset..b.state_offset + b.size];
            let t = b.tangent_size;
            if let Some(m) = &b.manifold {
                plus_jacobian.clear();
                plus_jacobian.resize(b.size * t, 0.0);
                if !m.plus_jacobian(xs, &mut plus_jacobian) {
                    continue;
                }
            }
            for (i, (&v, &(lo, hi))) in xs.iter().zip(bounds.iter()).enumerate() {
                let (at_lower, at_upper) = (v <= lo, v >= hi);
                if !(at_lower || at_upper) {
                    continue;
                }
                let row = b
                    .manifold
                    .as_ref()
                    .map(|_| &plus_jacobian[i * t..(i + 1) * t]);
                let d = motion(b, i, row);
                if !((at_lower && d < 0.0) || (at_upper && d > 0.0)) {
                    continue;
                }
                let mut flag = |j: usize| {
                    let h = &mut held[b.tangent_offset + j];
                    if !*h {
                        *h = true;
                        count += 1;
                    }
                };
                match row {
                    Some(row) => row
                        .iter()
                        .enumerate()
                        .filter(|(_, a)| **a != 0.0)
                        .for_each(|(j, _)| flag(j)),
                    None => flag(i),
                }
            }
        }
        count
    }

    /// The largest `α ∈ [0, 1]` for which the segment from `x` to the unprojected trial point
    /// `x_trial` stays inside the bounds, coordinate by coordinate in the ambient space
    /// (`αᵢ = (bound − xᵢ) / (x_trialᵢ − xᵢ)`): exact along the step for Euclidean blocks and
    /// decoupled translations, the chord of the retraction otherwise.
    pub fn feasible_fraction(&self, x: &[f64], x_trial: &[f64]) -> f64 {
        let mut alpha: f64 = 1.0;
        for b in &self.blocks {
            let Some(bounds) = &b.bounds else { continue };
            for (i, &(lo, hi)) in bounds.iter().enumerate() {
                let (a, y) = (x[b.state_offset + i], x_trial[b.state_offset + i]);
                if y < lo && y < a {
                    alpha = alpha.min(((lo - a) / (y - a)).max(0.0));
                } else if y > hi && y > a {
                    alpha = alpha.min(((hi - a) / (y - a)).max(0.0));
                }
            }
        }
        alpha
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
