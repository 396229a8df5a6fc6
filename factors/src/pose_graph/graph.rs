//! The pose-graph data model and its assembly into a [`Problem`].

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use factorgraph::lie::{Se2, Se3};
use factorgraph::loss::LossSpec;
use factorgraph::manifold::{Se2Manifold, Se2Retraction, Se3Manifold, Se3Retraction};
use factorgraph::value::{BlockValue, ValueError};
use factorgraph::{CostFunction, LossFunction, Manifold, ParameterBlockId, Problem};

use super::edges::{RelativePose2Edge, RelativePose3Edge};
use super::isotropic::{IsotropicPose2Edge, IsotropicPose3Edge, IsotropicWeights};
use super::PoseGraphError;

/// A vertex value or measurement of a planar or spatial graph: an [`Se2`] (stored `[x, y, θ]`)
/// or an [`Se3`] (stored `[x, y, z, qx, qy, qz, qw]`), laid out in blocks through
/// [`BlockValue`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pose {
    /// A planar pose.
    Se2(Se2),
    /// A spatial pose.
    Se3(Se3),
}

impl Pose {
    /// The block layout, `[x, y, θ]` or `[x, y, z, qx, qy, qz, qw]` (quaternion normalised).
    pub fn to_storage(&self) -> Vec<f64> {
        match self {
            Pose::Se2(p) => p.to_storage().to_vec(),
            Pose::Se3(p) => p.to_storage().to_vec(),
        }
    }

    /// The translation (2 or 3 numbers).
    pub fn translation(&self) -> &[f64] {
        match self {
            Pose::Se2(p) => p.translation.as_slice(),
            Pose::Se3(p) => p.translation.as_slice(),
        }
    }

    /// Reads a block of a graph of the given dimension.
    pub fn read(dimension: Dimension, x: &[f64]) -> Result<Pose, ValueError> {
        Ok(match dimension {
            Dimension::Two => Pose::Se2(Se2::read(x)?),
            Dimension::Three => Pose::Se3(Se3::read(x)?),
        })
    }

    /// The dimension of the space the pose lives in.
    pub fn dimension(&self) -> Dimension {
        match self {
            Pose::Se2(_) => Dimension::Two,
            Pose::Se3(_) => Dimension::Three,
        }
    }

    /// The identity pose of a dimension.
    pub fn identity(dimension: Dimension) -> Pose {
        match dimension {
            Dimension::Two => Pose::Se2(Se2::identity()),
            Dimension::Three => Pose::Se3(Se3::identity()),
        }
    }
}

/// Planar (SE(2)) or spatial (SE(3)) pose graph.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dimension {
    /// SE(2).
    Two,
    /// SE(3).
    Three,
}

/// A vertex with its initial value.
#[derive(Clone, Debug, PartialEq)]
pub struct Vertex {
    /// The vertex id.
    pub id: usize,
    /// Its value.
    pub pose: Pose,
}

/// A relative-pose measurement `T_from_to` with its information matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    /// Id of pose `i`.
    pub from: usize,
    /// Id of pose `j`.
    pub to: usize,
    /// Measured `T_ij`.
    pub measurement: Pose,
    /// Full symmetric information, row-major `3×3` (`x y θ`) or `6×6` (`x y z qx qy qz`).
    pub information: Vec<f64>,
}

/// Initial or estimated values, by vertex id.
pub type PoseValues = BTreeMap<usize, Pose>;

/// A pose graph as stored in a g2o file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseGraph {
    /// Vertices in file order (empty for "edges only" files).
    pub vertices: Vec<Vertex>,
    /// Edges in file order.
    pub edges: Vec<Edge>,
    /// Ids of `FIX`ed vertices.
    pub fixed: Vec<usize>,
}

impl PoseGraph {
    /// The common dimension of every element (`Ok(None)` for an empty graph).
    pub fn dimension(&self) -> Result<Option<Dimension>, PoseGraphError> {
        let mut dims = self
            .vertices
            .iter()
            .map(|v| v.pose.dimension())
            .chain(self.edges.iter().map(|e| e.measurement.dimension()));
        let Some(first) = dims.next() else {
            return Ok(None);
        };
        if dims.all(|d| d == first) {
            Ok(Some(first))
        } else {
            Err(PoseGraphError::MixedDimensions)
        }
    }

    /// The sorted ids of every vertex and edge endpoint.
    pub fn node_ids(&self) -> Vec<usize> {
        let set: BTreeSet<usize> = self
            .vertices
            .iter()
            .map(|v| v.id)
            .chain(self.edges.iter().flat_map(|e| [e.from, e.to]))
            .collect();
        set.into_iter().collect()
    }

    /// The graph with its vertices replaced by `values` (in id order).
    pub fn with_values(&self, values: &PoseValues) -> PoseGraph {
        PoseGraph {
            vertices: values
                .iter()
                .map(|(&id, &pose)| Vertex { id, pose })
                .collect(),
            edges: self.edges.clone(),
            fixed: self.fixed.clone(),
        }
    }
}

/// Which edges the problem is built from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Objective {
    /// [`RelativePose2Edge`] / [`RelativePose3Edge`] with the full information (g2o's χ²).
    #[default]
    G2o,
    /// [`IsotropicPose2Edge`] / [`IsotropicPose3Edge`]: the objective SE-Sync certifies.
    SeSync,
}

/// Options of [`build_problem`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildOptions {
    /// The edges.
    pub objective: Objective,
    /// A robust loss applied to every edge (`None`: least squares).
    pub loss: Option<LossSpec>,
    /// Retraction of the SE(2) blocks.
    pub se2_retraction: Se2Retraction,
    /// Retraction of the SE(3) blocks.
    pub se3_retraction: Se3Retraction,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self {
            objective: Objective::G2o,
            loss: None,
            se2_retraction: Se2Retraction::Decoupled,
            se3_retraction: Se3Retraction::Decoupled,
        }
    }
}

/// A pose graph assembled into a [`Problem`].
pub struct PoseGraphProblem {
    /// The problem: one block per node that has an edge; the gauge nodes are constant.
    pub problem: Problem,
    /// The nodes with a parameter block, sorted.
    pub node_ids: Vec<usize>,
    /// `blocks[k]` is the block of `node_ids[k]`.
    pub blocks: Vec<ParameterBlockId>,
    /// The constant (gauge) nodes.
    pub gauge: Vec<usize>,
    /// Values of nodes without edges (passed through unchanged).
    pub passive: PoseValues,
}

impl PoseGraphProblem {
    /// The current values of every node (quaternions normalised).
    pub fn values(&self) -> Result<PoseValues, PoseGraphError> {
        let mut out = self.passive.clone();
        for (&id, &block) in self.node_ids.iter().zip(&self.blocks) {
            let pose = if self.problem.parameter_block_size(block)? == 3 {
                Pose::Se2(self.problem.value(block)?)
            } else {
                Pose::Se3(self.problem.value(block)?)
            };
            out.insert(id, pose);
        }
        Ok(out)
    }
}

/// The gauge: the `FIX`ed vertices that occur in the graph, or else the lowest id.
pub fn gauge_ids(graph: &PoseGraph) -> Vec<usize> {
    let nodes = graph.node_ids();
    let fixed: Vec<usize> = graph
        .fixed
        .iter()
        .copied()
        .filter(|id| nodes.binary_search(id).is_ok())
        .collect();
    if fixed.is_empty() {
        nodes.first().copied().into_iter().collect()
    } else {
        fixed
    }
}

fn edge_cost(edge: &Edge, options: &BuildOptions) -> Result<Arc<dyn CostFunction>, PoseGraphError> {
    Ok(match (&edge.measurement, options.objective) {
        (Pose::Se2(m), Objective::G2o) => Arc::new(RelativePose2Edge::with_retraction(
            &m.to_storage(),
            &edge.information,
            options.se2_retraction,
        )?),
        (Pose::Se3(m), Objective::G2o) => Arc::new(RelativePose3Edge::with_retraction(
            m,
            &edge.information,
            options.se3_retraction,
        )?),
        (Pose::Se2(m), Objective::SeSync) => Arc::new(IsotropicPose2Edge::new(
            &m.to_storage(),
            IsotropicWeights::from_information_2d(&edge.information)?,
            options.se2_retraction,
        )?),
        (Pose::Se3(m), Objective::SeSync) => Arc::new(IsotropicPose3Edge::new(
            m,
            IsotropicWeights::from_information_3d(&edge.information)?,
            options.se3_retraction,
        )?),
    })
}

/// Builds the problem: one block per node with an edge, starting from `values`; one residual
/// per edge; the [`gauge_ids`] held constant.
pub fn build_problem(
    graph: &PoseGraph,
    values: &PoseValues,
    options: &BuildOptions,
) -> Result<PoseGraphProblem, PoseGraphError> {
    let dimension = graph.dimension()?.ok_or(PoseGraphError::EmptyGraph)?;
    if graph.edges.is_empty() {
        return Err(PoseGraphError::EmptyGraph);
    }
    let connected: BTreeSet<usize> = graph.edges.iter().flat_map(|e| [e.from, e.to]).collect();
    let manifold: Arc<dyn Manifold> = match dimension {
        Dimension::Two => Arc::new(Se2Manifold::new(options.se2_retraction)),
        Dimension::Three => Arc::new(Se3Manifold::new(options.se3_retraction)),
    };
    let mut problem = Problem::new();
    let mut node_ids = Vec::with_capacity(connected.len());
    let mut blocks = Vec::with_capacity(connected.len());
    for &id in &connected {
        let pose = values.get(&id).ok_or(PoseGraphError::MissingValue(id))?;
        if pose.dimension() != dimension {
            return Err(PoseGraphError::MixedDimensions);
        }
        let block = problem.add_parameter_block(&pose.to_storage());
        problem.set_manifold_arc(block, Some(manifold.clone()))?;
        node_ids.push(id);
        blocks.push(block);
    }
    let block_of = |id: usize| blocks[node_ids.binary_search(&id).unwrap_or(0)];
    let loss: Option<Arc<dyn LossFunction>> = options.loss.map(|l| l.build_arc());
    for edge in &graph.edges {
        let cost = edge_cost(edge, options)?;
        problem.add_residual_block_arc(
            cost,
            loss.clone(),
            &[block_of(edge.from), block_of(edge.to)],
        )?;
    }
    let gauge = gauge_ids(graph);
    for &id in &gauge {
        problem.set_constant(block_of(id))?;
    }
    let passive = values
        .iter()
        .filter(|(id, _)| !connected.contains(id))
        .map(|(&id, &p)| (id, p))
        .collect();
    Ok(PoseGraphProblem {
        problem,
        node_ids,
        blocks,
        gauge,
        passive,
    })
}

/// SE-Sync's objective (IJRR 2019, eq. 12; no ½):
/// `F = Σ κ_ij ‖R_j − R_i R̃_ij‖_F² + τ_ij ‖t_j − t_i − R_i t̃_ij‖²`,
/// with `κ`, `τ` from [`IsotropicWeights`].
pub fn sesync_objective(graph: &PoseGraph, values: &PoseValues) -> Result<f64, PoseGraphError> {
    sum_over_edges(
        graph,
        values,
        &BuildOptions {
            objective: Objective::SeSync,
            ..Default::default()
        },
    )
}

/// g2o's χ² `Σ eᵀΛe` of the standard edges (twice the problem cost without a loss).
pub fn g2o_chi2(graph: &PoseGraph, values: &PoseValues) -> Result<f64, PoseGraphError> {
    sum_over_edges(graph, values, &BuildOptions::default())
}

fn sum_over_edges(
    graph: &PoseGraph,
    values: &PoseValues,
    options: &BuildOptions,
) -> Result<f64, PoseGraphError> {
    let mut total = 0.0;
    let mut residuals = [0.0; 12];
    for edge in &graph.edges {
        let cost = edge_cost(edge, options)?;
        let a = values
            .get(&edge.from)
            .ok_or(PoseGraphError::MissingValue(edge.from))?;
        let b = values
            .get(&edge.to)
            .ok_or(PoseGraphError::MissingValue(edge.to))?;
        let m = cost.num_residuals();
        if !cost.evaluate(
            &[&a.to_storage(), &b.to_storage()],
            &mut residuals[..m],
            None,
        ) {
            return Err(PoseGraphError::InvalidMeasurement);
        }
        total += residuals[..m].iter().map(|r| r * r).sum::<f64>();
    }
    Ok(total)
}
