//! Elimination orderings for the Schur solvers: a maximal independent set of parameter blocks
//! (Ceres' `ComputeSchurOrdering`), or the user's groups.

use factorgraph::program::Program;
use factorgraph::ParameterBlockId;

use crate::SolveError;

/// Column-block indices (of `program`) to eliminate first, then the rest: the parameter order
/// a Schur program needs, and the number of eliminated blocks.
pub(crate) fn schur_ordering(
    program: &Program,
    groups: Option<&[Vec<ParameterBlockId>]>,
) -> Result<(Vec<ParameterBlockId>, usize), SolveError> {
    let blocks = program.blocks();
    let n = blocks.len();
    let mut eliminate = vec![false; n];
    match groups {
        Some(groups) => {
            let first = groups.first().map(|g| g.as_slice()).unwrap_or(&[]);
            let index: std::collections::HashMap<ParameterBlockId, usize> =
                blocks.iter().enumerate().map(|(k, b)| (b.id, k)).collect();
            for id in first {
                if let Some(&k) = index.get(id) {
                    eliminate[k] = true;
                }
            }
            for r in program.residuals() {
                let count = r
                    .parameters
                    .iter()
                    .filter_map(|p| p.column)
                    .filter(|&c| eliminate[c])
                    .count();
                if count > 1 {
                    return Err(SolveError::InvalidOption(format!(
                        "the first elimination group is not an independent set: residual block {:?} touches {count} of its blocks",
                        r.id
                    )));
                }
            }
        }
        None => {
            // Greedy maximal independent set, lowest degree first (ties: larger blocks first, then
            // order), as Ceres does.
            let mut neighbours: Vec<Vec<usize>> = vec![Vec::new(); n];
            for r in program.residuals() {
                let cols: Vec<usize> = r.parameters.iter().filter_map(|p| p.column).collect();
                for &a in &cols {
                    for &b in &cols {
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
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by_key(|&k| {
                (
                    neighbours[k].len(),
                    std::cmp::Reverse(blocks[k].tangent_size),
                    k,
                )
            });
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
            .map(|(b, _)| b.id),
    );
    let num_e = ordered.len();
    ordered.extend(
        blocks
            .iter()
            .zip(&eliminate)
            .filter(|(_, &e)| !e)
            .map(|(b, _)| b.id),
    );
    Ok((ordered, num_e))
}
