//! A block-column sparse Cholesky `P A Pᵀ = L Lᵀ` for symmetric matrices made of small dense
//! blocks (pose graphs: 3×3, 4×4, 6×6), with the ordering and the symbolic factorisation done
//! once on the *block* graph and reused by every numeric factorisation.
//!
//! A scalar sparse Cholesky treats a 6×6 block as 21 unrelated scalars: its symbolic analysis
//! runs on a graph 36× larger than the block graph and its numeric phase walks scalar column
//! lists. Here every block column `j` of `L` lives in one dense panel
//!
//! ```text
//! panel_j = [ L_jj ; L_{r₁ j} ; L_{r₂ j} ; … ]     (s_j + Σ s_r) × s_j, row-major
//! ```
//!
//! over the sorted row blocks `R_j = {r₁ < r₂ < …}` of the block factor, and consecutive
//! columns with the same structure (at least [`MIN_SUPERNODE_BLOCKS`] of them: the dense
//! separators at the top of the elimination tree) share one wider panel, a supernode. The
//! left-looking numeric phase computes, per supernode `J`,
//!
//! ```text
//! panel_J ← A_{·J} − Σ_{K : R_K ∩ J ≠ ∅} L_{(J ∪ R_J) K} L_{J K}ᵀ,   L_JJ = chol(·),
//! L_{R_J J} ← L_{R_J J} L_JJ⁻ᵀ
//! ```
//!
//! with small dense kernels (fixed-size for equal 3/4/6 blocks and one-block sources, packed
//! tiles for wide ones). The supernodes `K` that update `J` are found with Liu's linked lists
//! (each waits in the list of the supernode of its next row block), once, at symbolic time;
//! `R_K ∩ {≥ first column of J} ⊆ J ∪ R_J` (elimination-tree property) lets each update
//! scatter through a block → panel-row map.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::SymbolicSparseColMatRef;

use super::block_csc::SymmetricBlockPattern;
use super::LinearSolverError;

const NONE: usize = usize::MAX;

/// The block structure of `L` for one block ordering.
#[derive(Debug, Clone)]
struct Structure {
    /// Block of `A` eliminated `k`-th: `perm[k]`; its inverse `inv`.
    perm: Vec<usize>,
    inv: Vec<usize>,
    /// Row blocks (eliminated positions) of column `k`: `rows[row_start[k]..row_start[k + 1]]`,
    /// sorted, all `> k`.
    row_start: Vec<usize>,
    rows: Vec<usize>,
    /// Block sizes in elimination order.
    sizes: Vec<usize>,
    /// Multiply-adds of one numeric factorisation, and the entries of `L` per block column
    /// (`Σ s_k (s_k + Σ_{r ∈ R_k} s_r)`).
    flops: f64,
    len: usize,
}

impl Structure {
    /// Symbolic block factorisation of `pattern` eliminated in the order `perm`.
    fn new(pattern: &SymmetricBlockPattern, perm: Vec<usize>) -> Self {
        let nb = pattern.sizes.len();
        let mut inv = vec![0usize; nb];
        for (k, &b) in perm.iter().enumerate() {
            inv[b] = k;
        }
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
                let (lo, hi) = (a.min(b), a.max(b));
                adj[fill[lo]] = hi;
                fill[lo] += 1;
            }
        }
        // R_k = adj(k) ∪ ⋃_{children c} R_c \ {k}; parent(k) = min R_k.
        let mut marker = vec![NONE; nb];
        let mut child_head = vec![NONE; nb];
        let mut child_next = vec![NONE; nb];
        let mut row_start = Vec::with_capacity(nb + 1);
        let mut rows: Vec<usize> = Vec::with_capacity(adj.len() * 2);
        row_start.push(0);
        for k in 0..nb {
            let start = rows.len();
            marker[k] = k;
            for &i in &adj[adj_start[k]..adj_start[k + 1]] {
                if marker[i] != k {
                    marker[i] = k;
                    rows.push(i);
                }
            }
            let mut c = child_head[k];
            while c != NONE {
                for t in row_start[c]..row_start[c + 1] {
                    let i = rows[t];
                    if marker[i] != k {
                        marker[i] = k;
                        rows.push(i);
                    }
                }
                c = child_next[c];
            }
            rows[start..].sort_unstable();
            row_start.push(rows.len());
            if let Some(&p) = rows.get(start) {
                child_next[k] = child_head[p];
                child_head[p] = k;
            }
        }
        let sizes: Vec<usize> = perm.iter().map(|&b| pattern.sizes[b]).collect();
        let (mut flops, mut len) = (0.0, 0);
        for k in 0..nb {
            let below: usize = rows[row_start[k]..row_start[k + 1]]
                .iter()
                .map(|&i| sizes[i])
                .sum();
            len += sizes[k] * (sizes[k] + below);
            let (sk, below) = (sizes[k] as f64, below as f64);
            flops += sk * below * below / 2.0 + below * sk;
        }
        Self {
            perm,
            inv,
            row_start,
            rows,
            sizes,
            flops,
            len,
        }
    }
}

/// The fundamental supernodes of a [`Structure`]: runs of at least [`MIN_SUPERNODE_BLOCKS`]
/// consecutive block columns `c₀ < c₀+1 < … < c₁−1` where each column's row blocks are the
/// next column plus that column's row blocks (`R_c = {c+1} ∪ R_{c+1}`); every other block
/// column is a supernode of its own. The columns of a supernode share one dense
/// row-major panel
///
/// ```text
/// panel_J = [ L_{c₀..c₁, c₀..c₁} ; L_{R_{c₁−1}, c₀..c₁} ]     height_J × width_J
/// ```
///
/// whose top `width_J × width_J` block is lower triangular (its upper part is scratch), so a
/// source supernode updates a later one with one product of inner dimension `width_K`
/// instead of one product of inner dimension `s_k` per block column.
#[derive(Debug, Clone)]
struct Supernodes {
    /// Block columns of supernode `J`: `first[J]..first[J + 1]`.
    first: Vec<usize>,
    /// Row blocks of supernode `J`, sorted: its own columns, then the blocks below
    /// (`rows[row_start[J]..row_start[J + 1]]`), and the row of each in the panel.
    row_start: Vec<usize>,
    rows: Vec<usize>,
    row_offset: Vec<usize>,
    /// Scalar width (columns) and height (rows) of each panel, and its offset in the values.
    width: Vec<usize>,
    height: Vec<usize>,
    panel_start: Vec<usize>,
    /// Per block column: its supernode and its first scalar column inside that panel.
    supernode_of: Vec<usize>,
    column_offset: Vec<usize>,
    /// Length of the value storage.
    len: usize,
}

impl Supernodes {
    fn new(s: &Structure) -> Self {
        let nb = s.sizes.len();
        let col_rows = |k: usize| &s.rows[s.row_start[k]..s.row_start[k + 1]];
        let mut runs = Vec::new();
        for k in 0..nb {
            let continues = k > 0 && {
                let prev = col_rows(k - 1);
                prev.first() == Some(&k) && prev[1..] == *col_rows(k)
            };
            if !continues {
                runs.push(k);
            }
        }
        runs.push(nb);
        // Runs narrower than MIN_SUPERNODE_BLOCKS stay single block columns (fixed-size
        // kernels).
        let mut first = Vec::with_capacity(runs.len());
        for r in runs.windows(2) {
            if r[1] - r[0] >= MIN_SUPERNODE_BLOCKS {
                first.push(r[0]);
            } else {
                first.extend(r[0]..r[1]);
            }
        }
        first.push(nb);
        let count = first.len() - 1;
        let mut sn = Self {
            row_start: Vec::with_capacity(count + 1),
            rows: Vec::with_capacity(nb + s.rows.len() / 2),
            row_offset: Vec::new(),
            width: Vec::with_capacity(count),
            height: Vec::with_capacity(count),
            panel_start: Vec::with_capacity(count),
            supernode_of: vec![0; nb],
            column_offset: vec![0; nb],
            len: 0,
            first,
        };
        sn.row_start.push(0);
        for j in 0..count {
            let (c0, c1) = (sn.first[j], sn.first[j + 1]);
            let mut h = 0;
            for c in c0..c1 {
                sn.supernode_of[c] = j;
                sn.column_offset[c] = h;
                sn.rows.push(c);
                sn.row_offset.push(h);
                h += s.sizes[c];
            }
            let w = h;
            for &i in col_rows(c1 - 1) {
                sn.rows.push(i);
                sn.row_offset.push(h);
                h += s.sizes[i];
            }
            sn.row_start.push(sn.rows.len());
            sn.width.push(w);
            sn.height.push(h);
            sn.panel_start.push(sn.len);
            sn.len += h * w;
        }
        sn
    }

    fn count(&self) -> usize {
        self.width.len()
    }
}

/// The block factorisation of a fixed pattern: symbolic structure, value storage and the
/// scatter map from the pattern's CSC values into the panels.
pub(crate) struct BlockCholesky {
    s: Structure,
    sn: Supernodes,
    values: Vec<f64>,
    /// Per CSC value of the pattern (lower triangle): its index in `values`.
    scatter: Vec<usize>,
    /// The numeric phase's updates, grouped by target supernode:
    /// `updates[update_start[J]..update_start[J + 1]]` update supernode `J`.
    updates: Vec<Update>,
    update_start: Vec<usize>,
    /// The block size when all blocks share one of the fixed-kernel sizes (3, 4, 6).
    uniform: Option<usize>,
    /// Scalar position of each eliminated block in the permuted right-hand side.
    positions: Vec<usize>,
    /// Scalar position of each eliminated block in the pattern's (unpermuted) layout.
    old_positions: Vec<usize>,
    /// `1 / L_ii` for every scalar diagonal entry, in elimination order (the solve multiplies
    /// instead of dividing: divisions are serial and slow).
    inv_diag: Vec<f64>,
    /// Workspace of the solve: the right-hand side in elimination order.
    permuted: Vec<f64>,
    /// Workspaces of the wide kernels: a packed tile of [`sub_abt_packed`], and the column
    /// block of [`factor_wide_panel`].
    pack: Vec<f64>,
    work: Vec<f64>,
}

/// One step of the left-looking numeric phase, `L[dst..] −= L[a..] · L[b..]ᵀ`: `rows` rows of
/// supernode `K`'s panel (row stride `inner = width_K`) times `cols` rows of the same panel
/// (the rows of `K` that fall in the columns of the target `J`), subtracted from a
/// `rows × cols` window of `J`'s panel (row stride `ld = width_J`). Row blocks that are
/// consecutive in both panels form one update.
#[derive(Debug, Clone, Copy)]
struct Update {
    dst: usize,
    a: usize,
    b: usize,
    rows: u32,
    cols: u32,
    inner: u32,
    ld: u32,
}

/// The updates of the left-looking supernodal factorisation, grouped by target supernode
/// (Liu's linked lists run once here, at symbolic time, instead of in every numeric
/// factorisation): each supernode waits in the list of the supernode holding its next row
/// block.
fn plan_updates(sn: &Supernodes, sizes: &[usize]) -> (Vec<Update>, Vec<usize>) {
    let count = sn.count();
    let mut rel = vec![0usize; sizes.len()];
    let mut head = vec![NONE; count];
    let mut next = vec![NONE; count];
    let mut cursor = vec![0usize; count];
    let mut updates = Vec::new();
    let mut update_start = Vec::with_capacity(count + 1);
    update_start.push(0);
    let end_of = |t: usize| sn.row_offset[t] + sizes[sn.rows[t]];
    for j in 0..count {
        let c1 = sn.first[j + 1];
        let (pj, wj) = (sn.panel_start[j], sn.width[j]);
        for t in sn.row_start[j]..sn.row_start[j + 1] {
            rel[sn.rows[t]] = sn.row_offset[t];
        }
        let mut k = head[j];
        while k != NONE {
            let next_k = next[k];
            let (pk, wk) = (sn.panel_start[k], sn.width[k]);
            let (t0, end) = (cursor[k], sn.row_start[k + 1]);
            // Rows of K inside J's columns: t0..t1.
            let mut t1 = t0;
            while t1 < end && sn.rows[t1] < c1 {
                t1 += 1;
            }
            let mut u0 = t0;
            while u0 < t1 {
                // A run of consecutive blocks is a run of consecutive columns of J.
                let mut u1 = u0 + 1;
                while u1 < t1 && sn.rows[u1] == sn.rows[u1 - 1] + 1 {
                    u1 += 1;
                }
                let cols = end_of(u1 - 1) - sn.row_offset[u0];
                let col = sn.column_offset[sn.rows[u0]];
                let b = pk + sn.row_offset[u0] * wk;
                // Rows from the run's first block down (blocks above it would land in the
                // upper triangle), split where they stop being consecutive in J's panel.
                let mut t = u0;
                while t < end {
                    let mut u = t + 1;
                    while u < end && rel[sn.rows[u]] == rel[sn.rows[u - 1]] + sizes[sn.rows[u - 1]]
                    {
                        u += 1;
                    }
                    updates.push(Update {
                        dst: pj + rel[sn.rows[t]] * wj + col,
                        a: pk + sn.row_offset[t] * wk,
                        b,
                        rows: (end_of(u - 1) - sn.row_offset[t]) as u32,
                        cols: cols as u32,
                        inner: wk as u32,
                        ld: wj as u32,
                    });
                    t = u;
                }
                u0 = u1;
            }
            if t1 < end {
                cursor[k] = t1;
                let r = sn.supernode_of[sn.rows[t1]];
                next[k] = head[r];
                head[r] = k;
            }
            k = next_k;
        }
        update_start.push(updates.len());
        let below = sn.row_start[j] + (c1 - sn.first[j]);
        if below < sn.row_start[j + 1] {
            cursor[j] = below;
            let r = sn.supernode_of[sn.rows[below]];
            next[j] = head[r];
            head[r] = j;
        }
    }
    (updates, update_start)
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

    fn from_structure(pattern: &SymmetricBlockPattern, s: Structure) -> Self {
        let sn = Supernodes::new(&s);
        let mut positions = Vec::with_capacity(s.sizes.len());
        let mut p = 0;
        for &size in &s.sizes {
            positions.push(p);
            p += size;
        }
        let old_positions: Vec<usize> = s.perm.iter().map(|&b| pattern.positions[b]).collect();
        // Index in the values of the top-left entry of block (`row`, `col`), `row ≥ col` in
        // elimination order, and the row stride of its panel.
        let block_at = |row: usize, col: usize| -> (usize, usize) {
            let j = sn.supernode_of[col];
            let r = &sn.rows[sn.row_start[j]..sn.row_start[j + 1]];
            // The block is in the factor's structure (A's pattern ⊆ L's).
            let t = r.binary_search(&row).unwrap_or(0);
            let w = sn.width[j];
            let start = sn.row_offset[sn.row_start[j] + t] * w + sn.column_offset[col];
            (sn.panel_start[j] + start, w)
        };
        // Walk the CSC layout of `pattern` (per block column J, per scalar column jj: the
        // diagonal block's rows jj.., then each neighbour block's rows).
        let mut scatter = Vec::with_capacity(pattern.nnz());
        for (jb, &sj) in pattern.sizes.iter().enumerate() {
            let b = s.inv[jb];
            let (diag, wd) = block_at(b, b);
            // Per neighbour block I: its size and where entry (I ii, J jj) of the lower
            // triangle of A lives, `base + ii·row_step + jj·col_step` (transposed when I is
            // eliminated before J).
            let offsets: Vec<(usize, usize, usize, usize)> = pattern.neighbours[jb]
                .iter()
                .map(|&ib| {
                    let a = s.inv[ib];
                    if a > b {
                        let (base, w) = block_at(a, b);
                        (pattern.sizes[ib], base, w, 1)
                    } else {
                        let (base, w) = block_at(b, a);
                        (pattern.sizes[ib], base, 1, w)
                    }
                })
                .collect();
            for jj in 0..sj {
                scatter.extend((jj..sj).map(|ii| diag + ii * wd + jj));
                for &(si, base, row_step, col_step) in &offsets {
                    scatter.extend((0..si).map(|ii| base + ii * row_step + jj * col_step));
                }
            }
        }
        let (updates, update_start) = plan_updates(&sn, &s.sizes);
        let widest = sn.width.iter().copied().max().unwrap_or(0);
        let tallest = sn.height.iter().copied().max().unwrap_or(0);
        let inner = updates.iter().map(|u| u.inner as usize).max().unwrap_or(0);
        let pack = vec![0.0; 8 * inner.max(PANEL_BLOCK)];
        let work = vec![
            0.0;
            if widest > PANEL_BLOCK {
                tallest * PANEL_BLOCK
            } else {
                0
            }
        ];
        let uniform = match s.sizes.first() {
            Some(&b) if [3, 4, 6].contains(&b) && s.sizes.iter().all(|&x| x == b) => Some(b),
            _ => None,
        };
        Self {
            values: vec![0.0; sn.len],
            sn,
            scatter,
            updates,
            update_start,
            uniform,
            positions,
            old_positions,
            inv_diag: vec![0.0; p],
            permuted: vec![0.0; p],
            pack,
            work,
            s,
        }
    }

    /// Whether the factor is dense enough for faer's supernodal kernels to win: more than 40
    /// multiply-adds per stored entry (faer's own simplicial/supernodal threshold).
    pub fn is_dense(&self) -> bool {
        self.s.flops > 40.0 * self.s.len as f64
    }

    /// Number of supernodes.
    #[cfg(test)]
    fn supernode_count(&self) -> usize {
        self.sn.count()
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

    fn factorize(&mut self, a: &[f64]) -> Result<(), LinearSolverError> {
        let l = &mut self.values;
        l.fill(0.0);
        for (&dst, &v) in self.scatter.iter().zip(a) {
            l[dst] = v;
        }
        match self.uniform {
            Some(3) => self.factorize_with::<3>(),
            Some(4) => self.factorize_with::<4>(),
            Some(6) => self.factorize_with::<6>(),
            _ => self.factorize_with::<0>(),
        }
    }

    /// The left-looking supernodal numeric phase over the planned updates; `S` is the uniform
    /// block size (fixed-size kernels for one-block sources and panels), 0 for mixed sizes.
    #[inline(always)]
    fn factorize_with<const S: usize>(&mut self) -> Result<(), LinearSolverError> {
        let sn = &self.sn;
        let l = &mut self.values;
        for j in 0..sn.count() {
            let (pj, w) = (sn.panel_start[j], sn.width[j]);
            // Sources (supernodes K < J) lie before J's panel.
            let (left, right) = l.split_at_mut(pj);
            for u in &self.updates[self.update_start[j]..self.update_start[j + 1]] {
                let (rows, cols) = (u.rows as usize, u.cols as usize);
                let (inner, ld) = (u.inner as usize, u.ld as usize);
                let dst = &mut right[u.dst - pj..u.dst - pj + (rows - 1) * ld + cols];
                let (a, b) = (
                    &left[u.a..u.a + rows * inner],
                    &left[u.b..u.b + cols * inner],
                );
                if S != 0 && inner == S && cols == S {
                    sub_rows_abt::<S, S>(dst, ld, a, b, rows);
                } else if S != 0 && inner == S {
                    sub_rows_abt_cols::<S>(dst, ld, a, b, rows, cols);
                } else if rows >= PACKED_MIN_ROWS {
                    let shape = (rows, inner, cols);
                    let src = Operands {
                        a,
                        lda: inner,
                        b,
                        ldb: inner,
                    };
                    sub_abt_packed(dst, ld, src, shape, &mut self.pack);
                } else {
                    sub_abt(dst, ld, a, b, rows, inner, cols);
                }
            }
            let h = sn.height[j];
            let panel = &mut right[..h * w];
            let p = self.positions[sn.first[j]];
            let inv = &mut self.inv_diag[p..p + w];
            let pivot = |c: usize| LinearSolverError::NotPositiveDefinite {
                solver: "block sparse Cholesky",
                pivot: Some(p + c),
            };
            if S != 0 && w == S {
                let (diag, below) = panel.split_at_mut(w * w);
                dense_llt(diag, S, inv, S).map_err(pivot)?;
                solve_lower_transposed_rows(diag, S, inv, below, S);
            } else if w > PANEL_BLOCK {
                factor_wide_panel(panel, inv, (h, w), &mut self.work, &mut self.pack)
                    .map_err(pivot)?;
            } else {
                let (diag, below) = panel.split_at_mut(w * w);
                dense_llt(diag, w, inv, w).map_err(pivot)?;
                solve_lower_transposed_rows(diag, w, inv, below, w);
            }
        }
        Ok(())
    }

    fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let (s, sn) = (&self.s, &self.sn);
        let y = &mut self.permuted;
        for k in 0..s.sizes.len() {
            let (p, q, sk) = (self.positions[k], self.old_positions[k], s.sizes[k]);
            y[p..p + sk].copy_from_slice(&rhs[q..q + sk]);
        }
        let l = &self.values;
        let inv_diag = &self.inv_diag;
        // Forward: L y = b.
        for j in 0..sn.count() {
            let (pj, w) = (sn.panel_start[j], sn.width[j]);
            let p = self.positions[sn.first[j]];
            let diag = &l[pj..pj + w * w];
            for r in 0..w {
                let v = y[p + r] - dot(&diag[r * w..r * w + r], &y[p..p + r]);
                y[p + r] = v * inv_diag[p + r];
            }
            let (done, rest) = y.split_at_mut(p + w);
            let yj = &done[p..p + w];
            let own = sn.row_start[j] + (sn.first[j + 1] - sn.first[j]);
            for t in own..sn.row_start[j + 1] {
                let i = sn.rows[t];
                let blk = &l[pj + sn.row_offset[t] * w..pj + (sn.row_offset[t] + s.sizes[i]) * w];
                let at = self.positions[i] - p - w;
                for (yr, row) in rest[at..at + s.sizes[i]]
                    .iter_mut()
                    .zip(blk.chunks_exact(w))
                {
                    *yr -= dot(row, yj);
                }
            }
        }
        // Backward: Lᵀ x = y.
        for j in (0..sn.count()).rev() {
            let (pj, w) = (sn.panel_start[j], sn.width[j]);
            let p = self.positions[sn.first[j]];
            let (head, rest) = y.split_at_mut(p + w);
            let yj = &mut head[p..p + w];
            let own = sn.row_start[j] + (sn.first[j + 1] - sn.first[j]);
            for t in own..sn.row_start[j + 1] {
                let i = sn.rows[t];
                let blk = &l[pj + sn.row_offset[t] * w..pj + (sn.row_offset[t] + s.sizes[i]) * w];
                let at = self.positions[i] - p - w;
                for (&yr, row) in rest[at..at + s.sizes[i]].iter().zip(blk.chunks_exact(w)) {
                    for (x, &v) in yj.iter_mut().zip(row) {
                        *x -= v * yr;
                    }
                }
            }
            let diag = &l[pj..pj + w * w];
            for r in (0..w).rev() {
                let mut v = yj[r];
                for c in r + 1..w {
                    v -= diag[c * w + r] * yj[c];
                }
                yj[r] = v * inv_diag[p + r];
            }
        }
        for k in 0..s.sizes.len() {
            let (p, q, sk) = (self.positions[k], self.old_positions[k], s.sizes[k]);
            rhs[q..q + sk].copy_from_slice(&y[p..p + sk]);
        }
    }
}

/// Largest block size of the block factorisation.
const MAX_BLOCK: usize = 6;

/// Fewest block columns that share a supernode: narrower runs of equal structure gain less
/// from the wide kernels than the fixed-size kernels of single block columns give.
const MIN_SUPERNODE_BLOCKS: usize = 4;

/// Updates of at least this many rows (and a source wider than one block) pack their `b`
/// for [`sub_abt_packed`].
const PACKED_MIN_ROWS: usize = 4;

/// `dst (m × n, row stride ld) −= a (m × p) · bᵀ (p × n)` ([`Operands`]: `a`, `b` row-major,
/// row strides `lda`, `ldb`), through packed tiles of `b`: up to eight columns of `b` transposed
/// (`pack[q·TW + l] = b[c₀ + l, q]`, zero past `n`), so that four rows of `a` times one tile
/// are `4·TW` independent multiply-add lanes per `q`.
fn sub_abt_packed(
    dst: &mut [f64],
    ld: usize,
    src: Operands<'_>,
    (m, p, n): (usize, usize, usize),
    pack: &mut [f64],
) {
    let mut c0 = 0;
    while c0 < n {
        let left = n - c0;
        if left > 4 {
            packed_tile::<8>(dst, ld, src, (m, p, c0, left.min(8)), pack);
            c0 += 8;
        } else {
            packed_tile::<4>(dst, ld, src, (m, p, c0, left), pack);
            c0 += 4;
        }
    }
}

/// The operands of [`sub_abt_packed`]: `a` and `b` row-major with row strides `lda`, `ldb`.
#[derive(Clone, Copy)]
struct Operands<'a> {
    a: &'a [f64],
    lda: usize,
    b: &'a [f64],
    ldb: usize,
}

/// One tile of [`sub_abt_packed`]: columns `c0..c0 + cols` (`cols ≤ TW`).
#[inline(always)]
fn packed_tile<const TW: usize>(
    dst: &mut [f64],
    ld: usize,
    Operands { a, lda, b, ldb }: Operands<'_>,
    (m, p, c0, cols): (usize, usize, usize, usize),
    pack: &mut [f64],
) {
    let pack = &mut pack[..p * TW];
    for l in 0..TW {
        if l < cols {
            let row = &b[(c0 + l) * ldb..(c0 + l) * ldb + p];
            for (q, &v) in row.iter().enumerate() {
                pack[q * TW + l] = v;
            }
        } else {
            for q in 0..p {
                pack[q * TW + l] = 0.0;
            }
        }
    }
    let pack = &pack[..];
    let mut r = 0;
    while r + 4 <= m {
        let rows = [
            &a[r * lda..r * lda + p],
            &a[(r + 1) * lda..(r + 1) * lda + p],
            &a[(r + 2) * lda..(r + 2) * lda + p],
            &a[(r + 3) * lda..(r + 3) * lda + p],
        ];
        let mut acc = [[0.0f64; TW]; 4];
        for (q, bv) in pack.chunks_exact(TW).enumerate() {
            for i in 0..4 {
                let av = rows[i][q];
                for l in 0..TW {
                    acc[i][l] = av.mul_add(bv[l], acc[i][l]);
                }
            }
        }
        for (i, acc) in acc.iter().enumerate() {
            let at = (r + i) * ld + c0;
            for (x, v) in dst[at..at + cols].iter_mut().zip(acc) {
                *x -= v;
            }
        }
        r += 4;
    }
    for r in r..m {
        let row = &a[r * lda..r * lda + p];
        let mut acc = [0.0f64; TW];
        for (&av, bv) in row.iter().zip(pack.chunks_exact(TW)) {
            for l in 0..TW {
                acc[l] = av.mul_add(bv[l], acc[l]);
            }
        }
        let at = r * ld + c0;
        for (x, v) in dst[at..at + cols].iter_mut().zip(&acc) {
            *x -= v;
        }
    }
}

/// Column blocks of [`factor_wide_panel`].
const PANEL_BLOCK: usize = 12;

/// In-place `LLᵀ` of a supernode's whole panel (row-major, `h × w`, lower `w × w` on top):
/// blocked right-looking over column blocks `c₀..c₁` of [`PANEL_BLOCK`] columns —
/// `L₁₁ = chol(A₁₁)`, `L₂₁ = A₂₁ L₁₁⁻ᵀ` (in the contiguous copy `work`), then
/// `A₂₂ −= L₂₁ L₂₁ᵀ` for all rows below `c₁` with [`sub_abt_packed`]. `Err(column)` on a
/// non-positive pivot.
fn factor_wide_panel(
    panel: &mut [f64],
    inv: &mut [f64],
    (h, w): (usize, usize),
    work: &mut [f64],
    pack: &mut [f64],
) -> Result<(), usize> {
    let mut c0 = 0;
    while c0 < w {
        let c1 = (c0 + PANEL_BLOCK).min(w);
        let bw = c1 - c0;
        dense_llt(&mut panel[c0 * w + c0..], w, &mut inv[c0..c1], bw).map_err(|c| c0 + c)?;
        let below = h - c1;
        let (top, bottom) = panel.split_at_mut(c1 * w);
        let l11 = &top[c0 * w + c0..];
        let work = &mut work[..below * bw];
        for (x, row) in work.chunks_exact_mut(bw).zip(bottom.chunks_exact(w)) {
            x.copy_from_slice(&row[c0..c1]);
        }
        solve_lower_transposed_rows(l11, w, &inv[c0..c1], work, bw);
        for (x, row) in work.chunks_exact(bw).zip(bottom.chunks_exact_mut(w)) {
            row[c0..c1].copy_from_slice(x);
        }
        if c1 < w {
            // Rows c₁.. of the panel times its rows c₁..w (the trailing columns' rows).
            let (dst, b) = (&mut bottom[c1..], &work[..(w - c1) * bw]);
            let src = Operands {
                a: work,
                lda: bw,
                b,
                ldb: bw,
            };
            sub_abt_packed(dst, w, src, (below, bw, w - c1), pack);
        }
        c0 = c1;
    }
    Ok(())
}

/// `aᵀb`; from eight terms up with four independent accumulators (a reduction the compiler
/// may vectorise).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < 8 {
        // Short products (inside one small block): one chain, no reduction overhead.
        return a.iter().zip(b).fold(0.0, |sum, (x, y)| x.mul_add(*y, sum));
    }
    let mut acc = [0.0f64; 4];
    let (ac, bc) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for q in 0..4 {
            acc[q] = x[q].mul_add(y[q], acc[q]);
        }
    }
    let mut sum = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (x, y) in ar.iter().zip(br) {
        sum = x.mul_add(*y, sum);
    }
    sum
}

/// The four dot products of rows `a0, a1` with rows `b0, b1` (all of length `p`), sharing
/// the loads: `[a0·b0, a0·b1, a1·b0, a1·b1]`.
#[inline(always)]
fn dot_2x2(a0: &[f64], a1: &[f64], b0: &[f64], b1: &[f64], p: usize) -> [f64; 4] {
    let (a0, a1, b0, b1) = (&a0[..p], &a1[..p], &b0[..p], &b1[..p]);
    let mut acc = [[0.0f64; 4]; 4];
    let full = p - p % 4;
    let mut q = 0;
    while q < full {
        for l in 0..4 {
            let (x0, x1, y0, y1) = (a0[q + l], a1[q + l], b0[q + l], b1[q + l]);
            acc[0][l] = x0.mul_add(y0, acc[0][l]);
            acc[1][l] = x0.mul_add(y1, acc[1][l]);
            acc[2][l] = x1.mul_add(y0, acc[2][l]);
            acc[3][l] = x1.mul_add(y1, acc[3][l]);
        }
        q += 4;
    }
    let mut out = acc.map(|v| (v[0] + v[2]) + (v[1] + v[3]));
    for q in full..p {
        out[0] = a0[q].mul_add(b0[q], out[0]);
        out[1] = a0[q].mul_add(b1[q], out[1]);
        out[2] = a1[q].mul_add(b0[q], out[2]);
        out[3] = a1[q].mul_add(b1[q], out[3]);
    }
    out
}

/// `dst (m × n, row stride ld) −= a (m × p) · bᵀ (p × n)`, `a` and `b` row-major with row
/// stride `p`; 2 × 2 tiles of outputs share their loads.
#[inline]
fn sub_abt(dst: &mut [f64], ld: usize, a: &[f64], b: &[f64], m: usize, p: usize, n: usize) {
    let mut r = 0;
    while r + 2 <= m {
        let (a0, a1) = (&a[r * p..(r + 1) * p], &a[(r + 1) * p..(r + 2) * p]);
        let mut c = 0;
        while c + 2 <= n {
            let (b0, b1) = (&b[c * p..(c + 1) * p], &b[(c + 1) * p..(c + 2) * p]);
            let [d00, d01, d10, d11] = dot_2x2(a0, a1, b0, b1, p);
            dst[r * ld + c] -= d00;
            dst[r * ld + c + 1] -= d01;
            dst[(r + 1) * ld + c] -= d10;
            dst[(r + 1) * ld + c + 1] -= d11;
            c += 2;
        }
        if c < n {
            let bc = &b[c * p..(c + 1) * p];
            dst[r * ld + c] -= dot(a0, bc);
            dst[(r + 1) * ld + c] -= dot(a1, bc);
        }
        r += 2;
    }
    if r < m {
        let ar = &a[r * p..(r + 1) * p];
        for c in 0..n {
            dst[r * ld + c] -= dot(ar, &b[c * p..(c + 1) * p]);
        }
    }
}

/// [`sub_abt`] for fixed `p = P`, `n = N` and any number of rows: `b` stays in registers.
#[inline(always)]
fn sub_rows_abt<const P: usize, const N: usize>(
    dst: &mut [f64],
    ld: usize,
    a: &[f64],
    b: &[f64],
    rows: usize,
) {
    let b = &b[..N * P];
    for (r, ar) in a[..rows * P].chunks_exact(P).enumerate() {
        let d = &mut dst[r * ld..r * ld + N];
        for c in 0..N {
            let mut sum = 0.0;
            for q in 0..P {
                sum = ar[q].mul_add(b[c * P + q], sum);
            }
            d[c] -= sum;
        }
    }
}

/// [`sub_abt`] for fixed `p = P` and any `n`: the inner products unroll.
#[inline(always)]
fn sub_rows_abt_cols<const P: usize>(
    dst: &mut [f64],
    ld: usize,
    a: &[f64],
    b: &[f64],
    rows: usize,
    n: usize,
) {
    let b = &b[..n * P];
    for (r, ar) in a[..rows * P].chunks_exact(P).enumerate() {
        let d = &mut dst[r * ld..r * ld + n];
        for (dc, bc) in d.iter_mut().zip(b.chunks_exact(P)) {
            let mut sum = 0.0;
            for q in 0..P {
                sum = ar[q].mul_add(bc[q], sum);
            }
            *dc -= sum;
        }
    }
}

/// In-place dense `LLᵀ` of the row-major `n × n` lower triangle of `a` (row stride `ld`), with
/// `inv[j] = 1 / L_jj`; `Err(pivot)` on a non-positive (or non-finite) pivot. Inlined so that
/// a constant `n` unrolls.
#[inline(always)]
fn dense_llt(a: &mut [f64], ld: usize, inv: &mut [f64], n: usize) -> Result<(), usize> {
    let inv = &mut inv[..n];
    for j in 0..n {
        let from_j = &mut a[j * ld..];
        let d = from_j[j] - dot(&from_j[..j], &from_j[..j]);
        if !(d > 0.0) || !d.is_finite() {
            return Err(j);
        }
        let d = d.sqrt();
        let r = 1.0 / d;
        from_j[j] = d;
        inv[j] = r;
        let (row_j, rest) = from_j.split_at_mut(ld.min(from_j.len()));
        let lj = &row_j[..j];
        for i in 1..n - j {
            let row_i = &mut rest[(i - 1) * ld..(i - 1) * ld + j + 1];
            row_i[j] = (row_i[j] - dot(&row_i[..j], lj)) * r;
        }
    }
    Ok(())
}

/// `X ← X L⁻ᵀ` for the rows of `x` (row-major, `n` columns), the lower `n × n` factor `l`
/// (row stride `ld`) and its inverse diagonal `inv`.
#[inline(always)]
fn solve_lower_transposed_rows(l: &[f64], ld: usize, inv: &[f64], x: &mut [f64], n: usize) {
    let inv = &inv[..n];
    for row in x.chunks_exact_mut(n) {
        for c in 0..n {
            let v = row[c] - dot(&row[..c], &l[c * ld..c * ld + c]);
            row[c] = v * inv[c];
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
    let mut buffer = MemBuffer::try_new(req).map_err(|e| {
        LinearSolverError::Fatal(format!("cannot allocate the AMD workspace: {e:?}"))
    })?;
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

    /// The dense reference: faer's LLᵀ of the row-major `dense`.
    fn dense_reference(dense: &[f64], n: usize, rhs: &[f64]) -> Vec<f64> {
        let h = faer::Mat::<f64>::from_fn(n, n, |i, j| dense[i * n + j]);
        use faer::linalg::solvers::Solve;
        let llt = h.llt(faer::Side::Lower).unwrap();
        let mut x = rhs.to_vec();
        llt.solve_in_place(faer::MatMut::from_column_major_slice_mut(&mut x, n, 1));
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
            // Dense enough for wide supernodes.
            (vec![3; 60], 200, 6),
            ((0..50).map(|k| 1 + k % 6).collect::<Vec<_>>(), 150, 8),
        ] {
            let (pattern, values, dense) = random_spd(&sizes, extra, seed);
            let n = pattern.dim();
            let rhs: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin()).collect();
            let expected = dense_reference(&dense, n, &rhs);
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
    fn dense_factors_form_wide_supernodes() {
        let (pattern, _, _) = random_spd(&[3; 60], 200, 6);
        let chol = BlockCholesky::with_order(&pattern, block_amd(&pattern).unwrap());
        let widest = chol.sn.width.iter().copied().max().unwrap();
        assert!(
            widest > 2 * PANEL_BLOCK,
            "widest supernode {widest} columns"
        );
        // A chain in its natural order: only the last two blocks share a structure, too few
        // for a supernode.
        let (pattern, _, _) = random_spd(&[3; 20], 0, 9);
        let chol = BlockCholesky::with_order(&pattern, (0..20).collect());
        assert_eq!(chol.supernode_count(), 20);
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
            LinearSolverError::NotPositiveDefinite {
                pivot: Some(20),
                ..
            }
        ));
    }

    #[test]
    fn amd_on_the_block_graph_keeps_a_chain_fill_free() {
        let (pattern, _, _) = random_spd(&[4; 50], 0, 9);
        let chol = BlockCholesky::with_order(&pattern, block_amd(&pattern).unwrap());
        // A chain: every column has at most one row block below its diagonal.
        assert!(chol.s.rows.len() <= 49);
    }
}
