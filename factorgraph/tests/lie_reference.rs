//! `factorgraph::lie` against references that do not go through the module itself:
//! - `Se3` composition, inverse and action against 4 × 4 homogeneous matrices built from an
//!   explicit quaternion-to-matrix formula (poses made with `Se3::new`, not with `exp`);
//! - `Se3::log` against the matrix logarithm written out (`θ = acos((tr R − 1)/2)`,
//!   `ρ = V⁻¹ t` with `V` inverted numerically by LU);
//! - the SO(3) Jacobians on both sides of their series/closed-form switch (θ = 10⁻²) against
//!   Taylor series summed to convergence, to 2e-15: a branch error far below the 10⁻⁴ the
//!   functions change between the two sides shows.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::{
    left_jacobian_inverse_so3, left_jacobian_so3, right_jacobian_inverse_so3, right_jacobian_so3,
    Se3,
};
use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `R(q)` for a unit quaternion `w + xi + yj + zk` (Hamilton), written out.
fn rotation_matrix(w: f64, x: f64, y: f64, z: f64) -> Matrix3<f64> {
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

struct Pose {
    se3: Se3,
    matrix: Matrix4<f64>,
}

fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
    let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    let [w, x, y, z] = q.map(|c| c / n);
    let t = Vector3::new(
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
    );
    let se3 = Se3::new(
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        t,
    );
    let mut matrix = Matrix4::identity();
    matrix
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&rotation_matrix(w, x, y, z));
    matrix.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    Pose { se3, matrix }
}

fn homogeneous(t: &Se3) -> Matrix4<f64> {
    let q = t.rotation.quaternion();
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&rotation_matrix(q.w, q.i, q.j, q.k));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t.translation);
    m
}

#[test]
fn se3_group_operations_match_homogeneous_matrices() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..50 {
        let (a, b) = (random_pose(&mut rng), random_pose(&mut rng));
        let ab = a.se3.compose(&b.se3);
        assert!((homogeneous(&ab) - a.matrix * b.matrix).norm() < 1e-13);
        let inv = a.se3.inverse();
        assert!((homogeneous(&inv) * a.matrix - Matrix4::identity()).norm() < 1e-13);
        let p = Vector3::new(0.3, -1.2, 2.5);
        let expected = a.matrix * p.push(1.0);
        assert!((a.se3.transform_point(&p) - expected.xyz()).norm() < 1e-13);
    }
}

/// `[v]×`, written out.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[test]
fn se3_log_matches_the_matrix_logarithm() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..50 {
        let pose = random_pose(&mut rng);
        let r = pose.matrix.fixed_view::<3, 3>(0, 0).into_owned();
        let t = pose.matrix.fixed_view::<3, 1>(0, 3).into_owned();
        let theta = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
        if !(0.05..3.0).contains(&theta) {
            continue; // The matrix formula is ill-conditioned near 0 and π.
        }
        let s = r - r.transpose();
        let phi = theta / (2.0 * theta.sin()) * Vector3::new(s[(2, 1)], s[(0, 2)], s[(1, 0)]);
        let w = skew(&phi);
        let v = Matrix3::identity()
            + w * ((1.0 - theta.cos()) / (theta * theta))
            + w * w * ((theta - theta.sin()) / (theta * theta * theta));
        let rho = v.lu().solve(&t).unwrap();
        let xi = pose.se3.log();
        for k in 0..3 {
            assert!((xi[k] - rho[k]).abs() < 1e-11, "ρ {xi:?} vs {rho:?}");
            assert!((xi[3 + k] - phi[k]).abs() < 1e-11, "φ {xi:?} vs {phi:?}");
        }
    }
}

/// `Σₖ (−1)ᵏ θ²ᵏ / (2k + offset)!`, summed until the terms vanish.
fn alternating_series(theta_sq: f64, offset: u32) -> f64 {
    let mut sum = 0.0;
    let mut term = 1.0 / (1..=offset).map(f64::from).product::<f64>();
    for k in 0..30u32 {
        sum += term;
        let n = f64::from(2 * k + offset);
        term *= -theta_sq / ((n + 1.0) * (n + 2.0));
    }
    sum
}

/// `Jr(ω) = I − a [ω]× + b [ω]×²`, `a = (1 − cos θ)/θ²`, `b = (θ − sin θ)/θ³` by series.
fn right_jacobian_reference(omega: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = omega.norm_squared();
    let w = skew(omega);
    Matrix3::identity() - w * alternating_series(t2, 2) + w * w * alternating_series(t2, 3)
}

/// `Jr⁻¹(ω) = I + ½ [ω]× + c [ω]×²` with `c = 1/θ² − (1 + cos θ)/(2θ sin θ)` from the
/// cotangent series: `c = Σ_{n≥1} |B₂ₙ| θ²ⁿ⁻² / (2n)! = 1/12 + θ²/720 + θ⁴/30240 + …`.
fn right_jacobian_inverse_reference(omega: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = omega.norm_squared();
    // |B₂|, |B₄|, …, |B₁₆|.
    let bernoulli = [
        1.0 / 6.0,
        1.0 / 30.0,
        1.0 / 42.0,
        1.0 / 30.0,
        5.0 / 66.0,
        691.0 / 2730.0,
        7.0 / 6.0,
        3617.0 / 510.0,
    ];
    let mut c = 0.0;
    let mut power = 1.0;
    let mut factorial = 1.0;
    for (i, b) in bernoulli.iter().enumerate() {
        let n = (i + 1) as f64;
        factorial *= (2.0 * n - 1.0) * (2.0 * n);
        c += b * power / factorial;
        power *= t2;
    }
    let w = skew(omega);
    Matrix3::identity() + w * 0.5 + w * w * c
}

#[test]
fn so3_jacobians_match_converged_series_on_both_sides_of_the_switch() {
    let axis = Vector3::new(0.48, -0.6, 0.64);
    for theta in [1e-6, 1e-3, 0.99e-2, 1e-2, 1.01e-2, 0.05] {
        let omega = axis * theta;
        let jr = right_jacobian_reference(&omega);
        let jr_inv = right_jacobian_inverse_reference(&omega);
        // The closed forms lose ~ε/θ² to cancellation in a, b, c, multiplied by ‖[ω]×²‖ = θ²:
        // the entries stay accurate to a few ε.
        let cases = [
            ("Jr", right_jacobian_so3(&omega), jr),
            ("Jl", left_jacobian_so3(&omega), jr.transpose()),
            ("Jr⁻¹", right_jacobian_inverse_so3(&omega), jr_inv),
            (
                "Jl⁻¹",
                left_jacobian_inverse_so3(&omega),
                jr_inv.transpose(),
            ),
        ];
        for (name, actual, expected) in cases {
            let error = (actual - expected).abs().max();
            assert!(error < 2e-15, "{name} at θ = {theta}: error {error:e}");
        }
        // The references are consistent: Jr · Jr⁻¹ = I.
        assert!((jr * jr_inv - Matrix3::identity()).abs().max() < 1e-15);
    }
}
