//! Trajectory evaluation: the numbers of evo and rpg_trajectory_evaluation, without Python.
//!
//! A trajectory is a list of stamped body poses `T_wb` ([`Trajectory`]). An evaluation
//! [`associate`]s the estimate with the reference by timestamp (evo's nearest-stamp rule,
//! optionally interpolating), [`align`]s it (none, first pose, SE(3), Sim(3) or 4-DoF
//! position+yaw, optionally on the first `n` pairs), and computes
//!
//! - the absolute trajectory error ([`absolute_trajectory_error`], evo's APE) in translation
//!   and rotation,
//! - the relative pose error ([`relative_pose_error`], evo's RPE) over steps in frames, metres
//!   or degrees,
//! - rpg's relative error over sub-trajectories of given lengths ([`sub_trajectory_errors`]),
//!
//! each summarised by [`Statistics`] (rmse, mean, median, std, min, max). [`evaluate`] runs
//! all of it and [`Evaluation::summary`] flattens the result for tables and JSON.
//!
//! ```
//! use vins::eval::{evaluate, parse_trajectory, AlignmentMethod, EvaluationOptions};
//! use std::path::Path;
//!
//! let gt = "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 1 1 0 0 0 0 1\n3 2 1 0.5 0 0 0 1\n";
//! let est = "0 5 5 0 0 0 0 1\n1 6 5 0 0 0 0 1\n2 6 6 0 0 0 0 1\n3 7 6 0.5 0 0 0 1\n";
//! let reference = parse_trajectory(gt, None, Path::new("gt.txt"))?;
//! let estimate = parse_trajectory(est, None, Path::new("est.txt"))?;
//! let mut options = EvaluationOptions::default();
//! options.alignment.method = AlignmentMethod::Se3;
//! let result = evaluate(&reference, &estimate, &options)?;
//! assert!(result.ate.translation.rmse < 1e-9);
//! assert_eq!(result.summary("est.txt").matched_poses, 4);
//! # Ok::<(), vins::eval::EvalError>(())
//! ```

pub mod alignment;
pub mod association;
pub mod ate;
pub mod error;
pub mod evaluation;
pub mod export;
pub mod format;
pub mod interpolation;
pub mod reader;
pub mod relative_error;
pub mod rpe;
pub mod statistics;
pub mod trajectory;
pub mod writer;

pub use alignment::{align, Alignment, AlignmentMethod, AlignmentOptions};
pub use association::{associate, matching_time_indices, Association, AssociationOptions};
pub use ate::{absolute_trajectory_error, AbsoluteTrajectoryError};
pub use error::EvalError;
pub use evaluation::{evaluate, Evaluation, EvaluationOptions, EvaluationSummary};
pub use export::{format_pose_errors_csv, write_pose_errors_csv};
pub use format::TrajectoryFormat;
pub use interpolation::{interpolate_at, interpolate_pose};
pub use reader::{detect_format, parse_trajectory, read_trajectory};
pub use relative_error::{
    sub_trajectory_errors, SubTrajectoryError, SubTrajectoryOptions, SubTrajectoryStatistics,
};
pub use rpe::{relative_pose_error, rpe_pairs, DeltaUnit, RelativePoseError, RpeOptions};
pub use statistics::Statistics;
pub use trajectory::Trajectory;
pub use writer::{format_trajectory, write_trajectory};
