//! The eigen-decompositions of a marginalisation: the pseudo-inverse of `H_mm` in the Schur
//! complement, and the square-root form of the result.
//!
//! ```text
//! H* = H_nn − H_nm H_mm⁺ H_mn,   b* = b_n − H_nm H_mm⁺ b_m       (H_mm⁺ = W Wᵀ, W = V_k Λ_k^{-½})
//! H* = V Λ Vᵀ  →  J = Λ^{½} Vᵀ,  r₀ = Λ^{-½} Vᵀ b*                 (tiny eigenvalues dropped)
//! ```

use faer::{Mat, Side};

use super::{MarginalizationError, MarginalizationOptions};

/// `(H*, b*)`: the removed (first `m`) columns of `h`, `b` eliminated by the Schur complement.
pub(super) fn schur_complement(
    h: &Mat<f64>,
    b: &[f64],
    m: usize,
    options: &MarginalizationOptions,
) -> Result<(Mat<f64>, Vec<f64>), MarginalizationError> {
    let n = b.len() - m;
    let mut h_star = Mat::<f64>::zeros(n, n);
    let mut b_star = b[m..].to_vec();
    for c in 0..n {
        for r in 0..n {
            h_star[(r, c)] = 0.5 * (h[(m + r, m + c)] + h[(m + c, m + r)]);
        }
    }
    if m > 0 && n > 0 {
        let h_mm = Mat::from_fn(m, m, |r, c| 0.5 * (h[(r, c)] + h[(c, r)]));
        // W = V_k Λ_k^{-½} so that H_mm⁺ = W Wᵀ.
        let (values, vectors) = eigen(&h_mm)?;
        let keep = kept_eigenvalues(&values, options);
        let w = Mat::from_fn(m, keep.len(), |r, c| {
            vectors[(r, keep[c])] / values[keep[c]].sqrt()
        });
        let h_nm = h.submatrix(m, 0, n, m);
        let a = h_nm * &w; // n × k
        h_star -= &a * a.transpose();
        let wt_bm: Vec<f64> = (0..keep.len())
            .map(|c| (0..m).map(|r| w[(r, c)] * b[r]).sum())
            .collect();
        for (r, bs) in b_star.iter_mut().enumerate() {
            *bs -= (0..keep.len()).map(|c| a[(r, c)] * wt_bm[c]).sum::<f64>();
        }
    }
    Ok((h_star, b_star))
}

/// `(J, r₀)` with `JᵀJ = H*` and `Jᵀr₀ = b*` on the kept eigenspace: `J` is `rank × n`,
/// row-major.
pub(super) fn square_root(
    h_star: &Mat<f64>,
    b_star: &[f64],
    options: &MarginalizationOptions,
) -> Result<(Vec<f64>, Vec<f64>), MarginalizationError> {
    let n = b_star.len();
    if n == 0 {
        return Ok((Vec::new(), Vec::new()));
    }
    let sym = Mat::from_fn(n, n, |r, c| 0.5 * (h_star[(r, c)] + h_star[(c, r)]));
    let (values, vectors) = eigen(&sym)?;
    let keep = kept_eigenvalues(&values, options);
    let rank = keep.len();
    let mut jacobian = vec![0.0; rank * n];
    let mut r0 = vec![0.0; rank];
    for (i, &e) in keep.iter().enumerate() {
        let s = values[e].sqrt();
        let v = vectors.col(e);
        for c in 0..n {
            jacobian[i * n + c] = s * v[c];
        }
        r0[i] = (0..n).map(|c| v[c] * b_star[c]).sum::<f64>() / s;
    }
    Ok((jacobian, r0))
}

/// Eigenvalues (ascending) and eigenvectors (columns) of a symmetric matrix.
pub(super) fn eigen(a: &Mat<f64>) -> Result<(Vec<f64>, Mat<f64>), MarginalizationError> {
    let evd = a
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| MarginalizationError::Decomposition(format!("{e:?}")))?;
    let values: Vec<f64> = evd.S().column_vector().iter().copied().collect();
    Ok((values, evd.U().to_owned()))
}

/// Indices of the eigenvalues above both thresholds.
pub(super) fn kept_eigenvalues(values: &[f64], options: &MarginalizationOptions) -> Vec<usize> {
    let max = values.iter().fold(0.0f64, |a, &v| a.max(v));
    let threshold = (options.relative_eigenvalue_tolerance * max).max(options.min_eigenvalue);
    values
        .iter()
        .enumerate()
        .filter(|(_, &v)| v > threshold && v > 0.0)
        .map(|(i, _)| i)
        .collect()
}
