//! Small dense helpers shared by the pose-graph factors (row-major fixed-size arrays).

use nalgebra::{Matrix3, SMatrix};

/// The upper-triangular square root `S` (`SᵀS = Λ`) of a symmetric information matrix given
/// row-major, `N × N`. Uses Cholesky (`Λ = LLᵀ`, `S = Lᵀ`); if `Λ` is not positive definite
/// it falls back to the eigen-decomposition with negative eigenvalues clamped to zero
/// (`S = diag(√λ) Vᵀ`, then not triangular). Returns `None` for non-finite input.
pub(crate) fn sqrt_information<const N: usize>(information: &[f64]) -> Option<[[f64; N]; N]> {
    if information.len() != N * N || !information.iter().all(|v| v.is_finite()) {
        return None;
    }
    let m = SMatrix::<f64, N, N>::from_fn(|r, c| {
        0.5 * (information[r * N + c] + information[c * N + r])
    });
    let s = match m.cholesky() {
        Some(ch) => ch.l().transpose(),
        None => {
            let eig = nalgebra::DMatrix::from_fn(N, N, |r, c| m[(r, c)]).symmetric_eigen();
            let v = eig.eigenvectors.transpose();
            SMatrix::<f64, N, N>::from_fn(|r, c| eig.eigenvalues[r].max(0.0).sqrt() * v[(r, c)])
        }
    };
    Some(std::array::from_fn(|r| std::array::from_fn(|c| s[(r, c)])))
}

/// `y = S·x`.
#[inline]
pub(crate) fn mat_vec<const N: usize>(s: &[[f64; N]; N], x: &[f64; N]) -> [f64; N] {
    std::array::from_fn(|r| (0..N).map(|k| s[r][k] * x[k]).sum())
}

/// Writes `S·J` row-major into `out` (`J` is `N × C`).
#[inline]
pub(crate) fn whiten_into<const N: usize, const C: usize>(
    s: &[[f64; N]; N],
    j: &[[f64; C]; N],
    out: &mut [f64],
) {
    for r in 0..N {
        for c in 0..C {
            let mut acc = 0.0;
            for k in 0..N {
                acc += s[r][k] * j[k][c];
            }
            out[r * C + c] = acc;
        }
    }
}

/// Copies a 3×3 matrix into `j[r0..r0+3][c0..c0+3]`.
#[inline]
pub(crate) fn put3<const C: usize>(j: &mut [[f64; C]], r0: usize, c0: usize, m: &Matrix3<f64>) {
    for r in 0..3 {
        for c in 0..3 {
            j[r0 + r][c0 + c] = m[(r, c)];
        }
    }
}

/// The closest rotation to a 3×3 matrix in the Frobenius norm (`U·diag(1, 1, det(UVᵀ))·Vᵀ`).
pub(crate) fn project_to_so3(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut d = Matrix3::identity();
            if (u * v_t).determinant() < 0.0 {
                d[(2, 2)] = -1.0;
            }
            u * d * v_t
        }
        _ => Matrix3::identity(),
    }
}
