//! The seam between the front end and the estimator: the tracked features of one image.
//!
//! The image front end ([`crate::frontend`]), the simulator and the EuRoC reader produce
//! [`CameraFrame`]s; the estimator consumes them and depends on this module only, never on
//! `image`, `frontend` or `dataset`.

use nalgebra::{Vector2, Vector3};

/// One tracked feature in one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureObservation {
    /// Track id, the same in every image the feature is seen in.
    pub feature_id: u64,
    /// Measured pixel.
    pub uv: Vector2<f64>,
    /// Undistorted normalised image point `[x, y, 1]`.
    pub point: Vector3<f64>,
    /// Velocity of the normalised point `[ẋ, ẏ]` (1/s) (zero on a track's first image).
    pub velocity: Vector2<f64>,
}

/// The features of one camera image.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraFrame {
    /// Time (s) relative to the sequence's time origin.
    pub t: f64,
    /// The observations, by increasing feature id.
    pub observations: Vec<FeatureObservation>,
}
