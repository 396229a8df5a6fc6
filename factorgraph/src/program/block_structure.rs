//! Block-sparse matrices with a layout computed once (Ceres' `CompressedRowBlockStructure`).

use std::sync::Arc;

use rayon::prelude::*;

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
    /// Per column block: `(row block, value offset)` of its cells, in row order.
    columns: Vec<Vec<(usize, usize)>>,
    num_rows: usize,
    num_cols: usize,
    num_values: usize,
}

/// Row blocks per parallel task in the matrix-vector products.
const ROWS_PER_TASK: usize = 512;

/// Dispatches a cell kernel on the column width: compile-time widths for the common block
/// sizes (so the inner loops unroll), a generic loop otherwise.
macro_rules! by_width {
    ($width:expr, $kernel:ident, $generic:ident, $($arg:expr),*) => {
        match $width {
            1 => $kernel::<1>($($arg),*),
            2 => $kernel::<2>($($arg),*),
            3 => $kernel::<3>($($arg),*),
            4 => $kernel::<4>($($arg),*),
            6 => $kernel::<6>($($arg),*),
            7 => $kernel::<7>($($arg),*),
            9 => $kernel::<9>($($arg),*),
            _ => $generic($($arg),*),
        }
    };
}

/// `out[i] += Σⱼ cell[i][j] x[j]` for a row-major cell of width `W`.
#[inline(always)]
fn cell_times_x<const W: usize>(cell: &[f64], x: &[f64], out: &mut [f64]) {
    let x = &x[..W];
    for (o, r) in out.iter_mut().zip(cell.chunks_exact(W)) {
        let mut sum = 0.0;
        for j in 0..W {
            sum += r[j] * x[j];
        }
        *o += sum;
    }
}

fn cell_times_x_generic(cell: &[f64], x: &[f64], out: &mut [f64]) {
    let w = x.len();
    for (o, r) in out.iter_mut().zip(cell.chunks_exact(w)) {
        *o += r.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
    }
}

/// `out[j] += Σᵢ cell[i][j] x[i]` for a row-major cell of width `W`.
#[inline(always)]
fn cell_transpose_times_x<const W: usize>(cell: &[f64], x: &[f64], out: &mut [f64]) {
    let out = &mut out[..W];
    for (xi, r) in x.iter().zip(cell.chunks_exact(W)) {
        for j in 0..W {
            out[j] += r[j] * xi;
        }
    }
}

fn cell_transpose_times_x_generic(cell: &[f64], x: &[f64], out: &mut [f64]) {
    let w = out.len();
    for (xi, r) in x.iter().zip(cell.chunks_exact(w)) {
        for (o, a) in out.iter_mut().zip(r) {
            *o += a * xi;
        }
    }
}

/// `out[j] += Σᵢ cell[i][j]²`.
#[inline(always)]
fn cell_column_norms<const W: usize>(cell: &[f64], out: &mut [f64]) {
    let out = &mut out[..W];
    for r in cell.chunks_exact(W) {
        for j in 0..W {
            out[j] += r[j] * r[j];
        }
    }
}

fn cell_column_norms_generic(cell: &[f64], out: &mut [f64]) {
    let w = out.len();
    for r in cell.chunks_exact(w) {
        for (o, a) in out.iter_mut().zip(r) {
            *o += a * a;
        }
    }
}

/// `cell[i][j] *= scale[j]`.
#[inline(always)]
fn cell_scale<const W: usize>(cell: &mut [f64], scale: &[f64]) {
    let scale = &scale[..W];
    for r in cell.chunks_exact_mut(W) {
        for j in 0..W {
            r[j] *= scale[j];
        }
    }
}

fn cell_scale_generic(cell: &mut [f64], scale: &[f64]) {
    let w = scale.len();
    for r in cell.chunks_exact_mut(w) {
        for (a, s) in r.iter_mut().zip(scale) {
            *a *= s;
        }
    }
}

impl BlockStructure {
    /// Builds a structure from column block sizes and, per row block, its size and the column
    /// blocks of its cells (in the order their values are to be stored).
    pub fn new<R, C>(col_sizes: &[usize], rows: R) -> Self
    where
        R: IntoIterator<Item = (usize, C)>,
        C: IntoIterator<Item = usize>,
    {
        let rows = rows.into_iter();
        let mut cols = Vec::with_capacity(col_sizes.len());
        let mut position = 0;
        for &size in col_sizes {
            cols.push(Block { size, position });
            position += size;
        }
        let num_cols = position;
        let mut row_blocks = Vec::with_capacity(rows.size_hint().0);
        let mut row_position = 0;
        let mut offset = 0;
        for (size, cells) in rows {
            let cells = cells.into_iter();
            let (lower, upper) = cells.size_hint();
            let mut row_cells = Vec::with_capacity(upper.unwrap_or(lower));
            for col in cells {
                row_cells.push(Cell { col, offset });
                offset += size * cols[col].size;
            }
            row_blocks.push(RowBlock {
                block: Block {
                    size,
                    position: row_position,
                },
                cells: row_cells,
            });
            row_position += size;
        }
        let mut counts = vec![0usize; cols.len()];
        for row in &row_blocks {
            for c in &row.cells {
                counts[c.col] += 1;
            }
        }
        let mut columns: Vec<Vec<(usize, usize)>> =
            counts.iter().map(|&n| Vec::with_capacity(n)).collect();
        for (r, row) in row_blocks.iter().enumerate() {
            for c in &row.cells {
                columns[c.col].push((r, c.offset));
            }
        }
        Self {
            cols,
            columns,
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
        r.cells.last().map_or_else(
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

    /// Splits `y` (one entry per scalar row) into the slices of consecutive row-block groups.
    fn row_groups<'a>(&self, y: &'a mut [f64]) -> Vec<(std::ops::Range<usize>, &'a mut [f64])> {
        let s = &*self.structure;
        let mut out = Vec::with_capacity(s.rows.len() / ROWS_PER_TASK + 1);
        let mut rest: &mut [f64] = y;
        let mut start = 0;
        while start < s.rows.len() {
            let end = (start + ROWS_PER_TASK).min(s.rows.len());
            let len: usize = s.rows[start..end].iter().map(|r| r.block.size).sum();
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(len);
            out.push((start..end, mine));
            rest = tail;
            start = end;
        }
        out
    }

    /// Splits `y` (one entry per scalar column) into per-column-block slices.
    fn column_slices<'a>(&self, y: &'a mut [f64]) -> Vec<&'a mut [f64]> {
        let mut out = Vec::with_capacity(self.structure.cols.len());
        let mut rest: &mut [f64] = y;
        for c in &self.structure.cols {
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(c.size);
            out.push(mine);
            rest = tail;
        }
        out
    }

    /// `y = A x`, in parallel over row blocks.
    pub fn multiply(&self, x: &[f64], y: &mut [f64]) {
        let s = &*self.structure;
        let values = &self.values;
        self.row_groups(y).into_par_iter().for_each(|(rows, out)| {
            let base = s.rows[rows.start].block.position;
            for row in &s.rows[rows] {
                let p = row.block.position - base;
                let out = &mut out[p..p + row.block.size];
                out.fill(0.0);
                for cell in &row.cells {
                    let col = s.cols[cell.col];
                    let xs = &x[col.position..col.position + col.size];
                    let vals = &values[cell.offset..cell.offset + row.block.size * col.size];
                    by_width!(col.size, cell_times_x, cell_times_x_generic, vals, xs, out);
                }
            }
        });
    }

    /// `y = Aᵀ x`, in parallel over column blocks (each sums its cells in row order, so the
    /// result does not depend on the thread count).
    pub fn transpose_multiply(&self, x: &[f64], y: &mut [f64]) {
        let s = &*self.structure;
        let values = &self.values;
        self.column_slices(y)
            .into_par_iter()
            .with_min_len(64)
            .enumerate()
            .for_each(|(c, out)| {
                out.fill(0.0);
                let size = s.cols[c].size;
                for &(r, offset) in &s.columns[c] {
                    let row = s.rows[r].block;
                    let xs = &x[row.position..row.position + row.size];
                    let vals = &values[offset..offset + row.size * size];
                    by_width!(
                        size,
                        cell_transpose_times_x,
                        cell_transpose_times_x_generic,
                        vals,
                        xs,
                        out
                    );
                }
            });
    }

    /// `out[j] = Σᵢ A_ij²` (squared column norms), in parallel over column blocks.
    pub fn squared_column_norms(&self, out: &mut [f64]) {
        let s = &*self.structure;
        let values = &self.values;
        self.column_slices(out)
            .into_par_iter()
            .with_min_len(64)
            .enumerate()
            .for_each(|(c, o)| {
                o.fill(0.0);
                let size = s.cols[c].size;
                for &(r, offset) in &s.columns[c] {
                    let rows = s.rows[r].block.size;
                    let cell = &values[offset..offset + rows * size];
                    by_width!(size, cell_column_norms, cell_column_norms_generic, cell, o);
                }
            });
    }

    /// `A ← A · diag(scale)`, in parallel over row blocks.
    pub fn scale_columns(&mut self, scale: &[f64]) {
        let s = Arc::clone(&self.structure);
        let mut groups: Vec<(std::ops::Range<usize>, &mut [f64])> = Vec::new();
        let mut rest: &mut [f64] = &mut self.values;
        let mut consumed = 0;
        let mut start = 0;
        while start < s.rows.len() {
            let end = (start + ROWS_PER_TASK).min(s.rows.len());
            let hi = s.row_values_end(end - 1);
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(hi - consumed);
            groups.push((start..end, mine));
            rest = tail;
            start = end;
            consumed = hi;
        }
        groups.into_par_iter().for_each(|(rows, vals)| {
            let base = s.row_values_start(rows.start);
            for row in &s.rows[rows] {
                for cell in &row.cells {
                    let col = s.cols[cell.col];
                    let sc = &scale[col.position..col.position + col.size];
                    let o = cell.offset - base;
                    let cell_values = &mut vals[o..o + row.block.size * col.size];
                    by_width!(col.size, cell_scale, cell_scale_generic, cell_values, sc);
                }
            }
        });
    }

    /// The matrix in compressed-row form.
    pub fn to_csr(&self) -> sprs::CsMat<f64> {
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
        let shape = (s.num_rows(), s.num_cols());
        match sprs::CsMat::try_new(shape, row_offsets, col_indices, values) {
            Ok(matrix) => matrix,
            // Not reached (rows are built sorted and in range); triplets cannot fail.
            Err((row_offsets, col_indices, values, _)) => {
                let mut triplets = sprs::TriMat::new(shape);
                for row in 0..shape.0 {
                    for k in row_offsets[row]..row_offsets[row + 1] {
                        triplets.add_triplet(row, col_indices[k], values[k]);
                    }
                }
                triplets.to_csr()
            }
        }
    }

    /// The matrix as a dense row-major vector (for small problems and tests).
    pub fn to_dense(&self) -> Vec<f64> {
        crate::sparse::csr_to_dense(&self.to_csr())
    }
}
