//! Rigid-body pose type and small SO(3) / SE(3) helpers.
//!
//! # Frame convention
//!
//! A [`Pose`] named `T_ab` maps coordinates expressed in frame `b` into frame `a`:
//!
//! ```text
//! X_a = R_ab * X_b + t_ab
//! ```
//!
//! Camera poses used by the PnP / triangulation solvers are `T_cw` (world → camera):
//! `X_c = R_cw X_w + t_cw`; the camera centre in the world is `C_w = -R_cwᵀ t_cw`.
//! Relative poses returned by the essential-matrix code are `T_21` (camera 1 → camera 2):
//! `X_2 = R_21 X_1 + t_21`.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

/// A rigid transformation `X_a = rotation * X_b + translation` (see the module docs for the
/// naming convention `T_ab`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation matrix `R_ab` (orthonormal, determinant +1).
    pub rotation: Matrix3<f64>,
    /// Translation `t_ab` (origin of frame `b` expressed in frame `a`).
    pub translation: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// Creates a pose from a rotation matrix and a translation.
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// The identity transformation.
    pub fn identity() -> Self {
        Self::new(Matrix3::identity(), Vector3::zeros())
    }

    /// Applies the transformation: `X_a = R X_b + t`.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// Inverse transformation `T_ba = T_ab⁻¹ = (Rᵀ, −Rᵀ t)`.
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self::new(rt, -(rt * self.translation))
    }

    /// Composition `T_ac = T_ab * T_bc` (`self` is `T_ab`, `other` is `T_bc`).
    pub fn compose(&self, other: &Pose) -> Self {
        Self::new(
            self.rotation * other.rotation,
            self.rotation * other.translation + self.translation,
        )
    }

    /// Origin of frame `a` expressed in frame `b`, `−Rᵀ t`; for a camera pose `T_cw` this is
    /// the camera centre in the world, `C_w = −R_cwᵀ t_cw`.
    pub fn center(&self) -> Vector3<f64> {
        -(self.rotation.transpose() * self.translation)
    }

    /// Rotation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.rotation))
    }

    /// Converts to a nalgebra [`Isometry3`].
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), self.quaternion())
    }

    /// Builds a pose from a nalgebra [`Isometry3`].
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        Self::new(
            iso.rotation.to_rotation_matrix().into_inner(),
            iso.translation.vector,
        )
    }

    /// Right perturbation on SE(3): `T ⊞ δ = T · Exp(δ)` with `δ = (ρ, φ)` (translation
    /// part first, rotation part second), using the exact SE(3) exponential
    /// `Exp(δ) = (Exp_SO3(φ), V(φ) ρ)`.
    pub fn retract_right(&self, rho: &Vector3<f64>, phi: &Vector3<f64>) -> Self {
        let dr = so3_exp(phi);
        let dt = so3_left_jacobian(phi) * rho;
        Self::new(self.rotation * dr, self.rotation * dt + self.translation)
    }

    /// Angle (radians) of the relative rotation `R_selfᵀ R_other`.
    pub fn rotation_angle_to(&self, other: &Pose) -> f64 {
        rotation_angle(&(self.rotation.transpose() * other.rotation))
    }
}

/// Skew-symmetric matrix `[v]ₓ` such that `[v]ₓ w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// SO(3) exponential (Rodrigues): `Exp(φ) = I + sinθ/θ [φ]ₓ + (1−cosθ)/θ² [φ]ₓ²`, `θ = |φ|`.
pub fn so3_exp(phi: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*phi).into_inner()
}

/// SO(3) logarithm: the rotation vector `φ` with `Exp(φ) = R` (|φ| ≤ π).
///
/// Robust for slightly non-orthonormal input and for angles near 0 and π:
/// `θ = atan2(|w|, (tr R − 1)/2)` with `w = vee(R − Rᵀ)/2 = sinθ · a`.
pub fn so3_log(r: &Matrix3<f64>) -> Vector3<f64> {
    let w = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        );
    let cos = (0.5 * (r.trace() - 1.0)).clamp(-1.0, 1.0);
    let sin = w.norm();
    let theta = sin.atan2(cos);
    if theta < 1e-8 {
        return w;
    }
    if std::f64::consts::PI - theta > 1e-6 {
        return w * (theta / sin);
    }
    // Near π: (R + Rᵀ)/2 − cosθ I = (1 − cosθ) a aᵀ.
    let b = 0.5 * (r + r.transpose()) - Matrix3::identity() * cos;
    let k = b.diagonal().imax();
    let col = b.column(k).into_owned();
    let norm = col.norm();
    if norm <= 0.0 {
        return w;
    }
    let mut axis = col / norm;
    if axis.dot(&w) < 0.0 {
        axis = -axis;
    }
    axis * theta
}

/// Left Jacobian of SO(3), `V(φ) = I + (1−cosθ)/θ² [φ]ₓ + (θ−sinθ)/θ³ [φ]ₓ²`.
pub fn so3_left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = phi.norm_squared();
    let k = skew(phi);
    if theta2 < 1e-12 {
        return Matrix3::identity() + 0.5 * k + (1.0 / 6.0) * k * k;
    }
    let theta = theta2.sqrt();
    Matrix3::identity()
        + ((1.0 - theta.cos()) / theta2) * k
        + ((theta - theta.sin()) / (theta2 * theta)) * k * k
}

/// Rotation angle `θ ∈ [0, π]` of a rotation matrix, `cos θ = (tr R − 1)/2` (clamped).
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    so3_log(r).norm()
}

/// Pinhole projection onto the normalised image plane, `π(X) = (X/Z, Y/Z)`;
/// `None` if `Z ≤ 0`.
pub fn project(p: &Vector3<f64>) -> Option<Vector2<f64>> {
    if p.z > 0.0 {
        Some(Vector2::new(p.x / p.z, p.y / p.z))
    } else {
        None
    }
}

/// `true` if all components are finite.
pub(crate) fn is_finite3(v: &Vector3<f64>) -> bool {
    v.x.is_finite() && v.y.is_finite() && v.z.is_finite()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn pose_inverse_compose_and_retraction() {
        let t = Pose::new(
            so3_exp(&Vector3::new(0.3, -0.2, 0.5)),
            Vector3::new(1.0, 2.0, -3.0),
        );
        let id = t.compose(&t.inverse());
        assert!((id.rotation - Matrix3::identity()).norm() < 1e-14);
        assert!(id.translation.norm() < 1e-14);
        // A small right perturbation changes the transform of a point by R (ρ + φ × X).
        let x = Vector3::new(0.4, -1.0, 2.0);
        let (rho, phi) = (
            Vector3::new(1e-7, -2e-7, 3e-7),
            Vector3::new(-1e-7, 2e-7, 1e-7),
        );
        let moved = t.retract_right(&rho, &phi).transform_point(&x);
        let predicted = t.transform_point(&x) + t.rotation * (rho + phi.cross(&x));
        assert!((moved - predicted).norm() < 1e-13);
        let iso = t.to_isometry();
        assert!((Pose::from_isometry(&iso).rotation - t.rotation).norm() < 1e-14);
        assert!((so3_log(&t.rotation) - Vector3::new(0.3, -0.2, 0.5)).norm() < 1e-14);
        for phi in [
            Vector3::new(0.0, 3.1, 0.001),
            Vector3::new(1e-10, 0.0, 0.0),
            Vector3::new(-2.0, 1.0, 0.5),
        ] {
            assert!((so3_log(&so3_exp(&phi)) - phi).norm() < 1e-9, "{phi}");
        }
        // Slightly non-orthonormal input close to the identity must not give NaN.
        assert!(rotation_angle(&(Matrix3::identity() * (1.0 + 1e-15))).is_finite());
    }
}
