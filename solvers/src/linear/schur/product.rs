//! The implicit Schur product for the iterative solver,
//!
//! ```text
//! S p = (H_ff + D_f²) p − H_fe H_ee⁻¹ H_ef p = D_f² p + Σ_chunks F̂ᵀ (F̂ p − E H_ee⁻¹ Eᵀ F̂ p)
//!       + Σ_{rows without e} Fᵀ F p,
//! ```
//!
//! written once, generic over the e-block size and the f-size policy ([`super::sizes`]), without
//! forming S. Chunks are processed in the eliminator's fixed groups, each into its own partial
//! sum, reduced in group order (deterministic for a thread count).

use std::ops::Range;

use factorgraph::program::{BlockSparseMatrix, RowBlock};
use rayon::prelude::*;

use super::eliminator::SchurEliminator;
use super::kernels::{add_a_v, add_at_v};
use super::sizes::{dispatch_kernel, f_size, with_f_dim, Dim, FSizes};
use super::structure::SchurStructure;

/// `out = S p` without forming S, in parallel `groups` with a deterministic reduction;
/// `partials` is per-group scratch (kept between calls).
pub(crate) fn schur_product(
    eliminator: &SchurEliminator,
    groups: &[Range<usize>],
    jacobian: &BlockSparseMatrix,
    d: &[f64],
    p: &[f64],
    out: &mut [f64],
    partials: &mut Vec<Vec<f64>>,
) {
    let st = &*eliminator.structure;
    let nf = out.len();
    let last = groups.len() - 1;
    partials.resize_with(groups.len(), Vec::new);
    partials
        .par_iter_mut()
        .zip(groups.par_iter())
        .enumerate()
        .for_each(|(g, (y, range))| {
            y.clear();
            y.resize(nf, 0.0);
            let mut fp: Vec<f64> = Vec::new();
            macro_rules! run {
                ($e:ty, $fp:ty) => {{
                    for k in range.clone() {
                        product_chunk::<$e, $fp>(st, jacobian, eliminator, k, p, y, &mut fp);
                    }
                    if g == last {
                        for row in &jacobian.structure.rows[st.extra_rows.clone()] {
                            product_extra_row::<$fp>(st, jacobian, row, p, y, &mut fp);
                        }
                    }
                }};
            }
            dispatch_kernel!(eliminator.kernels, st.uniform_e, st.uniform_f, run)
        });
    out.fill(0.0);
    for y in partials.iter() {
        out.iter_mut().zip(y).for_each(|(o, v)| *o += v);
    }
    for (i, o) in out.iter_mut().enumerate() {
        let di = d[st.e_end + i];
        *o += di * di * p[i];
    }
}

/// Adds chunk `k`'s part of `S p` to `y`: `y_f += F_fᵀ (F p − E H_ee⁻¹ Eᵀ F p)` over the
/// chunk's rows. `fp` is scratch (F p of every row of the chunk).
#[inline(always)]
fn product_chunk<E: Dim, FP: FSizes>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    eliminator: &SchurEliminator,
    k: usize,
    p: &[f64],
    y: &mut [f64],
    fp: &mut Vec<f64>,
) {
    let chunk = &st.chunks[k];
    let values = &jacobian.values;
    let e = E::of(jacobian.structure.cols[chunk.e_block].size);
    let n = e.value();
    let hinv = &eliminator.ee_inv[st.e_offsets[k]..st.e_offsets[k + 1]];
    let rows = &st.chunk_rows[chunk.rows.clone()];
    let fs = &st.chunk_f[chunk.f.clone()];
    let (mut z_stack, mut w_stack) = ([0.0; 16], [0.0; 16]);
    let (mut z_heap, mut w_heap) = (Vec::new(), Vec::new());
    let (z, w): (&mut [f64], &mut [f64]) = if n <= 16 {
        (&mut z_stack[..n], &mut w_stack[..n])
    } else {
        z_heap.resize(n, 0.0);
        w_heap.resize(n, 0.0);
        (&mut z_heap, &mut w_heap)
    };
    // Pass 1: F p per row (kept), z = Σ Eᵀ (F p).
    fp.clear();
    for row in rows {
        let m = row.size as usize;
        let start = fp.len();
        fp.resize(start + m, 0.0);
        let fp_row = &mut fp[start..start + m];
        for c in &st.chunk_cells[row.cells.0 as usize..row.cells.1 as usize] {
            let size = f_size::<FP>(&st.pattern.sizes, fs[c.local as usize]);
            let pos = c.position as usize;
            let fv = &values[c.offset as usize..c.offset as usize + m * size];
            with_f_dim!(FP, size, |a| add_a_v(
                1.0,
                fv,
                &p[pos..pos + size],
                fp_row,
                m,
                a
            ));
        }
        add_at_v(
            1.0,
            &values[row.e_offset as usize..row.e_offset as usize + m * n],
            fp_row,
            z,
            m,
            e,
        );
    }
    w.fill(0.0);
    add_a_v(1.0, hinv, z, w, n, e);
    // Pass 2: t = F p − E w; y_f += F_fᵀ t.
    let mut start = 0;
    for row in rows {
        let m = row.size as usize;
        let t = &mut fp[start..start + m];
        start += m;
        add_a_v(
            -1.0,
            &values[row.e_offset as usize..row.e_offset as usize + m * n],
            w,
            t,
            m,
            e,
        );
        let t = &*t;
        for c in &st.chunk_cells[row.cells.0 as usize..row.cells.1 as usize] {
            let size = f_size::<FP>(&st.pattern.sizes, fs[c.local as usize]);
            let pos = c.position as usize;
            let fv = &values[c.offset as usize..c.offset as usize + m * size];
            with_f_dim!(FP, size, |a| add_at_v(
                1.0,
                fv,
                t,
                &mut y[pos..pos + size],
                m,
                a
            ));
        }
    }
}

/// Adds `Fᵀ F p` of a row without an e-block to `y`; `fp` is scratch.
#[inline(always)]
fn product_extra_row<FP: FSizes>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    rb: &RowBlock,
    p: &[f64],
    y: &mut [f64],
    fp: &mut Vec<f64>,
) {
    let values = &jacobian.values;
    let ne = st.num_e_blocks;
    let m = rb.block.size;
    fp.clear();
    fp.resize(m, 0.0);
    for c in &rb.cells {
        let f = c.col - ne;
        let size = st.pattern.sizes[f];
        let pos = st.pattern.positions[f];
        let fv = &values[c.offset..c.offset + m * size];
        with_f_dim!(FP, size, |a| add_a_v(
            1.0,
            fv,
            &p[pos..pos + size],
            fp,
            m,
            a
        ));
    }
    for c in &rb.cells {
        let f = c.col - ne;
        let size = st.pattern.sizes[f];
        let pos = st.pattern.positions[f];
        let fv = &values[c.offset..c.offset + m * size];
        with_f_dim!(FP, size, |a| add_at_v(
            1.0,
            fv,
            fp,
            &mut y[pos..pos + size],
            m,
            a
        ));
    }
}
