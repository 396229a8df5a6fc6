//! Per-pose error tables (csv) of an [`Evaluation`].

use std::fmt::Write as _;
use std::path::Path;

use super::error::EvalError;
use super::evaluation::Evaluation;

/// The per-pose csv: one row per associated pair with the reference stamp, the reference and
/// aligned-estimate positions and the ATE translation (m) and rotation (deg) errors.
pub fn format_pose_errors_csv(evaluation: &Evaluation) -> String {
    let reference = &evaluation.association.reference;
    let estimate = &evaluation.aligned_estimate;
    let mut out = String::with_capacity(reference.len() * 160);
    out.push_str(
        "timestamp_s,ref_x_m,ref_y_m,ref_z_m,est_x_m,est_y_m,est_z_m,ate_trans_m,ate_rot_deg\n",
    );
    for k in 0..reference.len() {
        let (r, e) = (
            reference.poses[k].translation,
            estimate.poses[k].translation,
        );
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            reference.timestamps[k],
            r.x,
            r.y,
            r.z,
            e.x,
            e.y,
            e.z,
            evaluation.ate.translation_m[k],
            evaluation.ate.rotation_deg[k]
        );
    }
    out
}

/// Writes [`format_pose_errors_csv`] to `path`.
pub fn write_pose_errors_csv(path: &Path, evaluation: &Evaluation) -> Result<(), EvalError> {
    std::fs::write(path, format_pose_errors_csv(evaluation)).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}
