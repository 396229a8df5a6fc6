//! Support of the `vio` runner: the driver that feeds a sequence to an estimator in time order
//! ([`run_sequence`] over the [`Odometry`] trait), and the report (evaluation with
//! [`vins::eval`], JSON, TUM trajectory, SVG plots), and the estimator adapter with the
//! runner's default configuration ([`EstimatorOdometry`], [`default_config`]).

pub mod driver;
pub mod estimator_odometry;
pub mod loop_closure;
pub mod report;

pub use driver::{
    run_sequence, Odometry, OdometryOutput, OdometryState, Progress, RunPose, StageTiming, VioRun,
};
pub use estimator_odometry::{
    crop_sequence, default_config, odometry_state, publish_frames, publish_rate, write_states,
    CovariancePose, EstimatorOdometry, StateRecord, DATASHEET_WHITE_NOISE_INFLATION,
};
pub use report::{
    build_report, evaluate_estimate, format_report, ground_truth_trajectory, longest_segment,
    motion_start, run_trajectory, write_plots, write_tum, RunEvaluation, VioReport,
    MOTION_SPEED_THRESHOLD,
};
