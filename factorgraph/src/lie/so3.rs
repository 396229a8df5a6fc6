//! SO(3) on `f64`: exponential and logarithm maps, `hat`, and the left/right Jacobians.
//!
//! Rotations are [`UnitQuaternion`]s (Hamilton convention, `q ⊗ p ⊗ q*` rotates `p`); tangent
//! vectors are rotation vectors `ω = θ·axis` in radians, with `Exp(ω)` the quaternion
//! `[cos(θ/2), sin(θ/2)·axis]`.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Below this `θ²` the closed forms are replaced by their Taylor series.
const SMALL_ANGLE_SQ: f64 = 1e-8;

/// The skew-symmetric matrix `[v]×` with `[v]× u = v × u`.
pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The inverse of [`hat`]: the vector of the skew-symmetric part of `m`, `(m − mᵀ)/2`.
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// The exponential map: rotation vector `ω` (angle `θ = |ω|` about `ω/|ω|`) to the unit
/// quaternion `[cos(θ/2), sin(θ/2)·ω/θ]`.
///
/// For small `θ` the Taylor series of `cos(θ/2)` and `sin(θ/2)/θ` is used, so the result is
/// accurate to machine precision down to `ω = 0`.
pub fn exp_so3(omega: &Vector3<f64>) -> UnitQuaternion<f64> {
    let (w, k) = exp_coefficients(omega.norm_squared());
    UnitQuaternion::new_normalize(Quaternion::new(w, k * omega.x, k * omega.y, k * omega.z))
}

/// `(cos(θ/2), sin(θ/2)/θ)` from `θ²`, with the Taylor series for small angles.
pub(crate) fn exp_coefficients(theta_sq: f64) -> (f64, f64) {
    if theta_sq < SMALL_ANGLE_SQ {
        (
            1.0 - theta_sq / 8.0 + theta_sq * theta_sq / 384.0,
            0.5 - theta_sq / 48.0 + theta_sq * theta_sq / 3840.0,
        )
    } else {
        let theta = theta_sq.sqrt();
        let half = 0.5 * theta;
        (half.cos(), half.sin() / theta)
    }
}

/// The logarithm map: the rotation vector `ω` with `Exp(ω) = q`, angle `|ω| ∈ [0, π]`.
///
/// `q` and `−q` (the double cover) give the same result; at exactly `π` (`w = 0`) the sign is
/// fixed by making the first non-zero component of `ω` positive. Stable near the identity
/// (Taylor series of `2·atan(s/w)/s`) and near `π` (`atan2`). The input need not be exactly
/// normalised: the result depends only on the direction of the 4-vector.
pub fn log_so3(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = q.quaternion();
    log_quaternion(q.w, &Vector3::new(q.i, q.j, q.k))
}

/// [`log_so3`] for a raw, possibly non-unit quaternion `w + v` (scale-invariant). Returns the
/// zero vector for the zero quaternion.
pub(crate) fn log_quaternion(w: f64, v: &Vector3<f64>) -> Vector3<f64> {
    let (mut w, mut v) = (w, *v);
    if w < 0.0 || (w == 0.0 && first_nonzero_is_negative(&v)) {
        w = -w;
        v = -v;
    }
    let s_sq = v.norm_squared();
    let n_sq = s_sq + w * w;
    if n_sq == 0.0 || !n_sq.is_finite() {
        return Vector3::zeros();
    }
    // Relative size of the vector part; below the threshold use the Taylor series of
    // 2·atan(s/w)/s = (2/w)·(1 − (s/w)²/3 + (s/w)⁴/5).
    let factor = if s_sq < SMALL_ANGLE_SQ * n_sq {
        let r = s_sq / (w * w);
        2.0 / w * (1.0 - r / 3.0 + r * r / 5.0)
    } else {
        let s = s_sq.sqrt();
        2.0 * s.atan2(w) / s
    };
    v * factor
}

/// [`exp_so3`] as a rotation matrix: `Exp(ω) = I + sin θ/θ·[ω]× + (1 − cos θ)/θ²·[ω]×²`.
pub fn exp_so3_matrix(omega: &Vector3<f64>) -> Matrix3<f64> {
    exp_so3(omega).to_rotation_matrix().into_inner()
}

/// The logarithm of a rotation **matrix**: the rotation vector `ω`, `|ω| ≤ π`, with
/// `Exp(ω) = R`.
///
/// Robust for slightly non-orthonormal input and for angles near 0 and π:
/// `θ = atan2(|w|, (tr R − 1)/2)` with `w = vee(R − Rᵀ)/2 = sin θ·a`; near π the axis is read
/// from `(R + Rᵀ)/2 − cos θ·I = (1 − cos θ)·a aᵀ`.
pub fn log_so3_matrix(r: &Matrix3<f64>) -> Vector3<f64> {
    let w = vee(r);
    let cos = (0.5 * (r.trace() - 1.0)).clamp(-1.0, 1.0);
    let sin = w.norm();
    let theta = sin.atan2(cos);
    if theta < 1e-8 {
        return w;
    }
    if std::f64::consts::PI - theta > 1e-6 {
        return w * (theta / sin);
    }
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

/// The rotation angle `θ ∈ [0, π]` of a rotation matrix, `|log_so3_matrix(R)|` (accurate for
/// small angles, unlike `acos((tr R − 1)/2)`).
pub fn rotation_angle(r: &Matrix3<f64>) -> f64 {
    log_so3_matrix(r).norm()
}

/// The angle `θ ∈ [0, π]` of `a⁻¹ b`, accurate for small angles (nalgebra's `angle_to` takes
/// an `acos` and loses half the digits near 0).
pub fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    log_so3(&(a.inverse() * b)).norm()
}

fn first_nonzero_is_negative(v: &Vector3<f64>) -> bool {
    v.iter().find(|c| **c != 0.0).is_some_and(|c| *c < 0.0)
}

/// The three series coefficients of the SO(3) Jacobians at angle `θ` (from `θ²`):
/// `a = (1 − cos θ)/θ²`, `b = (θ − sin θ)/θ³`, `c = 1/θ² − (1 + cos θ)/(2θ sin θ)`.
fn jacobian_coefficients(theta_sq: f64) -> (f64, f64, f64) {
    // The series are used up to θ = 10⁻², where their truncation error (θ⁶ terms) is below
    // 10⁻¹⁷ and the cancellation of the closed forms would start to cost digits.
    if theta_sq < 1e-4 {
        let t4 = theta_sq * theta_sq;
        (
            0.5 - theta_sq / 24.0 + t4 / 720.0,
            1.0 / 6.0 - theta_sq / 120.0 + t4 / 5040.0,
            1.0 / 12.0 + theta_sq / 720.0 + t4 / 30240.0,
        )
    } else {
        let theta = theta_sq.sqrt();
        let s = theta.sin();
        let (sh, ch) = (0.5 * theta).sin_cos();
        // 1 − cos θ = 2 sin²(θ/2) and (1 + cos θ)/sin θ = cot(θ/2) avoid cancellation.
        (
            2.0 * sh * sh / theta_sq,
            (theta - s) / (theta_sq * theta),
            1.0 / theta_sq - ch / (2.0 * theta * sh),
        )
    }
}

/// The right Jacobian `Jr(ω) = I − (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×²`, with
/// `Exp(ω + δ) ≈ Exp(ω)·Exp(Jr(ω) δ)` and `Log(Exp(ω)·Exp(δ)) ≈ ω + Jr⁻¹(ω) δ`.
pub fn right_jacobian_so3(omega: &Vector3<f64>) -> Matrix3<f64> {
    let (a, b, _) = jacobian_coefficients(omega.norm_squared());
    let w = hat(omega);
    Matrix3::identity() - w * a + w * w * b
}

/// `Jr⁻¹(ω) = I + ½[ω]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [ω]×²` (singular at `θ = 2π`).
pub fn right_jacobian_inverse_so3(omega: &Vector3<f64>) -> Matrix3<f64> {
    let (_, _, c) = jacobian_coefficients(omega.norm_squared());
    let w = hat(omega);
    Matrix3::identity() + w * 0.5 + w * w * c
}

/// The left Jacobian `Jl(ω) = Jr(−ω) = I + (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×²`, with
/// `Exp(ω + δ) ≈ Exp(Jl(ω) δ)·Exp(ω)`. It is also the `V` matrix of the SE(3) exponential.
pub fn left_jacobian_so3(omega: &Vector3<f64>) -> Matrix3<f64> {
    let (a, b, _) = jacobian_coefficients(omega.norm_squared());
    let w = hat(omega);
    Matrix3::identity() + w * a + w * w * b
}

/// `Jl⁻¹(ω) = Jr⁻¹(−ω) = I − ½[ω]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [ω]×²`.
pub fn left_jacobian_inverse_so3(omega: &Vector3<f64>) -> Matrix3<f64> {
    let (_, _, c) = jacobian_coefficients(omega.norm_squared());
    let w = hat(omega);
    Matrix3::identity() - w * 0.5 + w * w * c
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if n > 0.1 && n < 1.0 {
                return v / n;
            }
        }
    }

    #[test]
    fn lie_exp_matches_nalgebra() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let w = random_unit(&mut rng) * rng.random_range(0.0..3.0);
            let q = exp_so3(&w);
            let r = UnitQuaternion::from_scaled_axis(w);
            assert!(q.angle_to(&r) < 1e-12);
        }
    }

    #[test]
    fn lie_exp_log_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let angles = [
            0.0,
            1e-300,
            1e-12,
            1e-8,
            1e-5,
            1e-3,
            0.3,
            1.0,
            2.5,
            PI - 1e-3,
            PI - 1e-6,
            PI - 1e-10,
        ];
        for &angle in &angles {
            for _ in 0..10 {
                let w = random_unit(&mut rng) * angle;
                let q = exp_so3(&w);
                let back = log_so3(&q);
                assert!(
                    (back - w).norm() <= 1e-12 * (1.0 + angle),
                    "angle {angle}: {w:?} -> {back:?}"
                );
                // Relative accuracy for tiny angles.
                if angle > 0.0 && angle < 1e-3 {
                    assert!((back - w).norm() <= 1e-14 * angle);
                }
                // The double cover: −q gives the same rotation vector.
                let neg = UnitQuaternion::new_unchecked(-q.into_inner());
                let back_neg = log_so3(&neg);
                assert!((back_neg - w).norm() <= 1e-12 * (1.0 + angle));
            }
        }
    }

    #[test]
    fn lie_log_near_pi_and_beyond() {
        // A rotation of π + ε is the rotation of π − ε about the opposite axis.
        let axis = Vector3::new(0.0, 0.6, 0.8);
        let q = exp_so3(&(axis * (PI + 1e-3)));
        let w = log_so3(&q);
        assert!((w + axis * (PI - 1e-3)).norm() < 1e-12);
        // Exactly π: w = 0, either sign of the axis is valid; the result has angle π and is the
        // same for q and −q.
        let q = UnitQuaternion::new_unchecked(Quaternion::new(0.0, 0.0, -0.6, 0.8));
        let a = log_so3(&q);
        let b = log_so3(&UnitQuaternion::new_unchecked(-q.into_inner()));
        assert!((a - b).norm() < 1e-15);
        assert!((a.norm() - PI).abs() < 1e-12);
        assert!((exp_so3(&a).angle_to(&q)) < 1e-12);
    }

    #[test]
    fn lie_log_of_non_normalised_quaternion() {
        let q = exp_so3(&Vector3::new(0.1, -0.2, 0.3)).into_inner() * 1.7;
        let w = log_quaternion(q.w, &q.vector().into_owned());
        assert!((w - Vector3::new(0.1, -0.2, 0.3)).norm() < 1e-14);
        assert_eq!(log_quaternion(0.0, &Vector3::zeros()), Vector3::zeros());
    }

    #[test]
    fn lie_log_of_rotation_matrix() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for &angle in &[0.0, 1e-10, 1e-6, 0.3, 2.0, PI - 1e-4, PI - 1e-9] {
            for _ in 0..5 {
                let w = random_unit(&mut rng) * angle;
                let r = exp_so3_matrix(&w);
                assert!((log_so3_matrix(&r) - w).norm() < 1e-9, "{w:?}");
                assert!((rotation_angle(&r) - angle).abs() < 1e-9);
                let q = exp_so3(&w);
                assert!((angle_between(&UnitQuaternion::identity(), &q) - angle).abs() < 1e-9);
            }
        }
        // Slightly non-orthonormal input close to the identity must not give NaN.
        assert!(rotation_angle(&(Matrix3::identity() * (1.0 + 1e-15))).is_finite());
    }

    #[test]
    fn lie_hat_vee() {
        let v = Vector3::new(1.0, -2.0, 3.0);
        let u = Vector3::new(0.5, 0.25, -1.0);
        assert!((hat(&v) * u - v.cross(&u)).norm() < 1e-15);
        assert_eq!(vee(&hat(&v)), v);
    }

    fn check_jacobians_at(w: &Vector3<f64>) {
        let h = 1e-6;
        let jr = right_jacobian_so3(w);
        let jl = left_jacobian_so3(w);
        let q = exp_so3(w);
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            // Jr: Log(Exp(ω)⁻¹ Exp(ω + δ)) ≈ Jr δ.
            let plus = log_so3(&(q.inverse() * exp_so3(&(w + d))));
            let minus = log_so3(&(q.inverse() * exp_so3(&(w - d))));
            let col = (plus - minus) / (2.0 * h);
            assert!((col - jr.column(k)).norm() < 1e-8, "Jr at {w:?}");
            // Jl: Log(Exp(ω + δ) Exp(ω)⁻¹) ≈ Jl δ.
            let plus = log_so3(&(exp_so3(&(w + d)) * q.inverse()));
            let minus = log_so3(&(exp_so3(&(w - d)) * q.inverse()));
            let col = (plus - minus) / (2.0 * h);
            assert!((col - jl.column(k)).norm() < 1e-8, "Jl at {w:?}");
        }
        let i = Matrix3::identity();
        assert!((right_jacobian_inverse_so3(w) * jr - i).norm() < 1e-10);
        assert!((left_jacobian_inverse_so3(w) * jl - i).norm() < 1e-10);
        assert!((left_jacobian_so3(w) - right_jacobian_so3(&-w)).norm() < 1e-15);
    }

    #[test]
    fn lie_right_and_left_jacobians_numeric() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for &angle in &[0.0, 1e-9, 1e-5, 1e-4, 0.01, 0.5, 1.5, 2.8] {
            for _ in 0..5 {
                check_jacobians_at(&(random_unit(&mut rng) * angle));
            }
        }
    }

    #[test]
    fn lie_jacobian_series_continuity() {
        // The Taylor branch and the closed form agree at the switch-over.
        let below = Vector3::new(0.0, 0.0, 0.99e-2);
        let above = Vector3::new(0.0, 0.0, 1.01e-2);
        for f in [
            right_jacobian_so3,
            left_jacobian_so3,
            right_jacobian_inverse_so3,
            left_jacobian_inverse_so3,
        ] {
            // Between the two points the functions change by ≈ |∂f/∂θ|·Δθ = (√2/2)·2e-4
            // (the ½[ω]× term): bound 1.5e-4. `tests/lie_reference.rs` pins each side to a
            // converged series to 2e-15.
            assert!((f(&below) - f(&above)).norm() < 1.5e-4);
        }
        let (w0, k0) = exp_coefficients(0.99e-8);
        let (w1, k1) = exp_coefficients(1.01e-8);
        assert!((w0 - w1).abs() < 1e-10 && (k0 - k1).abs() < 1e-10);
    }
}
