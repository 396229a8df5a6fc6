//! Cholesky factorisations shared by the direct solvers: faer's sparse `LLᵀ` with the symbolic
//! analysis done once per pattern, and a dense `LLᵀ` for small systems.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use super::block_cholesky::{block_amd, BlockCholesky};
use super::block_csc::SymmetricBlockPattern;
use super::nested_dissection::nested_dissection;
use super::{finite_solution, LinearSolverError};
use crate::options::FillReducingOrdering;

/// Systems smaller than this are factorised on one thread.
const PARALLEL_MIN_DIMENSION: usize = 2000;

/// Under [`FillReducingOrdering::Automatic`], graphs with at least this many blocks that go to
/// faer's factorisation are ordered both by AMD and by nested dissection, and the ordering
/// with the smaller factor is kept (the block path always takes AMD: [`SparseCholesky::new`]).
const AUTOMATIC_MIN_BLOCKS: usize = 256;

/// A sparse `LLᵀ` of a fixed pattern; numeric factorisations reuse the symbolic one.
///
/// Patterns of small blocks only (pose graphs: 3, 4, 6) are factorised block by block
/// ([`BlockCholesky`]: ordering and symbolic analysis on the block graph, dense block kernels);
/// others (bundle adjustment's 9-parameter cameras) by faer's scalar/supernodal factorisation.
pub(crate) struct SparseCholesky {
    engine: Engine,
    ordering_name: &'static str,
}

enum Engine {
    Faer(Box<FaerCholesky>),
    Block(Box<BlockCholesky>),
}

/// faer's sparse `LLᵀ` with its symbolic analysis and workspace.
struct FaerCholesky {
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    buffer: MemBuffer,
    par: Par,
}

impl SparseCholesky {
    /// Symbolic analysis of `pattern` with the requested fill-reducing ordering.
    pub fn new(
        pattern: &SymmetricBlockPattern,
        ordering: FillReducingOrdering,
        par: Par,
    ) -> Result<Self, LinearSolverError> {
        if BlockCholesky::suits(pattern) {
            let block = Self::new_block(pattern, ordering)?;
            // Dense factors (large 3-D graphs: sphere2500) run faster on faer's supernodal
            // kernels: +51 % instructions on the block path there (callgrind).
            if matches!(&block.engine, Engine::Block(b) if !b.is_dense()) {
                return Ok(block);
            }
        }
        let (faer, ordering_name) = FaerCholesky::new(pattern, ordering, par)?;
        Ok(Self {
            engine: Engine::Faer(Box::new(faer)),
            ordering_name,
        })
    }

    /// The block factorisation, ordered on the block graph (AMD or nested dissection; AMD
    /// under `Automatic`).
    ///
    /// `Automatic` does not try nested dissection here: on every graph of `../shared/data/g2o`
    /// whose AMD factor is sparse enough for the block path, nested dissection's factor needed
    /// more flops (1.1–5×), and the dense factors where it can win leave this path for faer's,
    /// which compares both orderings. The comparison cost 14 M instructions (7 %) on intel.
    fn new_block(
        pattern: &SymmetricBlockPattern,
        ordering: FillReducingOrdering,
    ) -> Result<Self, LinearSolverError> {
        let (chol, ordering_name) = match ordering {
            FillReducingOrdering::Amd => (
                BlockCholesky::with_order(pattern, block_amd(pattern)?),
                "AMD",
            ),
            FillReducingOrdering::NestedDissection => (
                BlockCholesky::with_order(pattern, nested_dissection(&block_adjacency(pattern))),
                "nested dissection",
            ),
            FillReducingOrdering::Automatic => (
                BlockCholesky::with_order(pattern, block_amd(pattern)?),
                "AMD (automatic)",
            ),
        };
        Ok(Self {
            engine: Engine::Block(Box::new(chol)),
            ordering_name,
        })
    }

    /// Name of the ordering used.
    pub fn ordering_name(&self) -> &'static str {
        self.ordering_name
    }

    /// Factorises the matrix with lower triangle `values` and solves `A x = rhs` in place.
    pub fn factorize_and_solve(
        &mut self,
        pattern: &SymmetricBlockPattern,
        values: &[f64],
        rhs: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        match &mut self.engine {
            Engine::Faer(f) => f.factorize_and_solve(pattern, values, rhs),
            Engine::Block(b) => {
                b.factorize_and_solve(values, rhs)?;
                finite_solution(rhs, "block sparse Cholesky")
            }
        }
    }
}

impl FaerCholesky {
    fn new(
        pattern: &SymmetricBlockPattern,
        ordering: FillReducingOrdering,
        par: Par,
    ) -> Result<(Self, &'static str), LinearSolverError> {
        let n = pattern.dim();
        // Threads only pay off on large factors; small reduced systems factor faster alone.
        let par = if n < PARALLEL_MIN_DIMENSION {
            Par::Seq
        } else {
            par
        };
        let symbolic_h =
            SymbolicSparseColMatRef::new_checked(n, n, &pattern.col_ptr, None, &pattern.row_idx);
        let amd = || {
            factorize_symbolic_cholesky(
                symbolic_h,
                Side::Lower,
                SymmetricOrdering::Amd,
                CholeskySymbolicParams::default(),
            )
        };
        let nd = || {
            let block_perm = nested_dissection(&block_adjacency(pattern));
            let mut forward = Vec::with_capacity(n);
            for &b in &block_perm {
                let p = pattern.positions[b];
                forward.extend(p..p + pattern.sizes[b]);
            }
            let mut inverse = vec![0usize; n];
            for (new, &old) in forward.iter().enumerate() {
                inverse[old] = new;
            }
            let perm = PermRef::new_checked(&forward, &inverse, n);
            factorize_symbolic_cholesky(
                symbolic_h,
                Side::Lower,
                SymmetricOrdering::Custom(perm),
                CholeskySymbolicParams::default(),
            )
        };
        let (symbolic, ordering_name) = match ordering {
            FillReducingOrdering::Amd => (amd(), "AMD"),
            FillReducingOrdering::NestedDissection => (nd(), "nested dissection"),
            FillReducingOrdering::Automatic if pattern.sizes.len() < AUTOMATIC_MIN_BLOCKS => {
                (amd(), "AMD")
            }
            FillReducingOrdering::Automatic => {
                // Both symbolic analyses are cheap next to one numeric factorisation: keep the
                // ordering with the sparser factor.
                match (amd(), nd()) {
                    (Ok(a), Ok(b)) if b.len_val() < a.len_val() => {
                        (Ok(b), "nested dissection (automatic)")
                    }
                    (Ok(a), _) => (Ok(a), "AMD (automatic)"),
                    (Err(_), Ok(b)) => (Ok(b), "nested dissection (automatic)"),
                    (Err(e), Err(_)) => (Err(e), "AMD"),
                }
            }
        };
        let symbolic = symbolic
            .map_err(|e| LinearSolverError::Fatal(format!("symbolic Cholesky failed: {e:?}")))?;
        let req = symbolic
            .factorize_numeric_llt_scratch::<f64>(par, Default::default())
            .or(symbolic.solve_in_place_scratch::<f64>(1, par));
        let buffer = MemBuffer::try_new(req).map_err(|e| {
            LinearSolverError::Fatal(format!("cannot allocate the Cholesky workspace: {e:?}"))
        })?;
        Ok((
            Self {
                l_values: vec![0.0; symbolic.len_val()],
                symbolic,
                buffer,
                par,
            },
            ordering_name,
        ))
    }

    fn factorize_and_solve(
        &mut self,
        pattern: &SymmetricBlockPattern,
        values: &[f64],
        rhs: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        let n = pattern.dim();
        let h = SparseColMatRef::new(
            SymbolicSparseColMatRef::new_checked(n, n, &pattern.col_ptr, None, &pattern.row_idx),
            values,
        );
        let llt = self
            .symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                h,
                Side::Lower,
                LltRegularization::default(),
                self.par,
                MemStack::new(&mut self.buffer),
                Default::default(),
            )
            .map_err(|e| LinearSolverError::NotPositiveDefinite {
                solver: "sparse Cholesky",
                pivot: dense_pivot(e),
            })?;
        let x = MatMut::from_column_major_slice_mut(rhs, n, 1);
        llt.solve_in_place_with_conj(Conj::No, x, self.par, MemStack::new(&mut self.buffer));
        finite_solution(rhs, "sparse Cholesky")
    }
}

/// Adjacency lists of the block graph of `pattern`.
fn block_adjacency(pattern: &SymmetricBlockPattern) -> Vec<Vec<usize>> {
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); pattern.sizes.len()];
    for (j, n) in pattern.neighbours.iter().enumerate() {
        for &i in n {
            adj[i].push(j);
            adj[j].push(i);
        }
    }
    adj
}

/// The failing pivot of a dense (or supernodal) LLᵀ factorisation.
pub(crate) fn dense_pivot(e: faer::linalg::cholesky::llt::factor::LltError) -> Option<usize> {
    match e {
        faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } => Some(index),
    }
}
