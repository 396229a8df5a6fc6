//! SE(3): rigid transforms in 3-D.

use std::ops::Mul;

use nalgebra::{
    Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

use super::so3::{angle_between, exp_so3, left_jacobian_inverse_so3, left_jacobian_so3, log_so3};

/// A rigid transform `T_ab = (R_ab, t_ab)`: it maps a point expressed in frame `b` to frame `a`,
/// `p_a = R_ab·p_b + t_ab`; `t_ab` is the origin of `b` expressed in `a`.
///
/// Tangent vectors are `ξ = [ρ, φ]` (translation part first, as in the pose manifold
/// [`Se3Manifold`](crate::manifold::Se3Manifold)), with
/// `Exp(ξ) = (Exp(φ), Jl(φ)·ρ)` where `Jl` is [`left_jacobian_so3`] (the usual `V` matrix).
///
/// Naming: a body pose in the world is `T_wb` (`p_wb`, `q_wb`); a camera pose used for
/// projection is `T_cw` (world → camera), whose [`center`](Se3::center) is the camera centre
/// in the world. In a parameter block it is stored `[p, q_xyzw]` (see
/// [`BlockValue`](crate::value::BlockValue)).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Se3 {
    /// `R_ab`.
    pub rotation: UnitQuaternion<f64>,
    /// `t_ab`.
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// `(R, t)`.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// The identity transform.
    pub fn identity() -> Self {
        Self::new(UnitQuaternion::identity(), Vector3::zeros())
    }

    /// `T_ac = T_ab · T_bc`: `(R_ab R_bc, R_ab t_bc + t_ab)`.
    pub fn compose(&self, other: &Se3) -> Se3 {
        Se3::new(
            self.rotation * other.rotation,
            self.rotation * other.translation + self.translation,
        )
    }

    /// `T_ba = T_ab⁻¹ = (R_abᵀ, −R_abᵀ t_ab)`.
    pub fn inverse(&self) -> Se3 {
        let r = self.rotation.inverse();
        Se3::new(r, -(r * self.translation))
    }

    /// `(R, t)` from a rotation **matrix** `R` (orthonormal, determinant +1; the quaternion is
    /// extracted with Shepperd's method and normalised, so rounding in `R` is harmless).
    pub fn from_matrix_parts(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation));
        Self::new(UnitQuaternion::new_normalize(q.into_inner()), translation)
    }

    /// From a nalgebra [`Isometry3`] (for I/O edges).
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        Self::new(iso.rotation, iso.translation.vector)
    }

    /// As a nalgebra [`Isometry3`] (for I/O edges).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), self.rotation)
    }

    /// `R_ab` as a 3×3 matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// `true` if every component of the rotation and the translation is finite.
    pub fn is_finite(&self) -> bool {
        let q: &Quaternion<f64> = self.rotation.as_ref();
        q.coords
            .iter()
            .chain(self.translation.iter())
            .all(|c| c.is_finite())
    }

    /// Transforms a point: `p_a = R_ab p_b + t_ab`.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// The group action, the same as [`transform_point`](Se3::transform_point).
    pub fn act(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.transform_point(p)
    }

    /// The inverse transform of a point: `p_b = R_abᵀ (p_a − t_ab)`.
    pub fn inverse_transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation
            .inverse_transform_vector(&(p - self.translation))
    }

    /// The origin of frame `a` expressed in frame `b`, `−R_abᵀ t_ab`; for a camera pose `T_cw`
    /// this is the camera centre in the world, `C_w = −R_cwᵀ t_cw`.
    pub fn center(&self) -> Vector3<f64> {
        -self.rotation.inverse_transform_vector(&self.translation)
    }

    /// The right perturbation `T · Exp([ρ, φ])` (both in frame `b`; the [`Group`] retraction of
    /// [`Se3Manifold`](crate::manifold::Se3Manifold)): `(R Exp(φ), R Jl(φ) ρ + t)`.
    ///
    /// [`Group`]: crate::manifold::Se3Retraction::Group
    pub fn retract_right(&self, rho: &Vector3<f64>, phi: &Vector3<f64>) -> Se3 {
        let step = Se3::new(exp_so3(phi), left_jacobian_so3(phi) * rho);
        self.compose(&step)
    }

    /// The angle (radians, `[0, π]`) of the relative rotation `R_selfᵀ R_other`, accurate for
    /// small angles.
    pub fn rotation_angle_to(&self, other: &Se3) -> f64 {
        angle_between(&self.rotation, &other.rotation)
    }

    /// The exponential map `ξ = [ρ, φ] ↦ (Exp(φ), Jl(φ) ρ)`.
    pub fn exp(xi: &Vector6<f64>) -> Se3 {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        Se3::new(exp_so3(&phi), left_jacobian_so3(&phi) * rho)
    }

    /// The logarithm map `(R, t) ↦ [Jl(φ)⁻¹ t, φ]` with `φ = Log(R)`, `|φ| ≤ π`.
    pub fn log(&self) -> Vector6<f64> {
        let phi = log_so3(&self.rotation);
        let rho = left_jacobian_inverse_so3(&phi) * self.translation;
        Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z)
    }
}

impl Mul for Se3 {
    type Output = Se3;
    /// [`Se3::compose`].
    fn mul(self, rhs: Se3) -> Se3 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_xi(rng: &mut ChaCha8Rng, angle_scale: f64) -> Vector6<f64> {
        Vector6::from_fn(|i, _| rng.random_range(-1.0..1.0) * if i < 3 { 2.0 } else { angle_scale })
    }

    #[test]
    fn lie_se3_exp_log_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(20);
        for &scale in &[0.0, 1e-10, 1e-3, 0.5, 1.7] {
            for _ in 0..10 {
                let xi = random_xi(&mut rng, scale);
                let back = Se3::exp(&xi).log();
                assert!((back - xi).norm() < 1e-12, "{xi:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn lie_se3_exp_matches_matrix_exponential() {
        // Compare with the 4×4 matrix exponential by a truncated power series.
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for _ in 0..10 {
            let xi = random_xi(&mut rng, 1.0);
            let mut a = nalgebra::Matrix4::zeros();
            let phi = xi.fixed_rows::<3>(3).into_owned();
            a.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&crate::lie::hat(&phi));
            a.fixed_view_mut::<3, 1>(0, 3)
                .copy_from(&xi.fixed_rows::<3>(0));
            let mut term = nalgebra::Matrix4::identity();
            let mut sum = term;
            for k in 1..40 {
                term = term * a / k as f64;
                sum += term;
            }
            let t = Se3::exp(&xi);
            let r = t.rotation.to_rotation_matrix().into_inner();
            assert!((sum.fixed_view::<3, 3>(0, 0) - r).norm() < 1e-12);
            assert!((sum.fixed_view::<3, 1>(0, 3) - t.translation).norm() < 1e-12);
        }
    }

    #[test]
    fn lie_se3_group_operations() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let a = Se3::exp(&random_xi(&mut rng, 1.0));
        let b = Se3::exp(&random_xi(&mut rng, 1.0));
        let p = Vector3::new(0.3, -1.0, 2.0);
        assert!(
            ((a * b).transform_point(&p) - a.transform_point(&b.transform_point(&p))).norm()
                < 1e-12
        );
        let id = a.compose(&a.inverse());
        assert!(id.rotation.angle() < 1e-12 && id.translation.norm() < 1e-12);
        assert!((a.inverse().transform_point(&a.transform_point(&p)) - p).norm() < 1e-12);
        assert!((a.inverse_transform_point(&a.transform_point(&p)) - p).norm() < 1e-12);
        assert!((a.center() - a.inverse().translation).norm() < 1e-12);
        assert_eq!(Se3::default(), Se3::identity());
        assert_eq!(a * b, a.compose(&b));
    }

    #[test]
    fn lie_se3_conveniences() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let t = Se3::exp(&random_xi(&mut rng, 1.0));
        let back = Se3::from_matrix_parts(t.rotation_matrix(), t.translation);
        assert!(t.rotation_angle_to(&back) < 1e-15);
        assert!((back.rotation.norm() - 1.0).abs() < 1e-15);
        assert_eq!(Se3::from_isometry(&t.to_isometry()), t);
        assert!(t.is_finite());
        let nan = Se3::new(t.rotation, Vector3::new(f64::NAN, 0.0, 0.0));
        assert!(!nan.is_finite());
        // A small right perturbation moves a point by R (ρ + φ × X).
        let x = Vector3::new(0.4, -1.0, 2.0);
        let rho = Vector3::new(1e-7, -2e-7, 3e-7);
        let phi = Vector3::new(-1e-7, 2e-7, 1e-7);
        let moved = t.retract_right(&rho, &phi).transform_point(&x);
        let predicted = t.transform_point(&x) + t.rotation * (rho + phi.cross(&x));
        assert!((moved - predicted).norm() < 1e-13);
        let xi = Vector6::new(rho.x, rho.y, rho.z, phi.x, phi.y, phi.z);
        assert_eq!(t.retract_right(&rho, &phi), t * Se3::exp(&xi));
    }
}
