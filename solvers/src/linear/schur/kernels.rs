//! Small dense kernels on row-major slices, generic over their block sizes ([`Dim`]): the inner
//! loops of every Schur kernel. With [`Const`](super::sizes::Const) sizes the loops unroll and
//! the slice bounds are checked once; with [`Dyn`](super::sizes::Dyn) sizes they are plain loops.
//! The row count `m` of a residual block is always a run-time value.

use super::sizes::Dim;

/// `out (p×q) += α aᵀ b` for `a` (m×p), `b` (m×q).
///
/// Bundle adjustment's products (row blocks of 2 with e-block 3 and f-block 9, and the
/// `3 × 9` Schur updates) run [`add_at_b_fixed`], whose loops are all compile-time and which
/// keeps a row of `out` in registers over the `m` products; other sizes a plain loop.
#[inline(always)]
pub(crate) fn add_at_b<P: Dim, Q: Dim>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    out: &mut [f64],
    m: usize,
    p: P,
    q: Q,
) {
    let (p, q) = (p.value(), q.value());
    match (m, p, q) {
        (3, 9, 9) => return add_at_b_fixed::<3, 9, 9>(alpha, a, b, out),
        (2, 9, 9) => return add_at_b_fixed::<2, 9, 9>(alpha, a, b, out),
        (2, 3, 9) => return add_at_b_fixed::<2, 3, 9>(alpha, a, b, out),
        (2, 3, 3) => return add_at_b_fixed::<2, 3, 3>(alpha, a, b, out),
        _ => {}
    }
    let out = &mut out[..p * q];
    for k in 0..m {
        let ak = &a[k * p..k * p + p];
        let bk = &b[k * q..k * q + q];
        for i in 0..p {
            let x = alpha * ak[i];
            let row = &mut out[i * q..i * q + q];
            for j in 0..q {
                row[j] += x * bk[j];
            }
        }
    }
}

/// [`add_at_b`] for compile-time `m ≥ 1`, `p`, `q`: row `i` of `out` is accumulated as
/// `Σ_k a_ki b_k` in a `[f64; Q]` (registers; fused multiply-adds), then added once as
/// `out_i += α acc`. Fully unrolled: about 190 instructions for a `3 × 9 × 9` product (243
/// multiply-adds) against about 250 for the plain loop.
#[inline(always)]
fn add_at_b_fixed<const M: usize, const P: usize, const Q: usize>(
    alpha: f64,
    a: &[f64],
    b: &[f64],
    out: &mut [f64],
) {
    let a = &a[..M * P];
    let b = &b[..M * Q];
    let out = &mut out[..P * Q];
    for i in 0..P {
        let x = a[i];
        let mut acc = [0.0f64; Q];
        for j in 0..Q {
            acc[j] = x * b[j];
        }
        for k in 1..M {
            let x = a[k * P + i];
            for j in 0..Q {
                acc[j] = x.mul_add(b[k * Q + j], acc[j]);
            }
        }
        for j in 0..Q {
            out[i * Q + j] = alpha.mul_add(acc[j], out[i * Q + j]);
        }
    }
}

/// `out (p) += α aᵀ v` for `a` (m×p).
#[inline(always)]
pub(crate) fn add_at_v<P: Dim>(alpha: f64, a: &[f64], v: &[f64], out: &mut [f64], m: usize, p: P) {
    let p = p.value();
    let out = &mut out[..p];
    for k in 0..m {
        let ak = &a[k * p..k * p + p];
        let x = alpha * v[k];
        for i in 0..p {
            out[i] += ak[i] * x;
        }
    }
}

/// `out (m) += α a x` for `a` (m×p).
#[inline(always)]
pub(crate) fn add_a_v<P: Dim>(alpha: f64, a: &[f64], x: &[f64], out: &mut [f64], m: usize, p: P) {
    let p = p.value();
    let x = &x[..p];
    for k in 0..m {
        let ak = &a[k * p..k * p + p];
        let mut s = 0.0;
        for i in 0..p {
            s += ak[i] * x[i];
        }
        out[k] += alpha * s;
    }
}

/// `out (p×q) = a b` for `a` (p×r), `b` (r×q).
#[inline(always)]
pub(crate) fn set_a_b<P: Dim, R: Dim, Q: Dim>(
    a: &[f64],
    b: &[f64],
    out: &mut [f64],
    p: P,
    r: R,
    q: Q,
) {
    let (p, r, q) = (p.value(), r.value(), q.value());
    let a = &a[..p * r];
    let b = &b[..r * q];
    let out = &mut out[..p * q];
    out.fill(0.0);
    for i in 0..p {
        for k in 0..r {
            let x = a[i * r + k];
            let bk = &b[k * q..k * q + q];
            let row = &mut out[i * q..i * q + q];
            for j in 0..q {
                row[j] += x * bk[j];
            }
        }
    }
}

/// Inverts the symmetric positive definite `n × n` block `a` in place through its Cholesky
/// factor, `A = L Lᵀ`, `A⁻¹ = L⁻ᵀ L⁻¹` (LAPACK's potrf, trtri, lauum, all in place); `false` (and
/// `a` unspecified) if it is not positive definite. The one block inversion of the Schur solvers
/// (`H_ee⁻¹` and the preconditioner's blocks).
#[inline(always)]
pub(crate) fn invert_spd<N: Dim>(a: &mut [f64], n: N) -> bool {
    let n = n.value();
    let a = &mut a[..n * n];
    // L into the lower triangle.
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    // X = L⁻¹ over L, column by column: X_jj = 1 / L_jj, X_ij = −(Σ_{j≤k<i} L_ik X_kj) / L_ii.
    for j in 0..n {
        a[j * n + j] = 1.0 / a[j * n + j];
        for i in j + 1..n {
            let mut s = 0.0;
            for k in j..i {
                s += a[i * n + k] * a[k * n + j];
            }
            a[i * n + j] = -s / a[i * n + i];
        }
    }
    // A⁻¹_ij = Σ_{k ≥ max(i, j)} X_ki X_kj into the upper triangle (row i's diagonal last: the
    // later entries of the row still read X_ii), then mirrored.
    for i in 0..n {
        for j in i + 1..n {
            let mut s = 0.0;
            for k in j..n {
                s += a[k * n + i] * a[k * n + j];
            }
            a[i * n + j] = s;
        }
        let mut s = 0.0;
        for k in i..n {
            s += a[k * n + i] * a[k * n + i];
        }
        a[i * n + i] = s;
    }
    for i in 0..n {
        for j in 0..i {
            a[i * n + j] = a[j * n + i];
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::super::sizes::{Const, Dyn};
    use super::*;

    fn spd(n: usize) -> Vec<f64> {
        // a = bᵀ b + I for a fixed, non-symmetric b.
        let b: Vec<f64> = (0..n * n)
            .map(|k| ((k * 7 + 3) % 11) as f64 * 0.1 - 0.4)
            .collect();
        let mut a = vec![0.0; n * n];
        add_at_b(1.0, &b, &b, &mut a, n, Dyn(n), Dyn(n));
        for i in 0..n {
            a[i * n + i] += 1.0;
        }
        a
    }

    fn assert_inverse(original: &[f64], inverse: &[f64], n: usize) {
        let mut product = vec![0.0; n * n];
        set_a_b(original, inverse, &mut product, Dyn(n), Dyn(n), Dyn(n));
        for i in 0..n {
            for j in 0..n {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (product[i * n + j] - expected).abs() < 1e-12,
                    "{n}: ({i}, {j})"
                );
            }
        }
    }

    #[test]
    fn fixed_size_products_match_the_plain_sums() {
        for (m, p, q) in [
            (2, 9, 9),
            (3, 9, 9),
            (2, 3, 9),
            (2, 3, 3),
            (1, 6, 6),
            (2, 5, 7),
        ] {
            let a: Vec<f64> = (0..m * p).map(|k| (k as f64 * 0.7).cos()).collect();
            let b: Vec<f64> = (0..m * q).map(|k| (k as f64 * 0.3).sin()).collect();
            let expected = |i: usize, j: usize| {
                0.5 - 2.0 * (0..m).map(|k| a[k * p + i] * b[k * q + j]).sum::<f64>()
            };
            let mut out = vec![0.5; p * q];
            add_at_b(-2.0, &a, &b, &mut out, m, Dyn(p), Dyn(q));
            for i in 0..p {
                for j in 0..q {
                    assert!(
                        (out[i * q + j] - expected(i, j)).abs() < 1e-13,
                        "{m} {p} {q}"
                    );
                }
            }
        }
    }

    #[test]
    fn invert_spd_is_the_inverse_for_fixed_dynamic_and_heap_sizes() {
        let a = spd(3);
        let mut fixed = a.clone();
        assert!(invert_spd(&mut fixed, Const::<3>));
        assert_inverse(&a, &fixed, 3);
        for n in [1, 4, 9, 10, 12] {
            let a = spd(n);
            let mut inverse = a.clone();
            assert!(invert_spd(&mut inverse, Dyn(n)));
            assert_inverse(&a, &inverse, n);
        }
        let mut singular = vec![1.0, 1.0, 1.0, 1.0];
        assert!(!invert_spd(&mut singular, Const::<2>));
        let mut nan = vec![f64::NAN];
        assert!(!invert_spd(&mut nan, Dyn(1)));
    }

    #[test]
    fn products_agree_between_fixed_and_dynamic_sizes() {
        let (m, p, q) = (2, 3, 9);
        let a: Vec<f64> = (0..m * p).map(|k| k as f64 * 0.5 - 1.0).collect();
        let b: Vec<f64> = (0..m * q).map(|k| (k as f64 * 0.3).sin()).collect();
        let mut fixed = vec![1.0; p * q];
        let mut dynamic = fixed.clone();
        add_at_b(-1.0, &a, &b, &mut fixed, m, Const::<3>, Const::<9>);
        add_at_b(-1.0, &a, &b, &mut dynamic, m, Dyn(p), Dyn(q));
        assert_eq!(fixed, dynamic);
        for i in 0..p {
            for j in 0..q {
                let expected = 1.0 - (0..m).map(|k| a[k * p + i] * b[k * q + j]).sum::<f64>();
                assert!((fixed[i * q + j] - expected).abs() < 1e-14);
            }
        }
        let v = [0.5, -2.0];
        let mut atv = vec![0.0; p];
        add_at_v(2.0, &a, &v, &mut atv, m, Const::<3>);
        for i in 0..p {
            let expected = 2.0 * (a[i] * v[0] + a[p + i] * v[1]);
            assert!((atv[i] - expected).abs() < 1e-14);
        }
        let x: Vec<f64> = (0..q).map(|k| k as f64).collect();
        let mut bx = vec![0.0; m];
        add_a_v(-1.0, &b, &x, &mut bx, m, Const::<9>);
        for k in 0..m {
            let expected = -(0..q).map(|j| b[k * q + j] * x[j]).sum::<f64>();
            assert!((bx[k] - expected).abs() < 1e-12);
        }
    }
}
