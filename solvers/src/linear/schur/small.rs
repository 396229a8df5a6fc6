//! Small dense kernels on row-major slices (the inner loops of the Schur eliminator). Sizes are
//! runtime values; callers pass compile-time constants through `#[inline(always)]` wrappers so
//! that the common block sizes unroll.

/// `out (p×q) += aᵀ b` for `a` (m×p), `b` (m×q).
#[inline(always)]
pub(crate) fn add_at_b(a: &[f64], b: &[f64], out: &mut [f64], m: usize, p: usize, q: usize) {
    for k in 0..m {
        let ak = &a[k * p..k * p + p];
        let bk = &b[k * q..k * q + q];
        for i in 0..p {
            let aki = ak[i];
            let row = &mut out[i * q..i * q + q];
            for j in 0..q {
                row[j] += aki * bk[j];
            }
        }
    }
}

/// `out (p) += aᵀ v` for `a` (m×p).
#[inline(always)]
pub(crate) fn add_at_v(a: &[f64], v: &[f64], out: &mut [f64], m: usize, p: usize) {
    for k in 0..m {
        let ak = &a[k * p..k * p + p];
        let vk = v[k];
        for i in 0..p {
            out[i] += ak[i] * vk;
        }
    }
}

/// `out (m) += a x` for `a` (m×p).
#[inline(always)]
pub(crate) fn add_a_v(a: &[f64], x: &[f64], out: &mut [f64], m: usize, p: usize) {
    for k in 0..m {
        let ak = &a[k * p..k * p + p];
        let mut s = 0.0;
        for i in 0..p {
            s += ak[i] * x[i];
        }
        out[k] += s;
    }
}

/// `out (p×q) = a b` for `a` (p×m), `b` (m×q).
#[inline(always)]
pub(crate) fn a_b(a: &[f64], b: &[f64], out: &mut [f64], p: usize, m: usize, q: usize) {
    out[..p * q].fill(0.0);
    for i in 0..p {
        for k in 0..m {
            let aik = a[i * m + k];
            let bk = &b[k * q..k * q + q];
            let row = &mut out[i * q..i * q + q];
            for j in 0..q {
                row[j] += aik * bk[j];
            }
        }
    }
}

/// Inverts the symmetric positive definite `n × n` matrix `a` in place (Cholesky); `false` if it
/// is not positive definite. `work` needs `n²` entries.
pub(crate) fn invert_spd(a: &mut [f64], n: usize, work: &mut [f64]) -> bool {
    // work = L (lower), a = L⁻ᵀ L⁻¹.
    let l = &mut work[..n * n];
    l.fill(0.0);
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= l[j * n + k] * l[j * n + k];
        }
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = s / d;
        }
    }
    // Solve L Y = I column by column, then A⁻¹ = Yᵀ Y.
    for c in 0..n {
        // y = column c of L⁻¹, stored in a[.. , c] temporarily via a scratch row.
        let mut y = [0.0f64; 16];
        let mut heap;
        let y: &mut [f64] = if n <= 16 {
            &mut y[..n]
        } else {
            heap = vec![0.0; n];
            &mut heap
        };
        for i in 0..n {
            let mut s = if i == c { 1.0 } else { 0.0 };
            for k in 0..i {
                s -= l[i * n + k] * y[k];
            }
            y[i] = s / l[i * n + i];
        }
        for i in 0..n {
            a[i * n + c] = y[i];
        }
    }
    // a now holds L⁻¹ (column-major as written: a[i][c] = (L⁻¹)_{ic}); form (L⁻¹)ᵀ L⁻¹.
    let linv: Vec<f64> = a[..n * n].to_vec();
    for i in 0..n {
        for j in 0..=i {
            let mut s = 0.0;
            for k in i.max(j)..n {
                s += linv[k * n + i] * linv[k * n + j];
            }
            a[i * n + j] = s;
            a[j * n + i] = s;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invert_spd_matches_identity_product() {
        let n = 4;
        let b = [
            1.0, 0.2, -0.3, 0.5, 0.1, 2.0, 0.4, -0.2, 0.3, -0.1, 1.5, 0.6, 0.0, 0.7, 0.2, 1.2,
        ];
        // a = bᵀ b + I
        let mut a = vec![0.0; 16];
        add_at_b(&b, &b, &mut a, n, n, n);
        for i in 0..n {
            a[i * n + i] += 1.0;
        }
        let original = a.clone();
        let mut work = vec![0.0; 16];
        assert!(invert_spd(&mut a, n, &mut work));
        let mut prod = vec![0.0; 16];
        a_b(&original, &a, &mut prod, n, n, n);
        for i in 0..n {
            for j in 0..n {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((prod[i * n + j] - expected).abs() < 1e-12);
            }
        }
        let mut singular = vec![1.0, 1.0, 1.0, 1.0];
        assert!(!invert_spd(&mut singular, 2, &mut work));
    }
}
