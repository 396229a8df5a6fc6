//! Numeric Schur elimination: per chunk of rows (one eliminated block `e` and the f-blocks its
//! rows touch),
//!
//! ```text
//! H_ee = D_e² + Σ EᵀE,   g_e = Σ Eᵀb,   M_f = Σ EᵀF_f,   W_f = H_ee⁻¹ M_f
//! S_ab += Σ F_aᵀF_b − M_aᵀ W_b,         r_a += Σ F_aᵀb − W_aᵀ g_e
//! ```
//!
//! and back-substitution `x_e = H_ee⁻¹ (g_e − Σ EᵀF x_f)`. Both are written once, generic over
//! the e-block size and the f-size policy ([`super::sizes`]), and instantiated through
//! [`dispatch_kernel!`]. Chunks are processed in parallel in a fixed number of contiguous groups
//! (one per thread), each accumulating into its own copy of S and then summed in group order,
//! so the result is deterministic for a given thread count.

use std::marker::PhantomData;
use std::ops::Range;
use std::sync::Arc;

use factorgraph::program::{BlockSparseMatrix, RowBlock};
use faer::linalg::matmul::triangular::{self, BlockStructure as Triangle};
use faer::{Accum, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::kernels::{add_a_v, add_at_b, add_at_v, invert_spd, set_a_b};
use super::sizes::{
    dispatch_kernel, f_size, with_f_dim, with_f_dims, Dim, Dyn, FSizes, KernelChoice,
};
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

    /// Whether only diagonal blocks are stored.
    #[inline(always)]
    pub(crate) fn is_diagonal(&self) -> bool {
        matches!(self, SchurTarget::Diagonal(_))
    }
}

/// Per-solve numeric state of the elimination.
pub(crate) struct SchurEliminator {
    pub structure: Arc<SchurStructure>,
    /// Which kernel instantiations run.
    pub kernels: KernelChoice,
    groups: Vec<Range<usize>>,
    /// `H_ee⁻¹` of every chunk.
    pub ee_inv: Vec<f64>,
    /// `g_e` at the e-blocks' scalar positions.
    pub ge: Vec<f64>,
    partial_s: Vec<Vec<f64>>,
    partial_rhs: Vec<Vec<f64>>,
}

/// No S block (a pair absent from the target).
const ABSENT: usize = usize::MAX;

/// Rows without an e-block that have at least this many scalar rows and f-blocks go through
/// [`Group::add_row_ff_dense`] (one SIMD product instead of a scalar rank-1 update per row and
/// block pair): in a VINS window that is the marginal prior, `rank × Σ kept tangent sizes`, about
/// 150 × 150, whose `FᵀF` otherwise costs more than the whole elimination of the landmarks.
const DENSE_ROW_MIN_ROWS: usize = 24;
/// See [`DENSE_ROW_MIN_ROWS`].
const DENSE_ROW_MIN_BLOCKS: usize = 3;

/// Scratch of one group of chunks, sized for the largest chunk.
struct Scratch {
    h: Vec<f64>,
    /// `M_f` of the chunk's f-blocks, block after block (each `e × size_f`, row-major).
    m: Vec<f64>,
    /// `W_f`, laid out as `m`.
    w: Vec<f64>,
    /// Per local f-block: its scalar column in `m`/`w` (times `e`).
    f_offsets: Vec<usize>,
    /// Per local pair `(a, b)`, `b ≤ a`, at `a·n_f + b`: the offset of S block `(f_a, f_b)`
    /// (looked up once per chunk, not per row) or [`ABSENT`].
    pairs: Vec<usize>,
    /// [`Group::add_row_ff_dense`]: the row block gathered, `m × W` column-major.
    dense_a: Vec<f64>,
    /// [`Group::add_row_ff_dense`]: the lower triangle of `AᵀA`, `W × W` column-major.
    dense_g: Vec<f64>,
    /// [`Group::add_row_ff_dense`]: per cell, its f-block and its first column in `A`.
    dense_cells: Vec<(usize, usize)>,
}

impl Scratch {
    fn new(s: &SchurStructure) -> Self {
        let e = s.max_e.max(1);
        let width = s.max_chunk_f_width.max(1);
        Self {
            h: vec![0.0; e * e],
            m: vec![0.0; e * width],
            w: vec![0.0; e * width],
            f_offsets: Vec::new(),
            pairs: Vec::new(),
            dense_a: Vec::new(),
            dense_g: Vec::new(),
            dense_cells: Vec::new(),
        }
    }

    /// Lays out the chunk whose f-blocks are `fs` and looks its S blocks up in `target`, or
    /// takes them from `precomputed` (the chunk's [`SchurStructure::chunk_pairs`], valid for
    /// the full target over the structure's own pattern).
    fn prepare(
        &mut self,
        fs: &[usize],
        sizes: &[usize],
        target: &SchurTarget<'_>,
        precomputed: Option<&[usize]>,
    ) -> usize {
        let nf = fs.len();
        self.f_offsets.clear();
        let mut width = 0;
        for &f in fs {
            self.f_offsets.push(width);
            width += sizes[f];
        }
        self.pairs.clear();
        self.pairs.resize(nf * nf, ABSENT);
        if let Some(pre) = precomputed {
            let mut k = 0;
            for a in 0..nf {
                self.pairs[a * nf..a * nf + a + 1].copy_from_slice(&pre[k..k + a + 1]);
                k += a + 1;
            }
            return width;
        }
        for (a, &fa) in fs.iter().enumerate() {
            let first = if target.is_diagonal() { a } else { 0 };
            for (b, &fb) in fs.iter().enumerate().take(a + 1).skip(first) {
                self.pairs[a * nf + b] = target.offset(fa, fb).unwrap_or(ABSENT);
            }
        }
        width
    }
}

impl SchurEliminator {
    /// An eliminator over `structure` for `num_threads` groups, running `kernels`.
    pub fn new(structure: Arc<SchurStructure>, num_threads: usize, kernels: KernelChoice) -> Self {
        let groups = structure.partition(num_threads);
        Self {
            kernels,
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
        let kernels = self.kernels;
        let failed = self
            .groups
            .par_iter()
            .zip(ee_slices.into_par_iter())
            .zip(ge_slices.into_par_iter())
            .zip(outputs.into_par_iter())
            .enumerate()
            .map(|(k, (((g, ee), ge), (s, r)))| {
                let group = Group {
                    st,
                    jacobian,
                    b,
                    target: &target,
                    dense_rows: kernels == KernelChoice::Specialized,
                };
                let extra = if k == last {
                    st.extra_rows.clone()
                } else {
                    0..0
                };
                macro_rules! run {
                    ($e:ty, $fp:ty) => {
                        group.eliminate::<$e, $fp>(d, g.clone(), extra, s, r, ee, ge)
                    };
                }
                dispatch_kernel!(kernels, st.uniform_e, st.uniform_f, run)
            })
            .find_first(|f| f.is_some())
            .flatten();
        if let Some(c) = failed {
            return Err(LinearSolverError::SingularEliminatedBlock { chunk: c });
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
        macro_rules! run {
            ($e:ty, $fp:ty) => {
                slices
                    .par_iter_mut()
                    .with_min_len(256)
                    .enumerate()
                    .for_each_init(Vec::new, |fx, (k, out)| {
                        back_substitute_chunk::<$e, $fp>(
                            st,
                            jacobian,
                            k,
                            &self.ee_inv[st.e_offsets[k]..st.e_offsets[k + 1]],
                            &self.ge,
                            xf,
                            out,
                            fx,
                        )
                    })
            };
        }
        dispatch_kernel!(self.kernels, st.uniform_e, st.uniform_f, run)
    }
}

/// The inputs shared by a group's chunks.
struct Group<'a> {
    st: &'a SchurStructure,
    jacobian: &'a BlockSparseMatrix,
    b: &'a [f64],
    target: &'a SchurTarget<'a>,
    /// Large rows without an e-block through [`Group::add_row_ff_dense`] (the specialised
    /// kernels; the dynamic reference keeps the scalar loop).
    dense_rows: bool,
}

impl Group<'_> {
    /// Eliminates `chunks` (their `H_ee⁻¹` into `ee`, `g_e` into `ge`, both packed) and adds the
    /// `extra` rows (those without an e-block); `Some(chunk)` if a chunk's `H_ee` is singular.
    #[allow(clippy::too_many_arguments)]
    fn eliminate<E: Dim, FP: FSizes>(
        &self,
        d: &[f64],
        chunks: Range<usize>,
        extra: Range<usize>,
        s: &mut [f64],
        rhs: &mut [f64],
        ee: &mut [f64],
        ge: &mut [f64],
    ) -> Option<usize> {
        let mut scratch = Scratch::new(self.st);
        let cols = &self.jacobian.structure.cols;
        let (mut ee_pos, mut ge_pos) = (0, 0);
        for c in chunks {
            let e = E::of(cols[self.st.chunks[c].e_block].size);
            let n = e.value();
            let ok = self.eliminate_chunk::<E, FP>(
                d,
                c,
                e,
                s,
                rhs,
                &mut ee[ee_pos..ee_pos + n * n],
                &mut ge[ge_pos..ge_pos + n],
                &mut scratch,
            );
            if !ok {
                return Some(c);
            }
            ee_pos += n * n;
            ge_pos += n;
        }
        for row in extra {
            let rb = &self.jacobian.structure.rows[row];
            if self.dense_rows
                && rb.block.size >= DENSE_ROW_MIN_ROWS
                && rb.cells.len() >= DENSE_ROW_MIN_BLOCKS
            {
                self.add_row_ff_dense(row, s, rhs, &mut scratch);
            } else {
                self.add_row_ff(PhantomData::<FP>, row, s, rhs);
            }
        }
        None
    }

    /// Eliminates chunk `k` (the module header's formulas); `false` if `H_ee` is not positive
    /// definite.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn eliminate_chunk<E: Dim, FP: FSizes>(
        &self,
        d: &[f64],
        k: usize,
        e: E,
        s: &mut [f64],
        rhs: &mut [f64],
        ee_inv: &mut [f64],
        ge: &mut [f64],
        scratch: &mut Scratch,
    ) -> bool {
        let st = self.st;
        let chunk = &st.chunks[k];
        let jacobian = self.jacobian;
        let values = &jacobian.values;
        let sizes = &st.pattern.sizes;
        let positions = &st.pattern.positions;
        let n = e.value();
        let epos = jacobian.structure.cols[chunk.e_block].position;
        let fs = &st.chunk_f[chunk.f.clone()];
        let nf = fs.len();
        let precomputed = match self.target {
            SchurTarget::Full(pattern)
                if std::ptr::eq(*pattern, &st.pattern) && !st.chunk_pair_starts.is_empty() =>
            {
                let start = st.chunk_pair_starts[k];
                Some(&st.chunk_pairs[start..start + nf * (nf + 1) / 2])
            }
            _ => None,
        };
        let width = scratch.prepare(fs, sizes, self.target, precomputed);
        let Scratch {
            h,
            m: mm,
            w,
            f_offsets,
            pairs,
            ..
        } = scratch;
        let h = &mut h[..n * n];
        h.fill(0.0);
        for i in 0..n {
            h[i * n + i] = d[epos + i] * d[epos + i];
        }
        ge.fill(0.0);
        mm[..n * width].fill(0.0);
        let diagonal_only = self.target.is_diagonal();
        for row in &st.chunk_rows[chunk.rows.clone()] {
            let m = row.size as usize;
            let br = &self.b[row.position as usize..row.position as usize + m];
            let ev = &values[row.e_offset as usize..row.e_offset as usize + m * n];
            add_at_b(1.0, ev, ev, h, m, e, e);
            add_at_v(1.0, ev, br, ge, m, e);
            let cells = &st.chunk_cells[row.cells.0 as usize..row.cells.1 as usize];
            for (ka, ca) in cells.iter().enumerate() {
                let la = ca.local as usize;
                let sa = f_size::<FP>(sizes, fs[la]);
                let va = &values[ca.offset as usize..ca.offset as usize + m * sa];
                let oa = n * f_offsets[la];
                let pa = ca.position as usize;
                with_f_dim!(FP, sa, |a| {
                    add_at_b(1.0, ev, va, &mut mm[oa..oa + n * sa], m, e, a);
                    add_at_v(1.0, va, br, &mut rhs[pa..pa + sa], m, a);
                });
                for cb in &cells[..=ka] {
                    let lb = cb.local as usize;
                    if diagonal_only && lb != la {
                        continue;
                    }
                    // The larger f index is the block's row (fs is sorted: local order agrees).
                    let (hi, lo, l_hi, l_lo) = if la >= lb {
                        (ca, cb, la, lb)
                    } else {
                        (cb, ca, lb, la)
                    };
                    let off = pairs[l_hi * nf + l_lo];
                    if off == ABSENT {
                        continue;
                    }
                    let s_hi = f_size::<FP>(sizes, fs[l_hi]);
                    let s_lo = f_size::<FP>(sizes, fs[l_lo]);
                    let v_hi = &values[hi.offset as usize..hi.offset as usize + m * s_hi];
                    let v_lo = &values[lo.offset as usize..lo.offset as usize + m * s_lo];
                    with_f_dims!(FP, s_hi, s_lo, |a, b| {
                        add_at_b(1.0, v_hi, v_lo, &mut s[off..off + s_hi * s_lo], m, a, b)
                    });
                }
            }
        }
        ee_inv.copy_from_slice(h);
        if !invert_spd(ee_inv, e) {
            return false;
        }
        // W_a = H⁻¹ M_a; r_a −= W_aᵀ g_e.
        for (la, &fa) in fs.iter().enumerate() {
            let sa = f_size::<FP>(sizes, fa);
            let oa = n * f_offsets[la];
            let pa = positions[fa];
            with_f_dim!(FP, sa, |a| {
                let wa = &mut w[oa..oa + n * sa];
                set_a_b(ee_inv, &mm[oa..oa + n * sa], wa, e, e, a);
                add_at_v(-1.0, wa, ge, &mut rhs[pa..pa + sa], n, a);
            });
        }
        // S_ab −= M_aᵀ W_b for b ≤ a.
        for (la, &fa) in fs.iter().enumerate() {
            let sa = f_size::<FP>(sizes, fa);
            let ma = &mm[n * f_offsets[la]..n * (f_offsets[la] + sa)];
            let first = if diagonal_only { la } else { 0 };
            for lb in first..=la {
                let off = pairs[la * nf + lb];
                if off == ABSENT {
                    continue;
                }
                let sb = f_size::<FP>(sizes, fs[lb]);
                let wb = &w[n * f_offsets[lb]..n * (f_offsets[lb] + sb)];
                with_f_dims!(FP, sa, sb, |a, b| {
                    add_at_b(-1.0, ma, wb, &mut s[off..off + sa * sb], n, a, b)
                });
            }
        }
        true
    }

    /// What the rows without an e-block read of row block `row`: the structure, its layout,
    /// the Jacobian values, its scalar row count `m` and its right-hand side.
    #[allow(clippy::type_complexity)]
    fn extra_row(&self, row: usize) -> (&SchurStructure, &RowBlock, &[f64], usize, &[f64]) {
        let rb = &self.jacobian.structure.rows[row];
        let m = rb.block.size;
        let br = &self.b[rb.block.position..rb.block.position + m];
        (self.st, rb, &self.jacobian.values, m, br)
    }

    /// Adds `Σ F_aᵀF_b` and `F_aᵀ b` of one row without an e-block.
    fn add_row_ff<FP: FSizes>(
        &self,
        _sizes: PhantomData<FP>,
        row: usize,
        s: &mut [f64],
        rhs: &mut [f64],
    ) {
        let (st, rb, values, m, br) = self.extra_row(row);
        let ne = st.num_e_blocks;
        let sizes = &st.pattern.sizes;
        for (ka, ca) in rb.cells.iter().enumerate() {
            let fa = ca.col - ne;
            let sa = sizes[fa];
            let va = &values[ca.offset..ca.offset + m * sa];
            let pa = st.pattern.positions[fa];
            with_f_dim!(FP, sa, |a| add_at_v(
                1.0,
                va,
                br,
                &mut rhs[pa..pa + sa],
                m,
                a
            ));
            for cb in &rb.cells[..=ka] {
                let fb = cb.col - ne;
                let (hi, lo) = if fa >= fb { (ca, cb) } else { (cb, ca) };
                let (f_hi, f_lo) = (fa.max(fb), fa.min(fb));
                let Some(off) = self.target.offset(f_hi, f_lo) else {
                    continue;
                };
                let (s_hi, s_lo) = (sizes[f_hi], sizes[f_lo]);
                let v_hi = &values[hi.offset..hi.offset + m * s_hi];
                let v_lo = &values[lo.offset..lo.offset + m * s_lo];
                with_f_dims!(FP, s_hi, s_lo, |a, b| {
                    add_at_b(1.0, v_hi, v_lo, &mut s[off..off + s_hi * s_lo], m, a, b)
                });
            }
        }
    }
    /// [`Group::add_row_ff`] for a tall row block with many f-blocks: the row's cells are
    /// gathered into one dense `A` (`m × W`, `W = Σ` its f sizes, column-major), the lower
    /// triangle of `G = AᵀA` is formed by one SIMD product (faer), and G's blocks are added to
    /// the S blocks the target stores; `F_aᵀ b` as in the scalar path.
    fn add_row_ff_dense(&self, row: usize, s: &mut [f64], rhs: &mut [f64], scratch: &mut Scratch) {
        let (st, rb, values, m, br) = self.extra_row(row);
        let ne = st.num_e_blocks;
        let sizes = &st.pattern.sizes;
        let cells = &mut scratch.dense_cells;
        cells.clear();
        let mut width = 0;
        for c in &rb.cells {
            let f = c.col - ne;
            cells.push((f, width));
            width += sizes[f];
        }
        let a = &mut scratch.dense_a;
        a.clear();
        a.resize(m * width, 0.0);
        for (c, &(f, start)) in rb.cells.iter().zip(cells.iter()) {
            let size = sizes[f];
            let v = &values[c.offset..c.offset + m * size];
            let pa = st.pattern.positions[f];
            add_at_v(1.0, v, br, &mut rhs[pa..pa + size], m, Dyn(size));
            for j in 0..size {
                let column = &mut a[(start + j) * m..(start + j + 1) * m];
                for (k, out) in column.iter_mut().enumerate() {
                    *out = v[k * size + j];
                }
            }
        }
        let g = &mut scratch.dense_g;
        g.clear();
        g.resize(width * width, 0.0);
        {
            let a = MatRef::from_column_major_slice(a.as_slice(), m, width);
            let g = MatMut::from_column_major_slice_mut(g.as_mut_slice(), width, width);
            triangular::matmul(
                g,
                Triangle::TriangularLower,
                Accum::Replace,
                a.transpose(),
                Triangle::Rectangular,
                a,
                Triangle::Rectangular,
                1.0,
                Par::Seq,
            );
        }
        // G(i, j) from the lower triangle (column-major).
        let at = |i: usize, j: usize| {
            if i >= j {
                g[j * width + i]
            } else {
                g[i * width + j]
            }
        };
        for (ka, &(fa, ga)) in cells.iter().enumerate() {
            for &(fb, gb) in &cells[..=ka] {
                let ((f_hi, g_hi), (f_lo, g_lo)) = if fa >= fb {
                    ((fa, ga), (fb, gb))
                } else {
                    ((fb, gb), (fa, ga))
                };
                let Some(off) = self.target.offset(f_hi, f_lo) else {
                    continue;
                };
                let (s_hi, s_lo) = (sizes[f_hi], sizes[f_lo]);
                let block = &mut s[off..off + s_hi * s_lo];
                for i in 0..s_hi {
                    for j in 0..s_lo {
                        block[i * s_lo + j] += at(g_hi + i, g_lo + j);
                    }
                }
            }
        }
    }
}

/// `x_e = H_ee⁻¹ (g_e − Σ EᵀF x_f)` for chunk `k` (`hinv` its `H_ee⁻¹`, `ge` all of `g_e`);
/// `fx` is scratch.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn back_substitute_chunk<E: Dim, FP: FSizes>(
    st: &SchurStructure,
    jacobian: &BlockSparseMatrix,
    k: usize,
    hinv: &[f64],
    ge: &[f64],
    xf: &[f64],
    out: &mut [f64],
    fx: &mut Vec<f64>,
) {
    let chunk = &st.chunks[k];
    let values = &jacobian.values;
    let col = jacobian.structure.cols[chunk.e_block];
    let e = E::of(col.size);
    let n = e.value();
    let mut t_stack = [0.0; 16];
    let mut t_heap = Vec::new();
    let t: &mut [f64] = if n <= 16 {
        &mut t_stack[..n]
    } else {
        t_heap.resize(n, 0.0);
        &mut t_heap
    };
    t.copy_from_slice(&ge[col.position..col.position + n]);
    let fs = &st.chunk_f[chunk.f.clone()];
    for row in &st.chunk_rows[chunk.rows.clone()] {
        let m = row.size as usize;
        fx.clear();
        fx.resize(m, 0.0);
        for c in &st.chunk_cells[row.cells.0 as usize..row.cells.1 as usize] {
            let size = f_size::<FP>(&st.pattern.sizes, fs[c.local as usize]);
            let pos = c.position as usize;
            let fv = &values[c.offset as usize..c.offset as usize + m * size];
            with_f_dim!(FP, size, |a| add_a_v(
                1.0,
                fv,
                &xf[pos..pos + size],
                fx,
                m,
                a
            ));
        }
        let ev = &values[row.e_offset as usize..row.e_offset as usize + m * n];
        add_at_v(-1.0, ev, fx, t, m, e);
    }
    out.fill(0.0);
    add_a_v(1.0, hinv, t, out, n, e);
}
