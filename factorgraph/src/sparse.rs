//! The exchange format of [`Problem::evaluate`](crate::Problem::evaluate)'s Jacobian:
//! [`sprs::CsMat`] (compressed sparse rows), with conversions to faer and to dense.

use faer::sparse::{SparseRowMat, SymbolicSparseRowMat};
use sprs::CsMat;

/// A copy of `matrix` as faer's compressed-row matrix (`O(nnz)`; a CSC input is converted).
///
/// ```
/// use factorgraph::csr_to_faer;
/// let a = sprs::CsMat::new((2, 2), vec![0, 1, 2], vec![1, 0], vec![3.0, 4.0]);
/// let f = csr_to_faer(&a);
/// assert_eq!(f.to_dense()[(0, 1)], 3.0);
/// ```
pub fn csr_to_faer(matrix: &CsMat<f64>) -> SparseRowMat<usize, f64> {
    let csr;
    let matrix = if matrix.is_csr() {
        matrix
    } else {
        csr = matrix.to_csr();
        &csr
    };
    let (rows, cols) = matrix.shape();
    let mut row_ptr = Vec::with_capacity(rows + 1);
    let mut col_idx = Vec::with_capacity(matrix.nnz());
    let mut values = Vec::with_capacity(matrix.nnz());
    row_ptr.push(0);
    for row in matrix.outer_iterator() {
        for (col, &value) in row.iter() {
            col_idx.push(col);
            values.push(value);
        }
        row_ptr.push(col_idx.len());
    }
    // A `CsMat` keeps its rows sorted and its indices in range: faer's checks hold.
    SparseRowMat::new(
        SymbolicSparseRowMat::new_checked(rows, cols, row_ptr, None, col_idx),
        values,
    )
}

/// `matrix` as a dense row-major vector (`rows · cols` entries; for small problems and tests).
pub fn csr_to_dense(matrix: &CsMat<f64>) -> Vec<f64> {
    let (rows, cols) = matrix.shape();
    let mut dense = vec![0.0; rows * cols];
    for (&value, (row, col)) in matrix.iter() {
        dense[row * cols + col] += value;
    }
    dense
}
