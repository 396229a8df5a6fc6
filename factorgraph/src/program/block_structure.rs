//! Block-sparse matrices with a layout computed once (Ceres' `CompressedRowBlockStructure`).

use std::sync::Arc;

use crate::SparseMatrix;

/// A column (or row) block: `size` scalars starting at scalar index `position`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Block {
    /// Number of scalar columns (rows).
    pub size: usize,
    /// Index of the first scalar column (row).
    pub position: usize,
}

/// A non-zero dense cell of a row block: column block `col`, values at `offset..offset +
/// row.size * cols[col].size`, row-major.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    /// Column block index.
    pub col: usize,
    /// Offset of the cell's first value in the matrix's value array.
    pub offset: usize,
}

/// One row block (the rows of one residual block) and its cells, in ascending value offset.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RowBlock {
    /// The rows.
    pub block: Block,
    /// Its non-zero cells.
    pub cells: Vec<Cell>,
}

/// Layout of a block-sparse matrix: column blocks, row blocks and where each cell's values are.
///
/// Cells of consecutive row blocks are stored consecutively, so a range of row blocks owns a
/// contiguous range of values (used to fill the matrix in parallel without synchronisation).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BlockStructure {
    /// Column blocks.
    pub cols: Vec<Block>,
    /// Row blocks.
    pub rows: Vec<RowBlock>,
    num_rows: usize,
    num_cols: usize,
    num_values: usize,
}

impl BlockStructure {
    /// Builds a structure from column block sizes and, per row block, its size and the column
    /// blocks of its cells (in the order their values are to be stored).
    pub fn new(col_sizes: &[usize], rows: &[(usize, Vec<usize>)]) -> Self {
        let mut cols = Vec::with_capacity(col_sizes.len());
        let mut position = 0;
        for &size in col_sizes {
            cols.push(Block { size, position });
            position += size;
        }
        let num_cols = position;
        let mut row_blocks = Vec::with_capacity(rows.len());
        let mut row_position = 0;
        let mut offset = 0;
        for (size, cells) in rows {
            let mut row_cells = Vec::with_capacity(cells.len());
            for &col in cells {
                row_cells.push(Cell { col, offset });
                offset += size * cols[col].size;
            }
            row_blocks.push(RowBlock {
                block: Block {
                    size: *size,
                    position: row_position,
                },
                cells: row_cells,
            });
            row_position += size;
        }
        Self {
            cols,
            rows: row_blocks,
            num_rows: row_position,
            num_cols,
            num_values: offset,
        }
    }

    /// Number of scalar rows.
    pub fn num_rows(&self) -> usize {
        self.num_rows
    }

    /// Number of scalar columns.
    pub fn num_cols(&self) -> usize {
        self.num_cols
    }

    /// Number of stored values.
    pub fn num_values(&self) -> usize {
        self.num_values
    }

    /// A zero matrix with this structure.
    pub fn create_matrix(self: &Arc<Self>) -> BlockSparseMatrix {
        BlockSparseMatrix {
            values: vec![0.0; self.num_values],
            structure: Arc::clone(self),
        }
    }

    /// Offset one past the last value of row block `row`.
    pub fn row_values_end(&self, row: usize) -> usize {
        let r = &self.rows[row];
        r.cells
            .last()
            .map_or_else(
                || self.row_values_start(row),
                |c| c.offset + r.block.size * self.cols[c.col].size,
            )
    }

    /// Offset of the first value of row block `row` (where it would start if it had cells).
    pub fn row_values_start(&self, row: usize) -> usize {
        if let Some(c) = self.rows[row].cells.first() {
            return c.offset;
        }
        // An empty row starts where the previous non-empty row ended.
        (0..row)
            .rev()
            .find(|&r| !self.rows[r].cells.is_empty())
            .map_or(0, |r| self.row_values_end(r))
    }
}

/// A block-sparse matrix: a shared [`BlockStructure`] and its values.
#[derive(Debug, Clone)]
pub struct BlockSparseMatrix {
    /// The layout.
    pub structure: Arc<BlockStructure>,
    /// The values, laid out as the structure says.
    pub values: Vec<f64>,
}

impl BlockSparseMatrix {
    /// Number of scalar rows.
    pub fn num_rows(&self) -> usize {
        self.structure.num_rows()
    }

    /// Number of scalar columns.
    pub fn num_cols(&self) -> usize {
        self.structure.num_cols()
    }

    /// The values of cell `k` of row block `row` (row-major).
    pub fn cell(&self, row: usize, k: usize) -> &[f64] {
        let s = &self.structure;
        let r = &s.rows[row];
        let c = r.cells[k];
        &self.values[c.offset..c.offset + r.block.size * s.cols[c.col].size]
    }

    /// `y = A x`.
    pub fn multiply(&self, x: &[f64], y: &mut [f64]) {
        let s = &*self.structure;
        for row in &s.rows {
            let out = &mut y[row.block.position..row.block.position + row.block.size];
            out.fill(0.0);
            for cell in &row.cells {
                let col = s.cols[cell.col];
                let xs = &x[col.position..col.position + col.size];
                let vals = &self.values[cell.offset..cell.offset + row.block.size * col.size];
                for (i, o) in out.iter_mut().enumerate() {
                    let r = &vals[i * col.size..(i + 1) * col.size];
                    *o += r.iter().zip(xs).map(|(a, b)| a * b).sum::<f64>();
                }
            }
        }
    }

    /// `y = Aᵀ x`.
    pub fn transpose_multiply(&self, x: &[f64], y: &mut [f64]) {
        let s = &*self.structure;
        y.fill(0.0);
        for row in &s.rows {
            let xs = &x[row.block.position..row.block.position + row.block.size];
            for cell in &row.cells {
                let col = s.cols[cell.col];
                let vals = &self.values[cell.offset..cell.offset + row.block.size * col.size];
                let out = &mut y[col.position..col.position + col.size];
                for (i, xi) in xs.iter().enumerate() {
                    let r = &vals[i * col.size..(i + 1) * col.size];
                    for (o, a) in out.iter_mut().zip(r) {
                        *o += a * xi;
                    }
                }
            }
        }
    }

    /// `out[j] = Σᵢ A_ij²` (squared column norms).
    pub fn squared_column_norms(&self, out: &mut [f64]) {
        let s = &*self.structure;
        out.fill(0.0);
        for row in &s.rows {
            for cell in &row.cells {
                let col = s.cols[cell.col];
                let vals = &self.values[cell.offset..cell.offset + row.block.size * col.size];
                let o = &mut out[col.position..col.position + col.size];
                for r in vals.chunks_exact(col.size) {
                    for (oj, a) in o.iter_mut().zip(r) {
                        *oj += a * a;
                    }
                }
            }
        }
    }

    /// `A ← A · diag(scale)`.
    pub fn scale_columns(&mut self, scale: &[f64]) {
        let s = &*self.structure;
        for row in &s.rows {
            for cell in &row.cells {
                let col = s.cols[cell.col];
                let sc = &scale[col.position..col.position + col.size];
                let vals = &mut self.values[cell.offset..cell.offset + row.block.size * col.size];
                for r in vals.chunks_exact_mut(col.size) {
                    for (a, s) in r.iter_mut().zip(sc) {
                        *a *= s;
                    }
                }
            }
        }
    }

    /// The matrix in compressed-row form.
    pub fn to_csr(&self) -> SparseMatrix {
        let s = &*self.structure;
        let mut row_offsets = Vec::with_capacity(s.num_rows() + 1);
        let mut col_indices = Vec::with_capacity(self.values.len());
        let mut values = Vec::with_capacity(self.values.len());
        row_offsets.push(0);
        for row in &s.rows {
            let mut cells = row.cells.clone();
            cells.sort_by_key(|c| s.cols[c.col].position);
            for i in 0..row.block.size {
                for cell in &cells {
                    let col = s.cols[cell.col];
                    let start = cell.offset + i * col.size;
                    for j in 0..col.size {
                        col_indices.push(col.position + j);
                        values.push(self.values[start + j]);
                    }
                }
                row_offsets.push(values.len());
            }
        }
        SparseMatrix {
            num_rows: s.num_rows(),
            num_cols: s.num_cols(),
            row_offsets,
            col_indices,
            values,
        }
    }

    /// The matrix as a dense row-major vector (for small problems and tests).
    pub fn to_dense(&self) -> Vec<f64> {
        self.to_csr().to_dense()
    }
}
