//! The reprojection residual of calibration for the pinhole radial-tangential model (OpenCV's
//! `k1 k2 p1 p2 k3`), with analytic Jacobians.
//!
//! ```text
//! p_c = R(ω) X_b + t                       (board point in the camera frame, T_cb = [ω, t])
//! (x, y) = (p_c,x / p_c,z, p_c,y / p_c,z)
//! r² = x² + y²,  ρ = 1 + k1 r² + k2 r⁴ + k3 r⁶
//! x_d = x ρ + 2 p1 x y + p2 (r² + 2x²),  y_d = y ρ + p1 (r² + 2y²) + 2 p2 x y
//! r = (fx x_d + cx − u, fy y_d + cy − v)
//! ```
//!
//! Jacobians: `∂r/∂θ` in closed form; `∂r/∂(ω, t) = ∂r/∂p_c · [−R(ω) [X_b]× J_r(ω), I]`, from
//! `Exp(ω + δ) ≈ Exp(ω) Exp(J_r(ω) δ)`. This is the same residual as
//! [`ReprojectionFactor<PinholeRadtan>`](super::ReprojectionFactor) (which differentiates the
//! model's generic projection with jets of size 15), at about a tenth of the cost: calibration
//! evaluates it for every corner at every iteration.

use crate::camera::{distort_radtan_with_jacobian, MIN_PINHOLE_DEPTH};
use factorgraph::lie::{exp_so3_matrix, hat, right_jacobian_so3};
use factorgraph::{CostFunction, Jacobians};
use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

/// Analytic reprojection residual of one board corner for [`PinholeRadtan`](crate::camera::PinholeRadtan) (module docs).
#[derive(Debug, Clone, Copy)]
pub struct RadtanReprojection {
    /// The corner in the board frame.
    pub point_b: Vector3<f64>,
    /// The detected pixel.
    pub uv: Vector2<f64>,
}

/// Intrinsics `fx fy cx cy k1 k2 p1 p2 k3`, pose `[ω, t]`.
const SIZES: [usize; 2] = [9, 6];

impl CostFunction for RadtanReprojection {
    fn num_residuals(&self) -> usize {
        2
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &SIZES
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (Some(k), Some(pose)) = (parameters.first(), parameters.get(1)) else {
            return false;
        };
        if k.len() < 9 || pose.len() < 6 || residuals.len() < 2 {
            return false;
        }
        let omega = Vector3::new(pose[0], pose[1], pose[2]);
        let rotation = exp_so3_matrix(&omega);
        let rotated = rotation * self.point_b;
        let p_c = rotated + Vector3::new(pose[3], pose[4], pose[5]);
        if !(p_c.z > MIN_PINHOLE_DEPTH) {
            return false;
        }
        let inv_z = 1.0 / p_c.z;
        let (x, y) = (p_c.x * inv_z, p_c.y * inv_z);
        let distortion = [k[4], k[5], k[6], k[7], k[8]];
        let ((xd, yd), d_distort) = distort_radtan_with_jacobian(&distortion, x, y);
        let (fx, fy) = (k[0], k[1]);
        residuals[0] = fx * xd + k[2] - self.uv.x;
        residuals[1] = fy * yd + k[3] - self.uv.y;
        let Some(jacobians) = jacobians else {
            return true;
        };
        if let Some(j) = jacobians.first_mut().and_then(Option::as_deref_mut) {
            if j.len() < 18 {
                return false;
            }
            let r2 = x * x + y * y;
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let xy2 = 2.0 * x * y;
            // Row u: fx fy cx cy k1 k2 p1 p2 k3.
            j[..9].copy_from_slice(&[
                xd,
                0.0,
                1.0,
                0.0,
                fx * x * r2,
                fx * x * r4,
                fx * xy2,
                fx * (r2 + 2.0 * x * x),
                fx * x * r6,
            ]);
            j[9..18].copy_from_slice(&[
                0.0,
                yd,
                0.0,
                1.0,
                fy * y * r2,
                fy * y * r4,
                fy * (r2 + 2.0 * y * y),
                fy * xy2,
                fy * y * r6,
            ]);
        }
        if let Some(j) = jacobians.get_mut(1).and_then(Option::as_deref_mut) {
            if j.len() < 12 {
                return false;
            }
            // ∂r/∂p_c = diag(fx, fy) · ∂(x_d, y_d)/∂(x, y) · ∂(x, y)/∂p_c.
            let [jxx, jxy, jyx, jyy] = d_distort;
            let a = [fx * jxx, fx * jxy, fy * jyx, fy * jyy];
            let d_point = Matrix2x3::new(
                a[0] * inv_z,
                a[1] * inv_z,
                -(a[0] * x + a[1] * y) * inv_z,
                a[2] * inv_z,
                a[3] * inv_z,
                -(a[2] * x + a[3] * y) * inv_z,
            );
            let d_omega: Matrix3<f64> = -rotation * hat(&self.point_b) * right_jacobian_so3(&omega);
            let d_rotation = d_point * d_omega;
            for row in 0..2 {
                let out = &mut j[6 * row..6 * row + 6];
                for c in 0..3 {
                    out[c] = d_rotation[(row, c)];
                    out[3 + c] = d_point[(row, c)];
                }
            }
        }
        true
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::calibration::ReprojectionFactor;
    use crate::camera::PinholeRadtan;
    use factorgraph::testing::check_cost_function_jacobians;
    use factorgraph::AutoDiffCostFunction;

    const INTRINSICS: [f64; 9] = [
        536.0, 535.0, 342.0, 235.0, -0.26, -0.05, 0.0018, -0.0003, 0.25,
    ];

    fn cases() -> Vec<(Vector3<f64>, Vector2<f64>, [f64; 6])> {
        vec![
            (
                Vector3::new(0.03, 0.06, 0.0),
                Vector2::new(300.0, 200.0),
                [0.2, -0.3, 0.1, -0.05, 0.04, 0.5],
            ),
            (
                Vector3::new(0.15, 0.0, 0.0),
                Vector2::new(100.0, 400.0),
                [-1.1, 0.4, 2.3, 0.1, -0.2, 0.8],
            ),
            // A rotation vector near zero (the small-angle branch of Exp and J_r).
            (
                Vector3::new(-0.1, 0.2, 0.0),
                Vector2::new(250.0, 260.0),
                [1e-9, -2e-9, 0.0, 0.02, 0.01, 0.6],
            ),
        ]
    }

    #[test]
    fn jacobians_match_numeric_differentiation() {
        for (point_b, uv, pose) in cases() {
            let cost = RadtanReprojection { point_b, uv };
            let report =
                check_cost_function_jacobians(&cost, &[None, None], &[&INTRINSICS, &pose], 1e-6);
            assert!(report.ok, "{report:?}");
        }
    }

    #[test]
    fn agrees_with_the_jet_factor() {
        for (point_b, uv, pose) in cases() {
            let analytic = RadtanReprojection { point_b, uv };
            let jets = AutoDiffCostFunction::<_, 15>::new(
                ReprojectionFactor::<PinholeRadtan>::new(point_b, uv),
            );
            let params: [&[f64]; 2] = [&INTRINSICS, &pose];
            let (mut ra, mut rj) = ([0.0; 2], [0.0; 2]);
            let (mut ka, mut kj) = ([0.0; 18], [0.0; 18]);
            let (mut pa, mut pj) = ([0.0; 12], [0.0; 12]);
            assert!(analytic.evaluate(
                &params,
                &mut ra,
                Some(&mut [Some(&mut ka[..]), Some(&mut pa[..])])
            ));
            assert!(jets.evaluate(
                &params,
                &mut rj,
                Some(&mut [Some(&mut kj[..]), Some(&mut pj[..])])
            ));
            let close = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-9 * (1.0 + y.abs()))
            };
            assert!(close(&ra, &rj), "{ra:?} vs {rj:?}");
            assert!(close(&ka, &kj), "{ka:?} vs {kj:?}");
            assert!(close(&pa, &pj), "{pa:?} vs {pj:?}");
        }
    }

    #[test]
    fn behind_the_camera_is_not_evaluable() {
        let cost = RadtanReprojection {
            point_b: Vector3::new(0.0, 0.0, 0.0),
            uv: Vector2::new(0.0, 0.0),
        };
        let pose = [0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        let mut r = [0.0; 2];
        assert!(!cost.evaluate(&[&INTRINSICS, &pose], &mut r, None));
        assert!(!cost.evaluate(&[&INTRINSICS[..4], &pose], &mut r, None));
    }
}
