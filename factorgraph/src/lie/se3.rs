//! SE(3): rigid transforms in 3-D.

use std::ops::Mul;

use nalgebra::{UnitQuaternion, Vector3, Vector6};

use super::so3::{exp_so3, left_jacobian_inverse_so3, left_jacobian_so3, log_so3};

/// A rigid transform `T_ab = (R_ab, t_ab)`: it maps a point expressed in frame `b` to frame `a`,
/// `p_a = R_ab·p_b + t_ab`; `t_ab` is the origin of `b` expressed in `a`.
///
/// Tangent vectors are `ξ = [ρ, φ]` (translation part first, as in the pose manifold
/// [`Se3Manifold`](crate::manifold::Se3Manifold)), with
/// `Exp(ξ) = (Exp(φ), Jl(φ)·ρ)` where `Jl` is [`left_jacobian_so3`] (the usual `V` matrix).
#[derive(Clone, Copy, Debug, PartialEq)]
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

    /// Transforms a point: `p_a = R_ab p_b + t_ab`.
    pub fn act(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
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
        assert!(((a * b).act(&p) - a.act(&b.act(&p))).norm() < 1e-12);
        let id = a.compose(&a.inverse());
        assert!(id.rotation.angle() < 1e-12 && id.translation.norm() < 1e-12);
        assert!((a.inverse().act(&a.act(&p)) - p).norm() < 1e-12);
        assert_eq!(Se3::default(), Se3::identity());
        assert_eq!(a * b, a.compose(&b));
    }
}
