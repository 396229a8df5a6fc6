//! SE(2): rigid transforms in the plane, and angle wrapping.

use std::f64::consts::PI;
use std::ops::Mul;

use nalgebra::{Matrix2, Vector2, Vector3};

use crate::Scalar;

/// Wraps an angle to `(−π, π]`, for `f64` and for jets (the derivative is that of the
/// identity: wrapping subtracts a constant multiple of 2π). Non-finite input is returned
/// unchanged.
pub fn wrap_angle<T: Scalar>(theta: T) -> T {
    let v = theta.value();
    let w = wrap_angle_f64(v);
    if w == v {
        theta
    } else {
        // (θ − v) is exactly zero in the value part, so the result's value is exactly w.
        theta - v + w
    }
}

fn wrap_angle_f64(theta: f64) -> f64 {
    if (-PI..=PI).contains(&theta) && theta != -PI {
        return theta;
    }
    if !theta.is_finite() {
        return theta;
    }
    let r = (theta + PI).rem_euclid(2.0 * PI) - PI;
    if r <= -PI {
        PI
    } else {
        r
    }
}

/// The 2×2 rotation by `theta`.
pub fn rotation_2d(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// `(sin φ/φ, (1 − cos φ)/φ)`, the entries of the SE(2) `V(φ) = [[a, −b], [b, a]]`.
pub(crate) fn se2_v_coefficients(phi: f64) -> (f64, f64) {
    let phi_sq = phi * phi;
    if phi_sq < 1e-4 {
        (
            1.0 - phi_sq / 6.0 + phi_sq * phi_sq / 120.0,
            phi * (0.5 - phi_sq / 24.0 + phi_sq * phi_sq / 720.0),
        )
    } else {
        // 1 − cos φ = 2 sin²(φ/2) avoids cancellation.
        let sh = (0.5 * phi).sin();
        (phi.sin() / phi, 2.0 * sh * sh / phi)
    }
}

/// `V(φ) ρ` with `V(φ) = [[sin φ/φ, −(1 − cos φ)/φ], [(1 − cos φ)/φ, sin φ/φ]]`.
pub(crate) fn se2_v_times(phi: f64, rho: &Vector2<f64>) -> Vector2<f64> {
    let (a, b) = se2_v_coefficients(phi);
    Vector2::new(a * rho.x - b * rho.y, b * rho.x + a * rho.y)
}

/// `V(φ)⁻¹ t = [[a, b], [−b, a]] t / (a² + b²)` (invertible for `|φ| < 2π`).
pub(crate) fn se2_v_inverse_times(phi: f64, t: &Vector2<f64>) -> Vector2<f64> {
    let (a, b) = se2_v_coefficients(phi);
    let d = a * a + b * b;
    Vector2::new((a * t.x + b * t.y) / d, (-b * t.x + a * t.y) / d)
}

/// A planar rigid transform `T_ab = (R(θ_ab), t_ab)` mapping points in frame `b` to frame `a`:
/// `p_a = R(θ) p_b + t`.
///
/// Tangent vectors are `ξ = [ρ_x, ρ_y, φ]`, `Exp(ξ) = (R(φ), V(φ) ρ)` with
/// `V(φ) = [[sin φ/φ, −(1 − cos φ)/φ], [(1 − cos φ)/φ, sin φ/φ]]`. The angle is kept in `(−π, π]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Se2 {
    /// `t_ab`.
    pub translation: Vector2<f64>,
    /// `θ_ab` in radians.
    pub angle: f64,
}

impl Default for Se2 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se2 {
    /// `(x, y, θ)`; `θ` is wrapped to `(−π, π]`.
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            translation: Vector2::new(x, y),
            angle: wrap_angle(theta),
        }
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self::new(0.0, 0.0, 0.0)
    }

    /// `R(θ)`.
    pub fn rotation_matrix(&self) -> Matrix2<f64> {
        rotation_2d(self.angle)
    }

    /// `T_ac = T_ab · T_bc = (θ_ab + θ_bc, R(θ_ab) t_bc + t_ab)`.
    pub fn compose(&self, other: &Se2) -> Se2 {
        let t = self.rotation_matrix() * other.translation + self.translation;
        Se2::new(t.x, t.y, self.angle + other.angle)
    }

    /// `T_ab⁻¹ = (−θ, −R(θ)ᵀ t)`.
    pub fn inverse(&self) -> Se2 {
        let t = -(self.rotation_matrix().transpose() * self.translation);
        Se2::new(t.x, t.y, -self.angle)
    }

    /// Transforms a point: `p_a = R(θ) p_b + t`.
    pub fn transform_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.rotation_matrix() * p + self.translation
    }

    /// The group action, the same as [`transform_point`](Se2::transform_point).
    pub fn act(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.transform_point(p)
    }

    /// The inverse transform of a point, `p_b = R(θ)ᵀ (p_a − t)` (for a robot pose `T_wb`: a
    /// world landmark's position relative to the robot, in its body frame).
    pub fn inverse_transform_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.rotation_matrix().transpose() * (p - self.translation)
    }

    /// The exponential map `[ρ, φ] ↦ (V(φ) ρ, φ)`.
    pub fn exp(xi: &Vector3<f64>) -> Se2 {
        let t = se2_v_times(xi.z, &Vector2::new(xi.x, xi.y));
        Se2::new(t.x, t.y, xi.z)
    }

    /// The logarithm map `(t, θ) ↦ [V(θ)⁻¹ t, θ]` with `θ ∈ (−π, π]`.
    pub fn log(&self) -> Vector3<f64> {
        let phi = wrap_angle(self.angle);
        let rho = se2_v_inverse_times(phi, &self.translation);
        Vector3::new(rho.x, rho.y, phi)
    }
}

impl Mul for Se2 {
    type Output = Se2;
    /// [`Se2::compose`].
    fn mul(self, rhs: Se2) -> Se2 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lie_wrap_angle() {
        assert_eq!(wrap_angle(0.5), 0.5);
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_angle(-PI - 0.1) - (PI - 0.1)).abs() < 1e-12);
        assert!((wrap_angle(100.0) - (100.0 - 32.0 * PI)).abs() < 1e-12);
        assert!(wrap_angle(f64::NAN).is_nan());
        for k in -20..20 {
            let w = wrap_angle(k as f64 * 0.77);
            assert!(w > -PI && w <= PI);
        }
        // Jets: the value is wrapped exactly, the derivative passes through.
        let j = wrap_angle(crate::Jet::<1>::variable(3.0 * PI + 0.25, 0));
        assert_eq!(j.a, wrap_angle(3.0 * PI + 0.25));
        assert_eq!(j.v[0], 1.0);
    }

    #[test]
    fn lie_se2_exp_log_round_trip() {
        for &(x, y, phi) in &[
            (0.0, 0.0, 0.0),
            (1.0, -2.0, 1e-9),
            (1.0, -2.0, 1e-3),
            (0.5, 0.3, 1.0),
            (-3.0, 0.3, -2.5),
            (0.2, 0.1, PI - 1e-6),
        ] {
            let xi = Vector3::new(x, y, phi);
            let back = Se2::exp(&xi).log();
            assert!((back - xi).norm() < 1e-12, "{xi:?} -> {back:?}");
        }
    }

    #[test]
    fn lie_se2_exp_matches_matrix_exponential() {
        let xi: Vector3<f64> = Vector3::new(0.7, -1.2, 2.1);
        let a = nalgebra::Matrix3::new(0.0, -xi.z, xi.x, xi.z, 0.0, xi.y, 0.0, 0.0, 0.0);
        let mut term = nalgebra::Matrix3::<f64>::identity();
        let mut sum = term;
        for k in 1..40 {
            term = term * a / k as f64;
            sum += term;
        }
        let t = Se2::exp(&xi);
        assert!((sum[(0, 2)] - t.translation.x).abs() < 1e-12);
        assert!((sum[(1, 2)] - t.translation.y).abs() < 1e-12);
        assert!((sum[(1, 0)] - t.angle.sin()).abs() < 1e-12);
    }

    #[test]
    fn lie_se2_group_operations() {
        let a = Se2::new(1.0, 2.0, 0.5);
        let b = Se2::new(-0.5, 0.3, 3.0);
        let p = Vector2::new(0.3, -1.0);
        assert!(
            ((a * b).transform_point(&p) - a.transform_point(&b.transform_point(&p))).norm()
                < 1e-12
        );
        assert!((a.inverse_transform_point(&a.transform_point(&p)) - p).norm() < 1e-12);
        let id = a.compose(&a.inverse());
        assert!(id.angle.abs() < 1e-12 && id.translation.norm() < 1e-12);
        assert!((a * b).angle > -PI && (a * b).angle <= PI);
        assert_eq!(Se2::default(), Se2::identity());
    }
}
