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
//! | [`map`] | the saved map (keyframes, descriptors, BoW vectors, poses, loop edges), versioned |
//! | [`global_estimator`] | the estimator's marginalised keyframes + images → detector; corrected trajectory |
//!
//! # Frames
//!
//! `T_wb = (q_wb, p_wb)`: body (IMU) to the VIO world frame; `T_bc`: camera to body
//! (extrinsic). Keyframe 3-D points are stored in their keyframe's camera frame. A loop edge
//! between an older keyframe `i` and a newer `j` measures `T_ij = T_wi⁻¹ T_wj` (body frames).
//!
//! A loaded map ([`LoopDetector::load_map`]) is held fixed: its frame is the reference, and a
//! loop from a new run to it (a relocalisation) moves the new run's segment onto it.
//!
//! The relocalisation tightly coupled inside the sliding window is estimator code
//! ([`crate::estimator::RelocalizationRequest`]); [`GlobalEstimator::relocalization_request`]
//! makes its requests from verified loops.

pub mod brief;
pub mod database;
pub mod detector;
pub mod fast;
pub mod global_estimator;
pub mod map;
pub mod pose_graph;
pub mod verification;
pub mod vocabulary;

pub use brief::{BriefExtractor, BriefPattern, Descriptor, BRIEF_BITS, BRIEF_PATCH_SIZE};
pub use database::{Database, DatabaseOptions, LoopCandidate, QueryResult};
pub use detector::{
    KeyframeInput, KeyframeReport, LoopDetector, LoopDetectorOptions, TrackedCorner,
};
pub use fast::{fast9, FastCorner, FastOptions};
pub use global_estimator::{GlobalEstimator, GlobalEstimatorSummary};
pub use map::{LoopMap, MapKeyframe, MAP_FORMAT_VERSION};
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
    /// A map file is not a map of this version, or is inconsistent.
    #[error("map file {path}: {message} (save the map again with this build)")]
    Map {
        /// The file (empty for bytes not read from a file).
        path: String,
        /// What is wrong.
        message: String,
    },
}

impl LoopClosureError {
    /// The error with the file name filled in (map errors).
    pub(crate) fn with_path(self, name: &str) -> Self {
        match self {
            Self::Map { message, .. } => Self::Map {
                path: name.to_string(),
                message,
            },
            e => e,
        }
    }
}
