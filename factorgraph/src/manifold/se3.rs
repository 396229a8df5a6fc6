//! Rigid poses in 3-D stored as translation + quaternion.

use nalgebra::{Matrix3, Vector6};

use super::quaternion::QuaternionManifold;
use super::Manifold;
use crate::lie::Se3;
use crate::value::BlockValue;

/// The retraction used by [`Se3Manifold`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Se3Retraction {
    /// Translation and rotation updated separately (VINS-Mono's `PoseLocalParameterization`):
    /// `p ⊞ δp = p + δp`, `q ⊞ δθ = q ⊗ Exp(δθ)`. The translation step is in the world frame,
    /// the rotation step in the body frame.
    #[default]
    Decoupled,
    /// The group retraction `T ⊞ ξ = T · Exp(ξ)` with the SE(3) exponential, `ξ = [ρ, φ]`:
    /// `q' = q ⊗ Exp(φ)`, `p' = p + R(q)·Jl(φ)·ρ` (both steps in the body frame).
    Group,
}

/// A rigid pose `T_wb` (body to world) stored `[p_x, p_y, p_z, q_x, q_y, q_z, q_w]`
/// (read and written as an [`Se3`] through [`BlockValue`])
/// (translation, then an `[x, y, z, w]` unit quaternion: the VINS-Mono / g2o layout), with
/// tangent `[δp, δθ]` (6; `δθ` a rotation vector in radians, `Exp` the proper exponential map as
/// in [`QuaternionManifold`]).
///
/// **Decoupled** (default): `x ⊞ [δp, δθ] = [p + δp, q ⊗ Exp(δθ)]`,
/// `y ⊟ x = [p_y − p_x, Log(q_x* ⊗ q_y)]`. Jacobians
/// `plus = [I 0; 0 P]`, `minus = [I 0; 0 M]` with `P`, `M` the right-perturbation quaternion
/// Jacobians of [`QuaternionManifold::vins`].
///
/// **Group**: `x ⊞ ξ = T_x · Exp(ξ)`, `y ⊟ x = Log(T_x⁻¹ · T_y)` (see [`Se3`]). At `ξ = 0`,
/// `Jl = I`, so `∂p'/∂ρ = R`, `∂p'/∂φ = 0`: `plus = [R 0; 0 P]`, and `minus = [Rᵀ 0; 0 M]`.
///
/// Quaternions are normalised on read (Jacobians are evaluated at the normalised pose) and the
/// result of `plus` is normalised; `q` and `−q` describe the same pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Se3Manifold {
    retraction: Se3Retraction,
}

impl Se3Manifold {
    /// A pose manifold with the given retraction.
    pub const fn new(retraction: Se3Retraction) -> Self {
        Self { retraction }
    }

    /// [`Se3Retraction::Decoupled`] (VINS-Mono's pose parameterisation).
    pub const fn decoupled() -> Self {
        Self::new(Se3Retraction::Decoupled)
    }

    /// [`Se3Retraction::Group`].
    pub const fn group() -> Self {
        Self::new(Se3Retraction::Group)
    }

    /// The retraction.
    pub const fn retraction(&self) -> Se3Retraction {
        self.retraction
    }
}

/// Reads `[p, q_xyzw]` (the first 7 values) as an [`Se3`] with a normalised rotation.
fn read_pose(x: &[f64]) -> Option<Se3> {
    x.get(..7).and_then(|x| Se3::read(x).ok())
}

fn write_pose(t: &Se3, out: &mut [f64]) {
    out[..7].copy_from_slice(&t.to_storage());
}

const QUAT: QuaternionManifold = QuaternionManifold::vins();

impl Manifold for Se3Manifold {
    fn ambient_size(&self) -> usize {
        7
    }

    fn tangent_size(&self) -> usize {
        6
    }

    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        if x.len() < 7 || delta.len() < 6 || x_plus_delta.len() < 7 {
            return false;
        }
        match self.retraction {
            Se3Retraction::Decoupled => {
                if !QUAT.plus(&x[3..7], &delta[3..6], &mut x_plus_delta[3..7]) {
                    return false;
                }
                for i in 0..3 {
                    x_plus_delta[i] = x[i] + delta[i];
                }
                true
            }
            Se3Retraction::Group => {
                let Some(t) = read_pose(x) else {
                    return false;
                };
                let xi = Vector6::from_column_slice(&delta[..6]);
                write_pose(&t.compose(&Se3::exp(&xi)), x_plus_delta);
                true
            }
        }
    }

    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        if x.len() < 7 || jacobian.len() < 42 {
            return false;
        }
        let mut jq = [0.0; 12];
        if !QUAT.plus_jacobian(&x[3..7], &mut jq) {
            return false;
        }
        let top = match self.retraction {
            Se3Retraction::Decoupled => Matrix3::identity(),
            Se3Retraction::Group => match read_pose(x) {
                Some(t) => t.rotation_matrix(),
                None => return false,
            },
        };
        let jacobian = &mut jacobian[..42];
        jacobian.fill(0.0);
        for r in 0..3 {
            for c in 0..3 {
                jacobian[6 * r + c] = top[(r, c)];
            }
        }
        for r in 0..4 {
            jacobian[6 * (3 + r) + 3..6 * (3 + r) + 6].copy_from_slice(&jq[3 * r..3 * r + 3]);
        }
        true
    }

    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        if x.len() < 7 || y.len() < 7 || y_minus_x.len() < 6 {
            return false;
        }
        match self.retraction {
            Se3Retraction::Decoupled => {
                if !QUAT.minus(&y[3..7], &x[3..7], &mut y_minus_x[3..6]) {
                    return false;
                }
                for i in 0..3 {
                    y_minus_x[i] = y[i] - x[i];
                }
                true
            }
            Se3Retraction::Group => {
                let (Some(tx), Some(ty)) = (read_pose(x), read_pose(y)) else {
                    return false;
                };
                let xi = tx.inverse().compose(&ty).log();
                y_minus_x[..6].copy_from_slice(xi.as_slice());
                true
            }
        }
    }

    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        if x.len() < 7 || jacobian.len() < 42 {
            return false;
        }
        let mut jq = [0.0; 12];
        if !QUAT.minus_jacobian(&x[3..7], &mut jq) {
            return false;
        }
        let top = match self.retraction {
            Se3Retraction::Decoupled => Matrix3::identity(),
            Se3Retraction::Group => match read_pose(x) {
                Some(t) => t.rotation_matrix().transpose(),
                None => return false,
            },
        };
        let jacobian = &mut jacobian[..42];
        jacobian.fill(0.0);
        for r in 0..3 {
            for c in 0..3 {
                jacobian[7 * r + c] = top[(r, c)];
            }
        }
        for r in 0..3 {
            jacobian[7 * (3 + r) + 3..7 * (3 + r) + 7].copy_from_slice(&jq[4 * r..4 * r + 4]);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_manifold_invariants, ManifoldCheckOptions};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_pose(rng: &mut ChaCha8Rng) -> [f64; 7] {
        let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let n = q.iter().map(|c| c * c).sum::<f64>().sqrt().max(1e-3);
        [
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            q[0] / n,
            q[1] / n,
            q[2] / n,
            q[3] / n,
        ]
    }

    #[test]
    fn manifold_se3_invariants_both_retractions() {
        let mut rng = ChaCha8Rng::seed_from_u64(200);
        let options = ManifoldCheckOptions::default();
        for m in [Se3Manifold::decoupled(), Se3Manifold::group()] {
            for _ in 0..20 {
                let x = random_pose(&mut rng);
                assert_manifold_invariants(&m, &x, &options);
            }
            // Identity, w < 0 and w ≈ 0 (the double cover).
            let h = 0.5f64.sqrt();
            for x in [
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, -1.0],
                [1.0, -2.0, 0.5, h, 0.0, 0.0, -h],
                [1.0, -2.0, 0.5, 0.0, 0.6, 0.8, 0.0],
                [0.1, 0.2, 0.3, 0.8, 0.0, -0.6, 1e-9],
            ] {
                assert_manifold_invariants(&m, &x, &options);
            }
        }
        assert_eq!(Se3Manifold::default(), Se3Manifold::decoupled());
    }

    #[test]
    fn manifold_se3_known_values() {
        let x = [1.0, 2.0, 3.0, 0.0, 0.0, 0.5f64.sqrt(), 0.5f64.sqrt()]; // 90° about z
        let delta = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut out = [0.0; 7];
        // Decoupled: the translation step is in the world frame.
        assert!(Se3Manifold::decoupled().plus(&x, &delta, &mut out));
        assert!((out[0] - 2.0).abs() < 1e-15 && (out[1] - 2.0).abs() < 1e-15);
        // Group: the translation step is in the body frame (body x = world y).
        assert!(Se3Manifold::group().plus(&x, &delta, &mut out));
        assert!((out[0] - 1.0).abs() < 1e-15 && (out[1] - 3.0).abs() < 1e-15);
        // Group with a rotation: T · Exp(ξ).
        let xi = Vector6::new(0.3, -0.2, 0.1, 0.2, 0.5, -0.4);
        assert!(Se3Manifold::group().plus(&x, xi.as_slice(), &mut out));
        let t = read_pose(&x).map(|t| t * Se3::exp(&xi));
        let r = read_pose(&out);
        let (Some(t), Some(r)) = (t, r) else {
            panic!("valid poses");
        };
        assert!((t.translation - r.translation).norm() < 1e-14);
        assert!(t.rotation.angle_to(&r.rotation) < 1e-14);
    }

    #[test]
    fn manifold_se3_bad_inputs() {
        let mut out = [0.0; 7];
        let mut j = [0.0; 42];
        for m in [Se3Manifold::decoupled(), Se3Manifold::group()] {
            assert!(!m.plus(&[0.0; 7], &[0.0; 6], &mut out));
            assert!(!m.plus(&[0.0; 6], &[0.0; 6], &mut out));
            assert!(!m.plus_jacobian(&[0.0; 7], &mut j));
            assert!(!m.minus_jacobian(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], &mut j[..41]));
            assert!(!m.minus(&[0.0; 7], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], &mut out));
        }
    }
}
