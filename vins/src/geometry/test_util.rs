//! Shared helpers for the unit tests (synthetic scenes, Gaussian noise).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::{exp_so3_matrix, Se3};
use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The correspondences `(a[i], b[i])` of two parallel slices.
pub fn zip(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    a.iter().copied().zip(b.iter().copied()).collect()
}

/// Seeded generator.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Standard normal sample (the project's one helper, `factorgraph::testing::gaussian`).
pub fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    factorgraph::testing::gaussian(rng, 1.0)
}

/// Isotropic 3-D Gaussian vector with standard deviation `sigma`.
pub fn gauss3(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    factorgraph::testing::gaussian_vector3(rng, sigma)
}

/// Random rotation with angle up to `max_angle` radians.
pub fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> nalgebra::Matrix3<f64> {
    let axis = Vector3::new(gauss(rng), gauss(rng), gauss(rng)).normalize();
    exp_so3_matrix(&(axis * rng.random_range(0.0..max_angle)))
}

/// Uniform point in the box `[lo, hi]`.
pub fn uniform3(rng: &mut ChaCha8Rng, lo: Vector3<f64>, hi: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(lo.x..hi.x),
        rng.random_range(lo.y..hi.y),
        rng.random_range(lo.z..hi.z),
    )
}

/// World points in front of the identity camera: x,y ∈ [−2, 2], depth z ∈ [4, 8].
pub fn scene_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| {
            uniform3(
                rng,
                Vector3::new(-2.0, -2.0, 4.0),
                Vector3::new(2.0, 2.0, 8.0),
            )
        })
        .collect()
}

/// Random camera pose `T_cw` looking roughly at the scene of [`scene_points`]
/// (small rotation, centre within ±1 of the origin), so that all points have z_c > 0.
pub fn random_camera(rng: &mut ChaCha8Rng) -> Se3 {
    let r = random_rotation(rng, 0.3);
    let c = uniform3(
        rng,
        Vector3::new(-1.0, -1.0, -1.0),
        Vector3::new(1.0, 1.0, 0.5),
    );
    Se3::from_matrix_parts(r, -(r * c))
}

/// Normalised observation `(x/z, y/z, 1)` of `p_w` in camera `t_cw`, plus pixel noise
/// `sigma` (in normalised units) on both image coordinates.
pub fn observe(rng: &mut ChaCha8Rng, t_cw: &Se3, p_w: &Vector3<f64>, sigma: f64) -> Vector3<f64> {
    let p = t_cw.transform_point(p_w);
    let uv = Vector2::new(p.x / p.z, p.y / p.z);
    Vector3::new(uv.x + sigma * gauss(rng), uv.y + sigma * gauss(rng), 1.0)
}

/// Standard-normal quantile of the 0.1 % / 99.9 % tails (the spread windows of the tests).
pub const Z_999: f64 = 3.0902;
