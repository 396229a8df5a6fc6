//! Multiple-view geometry toolkit: minimal and linear solvers, alignment, robust estimation.
//!
//! # Frame conventions (used throughout)
//!
//! * A pose [`Se3`](factorgraph::lie::Se3) `T_ab = (R_ab, t_ab)` maps frame-`b` coordinates
//!   into frame `a`:
//!   `X_a = R_ab X_b + t_ab`.
//! * Camera poses (PnP, triangulation) are `T_cw`: `X_c = R_cw X_w + t_cw`.
//! * Relative poses (essential matrix) are `T_21`: `X_2 = R_21 X_1 + t_21`, and
//!   `E = [t_21]ₓ R_21` with `x2ᵀ E x1 = 0`.
//! * Observations are bearings `f` in the camera frame: unit vectors or normalised
//!   homogeneous image coordinates `K⁻¹ (u, v, 1)ᵀ` ([`bearing_pairs()`] lifts matched
//!   pixels through a camera model). Correspondences are one shape per problem for the
//!   direct solvers and their RANSAC estimators alike ([`correspondences`]): a slice of
//!   [`BearingPair`] `(x1, x2)` for the essential matrix, of [`PointPair`] `(p1, p2)` for
//!   the fundamental matrix (pixels), the homography and model selection, of
//!   [`PointObservation`] `(X_w, f)` for PnP. Reprojection errors are measured on the
//!   normalised image plane (`1 px ≈ 1/f`), the fundamental matrix works in pixels.
//!
//! # Modules
//!
//! | module | content |
//! |---|---|
//! | [`kabsch`](mod@kabsch) | Kabsch / Umeyama 3-D point-set alignment (rotation, translation, scale) |
//! | [`kdtree`] | static 3-D k-d tree (nearest neighbour) |
//! | [`icp`] | point-to-point ICP |
//! | [`localization2d`] | 2-D localisation from landmarks: range+bearing, trilateration, resection |
//! | [`essential`] | normalised 8-point `E`, decomposition, cheirality (noise-relative parallax test), Sampson distance, (robust) relative-pose refinement |
//! | [`five_point`] | five-point `E` (action matrix, ≤ 10 solutions), RANSAC estimator |
//! | [`fundamental`] | normalised 8-point `F`, RANSAC estimator |
//! | [`homography`] | normalised DLT `H`, RANSAC estimator, refinement, decomposition |
//! | [`model_selection`] | homography-vs-essential choice for initialisation (ORB-SLAM's score) |
//! | [`planar_pnp`](mod@planar_pnp) | pose from a planar target (homography start + refinement) |
//! | [`batch_triangulation`] | triangulation of many tracks against a pose list |
//! | [`correspondences`] | the correspondence shapes [`BearingPair`], [`PointPair`], [`PointObservation`] |
//! | [`bearing_pairs`](mod@bearing_pairs) | matched pixels → bearing correspondences through camera models; pixel thresholds |
//! | [`triangulation`] | DLT triangulation, parallax / depth checks, reprojection refinement |
//! | [`p3p`](mod@p3p) | Lambda Twist P3P (≤ 4 solutions), PnP RANSAC estimator |
//! | [`epnp`](mod@epnp) | EPnP (n ≥ 4, non-planar) |
//! | [`dls_pnp`](mod@dls_pnp) | globally optimal PnP (DLS: all critical points via a Macaulay matrix, n ≥ 3) |
//! | [`range_localization`] | 2-D / 3-D localisation from ranges, pose disambiguation from known moves |
//! | [`relative_position_localization`] | 3-D localisation from relative positions (closed form, Kabsch) |
//! | [`probabilistic_icp`](mod@probabilistic_icp) | EM registration to a Gaussian mixture (annealing, outliers, robust kernel) |
//! | [`pose_refinement`] | refinement of `T_cw` on SE(3) (reprojection error, optional Huber loss) |
//! | [`ransac`](mod@ransac) | generic adaptive RANSAC ([`RansacModel`]), thresholds with units ([`InlierThreshold`]) |
//! | [`pose`], [`polynomial`], [`error`] | frame conventions, projection, root finders, errors |
//!
//! The nonlinear refinements ([`refine_pose`], [`refine_point`],
//! [`essential::refine_relative_pose`]) state a `factorgraph::Problem` and minimise it with
//! `solvers::solve` (Levenberg–Marquardt, dense QR); their cost functions
//! ([`pose_refinement::PoseReprojectionCost`], [`triangulation::PointReprojectionCost`],
//! [`essential::SampsonCost`]) are gradient-checked in the tests.
//!
//! No function panics on bad input: failures and degenerate configurations are reported as
//! [`GeometryError`].

pub mod batch_triangulation;
pub mod bearing_pairs;
pub mod correspondences;
pub mod dls_pnp;
pub mod epnp;
pub mod error;
pub mod essential;
pub mod five_point;
pub mod fundamental;
pub mod homography;
pub mod icp;
pub mod kabsch;
pub mod kdtree;
mod least_squares;
mod linalg;
pub mod localization2d;
mod macaulay;
pub mod model_selection;
pub mod p3p;
pub mod planar_pnp;
pub mod polynomial;
pub mod pose;
pub mod pose_refinement;
pub mod probabilistic_icp;
pub mod range_localization;
pub mod ransac;
pub mod relative_position_localization;
#[cfg(test)]
mod test_util;
pub mod triangulation;

pub use batch_triangulation::{triangulate_tracks, TrackObservation};
pub use bearing_pairs::{bearing_pairs, pixel_threshold};
pub use correspondences::{BearingPair, PointObservation, PointPair};
pub use dls_pnp::{
    dls_pnp, dls_pnp_refined, DlsFrames, DlsMinimum, DlsOptions, DlsRefinement, DlsSolution,
};
pub use epnp::{epnp, epnp_refined};
pub use error::{GeometryError, Result};
pub use essential::{
    decompose_essential, essential_8point, essential_from_pose, recover_pose, refine_relative_pose,
    refine_relative_pose_robust, sampson_distance, CheiralityOptions, RelativePose,
    RelativePoseOptions, RobustRefitOptions,
};
pub use five_point::{essential_five_point, EssentialEstimator, EssentialModel};
pub use fundamental::{fundamental_8point, sampson_distance_fundamental, FundamentalEstimator};
pub use homography::{
    decompose_homography, homography_dlt, homography_transfer_error, refine_homography,
    select_homography_decomposition, HomographyDecomposition, HomographyEstimator,
};
pub use icp::{icp_point_to_point, IcpOptions, IcpResult};
pub use kabsch::{kabsch, umeyama};
pub use kdtree::KdTree3;
pub use localization2d::{
    localize_from_relative_positions, localize_range_bearing, resection_bearings, trilaterate,
    RangeBearing,
};
pub use model_selection::{select_two_view_model, ModelSelection, TwoViewModel};
pub use p3p::{p3p, PnPEstimator};
pub use planar_pnp::{planar_pnp, PlanarPnP, PlanarPnPOptions};
pub use pose_refinement::{refine_pose, reprojection_error, PoseRefinement, RefineOptions};
pub use probabilistic_icp::{
    probabilistic_icp, MixtureModel, ProbabilisticIcpOptions, ProbabilisticIcpResult,
};
pub use range_localization::{
    disambiguate_pose_2d, localize_ranges_and_moves_3d, localize_three_ranges_3d,
    localize_two_ranges_2d, orientation_from_two_moves, refine_position_from_ranges,
    trilaterate_3d, PoseHypothesis2d, PoseHypothesis3d, RangeCost, RangeFix,
    RangeLocalizationOptions,
};
pub use ransac::{
    ransac, required_iterations, InlierThreshold, RansacModel, RansacOptions, RansacResult,
    ResidualUnits,
};
pub use relative_position_localization::{
    localize_relative_positions_3d, localize_relative_positions_kabsch,
};
pub use triangulation::{
    refine_point, triangulate, triangulate_dlt, TriangulatedPoint, TriangulationOptions,
};
