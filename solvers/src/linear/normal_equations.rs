//! The normal matrix `H = JᵀJ` in compressed-column form (lower triangle), with its pattern
//! computed once from the Jacobian's block structure and refilled in parallel every iteration.

use std::sync::Arc;

use factorgraph::program::{BlockSparseMatrix, BlockStructure};

use super::block_csc::SymmetricBlockPattern;
use rayon::prelude::*;

/// One product `Bᵀ A` (cells of the same row block) that adds to block `(I, J)` of `H`, `I ≥ J`.
#[derive(Debug, Clone, Copy)]
struct Contribution {
    /// Rows of the row block.
    rows: usize,
    /// Offset of cell A (column block J) in the Jacobian values.
    a_offset: usize,
    /// Offset of cell B (column block I).
    b_offset: usize,
    /// Column block I (rows of H).
    i_block: usize,
    /// `None` for the diagonal block; otherwise the row offset of block I inside the columns of J
    /// past the diagonal part.
    off_diagonal_prefix: Option<usize>,
}

/// `H = JᵀJ` (lower triangle, CSC) for a fixed Jacobian structure.
#[derive(Debug, Clone)]
pub(crate) struct NormalEquations {
    structure: Arc<BlockStructure>,
    /// Pattern of `H` over the Jacobian's column blocks.
    pub pattern: SymmetricBlockPattern,
    /// CSC values.
    pub values: Vec<f64>,
    /// Per column block J: its contributions.
    contributions: Vec<Vec<Contribution>>,
}

impl NormalEquations {
    /// Computes the pattern of `JᵀJ` for `structure`.
    pub fn new(structure: &Arc<BlockStructure>) -> Self {
        let s = &**structure;
        let nb = s.cols.len();
        let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for row in &s.rows {
            for a in &row.cells {
                for b in &row.cells {
                    if b.col > a.col {
                        neighbours[a.col].push(b.col);
                    }
                }
            }
        }
        let sizes: Vec<usize> = s.cols.iter().map(|c| c.size).collect();
        let pattern = SymmetricBlockPattern::new(&sizes, neighbours);
        let mut contributions: Vec<Vec<Contribution>> = vec![Vec::new(); nb];
        for row in &s.rows {
            for a in &row.cells {
                for b in &row.cells {
                    if b.col < a.col {
                        continue;
                    }
                    let off_diagonal_prefix = pattern.locate(b.col, a.col).and_then(|l| l.prefix);
                    contributions[a.col].push(Contribution {
                        rows: row.block.size,
                        a_offset: a.offset,
                        b_offset: b.offset,
                        i_block: b.col,
                        off_diagonal_prefix,
                    });
                }
            }
        }
        let nnz = pattern.nnz();
        Self {
            structure: Arc::clone(structure),
            pattern,
            values: vec![0.0; nnz],
            contributions,
        }
    }

    /// Refills `values` with `JᵀJ + diag(d²)`, in parallel over column blocks.
    pub fn compute(&mut self, jacobian: &BlockSparseMatrix, d: &[f64]) {
        let s = &*self.structure;
        let col_ptr = &self.pattern.col_ptr;
        // Split values by column block.
        let mut slices: Vec<&mut [f64]> = Vec::with_capacity(s.cols.len());
        let mut rest: &mut [f64] = &mut self.values;
        for col in &s.cols {
            let len = col_ptr[col.position + col.size] - col_ptr[col.position];
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(len);
            slices.push(mine);
            rest = tail;
        }
        let values = &jacobian.values;
        slices
            .par_iter_mut()
            .zip(self.contributions.par_iter())
            .enumerate()
            .with_min_len(16)
            .for_each(|(jb, (out, contribs))| {
                out.fill(0.0);
                let cj = s.cols[jb];
                let base = col_ptr[cj.position];
                for c in contribs {
                    let ci = s.cols[c.i_block];
                    let a = &values[c.a_offset..c.a_offset + c.rows * cj.size];
                    let b = &values[c.b_offset..c.b_offset + c.rows * ci.size];
                    for jj in 0..cj.size {
                        let col_start = col_ptr[cj.position + jj] - base;
                        match c.off_diagonal_prefix {
                            None => {
                                for i in jj..cj.size {
                                    let mut sum = 0.0;
                                    for k in 0..c.rows {
                                        sum += b[k * cj.size + i] * a[k * cj.size + jj];
                                    }
                                    out[col_start + i - jj] += sum;
                                }
                            }
                            Some(prefix) => {
                                let start = col_start + (cj.size - jj) + prefix;
                                for i in 0..ci.size {
                                    let mut sum = 0.0;
                                    for k in 0..c.rows {
                                        sum += b[k * ci.size + i] * a[k * cj.size + jj];
                                    }
                                    out[start + i] += sum;
                                }
                            }
                        }
                    }
                }
                for jj in 0..cj.size {
                    let dj = d[cj.position + jj];
                    out[col_ptr[cj.position + jj] - base] += dj * dj;
                }
            });
    }
}
