//! Nested-dissection fill-reducing ordering (George 1973) on a graph given by adjacency lists:
//! recursively split the graph by a level-structure vertex separator found from a
//! pseudo-peripheral node, order both halves first and the separator last.
//!
//! faer offers only AMD; on large, mesh-like graphs (long trajectories, big bundle-adjustment
//! camera graphs) nested dissection gives less fill and more parallelism in the factorisation.

/// Subgraphs at most this large are ordered by increasing degree.
const LEAF_SIZE: usize = 48;

/// Returns the elimination order: `order[k]` is the node eliminated k-th.
pub(crate) fn nested_dissection(adj: &[Vec<usize>]) -> Vec<usize> {
    let n = adj.len();
    let mut order = Vec::with_capacity(n);
    let mut label = vec![0u32; n]; // the current subgraph id of each node
    let mut level = vec![usize::MAX; n];
    let mut next_label = 1u32;
    // Explicit stack of (nodes, label); results are emitted in post-order (parts before separator).
    enum Task {
        Split(Vec<usize>, u32),
        Emit(Vec<usize>),
    }
    let all: Vec<usize> = (0..n).collect();
    let mut stack = vec![Task::Split(all, 0)];
    while let Some(task) = stack.pop() {
        let (nodes, id) = match task {
            Task::Emit(nodes) => {
                order.extend(nodes);
                continue;
            }
            Task::Split(nodes, id) => (nodes, id),
        };
        if nodes.len() <= LEAF_SIZE {
            let mut leaf = nodes;
            leaf.sort_by_key(|&v| adj[v].iter().filter(|&&u| label[u] == id).count());
            order.extend(leaf);
            continue;
        }
        // Pseudo-peripheral start node: BFS twice from the first node.
        let start = farthest(adj, &label, id, nodes[0], &mut level, &nodes);
        let start = farthest(adj, &label, id, start, &mut level, &nodes);
        let levels = bfs_levels(adj, &label, id, start, &mut level, &nodes);
        let reached: usize = levels.iter().map(|l| l.len()).sum();
        if reached < nodes.len() {
            // Disconnected: the reached component and the rest are independent.
            let mut in_component = std::collections::HashSet::with_capacity(reached);
            for l in &levels {
                in_component.extend(l.iter().copied());
            }
            let (a, b): (Vec<usize>, Vec<usize>) =
                nodes.iter().partition(|v| in_component.contains(v));
            let (la, lb) = (next_label, next_label + 1);
            next_label += 2;
            for &v in &a {
                label[v] = la;
            }
            for &v in &b {
                label[v] = lb;
            }
            stack.push(Task::Split(b, lb));
            stack.push(Task::Split(a, la));
            continue;
        }
        if levels.len() < 3 {
            // Too dense to split (a clique-like subgraph): order by degree.
            let mut leaf = nodes;
            leaf.sort_by_key(|&v| adj[v].len());
            order.extend(leaf);
            continue;
        }
        // The middle level by node count is the separator.
        let half = nodes.len() / 2;
        let mut acc = 0;
        let mut mid = 1;
        for (k, l) in levels.iter().enumerate() {
            acc += l.len();
            if acc >= half {
                mid = k.clamp(1, levels.len() - 2);
                break;
            }
        }
        // Separator: nodes of level `mid` adjacent to level mid + 1 (the others join part A).
        let mut separator = Vec::new();
        let mut part_a: Vec<usize> = levels[..mid].iter().flatten().copied().collect();
        let part_b: Vec<usize> = levels[mid + 1..].iter().flatten().copied().collect();
        for &v in &levels[mid] {
            if adj[v]
                .iter()
                .any(|&u| label[u] == id && level[u] == mid + 1)
            {
                separator.push(v);
            } else {
                part_a.push(v);
            }
        }
        let (la, lb, ls) = (next_label, next_label + 1, next_label + 2);
        next_label += 3;
        for &v in &part_a {
            label[v] = la;
        }
        for &v in &part_b {
            label[v] = lb;
        }
        for &v in &separator {
            label[v] = ls;
        }
        stack.push(Task::Emit(separator));
        stack.push(Task::Split(part_b, lb));
        stack.push(Task::Split(part_a, la));
    }
    order
}

/// BFS level structure from `start` within the subgraph `id`; sets `level` for reached nodes.
fn bfs_levels(
    adj: &[Vec<usize>],
    label: &[u32],
    id: u32,
    start: usize,
    level: &mut [usize],
    nodes: &[usize],
) -> Vec<Vec<usize>> {
    for &v in nodes {
        level[v] = usize::MAX;
    }
    let mut levels = vec![vec![start]];
    level[start] = 0;
    loop {
        let depth = levels.len();
        let mut next = Vec::new();
        for &v in &levels[depth - 1] {
            for &u in &adj[v] {
                if label[u] == id && level[u] == usize::MAX {
                    level[u] = depth;
                    next.push(u);
                }
            }
        }
        if next.is_empty() {
            return levels;
        }
        levels.push(next);
    }
}

/// A node of minimal degree in the last BFS level from `start`.
fn farthest(
    adj: &[Vec<usize>],
    label: &[u32],
    id: u32,
    start: usize,
    level: &mut [usize],
    nodes: &[usize],
) -> usize {
    let levels = bfs_levels(adj, label, id, start, level, nodes);
    levels
        .last()
        .and_then(|l| l.iter().copied().min_by_key(|&v| adj[v].len()))
        .unwrap_or(start)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(w: usize, h: usize) -> Vec<Vec<usize>> {
        let mut adj = vec![Vec::new(); w * h];
        for y in 0..h {
            for x in 0..w {
                let v = y * w + x;
                if x + 1 < w {
                    adj[v].push(v + 1);
                    adj[v + 1].push(v);
                }
                if y + 1 < h {
                    adj[v].push(v + w);
                    adj[v + w].push(v);
                }
            }
        }
        adj
    }

    #[test]
    fn order_is_a_permutation_including_disconnected_graphs() {
        let mut adj = grid(30, 20);
        adj.extend(vec![Vec::new(); 7]); // isolated nodes
        let order = nested_dissection(&adj);
        let mut seen = vec![false; adj.len()];
        for &v in &order {
            assert!(!seen[v]);
            seen[v] = true;
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn grid_separator_is_eliminated_last() {
        let adj = grid(40, 40);
        let order = nested_dissection(&adj);
        // The last nodes form a separator: removing them disconnects the grid.
        let sep: std::collections::HashSet<usize> =
            order[order.len() - 40..].iter().copied().collect();
        let start = (0..adj.len()).find(|v| !sep.contains(v)).unwrap_or(0);
        let mut seen = vec![false; adj.len()];
        let mut queue = vec![start];
        seen[start] = true;
        let mut count = 1;
        while let Some(v) = queue.pop() {
            for &u in &adj[v] {
                if !seen[u] && !sep.contains(&u) {
                    seen[u] = true;
                    count += 1;
                    queue.push(u);
                }
            }
        }
        assert!(
            count < adj.len() - sep.len(),
            "the top separator must split the grid"
        );
    }
}
