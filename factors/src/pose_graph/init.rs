//! Initial values: from the file, by composing edges along a spanning tree (odometry), or by
//! chordal relaxation (rotations first, projected onto SO(n), then translations).

use std::collections::{BTreeMap, VecDeque};

use factorgraph::lie::{Se2, Se3};
use factorgraph::{CostFunction, Jacobians, Problem};
use nalgebra::{Matrix2, Matrix3, UnitQuaternion, Vector3};

use super::graph::{gauge_ids, Dimension, Pose, PoseGraph, PoseValues};
use super::isotropic::IsotropicWeights;
use super::linalg::project_to_so3;
use super::PoseGraphError;

/// How the initial values are obtained (the pose-graph runner's `--init file|odometry|chordal`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Initialization {
    /// The file's vertex values.
    #[default]
    File,
    /// Compose edges along a spanning tree that prefers odometry edges.
    Odometry,
    /// Chordal relaxation (GTSAM's `InitializePose3`, LAGO-like in 2-D).
    Chordal,
}

/// The file's values, if every node of the graph has a vertex.
pub fn values_from_file(graph: &PoseGraph) -> Option<PoseValues> {
    let values: PoseValues = graph.vertices.iter().map(|v| (v.id, v.pose)).collect();
    graph
        .node_ids()
        .iter()
        .all(|id| values.contains_key(id))
        .then_some(values)
}

/// The planar pose of a value (the identity for a spatial one; graphs are checked to have one
/// dimension before values are composed).
fn to_se2(p: &Pose) -> Se2 {
    match p {
        Pose::Se2(p) => *p,
        Pose::Se3(_) => Se2::identity(),
    }
}

/// The spatial pose of a value (the identity for a planar one).
fn to_se3(p: &Pose) -> Se3 {
    match p {
        Pose::Se3(p) => *p,
        Pose::Se2(_) => Se3::identity(),
    }
}

/// `T_j = T_i · T_ij` (`forward`) or `T_i = T_j · T_ij⁻¹`.
fn compose(base: &Pose, measurement: &Pose, forward: bool) -> Pose {
    match base {
        Pose::Se2(b) => {
            let m = to_se2(measurement);
            let m = if forward { m } else { m.inverse() };
            Pose::Se2(b.compose(&m))
        }
        Pose::Se3(b) => {
            let m = to_se3(measurement);
            let m = if forward { m } else { m.inverse() };
            Pose::Se3(b.compose(&m))
        }
    }
}

/// The anchors: the gauge nodes with their file values (identity when the file has none;
/// then only the first gauge node is anchored).
fn anchors(graph: &PoseGraph, dimension: Dimension) -> Vec<(usize, Pose)> {
    let file: BTreeMap<usize, Pose> = graph.vertices.iter().map(|v| (v.id, v.pose)).collect();
    let gauge = gauge_ids(graph);
    if gauge.iter().all(|id| file.contains_key(id)) {
        gauge.iter().map(|id| (*id, file[id])).collect()
    } else {
        gauge
            .first()
            .map(|&id| (id, Pose::identity(dimension)))
            .into_iter()
            .collect()
    }
}

/// Composes edges along a spanning tree rooted at the gauge node: a 0-1 breadth-first search
/// in which odometry edges (`|i − j| = 1`) cost nothing and other edges one, so the tree uses
/// as few loop closures as possible. Disconnected components are rooted at the identity.
pub fn odometry_initialization(graph: &PoseGraph) -> Result<PoseValues, PoseGraphError> {
    let dimension = graph.dimension()?.ok_or(PoseGraphError::EmptyGraph)?;
    let nodes = graph.node_ids();
    let index = |id: usize| nodes.binary_search(&id).unwrap_or(0);
    let mut adjacency: Vec<Vec<(usize, usize, bool)>> = vec![Vec::new(); nodes.len()];
    for (k, e) in graph.edges.iter().enumerate() {
        adjacency[index(e.from)].push((index(e.to), k, true));
        adjacency[index(e.to)].push((index(e.from), k, false));
    }
    let mut value: Vec<Option<Pose>> = vec![None; nodes.len()];
    let mut dist = vec![usize::MAX; nodes.len()];
    let mut finalized = vec![false; nodes.len()];
    let mut parent: Vec<Option<(usize, usize, bool)>> = vec![None; nodes.len()];
    let roots: Vec<(usize, Pose)> = anchors(graph, dimension)
        .into_iter()
        .map(|(id, p)| (index(id), p))
        .chain(
            nodes
                .iter()
                .enumerate()
                .map(|(k, _)| (k, Pose::identity(dimension))),
        )
        .collect();
    for (root, root_pose) in roots {
        if finalized[root] {
            continue;
        }
        // 0-1 BFS for the tree; values in the order nodes are finalized (parents first).
        let mut deque = VecDeque::from([root]);
        dist[root] = 0;
        let mut order = Vec::new();
        while let Some(u) = deque.pop_front() {
            if finalized[u] {
                continue;
            }
            finalized[u] = true;
            order.push(u);
            for &(v, k, forward) in &adjacency[u] {
                let e = &graph.edges[k];
                let w = usize::from(e.from.abs_diff(e.to) != 1);
                if !finalized[v] && dist[u] + w < dist[v] {
                    dist[v] = dist[u] + w;
                    parent[v] = Some((u, k, forward));
                    if w == 0 {
                        deque.push_front(v);
                    } else {
                        deque.push_back(v);
                    }
                }
            }
        }
        for &u in &order {
            value[u] = Some(match parent[u] {
                None => root_pose,
                Some((p, k, forward)) => {
                    let base = value[p].unwrap_or(root_pose);
                    compose(&base, &graph.edges[k].measurement, forward)
                }
            });
        }
    }
    Ok(nodes
        .iter()
        .zip(value)
        .map(|(&id, v)| (id, v.unwrap_or(Pose::identity(dimension))))
        .collect())
}

/// `r = w·(x_j − A·x_i − b)` over two Euclidean blocks of size `n`.
struct LinearEdge {
    a: Vec<f64>,
    b: Vec<f64>,
    w: f64,
    sizes: [usize; 2],
}

impl CostFunction for LinearEdge {
    fn num_residuals(&self) -> usize {
        self.sizes[0]
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &self.sizes
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let n = self.sizes[0];
        let (xi, xj) = (parameters[0], parameters[1]);
        for r in 0..n {
            let ax: f64 = (0..n).map(|c| self.a[r * n + c] * xi[c]).sum();
            residuals[r] = self.w * (xj[r] - ax - self.b[r]);
        }
        if let Some(jacobians) = jacobians {
            if let Some(ji) = jacobians[0].as_deref_mut() {
                for (o, a) in ji[..n * n].iter_mut().zip(&self.a) {
                    *o = -self.w * a;
                }
            }
            if let Some(jj) = jacobians[1].as_deref_mut() {
                jj[..n * n].fill(0.0);
                for r in 0..n {
                    jj[r * n + r] = self.w;
                }
            }
        }
        true
    }
}

/// Solves `min Σ ‖w(x_j − A x_i − b)‖²` with the anchors held at their values.
fn solve_linear(
    nodes: &[usize],
    n: usize,
    edges: Vec<(usize, usize, LinearEdge)>,
    anchors: &[(usize, Vec<f64>)],
    initial: &[f64],
    solve: &mut dyn FnMut(&mut Problem) -> Result<(), String>,
) -> Result<Vec<Vec<f64>>, PoseGraphError> {
    let index = |id: usize| nodes.binary_search(&id).unwrap_or(0);
    let mut problem = Problem::new();
    let blocks: Vec<_> = nodes
        .iter()
        .map(|_| problem.add_parameter_block(&initial[..n]))
        .collect();
    for (id, value) in anchors {
        let block = blocks[index(*id)];
        problem.set_parameter_values(block, value)?;
        problem.set_constant(block)?;
    }
    for (i, j, cost) in edges {
        problem.add_residual_block(cost, None, &[blocks[index(i)], blocks[index(j)]])?;
    }
    solve(&mut problem).map_err(PoseGraphError::LinearSolve)?;
    blocks
        .iter()
        .map(|&b| Ok(problem.parameter_values(b)?.to_vec()))
        .collect()
}

/// Chordal initialisation (Martinez-Cantin/Carlone; GTSAM's `InitializePose3`):
///
/// 1. relax the rotations to unconstrained `n×n` matrices and solve the linear least squares
///    `min Σ κ_ij ‖R_j − R_i R̃_ij‖_F²` with the anchor rotation fixed;
/// 2. project each onto SO(n) (SVD);
/// 3. with the rotations fixed, solve `min Σ τ_ij ‖t_j − t_i − R_i t̃_ij‖²` for the
///    translations (anchor translation fixed).
///
/// `κ`, `τ` are SE-Sync's isotropic weights. `solve` minimises a linear least-squares
/// [`Problem`] (e.g. `solvers::solve` with a large initial trust region); this crate does not
/// depend on a solver.
pub fn chordal_initialization(
    graph: &PoseGraph,
    solve: &mut dyn FnMut(&mut Problem) -> Result<(), String>,
) -> Result<PoseValues, PoseGraphError> {
    let dimension = graph.dimension()?.ok_or(PoseGraphError::EmptyGraph)?;
    let nodes = graph.node_ids();
    let anchor_poses = anchors(graph, dimension);
    let n = match dimension {
        Dimension::Two => 2,
        Dimension::Three => 3,
    };
    // Rotations, stored column-major.
    let rotation_of = |p: &Pose| -> Vec<f64> {
        match dimension {
            Dimension::Two => to_se2(p).rotation_matrix().as_slice().to_vec(),
            Dimension::Three => to_se3(p)
                .rotation
                .to_rotation_matrix()
                .matrix()
                .as_slice()
                .to_vec(),
        }
    };
    let weights = |information: &[f64]| match dimension {
        Dimension::Two => IsotropicWeights::from_information_2d(information),
        Dimension::Three => IsotropicWeights::from_information_3d(information),
    };
    let mut rotation_edges = Vec::with_capacity(graph.edges.len());
    let mut all_weights = Vec::with_capacity(graph.edges.len());
    for e in &graph.edges {
        let w = weights(&e.information)?;
        all_weights.push(w);
        let rm = rotation_of(&e.measurement); // column-major R̃
        let m = n * n;
        // vec(R_i R̃)[c·n + r] = Σ_k R_i[r,k] R̃[k,c]; R_i[r,k] is entry k·n + r.
        let mut a = vec![0.0; m * m];
        for c in 0..n {
            for r in 0..n {
                for k in 0..n {
                    a[(c * n + r) * m + k * n + r] = rm[c * n + k];
                }
            }
        }
        rotation_edges.push((
            e.from,
            e.to,
            LinearEdge {
                a,
                b: vec![0.0; m],
                w: w.kappa.sqrt(),
                sizes: [m, m],
            },
        ));
    }
    let identity: Vec<f64> = (0..n * n)
        .map(|i| if i % (n + 1) == 0 { 1.0 } else { 0.0 })
        .collect();
    let rotation_anchors: Vec<(usize, Vec<f64>)> = anchor_poses
        .iter()
        .map(|(id, p)| (*id, rotation_of(p)))
        .collect();
    let relaxed = solve_linear(
        &nodes,
        n * n,
        rotation_edges,
        &rotation_anchors,
        &identity,
        solve,
    )?;
    let rotations: Vec<Vec<f64>> = relaxed
        .iter()
        .map(|m| match dimension {
            Dimension::Two => {
                let theta = (m[1] - m[2]).atan2(m[0] + m[3]);
                Matrix2::new(theta.cos(), -theta.sin(), theta.sin(), theta.cos())
                    .as_slice()
                    .to_vec()
            }
            Dimension::Three => project_to_so3(&Matrix3::from_column_slice(m))
                .as_slice()
                .to_vec(),
        })
        .collect();
    let index = |id: usize| nodes.binary_search(&id).unwrap_or(0);
    // Translations.
    let mut translation_edges = Vec::with_capacity(graph.edges.len());
    for (e, w) in graph.edges.iter().zip(&all_weights) {
        let t = &e.measurement.translation()[..n];
        let r = &rotations[index(e.from)];
        let b: Vec<f64> = (0..n)
            .map(|row| (0..n).map(|k| r[k * n + row] * t[k]).sum())
            .collect();
        let a: Vec<f64> = (0..n * n)
            .map(|i| if i % (n + 1) == 0 { 1.0 } else { 0.0 })
            .collect();
        translation_edges.push((
            e.from,
            e.to,
            LinearEdge {
                a,
                b,
                w: w.tau.sqrt(),
                sizes: [n, n],
            },
        ));
    }
    let translation_anchors: Vec<(usize, Vec<f64>)> = anchor_poses
        .iter()
        .map(|(id, p)| (*id, p.translation()[..n].to_vec()))
        .collect();
    let translations = solve_linear(
        &nodes,
        n,
        translation_edges,
        &translation_anchors,
        &vec![0.0; n],
        solve,
    )?;
    Ok(nodes
        .iter()
        .enumerate()
        .map(|(k, &id)| {
            let t = &translations[k];
            let r = &rotations[k];
            let pose = match dimension {
                Dimension::Two => Pose::Se2(Se2::new(t[0], t[1], r[1].atan2(r[0]))),
                Dimension::Three => {
                    let q = UnitQuaternion::from_matrix(&Matrix3::from_column_slice(r));
                    Pose::Se3(Se3::new(q, Vector3::new(t[0], t[1], t[2])))
                }
            };
            (id, pose)
        })
        .collect())
}
