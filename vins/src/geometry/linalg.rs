//! Small, panic-free wrappers around nalgebra decompositions (crate-private).
//!
//! nalgebra's `SVD::new` / `SymmetricEigen::new` loop forever or panic on NaN input; these
//! wrappers check finiteness first and bound the number of iterations.

use super::error::{GeometryError, Result};
use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3, SVD};

const MAX_ITER: usize = 10_000;

/// SVD of a 3×3 matrix, `M = U diag(s) Vᵀ`, singular values sorted in decreasing order.
pub(crate) fn svd3(m: &Matrix3<f64>) -> Result<(Matrix3<f64>, Vector3<f64>, Matrix3<f64>)> {
    if !m.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::InvalidInput("non-finite matrix entry"));
    }
    let svd = SVD::try_new(*m, true, true, f64::EPSILON, MAX_ITER)
        .ok_or(GeometryError::Numerical("3x3 SVD did not converge"))?;
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => Ok((u, svd.singular_values, v_t.transpose())),
        _ => Err(GeometryError::Numerical("3x3 SVD vectors missing")),
    }
}

/// Right singular vectors and singular values of a dynamic matrix (`A = U S Vᵀ`), sorted by
/// decreasing singular value. Matrices with fewer rows than columns are padded with zero
/// rows so that the full `n×n` right basis (including the null space) is returned.
/// Returns `(V, s)` where column `j` of `V` belongs to `s[j]` (length `ncols`).
pub(crate) fn right_singular(a: &DMatrix<f64>) -> Result<(DMatrix<f64>, DVector<f64>)> {
    if !a.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::InvalidInput("non-finite matrix entry"));
    }
    let (r, c) = a.shape();
    let padded;
    let m = if r < c {
        let mut p = DMatrix::zeros(c, c);
        p.view_mut((0, 0), (r, c)).copy_from(a);
        padded = p;
        padded
    } else {
        a.clone()
    };
    let svd = SVD::try_new(m, false, true, f64::EPSILON, MAX_ITER)
        .ok_or(GeometryError::Numerical("SVD did not converge"))?;
    let v_t = svd
        .v_t
        .ok_or(GeometryError::Numerical("SVD right vectors missing"))?;
    Ok((v_t.transpose(), svd.singular_values))
}

/// Symmetric eigen-decomposition sorted by *increasing* eigenvalue: returns `(λ, V)` with
/// column `j` of `V` the unit eigenvector of `λ[j]`.
pub(crate) fn sym_eigen_ascending(m: &DMatrix<f64>) -> Result<(DVector<f64>, DMatrix<f64>)> {
    if !m.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::InvalidInput("non-finite matrix entry"));
    }
    let n = m.nrows();
    let eig = SymmetricEigen::try_new(m.clone(), f64::EPSILON, MAX_ITER).ok_or(
        GeometryError::Numerical("symmetric eigen-decomposition did not converge"),
    )?;
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let vals = DVector::from_iterator(n, order.iter().map(|&i| eig.eigenvalues[i]));
    let mut vecs = DMatrix::zeros(n, n);
    for (j, &i) in order.iter().enumerate() {
        vecs.set_column(j, &eig.eigenvectors.column(i));
    }
    Ok((vals, vecs))
}

/// Projects a 3×3 matrix onto SO(3) (closest rotation in Frobenius norm).
pub(crate) fn nearest_rotation(m: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let (u, _s, v) = svd3(m)?;
    let mut d = Matrix3::identity();
    if (u * v.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Ok(u * d * v.transpose())
}

/// Least-squares solution of `A x = b` via SVD (singular values below `1e-12 σ_max`
/// treated as zero).
pub(crate) fn lstsq(a: &DMatrix<f64>, b: &DVector<f64>) -> Result<DVector<f64>> {
    if !a.iter().chain(b.iter()).all(|x| x.is_finite()) {
        return Err(GeometryError::InvalidInput(
            "non-finite least-squares system",
        ));
    }
    let svd = SVD::try_new(a.clone(), true, true, f64::EPSILON, MAX_ITER)
        .ok_or(GeometryError::Numerical("SVD did not converge"))?;
    let smax = svd.singular_values.max();
    svd.solve(b, 1e-12 * smax.max(f64::MIN_POSITIVE))
        .map_err(|_| GeometryError::Numerical("least-squares solve failed"))
}
