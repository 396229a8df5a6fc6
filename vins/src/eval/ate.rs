//! Absolute trajectory error (evo's APE) of an aligned estimate against its reference.
//!
//! For each associated pair `k` (reference `T_rb,k`, aligned estimate `T̂_rb,k`):
//!
//! ```text
//! e_t,k = |p̂_k − p_k|                    (m)
//! e_R,k = |Log(R̂_kᵀ R_k)| · 180/π         (deg; evo's "rotation angle in degrees")
//! ```

use factorgraph::lie::log_so3;

use super::error::EvalError;
use super::statistics::Statistics;
use super::trajectory::Trajectory;

/// Per-pose absolute errors and their statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct AbsoluteTrajectoryError {
    /// `e_t,k` (m).
    pub translation_m: Vec<f64>,
    /// `e_R,k` (deg).
    pub rotation_deg: Vec<f64>,
    /// Statistics of `translation_m`.
    pub translation: Statistics,
    /// Statistics of `rotation_deg`.
    pub rotation: Statistics,
}

/// The absolute errors of `aligned_estimate` against `reference` (associated, same length).
pub fn absolute_trajectory_error(
    reference: &Trajectory,
    aligned_estimate: &Trajectory,
) -> Result<AbsoluteTrajectoryError, EvalError> {
    if reference.len() != aligned_estimate.len() {
        return Err(EvalError::LengthMismatch {
            reference: reference.len(),
            estimate: aligned_estimate.len(),
        });
    }
    let translation_m: Vec<f64> = reference
        .poses
        .iter()
        .zip(&aligned_estimate.poses)
        .map(|(r, e)| (e.translation - r.translation).norm())
        .collect();
    let rotation_deg: Vec<f64> = reference
        .poses
        .iter()
        .zip(&aligned_estimate.poses)
        .map(|(r, e)| {
            log_so3(&(e.rotation.inverse() * r.rotation))
                .norm()
                .to_degrees()
        })
        .collect();
    let not_enough = || EvalError::NotEnoughPoses {
        what: "absolute trajectory error",
        needed: 1,
        got: 0,
    };
    Ok(AbsoluteTrajectoryError {
        translation: Statistics::compute(&translation_m).ok_or_else(not_enough)?,
        rotation: Statistics::compute(&rotation_deg).ok_or_else(not_enough)?,
        translation_m,
        rotation_deg,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use factorgraph::lie::Se3;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn errors_of_a_shifted_and_rotated_copy() {
        let reference = Trajectory::new(vec![0.0, 1.0], vec![Se3::identity(); 2]).unwrap();
        let moved = Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.1),
            Vector3::new(0.0, 3.0, 4.0),
        );
        let estimate = Trajectory::new(vec![0.0, 1.0], vec![Se3::identity(), moved]).unwrap();
        let ate = absolute_trajectory_error(&reference, &estimate).unwrap();
        assert_eq!(ate.translation_m, vec![0.0, 5.0]);
        assert!((ate.rotation_deg[1] - 0.1f64.to_degrees()).abs() < 1e-12);
        assert!((ate.translation.rmse - (12.5f64).sqrt()).abs() < 1e-12);
        assert!(absolute_trajectory_error(&reference, &estimate.head(1)).is_err());
        let empty = Trajectory::default();
        assert!(matches!(
            absolute_trajectory_error(&empty, &empty),
            Err(EvalError::NotEnoughPoses { .. })
        ));
    }
}
