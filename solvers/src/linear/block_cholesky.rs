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
    /// Per entry of `rows`: the row of that block inside its column's panel.
    row_offset: Vec<usize>,
    /// Block sizes in elimination order.
    sizes: Vec<usize>,
    /// Offset of column `k`'s panel in the value storage, and its height (rows).
    panel_start: Vec<usize>,
    panel_height: Vec<usize>,
    /// Length of the value storage.
    len: usize,
    /// Multiply-adds of one numeric factorisation (for comparing orderings).
    flops: f64,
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
        let mut row_offset = vec![0usize; rows.len()];
        let mut panel_start = Vec::with_capacity(nb);
        let mut panel_height = Vec::with_capacity(nb);
        let mut len = 0;
        let mut flops = 0.0;
        for k in 0..nb {
            let mut h = sizes[k];
            for t in row_start[k]..row_start[k + 1] {
                row_offset[t] = h;
                h += sizes[rows[t]];
            }
            panel_start.push(len);
            panel_height.push(h);
            len += h * sizes[k];
            let below = (h - sizes[k]) as f64;
            flops += (sizes[k] as f64) * below * below / 2.0 + below * (sizes[k] as f64);
        }
        Self {
            perm,
            inv,
            row_start,
            rows,
            row_offset,
            sizes,
            panel_start,
            panel_height,
            len,
            flops,
        }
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
    /// The numeric phase's updates, grouped by target column:
    /// `updates[update_start[j]..update_start[j + 1]]` update column `j`.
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
}

/// One step of the left-looking numeric phase, `L[dst..] −= L[a..] · L[b..]ᵀ`: `rows` scalar
/// rows of column `k`'s panel (width `s_k`, from the row of block `i`) times the `s_j` rows of
/// `L_jk`, subtracted from the matching rows of column `j`'s panel (width `s_j`). Rows of
/// consecutive row blocks that are consecutive in both panels form one update.
#[derive(Debug, Clone, Copy)]
struct Update {
    dst: usize,
    a: usize,
    b: usize,
    rows: u32,
    /// `s_k`, the width of the source panel.
    width: u32,
}

/// The updates of the left-looking factorisation of `s`, grouped by target column (Liu's
/// linked lists run once here, at symbolic time, instead of in every numeric factorisation).
fn plan_updates(s: &Structure) -> (Vec<Update>, Vec<usize>) {
    let nb = s.sizes.len();
    let mut rel = vec![0usize; nb];
    let mut head = vec![NONE; nb];
    let mut next = vec![NONE; nb];
    let mut cursor = vec![0usize; nb];
    let mut updates = Vec::new();
    let mut update_start = Vec::with_capacity(nb + 1);
    update_start.push(0);
    for j in 0..nb {
        let sj = s.sizes[j];
        for t in s.row_start[j]..s.row_start[j + 1] {
            rel[s.rows[t]] = s.row_offset[t];
        }
        rel[j] = 0;
        let pj = s.panel_start[j];
        let mut k = head[j];
        while k != NONE {
            let next_k = next[k];
            let sk = s.sizes[k];
            let t0 = cursor[k];
            let end = s.row_start[k + 1];
            let pk = s.panel_start[k];
            let b = pk + s.row_offset[t0] * sk;
            let mut t = t0;
            while t < end {
                // Extend the run while the next row block follows in both panels.
                let mut u = t + 1;
                while u < end
                    && s.row_offset[u] == s.row_offset[u - 1] + s.sizes[s.rows[u - 1]]
                    && rel[s.rows[u]] == rel[s.rows[u - 1]] + s.sizes[s.rows[u - 1]]
                {
                    u += 1;
                }
                let rows = s.row_offset[u - 1] + s.sizes[s.rows[u - 1]] - s.row_offset[t];
                updates.push(Update {
                    dst: pj + rel[s.rows[t]] * sj,
                    a: pk + s.row_offset[t] * sk,
                    b,
                    rows: rows as u32,
                    width: sk as u32,
                });
                t = u;
            }
            if t0 + 1 < end {
                cursor[k] = t0 + 1;
                let r = s.rows[t0 + 1];
                next[k] = head[r];
                head[r] = k;
            }
            k = next_k;
        }
        update_start.push(updates.len());
        let t0 = s.row_start[j];
        if t0 < s.row_start[j + 1] {
            cursor[j] = t0;
            let r = s.rows[t0];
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
        let nb = s.sizes.len();
        let mut positions = Vec::with_capacity(nb);
        let mut p = 0;
        for &size in &s.sizes {
            positions.push(p);
            p += size;
        }
        let old_positions: Vec<usize> = s.perm.iter().map(|&b| pattern.positions[b]).collect();
        // Scatter map: walk the CSC layout of `pattern` (per block column J, per scalar column
        // jj: the diagonal block's rows jj.., then each neighbour block's rows).
        let find = |col: usize, row_block: usize| -> usize {
            let r = &s.rows[s.row_start[col]..s.row_start[col + 1]];
            // The block is in the factor's structure (A's pattern ⊆ L's).
            let t = r.binary_search(&row_block).unwrap_or(0);
            s.row_offset[s.row_start[col] + t]
        };
        let mut scatter = Vec::with_capacity(pattern.nnz());
        for (jb, &sj) in pattern.sizes.iter().enumerate() {
            let b = s.inv[jb];
            let pb = s.panel_start[b];
            let offsets: Vec<(usize, usize, bool)> = pattern.neighbours[jb]
                .iter()
                .map(|&ib| {
                    let a = s.inv[ib];
                    if a > b {
                        (ib, find(b, a), false)
                    } else {
                        (ib, find(a, b), true)
                    }
                })
                .collect();
            for jj in 0..sj {
                for ii in jj..sj {
                    scatter.push(pb + ii * sj + jj);
                }
                for &(ib, off, transposed) in &offsets {
                    let si = pattern.sizes[ib];
                    for ii in 0..si {
                        if transposed {
                            // Entry (I ii, J jj) lives in column I's panel at row (J, jj), col ii.
                            let a = s.inv[ib];
                            scatter.push(s.panel_start[a] + (off + jj) * si + ii);
                        } else {
                            scatter.push(pb + (off + ii) * sj + jj);
                        }
                    }
                }
            }
        }
        let (updates, update_start) = plan_updates(&s);
        let uniform = match s.sizes.first() {
            Some(&b) if [3, 4, 6].contains(&b) && s.sizes.iter().all(|&x| x == b) => Some(b),
            _ => None,
        };
        Self {
            values: vec![0.0; s.len],
            scatter,
            updates,
            update_start,
            uniform,
            positions,
            old_positions,
            inv_diag: vec![0.0; p],
            permuted: vec![0.0; p],
            s,
        }
    }

    /// Whether the factor is dense enough for supernodal kernels to win: more than 40
    /// multiply-adds per stored entry (faer's own simplicial/supernodal threshold).
    pub fn is_dense(&self) -> bool {
        self.s.flops > 40.0 * self.s.len as f64
    }

    /// Scalar non-zeros of `L` (the panels).
    #[cfg(test)]
    pub fn factor_len(&self) -> usize {
        self.s.len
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

    /// The left-looking numeric phase over the planned updates; `S` is the uniform block size
    /// (fixed-size kernels), 0 for mixed sizes (generic kernels).
    #[inline(always)]
    fn factorize_with<const S: usize>(&mut self) -> Result<(), LinearSolverError> {
        let s = &self.s;
        let l = &mut self.values;
        for j in 0..s.sizes.len() {
            let sj = if S == 0 { s.sizes[j] } else { S };
            let pj = s.panel_start[j];
            // Sources (columns k < j) lie before column j's panel.
            let (left, right) = l.split_at_mut(pj);
            for u in &self.updates[self.update_start[j]..self.update_start[j + 1]] {
                let (rows, sk) = (u.rows as usize, u.width as usize);
                let dst = &mut right[u.dst - pj..u.dst - pj + rows * sj];
                let (a, b) = (&left[u.a..u.a + rows * sk], &left[u.b..u.b + sj * sk]);
                if S == 0 {
                    sub_abt(dst, a, b, rows, sk, sj);
                } else {
                    sub_rows_abt::<S, S>(dst, a, b, rows);
                }
            }
            let h = s.panel_height[j];
            let panel = &mut right[..h * sj];
            let (diag, below) = panel.split_at_mut(sj * sj);
            let p = self.positions[j];
            let inv = &mut self.inv_diag[p..p + sj];
            dense_llt(diag, inv, sj).map_err(|c| LinearSolverError::NotPositiveDefinite {
                solver: "block sparse Cholesky",
                pivot: Some(p + c),
            })?;
            solve_lower_transposed_rows(diag, inv, below, sj);
        }
        Ok(())
    }

    fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let s = &self.s;
        let nb = s.sizes.len();
        let y = &mut self.permuted;
        for k in 0..nb {
            let (p, q, sk) = (self.positions[k], self.old_positions[k], s.sizes[k]);
            y[p..p + sk].copy_from_slice(&rhs[q..q + sk]);
        }
        let l = &self.values;
        let inv_diag = &self.inv_diag;
        // Forward: L y = b.
        for k in 0..nb {
            let sk = s.sizes[k];
            let pk = s.panel_start[k];
            let p = self.positions[k];
            let diag = &l[pk..pk + sk * sk];
            for r in 0..sk {
                let mut v = y[p + r];
                for c in 0..r {
                    v -= diag[r * sk + c] * y[p + c];
                }
                y[p + r] = v * inv_diag[p + r];
            }
            let (done, rest) = y.split_at_mut(p + sk);
            let yk = &done[p..p + sk];
            for t in s.row_start[k]..s.row_start[k + 1] {
                let i = s.rows[t];
                let si = s.sizes[i];
                let blk = &l[pk + s.row_offset[t] * sk..pk + (s.row_offset[t] + si) * sk];
                let yi = &mut rest[self.positions[i] - p - sk..self.positions[i] - p - sk + si];
                for (r, yr) in yi.iter_mut().enumerate() {
                    let row = &blk[r * sk..(r + 1) * sk];
                    *yr -= row.iter().zip(yk).map(|(a, b)| a * b).sum::<f64>();
                }
            }
        }
        // Backward: Lᵀ x = y.
        for k in (0..nb).rev() {
            let sk = s.sizes[k];
            let pk = s.panel_start[k];
            let p = self.positions[k];
            let (head, rest) = y.split_at_mut(p + sk);
            let yk = &mut head[p..p + sk];
            for t in s.row_start[k]..s.row_start[k + 1] {
                let i = s.rows[t];
                let si = s.sizes[i];
                let blk = &l[pk + s.row_offset[t] * sk..pk + (s.row_offset[t] + si) * sk];
                let yi = &rest[self.positions[i] - p - sk..self.positions[i] - p - sk + si];
                for (r, yr) in yi.iter().enumerate() {
                    for c in 0..sk {
                        yk[c] -= blk[r * sk + c] * yr;
                    }
                }
            }
            let diag = &l[pk..pk + sk * sk];
            for r in (0..sk).rev() {
                let mut v = yk[r];
                for c in r + 1..sk {
                    v -= diag[c * sk + r] * yk[c];
                }
                yk[r] = v * inv_diag[p + r];
            }
        }
        for k in 0..nb {
            let (p, q, sk) = (self.positions[k], self.old_positions[k], s.sizes[k]);
            rhs[q..q + sk].copy_from_slice(&y[p..p + sk]);
        }
    }
}

/// Largest block size of the block factorisation.
const MAX_BLOCK: usize = 6;

/// `dst (m × n) −= a (m × p) · bᵀ (p × n)`, all row-major.
#[inline]
fn sub_abt(dst: &mut [f64], a: &[f64], b: &[f64], m: usize, p: usize, n: usize) {
    for r in 0..m {
        let ar = &a[r * p..(r + 1) * p];
        for c in 0..n {
            let bc = &b[c * p..(c + 1) * p];
            dst[r * n + c] -= ar.iter().zip(bc).map(|(x, y)| x * y).sum::<f64>();
        }
    }
}

/// [`sub_abt`] for fixed `p = P`, `n = N` and any number of rows: `b` stays in registers.
#[inline(always)]
fn sub_rows_abt<const P: usize, const N: usize>(
    dst: &mut [f64],
    a: &[f64],
    b: &[f64],
    rows: usize,
) {
    let b = &b[..N * P];
    for (d, ar) in dst[..rows * N]
        .chunks_exact_mut(N)
        .zip(a[..rows * P].chunks_exact(P))
    {
        for c in 0..N {
            let mut sum = 0.0;
            for q in 0..P {
                sum = ar[q].mul_add(b[c * P + q], sum);
            }
            d[c] -= sum;
        }
    }
}

/// In-place dense `LLᵀ` of the row-major `n × n` lower triangle of `a`, with `inv[j] = 1 / L_jj`;
/// `Err(pivot)` on a non-positive (or non-finite) pivot. Inlined so that a constant `n` unrolls.
#[inline(always)]
fn dense_llt(a: &mut [f64], inv: &mut [f64], n: usize) -> Result<(), usize> {
    let a = &mut a[..n * n];
    let inv = &mut inv[..n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for q in 0..j {
            d -= a[j * n + q] * a[j * n + q];
        }
        if !(d > 0.0) || !d.is_finite() {
            return Err(j);
        }
        let d = d.sqrt();
        let r = 1.0 / d;
        a[j * n + j] = d;
        inv[j] = r;
        for i in j + 1..n {
            let mut v = a[i * n + j];
            for q in 0..j {
                v -= a[i * n + q] * a[j * n + q];
            }
            a[i * n + j] = v * r;
        }
    }
    Ok(())
}

/// `X ← X L⁻ᵀ` for the rows of `x` (row-major, `n` columns), the lower `n × n` factor `l` and
/// its inverse diagonal `inv`.
#[inline(always)]
fn solve_lower_transposed_rows(l: &[f64], inv: &[f64], x: &mut [f64], n: usize) {
    let l = &l[..n * n];
    let inv = &inv[..n];
    for row in x.chunks_exact_mut(n) {
        for c in 0..n {
            let mut v = row[c];
            for q in 0..c {
                v -= row[q] * l[c * n + q];
            }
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
        assert!(chol.factor_len() <= 50 * 16 + 49 * 16);
    }
}
