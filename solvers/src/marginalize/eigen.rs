//! The dense algebra of a marginalisation: the Schur complement that eliminates the removed
//! columns, and the square-root form of the result.
//!
//! ```text
//! H* = H_nn − H_nm H_mm⁺ H_mn,   b* = b_n − H_nm H_mm⁺ b_m
//! H* = V Λ Vᵀ  →  J = Λ^{½} Vᵀ,  r₀ = Λ^{-½} Vᵀ b*                 (tiny eigenvalues dropped)
//! ```
//!
//! **Block elimination of `H_mm`.** The removed blocks are split into `E`, blocks that share no
//! entry of `H_mm` with each other (the landmarks anchored in a marginalised frame: no residual
//! touches two of them), and the rest `F`. `H_EE` is then block diagonal and `E` is eliminated
//! block by block, each with the pseudo-inverse of its own diagonal block `H_ee⁺ = W Wᵀ`
//! (`W = V_k Λ_k^{-½}` of its eigen-decomposition, a scalar for a 1-D block), touching only the
//! rows where its column is non-zero; `F` is then eliminated from the reduced system with one
//! eigen pseudo-inverse:
//!
//! ```text
//! H ← H − H_·e H_ee⁺ H_e·   (e ∈ E),     then   H* = H_nn − H_nF S_FF⁺ H_Fn   (S: reduced)
//! ```
//!
//! For a non-singular `H_mm` this is exactly `H_mm⁻¹` (block Gaussian elimination), at a fraction
//! of the cost of one eigen-decomposition of all of `H_mm` (VINS-Mono's): the oldest frame of a
//! window with 60 anchored landmarks has `m = 75`, and `E` leaves a 6 × 6 `F`. Eigenvalues are
//! dropped below `max(relative_eigenvalue_tolerance · d_max, min_eigenvalue)` with `d_max` the
//! largest diagonal entry of `H_mm` (a lower bound of its largest eigenvalue, within a factor
//! `m`), in the blocks of `E` and in `S_FF` alike.
//!
//! Everything here is small and dense and runs sequentially (`Par::Seq`): faer's global
//! parallelism would spin-wait on the other cores for matrices of this size.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::{MarginalizationError, MarginalizationOptions};

/// Sequential dense algebra (see the module docs).
const PAR: Par = Par::Seq;

/// `(H*, b*)`: the removed columns of `h`, `b` eliminated by the Schur complement (`H*` up to
/// round-off symmetric).
///
/// `removed_blocks` are the `(column offset, tangent size)` of the removed blocks, which occupy
/// the first columns of `h` contiguously; `h` is dense and symmetric (both triangles).
pub(super) fn schur_complement(
    h: &Mat<f64>,
    b: &[f64],
    removed_blocks: &[(usize, usize)],
    options: &MarginalizationOptions,
) -> Result<(Mat<f64>, Vec<f64>), MarginalizationError> {
    let dim = b.len();
    let m: usize = removed_blocks.iter().map(|&(_, s)| s).sum();
    let n = dim - m;
    if m == 0 || n == 0 {
        let h_star = Mat::from_fn(n, n, |r, c| 0.5 * (h[(m + r, m + c)] + h[(m + c, m + r)]));
        return Ok((h_star, b[m..].to_vec()));
    }
    let d_max = (0..m).map(|k| h[(k, k)]).fold(0.0f64, f64::max);
    let threshold = (options.relative_eigenvalue_tolerance * d_max).max(options.min_eigenvalue);

    // E: removed blocks sharing no entry of H_mm with each other (greedy, last block first).
    let mut in_e = vec![false; m];
    let mut e_blocks = Vec::new();
    for &(offset, size) in removed_blocks.iter().rev() {
        let coupled = (offset..offset + size).any(|r| (0..m).any(|c| in_e[c] && h[(r, c)] != 0.0));
        if !coupled {
            in_e[offset..offset + size].fill(true);
            e_blocks.push((offset, size));
        }
    }
    // The reduced system over F (first) and the kept columns.
    let kept: Vec<usize> = (0..m).filter(|&c| !in_e[c]).chain(m..dim).collect();
    let mf = kept.len() - n;
    let mut hr = Mat::<f64>::zeros(kept.len(), kept.len());
    for (c, &kc) in kept.iter().enumerate() {
        let src = h.col_as_slice(kc);
        for (dst, &kr) in hr.col_as_slice_mut(c).iter_mut().zip(&kept) {
            *dst = src[kr];
        }
    }
    let mut br: Vec<f64> = kept.iter().map(|&k| b[k]).collect();
    let mut nz = Vec::new();
    for &(offset, size) in &e_blocks {
        let w = pseudo_inverse_sqrt(h.submatrix(offset, offset, size, size), threshold)?;
        let k = w.ncols();
        if k == 0 {
            continue;
        }
        // Rows of the reduced system where this block's columns are non-zero.
        let columns: Vec<&[f64]> = (offset..offset + size).map(|c| h.col_as_slice(c)).collect();
        nz.clear();
        nz.extend((0..kept.len()).filter(|&r| columns.iter().any(|col| col[kept[r]] != 0.0)));
        // A = H_{nz, e} W (|nz| × k), Wᵀ b_e, then H_{nz, nz} −= A Aᵀ, b_nz −= A Wᵀ b_e.
        let a = Mat::from_fn(nz.len(), k, |r, c| {
            columns
                .iter()
                .enumerate()
                .map(|(j, col)| col[kept[nz[r]]] * w[(j, c)])
                .sum::<f64>()
        });
        let (g, ab) = elimination_update(a.as_ref(), w.as_ref(), &b[offset..offset + size]);
        for (j, &cj) in nz.iter().enumerate() {
            let column = hr.col_as_slice_mut(cj);
            for (&ri, &v) in nz.iter().zip(g.col_as_slice(j)) {
                column[ri] -= v;
            }
            br[cj] -= ab[j];
        }
    }
    // F from the reduced system.
    let mut h_star = Mat::from_fn(n, n, |r, c| {
        0.5 * (hr[(mf + r, mf + c)] + hr[(mf + c, mf + r)])
    });
    let mut b_star = br[mf..].to_vec();
    if mf > 0 {
        let s_ff = Mat::from_fn(mf, mf, |r, c| 0.5 * (hr[(r, c)] + hr[(c, r)]));
        let w = pseudo_inverse_sqrt(s_ff.as_ref(), threshold)?;
        if w.ncols() > 0 {
            let mut a = Mat::<f64>::zeros(n, w.ncols());
            matmul(
                a.as_mut(),
                Accum::Replace,
                hr.submatrix(mf, 0, n, mf),
                w.as_ref(),
                1.0,
                PAR,
            );
            let (g, ab) = elimination_update(a.as_ref(), w.as_ref(), &br[..mf]);
            for c in 0..n {
                for (hs, v) in h_star.col_as_slice_mut(c).iter_mut().zip(g.col_as_slice(c)) {
                    *hs -= v;
                }
            }
            for (bs, v) in b_star.iter_mut().zip(&ab) {
                *bs -= v;
            }
        }
    }
    Ok((h_star, b_star))
}

/// What eliminating a block `e` with `H_ee⁺ = W Wᵀ` subtracts from the rows it couples to,
/// given `A = H_{·e} W`: `(A Aᵀ, A Wᵀ b_e)`, the one home of both eliminations above.
fn elimination_update(a: MatRef<'_, f64>, w: MatRef<'_, f64>, b_e: &[f64]) -> (Mat<f64>, Vec<f64>) {
    let k = w.ncols();
    let wt_be: Vec<f64> = (0..k)
        .map(|c| (0..w.nrows()).map(|j| w[(j, c)] * b_e[j]).sum())
        .collect();
    let mut g = Mat::<f64>::zeros(a.nrows(), a.nrows());
    matmul(g.as_mut(), Accum::Replace, a, a.transpose(), 1.0, PAR);
    let ab = (0..a.nrows())
        .map(|r| (0..k).map(|c| a[(r, c)] * wt_be[c]).sum())
        .collect();
    (g, ab)
}

/// `W = V_k Λ_k^{-½}` of the symmetric `a` (lower triangle read) over its eigenvalues above
/// `threshold`, so that `a⁺ = W Wᵀ`; `size × k`.
fn pseudo_inverse_sqrt(
    a: MatRef<'_, f64>,
    threshold: f64,
) -> Result<Mat<f64>, MarginalizationError> {
    let size = a.nrows();
    if size == 1 {
        let v = a[(0, 0)];
        return Ok(if v > threshold && v > 0.0 {
            Mat::from_fn(1, 1, |_, _| 1.0 / v.sqrt())
        } else {
            Mat::zeros(1, 0)
        });
    }
    let (values, vectors) = eigen(a)?;
    let keep = kept_eigenvalues(&values, threshold);
    Ok(Mat::from_fn(size, keep.len(), |r, c| {
        vectors[(r, keep[c])] / values[keep[c]].sqrt()
    }))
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
    let (values, vectors) = eigen(sym.as_ref())?;
    let max = values.iter().fold(0.0f64, |a, &v| a.max(v));
    let threshold = (options.relative_eigenvalue_tolerance * max).max(options.min_eigenvalue);
    let keep = kept_eigenvalues(&values, threshold);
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

/// Eigenvalues (ascending) and eigenvectors (columns) of a symmetric matrix (lower triangle
/// read), sequentially.
pub(super) fn eigen(a: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>), MarginalizationError> {
    let n = a.nrows();
    let mut s = Diag::<f64>::zeros(n);
    let mut u = Mat::<f64>::zeros(n, n);
    let mut buffer = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        PAR,
        Default::default(),
    ));
    self_adjoint_evd(
        a,
        s.as_mut(),
        Some(u.as_mut()),
        PAR,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|e| MarginalizationError::Decomposition(format!("{e:?}")))?;
    Ok((s.column_vector().iter().copied().collect(), u))
}

/// Indices of the eigenvalues above `threshold` (and positive).
pub(super) fn kept_eigenvalues(values: &[f64], threshold: f64) -> Vec<usize> {
    values
        .iter()
        .enumerate()
        .filter(|(_, &v)| v > threshold && v > 0.0)
        .map(|(i, _)| i)
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// A symmetric positive semi-definite `H = AᵀA` over `[pose (6), speed-bias (9), landmarks
    /// (1 each), kept (n)]` with a window's sparsity: a landmark couples with the pose and a few
    /// kept columns only; the speed-bias with the pose and the kept columns. `dead` landmarks get
    /// no rows at all (zero information).
    fn window_like(
        landmarks: usize,
        n: usize,
        dead: &[usize],
    ) -> (Mat<f64>, Vec<f64>, Vec<(usize, usize)>) {
        let m = 15 + landmarks;
        let dim = m + n;
        let mut state = 7u64;
        let mut rand = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut rows: Vec<Vec<f64>> = Vec::new();
        // IMU-like rows over pose, speed-bias and the first 15 kept columns.
        for _ in 0..15 {
            let mut row = vec![0.0; dim];
            for c in (0..15).chain(m..m + 15.min(n)) {
                row[c] = rand();
            }
            rows.push(row);
        }
        // Projection-like rows: landmark l with the pose and 6 kept columns.
        for l in 0..landmarks {
            if dead.contains(&l) {
                continue;
            }
            for k in 0..4 {
                let mut row = vec![0.0; dim];
                for c in 0..6 {
                    row[c] = rand();
                }
                row[15 + l] = 2.0 + rand();
                let start = m + (6 * (l + k)) % n.saturating_sub(6).max(1);
                for c in start..(start + 6).min(dim) {
                    row[c] = rand();
                }
                rows.push(row);
            }
        }
        // A prior-like block over the kept columns.
        for _ in 0..n {
            let mut row = vec![0.0; dim];
            for c in m..dim {
                row[c] = rand();
            }
            rows.push(row);
        }
        let h = Mat::from_fn(dim, dim, |r, c| rows.iter().map(|x| x[r] * x[c]).sum());
        let b: Vec<f64> = (0..dim).map(|_| rand()).collect();
        let mut blocks = vec![(0, 6), (6, 9)];
        blocks.extend((0..landmarks).map(|l| (15 + l, 1)));
        (h, b, blocks)
    }

    /// The reference: one eigen pseudo-inverse of all of `H_mm` (VINS-Mono's).
    fn reference(h: &Mat<f64>, b: &[f64], m: usize) -> (Mat<f64>, Vec<f64>) {
        let n = b.len() - m;
        let h_mm = Mat::from_fn(m, m, |r, c| h[(r, c)]);
        let (values, vectors) = eigen(h_mm.as_ref()).unwrap();
        let max = values.iter().fold(0.0f64, |a, &v| a.max(v));
        let keep = kept_eigenvalues(&values, 1e-10 * max);
        let pinv = Mat::from_fn(m, m, |r, c| {
            keep.iter()
                .map(|&k| vectors[(r, k)] * vectors[(c, k)] / values[k])
                .sum::<f64>()
        });
        let h_nm = h.submatrix(m, 0, n, m);
        let h_star = h.submatrix(m, m, n, n) - h_nm * &pinv * h_nm.transpose();
        let bm = Mat::from_fn(m, 1, |r, _| b[r]);
        let corr = h_nm * &pinv * &bm;
        let b_star = (0..n).map(|r| b[m + r] - corr[(r, 0)]).collect();
        (h_star, b_star)
    }

    fn check(landmarks: usize, n: usize, dead: &[usize]) {
        let (h, b, blocks) = window_like(landmarks, n, dead);
        let m = 15 + landmarks;
        let (h_star, b_star) =
            schur_complement(&h, &b, &blocks, &MarginalizationOptions::default()).unwrap();
        let (h_ref, b_ref) = reference(&h, &b, m);
        let scale = h_ref.norm_max();
        assert!(
            (&h_star - &h_ref).norm_max() < 1e-10 * scale,
            "H*: {} vs scale {scale}",
            (&h_star - &h_ref).norm_max()
        );
        let db = b_star
            .iter()
            .zip(&b_ref)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            db < 1e-10 * (1.0 + b_ref.iter().fold(0.0f64, |a, v| a.max(v.abs()))),
            "b*: {db}"
        );
    }

    #[test]
    fn block_elimination_equals_the_pseudo_inverse_of_all_of_h_mm() {
        check(40, 60, &[]);
        check(0, 30, &[]);
        check(3, 12, &[]);
    }

    #[test]
    fn a_landmark_without_information_is_dropped_as_by_the_pseudo_inverse() {
        check(20, 40, &[0, 7, 19]);
    }
}
