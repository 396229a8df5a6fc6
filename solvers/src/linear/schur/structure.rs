//! Layout of the Schur complement: chunks of rows per eliminated block, the f-blocks each chunk
//! touches, and the block pattern of the reduced system.

use std::ops::Range;

use factorgraph::program::BlockStructure;

use crate::linear::block_csc::SymmetricBlockPattern;
use crate::linear::LinearSolverError;

/// The rows of one eliminated block (an "e-block", e.g. a point) and the f-blocks they touch.
#[derive(Debug, Clone)]
pub(crate) struct Chunk {
    /// Column block of the e-block.
    pub e_block: usize,
    /// Its row blocks (contiguous).
    pub rows: Range<usize>,
    /// Range into [`SchurStructure::chunk_f`]: the sorted f-blocks (in S numbering) it touches.
    pub f: Range<usize>,
}

/// A row block of a chunk, compactly: where its e-cell and right-hand side are, and its f-cells
/// (the kernels stream these instead of chasing each row's cell list). 32-bit indices (20 bytes
/// a row, with [`ChunkCell`]'s 12 a cell): Jacobians of up to 2³² values (32 GB).
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChunkRow {
    /// Offset of the e-cell's values (`m × e`, row-major).
    pub e_offset: u32,
    /// Scalar row of the row block (into `b`).
    pub position: u32,
    /// Number of scalar rows `m`.
    pub size: u32,
    /// Range into [`SchurStructure::chunk_cells`]: the row's f-cells.
    pub cells: (u32, u32),
}

/// An f-cell of a chunk row.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChunkCell {
    /// Offset of the cell's values (`m × size_f`, row-major).
    pub offset: u32,
    /// Scalar position of the f-block in S (into `x_f`, the reduced right-hand side).
    pub position: u32,
    /// Index of the f-block in its chunk's f-block list.
    pub local: u32,
}

/// The structure of `S = H_ff − H_fe H_ee⁻¹ H_ef` for a Jacobian whose first `num_e_blocks`
/// column blocks are eliminated and whose rows are sorted by their e-block.
#[derive(Debug, Clone)]
pub(crate) struct SchurStructure {
    /// Number of eliminated column blocks (columns `0..num_e_blocks`).
    pub num_e_blocks: usize,
    /// Scalar column where the f part starts.
    pub e_end: usize,
    /// One chunk per e-block, in column order.
    pub chunks: Vec<Chunk>,
    /// Flat per-chunk f-block lists.
    pub chunk_f: Vec<usize>,
    /// Row blocks without an e-block (they only add `FᵀF`).
    pub extra_rows: Range<usize>,
    /// Pattern of S over the f-blocks.
    pub pattern: SymmetricBlockPattern,
    /// Offsets of each chunk's `e × e` block in the per-chunk storage.
    pub e_offsets: Vec<usize>,
    /// Largest e-block size, f-block size, chunk f-count.
    pub max_e: usize,
    /// Largest Σ f sizes of a chunk.
    pub max_chunk_f_width: usize,
    /// The common size of all e-blocks, if they share one.
    pub uniform_e: Option<usize>,
    /// The common size of all f-blocks, if they share one.
    pub uniform_f: Option<usize>,
    /// Per row block of the chunks (`0..extra_rows.start`), its compact layout.
    pub chunk_rows: Vec<ChunkRow>,
    /// The f-cells of the chunk rows, row after row.
    pub chunk_cells: Vec<ChunkCell>,
    /// Per chunk, where its entries start in [`Self::chunk_pairs`] (empty when not
    /// precomputed).
    pub chunk_pair_starts: Vec<usize>,
    /// For a chunk with f-blocks `fs`, at `start + a(a+1)/2 + b` for `b ≤ a`: the offset of S
    /// block `(fs[a], fs[b])` in [`Self::pattern`]'s block storage. Looked up once per
    /// structure instead of once per chunk and solve; left empty when there would be more than
    /// [`MAX_CHUNK_PAIRS`] entries (long tracks in large bundle adjustment).
    pub chunk_pairs: Vec<usize>,
}

/// At most this many precomputed S-block offsets (8 bytes each) in
/// [`SchurStructure::chunk_pairs`].
pub(crate) const MAX_CHUNK_PAIRS: usize = 1 << 21;

/// Appends `f` to a neighbour list that may hold duplicates, deduplicating it whenever it has
/// doubled since the last time (`distinct`: its length then). A pair of cameras sharing many
/// points would otherwise be pushed once per point: 5.8 M entries (47 MB) for 14 k distinct
/// camera pairs at a million observations.
fn push_neighbour(list: &mut Vec<usize>, distinct: &mut usize, f: usize) {
    list.push(f);
    if list.len() >= 2 * *distinct + 16 {
        list.sort_unstable();
        list.dedup();
        *distinct = list.len();
    }
}

impl SchurStructure {
    /// Builds the chunks; fails if a row has two e-blocks or the rows are not grouped.
    pub fn new(j: &BlockStructure, num_e_blocks: usize) -> Result<Self, LinearSolverError> {
        let e_end = j
            .cols
            .get(num_e_blocks)
            .map_or(j.num_cols(), |c| c.position);
        let f_sizes: Vec<usize> = j.cols[num_e_blocks..].iter().map(|c| c.size).collect();
        let nf = f_sizes.len();
        let mut chunks: Vec<Chunk> = Vec::new();
        let mut chunk_f: Vec<usize> = Vec::new();
        let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); nf];
        // Per f-block, the length of its neighbour list when it was last deduplicated.
        let mut distinct = vec![0usize; nf];
        let mut row = 0;
        let num_rows = j.rows.len();
        // Chunks.
        while row < num_rows {
            let e_cells: Vec<usize> = j.rows[row]
                .cells
                .iter()
                .filter(|c| c.col < num_e_blocks)
                .map(|c| c.col)
                .collect();
            let e = match e_cells.as_slice() {
                [] => break,
                [e] => *e,
                _ => {
                    return Err(LinearSolverError::Fatal(format!(
                        "residual row block {row} touches {} eliminated blocks; the elimination set must be independent",
                        e_cells.len()
                    )))
                }
            };
            if chunks.last().is_some_and(|c| c.e_block >= e) {
                return Err(LinearSolverError::Fatal(
                    "rows are not grouped by eliminated block (internal ordering error)".into(),
                ));
            }
            let start = row;
            let f_start = chunk_f.len();
            while row < num_rows {
                let r = &j.rows[row];
                let mut this_e = None;
                for c in &r.cells {
                    if c.col < num_e_blocks {
                        if this_e.is_some() {
                            return Err(LinearSolverError::Fatal(format!(
                                "residual row block {row} touches more than one eliminated block"
                            )));
                        }
                        this_e = Some(c.col);
                    }
                }
                if this_e != Some(e) {
                    break;
                }
                for c in &r.cells {
                    if c.col >= num_e_blocks {
                        chunk_f.push(c.col - num_e_blocks);
                    }
                }
                row += 1;
            }
            chunk_f[f_start..].sort_unstable();
            let mut end = f_start;
            for k in f_start..chunk_f.len() {
                if k == f_start || chunk_f[k] != chunk_f[end - 1] {
                    chunk_f[end] = chunk_f[k];
                    end += 1;
                }
            }
            chunk_f.truncate(end);
            let fs = &chunk_f[f_start..end];
            for (a, &fa) in fs.iter().enumerate() {
                for &fb in &fs[..a] {
                    push_neighbour(&mut neighbours[fb], &mut distinct[fb], fa);
                }
            }
            chunks.push(Chunk {
                e_block: e,
                rows: start..row,
                f: f_start..end,
            });
        }
        let extra_start = row;
        for (k, r) in j.rows[extra_start..].iter().enumerate() {
            let mut fs: Vec<usize> = Vec::with_capacity(r.cells.len());
            for c in &r.cells {
                if c.col < num_e_blocks {
                    return Err(LinearSolverError::Fatal(format!(
                        "residual row block {} is not grouped with its eliminated block",
                        extra_start + k
                    )));
                }
                fs.push(c.col - num_e_blocks);
            }
            fs.sort_unstable();
            for (a, &fa) in fs.iter().enumerate() {
                for &fb in &fs[..a] {
                    if fb != fa {
                        push_neighbour(&mut neighbours[fb], &mut distinct[fb], fa);
                    }
                }
            }
        }
        if chunks.len() != num_e_blocks {
            return Err(LinearSolverError::Fatal(format!(
                "{} of {} eliminated blocks have residuals grouped with them",
                chunks.len(),
                num_e_blocks
            )));
        }
        chunk_f.shrink_to_fit();
        let pattern = SymmetricBlockPattern::new(&f_sizes, neighbours);
        let mut e_offsets = Vec::with_capacity(chunks.len() + 1);
        let mut acc = 0;
        let mut max_e = 0;
        let mut max_chunk_f_width = 0;
        for c in &chunks {
            e_offsets.push(acc);
            let e = j.cols[c.e_block].size;
            max_e = max_e.max(e);
            acc += e * e;
            let width: usize = chunk_f[c.f.clone()].iter().map(|&f| f_sizes[f]).sum();
            max_chunk_f_width = max_chunk_f_width.max(width);
        }
        e_offsets.push(acc);
        let uniform = |mut sizes: std::vec::IntoIter<usize>| -> Option<usize> {
            let first = sizes.next()?;
            sizes.all(|s| s == first).then_some(first)
        };
        let uniform_e = uniform(
            chunks
                .iter()
                .map(|c| j.cols[c.e_block].size)
                .collect::<Vec<_>>()
                .into_iter(),
        );
        let uniform_f = uniform(f_sizes.clone().into_iter());
        let too_large = || {
            LinearSolverError::Fatal("the reduced system is too large for 32-bit indices".into())
        };
        let mut chunk_rows = Vec::with_capacity(extra_start);
        let mut chunk_cells = Vec::with_capacity(
            j.rows[..extra_start]
                .iter()
                .map(|r| r.cells.len().saturating_sub(1))
                .sum(),
        );
        for c in &chunks {
            let fs = &chunk_f[c.f.clone()];
            for r in &j.rows[c.rows.clone()] {
                let start = u32::try_from(chunk_cells.len()).map_err(|_| too_large())?;
                let mut e_offset = 0;
                for cell in &r.cells {
                    if cell.col < num_e_blocks {
                        e_offset = cell.offset;
                        continue;
                    }
                    let f = cell.col - num_e_blocks;
                    let local = fs.binary_search(&f).map_err(|_| {
                        LinearSolverError::Fatal("chunk f-block list incomplete".into())
                    })?;
                    chunk_cells.push(ChunkCell {
                        offset: u32::try_from(cell.offset).map_err(|_| too_large())?,
                        position: u32::try_from(pattern.positions[f]).map_err(|_| too_large())?,
                        local: u32::try_from(local).map_err(|_| too_large())?,
                    });
                }
                let end = u32::try_from(chunk_cells.len()).map_err(|_| too_large())?;
                chunk_rows.push(ChunkRow {
                    e_offset: u32::try_from(e_offset).map_err(|_| too_large())?,
                    position: u32::try_from(r.block.position).map_err(|_| too_large())?,
                    size: u32::try_from(r.block.size).map_err(|_| too_large())?,
                    cells: (start, end),
                });
            }
        }
        let total_pairs: usize = chunks.iter().map(|c| c.f.len() * (c.f.len() + 1) / 2).sum();
        let (mut chunk_pair_starts, mut chunk_pairs) = (Vec::new(), Vec::new());
        if total_pairs <= MAX_CHUNK_PAIRS {
            chunk_pair_starts.reserve(chunks.len());
            chunk_pairs.reserve(total_pairs);
            for c in &chunks {
                chunk_pair_starts.push(chunk_pairs.len());
                let fs = &chunk_f[c.f.clone()];
                for (a, &fa) in fs.iter().enumerate() {
                    for &fb in &fs[..=a] {
                        let offset = pattern.block_offset(fa, fb).ok_or_else(|| {
                            LinearSolverError::Fatal("chunk pair missing from the S pattern".into())
                        })?;
                        chunk_pairs.push(offset);
                    }
                }
            }
        }
        Ok(Self {
            chunk_pair_starts,
            chunk_pairs,
            chunk_rows,
            chunk_cells,
            uniform_e,
            uniform_f,
            num_e_blocks,
            e_end,
            chunks,
            chunk_f,
            extra_rows: extra_start..num_rows,
            pattern,
            e_offsets,
            max_e,
            max_chunk_f_width,
        })
    }

    /// Splits the chunks into `groups` contiguous ranges of similar work.
    pub fn partition(&self, groups: usize) -> Vec<Range<usize>> {
        let weights: Vec<usize> = self
            .chunks
            .iter()
            .map(|c| {
                let nf = c.f.len();
                c.rows.len() + nf * nf
            })
            .collect();
        let total: usize = weights.iter().sum();
        let groups = groups.max(1);
        let mut out = Vec::with_capacity(groups);
        let mut start = 0;
        let mut acc = 0;
        for (k, w) in weights.iter().enumerate() {
            acc += w;
            if acc * groups >= total * (out.len() + 1) && out.len() + 1 < groups {
                out.push(start..k + 1);
                start = k + 1;
            }
        }
        out.push(start..self.chunks.len());
        while out.len() < groups {
            out.push(self.chunks.len()..self.chunks.len());
        }
        out
    }
}
