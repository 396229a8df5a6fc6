//! A block-column sparse Cholesky `P A Pᵀ = L Lᵀ` for symmetric matrices made of small dense
//! blocks (pose graphs: 3×3, 4×4, 6×6), with the ordering and the symbolic factorisation done
//! once on the *block* graph and reused by every numeric factorisation.
//!
//! A scalar sparse Cholesky treats a 6×6 block as 21 unrelated scalars: its symbolic analysis
//! runs on a graph 36× larger than the block graph and its numeric phase walks scalar column
//! lists. Here every block column `j` of `L` is one dense panel
//!
//! ```text
//! panel_j = [ L_jj ; L_{r₁ j} ; L_{r₂ j} ; … ]     (s_j + Σ s_r) × s_j, row-major
//! ```
//!
//! over the sorted row blocks `R_j = {r₁ < r₂ < …}` of the block factor, and the left-looking
//! numeric phase computes
//!
//! ```text
//! panel_j ← A_{·j} − Σ_{k : j ∈ R_k} L_{(j ∪ R_j) k} L_{jk}ᵀ,   L_jj = chol(·),
//! L_{R_j j} ← L_{R_j j} L_jj⁻ᵀ
//! ```
//!
//! with small dense kernels (fixed-size for equal 3/4/6 blocks). The columns `k` that update
//! column `j` are found with Liu's linked lists (each column waits in the list of its next
//! row block), and `R_k ∩ {≥ j} ⊆ {j} ∪ R_j` (elimination-tree property) lets the update
//! scatter through a block → panel-row map.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::SymbolicSparseColMatRef;

use super::block_csc::SymmetricBlockPattern;
use super::LinearSolverError;

const NONE: usize = usize::MAX;

/// The supernodal block structure of `L` for one block ordering.
#[derive(Debug, Clone)]
struct Structure {
    /// Block of `A` eliminated `k`-th: `perm[k]`; its inverse `inv`.
    perm: Vec<usize>,
    inv: Vec<usize>,
    /// Block sizes in elimination order.
    sizes: Vec<usize>,
    /// Supernode of each eliminated block, and the block's column offset inside it.
    supernode: Vec<usize>,
    col_offset: Vec<usize>,
    /// Supernode `s` holds the eliminated blocks `first[s]..first[s + 1]`.
    first: Vec<usize>,
    /// Width (scalar columns) of each supernode.
    width: Vec<usize>,
    /// Row blocks of supernode `s`, `rows[row_start[s]..row_start[s + 1]]`: its own blocks,
    /// then the blocks below (sorted); with the row of each inside the panel.
    row_start: Vec<usize>,
    rows: Vec<usize>,
    row_offset: Vec<usize>,
    /// Offset of each supernode's panel (`height × width`, row-major) and its height.
    panel_start: Vec<usize>,
    panel_height: Vec<usize>,
    /// Length of the value storage.
    len: usize,
    /// Multiply-adds of one numeric factorisation (for comparing orderings).
    flops: f64,
}

/// Largest supernode width (scalar columns). Pairs of 3×3 blocks merge into 6-wide panels;
/// wider ones measured slower (callgrind, M3500: +14 % instructions at width 96) because
/// their diagonal factorisation and triangular solves run on naive dense kernels.
const MAX_SUPERNODE_WIDTH: usize = 6;

impl Structure {
    /// Symbolic block factorisation of `pattern` eliminated in the order `perm`, with the
    /// block columns of equal structure merged into supernodes.
    fn new(pattern: &SymmetricBlockPattern, perm: Vec<usize>) -> Self {
        let nb = pattern.sizes.len();
        let mut inv = vec![0usize; nb];
        for (k, &b) in perm.iter().enumerate() {
            inv[b] = k;
        }
        let sizes: Vec<usize> = perm.iter().map(|&b| pattern.sizes[b]).collect();
        // Lower adjacency in elimination positions: for each position k, the positions > k.
        let mut adj_start = vec![0usize; nb + 1];
        for (jb, n) in pattern.neighbours.iter().enumerate() {
            for &ib in n {
                let (a, b) = (inv[ib], inv[jb]);
                adj_start[a.min(b) + 1] += 1;
            }
        }
        for k in 0..nb {
            adj_start[k + 1] += adj_start[k];
        }
        let mut fill = adj_start.clone();
        let mut adj = vec![0usize; adj_start[nb]];
        for (jb, n) in pattern.neighbours.iter().enumerate() {
            for &ib in n {
                let (a, b) = (inv[ib], inv[jb]);
                adj[fill[a.min(b)]] = a.max(b);
                fill[a.min(b)] += 1;
            }
        }
        // Block columns: R_k = adj(k) ∪ ⋃_{children c} R_c \ {k}; parent(k) = min R_k.
        let mut marker = vec![NONE; nb];
        let mut child_head = vec![NONE; nb];
        let mut child_next = vec![NONE; nb];
        let mut col_start = Vec::with_capacity(nb + 1);
        let mut col_rows: Vec<usize> = Vec::with_capacity(adj.len() * 2);
        col_start.push(0);
        let mut flops = 0.0;
        for k in 0..nb {
            let start = col_rows.len();
            marker[k] = k;
            for &i in &adj[adj_start[k]..adj_start[k + 1]] {
                if marker[i] != k {
                    marker[i] = k;
                    col_rows.push(i);
                }
            }
            let mut c = child_head[k];
            while c != NONE {
                for t in col_start[c]..col_start[c + 1] {
                    let i = col_rows[t];
                    if marker[i] != k {
                        marker[i] = k;
                        col_rows.push(i);
                    }
                }
                c = child_next[c];
            }
            col_rows[start..].sort_unstable();
            col_start.push(col_rows.len());
            if let Some(&p) = col_rows.get(start) {
                child_next[k] = child_head[p];
                child_head[p] = k;
            }
            let below: usize = col_rows[start..].iter().map(|&i| sizes[i]).sum();
            let (sk, below) = (sizes[k] as f64, below as f64);
            flops += sk * below * below / 2.0 + below * sk + sk * sk * sk / 6.0;
        }
        // Supernodes: k + 1 joins k's when R_k = {k + 1} ∪ R_{k+1}.
        let mut first = vec![0usize];
        let mut width = Vec::new();
        let mut supernode = vec![0usize; nb];
        let mut col_offset = vec![0usize; nb];
        let mut w = 0;
        for k in 0..nb {
            let joins = k > 0 && {
                let prev = &col_rows[col_start[k - 1]..col_start[k]];
                prev.first() == Some(&k)
                    && prev.len() == col_start[k + 1] - col_start[k] + 1
                    && w + sizes[k] <= MAX_SUPERNODE_WIDTH
            };
            if k > 0 && !joins {
                first.push(k);
                width.push(w);
                w = 0;
            }
            supernode[k] = first.len() - 1;
            col_offset[k] = w;
            w += sizes[k];
        }
        if nb > 0 {
            first.push(nb);
            width.push(w);
        }
        let ns = width.len();
        let mut row_start = Vec::with_capacity(ns + 1);
        let mut rows = Vec::new();
        let mut row_offset = Vec::new();
        let mut panel_start = Vec::with_capacity(ns);
        let mut panel_height = Vec::with_capacity(ns);
        let mut len = 0;
        row_start.push(0);
        for s in 0..ns {
            let last = first[s + 1] - 1;
            let mut h = 0;
            for b in (first[s]..=last).chain(col_rows[col_start[last]..col_start[last + 1]].iter().copied()) {
                rows.push(b);
                row_offset.push(h);
                h += sizes[b];
            }
            row_start.push(rows.len());
            panel_start.push(len);
            panel_height.push(h);
            len += h * width[s];
        }
        Self {
            perm,
            inv,
            sizes,
            supernode,
            col_offset,
            first,
            width,
            row_start,
            rows,
            row_offset,
            panel_start,
            panel_height,
            len,
            flops,
        }
    }

    /// Row of eliminated block `b` inside the panel of supernode `s` (`b` is in its structure).
    fn row_of(&self, s: usize, b: usize) -> usize {
        let r = &self.rows[self.row_start[s]..self.row_start[s + 1]];
        let t = r.binary_search(&b).unwrap_or(0);
        self.row_offset[self.row_start[s] + t]
    }
}

/// The block factorisation of a fixed pattern: symbolic structure, value storage and the
/// scatter map from the pattern's CSC values into the panels.
#[derive(Debug, Clone)]
pub(crate) struct BlockCholesky {
    s: Structure,
    values: Vec<f64>,
    /// Per CSC value of the pattern (lower triangle): its index in `values`.
    scatter: Vec<usize>,
    /// Scalar position of each supernode in the permuted right-hand side.
    positions: Vec<usize>,
    /// Scalar position of each eliminated block in the pattern's (unpermuted) layout.
    old_positions: Vec<usize>,
    // Workspaces of the numeric phase and the solve.
    rel: Vec<usize>,
    head: Vec<usize>,
    next: Vec<usize>,
    cursor: Vec<usize>,
    permuted: Vec<f64>,
}

impl BlockCholesky {
    /// Whether the block factorisation suits `pattern`: small blocks only (pose graphs); larger
    /// blocks (9-parameter cameras) go to faer's supernodal factorisation.
    pub fn suits(pattern: &SymmetricBlockPattern) -> bool {
        !pattern.sizes.is_empty() && pattern.sizes.iter().all(|&s| (1..=MAX_BLOCK).contains(&s))
    }

    /// Symbolic analysis of `pattern` eliminated in the block order `perm`.
    pub fn with_order(pattern: &SymmetricBlockPattern, perm: Vec<usize>) -> Self {
        Self::from_structure(pattern, Structure::new(pattern, perm))
    }

    /// Multiply-adds of one numeric factorisation under the block order `perm` (to compare
    /// orderings before committing to one).
    pub fn flops_of(pattern: &SymmetricBlockPattern, perm: Vec<usize>) -> (f64, Self) {
        let s = Structure::new(pattern, perm);
        let f = s.flops;
        (f, Self::from_structure(pattern, s))
    }

    fn from_structure(pattern: &SymmetricBlockPattern, s: Structure) -> Self {
        let ns = s.width.len();
        let mut positions = Vec::with_capacity(ns);
        let mut p = 0;
        for &w in &s.width {
            positions.push(p);
            p += w;
        }
        // Scalar (row, column) of the factor's entry for A's entry (I ii, J jj), I ≥ J.
        let locate = |ib: usize, ii: usize, jb: usize, jj: usize| -> usize {
            let (a, b) = (s.inv[ib], s.inv[jb]);
            let ((lo, lo_idx), (hi, hi_idx)) = if a >= b {
                ((b, jj), (a, ii))
            } else {
                ((a, ii), (b, jj))
            };
            let sn = s.supernode[lo];
            let w = s.width[sn];
            let row = s.row_of(sn, hi) + hi_idx;
            s.panel_start[sn] + row * w + s.col_offset[lo] + lo_idx
        };
        let mut scatter = Vec::with_capacity(pattern.nnz());
        for (jb, &sj) in pattern.sizes.iter().enumerate() {
            for jj in 0..sj {
                for ii in jj..sj {
                    scatter.push(locate(jb, ii, jb, jj));
                }
                for &ib in &pattern.neighbours[jb] {
                    for ii in 0..pattern.sizes[ib] {
                        scatter.push(locate(ib, ii, jb, jj));
                    }
                }
            }
        }
        let nb = s.sizes.len();
        let old_positions = s.perm.iter().map(|&b| pattern.positions[b]).collect();
        Self {
            values: vec![0.0; s.len],
            scatter,
            positions,
            old_positions,
            rel: vec![0; nb],
            head: vec![NONE; ns],
            next: vec![NONE; ns],
            cursor: vec![0; ns],
            permuted: vec![0.0; p],
            s,
        }
    }

    /// Scalar entries of `L`'s storage (the panels).
    #[cfg(test)]
    pub fn factor_len(&self) -> usize {
        self.s.len
    }

    /// Number of supernodes.
    #[cfg(test)]
    pub fn num_supernodes(&self) -> usize {
        self.s.width.len()
    }

    /// Factorises the matrix whose lower triangle is `values` (the pattern's CSC values) and
    /// solves `A x = rhs` in place.
    pub fn factorize_and_solve(
        &mut self,
        values: &[f64],
        rhs: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        self.factorize(values)?;
        self.solve_in_place(rhs);
        Ok(())
    }

    /// Queues supernode `k` (cursor at row entry `t`) in the list of the supernode of that row.
    fn enqueue(&mut self, k: usize, t: usize) {
        if t < self.s.row_start[k + 1] {
            self.cursor[k] = t;
            let target = self.s.supernode[self.s.rows[t]];
            self.next[k] = self.head[target];
            self.head[target] = k;
        }
    }

    fn factorize(&mut self, a: &[f64]) -> Result<(), LinearSolverError> {
        let ns = self.s.width.len();
        self.values.fill(0.0);
        for (&dst, &v) in self.scatter.iter().zip(a) {
            self.values[dst] = v;
        }
        self.head.fill(NONE);
        for j in 0..ns {
            let s = &self.s;
            let wj = s.width[j];
            let pj = s.panel_start[j];
            for t in s.row_start[j]..s.row_start[j + 1] {
                self.rel[s.rows[t]] = s.row_offset[t];
            }
            let mut k = self.head[j];
            while k != NONE {
                let next_k = self.next[k];
                let s = &self.s;
                let wk = s.width[k];
                let pk = s.panel_start[k];
                let t0 = self.cursor[k];
                let end = s.row_start[k + 1];
                // Rows of k inside supernode j: t0..t1.
                let mut t1 = t0;
                while t1 < end && s.supernode[s.rows[t1]] == j {
                    t1 += 1;
                }
                // Block pairs (row t ≥ column u) of L_k L_kᵀ, subtracted from panel j at
                // (its row of block t, its column of block u).
                let (left, right) = self.values.split_at_mut(pj);
                let panel = &mut right[..s.panel_height[j] * wj];
                for t in t0..end {
                    let bi = s.rows[t];
                    let si = s.sizes[bi];
                    let lik = &left[pk + s.row_offset[t] * wk..pk + (s.row_offset[t] + si) * wk];
                    let row = self.rel[bi];
                    for u in t0..t1.min(t + 1) {
                        let bu = s.rows[u];
                        let su = s.sizes[bu];
                        let luk =
                            &left[pk + s.row_offset[u] * wk..pk + (s.row_offset[u] + su) * wk];
                        let at = row * wj + s.col_offset[bu];
                        sub_abt(&mut panel[at..], wj, lik, luk, si, wk, su);
                    }
                }
                self.enqueue(k, t1);
                k = next_k;
            }
            let s = &self.s;
            let h = s.panel_height[j];
            let panel = &mut self.values[pj..pj + h * wj];
            let (diag, below) = panel.split_at_mut(wj * wj);
            dense_llt(diag, wj).map_err(|p| LinearSolverError::NotPositiveDefinite {
                solver: "block sparse Cholesky",
                pivot: Some(self.positions[j] + p),
            })?;
            solve_lower_transposed_rows(diag, below, wj);
            let t = s.row_start[j] + (s.first[j + 1] - s.first[j]);
            self.enqueue(j, t);
        }
        Ok(())
    }

    fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let s = &self.s;
        let ns = s.width.len();
        let y = &mut self.permuted;
        // Scalar position of eliminated block b in the permuted vector.
        let pos = |b: usize| self.positions[s.supernode[b]] + s.col_offset[b];
        for (b, &q) in self.old_positions.iter().enumerate() {
            let (p, size) = (pos(b), s.sizes[b]);
            y[p..p + size].copy_from_slice(&rhs[q..q + size]);
        }
        let l = &self.values;
        // Forward: L y = b.
        for k in 0..ns {
            let w = s.width[k];
            let pk = s.panel_start[k];
            let p = self.positions[k];
            let diag = &l[pk..pk + w * w];
            for r in 0..w {
                let mut v = y[p + r];
                for c in 0..r {
                    v -= diag[r * w + c] * y[p + c];
                }
                y[p + r] = v / diag[r * w + r];
            }
            let (done, rest) = y.split_at_mut(p + w);
            let yk = &done[p..p + w];
            let own = s.first[k + 1] - s.first[k];
            for t in s.row_start[k] + own..s.row_start[k + 1] {
                let b = s.rows[t];
                let size = s.sizes[b];
                let blk = &l[pk + s.row_offset[t] * w..pk + (s.row_offset[t] + size) * w];
                let at = pos(b) - p - w;
                for (r, yr) in rest[at..at + size].iter_mut().enumerate() {
                    let row = &blk[r * w..(r + 1) * w];
                    *yr -= row.iter().zip(yk).map(|(a, b)| a * b).sum::<f64>();
                }
            }
        }
        // Backward: Lᵀ x = y.
        for k in (0..ns).rev() {
            let w = s.width[k];
            let pk = s.panel_start[k];
            let p = self.positions[k];
            let (head, rest) = y.split_at_mut(p + w);
            let yk = &mut head[p..p + w];
            let own = s.first[k + 1] - s.first[k];
            for t in s.row_start[k] + own..s.row_start[k + 1] {
                let b = s.rows[t];
                let size = s.sizes[b];
                let blk = &l[pk + s.row_offset[t] * w..pk + (s.row_offset[t] + size) * w];
                let at = pos(b) - p - w;
                for (r, &yr) in rest[at..at + size].iter().enumerate() {
                    for (c, v) in yk.iter_mut().enumerate() {
                        *v -= blk[r * w + c] * yr;
                    }
                }
            }
            let diag = &l[pk..pk + w * w];
            for r in (0..w).rev() {
                let mut v = yk[r];
                for c in r + 1..w {
                    v -= diag[c * w + r] * yk[c];
                }
                yk[r] = v / diag[r * w + r];
            }
        }
        for (b, &q) in self.old_positions.iter().enumerate() {
            let (p, size) = (pos(b), s.sizes[b]);
            rhs[q..q + size].copy_from_slice(&y[p..p + size]);
        }
    }
}

/// Largest block size of the block factorisation.
const MAX_BLOCK: usize = 6;

/// `dst (m × n, row stride ld) −= a (m × p) · bᵀ (p × n)`, `a` and `b` row-major; fixed-size
/// kernels for the homogeneous 3/4/6 cases and for inner dimensions 3/4/6.
#[inline]
fn sub_abt(dst: &mut [f64], ld: usize, a: &[f64], b: &[f64], m: usize, p: usize, n: usize) {
    match (m, p, n) {
        (3, 3, 3) => sub_abt_fixed::<3, 3, 3>(dst, ld, a, b),
        (4, 4, 4) => sub_abt_fixed::<4, 4, 4>(dst, ld, a, b),
        (6, 6, 6) => sub_abt_fixed::<6, 6, 6>(dst, ld, a, b),
        (_, 3, _) => sub_abt_inner::<3>(dst, ld, a, b, m, n),
        (_, 4, _) => sub_abt_inner::<4>(dst, ld, a, b, m, n),
        (_, 6, _) => sub_abt_inner::<6>(dst, ld, a, b, m, n),
        _ => {
            for r in 0..m {
                let ar = &a[r * p..(r + 1) * p];
                let d = &mut dst[r * ld..r * ld + n];
                for (c, v) in d.iter_mut().enumerate() {
                    *v -= dot(ar, &b[c * p..(c + 1) * p]);
                }
            }
        }
    }
}

/// `Σ aᵢ bᵢ` with four partial sums (the compiler may not reorder a single chain).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let chunks = n / 4;
    for q in 0..chunks {
        for l in 0..4 {
            acc[l] += a[4 * q + l] * b[4 * q + l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for q in 4 * chunks..n {
        sum += a[q] * b[q];
    }
    sum
}

#[inline(always)]
fn sub_abt_fixed<const M: usize, const P: usize, const N: usize>(
    dst: &mut [f64],
    ld: usize,
    a: &[f64],
    b: &[f64],
) {
    let a = &a[..M * P];
    let b = &b[..N * P];
    for r in 0..M {
        let d = &mut dst[r * ld..r * ld + N];
        for c in 0..N {
            let mut sum = 0.0;
            for q in 0..P {
                sum += a[r * P + q] * b[c * P + q];
            }
            d[c] -= sum;
        }
    }
}

#[inline(always)]
fn sub_abt_inner<const P: usize>(
    dst: &mut [f64],
    ld: usize,
    a: &[f64],
    b: &[f64],
    m: usize,
    n: usize,
) {
    for r in 0..m {
        let ar = &a[r * P..(r + 1) * P];
        let d = &mut dst[r * ld..r * ld + n];
        for (c, v) in d.iter_mut().enumerate() {
            let bc = &b[c * P..(c + 1) * P];
            let mut sum = 0.0;
            for q in 0..P {
                sum += ar[q] * bc[q];
            }
            *v -= sum;
        }
    }
}

/// In-place dense `LLᵀ` of the row-major `n × n` lower triangle of `a`; `Err(pivot)` on a
/// non-positive (or non-finite) pivot.
fn dense_llt(a: &mut [f64], n: usize) -> Result<(), usize> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for q in 0..j {
            d -= a[j * n + q] * a[j * n + q];
        }
        if !(d > 0.0) || !d.is_finite() {
            return Err(j);
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut v = a[i * n + j];
            for q in 0..j {
                v -= a[i * n + q] * a[j * n + q];
            }
            a[i * n + j] = v / d;
        }
    }
    Ok(())
}

/// `X ← X L⁻ᵀ` for the rows of `x` (row-major, `n` columns) and the lower `n × n` factor `l`.
fn solve_lower_transposed_rows(l: &[f64], x: &mut [f64], n: usize) {
    for row in x.chunks_exact_mut(n) {
        for c in 0..n {
            let mut v = row[c];
            for q in 0..c {
                v -= row[q] * l[c * n + q];
            }
            row[c] = v / l[c * n + c];
        }
    }
}

/// AMD order (faer) of the block graph of `pattern`: `perm[k]` is the block eliminated k-th.
pub(crate) fn block_amd(pattern: &SymmetricBlockPattern) -> Result<Vec<usize>, LinearSolverError> {
    let nb = pattern.sizes.len();
    // Full symmetric adjacency (both triangles, no diagonal), sorted per column.
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nb];
    for (j, n) in pattern.neighbours.iter().enumerate() {
        for &i in n {
            adj[i].push(j);
            adj[j].push(i);
        }
    }
    let mut col_ptr = Vec::with_capacity(nb + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0usize);
    for a in &mut adj {
        a.sort_unstable();
        row_idx.extend_from_slice(a);
        col_ptr.push(row_idx.len());
    }
    let symbolic = SymbolicSparseColMatRef::new_checked(nb, nb, &col_ptr, None, &row_idx);
    let mut perm = vec![0usize; nb];
    let mut perm_inv = vec![0usize; nb];
    let req = faer::sparse::linalg::amd::order_scratch::<usize>(nb, row_idx.len());
    let mut buffer = MemBuffer::try_new(req)
        .map_err(|e| LinearSolverError::Fatal(format!("cannot allocate the AMD workspace: {e:?}")))?;
    faer::sparse::linalg::amd::order(
        &mut perm,
        &mut perm_inv,
        symbolic,
        Default::default(),
        MemStack::new(&mut buffer),
    )
    .map_err(|e| LinearSolverError::Fatal(format!("AMD ordering failed: {e:?}")))?;
    Ok(perm)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    /// A random symmetric positive-definite block matrix on a random block graph (a chain
    /// plus random long edges, like a pose graph with loop closures).
    fn random_spd(
        sizes: &[usize],
        extra: usize,
        seed: u64,
    ) -> (SymmetricBlockPattern, Vec<f64>, Vec<f64>) {
        let nb = sizes.len();
        let mut state = seed;
        let mut rnd = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let mut edges: Vec<(usize, usize)> = (1..nb).map(|j| (j, j - 1)).collect();
        for _ in 0..extra {
            let a = ((rnd() + 0.5) * nb as f64) as usize % nb;
            let b = ((rnd() + 0.5) * nb as f64) as usize % nb;
            if a != b {
                edges.push((a.max(b), a.min(b)));
            }
        }
        let mut neighbours = vec![Vec::new(); nb];
        for &(i, j) in &edges {
            neighbours[j].push(i);
        }
        let pattern = SymmetricBlockPattern::new(sizes, neighbours);
        let n = pattern.dim();
        // Dense A = Σ over edges of JᵀJ for random edge Jacobians, plus a diagonal.
        let mut dense = vec![0.0; n * n];
        for &(i, j) in &edges {
            let (pi, pj) = (pattern.positions[i], pattern.positions[j]);
            let (si, sj) = (sizes[i], sizes[j]);
            let rows = 3;
            let ji: Vec<f64> = (0..rows * si).map(|_| rnd()).collect();
            let jj: Vec<f64> = (0..rows * sj).map(|_| rnd()).collect();
            let cols: Vec<(usize, f64, usize)> = (0..rows)
                .flat_map(|r| {
                    let ji = &ji;
                    let jj = &jj;
                    (0..si)
                        .map(move |c| (r, ji[r * si + c], pi + c))
                        .chain((0..sj).map(move |c| (r, jj[r * sj + c], pj + c)))
                })
                .collect();
            for &(r1, v1, c1) in &cols {
                for &(r2, v2, c2) in &cols {
                    if r1 == r2 {
                        dense[c1 * n + c2] += v1 * v2;
                    }
                }
            }
        }
        for k in 0..n {
            dense[k * n + k] += 0.1;
        }
        let mut values = vec![0.0; pattern.nnz()];
        for col in 0..n {
            for k in pattern.col_ptr[col]..pattern.col_ptr[col + 1] {
                values[k] = dense[pattern.row_idx[k] * n + col];
            }
        }
        (pattern, values, dense)
    }

    fn dense_reference(dense: &[f64], n: usize, rhs: &[f64]) -> Vec<f64> {
        let mut a = dense.to_vec();
        let mut x = rhs.to_vec();
        super::super::cholesky::dense_solve(&a, n, &mut x, faer::Par::Seq).unwrap();
        a.clear();
        x
    }

    #[test]
    fn block_factorisation_matches_the_dense_solve() {
        for (sizes, extra, seed) in [
            (vec![3; 40], 12, 1),
            (vec![4; 60], 20, 2),
            (vec![6; 30], 10, 3),
            ((0..45).map(|k| 1 + k % 6).collect::<Vec<_>>(), 15, 4),
            (vec![4; 1], 0, 5),
        ] {
            let (pattern, values, dense) = random_spd(&sizes, extra, seed);
            let n = pattern.dim();
            let rhs: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin()).collect();
            let expected = dense_reference(&dense, n, &rhs);
            // Loops make the tail of the factor dense: its columns merge into supernodes.
            let amd = BlockCholesky::with_order(&pattern, block_amd(&pattern).unwrap());
            if extra > 0 {
                assert!(amd.num_supernodes() < sizes.len(), "{sizes:?}");
            }
            for perm in [
                block_amd(&pattern).unwrap(),
                (0..sizes.len()).collect(),
                (0..sizes.len()).rev().collect(),
            ] {
                let mut chol = BlockCholesky::with_order(&pattern, perm);
                // Twice: the second factorisation reuses the structure and the workspaces.
                for _ in 0..2 {
                    let mut x = rhs.clone();
                    chol.factorize_and_solve(&values, &mut x).unwrap();
                    let err = x
                        .iter()
                        .zip(&expected)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    let scale = expected.iter().map(|v| v.abs()).fold(1.0, f64::max);
                    assert!(err < 1e-9 * scale, "sizes {sizes:?}: error {err}");
                }
            }
        }
    }

    #[test]
    fn an_indefinite_matrix_reports_its_pivot() {
        let (pattern, mut values, _) = random_spd(&[4; 10], 3, 7);
        // Make the first scalar of block 5 negative.
        let col = pattern.positions[5];
        values[pattern.col_ptr[col]] = -1.0;
        let mut chol = BlockCholesky::with_order(&pattern, (0..10).collect());
        let mut x = vec![1.0; pattern.dim()];
        let err = chol.factorize_and_solve(&values, &mut x).unwrap_err();
        assert!(matches!(
            err,
            LinearSolverError::NotPositiveDefinite { pivot: Some(20), .. }
        ));
    }

    #[test]
    fn amd_on_the_block_graph_keeps_a_chain_fill_free() {
        let (pattern, _, _) = random_spd(&[4; 50], 0, 9);
        let chol = BlockCholesky::with_order(&pattern, block_amd(&pattern).unwrap());
        // A chain: every column has at most one row block below its diagonal (supernodes
        // store their diagonal blocks square, a few entries more).
        assert!(chol.factor_len() <= 2 * (50 * 16 + 49 * 16), "{}", chol.factor_len());
        // A bidiagonal factor has no two columns of equal structure but the last two.
        let chain = BlockCholesky::with_order(&pattern, (0..50).collect());
        assert_eq!(chain.num_supernodes(), 49);
    }
}
