//! The 4-DOF gauge of a visual-inertial window: re-anchoring after a solve (VINS-Mono's
//! `double2vector`).
//!
//! With gravity known, a visual-inertial window is observable only up to a rotation about the
//! world `z` axis (yaw) and a translation: the costs of the IMU factors, of the unit-sphere
//! projections and (up to its linearisation) of the marginal prior do not change when every pose
//! `T_wbk` is replaced by `G · T_wbk` and every velocity `v_wbk` by `R_G · v_wbk`, with
//! `G = (R_z(ψ), t)`. The solver may therefore move the window along these directions (the prior
//! holds them only as firmly as the information inherited from the first anchor, which decays).
//! After each solve the window is moved back so that its **oldest** frame keeps the yaw and the
//! position it had before the solve:
//!
//! ```text
//! ψ₀, p₀        yaw and position of the oldest frame before the solve
//! ψ₀', p₀'      after the solve
//! R_G = R_z(ψ₀ − ψ₀'),   t_G = p₀ − R_G p₀'
//! T_wbk ← (R_G, t_G) · T_wbk,   v_wbk ← R_G v_wbk           for every frame k
//! ```
//!
//! Near the gimbal lock of the Z-Y-X angles (`|pitch| ≈ 90°` before or after the solve, within
//! [`GIMBAL_LOCK_MARGIN_DEG`]) yaw and roll are not separable; there, as VINS-Mono does, the full
//! rotation `R_G = R_wb0 · R_wb0'ᵀ` is applied (the oldest frame keeps its whole orientation).
//! Inverse depths (in their anchor frames), the extrinsic `T_bc`, the time offset and the biases
//! are invariant and untouched.
//!
//! The estimator applies it only with
//! [`EstimatorConfig::reanchor_gauge`](super::EstimatorConfig::reanchor_gauge) (off by default:
//! this window holds its oldest pose constant until the first marginal prior, and the prior then
//! holds the gauge, so moving the window back works against the prior; measured there).

use factorgraph::lie::{rpy_from_quaternion, Se3};
use nalgebra::{UnitQuaternion, Vector3};

use super::window::{SlidingWindow, WindowError};

/// Margin (deg) around `|pitch| = 90°` inside which the full rotation is re-anchored (VINS-Mono:
/// 1°).
pub const GIMBAL_LOCK_MARGIN_DEG: f64 = 1.0;

/// The world transform `G` that brings the oldest frame's pose `after` (post-solve) back to the
/// yaw and position of `before` (pre-solve), keeping its roll and pitch (see the module docs).
pub fn gauge_correction(before: &Se3, after: &Se3) -> Se3 {
    let (_, pitch_before, yaw_before) = rpy_from_quaternion(&before.rotation);
    let (_, pitch_after, yaw_after) = rpy_from_quaternion(&after.rotation);
    let near_lock = |pitch: f64| (pitch.abs().to_degrees() - 90.0).abs() < GIMBAL_LOCK_MARGIN_DEG;
    let rotation = if near_lock(pitch_before) || near_lock(pitch_after) {
        before.rotation * after.rotation.inverse()
    } else {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_before - yaw_after)
    };
    let translation = before.translation - rotation * after.translation;
    Se3::new(rotation, translation)
}

impl SlidingWindow {
    /// Applies the world transform `g` to every frame of the window: `T_wbk ← g · T_wbk`,
    /// `v_wbk ← R_g v_wbk` (biases, inverse depths, extrinsic and time offset unchanged).
    pub fn transform_world(&mut self, g: &Se3) -> Result<(), WindowError> {
        for k in 0..self.len() {
            let mut x = self.state(k)?;
            x.t_wb = *g * x.t_wb;
            x.v_wb = g.rotation * x.v_wb;
            self.set_state(k, &x)?;
        }
        Ok(())
    }

    /// Re-anchors the 4-DOF gauge after a solve: `oldest_before` is the pose `T_wb0` of the
    /// oldest frame before the solve; the whole window is moved by
    /// [`gauge_correction`]`(oldest_before, T_wb0')` (see the module docs). Returns the applied
    /// transform.
    pub fn reanchor_gauge(&mut self, oldest_before: &Se3) -> Result<Se3, WindowError> {
        let after = self.state(0)?.t_wb;
        let g = gauge_correction(oldest_before, &after);
        self.transform_world(&g)?;
        Ok(g)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use factorgraph::lie::quaternion_from_rpy;

    #[test]
    fn gauge_correction_restores_yaw_and_position_and_keeps_tilt() {
        let before = Se3::new(
            quaternion_from_rpy(0.1, -0.2, 2.5),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let after = Se3::new(
            quaternion_from_rpy(0.12, -0.19, 2.9),
            Vector3::new(1.3, 1.8, 3.1),
        );
        let g = gauge_correction(&before, &after);
        let fixed = g * after;
        let (r, p, y) = rpy_from_quaternion(&fixed.rotation);
        let (r_a, p_a, _) = rpy_from_quaternion(&after.rotation);
        let (_, _, y_b) = rpy_from_quaternion(&before.rotation);
        assert!((y - y_b).abs() < 1e-12, "yaw {y} vs {y_b}");
        assert!((r - r_a).abs() < 1e-12 && (p - p_a).abs() < 1e-12);
        assert!((fixed.translation - before.translation).norm() < 1e-12);
        // A rotation about z only.
        assert!(g
            .rotation
            .axis()
            .is_some_and(|a| (a.z.abs() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn gauge_correction_at_the_gimbal_lock_restores_the_whole_rotation() {
        let before = Se3::new(
            quaternion_from_rpy(0.3, 89.5_f64.to_radians(), 1.0),
            Vector3::new(0.0, 1.0, 0.0),
        );
        let after = Se3::new(
            quaternion_from_rpy(0.2, 89.7_f64.to_radians(), 1.4),
            Vector3::new(0.5, 1.0, 0.2),
        );
        let fixed = gauge_correction(&before, &after) * after;
        assert!(fixed.rotation.angle_to(&before.rotation) < 1e-12);
        assert!((fixed.translation - before.translation).norm() < 1e-12);
    }
}
