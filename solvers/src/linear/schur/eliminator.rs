//! Numeric Schur elimination: per chunk of rows (one eliminated block `e` and the f-blocks its
//! rows touch),
//!
//! ```text
//! H_ee = D_e² + Σ EᵀE,   g_e = Σ Eᵀb,   M_f = Σ EᵀF_f,   W_f = H_ee⁻¹ M_f
//! S_ab += Σ F_aᵀF_b − M_aᵀ W_b,         r_a += Σ F_aᵀb − W_aᵀ g_e
//! ```
//!
//! and back-substitution `x_e = H_ee⁻¹ (g_e − Σ EᵀF x_f)`. Chunks are processed in parallel in a
//! fixed number of contiguous groups (one per thread), each accumulating into its own copy of S
//! and then summed in group order, so the result is deterministic for a given thread count.

use std::ops::Range;
use std::sync::Arc;

use factorgraph::program::BlockSparseMatrix;
use rayon::prelude::*;

use super::small::{a_b, add_a_v, add_at_b, add_at_v, invert_spd};
use super::structure::SchurStructure;
use crate::linear::block_csc::SymmetricBlockPattern;
use crate::linear::LinearSolverError;

/// Where the eliminator writes S: block-contiguous storage, each block row-major with the larger
/// f index as its row block.
pub(crate) enum SchurTarget<'a> {
    /// Every block of the pattern (the pattern's block storage).
    Full(&'a SymmetricBlockPattern),
    /// Only the diagonal blocks, each square at `offsets[f]`.
    Diagonal(&'a [usize]),
}

impl SchurTarget<'_> {
    /// Offset of block `(a, b)`, `a ≥ b`, if this target stores it.
    #[inline(always)]
    pub(crate) fn offset(&self, a: usize, b: usize) -> Option<usize> {
        match self {
            SchurTarget::Full(pattern) => pattern.block_offset(a, b),
            SchurTarget::Diagonal(offsets) => (a == b).then(|| offsets[a]),
        }
    }

    fn is_diagonal(&self) -> bool {
        matches!(self, SchurTarget::Diagonal(_))
    }
}

/// Per-solve numeric state of the elimination.
pub(crate) struct SchurEliminator {
    pub structure: Arc<SchurStructure>,
    groups: Vec<Range<usize>>,
    /// `H_ee⁻¹` of every chunk.
    pub ee_inv: Vec<f64>,
    /// `g_e` at the e-blocks' scalar positions.
    pub ge: Vec<f64>,
    partial_s: Vec<Vec<f64>>,
    partial_rhs: Vec<Vec<f64>>,
}

/// Scratch of one group.
struct Scratch {
    h: Vec<f64>,
    work: Vec<f64>,
    m: Vec<f64>,
    w: Vec<f64>,
    block: Vec<f64>,
    f_offsets: Vec<usize>,
}

impl Scratch {
    fn new(s: &SchurStructure) -> Self {
        let e = s.max_e.max(1);
        let width = s.max_chunk_f_width.max(1);
        Self {
            h: vec![0.0; e * e],
            work: vec![0.0; e * e],
            m: vec![0.0; e * width],
            w: vec![0.0; e * width],
            block: vec![0.0; s.max_f * s.max_f.max(1)],
            f_offsets: Vec::new(),
        }
    }
}

impl SchurEliminator {
    pub fn new(structure: Arc<SchurStructure>, num_threads: usize) -> Self {
        let groups = structure.partition(num_threads);
        Self {
            ee_inv: vec![0.0; *structure.e_offsets.last().unwrap_or(&0)],
            ge: vec![0.0; structure.e_end],
            partial_s: vec![Vec::new(); groups.len().saturating_sub(1)],
            partial_rhs: vec![Vec::new(); groups.len().saturating_sub(1)],
            groups,
            structure,
        }
    }

    /// Forms S (or its diagonal blocks) into `s_values` and the reduced right-hand side into
    /// `rhs` (length of the f part) for `min ‖J x − b‖² + ‖D x‖²`; adds `D_f²` to S's diagonal.
    pub fn eliminate(
        &mut self,
        jacobian: &BlockSparseMatrix,
        b: &[f64],
        d: &[f64],
        target: SchurTarget<'_>,
        s_values: &mut [f64],
        rhs: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        let st = &*self.structure;
        s_values.fill(0.0);
        rhs.fill(0.0);
        for (p, r) in self.partial_s.iter_mut().zip(&mut self.partial_rhs) {
            p.clear();
            p.resize(s_values.len(), 0.0);
            r.clear();
            r.resize(rhs.len(), 0.0);
        }
        // Split the per-chunk outputs by group.
        let cols = &jacobian.structure.cols;
        let mut ee_slices: Vec<&mut [f64]> = Vec::with_capacity(self.groups.len());
        let mut ge_slices: Vec<&mut [f64]> = Vec::with_capacity(self.groups.len());
        {
            let mut ee_rest: &mut [f64] = &mut self.ee_inv;
            let mut ge_rest: &mut [f64] = &mut self.ge;
            for g in &self.groups {
                let ee_len = st.e_offsets[g.end] - st.e_offsets[g.start];
                let (a, rest) = std::mem::take(&mut ee_rest).split_at_mut(ee_len);
                ee_slices.push(a);
                ee_rest = rest;
                let ge_len: usize = st.chunks[g.clone()]
                    .iter()
                    .map(|c| cols[c.e_block].size)
                    .sum();
                let (a, rest) = std::mem::take(&mut ge_rest).split_at_mut(ge_len);
                ge_slices.push(a);
                ge_rest = rest;
            }
        }
        let mut outputs: Vec<(&mut [f64], &mut [f64])> = Vec::with_capacity(self.groups.len());
        outputs.push((&mut *s_values, &mut *rhs));
        for (p, r) in self.partial_s.iter_mut().zip(self.partial_rhs.iter_mut()) {
            outputs.push((p.as_mut_slice(), r.as_mut_slice()));
        }
        let last = self.groups.len() - 1;
        let failed = self
            .groups
            .par_iter()
            .zip(ee_slices.into_par_iter())
            .zip(ge_slices.into_par_iter())
            .zip(outputs.into_par_iter())
            .enumerate()
            .map(|(k, (((g, ee), ge), (s, r)))| {
                let mut scratch = Scratch::new(st);
                macro_rules! run {
                    ($e:literal, $f:literal) => {
                        run_fixed::<$e, $f>(st, jacobian, b, d, g.clone(), &target, s, r, ee, ge)
                    };
                }
                let fixed =
                    super::fixed::dispatch_fixed_sizes!((st.uniform_e, st.uniform_f), run, None);
                if let Some(result) = fixed {
                    if result.is_some() {
                        return result;
                    }
                    if k == last {
                        for row in st.extra_rows.clone() {
                            add_row_ff(st, jacobian, b, row, &target, s, r, &mut scratch);
                        }
                    }
                    return None;
                }
                let mut ee_pos = 0;
                let mut ge_pos = 0;
                for c in g.clone() {
                    let e = cols[st.chunks[c].e_block].size;
                    let ok = eliminate_chunk(
                        st,
                        jacobian,
                        b,
                        d,
                        c,
                        &target,
                        s,
                        r,
                        &mut ee[ee_pos..ee_pos + e * e],
                        &mut ge[ge_pos..ge_pos + e],
                        &mut scratch,
                    );
                    if !ok {
                        return Some(c);
                    }
                    ee_pos += e * e;
                    ge_pos += e;
                }
                if k == last {
                    for row in st.extra_rows.clone() {
                        add_row_ff(st, jacobian, b, row, &target, s, r, &mut scratch);
                    }
                }
                None
            })
            .find_first(|f| f.is_some())
            .flatten();
        if let Some(c) = failed {
            return Err(LinearSolverError::Failure(format!(
                "the eliminated block of chunk {c} has a singular H_ee"
            )));
        }
        self.reduce(d, &target, s_values, rhs);
        Ok(())
    }

    /// Adds the per-group partial sums (in group order: deterministic) into `s_values`/`rhs`,
    /// and `D_f²` to the diagonal.
    fn reduce(&self, d: &[f64], target: &SchurTarget<'_>, s_values: &mut [f64], rhs: &mut [f64]) {
        for p in &self.partial_s {
            s_values
                .par_chunks_mut(4096)
                .zip(p.par_chunks(4096))
                .for_each(|(a, b)| a.iter_mut().zip(b).for_each(|(x, y)| *x += y));
        }
        for r in &self.partial_rhs {
            rhs.iter_mut().zip(r).for_each(|(x, y)| *x += y);
        }
        let e_end = self.structure.e_end;
        let sizes = &self.structure.pattern.sizes;
        let positions = &self.structure.pattern.positions;
        for (f, &size) in sizes.iter().enumerate() {
            let Some(off) = target.offset(f, f) else {
                continue;
            };
            for i in 0..size {
                let dc = d[e_end + positions[f] + i];
                s_values[off + i * size + i] += dc * dc;
            }
        }
    }

    /// `x_e = H_ee⁻¹ (g_e − Σ EᵀF x_f)` into `x[..e_end]`, with `x[e_end..]` holding `x_f`.
    pub fn back_substitute(&self, jacobian: &BlockSparseMatrix, x: &mut [f64]) {
        let st = &*self.structure;
        let (xe, xf) = x.split_at_mut(st.e_end);
        let xf = &*xf;
        let cols = &jacobian.structure.cols;
        let mut slices: Vec<&mut [f64]> = Vec::with_capacity(st.chunks.len());
        let mut rest: &mut [f64] = xe;
        for c in &st.chunks {
            let (a, r) = std::mem::take(&mut rest).split_at_mut(cols[c.e_block].size);
            slices.push(a);
            rest = r;
        }
        macro_rules! fixed {
            ($e:literal, $f:literal) => {{
                slices
                    .par_iter_mut()
                    .with_min_len(256)
                    .enumerate()
                    .for_each(|(k, out)| {
                        let epos = cols[st.chunks[k].e_block].position;
                        super::fixed::back_substitute_chunk_fixed::<$e, $f>(
                            st,
                            jacobian,
                            k,
                            &self.ee_inv[st.e_offsets[k]..st.e_offsets[k] + $e * $e],
                            &self.ge[epos..epos + $e],
                            xf,
                            out,
                        )
                    });
                return;
            }};
        }
        super::fixed::dispatch_fixed_sizes!((st.uniform_e, st.uniform_f), fixed, ());
        slices
            .par_iter_mut()
            .with_min_len(64)
            .enumerate()
            .for_each(|(k, out)| {
                let chunk = &st.chunks[k];
                let e = cols[chunk.e_block].size;
                let epos = cols[chunk.e_block].position;
                let mut t = [0.0f64; 16];
                let mut t_heap;
                let t: &mut [f64] = if e <= 16 {
                    &mut t[..e]
                } else {
                    t_heap = vec![0.0; e];
                    &mut t_heap
                };
                t.copy_from_slice(&self.ge[epos..epos + e]);
                let mut fx_stack = [0.0f64; 16];
                let mut fx_heap: Vec<f64> = Vec::new();
                for row in chunk.rows.clone() {
                    let rb = &jacobian.structure.rows[row];
                    let m = rb.block.size;
                    let fx: &mut [f64] = if m <= 16 {
                        fx_stack[..m].fill(0.0);
                        &mut fx_stack[..m]
                    } else {
                        fx_heap.clear();
                        fx_heap.resize(m, 0.0);
                        &mut fx_heap
                    };
                    let mut e_vals: &[f64] = &[];
                    for cell in &rb.cells {
                        let col = cols[cell.col];
                        let vals = &jacobian.values[cell.offset..cell.offset + m * col.size];
                        if cell.col < st.num_e_blocks {
                            e_vals = vals;
                        } else {
                            let p = col.position - st.e_end;
                            add_a_v(vals, &xf[p..p + col.size], fx, m, col.size);
                        }
                    }
                    // t −= Eᵀ (F x_f)
                    for v in fx.iter_mut() {
                        *v = -*v;
                    }
                    add_at_v(e_vals, fx, t, m, e);
                }
                let hinv = &self.ee_inv[st.e_offsets[k]..st.e_offsets[k] + e * e];
                for i in 0..e {
                    out[i] = (0..e).map(|j| hinv[i * e + j] * t[j]).sum();
                }
            });
    }
}

/// Runs the fixed-size kernel over a group of chunks: `Some(None)` on success,
/// `Some(Some(chunk))` if a chunk's `H_ee` is singular.
#[allow(clippy::too_many_arguments)]
fn run_fixed<const E: usize, const F: usize>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    b: &[f64],
    d: &[f64],
    chunks: Range<usize>,
    target: &SchurTarget<'_>,
    s: &mut [f64],
    rhs: &mut [f64],
    ee: &mut [f64],
    ge: &mut [f64],
) -> Option<Option<usize>> {
    let mut scratch = super::fixed::FixedScratch::<E, F>::new();
    for (n, c) in chunks.enumerate() {
        let ok = super::fixed::eliminate_chunk_fixed::<E, F>(
            st,
            jacobian,
            b,
            d,
            c,
            target,
            s,
            rhs,
            &mut ee[n * E * E..(n + 1) * E * E],
            &mut ge[n * E..(n + 1) * E],
            &mut scratch,
        );
        if !ok {
            return Some(Some(c));
        }
    }
    Some(None)
}

/// Adds `Σ F_aᵀF_b` and `F_aᵀ b` of one row without an e-block.
#[allow(clippy::too_many_arguments)]
fn add_row_ff(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    b: &[f64],
    row: usize,
    target: &SchurTarget<'_>,
    s: &mut [f64],
    rhs: &mut [f64],
    _scratch: &mut Scratch,
) {
    let rb = &jacobian.structure.rows[row];
    let cols = &jacobian.structure.cols;
    let m = rb.block.size;
    let br = &b[rb.block.position..rb.block.position + m];
    for (ka, ca) in rb.cells.iter().enumerate() {
        let fa = ca.col - st.num_e_blocks;
        let sa = cols[ca.col].size;
        let va = &jacobian.values[ca.offset..ca.offset + m * sa];
        let pa = cols[ca.col].position - st.e_end;
        add_at_v(va, br, &mut rhs[pa..pa + sa], m, sa);
        for cb in &rb.cells[..=ka] {
            let fb = cb.col - st.num_e_blocks;
            let sb = cols[cb.col].size;
            let vb = &jacobian.values[cb.offset..cb.offset + m * sb];
            add_product(target, s, fa, fb, va, vb, m, sa, sb);
        }
    }
}

/// `S_{fa fb} += Aᵀ B` (A: m×sa, B: m×sb), stored with the larger index as row block.
#[allow(clippy::too_many_arguments)]
#[inline]
fn add_product(
    target: &SchurTarget<'_>,
    s: &mut [f64],
    fa: usize,
    fb: usize,
    a: &[f64],
    b: &[f64],
    m: usize,
    sa: usize,
    sb: usize,
) {
    let (i, j, ai, bj, si, sj) = if fa >= fb {
        (fa, fb, a, b, sa, sb)
    } else {
        (fb, fa, b, a, sb, sa)
    };
    if let Some(off) = target.offset(i, j) {
        add_at_b(ai, bj, &mut s[off..off + si * sj], m, si, sj);
    }
}

/// Eliminates one chunk; returns `false` if `H_ee` is not positive definite.
#[allow(clippy::too_many_arguments)]
fn eliminate_chunk(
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
    scratch: &mut Scratch,
) -> bool {
    let chunk = &st.chunks[k];
    let cols = &jacobian.structure.cols;
    let e = cols[chunk.e_block].size;
    let epos = cols[chunk.e_block].position;
    let fs = &st.chunk_f[chunk.f.clone()];
    let f_sizes = &st.pattern.sizes;
    // Offsets of each local f in the M/W scratch (e × Σ sizes, block by block).
    scratch.f_offsets.clear();
    let mut width = 0;
    for &f in fs {
        scratch.f_offsets.push(width);
        width += f_sizes[f];
    }
    let h = &mut scratch.h[..e * e];
    h.fill(0.0);
    for i in 0..e {
        h[i * e + i] = d[epos + i] * d[epos + i];
    }
    ge.fill(0.0);
    scratch.m[..e * width].fill(0.0);
    for row in chunk.rows.clone() {
        let rb = &jacobian.structure.rows[row];
        let m = rb.block.size;
        let br = &b[rb.block.position..rb.block.position + m];
        let Some(e_cell) = rb.cells.iter().find(|c| c.col < st.num_e_blocks) else {
            continue;
        };
        let ev = &jacobian.values[e_cell.offset..e_cell.offset + m * e];
        add_at_b(ev, ev, h, m, e, e);
        add_at_v(ev, br, ge, m, e);
        let f_cells = rb.cells.iter().filter(|c| c.col >= st.num_e_blocks);
        for (ka, ca) in f_cells.clone().enumerate() {
            let fa = ca.col - st.num_e_blocks;
            let sa = f_sizes[fa];
            let va = &jacobian.values[ca.offset..ca.offset + m * sa];
            let local = fs.iter().position(|&f| f == fa).unwrap_or(0);
            let off = scratch.f_offsets[local];
            // M_a (e × sa) lives at columns off.. of an e × width row-major array: store per block
            // contiguously instead (e × sa at e*off).
            add_at_b(ev, va, &mut scratch.m[e * off..e * off + e * sa], m, e, sa);
            let pa = cols[ca.col].position - st.e_end;
            add_at_v(va, br, &mut rhs[pa..pa + sa], m, sa);
            for cb in f_cells.clone().take(ka + 1) {
                let fb = cb.col - st.num_e_blocks;
                let sb = f_sizes[fb];
                let vb = &jacobian.values[cb.offset..cb.offset + m * sb];
                add_product(target, s, fa, fb, va, vb, m, sa, sb);
            }
        }
    }
    ee_inv.copy_from_slice(h);
    if !invert_spd(ee_inv, e, &mut scratch.work) {
        return false;
    }
    // W_a = H⁻¹ M_a; rhs_a −= W_aᵀ g_e; S_ab −= M_aᵀ W_b.
    for (la, &fa) in fs.iter().enumerate() {
        let sa = f_sizes[fa];
        let off = scratch.f_offsets[la];
        let (m_all, w_all) = (&scratch.m, &mut scratch.w);
        a_b(
            ee_inv,
            &m_all[e * off..e * off + e * sa],
            &mut w_all[e * off..e * off + e * sa],
            e,
            e,
            sa,
        );
        let pa = st.pattern.positions[fa];
        let neg_ge: [f64; 16];
        let mut heap;
        let g: &[f64] = if e <= 16 {
            let mut t = [0.0; 16];
            for i in 0..e {
                t[i] = -ge[i];
            }
            neg_ge = t;
            &neg_ge[..e]
        } else {
            heap = ge.to_vec();
            heap.iter_mut().for_each(|v| *v = -*v);
            &heap
        };
        add_at_v(
            &w_all[e * off..e * off + e * sa],
            g,
            &mut rhs[pa..pa + sa],
            e,
            sa,
        );
    }
    for (la, &fa) in fs.iter().enumerate() {
        let sa = f_sizes[fa];
        let oa = scratch.f_offsets[la];
        let ma = &scratch.m[e * oa..e * oa + e * sa];
        let first = if target.is_diagonal() { la } else { 0 };
        for lb in first..=la {
            let fb = fs[lb];
            let sb = f_sizes[fb];
            let ob = scratch.f_offsets[lb];
            let wb = &scratch.w[e * ob..e * ob + e * sb];
            // −M_aᵀ W_b, rows of fa (fa ≥ fb: fs is sorted and lb ≤ la).
            if let Some(off) = target.offset(fa, fb) {
                let blk = &mut scratch.block[..sa * sb];
                blk.fill(0.0);
                add_at_b(ma, wb, blk, e, sa, sb);
                s[off..off + sa * sb]
                    .iter_mut()
                    .zip(blk.iter())
                    .for_each(|(o, v)| *o -= v);
            }
        }
    }
    true
}
