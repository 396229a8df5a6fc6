//! Pose interpolation: linear in position, spherical-linear (slerp) in rotation.
//!
//! ```text
//! T(α) = ( q_a ⊗ Exp(α · Log(q_a⁻¹ ⊗ q_b)),  (1 − α) p_a + α p_b ),   α ∈ [0, 1]
//! ```
//!
//! `Log` returns the rotation vector of angle ≤ π, so the interpolation takes the short way
//! round whatever the signs of the stored quaternions.

use factorgraph::lie::{exp_so3, log_so3, Se3};

use super::trajectory::Trajectory;

/// `T(α)` between `a` (α = 0) and `b` (α = 1); α outside [0, 1] extrapolates.
pub fn interpolate_pose(a: &Se3, b: &Se3, alpha: f64) -> Se3 {
    let delta = log_so3(&(a.rotation.inverse() * b.rotation));
    Se3::new(
        a.rotation * exp_so3(&(alpha * delta)),
        a.translation + alpha * (b.translation - a.translation),
    )
}

/// The pose of a time-sorted `trajectory` at time `t`, interpolated between the two poses that
/// bracket it; `None` when `t` is outside `[t_first, t_last]` or the trajectory is empty.
/// Equal bracketing stamps give the earlier pose.
pub fn interpolate_at(trajectory: &Trajectory, t: f64) -> Option<Se3> {
    let stamps = &trajectory.timestamps;
    let (first, last) = (*stamps.first()?, *stamps.last()?);
    if !(t >= first && t <= last) {
        return None;
    }
    // First index with stamp ≥ t, at least 1.
    let k = stamps.partition_point(|&s| s < t).max(1);
    if k >= stamps.len() {
        return trajectory.poses.last().copied();
    }
    let (t0, t1) = (stamps[k - 1], stamps[k]);
    let alpha = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    Some(interpolate_pose(
        &trajectory.poses[k - 1],
        &trajectory.poses[k],
        alpha.clamp(0.0, 1.0),
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn interpolates_position_and_rotation() {
        let a = Se3::new(UnitQuaternion::identity(), Vector3::zeros());
        let b = Se3::new(
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0),
            Vector3::new(2.0, 0.0, 0.0),
        );
        let m = interpolate_pose(&a, &b, 0.25);
        assert!((m.translation.x - 0.5).abs() < 1e-15);
        assert!((m.rotation.angle() - 0.25).abs() < 1e-15);
        // The sign of a stored quaternion does not matter.
        let b_neg = Se3::new(
            UnitQuaternion::new_unchecked(-b.rotation.into_inner()),
            b.translation,
        );
        let m_neg = interpolate_pose(&a, &b_neg, 0.25);
        assert!(m_neg.rotation.angle_to(&m.rotation) < 1e-12);
    }

    #[test]
    fn interpolates_in_time() {
        let poses = (0..3)
            .map(|i| Se3::new(UnitQuaternion::identity(), Vector3::new(i as f64, 0.0, 0.0)))
            .collect();
        let t = Trajectory::new(vec![0.0, 1.0, 3.0], poses).unwrap();
        assert_eq!(interpolate_at(&t, 2.0).unwrap().translation.x, 1.5);
        assert_eq!(interpolate_at(&t, 0.0).unwrap().translation.x, 0.0);
        assert_eq!(interpolate_at(&t, 3.0).unwrap().translation.x, 2.0);
        assert!(interpolate_at(&t, 3.5).is_none());
        assert!(interpolate_at(&t, -0.1).is_none());
        assert!(interpolate_at(&Trajectory::default(), 0.0).is_none());
    }
}
