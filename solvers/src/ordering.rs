//! Elimination orderings for the Schur solvers: a maximal independent set of parameter blocks
//! (Ceres' `ComputeSchurOrdering`), or the user's groups.

use factorgraph::{ParameterBlockId, Problem, ResidualBlockId};

use crate::SolveError;

/// The variable blocks with the eliminated ones first (the parameter order a Schur program
/// needs) and the number of eliminated blocks.
pub(crate) fn schur_ordering(
    problem: &Problem,
    groups: Option<&[Vec<ParameterBlockId>]>,
) -> Result<(Vec<ParameterBlockId>, usize), SolveError> {
    let blocks = problem.variable_parameter_blocks();
    let n = blocks.len();
    // Column of each variable block, indexed by the block's slot (ids are checked by the
    // problem; a slot holds one live block at a time).
    let slots = blocks.iter().map(|b| b.index() + 1).max().unwrap_or(0);
    let mut column_by_slot = vec![usize::MAX; slots];
    for (k, id) in blocks.iter().enumerate() {
        column_by_slot[id.index()] = k;
    }
    let column_of = |id: &ParameterBlockId| -> Option<usize> {
        match column_by_slot.get(id.index()) {
            Some(&c) if c != usize::MAX && blocks[c] == *id => Some(c),
            _ => None,
        }
    };
    // The variable columns of every residual block, flattened.
    let mut columns: Vec<usize> = Vec::new();
    let mut ranges: Vec<(ResidualBlockId, std::ops::Range<usize>)> = Vec::new();
    for rid in problem.residual_block_ids() {
        let start = columns.len();
        for b in problem.residual_block(rid)?.blocks {
            if let Some(c) = column_of(b) {
                columns.push(c);
            }
        }
        ranges.push((rid, start..columns.len()));
    }
    let mut eliminate = vec![false; n];
    match groups {
        Some(groups) => {
            let first = groups.first().map(|g| g.as_slice()).unwrap_or(&[]);
            for id in first {
                if let Some(k) = column_of(id) {
                    eliminate[k] = true;
                }
            }
            for (rid, range) in &ranges {
                let count = columns[range.clone()]
                    .iter()
                    .filter(|&&c| eliminate[c])
                    .count();
                if count > 1 {
                    return Err(SolveError::InvalidOption(format!(
                        "the first elimination group is not an independent set: residual block {rid:?} touches {count} of its blocks"
                    )));
                }
            }
        }
        None => {
            // Greedy maximal independent set, lowest degree first (ties: larger blocks first,
            // then order), as Ceres does.
            let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
            for (_, range) in &ranges {
                let cols = &columns[range.clone()];
                for &a in cols {
                    for &b in cols {
                        if a != b {
                            neighbours[a].push(b);
                        }
                    }
                }
            }
            for nb in &mut neighbours {
                nb.sort_unstable();
                nb.dedup();
            }
            let tangent: Vec<usize> = blocks
                .iter()
                .map(|b| problem.parameter_block_tangent_size(*b).unwrap_or(0))
                .collect();
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by_key(|&k| (neighbours[k].len(), std::cmp::Reverse(tangent[k]), k));
            let mut blocked = vec![false; n];
            for k in order {
                if !blocked[k] {
                    eliminate[k] = true;
                    for &nb in &neighbours[k] {
                        blocked[nb] = true;
                    }
                }
            }
        }
    }
    let mut ordered: Vec<ParameterBlockId> = Vec::with_capacity(n);
    ordered.extend(
        blocks
            .iter()
            .zip(&eliminate)
            .filter(|(_, &e)| e)
            .map(|(b, _)| *b),
    );
    let num_e = ordered.len();
    ordered.extend(
        blocks
            .iter()
            .zip(&eliminate)
            .filter(|(_, &e)| !e)
            .map(|(b, _)| *b),
    );
    Ok((ordered, num_e))
}
