//! Roll, pitch and yaw (intrinsic Z-Y-X Euler angles, VINS-Mono's `ypr2R` / `R2ypr`).
//!
//! `R(φ, θ, ψ) = Rz(ψ)·Ry(θ)·Rx(φ)`: roll `φ` about x, pitch `θ` about y, yaw `ψ` about z, all
//! in radians; for a body orientation `R_wb` the yaw is the heading in the world frame. The
//! same convention as nalgebra's `UnitQuaternion::from_euler_angles(roll, pitch, yaw)`.

use nalgebra::{Matrix3, UnitQuaternion};

/// `R(φ, θ, ψ) = Rz(ψ)·Ry(θ)·Rx(φ)` (roll φ, pitch θ, yaw ψ, radians).
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// The unit quaternion of [`rotation_from_rpy`].
pub fn quaternion_from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// `(roll, pitch, yaw)` of a rotation matrix, the inverse of [`rotation_from_rpy`] with
/// `pitch ∈ [−π/2, π/2]` and roll, yaw in `(−π, π]`: `ψ = atan2(r₁₀, r₀₀)`,
/// `θ = atan2(−r₂₀, r₀₀ cos ψ + r₁₀ sin ψ)`, `φ = atan2(r₀₂ sin ψ − r₁₂ cos ψ, r₁₁ cos ψ − r₀₁ sin ψ)`
/// (VINS-Mono's `R2ypr`, stable at the gimbal lock where yaw and roll are not separable).
pub fn rpy_from_rotation(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let (sy, cy) = yaw.sin_cos();
    let pitch = (-r[(2, 0)]).atan2(r[(0, 0)] * cy + r[(1, 0)] * sy);
    let roll = (r[(0, 2)] * sy - r[(1, 2)] * cy).atan2(r[(1, 1)] * cy - r[(0, 1)] * sy);
    (roll, pitch, yaw)
}

/// `(roll, pitch, yaw)` of a unit quaternion (see [`rpy_from_rotation`]).
pub fn rpy_from_quaternion(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    rpy_from_rotation(&q.to_rotation_matrix().into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn lie_rpy_round_trip_and_nalgebra() {
        for &(r, p, y) in &[
            (0.0, 0.0, 0.0),
            (0.1, -0.2, 0.3),
            (-2.0, 1.2, 3.0),
            (3.0, -1.5, -2.9),
        ] {
            let m = rotation_from_rpy(r, p, y);
            let elementary = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), y)
                * nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), p)
                * nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), r);
            assert!((m - elementary.into_inner()).norm() < 1e-14);
            let q = quaternion_from_rpy(r, p, y);
            assert!((q.to_rotation_matrix().into_inner() - m).norm() < 1e-14);
            let (r2, p2, y2) = rpy_from_rotation(&m);
            assert!((r2 - r).abs() < 1e-12 && (p2 - p).abs() < 1e-12 && (y2 - y).abs() < 1e-12);
            let (r3, p3, y3) = rpy_from_quaternion(&q);
            assert!((r3 - r).abs() < 1e-12 && (p3 - p).abs() < 1e-12 && (y3 - y).abs() < 1e-12);
        }
        // At the gimbal lock the angles are not unique but must reproduce the rotation.
        let m = rotation_from_rpy(0.4, std::f64::consts::FRAC_PI_2, 0.1);
        let (r, p, y) = rpy_from_rotation(&m);
        assert!((rotation_from_rpy(r, p, y) - m).norm() < 1e-12);
    }
}
