//! Loop closure and the global estimator (VINS-Mono's `pose_graph` node, DBoW2-style place
//! recognition).
//!
//! | module | content |
//! |---|---|
//! | [`fast`] | FAST-9 corners with non-maximum suppression (OpenCV's `FAST(img, kps, t, true)`) |
//! | [`brief`] | 256-bit BRIEF descriptors, Hamming distance, sampling pattern |
//! | [`vocabulary`] | vocabulary tree (k-means++ / k-medians, TF-IDF), bag-of-words and direct index |
//! | [`database`] | inverse index, L1 score, normalised score, islands, temporal consistency |
//! | [`verification`] | direct-index matching, fundamental RANSAC, PnP RANSAC → relative pose |
//! | [`pose_graph`] | 4-DOF global pose graph (sequential + loop edges), drift, worker thread |
//! | [`detector`] | keyframe in → FAST + BRIEF → query → verification → loop edge → pose graph |
//!
//! # Frames
//!
//! `T_wb = (q_wb, p_wb)`: body (IMU) to the VIO world frame; `T_bc`: camera to body
//! (extrinsic). Keyframe 3-D points are stored in their keyframe's camera frame. A loop edge
//! between an older keyframe `i` and a newer `j` measures `T_ij = T_wi⁻¹ T_wj` (body frames).
//!
//! Not here: relocalisation tightly coupled inside the sliding window (estimator code) and
//! map save/load.

pub mod brief;
pub mod database;
pub mod detector;
pub mod fast;
pub mod pose_graph;
pub mod verification;
pub mod vocabulary;

pub use brief::{BriefExtractor, BriefPattern, Descriptor, BRIEF_BITS, BRIEF_PATCH_SIZE};
pub use database::{Database, DatabaseOptions, LoopCandidate, QueryResult};
pub use detector::{
    KeyframeInput, KeyframeReport, LoopDetector, LoopDetectorOptions, TrackedCorner,
};
pub use fast::{fast9, FastCorner, FastOptions};
pub use pose_graph::{
    Drift, GlobalPoseGraph, LoopEdge, PoseGraphOptions, PoseGraphUpdate, PoseGraphWorker,
};
pub use verification::{
    match_features, verify_loop, KeyframeFeatures, VerificationFailure, VerificationOptions,
    VerifiedLoop,
};
pub use vocabulary::{BowVector, FeatureVector, Vocabulary, VocabularyOptions};

/// Errors of the loop-closure module.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoopClosureError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A BRIEF pattern is malformed.
    #[error("BRIEF pattern: {0}")]
    Pattern(String),
    /// Vocabulary training got nothing to cluster or invalid options.
    #[error("vocabulary training: {0} (give at least one image with descriptors, branching >= 2, depth >= 1)")]
    Training(String),
    /// A vocabulary file is not a vocabulary of this version.
    #[error("vocabulary file: {0} (retrain it with the `vocabulary` runner)")]
    Format(String),
    /// A keyframe, edge or option is invalid.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The pose-graph solve failed.
    #[error("pose-graph solve: {0}")]
    Solve(String),
}
