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
                let mut product = [0.0; MAX_FIXED * MAX_FIXED];
                for c in contribs {
                    let ci = s.cols[c.i_block];
                    let a = &values[c.a_offset..c.a_offset + c.rows * cj.size];
                    let b = &values[c.b_offset..c.b_offset + c.rows * ci.size];
                    // P = Bᵀ A (size_I × size_J, row-major), then added into the CSC columns.
                    let p = &mut product[..ci.size * cj.size];
                    match (c.rows, ci.size, cj.size) {
                        (3, 3, 3) => bt_a::<3, 3, 3>(b, a, p),
                        (4, 4, 4) => bt_a::<4, 4, 4>(b, a, p),
                        (6, 6, 6) => bt_a::<6, 6, 6>(b, a, p),
                        (r, si, sj) if si <= MAX_FIXED && sj <= MAX_FIXED => {
                            bt_a_dyn(b, a, p, r, si, sj)
                        }
                        _ => {
                            accumulate_large(
                                c,
                                a,
                                b,
                                ci.size,
                                cj.size,
                                col_ptr,
                                cj.position,
                                base,
                                out,
                            );
                            continue;
                        }
                    }
                    let (si, sj) = (ci.size, cj.size);
                    for jj in 0..sj {
                        let col_start = col_ptr[cj.position + jj] - base;
                        match c.off_diagonal_prefix {
                            None => {
                                for i in jj..sj {
                                    out[col_start + i - jj] += p[i * sj + jj];
                                }
                            }
                            Some(prefix) => {
                                let start = col_start + (sj - jj) + prefix;
                                for i in 0..si {
                                    out[start + i] += p[i * sj + jj];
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

/// Largest block size of the product kernels (larger blocks take [`accumulate_large`]).
const MAX_FIXED: usize = 9;

/// `p (SI × SJ) = bᵀ (SI × R) · a (R × SJ)` for row-major `b` (R × SI) and `a` (R × SJ).
#[inline(always)]
fn bt_a<const R: usize, const SI: usize, const SJ: usize>(b: &[f64], a: &[f64], p: &mut [f64]) {
    let a = &a[..R * SJ];
    let b = &b[..R * SI];
    let p = &mut p[..SI * SJ];
    p.fill(0.0);
    for k in 0..R {
        for i in 0..SI {
            let bi = b[k * SI + i];
            for j in 0..SJ {
                p[i * SJ + j] += bi * a[k * SJ + j];
            }
        }
    }
}

/// [`bt_a`] with run-time sizes.
fn bt_a_dyn(b: &[f64], a: &[f64], p: &mut [f64], rows: usize, si: usize, sj: usize) {
    p.fill(0.0);
    for k in 0..rows {
        let ak = &a[k * sj..(k + 1) * sj];
        for i in 0..si {
            let bi = b[k * si + i];
            for (pj, aj) in p[i * sj..(i + 1) * sj].iter_mut().zip(ak) {
                *pj += bi * aj;
            }
        }
    }
}

/// Adds `Bᵀ A` of one contribution straight into the CSC columns (blocks larger than
/// [`MAX_FIXED`]).
#[allow(clippy::too_many_arguments)]
fn accumulate_large(
    c: &Contribution,
    a: &[f64],
    b: &[f64],
    si: usize,
    sj: usize,
    col_ptr: &[usize],
    position: usize,
    base: usize,
    out: &mut [f64],
) {
    for jj in 0..sj {
        let col_start = col_ptr[position + jj] - base;
        match c.off_diagonal_prefix {
            None => {
                for i in jj..sj {
                    let mut sum = 0.0;
                    for k in 0..c.rows {
                        sum += b[k * sj + i] * a[k * sj + jj];
                    }
                    out[col_start + i - jj] += sum;
                }
            }
            Some(prefix) => {
                let start = col_start + (sj - jj) + prefix;
                for i in 0..si {
                    let mut sum = 0.0;
                    for k in 0..c.rows {
                        sum += b[k * si + i] * a[k * sj + jj];
                    }
                    out[start + i] += sum;
                }
            }
        }
    }
}
