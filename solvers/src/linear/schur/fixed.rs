//! The Schur elimination of one chunk with compile-time block sizes (`E` for the eliminated
//! block, `F` for every f-block): the role of Ceres' template-specialised `SchurEliminator`.
//! All per-chunk temporaries are fixed-size arrays, so the inner products unroll.

use factorgraph::program::BlockSparseMatrix;

use super::eliminator::SchurTarget;
use super::structure::SchurStructure;

/// Expands to `$kernel!(E, F)` for the block sizes with a fixed-size kernel (the one list of
/// supported sizes), or to `$fallback` for any other, or non-uniform, sizes.
macro_rules! dispatch_fixed_sizes {
    ($sizes:expr, $kernel:ident, $fallback:expr) => {
        match $sizes {
            (Some(3), Some(9)) => $kernel!(3, 9),
            (Some(3), Some(6)) => $kernel!(3, 6),
            (Some(3), Some(7)) => $kernel!(3, 7),
            (Some(1), Some(6)) => $kernel!(1, 6),
            (Some(3), Some(3)) => $kernel!(3, 3),
            (Some(2), Some(3)) => $kernel!(2, 3),
            _ => $fallback,
        }
    };
}
pub(crate) use dispatch_fixed_sizes;

/// `H⁻¹` of a symmetric positive definite `E × E` matrix (Cholesky); `None` if not PD.
#[inline(always)]
pub(crate) fn invert_spd_fixed<const E: usize>(h: &[[f64; E]; E]) -> Option<[[f64; E]; E]> {
    let mut l = [[0.0; E]; E];
    for j in 0..E {
        let mut dsum = h[j][j];
        for k in 0..j {
            dsum -= l[j][k] * l[j][k];
        }
        if !(dsum > 0.0) || !dsum.is_finite() {
            return None;
        }
        let djj = dsum.sqrt();
        l[j][j] = djj;
        for i in j + 1..E {
            let mut sum = h[i][j];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            l[i][j] = sum / djj;
        }
    }
    // L⁻¹ (lower triangular).
    let mut li = [[0.0; E]; E];
    for c in 0..E {
        for i in c..E {
            let mut sum = if i == c { 1.0 } else { 0.0 };
            for k in c..i {
                sum -= l[i][k] * li[k][c];
            }
            li[i][c] = sum / l[i][i];
        }
    }
    let mut out = [[0.0; E]; E];
    for i in 0..E {
        for j in 0..=i {
            let mut sum = 0.0;
            for k in i..E {
                sum += li[k][i] * li[k][j];
            }
            out[i][j] = sum;
            out[j][i] = sum;
        }
    }
    Some(out)
}

/// Per-group scratch of the fixed kernel.
pub(crate) struct FixedScratch<const E: usize, const F: usize> {
    m: Vec<[[f64; F]; E]>,
    w: Vec<[[f64; F]; E]>,
}

impl<const E: usize, const F: usize> FixedScratch<E, F> {
    pub fn new() -> Self {
        Self {
            m: Vec::new(),
            w: Vec::new(),
        }
    }
}

#[inline(always)]
fn row<const N: usize>(values: &[f64], r: usize) -> &[f64; N] {
    let s = &values[r * N..r * N + N];
    // The slice has exactly N elements by construction.
    match s.try_into() {
        Ok(a) => a,
        Err(_) => unreachable!(),
    }
}

/// Eliminates chunk `k` (see the generic version in `eliminator.rs` for the formulas).
/// Requires every e-block to have size `E` and every f-block size `F`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn eliminate_chunk_fixed<const E: usize, const F: usize>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    b: &[f64],
    d: &[f64],
    k: usize,
    target: &SchurTarget<'_>,
    s: &mut [f64],
    rhs: &mut [f64],
    ee_inv: &mut [f64],
    ge: &mut [f64],
    scratch: &mut FixedScratch<E, F>,
) -> bool {
    let chunk = &st.chunks[k];
    let cols = &jacobian.structure.cols;
    let values = &jacobian.values;
    let ne = st.num_e_blocks;
    let fs = &st.chunk_f[chunk.f.clone()];
    let nf = fs.len();
    let epos = cols[chunk.e_block].position;
    scratch.m.clear();
    scratch.m.resize(nf, [[0.0; F]; E]);
    scratch.w.clear();
    scratch.w.resize(nf, [[0.0; F]; E]);
    let mut h = [[0.0; E]; E];
    for i in 0..E {
        h[i][i] = d[epos + i] * d[epos + i];
    }
    let mut g = [0.0; E];
    for row_index in chunk.rows.clone() {
        let rb = &jacobian.structure.rows[row_index];
        let m = rb.block.size;
        let br = &b[rb.block.position..rb.block.position + m];
        let Some(e_cell) = rb.cells.iter().find(|c| c.col < ne) else {
            continue;
        };
        let ev = &values[e_cell.offset..e_cell.offset + m * E];
        for r in 0..m {
            let er: &[f64; E] = row(ev, r);
            for i in 0..E {
                g[i] += er[i] * br[r];
                for j in 0..E {
                    h[i][j] += er[i] * er[j];
                }
            }
        }
        for (ka, ca) in rb.cells.iter().enumerate() {
            if ca.col < ne {
                continue;
            }
            let fa = ca.col - ne;
            let local = fs.iter().position(|&f| f == fa).unwrap_or(0);
            let fv = &values[ca.offset..ca.offset + m * F];
            let pa = st.pattern.positions[fa];
            let ma = &mut scratch.m[local];
            for r in 0..m {
                let er: &[f64; E] = row(ev, r);
                let fr: &[f64; F] = row(fv, r);
                for i in 0..E {
                    for j in 0..F {
                        ma[i][j] += er[i] * fr[j];
                    }
                }
                let out = &mut rhs[pa..pa + F];
                for j in 0..F {
                    out[j] += fr[j] * br[r];
                }
            }
            for cb in &rb.cells[..=ka] {
                if cb.col < ne {
                    continue;
                }
                let fb = cb.col - ne;
                let (ci, cj) = if fa >= fb { (ca, cb) } else { (cb, ca) };
                let Some(off) = target.offset(fa.max(fb), fa.min(fb)) else {
                    continue;
                };
                let vi = &values[ci.offset..ci.offset + m * F];
                let vj = &values[cj.offset..cj.offset + m * F];
                let blk = &mut s[off..off + F * F];
                for r in 0..m {
                    let ri: &[f64; F] = row(vi, r);
                    let rj: &[f64; F] = row(vj, r);
                    for i in 0..F {
                        let x = ri[i];
                        let out = &mut blk[i * F..i * F + F];
                        for j in 0..F {
                            out[j] += x * rj[j];
                        }
                    }
                }
            }
        }
    }
    let Some(hinv) = invert_spd_fixed(&h) else {
        return false;
    };
    for i in 0..E {
        ee_inv[i * E..i * E + E].copy_from_slice(&hinv[i]);
    }
    ge.copy_from_slice(&g);
    // W_a = H⁻¹ M_a; rhs_a −= W_aᵀ g.
    for a in 0..nf {
        let ma = &scratch.m[a];
        let wa = &mut scratch.w[a];
        for i in 0..E {
            for l in 0..E {
                let x = hinv[i][l];
                for j in 0..F {
                    wa[i][j] += x * ma[l][j];
                }
            }
        }
        let pa = st.pattern.positions[fs[a]];
        let out = &mut rhs[pa..pa + F];
        for i in 0..E {
            for j in 0..F {
                out[j] -= wa[i][j] * g[i];
            }
        }
    }
    // S_ab −= M_aᵀ W_b for b ≤ a (fs is sorted, so fs[a] ≥ fs[b]).
    for a in 0..nf {
        let first = if target_is_diagonal(target) { a } else { 0 };
        for bb in first..=a {
            let Some(off) = target.offset(fs[a], fs[bb]) else {
                continue;
            };
            let ma = &scratch.m[a];
            let wb = &scratch.w[bb];
            let blk = &mut s[off..off + F * F];
            for i in 0..F {
                let out = &mut blk[i * F..i * F + F];
                for l in 0..E {
                    let x = ma[l][i];
                    for j in 0..F {
                        out[j] -= x * wb[l][j];
                    }
                }
            }
        }
    }
    true
}

#[inline(always)]
fn target_is_diagonal(target: &SchurTarget<'_>) -> bool {
    matches!(target, SchurTarget::Diagonal(_))
}

/// `x_e = H_ee⁻¹ (g_e − Σ EᵀF x_f)` for chunk `k` with compile-time sizes.
#[inline]
pub(crate) fn back_substitute_chunk_fixed<const E: usize, const F: usize>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    k: usize,
    hinv: &[f64],
    ge: &[f64],
    xf: &[f64],
    out: &mut [f64],
) {
    let chunk = &st.chunks[k];
    let values = &jacobian.values;
    let ne = st.num_e_blocks;
    let mut t = [0.0; E];
    t.copy_from_slice(&ge[..E]);
    for row_index in chunk.rows.clone() {
        let rb = &jacobian.structure.rows[row_index];
        let m = rb.block.size;
        let mut e_off = usize::MAX;
        for c in &rb.cells {
            if c.col < ne {
                e_off = c.offset;
            }
        }
        if e_off == usize::MAX {
            continue;
        }
        let ev = &values[e_off..e_off + m * E];
        for c in &rb.cells {
            if c.col < ne {
                continue;
            }
            let pos = st.pattern.positions[c.col - ne];
            let x: &[f64; F] = row(&xf[pos..pos + F], 0);
            let fv = &values[c.offset..c.offset + m * F];
            for r in 0..m {
                let fr: &[f64; F] = row(fv, r);
                let mut fx = 0.0;
                for j in 0..F {
                    fx += fr[j] * x[j];
                }
                let er: &[f64; E] = row(ev, r);
                for i in 0..E {
                    t[i] -= er[i] * fx;
                }
            }
        }
    }
    for i in 0..E {
        let mut s = 0.0;
        for j in 0..E {
            s += hinv[i * E + j] * t[j];
        }
        out[i] = s;
    }
}

/// Adds chunk `k`'s part of `S p` to `y` (f part), with compile-time sizes:
/// `y_f += F_fᵀ (F p − E H_ee⁻¹ Eᵀ F p)` over the chunk's rows. `fp` is scratch.
#[inline]
pub(crate) fn schur_product_chunk_fixed<const E: usize, const F: usize>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    k: usize,
    hinv: &[f64],
    p: &[f64],
    y: &mut [f64],
    fp: &mut Vec<f64>,
) {
    let chunk = &st.chunks[k];
    let values = &jacobian.values;
    let ne = st.num_e_blocks;
    let rows = &jacobian.structure.rows[chunk.rows.clone()];
    fp.clear();
    let mut z = [0.0; E];
    for rb in rows {
        let m = rb.block.size;
        let start = fp.len();
        fp.resize(start + m, 0.0);
        let mut e_off = usize::MAX;
        for c in &rb.cells {
            if c.col < ne {
                e_off = c.offset;
                continue;
            }
            let pos = st.pattern.positions[c.col - ne];
            let x: &[f64; F] = row(&p[pos..pos + F], 0);
            let fv = &values[c.offset..c.offset + m * F];
            for r in 0..m {
                let fr: &[f64; F] = row(fv, r);
                let mut s = 0.0;
                for j in 0..F {
                    s += fr[j] * x[j];
                }
                fp[start + r] += s;
            }
        }
        if e_off == usize::MAX {
            continue;
        }
        let ev = &values[e_off..e_off + m * E];
        for r in 0..m {
            let er: &[f64; E] = row(ev, r);
            for i in 0..E {
                z[i] += er[i] * fp[start + r];
            }
        }
    }
    let mut w = [0.0; E];
    for i in 0..E {
        for j in 0..E {
            w[i] += hinv[i * E + j] * z[j];
        }
    }
    let mut offset = 0;
    for rb in rows {
        let m = rb.block.size;
        let mut t = [0.0f64; 8];
        let mut e_off = usize::MAX;
        for c in &rb.cells {
            if c.col < ne {
                e_off = c.offset;
            }
        }
        let n = m.min(8);
        t[..n].copy_from_slice(&fp[offset..offset + n]);
        if e_off != usize::MAX {
            let ev = &values[e_off..e_off + m * E];
            for r in 0..m.min(8) {
                let er: &[f64; E] = row(ev, r);
                for i in 0..E {
                    t[r] -= er[i] * w[i];
                }
            }
        }
        for c in &rb.cells {
            if c.col < ne {
                continue;
            }
            let pos = st.pattern.positions[c.col - ne];
            let out = &mut y[pos..pos + F];
            let fv = &values[c.offset..c.offset + m * F];
            for r in 0..m.min(8) {
                let fr: &[f64; F] = row(fv, r);
                for j in 0..F {
                    out[j] += fr[j] * t[r];
                }
            }
        }
        offset += m;
    }
}

/// [`schur_product_chunk_fixed`] for chunks whose rows each have one e-cell and one f-cell of
/// at most 4 scalar rows (the bundle-adjustment layout), using the precomputed row offsets.
#[inline]
pub(crate) fn schur_product_chunk_simple<const E: usize, const F: usize>(
    st: &SchurStructure,
    values: &[f64],
    k: usize,
    hinv: &[f64],
    p: &[f64],
    y: &mut [f64],
    fp: &mut Vec<[f64; 4]>,
) {
    let Some(simple) = &st.simple_rows else {
        return;
    };
    let rows = &simple[st.chunks[k].rows.clone()];
    fp.clear();
    let mut z = [0.0; E];
    for sr in rows {
        let x: &[f64; F] = row(&p[sr.f_position..sr.f_position + F], 0);
        let fv = &values[sr.f_offset..sr.f_offset + sr.m * F];
        let ev = &values[sr.e_offset..sr.e_offset + sr.m * E];
        let mut t = [0.0; 4];
        for r in 0..sr.m {
            let fr: &[f64; F] = row(fv, r);
            let mut s = 0.0;
            for j in 0..F {
                s += fr[j] * x[j];
            }
            t[r] = s;
            let er: &[f64; E] = row(ev, r);
            for i in 0..E {
                z[i] += er[i] * s;
            }
        }
        fp.push(t);
    }
    let mut w = [0.0; E];
    for i in 0..E {
        for j in 0..E {
            w[i] += hinv[i * E + j] * z[j];
        }
    }
    for (sr, t) in rows.iter().zip(fp.iter()) {
        let ev = &values[sr.e_offset..sr.e_offset + sr.m * E];
        let fv = &values[sr.f_offset..sr.f_offset + sr.m * F];
        let out = &mut y[sr.f_position..sr.f_position + F];
        for r in 0..sr.m {
            let er: &[f64; E] = row(ev, r);
            let mut tr = t[r];
            for i in 0..E {
                tr -= er[i] * w[i];
            }
            let fr: &[f64; F] = row(fv, r);
            for j in 0..F {
                out[j] += fr[j] * tr;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_inverse_is_the_inverse() {
        let h = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let inv = invert_spd_fixed(&h).unwrap_or([[0.0; 3]; 3]);
        for i in 0..3 {
            for j in 0..3 {
                let p: f64 = (0..3).map(|k| h[i][k] * inv[k][j]).sum();
                assert!((p - if i == j { 1.0 } else { 0.0 }).abs() < 1e-14);
            }
        }
        assert!(invert_spd_fixed(&[[1.0, 2.0], [2.0, 1.0]]).is_none());
    }
}
