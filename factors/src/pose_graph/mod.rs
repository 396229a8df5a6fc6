//! Pose-graph optimisation: SE(2)/SE(3) relative-pose edges, isotropic (chordal) edges,
//! VINS' 4-DOF edge, priors, the g2o format, initialisation, and problem assembly.
//!
//! Conventions (those of g2o and GTSAM):
//! - SE(2) poses are stored `[x, y, θ]`, SE(3) poses `[x, y, z, qx, qy, qz, qw]` (`T_w_i`,
//!   body to world), on [`Se2Manifold`](factorgraph::manifold::Se2Manifold) /
//!   [`Se3Manifold`](factorgraph::manifold::Se3Manifold);
//! - an edge `i → j` measures `T_ij = T_i⁻¹ T_j`; its error is that of
//!   `T_ij_meas⁻¹ · T_i⁻¹ · T_j`, translation first, in the measurement's frame;
//! - the cost is `½Σ‖r‖²` of the whitened residuals (half of g2o's χ²).
//!
//! ```
//! use factors::pose_graph::{g2o, build_problem, BuildOptions, odometry_initialization};
//! let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n\
//!             EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n";
//! let graph = g2o::parse_g2o(text, "inline.g2o").unwrap();
//! let values = odometry_initialization(&graph).unwrap();
//! let built = build_problem(&graph, &values, &BuildOptions::default()).unwrap();
//! assert_eq!(built.problem.num_residual_blocks(), 1);
//! ```

mod edges;
mod four_dof;
pub mod g2o;
mod graph;
mod init;
mod isotropic;
mod linalg;
mod prior;

pub use edges::{RelativePose2Edge, RelativePose3Edge};
pub use four_dof::{FourDofEdge, FourDofKind};
pub use graph::{
    build_problem, g2o_chi2, gauge_ids, sesync_objective, BuildOptions, Dimension, Edge, Objective,
    Pose, PoseGraph, PoseGraphProblem, PoseValues, Vertex,
};
pub use init::{chordal_initialization, odometry_initialization, values_from_file, Initialization};
pub use isotropic::{IsotropicPose2Edge, IsotropicPose3Edge, IsotropicWeights};
pub use prior::{EuclideanPrior, PosePrior2, PosePrior3};

/// Errors of the pose-graph factors, problem assembly and initialisation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseGraphError {
    /// A measurement or pose is not finite, or its quaternion is zero.
    #[error("invalid measurement or pose (non-finite, or zero quaternion)")]
    InvalidMeasurement,
    /// An information matrix has the wrong size or is not finite / not invertible where needed.
    #[error("invalid information matrix (expected {expected} finite entries)")]
    InvalidInformation {
        /// Expected number of entries.
        expected: usize,
    },
    /// SE(2) and SE(3) elements mixed in one graph.
    #[error("the graph mixes SE(2) and SE(3) elements")]
    MixedDimensions,
    /// The graph has no edges.
    #[error("the graph has no edges")]
    EmptyGraph,
    /// A node has no initial value.
    #[error("node {0} has no initial value")]
    MissingValue(usize),
    /// Building the problem failed.
    #[error("problem: {0}")]
    Problem(#[from] factorgraph::ProblemError),
    /// A linear solve of the chordal initialisation failed.
    #[error("linear solve failed: {0}")]
    LinearSolve(String),
}
