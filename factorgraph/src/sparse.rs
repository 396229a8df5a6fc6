//! A plain compressed-row sparse matrix, the exchange format of [`Problem::evaluate`](crate::Problem::evaluate).

use serde::{Deserialize, Serialize};

/// Compressed sparse row matrix (CSR): row `i`'s entries are
/// `col_indices[row_offsets[i]..row_offsets[i+1]]` with `values` at the same positions.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SparseMatrix {
    /// Number of rows.
    pub num_rows: usize,
    /// Number of columns.
    pub num_cols: usize,
    /// `num_rows + 1` offsets into `col_indices` / `values`.
    pub row_offsets: Vec<usize>,
    /// Column index of each stored entry (ascending within a row).
    pub col_indices: Vec<usize>,
    /// Value of each stored entry.
    pub values: Vec<f64>,
}

impl SparseMatrix {
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// The matrix as a dense row-major `num_rows × num_cols` vector (for small problems and tests).
    pub fn to_dense(&self) -> Vec<f64> {
        let mut dense = vec![0.0; self.num_rows * self.num_cols];
        for row in 0..self.num_rows {
            for k in self.row_offsets[row]..self.row_offsets[row + 1] {
                dense[row * self.num_cols + self.col_indices[k]] += self.values[k];
            }
        }
        dense
    }

    /// `y = A x`.
    pub fn multiply(&self, x: &[f64], y: &mut [f64]) {
        for row in 0..self.num_rows {
            let mut sum = 0.0;
            for k in self.row_offsets[row]..self.row_offsets[row + 1] {
                sum += self.values[k] * x[self.col_indices[k]];
            }
            y[row] = sum;
        }
    }

    /// `y = Aᵀ x`.
    pub fn transpose_multiply(&self, x: &[f64], y: &mut [f64]) {
        y.fill(0.0);
        for row in 0..self.num_rows {
            for k in self.row_offsets[row]..self.row_offsets[row + 1] {
                y[self.col_indices[k]] += self.values[k] * x[row];
            }
        }
    }
}
