//! Sim(3): similarity transforms (rotation, translation, isotropic scale).

use std::ops::Mul;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::se3::Se3;

/// A similarity `S_ab = (s, R_ab, t_ab)` mapping points in frame `b` to frame `a`:
/// `p_a = s·R_ab·p_b + t_ab`. Composition `S_ab·S_bc = (s₁s₂, R₁R₂, s₁R₁t₂ + t₁)`.
///
/// This is what a point-set alignment returns (Umeyama: `dst ≈ s R src + t`, so `S_dst,src`),
/// and what aligns an estimated trajectory to ground truth up to scale (monocular VIO).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sim3 {
    /// `R_ab`.
    pub rotation: UnitQuaternion<f64>,
    /// `t_ab`.
    pub translation: Vector3<f64>,
    /// `s > 0` (1 for a rigid transform).
    pub scale: f64,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// `(s, R, t)`.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>, scale: f64) -> Self {
        Self {
            rotation,
            translation,
            scale,
        }
    }

    /// The identity.
    pub fn identity() -> Self {
        Self::new(UnitQuaternion::identity(), Vector3::zeros(), 1.0)
    }

    /// From a rotation **matrix** (orthonormal, determinant +1), a translation and a scale (as
    /// Umeyama's method produces them).
    pub fn from_matrix_parts(
        rotation: Matrix3<f64>,
        translation: Vector3<f64>,
        scale: f64,
    ) -> Self {
        let rigid = Se3::from_matrix_parts(rotation, translation);
        Self::new(rigid.rotation, translation, scale)
    }

    /// A rigid transform as a similarity with scale 1.
    pub fn from_se3(t: &Se3) -> Self {
        Self::new(t.rotation, t.translation, 1.0)
    }

    /// The rigid part `(R, t)` (the scale is dropped).
    pub fn rigid(&self) -> Se3 {
        Se3::new(self.rotation, self.translation)
    }

    /// `R_ab` as a 3×3 matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// `p_a = s·R·p_b + t`.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }

    /// `S_ac = S_ab · S_bc = (s₁s₂, R₁R₂, s₁R₁t₂ + t₁)`.
    pub fn compose(&self, other: &Sim3) -> Sim3 {
        Sim3::new(
            self.rotation * other.rotation,
            self.rotation * other.translation * self.scale + self.translation,
            self.scale * other.scale,
        )
    }

    /// `S⁻¹ = (1/s, Rᵀ, −Rᵀt/s)`.
    pub fn inverse(&self) -> Sim3 {
        let r = self.rotation.inverse();
        Sim3::new(r, -(r * self.translation) / self.scale, 1.0 / self.scale)
    }

    /// Transforms a rigid pose `T_bc` into frame `a`: `(R R_bc, s R t_bc + t)` (the pose's
    /// orientation is rotated, its position scaled; e.g. aligning an estimated trajectory).
    pub fn transform_pose(&self, pose: &Se3) -> Se3 {
        Se3::new(
            self.rotation * pose.rotation,
            self.transform_point(&pose.translation),
        )
    }

    /// The root-mean-square alignment residual `sqrt(mean |dst_i − S·src_i|²)` (0 for empty
    /// input; pairs beyond the shorter slice are ignored).
    pub fn rms(&self, src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> f64 {
        let n = src.len().min(dst.len());
        if n == 0 {
            return 0.0;
        }
        let sum: f64 = src
            .iter()
            .zip(dst)
            .map(|(s, d)| (d - self.transform_point(s)).norm_squared())
            .sum();
        (sum / n as f64).sqrt()
    }
}

impl Mul for Sim3 {
    type Output = Sim3;
    /// [`Sim3::compose`].
    fn mul(self, rhs: Sim3) -> Sim3 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::exp_so3;

    #[test]
    fn lie_sim3_group_operations() {
        let a = Sim3::new(
            exp_so3(&Vector3::new(0.3, -0.2, 1.0)),
            Vector3::new(1.0, 2.0, 3.0),
            2.5,
        );
        let b = Sim3::new(
            exp_so3(&Vector3::new(-1.0, 0.4, 0.1)),
            Vector3::new(-0.5, 0.0, 0.7),
            0.3,
        );
        let p = Vector3::new(0.2, -1.0, 4.0);
        let ab = a * b;
        assert!(
            (ab.transform_point(&p) - a.transform_point(&b.transform_point(&p))).norm() < 1e-12
        );
        let id = a * a.inverse();
        assert!(id.rotation.angle() < 1e-12 && id.translation.norm() < 1e-12);
        assert!((id.scale - 1.0).abs() < 1e-15);
        let m = Sim3::from_matrix_parts(a.rotation_matrix(), a.translation, a.scale);
        assert!((m.transform_point(&p) - a.transform_point(&p)).norm() < 1e-12);
        assert_eq!(a.rigid().translation, a.translation);
        assert_eq!(Sim3::from_se3(&a.rigid()).scale, 1.0);
        let src = [p, Vector3::zeros()];
        let dst = src.map(|s| a.transform_point(&s));
        assert!(a.rms(&src, &dst) < 1e-12);
        assert_eq!(a.rms(&[], &[]), 0.0);
        let pose = Se3::new(b.rotation, p);
        let moved = a.transform_pose(&pose);
        assert!((moved.translation - a.transform_point(&p)).norm() < 1e-12);
        assert_eq!(Sim3::default(), Sim3::identity());
    }
}
