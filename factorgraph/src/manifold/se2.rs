//! Rigid poses in the plane stored as `[x, y, θ]`.

use nalgebra::Vector2;

use super::Manifold;
use crate::lie::{rotation_2d, se2_v_inverse_times, se2_v_times, wrap_angle};

/// The retraction used by [`Se2Manifold`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Se2Retraction {
    /// `[p, θ] ⊞ [δp, δθ] = [p + δp, wrap(θ + δθ)]` (translation step in the world frame).
    #[default]
    Decoupled,
    /// `T ⊞ ξ = T · Exp(ξ)` with the SE(2) exponential: `θ' = wrap(θ + φ)`,
    /// `p' = p + R(θ)·V(φ)·ρ` (see [`Se2`](crate::lie::Se2)).
    Group,
}

/// A planar pose stored `[x, y, θ]` (θ in radians, kept in `(−π, π]`), tangent `[δx, δy, δθ]`.
///
/// **Decoupled** (default): `x ⊞ δ = [p + δp, wrap(θ + δθ)]`,
/// `y ⊟ x = [p_y − p_x, wrap(θ_y − θ_x)]`; both Jacobians are the identity.
///
/// **Group**: `x ⊞ ξ = T_x · Exp(ξ)`, `y ⊟ x = Log(T_x⁻¹ T_y)`; at `ξ = 0`
/// `plus = [R(θ) 0; 0 1]` and `minus = [R(θ)ᵀ 0; 0 1]`.
///
/// `wrap` maps to `(−π, π]`, so `plus(x, 0) = x` requires a stored angle in that range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Se2Manifold {
    retraction: Se2Retraction,
}

impl Se2Manifold {
    /// A planar pose manifold with the given retraction.
    pub const fn new(retraction: Se2Retraction) -> Self {
        Self { retraction }
    }

    /// [`Se2Retraction::Decoupled`].
    pub const fn decoupled() -> Self {
        Self::new(Se2Retraction::Decoupled)
    }

    /// [`Se2Retraction::Group`].
    pub const fn group() -> Self {
        Self::new(Se2Retraction::Group)
    }

    /// The retraction.
    pub const fn retraction(&self) -> Se2Retraction {
        self.retraction
    }
}

/// Writes the 3×3 row-major block-diagonal `[R 0; 0 1]` (`transpose` for `Rᵀ`).
fn write_rotation_block(theta: f64, transpose: bool, jacobian: &mut [f64]) {
    let r = rotation_2d(theta);
    let r = if transpose { r.transpose() } else { r };
    jacobian[..9].copy_from_slice(&[
        r[(0, 0)],
        r[(0, 1)],
        0.0,
        r[(1, 0)],
        r[(1, 1)],
        0.0,
        0.0,
        0.0,
        1.0,
    ]);
}

impl Manifold for Se2Manifold {
    fn ambient_size(&self) -> usize {
        3
    }

    fn tangent_size(&self) -> usize {
        3
    }

    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        if x.len() < 3 || delta.len() < 3 || x_plus_delta.len() < 3 {
            return false;
        }
        let step = match self.retraction {
            Se2Retraction::Decoupled => Vector2::new(delta[0], delta[1]),
            Se2Retraction::Group => {
                rotation_2d(x[2]) * se2_v_times(delta[2], &Vector2::new(delta[0], delta[1]))
            }
        };
        x_plus_delta[0] = x[0] + step.x;
        x_plus_delta[1] = x[1] + step.y;
        x_plus_delta[2] = wrap_angle(x[2] + delta[2]);
        x_plus_delta[..3].iter().all(|v| v.is_finite())
    }

    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        if x.len() < 3 || jacobian.len() < 9 {
            return false;
        }
        let theta = match self.retraction {
            Se2Retraction::Decoupled => 0.0,
            Se2Retraction::Group => x[2],
        };
        write_rotation_block(theta, false, jacobian);
        true
    }

    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        if x.len() < 3 || y.len() < 3 || y_minus_x.len() < 3 {
            return false;
        }
        let dphi = wrap_angle(y[2] - x[2]);
        let dp = Vector2::new(y[0] - x[0], y[1] - x[1]);
        let rho = match self.retraction {
            Se2Retraction::Decoupled => dp,
            Se2Retraction::Group => {
                se2_v_inverse_times(dphi, &(rotation_2d(x[2]).transpose() * dp))
            }
        };
        y_minus_x[0] = rho.x;
        y_minus_x[1] = rho.y;
        y_minus_x[2] = dphi;
        y_minus_x[..3].iter().all(|v| v.is_finite())
    }

    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        if x.len() < 3 || jacobian.len() < 9 {
            return false;
        }
        let theta = match self.retraction {
            Se2Retraction::Decoupled => 0.0,
            Se2Retraction::Group => x[2],
        };
        write_rotation_block(theta, true, jacobian);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::Se2;
    use crate::testing::{assert_manifold_invariants, ManifoldCheckOptions};
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    #[test]
    fn manifold_se2_invariants_both_retractions() {
        let mut rng = ChaCha8Rng::seed_from_u64(300);
        let options = ManifoldCheckOptions::default();
        for m in [Se2Manifold::decoupled(), Se2Manifold::group()] {
            for _ in 0..20 {
                let x = [
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-PI..PI),
                ];
                assert_manifold_invariants(&m, &x, &options);
            }
            // Near ±π, where the angle wraps (the random steps cross the cut; the numeric
            // differences of the checker must not, so stay a little away from ±π itself).
            for theta in [PI - 0.01, -PI + 0.01, PI - 0.05, -PI + 0.05, 0.0] {
                assert_manifold_invariants(&m, &[1.0, -2.0, theta], &options);
            }
        }
        assert_eq!(Se2Manifold::default(), Se2Manifold::decoupled());
    }

    #[test]
    fn manifold_se2_round_trip_across_the_cut() {
        for m in [Se2Manifold::decoupled(), Se2Manifold::group()] {
            for theta in [PI, PI - 1e-9, -PI + 1e-9] {
                let x = [0.5, -1.0, theta];
                let mut d0 = [1.0; 3];
                assert!(m.minus(&x, &x, &mut d0));
                assert!(d0.iter().all(|v| v.abs() < 1e-15));
                for dtheta in [-0.3, -1e-6, 0.0, 1e-6, 0.3, 2.0] {
                    let delta = [0.2, -0.1, dtheta];
                    let mut y = [0.0; 3];
                    let mut back = [0.0; 3];
                    assert!(m.plus(&x, &delta, &mut y));
                    assert!(y[2] > -PI && y[2] <= PI);
                    assert!(m.minus(&y, &x, &mut back));
                    for i in 0..3 {
                        assert!((back[i] - delta[i]).abs() < 1e-12, "{theta} {delta:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn manifold_se2_wraps_angle() {
        for m in [Se2Manifold::decoupled(), Se2Manifold::group()] {
            let mut out = [0.0; 3];
            assert!(m.plus(&[0.0, 0.0, PI - 0.1], &[0.0, 0.0, 0.3], &mut out));
            assert!((out[2] - (-PI + 0.2)).abs() < 1e-12);
            let mut d = [0.0; 3];
            assert!(m.minus(&[0.0, 0.0, -PI + 0.1], &[0.0, 0.0, PI - 0.1], &mut d));
            assert!((d[2] - 0.2).abs() < 1e-12);
        }
    }

    #[test]
    fn manifold_se2_group_matches_lie_type() {
        let x = [1.0, 2.0, 2.5];
        let xi = [0.3, -0.7, 1.1];
        let mut out = [0.0; 3];
        assert!(Se2Manifold::group().plus(&x, &xi, &mut out));
        let t = Se2::new(x[0], x[1], x[2]) * Se2::exp(&Vector3::from(xi));
        assert!((out[0] - t.translation.x).abs() < 1e-14);
        assert!((out[1] - t.translation.y).abs() < 1e-14);
        assert!((out[2] - t.angle).abs() < 1e-14);
        // Body-frame translation step: at θ = π/2 a body-x step moves along world y.
        assert!(Se2Manifold::group().plus(&[0.0, 0.0, PI / 2.0], &[1.0, 0.0, 0.0], &mut out));
        assert!(out[0].abs() < 1e-15 && (out[1] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn manifold_se2_bad_inputs() {
        let m = Se2Manifold::group();
        let mut out = [0.0; 3];
        assert!(!m.plus(&[0.0; 2], &[0.0; 3], &mut out));
        assert!(!m.plus(&[f64::NAN, 0.0, 0.0], &[0.0; 3], &mut out));
        assert!(!m.minus_jacobian(&[0.0; 3], &mut [0.0; 8]));
        assert!(!m.minus(&[0.0; 3], &[0.0; 3], &mut out[..2]));
    }
}
