//! A symmetric block-sparse matrix stored as the lower triangle in compressed-column form (the
//! input faer's sparse Cholesky takes), with the block pattern fixed once.

/// Where block `(I, J)`, `I ≥ J`, lives in the column-compressed lower triangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct BlockLocation {
    /// Column block.
    pub j: usize,
    /// Row block.
    pub i: usize,
    /// `None` on the diagonal; else rows of earlier off-diagonal blocks in these columns.
    pub prefix: Option<usize>,
}

/// Pattern of a symmetric block matrix: column blocks and, per column block `J`, the sorted
/// row blocks `I > J` that are non-zero.
#[derive(Debug, Clone)]
pub(crate) struct SymmetricBlockPattern {
    /// Block sizes.
    pub sizes: Vec<usize>,
    /// Scalar position of each block.
    pub positions: Vec<usize>,
    /// Per column block: sorted off-diagonal row blocks.
    pub neighbours: Vec<Vec<usize>>,
    prefixes: Vec<Vec<usize>>,
    /// Per column block J: offset of its diagonal block, then of each neighbour block, in the
    /// block-contiguous storage (each block row-major `size_I × size_J`, diagonal blocks square).
    block_offsets: Vec<Vec<usize>>,
    /// Length of the block-contiguous storage.
    pub block_storage_len: usize,
    /// CSC column pointers.
    pub col_ptr: Vec<usize>,
    /// CSC row indices.
    pub row_idx: Vec<usize>,
}

impl SymmetricBlockPattern {
    /// `neighbours[J]`: row blocks `I > J` (any order, duplicates allowed).
    pub fn new(sizes: &[usize], mut neighbours: Vec<Vec<usize>>) -> Self {
        for n in &mut neighbours {
            n.sort_unstable();
            n.dedup();
            n.shrink_to_fit();
        }
        let mut positions = Vec::with_capacity(sizes.len());
        let mut p = 0;
        for &s in sizes {
            positions.push(p);
            p += s;
        }
        let prefixes: Vec<Vec<usize>> = neighbours
            .iter()
            .map(|n| {
                let mut acc = 0;
                n.iter()
                    .map(|&i| {
                        let v = acc;
                        acc += sizes[i];
                        v
                    })
                    .collect()
            })
            .collect();
        let mut block_offsets = Vec::with_capacity(sizes.len());
        let mut acc = 0;
        for (jb, &sj) in sizes.iter().enumerate() {
            let mut offs = Vec::with_capacity(neighbours[jb].len() + 1);
            offs.push(acc);
            acc += sj * sj;
            for &ib in &neighbours[jb] {
                offs.push(acc);
                acc += sizes[ib] * sj;
            }
            block_offsets.push(offs);
        }
        let mut col_ptr = Vec::with_capacity(p + 1);
        let nnz: usize = sizes
            .iter()
            .zip(&neighbours)
            .map(|(&s, n)| s * (s + 1) / 2 + s * n.iter().map(|&i| sizes[i]).sum::<usize>())
            .sum();
        let mut row_idx = Vec::with_capacity(nnz);
        col_ptr.push(0);
        for (jb, &size) in sizes.iter().enumerate() {
            for jj in 0..size {
                row_idx.extend(positions[jb] + jj..positions[jb] + size);
                for &ib in &neighbours[jb] {
                    row_idx.extend(positions[ib]..positions[ib] + sizes[ib]);
                }
                col_ptr.push(row_idx.len());
            }
        }
        Self {
            sizes: sizes.to_vec(),
            positions,
            neighbours,
            prefixes,
            block_offsets,
            block_storage_len: acc,
            col_ptr,
            row_idx,
        }
    }

    /// Scalar dimension.
    pub fn dim(&self) -> usize {
        self.col_ptr.len() - 1
    }

    /// Number of stored values.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Location of block `(i, j)` (either order); `None` if it is not in the pattern.
    pub fn locate(&self, a: usize, b: usize) -> Option<BlockLocation> {
        let (i, j) = if a >= b { (a, b) } else { (b, a) };
        if i == j {
            return Some(BlockLocation { j, i, prefix: None });
        }
        let n = &self.neighbours[j];
        let k = n.binary_search(&i).ok()?;
        Some(BlockLocation {
            j,
            i,
            prefix: Some(self.prefixes[j][k]),
        })
    }

    /// Offset in the block-contiguous storage of block `(a, b)` stored with the larger index as
    /// its row block; `None` if absent.
    #[inline]
    pub fn block_offset(&self, a: usize, b: usize) -> Option<usize> {
        let (i, j) = if a >= b { (a, b) } else { (b, a) };
        if i == j {
            return Some(self.block_offsets[j][0]);
        }
        let k = self.neighbours[j].binary_search(&i).ok()?;
        Some(self.block_offsets[j][k + 1])
    }

    /// Copies the block-contiguous storage into CSC lower-triangle values.
    pub fn blocks_to_csc(&self, blocks: &[f64], values: &mut [f64]) {
        for (jb, &sj) in self.sizes.iter().enumerate() {
            let offs = &self.block_offsets[jb];
            for jj in 0..sj {
                let mut k = self.col_ptr[self.positions[jb] + jj];
                let diag = &blocks[offs[0]..offs[0] + sj * sj];
                for ii in jj..sj {
                    values[k] = diag[ii * sj + jj];
                    k += 1;
                }
                for (n, &ib) in self.neighbours[jb].iter().enumerate() {
                    let si = self.sizes[ib];
                    let blk = &blocks[offs[n + 1]..offs[n + 1] + si * sj];
                    for ii in 0..si {
                        values[k] = blk[ii * sj + jj];
                        k += 1;
                    }
                }
            }
        }
    }

    /// The lower triangle of the symmetric matrix, dense column-major `n × n`, from
    /// block-contiguous storage (lower blocks), into `dense` (resized, reusing its allocation):
    /// what a dense `LLᵀ` reads. Every lower entry is written (zero outside the pattern); the
    /// strict upper triangle is unspecified.
    pub fn blocks_to_dense_lower(&self, blocks: &[f64], dense: &mut Vec<f64>) {
        let n = self.dim();
        if dense.len() == n * n {
            dense.fill(0.0);
        } else {
            dense.clear();
            dense.resize(n * n, 0.0);
        }
        for (jb, &sj) in self.sizes.iter().enumerate() {
            let offs = &self.block_offsets[jb];
            let pj = self.positions[jb];
            let diagonal = &blocks[offs[0]..offs[0] + sj * sj];
            for jj in 0..sj {
                let column = &mut dense[(pj + jj) * n..(pj + jj + 1) * n];
                for ii in jj..sj {
                    column[pj + ii] = diagonal[ii * sj + jj];
                }
            }
            for (k, &ib) in self.neighbours[jb].iter().enumerate() {
                // Block (ib, jb), ib > jb: rows of ib, columns of jb, row-major.
                let si = self.sizes[ib];
                let pi = self.positions[ib];
                let block = &blocks[offs[k + 1]..offs[k + 1] + si * sj];
                for jj in 0..sj {
                    let column = &mut dense[(pj + jj) * n + pi..(pj + jj) * n + pi + si];
                    for (ii, v) in column.iter_mut().enumerate() {
                        *v = block[ii * sj + jj];
                    }
                }
            }
        }
    }
}
