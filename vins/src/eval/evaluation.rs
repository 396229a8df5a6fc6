//! One call from two trajectories to every number: association → alignment → ATE, RPE and
//! sub-trajectory errors, with a flat [`EvaluationSummary`] for tables and JSON.

use serde::{Deserialize, Serialize};

use super::alignment::{align, Alignment, AlignmentOptions};
use super::association::{associate, Association, AssociationOptions};
use super::ate::{absolute_trajectory_error, AbsoluteTrajectoryError};
use super::error::EvalError;
use super::relative_error::{
    sub_trajectory_errors, SubTrajectoryError, SubTrajectoryOptions, SubTrajectoryStatistics,
};
use super::rpe::{relative_pose_error, RelativePoseError, RpeOptions};
use super::trajectory::Trajectory;

/// Everything [`evaluate`] does, in one options struct.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct EvaluationOptions {
    /// Timestamp association.
    pub association: AssociationOptions,
    /// Alignment of the estimate.
    pub alignment: AlignmentOptions,
    /// evo-style relative pose error.
    pub rpe: RpeOptions,
    /// rpg-style relative error over sub-trajectories.
    pub sub_trajectories: SubTrajectoryOptions,
}

impl EvaluationOptions {
    /// Validates every part.
    pub fn validate(&self) -> Result<(), EvalError> {
        self.association.validate()?;
        self.rpe.validate()?;
        self.sub_trajectories.validate()
    }
}

/// The full result of evaluating one estimate against a reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The associated pairs (reference and unaligned estimate).
    pub association: Association,
    /// The fitted alignment.
    pub alignment: Alignment,
    /// The associated estimate in the reference's world frame.
    pub aligned_estimate: Trajectory,
    /// Absolute trajectory error.
    pub ate: AbsoluteTrajectoryError,
    /// evo-style RPE; `None` when the trajectory is too short for its `δ`.
    pub rpe: Option<RelativePoseError>,
    /// rpg-style errors, one entry per sub-trajectory length.
    pub sub_trajectories: Vec<SubTrajectoryError>,
    /// Path length of the associated reference (m).
    pub path_length_m: f64,
    /// Duration of the associated reference (s).
    pub duration_s: f64,
}

/// Evaluates `estimate` against `reference` with `options`.
///
/// Errors from association (no matches) and alignment (too few or degenerate poses) are
/// returned; an RPE whose `δ` selects no pair is reported as `rpe = None`.
pub fn evaluate(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: &EvaluationOptions,
) -> Result<Evaluation, EvalError> {
    options.validate()?;
    let association = associate(reference, estimate, &options.association)?;
    let alignment = align(
        &association.reference,
        &association.estimate,
        &options.alignment,
    )?;
    let aligned_estimate = alignment.apply(&association.estimate);
    let ate = absolute_trajectory_error(&association.reference, &aligned_estimate)?;
    let rpe = match relative_pose_error(&association.reference, &aligned_estimate, &options.rpe) {
        Ok(r) => Some(r),
        Err(EvalError::NotEnoughPoses { .. }) => None,
        Err(e) => return Err(e),
    };
    let sub_trajectories = sub_trajectory_errors(
        &association.reference,
        &aligned_estimate,
        &options.sub_trajectories,
    )?;
    Ok(Evaluation {
        path_length_m: association.reference.path_length(),
        duration_s: association.reference.duration(),
        association,
        alignment,
        aligned_estimate,
        ate,
        rpe,
        sub_trajectories,
    })
}

/// The flat summary of an [`Evaluation`]: the numbers of a results table, with the JSON keys
/// of `traj-eval --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationSummary {
    /// Name of the estimate (usually its file).
    pub estimate: String,
    /// Alignment method name.
    pub alignment: String,
    /// Pairs used by the alignment.
    pub alignment_poses: usize,
    /// Associated pairs.
    pub matched_poses: usize,
    /// Poses of the estimate.
    pub estimate_poses: usize,
    /// Poses of the reference.
    pub reference_poses: usize,
    /// ATE translation RMSE (m).
    pub ate_rmse_m: f64,
    /// ATE translation mean (m).
    pub ate_mean_m: f64,
    /// ATE translation median (m).
    pub ate_median_m: f64,
    /// ATE translation standard deviation (m).
    pub ate_std_m: f64,
    /// ATE translation minimum (m).
    pub ate_min_m: f64,
    /// ATE translation maximum (m).
    pub ate_max_m: f64,
    /// ATE rotation RMSE (deg).
    pub ate_rot_rmse_deg: f64,
    /// ATE rotation mean (deg).
    pub ate_rot_mean_deg: f64,
    /// ATE rotation median (deg).
    pub ate_rot_median_deg: f64,
    /// ATE rotation standard deviation (deg).
    pub ate_rot_std_deg: f64,
    /// ATE rotation minimum (deg).
    pub ate_rot_min_deg: f64,
    /// ATE rotation maximum (deg).
    pub ate_rot_max_deg: f64,
    /// Alignment scale `s` (1 unless Sim(3)).
    pub scale: f64,
    /// Path length of the associated reference (m).
    pub path_length_m: f64,
    /// Duration of the associated reference (s).
    pub duration_s: f64,
    /// `ate_rmse_m / path_length_m` (0 for a zero-length path).
    pub ate_rmse_per_path_length: f64,
    /// RPE step `δ`.
    pub rpe_delta: f64,
    /// RPE step unit (`f`, `m`, `deg`).
    pub rpe_delta_unit: String,
    /// Whether the RPE used all pairs.
    pub rpe_all_pairs: bool,
    /// Number of RPE pairs (0 when `δ` is too long).
    pub rpe_pairs: usize,
    /// RPE translation RMSE (m).
    pub rpe_trans_rmse_m: Option<f64>,
    /// RPE translation mean (m).
    pub rpe_trans_mean_m: Option<f64>,
    /// RPE translation median (m).
    pub rpe_trans_median_m: Option<f64>,
    /// RPE translation standard deviation (m).
    pub rpe_trans_std_m: Option<f64>,
    /// RPE translation maximum (m).
    pub rpe_trans_max_m: Option<f64>,
    /// RPE rotation RMSE (deg).
    pub rpe_rot_rmse_deg: Option<f64>,
    /// RPE rotation mean (deg).
    pub rpe_rot_mean_deg: Option<f64>,
    /// RPE rotation median (deg).
    pub rpe_rot_median_deg: Option<f64>,
    /// RPE rotation standard deviation (deg).
    pub rpe_rot_std_deg: Option<f64>,
    /// RPE rotation maximum (deg).
    pub rpe_rot_max_deg: Option<f64>,
    /// rpg-style relative errors, one entry per sub-trajectory length.
    pub relative_errors: Vec<SubTrajectoryStatistics>,
}

impl Evaluation {
    /// The flat summary, naming the estimate `estimate`.
    pub fn summary(&self, estimate: &str) -> EvaluationSummary {
        let (t, r) = (&self.ate.translation, &self.ate.rotation);
        let rpe_t = self.rpe.as_ref().map(|e| e.translation);
        let rpe_r = self.rpe.as_ref().map(|e| e.rotation);
        let options = self.rpe.as_ref().map(|e| e.options).unwrap_or_default();
        EvaluationSummary {
            estimate: estimate.to_string(),
            alignment: self.alignment.method.name().to_string(),
            alignment_poses: self.alignment.poses_used,
            matched_poses: self.association.matched(),
            estimate_poses: self.association.estimate_poses,
            reference_poses: self.association.reference_poses,
            ate_rmse_m: t.rmse,
            ate_mean_m: t.mean,
            ate_median_m: t.median,
            ate_std_m: t.std,
            ate_min_m: t.min,
            ate_max_m: t.max,
            ate_rot_rmse_deg: r.rmse,
            ate_rot_mean_deg: r.mean,
            ate_rot_median_deg: r.median,
            ate_rot_std_deg: r.std,
            ate_rot_min_deg: r.min,
            ate_rot_max_deg: r.max,
            scale: self.alignment.scale,
            path_length_m: self.path_length_m,
            duration_s: self.duration_s,
            ate_rmse_per_path_length: if self.path_length_m > 0.0 {
                t.rmse / self.path_length_m
            } else {
                0.0
            },
            rpe_delta: options.delta,
            rpe_delta_unit: options.unit.name().to_string(),
            rpe_all_pairs: options.all_pairs,
            rpe_pairs: self.rpe.as_ref().map_or(0, |e| e.pairs.len()),
            rpe_trans_rmse_m: rpe_t.map(|s| s.rmse),
            rpe_trans_mean_m: rpe_t.map(|s| s.mean),
            rpe_trans_median_m: rpe_t.map(|s| s.median),
            rpe_trans_std_m: rpe_t.map(|s| s.std),
            rpe_trans_max_m: rpe_t.map(|s| s.max),
            rpe_rot_rmse_deg: rpe_r.map(|s| s.rmse),
            rpe_rot_mean_deg: rpe_r.map(|s| s.mean),
            rpe_rot_median_deg: rpe_r.map(|s| s.median),
            rpe_rot_std_deg: rpe_r.map(|s| s.std),
            rpe_rot_max_deg: rpe_r.map(|s| s.max),
            relative_errors: self
                .sub_trajectories
                .iter()
                .map(|s| s.statistics())
                .collect(),
        }
    }
}
