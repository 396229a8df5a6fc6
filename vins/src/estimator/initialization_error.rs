//! Why an initialisation attempt failed, with what to do about it.
//!
//! Every variant is an ordinary outcome of trying to initialise on the data at hand (not a bug):
//! the estimator logs it and tries again later with more motion.

use thiserror::Error;

/// The reasons the initialiser ([`solve_sfm`](super::solve_sfm),
/// [`align_visual_inertial`](super::align_visual_inertial),
/// [`initialize_window`](super::initialize_window), [`static_initialization`](super::static_initialization))
/// can fail.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InitializationError {
    /// The inputs do not have the expected shape (too few frames, lengths that do not match,
    /// non-finite values).
    #[error("invalid initialisation input: {0}")]
    InvalidInput(String),
    /// No frame of the window shares enough features with the latest frame at enough parallax.
    #[error(
        "no frame of the window has enough parallax to the latest one (best: {correspondences} \
         correspondences at {parallax_px:.1} px, need {min_correspondences} at \
         {min_parallax_px:.1} px): move the camera sideways (translation, not only rotation)"
    )]
    NotEnoughParallax {
        /// Correspondences of the best candidate frame.
        correspondences: usize,
        /// Its average parallax (px at the focal length).
        parallax_px: f64,
        /// The required number of correspondences.
        min_correspondences: usize,
        /// The required average parallax (px).
        min_parallax_px: f64,
    },
    /// Too few features tracked across the window (for the relative pose or a PnP).
    #[error(
        "too few features in frame {frame}: {count} usable, need {needed}; track more features or \
         move more slowly"
    )]
    TooFewFeatures {
        /// Index of the frame in the window.
        frame: usize,
        /// Usable features.
        count: usize,
        /// Required.
        needed: usize,
    },
    /// The relative pose between the reference frame and the latest frame could not be
    /// estimated.
    #[error(
        "relative pose between frames {reference} and {latest} failed: {reason}; the tracks may \
         contain many outliers or the motion is a pure rotation"
    )]
    RelativePoseFailed {
        /// Reference frame.
        reference: usize,
        /// Latest frame.
        latest: usize,
        /// What went wrong.
        reason: String,
    },
    /// PnP failed for one frame during the SfM.
    #[error("PnP of frame {frame} failed: {reason}; features may be badly tracked")]
    PnpFailed {
        /// Frame index in the window.
        frame: usize,
        /// What went wrong.
        reason: String,
    },
    /// The global bundle adjustment of the SfM did not converge or left a large error.
    #[error(
        "SfM bundle adjustment failed: {reason}; the window is probably degenerate (too little \
         translation) or has outlier tracks"
    )]
    BundleAdjustmentFailed {
        /// What went wrong.
        reason: String,
    },
    /// The linear system of the gyroscope bias or of the velocities/gravity/scale is singular.
    #[error(
        "visual-inertial alignment is degenerate ({what}): the window needs rotation about more \
         than one axis and acceleration (excite the IMU)"
    )]
    DegenerateAlignment {
        /// Which system.
        what: &'static str,
    },
    /// The estimated metric scale is not positive (or tiny).
    #[error(
        "visual-inertial alignment gave a non-positive scale {scale:.4}: not enough acceleration \
         in the window, or a wrong extrinsic / time offset"
    )]
    NegativeScale {
        /// The estimated scale.
        scale: f64,
    },
    /// The alignment's scale is too uncertain to be trusted.
    #[error(
        "the window does not observe the metric scale yet (relative standard deviation \
         {:.1} %, need at most {:.1} %): keep moving, with changes of acceleration",
        100.0 * relative_std,
        100.0 * max_relative_std
    )]
    ScaleNotObservable {
        /// `σ_s / s` of the alignment.
        relative_std: f64,
        /// The accepted maximum.
        max_relative_std: f64,
    },
    /// The gravity estimated before refinement is far from the configured norm.
    #[error(
        "visual-inertial alignment gave |g| = {norm:.3} m/s², expected {expected:.3} ± \
         {tolerance:.2}: not enough acceleration, a wrong extrinsic, or the IMU noise is large"
    )]
    GravityNormOff {
        /// The estimated norm.
        norm: f64,
        /// The configured norm.
        expected: f64,
        /// The tolerance.
        tolerance: f64,
    },
    /// The IMU preintegrations do not fit the frames.
    #[error("IMU preintegration problem: {0}")]
    Preintegration(String),
    /// A static initialisation was asked on an IMU span that moves.
    #[error(
        "the IMU is not static over the span (accelerometer std-dev {accel_std:.3} m/s², gyroscope \
         std-dev {gyro_std:.4} rad/s; limits {max_accel_std:.3} and {max_gyro_std:.4}): wait for a \
         static period or use the motion initialisation"
    )]
    NotStatic {
        /// Measured accelerometer standard deviation (m/s²).
        accel_std: f64,
        /// Measured gyroscope standard deviation (rad/s).
        gyro_std: f64,
        /// Limit (m/s²).
        max_accel_std: f64,
        /// Limit (rad/s).
        max_gyro_std: f64,
    },
    /// The mean specific force of a static span does not have the norm of gravity.
    #[error(
        "static span: mean |a| = {norm:.3} m/s² but g = {expected:.3}: the accelerometer is not \
         in m/s², is badly biased, or the platform accelerates steadily"
    )]
    StaticGravityMismatch {
        /// The measured norm.
        norm: f64,
        /// The configured gravity magnitude.
        expected: f64,
    },
}
