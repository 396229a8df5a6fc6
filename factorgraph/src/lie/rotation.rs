//! Rotation helpers generic over [`Scalar`], for cost functors differentiated with
//! [`Jet`](crate::Jet)s (the counterpart of Ceres' `rotation.h`).
//!
//! Conventions: quaternions are Hamilton, stored `[x, y, z, w]` — the order of
//! [`Se3Manifold`](crate::manifold::Se3Manifold), the default
//! [`QuaternionManifold`](crate::manifold::QuaternionManifold), nalgebra's `coords` and Eigen's `coeffs()`
//! (Ceres' `rotation.h` uses `[w, x, y, z]`; every helper here uses `[x, y, z, w]`); angle-axis vectors are rotation
//! vectors `θ·axis` (radians); rotation matrices are 3×3 row-major. Small-angle branches use
//! second-order Taylor series without square roots, so values *and* derivatives are exact to
//! machine precision at and near the zero rotation (`sqrt` has an infinite derivative at 0, which
//! would turn the derivative parts of a jet into NaN).
//!
//! # Panics
//! Every function indexes its slices directly: angle-axis vectors and points must have at least
//! 3 entries, quaternions at least 4, poses at least 7, rotation matrices at least 9.

use crate::Scalar;

/// Below this `θ²` the small-angle series are used (as in Ceres).
const SMALL_ANGLE_SQ: f64 = f64::EPSILON;

/// `(cos θ, sin θ / θ, (1 − cos θ)/θ²)` for the rotation vector `aa`, so that
/// `R = c·I + a·[ω]× + b·ωωᵀ`.
fn rodrigues_coefficients<T: Scalar>(aa: &[T]) -> (T, T, T) {
    let theta_sq = aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2];
    if theta_sq.value() > SMALL_ANGLE_SQ {
        let theta = theta_sq.sqrt();
        let (s, c) = (theta.sin(), theta.cos());
        (c, s / theta, (T::one() - c) / theta_sq)
    } else {
        (
            T::one() - theta_sq * 0.5,
            T::one() - theta_sq / 6.0,
            T::from_f64(0.5) - theta_sq / 24.0,
        )
    }
}

/// Rotates `p` by the rotation vector `aa` (Rodrigues' formula):
/// `out = cos θ·p + sin θ/θ·(ω × p) + (1 − cos θ)/θ²·ω(ω·p)`.
///
/// Near `θ = 0` the series `p + ω × p + ½(ω(ω·p) − θ²p)` is used (Ceres uses the first-order
/// `p + ω × p`), which keeps the Jacobian with respect to `aa` exact for jets at `aa = 0`.
pub fn angle_axis_rotate_point<T: Scalar>(aa: &[T], p: &[T], out: &mut [T]) {
    let (c, a, b) = rodrigues_coefficients(aa);
    let cross = [
        aa[1] * p[2] - aa[2] * p[1],
        aa[2] * p[0] - aa[0] * p[2],
        aa[0] * p[1] - aa[1] * p[0],
    ];
    let dot = aa[0] * p[0] + aa[1] * p[1] + aa[2] * p[2];
    let bd = b * dot;
    for i in 0..3 {
        out[i] = p[i] * c + cross[i] * a + aa[i] * bd;
    }
}

/// Rotates `p` by the **unit** quaternion `q = [x, y, z, w]`: `out = q ⊗ [p, 0] ⊗ q*`
/// (Ceres' `UnitQuaternionRotatePoint`, but in `[x, y, z, w]` order). No normalisation: for a
/// non-unit `q` the result is not a rotation; use [`quaternion_rotate_point`] when `q` comes
/// straight from a parameter block that a step may have moved off the unit sphere.
pub fn unit_quaternion_rotate_point<T: Scalar>(q: &[T], p: &[T], out: &mut [T]) {
    // out = p + 2·(w·(v × p) + v × (v × p)), v = [x, y, z].
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    let t = [
        (y * p[2] - z * p[1]) * 2.0,
        (z * p[0] - x * p[2]) * 2.0,
        (x * p[1] - y * p[0]) * 2.0,
    ];
    let r = [
        p[0] + t[0] * w + (y * t[2] - z * t[1]),
        p[1] + t[1] * w + (z * t[0] - x * t[2]),
        p[2] + t[2] * w + (x * t[1] - y * t[0]),
    ];
    out[..3].copy_from_slice(&r);
}

/// Rotates `p` by the rotation of the quaternion `q = [x, y, z, w]`, **normalising** it:
/// `out = R(q/|q|)·p = (q ⊗ [p, 0] ⊗ q*)/|q|²` (Ceres' `QuaternionRotatePoint`, in
/// `[x, y, z, w]` order). No square root is taken, so jets stay finite everywhere except at
/// `q = 0`, where the result is not finite.
pub fn quaternion_rotate_point<T: Scalar>(q: &[T], p: &[T], out: &mut [T]) {
    let mut r = [T::zero(); 9];
    scaled_rotation_matrix(q, &mut r);
    let scale = T::one() / (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    let rotated = [
        r[0] * p[0] + r[1] * p[1] + r[2] * p[2],
        r[3] * p[0] + r[4] * p[1] + r[5] * p[2],
        r[6] * p[0] + r[7] * p[1] + r[8] * p[2],
    ];
    for i in 0..3 {
        out[i] = rotated[i] * scale;
    }
}

/// Transforms the point `p_b` by a pose stored as a parameter block of
/// [`Se3Manifold`](crate::manifold::Se3Manifold): `pose = [t_x, t_y, t_z, q_x, q_y, q_z, q_w]`
/// is `T_ab`, and `out = p_a = R(q/|q|)·p_b + t` (the quaternion is normalised, as the manifold
/// does when it reads a block).
///
/// ```
/// use factorgraph::lie::pose_transform_point;
/// let s = 0.5f64.sqrt();
/// let pose = [1.0, 2.0, 3.0, 0.0, 0.0, s, s]; // 90° about z, then t = (1, 2, 3)
/// let mut p_a = [0.0; 3];
/// pose_transform_point(&pose, &[1.0, 0.0, 0.0], &mut p_a);
/// assert!((p_a[0] - 1.0).abs() < 1e-15 && (p_a[1] - 3.0).abs() < 1e-15);
/// ```
pub fn pose_transform_point<T: Scalar>(pose: &[T], p: &[T], out: &mut [T]) {
    let mut rotated = [T::zero(); 3];
    quaternion_rotate_point(&pose[3..7], p, &mut rotated);
    for i in 0..3 {
        out[i] = rotated[i] + pose[i];
    }
}

/// The inverse of [`pose_transform_point`]: `out = p_b = R(q/|q|)ᵀ·(p_a − t)` for the pose
/// `T_ab` stored `[t, q_xyzw]` (e.g. a world point into the camera of a pose `T_wc`).
pub fn pose_inverse_transform_point<T: Scalar>(pose: &[T], p: &[T], out: &mut [T]) {
    let d = [p[0] - pose[0], p[1] - pose[1], p[2] - pose[2]];
    let conj = [-pose[3], -pose[4], -pose[5], pose[6]];
    quaternion_rotate_point(&conj, &d, out);
}

/// The Hamilton product `out = a ⊗ b` of quaternions stored `[x, y, z, w]`
/// (`a ⊗ b` rotates by `b` first, then by `a`).
pub fn quaternion_product<T: Scalar>(a: &[T], b: &[T], out: &mut [T]) {
    let (ax, ay, az, aw) = (a[0], a[1], a[2], a[3]);
    let (bx, by, bz, bw) = (b[0], b[1], b[2], b[3]);
    let r = [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ];
    out[..4].copy_from_slice(&r);
}

/// The conjugate `[−x, −y, −z, w]` (the inverse of a unit quaternion), `[x, y, z, w]` order.
pub fn quaternion_conjugate<T: Scalar>(q: &[T], out: &mut [T]) {
    out[0] = -q[0];
    out[1] = -q[1];
    out[2] = -q[2];
    out[3] = q[3];
}

/// Rotation vector to the unit quaternion `[sin(θ/2)·ω/θ, cos(θ/2)]` in `[x, y, z, w]` order
/// (the proper exponential map). Small angles use `[(½ − θ²/48)·ω, 1 − θ²/8]`.
pub fn angle_axis_to_quaternion<T: Scalar>(aa: &[T], q: &mut [T]) {
    let theta_sq = aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2];
    let (w, k) = if theta_sq.value() > SMALL_ANGLE_SQ {
        let theta = theta_sq.sqrt();
        let half = theta * 0.5;
        (half.cos(), half.sin() / theta)
    } else {
        (
            T::one() - theta_sq / 8.0,
            T::from_f64(0.5) - theta_sq / 48.0,
        )
    };
    q[0] = aa[0] * k;
    q[1] = aa[1] * k;
    q[2] = aa[2] * k;
    q[3] = w;
}

/// Quaternion `[x, y, z, w]` to rotation vector with angle in `[−π, π]`: `q` and `−q` give the
/// same result (for `w < 0` the angle is taken in the opposite direction, as in Ceres). The
/// input need not be normalised. Near the identity `(2/w)(1 − |v|²/(3w²))·v` is used. The zero
/// quaternion gives the zero vector.
pub fn quaternion_to_angle_axis<T: Scalar>(q: &[T], aa: &mut [T]) {
    let sin_sq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
    let w = q[3];
    let k = if sin_sq.value() > SMALL_ANGLE_SQ * w.value() * w.value() {
        let s = sin_sq.sqrt();
        let two_theta = if w.value() < 0.0 {
            (-s).atan2(-w) * 2.0
        } else {
            s.atan2(w) * 2.0
        };
        two_theta / s
    } else if w.value() != 0.0 {
        // Same expression for w < 0: the double cover flips both v and w.
        (T::one() - sin_sq / (w * w * 3.0)) * 2.0 / w
    } else {
        T::from_f64(2.0)
    };
    aa[0] = q[0] * k;
    aa[1] = q[1] * k;
    aa[2] = q[2] * k;
}

/// Rotation vector to rotation matrix (row-major): `R = cos θ·I + sin θ/θ·[ω]× + (1 − cos θ)/θ²·ωωᵀ`
/// (with the same small-angle series as [`angle_axis_rotate_point`]).
///
/// Note: Ceres' `AngleAxisToRotationMatrix` writes column-major by default; this is row-major.
pub fn angle_axis_to_rotation_matrix<T: Scalar>(aa: &[T], r: &mut [T]) {
    let (c, a, b) = rodrigues_coefficients(aa);
    for i in 0..3 {
        for j in 0..3 {
            r[3 * i + j] = aa[i] * aa[j] * b;
        }
        r[3 * i + i] += c;
    }
    r[1] -= aa[2] * a;
    r[2] += aa[1] * a;
    r[3] += aa[2] * a;
    r[5] -= aa[0] * a;
    r[6] -= aa[1] * a;
    r[7] += aa[0] * a;
}

/// `|q|²·R(q/|q|)` (row-major) for a quaternion `[x, y, z, w]` of any norm (Ceres'
/// `QuaternionToScaledRotation`).
fn scaled_rotation_matrix<T: Scalar>(q: &[T], r: &mut [T]) {
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    let (ww, xx, yy, zz) = (w * w, x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y * 2.0, x * z * 2.0, y * z * 2.0);
    let (wx, wy, wz) = (w * x * 2.0, w * y * 2.0, w * z * 2.0);
    r[0] = ww + xx - yy - zz;
    r[1] = xy - wz;
    r[2] = xz + wy;
    r[3] = xy + wz;
    r[4] = ww - xx + yy - zz;
    r[5] = yz - wx;
    r[6] = xz - wy;
    r[7] = yz + wx;
    r[8] = ww - xx - yy + zz;
}

/// **Unit** quaternion `[x, y, z, w]` to rotation matrix (row-major). For a non-unit `q` the
/// result is `|q|²·R` (not a rotation).
pub fn quaternion_to_rotation_matrix<T: Scalar>(q: &[T], r: &mut [T]) {
    scaled_rotation_matrix(q, r);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lie::{exp_so3, log_so3};
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn random_vec(rng: &mut ChaCha8Rng, scale: f64) -> Vector3<f64> {
        Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * scale
    }

    #[test]
    fn lie_angle_axis_rotate_point_matches_exp() {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        for &scale in &[0.0, 1e-12, 1e-9, 1e-6, 0.1, 1.0, 1.8] {
            for _ in 0..10 {
                let w = random_vec(&mut rng, scale);
                let p = random_vec(&mut rng, 3.0);
                let mut out = [0.0; 3];
                angle_axis_rotate_point(w.as_slice(), p.as_slice(), &mut out);
                let expected = exp_so3(&w) * p;
                assert!((Vector3::from(out) - expected).norm() < 1e-13);
                let mut r = [0.0; 9];
                angle_axis_to_rotation_matrix(w.as_slice(), &mut r);
                let m = nalgebra::Matrix3::from_row_slice(&r);
                assert!((m - exp_so3(&w).to_rotation_matrix().into_inner()).norm() < 1e-13);
            }
        }
    }

    #[test]
    fn lie_quaternion_rotate_point_and_matrix() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let q = exp_so3(&random_vec(&mut rng, 2.0));
            let p = random_vec(&mut rng, 3.0);
            let qs = [q.i, q.j, q.k, q.w];
            let mut out = [0.0; 3];
            unit_quaternion_rotate_point(&qs, p.as_slice(), &mut out);
            assert!((Vector3::from(out) - q * p).norm() < 1e-13);
            // The normalising rotation ignores the scale of q.
            let scaled = qs.map(|c| -2.5 * c);
            quaternion_rotate_point(&scaled, p.as_slice(), &mut out);
            assert!((Vector3::from(out) - q * p).norm() < 1e-13);
            // A pose [t, q_xyzw] and its inverse.
            let t = random_vec(&mut rng, 4.0);
            let pose = [t.x, t.y, t.z, scaled[0], scaled[1], scaled[2], scaled[3]];
            pose_transform_point(&pose, p.as_slice(), &mut out);
            assert!((Vector3::from(out) - (q * p + t)).norm() < 1e-13);
            let mut back = [0.0; 3];
            pose_inverse_transform_point(&pose, &out, &mut back);
            assert!((Vector3::from(back) - p).norm() < 1e-13);
            let mut r = [0.0; 9];
            quaternion_to_rotation_matrix(&qs, &mut r);
            let m = nalgebra::Matrix3::from_row_slice(&r);
            assert!((m - q.to_rotation_matrix().into_inner()).norm() < 1e-13);
        }
    }

    #[test]
    fn lie_quaternion_product_matches_nalgebra() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for _ in 0..20 {
            let a = Quaternion::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let b = Quaternion::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let mut out = [0.0; 4];
            quaternion_product(&[a.i, a.j, a.k, a.w], &[b.i, b.j, b.k, b.w], &mut out);
            let e = a * b;
            let expected = [e.i, e.j, e.k, e.w];
            for i in 0..4 {
                assert!((out[i] - expected[i]).abs() < 1e-14);
            }
            let mut c = [0.0; 4];
            quaternion_conjugate(&[a.i, a.j, a.k, a.w], &mut c);
            let ac = a.conjugate();
            assert_eq!(c, [ac.i, ac.j, ac.k, ac.w]);
        }
    }

    #[test]
    fn lie_angle_axis_quaternion_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for &scale in &[0.0, 1e-12, 1e-9, 1e-6, 0.1, 1.0] {
            for _ in 0..10 {
                let w = random_vec(&mut rng, scale);
                let mut q = [0.0; 4];
                angle_axis_to_quaternion(w.as_slice(), &mut q);
                let e = exp_so3(&w);
                let expected = [e.i, e.j, e.k, e.w];
                for i in 0..4 {
                    assert!((q[i] - expected[i]).abs() < 1e-15);
                }
                let mut back = [0.0; 3];
                quaternion_to_angle_axis(&q, &mut back);
                assert!((Vector3::from(back) - w).norm() <= 1e-14 * (1.0 + w.norm()));
                // −q and a scaled q give the same rotation vector.
                let neg = [-q[0] * 2.0, -q[1] * 2.0, -q[2] * 2.0, -q[3] * 2.0];
                quaternion_to_angle_axis(&neg, &mut back);
                assert!((Vector3::from(back) - w).norm() <= 1e-14 * (1.0 + w.norm()));
            }
        }
        // Near π and the zero quaternion.
        let w = Vector3::new(0.0, 0.0, PI - 1e-9);
        let q = exp_so3(&w);
        let mut back = [0.0; 3];
        quaternion_to_angle_axis(&[q.i, q.j, q.k, q.w], &mut back);
        assert!((Vector3::from(back) - log_so3(&q)).norm() < 1e-12);
        quaternion_to_angle_axis(&[0.0; 4], &mut back);
        assert_eq!(back, [0.0; 3]);
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.2, 0.1));
        quaternion_to_angle_axis(&[q.i, q.j, q.k, q.w], &mut back);
        assert!((Vector3::from(back) - Vector3::new(0.3, 0.2, 0.1)).norm() < 1e-15);
    }

    use crate::Jet;

    /// Compares the jet derivatives of `f` (ℝᵏ → ℝʳ, k ≤ 4) at `x` with central differences.
    fn check_jet_derivatives(
        x: &[f64],
        rows: usize,
        f_jet: impl Fn(&[Jet<4>], &mut [Jet<4>]),
        f: impl Fn(&[f64], &mut [f64]),
    ) {
        let k = x.len();
        let xj: Vec<Jet<4>> = (0..k).map(|i| Jet::variable(x[i], i)).collect();
        let mut out = vec![Jet::constant(0.0); rows];
        f_jet(&xj, &mut out);
        let mut value = vec![0.0; rows];
        f(x, &mut value);
        let h = 1e-6;
        for r in 0..rows {
            assert!((out[r].a - value[r]).abs() < 1e-14);
            for i in 0..k {
                assert!(out[r].v[i].is_finite(), "NaN derivative at {x:?}");
                let mut xp = x.to_vec();
                let mut xm = x.to_vec();
                xp[i] += h;
                xm[i] -= h;
                let (mut fp, mut fm) = (vec![0.0; rows], vec![0.0; rows]);
                f(&xp, &mut fp);
                f(&xm, &mut fm);
                let numeric = (fp[r] - fm[r]) / (2.0 * h);
                assert!(
                    (out[r].v[i] - numeric).abs() < 1e-8,
                    "d out[{r}]/d x[{i}] at {x:?}: jet {} numeric {numeric}",
                    out[r].v[i]
                );
            }
        }
    }

    #[test]
    fn lie_generic_rotations_have_correct_jet_derivatives() {
        let p = [0.3, -1.2, 2.0];
        for aa in [
            [0.0, 0.0, 0.0],
            [1e-10, -2e-10, 5e-11],
            [1e-5, 2e-5, -1e-5],
            [0.4, -0.3, 1.1],
        ] {
            check_jet_derivatives(
                &aa,
                3,
                |a, out| {
                    let pj = p.map(Jet::constant);
                    angle_axis_rotate_point(a, &pj, out)
                },
                |a, out| angle_axis_rotate_point(a, &p, out),
            );
            check_jet_derivatives(
                &aa,
                9,
                angle_axis_to_rotation_matrix::<Jet<4>>,
                angle_axis_to_rotation_matrix::<f64>,
            );
            check_jet_derivatives(
                &aa,
                4,
                angle_axis_to_quaternion::<Jet<4>>,
                angle_axis_to_quaternion::<f64>,
            );
        }
        for q in [
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, -1.0],
            [1e-10, 0.0, -1e-10, 1.0],
            [-0.5, 0.5, 0.5, 0.5],
            [-0.5, 0.5, 0.5, -0.5],
            [0.2, -0.7, 1.1, 0.4],
        ] {
            check_jet_derivatives(
                &q,
                3,
                quaternion_to_angle_axis::<Jet<4>>,
                quaternion_to_angle_axis::<f64>,
            );
            check_jet_derivatives(
                &q,
                3,
                |a, out| {
                    let pj = p.map(Jet::constant);
                    quaternion_rotate_point(a, &pj, out)
                },
                |a, out| quaternion_rotate_point(a, &p, out),
            );
            let pose = [0.3, -0.1, 2.0, q[0], q[1], q[2], q[3]];
            check_jet_derivatives(
                &p,
                3,
                |x, out| {
                    let pj = pose.map(Jet::constant);
                    pose_transform_point(&pj, x, out)
                },
                |x, out| pose_transform_point(&pose, x, out),
            );
        }
    }
}
