//! The VINS-Mono-class monocular visual-inertial estimator, as a small pipeline of parts with
//! their own options and tests:
//!
//! ```text
//! IMU samples ──► propagator (IMU-rate output)
//!      │
//!      ▼
//! feature tracks ──► feature manager ──► initialiser (static start, SfM, visual-inertial
//!                         │                alignment, extrinsic rotation)
//!                         ▼
//!                  sliding-window optimiser ──► marginalisation policy ──► failure detector
//! ```
//!
//! [`EstimatorConfig`] holds every setting, with EuRoC defaults.
//!
//! The initialiser's parts are pure functions (inputs → result, no state): [`solve_sfm`]
//! (vision-only SfM of the window), [`align_visual_inertial`] (gyroscope bias, velocities,
//! gravity, scale), [`initialize_window`] (both, in a world frame with gravity on `−z`),
//! [`refine_initial_window`] (visual-inertial BA of an initialised span),
//! [`ExtrinsicRotationEstimator`] / [`relative_rotation`] (online `q_bc`), [`imu_excitation`] /
//! [`static_initialization`] (stationary start); they fail with an [`InitializationError`].
//! [`MotionInitializer`] is the one part with state: it keeps the frames that left the
//! estimator's window so that the alignment sees a longer span.

mod config;
mod config_yaml;
mod input;

pub use config::{EstimatorConfig, ExtrinsicMode, VisualLoss};
pub use config_yaml::{
    parse_vins_mono_config, read_vins_mono_config, read_vins_mono_config_full, ConfigError,
    ConfigKey, ConfigPart, VinsMonoConfig,
};
pub use input::{InputCounts, InputGuard, InputGuardOptions, InputIssue};

mod consistency;
mod feature_manager;
mod gauge;
mod motion_only_ba;
mod track_velocity;
mod window;

pub use consistency::{nees, pose_error, NeesSummary};
pub use gauge::{gauge_correction, GIMBAL_LOCK_MARGIN_DEG};
pub use motion_only_ba::MotionOnlyBaReport;
pub use track_velocity::decorrelated_velocity;

pub use feature_manager::{
    DepthStatus, Feature, FeatureManager, FeatureManagerOptions, TrackObservation,
};
pub use window::{SlidingWindow, WindowError, WindowSolveReport, MAX_IMU_SPAN_S};
mod marginalization_policy;
pub use marginalization_policy::{
    merge_preintegrations, MarginalizationKind, MarginalizationReport,
};
#[allow(clippy::module_inception)]
mod estimator;
mod events;
mod failure;
mod keyframe_output;
mod propagator;
pub mod relocalization;
mod timing;
pub use estimator::{
    Estimator, EstimatorError, FrameResult, TruthInitializer, VisualInertialInitializer,
    WindowInitializer,
};
pub use events::{EstimatorEvent, EstimatorStatus, EventKind, WaitReason};
pub use failure::{detect_failure, FailureCheck, FailureReason};
pub use keyframe_output::{KeyframeFeature, MarginalizedKeyframe};
pub use propagator::OutputPropagator;
pub use relocalization::{
    RelocalizationFactor, RelocalizationMatch, RelocalizationOptions, RelocalizationRequest,
    RelocalizationResult,
};
pub use timing::{StageStats, StageTimings};

mod alignment;
mod extrinsic_rotation;
mod initial_ba;
mod initial_sfm;
mod initialization_error;
mod initializer;
mod static_init;

pub use alignment::{
    align_visual_inertial, solve_gyroscope_bias, tangent_basis, AlignmentOptions,
    VisualInertialAlignment,
};
pub use extrinsic_rotation::{
    relative_rotation, ExtrinsicRotationEstimator, ExtrinsicRotationOptions,
};
pub use initial_ba::{refine_initial_window, InitialBaOptions, InitialBaReport};
pub use initial_sfm::{solve_sfm, SfmOptions, SfmReprojectionCost, SfmSolution};
pub use initialization_error::InitializationError;
pub use initializer::{
    initialize_window, initialize_window_with, window_from_alignment, world_from_gravity,
    InitialWindow, MotionInitialization, MotionInitializer, MotionInitializerOptions,
};
pub use static_init::{
    gyro_excitation, imu_excitation, static_initialization, static_initialization_with,
    StaticInitialization, StaticOptions, EXCITATION_BLOCK,
};
