//! Perspective-three-point: Lambda Twist (Persson & Nordberg, ECCV 2018) and the P3P RANSAC
//! estimator.
//!
//! # Problem
//!
//! Given three world points `x_i` and their unit bearings `y_i` in the camera, find
//! `T_cw = (R, t)` with `λ_i y_i = R x_i + t`, `λ_i > 0`.
//!
//! # Method (Lambda Twist)
//!
//! Preserving the distances gives three quadrics in `Λ = (λ₁, λ₂, λ₃)`:
//! `Λᵀ M_ij Λ = a_ij`, with `a_ij = |x_i − x_j|²` and `b_ij = −2 y_iᵀ y_j` in
//! `M_ij = e_i e_iᵀ + e_j e_jᵀ + (b_ij/2)(e_i e_jᵀ + e_j e_iᵀ)`. Eliminating the constants
//! gives two homogeneous conics `D₁ = a₂₃ M₁₂ − a₁₂ M₂₃`, `D₂ = a₂₃ M₁₃ − a₁₃ M₂₃`.
//! A real root `γ` of the cubic `det(D₁ + γ D₂) = 0` makes `D₀ = D₁ + γ D₂` a degenerate
//! conic: with its non-zero eigenpairs `(σ₁ > 0, e₁)`, `(σ₂ < 0, e₂)`,
//! `Λᵀ D₀ Λ = 0 ⇔ (e₁ − s e₂)ᵀ Λ = 0`, `s = ±√(−σ₂/σ₁)` — two planes. On each plane
//! `λ₁ = w₀ λ₂ + w₁ λ₃`; with `λ₃ = τ λ₂` the ratio of the 12- and 13-equations is a
//! quadratic in `τ`, and the 23-equation gives `λ₂ = √(a₂₃ / (τ² + b₂₃ τ + 1))`.
//! Each `Λ` is refined by Newton steps on the three distance equations; the pose follows
//! from `R [x₁−x₂, x₁−x₃, (x₁−x₂)×(x₁−x₃)] = [λ₁y₁−λ₂y₂, λ₁y₁−λ₃y₃, (…)×(…)]`,
//! `t = λ₁ y₁ − R x₁`. Up to 4 solutions.

use super::correspondences::{split, PointObservation};
use super::error::{GeometryError, Result};
use super::linalg::nearest_rotation;
use super::polynomial::{solve_cubic, solve_quadratic};
use super::pose::{is_finite3, is_valid_bearing};
use super::pose_refinement::{refine_pose, reprojection_error, RefineOptions};
use super::ransac::{RansacModel, ResidualUnits};
use factorgraph::lie::Se3;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Adjugate of a 3×3 matrix (columns `r₁×r₂, r₂×r₀, r₀×r₁` of the rows `r_k`).
fn adjugate(m: &Matrix3<f64>) -> Matrix3<f64> {
    let r0 = m.row(0).transpose();
    let r1 = m.row(1).transpose();
    let r2 = m.row(2).transpose();
    Matrix3::from_columns(&[r1.cross(&r2), r2.cross(&r0), r0.cross(&r1)])
}

/// Newton refinement of `Λ` on `λ_i² + λ_j² + b_ij λ_i λ_j = a_ij`.
fn refine_lambda(l: &mut Vector3<f64>, a: [f64; 3], b: [f64; 3]) {
    let (a12, a13, a23) = (a[0], a[1], a[2]);
    let (b12, b13, b23) = (b[0], b[1], b[2]);
    let res = |l: &Vector3<f64>| {
        Vector3::new(
            l[0] * l[0] + l[1] * l[1] + b12 * l[0] * l[1] - a12,
            l[0] * l[0] + l[2] * l[2] + b13 * l[0] * l[2] - a13,
            l[1] * l[1] + l[2] * l[2] + b23 * l[1] * l[2] - a23,
        )
    };
    for _ in 0..5 {
        let r = res(l);
        if r.norm() <= 1e-15 * (a12 + a13 + a23) {
            return;
        }
        let j = Matrix3::new(
            2.0 * l[0] + b12 * l[1],
            2.0 * l[1] + b12 * l[0],
            0.0,
            2.0 * l[0] + b13 * l[2],
            0.0,
            2.0 * l[2] + b13 * l[0],
            0.0,
            2.0 * l[1] + b23 * l[2],
            2.0 * l[2] + b23 * l[1],
        );
        let Some(ji) = j.try_inverse() else { return };
        let next = *l - ji * r;
        if !is_finite3(&next) || res(&next).norm() >= r.norm() {
            return;
        }
        *l = next;
    }
}

/// Lambda Twist P3P from exactly 3 correspondences [`PointObservation`] `(X_w, f)` (bearings
/// of any non-zero length). Returns up to 4 poses `T_cw` (possibly none when no real,
/// positive-depth solution exists).
///
/// Errors: wrong number of inputs, non-finite input, collinear or coincident world points
/// ([`GeometryError::Degenerate`]).
pub fn p3p(correspondences: &[PointObservation]) -> Result<Vec<Se3>> {
    if correspondences.len() != 3 {
        return Err(GeometryError::InvalidInput(
            "P3P needs exactly 3 point-bearing correspondences",
        ));
    }
    let (points_w, bearings) = split(correspondences);
    let (points_w, bearings) = (points_w.as_slice(), bearings.as_slice());
    if !points_w.iter().all(is_finite3) || !bearings.iter().all(is_valid_bearing) {
        return Err(GeometryError::InvalidInput(
            "non-finite point, or zero, non-finite or out-of-range bearing (scale bearings to unit length)",
        ));
    }
    let y = [
        bearings[0].normalize(),
        bearings[1].normalize(),
        bearings[2].normalize(),
    ];
    // Coincident bearings cannot see distinct world points: any "solution" would be an
    // artefact of round-off (at ~1e8 m).
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if y[i].cross(&y[j]).norm() <= 1e-10 {
            return Err(GeometryError::Degenerate("coincident bearings"));
        }
    }
    let x = points_w;
    let (d12, d13, d23) = (x[0] - x[1], x[0] - x[2], x[1] - x[2]);
    let (a12, a13, a23) = (d12.norm_squared(), d13.norm_squared(), d23.norm_squared());
    let n = d12.cross(&d13);
    let scale = a12.max(a13).max(a23);
    if scale <= 0.0 || n.norm() <= 1e-10 * scale {
        return Err(GeometryError::Degenerate(
            "collinear or coincident world points",
        ));
    }
    let (b12, b13, b23) = (
        -2.0 * y[0].dot(&y[1]),
        -2.0 * y[0].dot(&y[2]),
        -2.0 * y[1].dot(&y[2]),
    );
    let m12 = Matrix3::new(1.0, 0.5 * b12, 0.0, 0.5 * b12, 1.0, 0.0, 0.0, 0.0, 0.0);
    let m13 = Matrix3::new(1.0, 0.0, 0.5 * b13, 0.0, 0.0, 0.0, 0.5 * b13, 0.0, 1.0);
    let m23 = Matrix3::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.5 * b23, 0.0, 0.5 * b23, 1.0);
    let d1 = a23 * m12 - a12 * m23;
    let d2 = a23 * m13 - a13 * m23;
    // det(D1 + γ D2) = det D1 + γ tr(adj(D1) D2) + γ² tr(D1 adj(D2)) + γ³ det D2
    let c3 = d2.determinant();
    let c2 = (d1 * adjugate(&d2)).trace();
    let c1 = (adjugate(&d1) * d2).trace();
    let c0 = d1.determinant();
    // Choose the root whose degenerate conic is the best-separated real line pair.
    // (quality, σ₁, σ₂, e₁, e₂) of the best degenerate conic.
    type LinePair = (f64, f64, f64, Vector3<f64>, Vector3<f64>);
    let mut best: Option<LinePair> = None;
    for g in solve_cubic(c3, c2, c1, c0) {
        let d0 = d1 + g * d2;
        if !d0.iter().all(|v| v.is_finite()) {
            continue;
        }
        let Some(eig) = SymmetricEigen::try_new(d0, f64::EPSILON, 1000) else {
            continue;
        };
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&i, &j| {
            eig.eigenvalues[j]
                .abs()
                .total_cmp(&eig.eigenvalues[i].abs())
        });
        let (l0, l1) = (eig.eigenvalues[idx[0]], eig.eigenvalues[idx[1]]);
        let prod = l0 * l1;
        if prod.is_nan() || prod >= 0.0 {
            continue;
        }
        let quality = l1.abs() / l0.abs();
        if best.as_ref().is_none_or(|b| quality > b.0) {
            let e0 = eig.eigenvectors.column(idx[0]).into_owned();
            let e1 = eig.eigenvectors.column(idx[1]).into_owned();
            best = Some((quality, l0, l1, e0, e1));
        }
    }
    let Some((_, l0, l1, e0, e1)) = best else {
        return Ok(Vec::new());
    };
    let v = (-l1 / l0).sqrt();
    let mut lambdas: Vec<Vector3<f64>> = Vec::with_capacity(4);
    for s in [v, -v] {
        let denom = s * e1[0] - e0[0];
        if denom.abs() <= 1e-14 {
            continue;
        }
        let w2 = 1.0 / denom;
        let w0 = (e0[1] - s * e1[1]) * w2;
        let w1 = (e0[2] - s * e1[2]) * w2;
        let qa = (a13 - a12) * w1 * w1 - a12 * b13 * w1 - a12;
        let qb = 2.0 * (a13 - a12) * w0 * w1 + a13 * b12 * w1 - a12 * b13 * w0;
        let qc = (a13 - a12) * w0 * w0 + a13 * b12 * w0 + a13;
        for tau in solve_quadratic(qa, qb, qc) {
            if tau.is_nan() || tau <= 0.0 {
                continue;
            }
            let den = tau * (b23 + tau) + 1.0;
            if den.is_nan() || den <= 0.0 {
                continue;
            }
            let l2 = (a23 / den).sqrt();
            let l3 = tau * l2;
            let l1v = w0 * l2 + w1 * l3;
            if l1v > 0.0 {
                lambdas.push(Vector3::new(l1v, l2, l3));
            }
        }
    }
    let xmat = Matrix3::from_columns(&[d12, d13, n]);
    let xinv = xmat
        .try_inverse()
        .ok_or(GeometryError::Degenerate("collinear world points"))?;
    let mut poses: Vec<Se3> = Vec::with_capacity(lambdas.len());
    for mut l in lambdas {
        refine_lambda(&mut l, [a12, a13, a23], [b12, b13, b23]);
        let (p1, p2, p3) = (y[0] * l[0], y[1] * l[1], y[2] * l[2]);
        let (yd1, yd2) = (p1 - p2, p1 - p3);
        let ymat = Matrix3::from_columns(&[yd1, yd2, yd1.cross(&yd2)]);
        let Ok(r) = nearest_rotation(&(ymat * xinv)) else {
            continue;
        };
        let t = p1 - r * x[0];
        let pose = Se3::from_matrix_parts(r, t);
        if is_finite3(&t)
            && poses.iter().all(|p| {
                (p.rotation_matrix() - r).norm() + (p.translation - t).norm()
                    > 1e-9 * (1.0 + t.norm())
            })
        {
            poses.push(pose);
        }
    }
    Ok(poses)
}

/// RANSAC estimator for the absolute pose `T_cw` with [`p3p`] as minimal solver.
///
/// Datum: [`PointObservation`] `(X_w, f)` — world point and its bearing / normalised observation (`f.z > 0`);
/// model: `T_cw`; residual: [`reprojection_error`] on the normalised image plane (threshold
/// e.g. `1/f` for 1 px; points behind the camera get `+∞`); refit: Levenberg–Marquardt
/// ([`refine_pose`]) on all inliers from the RANSAC model.
#[derive(Debug, Clone, Copy, Default)]
pub struct PnPEstimator {
    /// Options of the final LM refit.
    pub refine: RefineOptions,
}

impl RansacModel for PnPEstimator {
    type Model = Se3;
    type Datum = PointObservation;

    fn sample_size(&self) -> usize {
        3
    }

    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model> {
        p3p(sample).unwrap_or_default()
    }

    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64 {
        reprojection_error(model, &datum.0, &datum.1)
    }

    fn residual_units(&self) -> ResidualUnits {
        ResidualUnits::NormalizedImagePlane
    }

    fn refit(&self, inliers: &[Self::Datum], model: &Self::Model) -> Option<Self::Model> {
        refine_pose(inliers, model, &self.refine)
            .ok()
            .map(|r| r.pose)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::correspondences::zip;
    use super::super::test_util::{observe, random_camera, rng, scene_points};
    use super::*;
    use factorgraph::lie::rotation_angle;

    pub(crate) fn pose_error(a: &Se3, b: &Se3) -> (f64, f64) {
        (
            rotation_angle(&(a.rotation_matrix().transpose() * b.rotation_matrix())),
            (a.translation - b.translation).norm(),
        )
    }

    #[test]
    fn p3p_true_pose_among_solutions_noise_free() {
        let mut r = rng(71);
        let mut worst: f64 = 0.0;
        let mut max_solutions = 0;
        for _ in 0..200 {
            let cam = random_camera(&mut r);
            let pw = scene_points(&mut r, 3);
            let f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, 0.0)).collect();
            let sols = p3p(&zip(&pw, &f)).unwrap();
            assert!(sols.len() <= 4);
            max_solutions = max_solutions.max(sols.len());
            let best = sols
                .iter()
                .map(|s| {
                    let (er, et) = pose_error(s, &cam);
                    er + et
                })
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(best);
            for s in &sols {
                for (p, b) in pw.iter().zip(&f) {
                    assert!(reprojection_error(s, p, b) < 1e-9);
                }
            }
        }
        println!("MEASURE p3p worst {worst:e} max sols {max_solutions}");
        assert!(worst < 1e-9, "worst {worst}");
        assert!(max_solutions >= 2);
    }

    #[test]
    fn p3p_error_grows_with_noise() {
        let mut errs = Vec::new();
        for sigma in [0.0005, 0.001] {
            let mut r = rng(72);
            let mut acc = Vec::new();
            for _ in 0..300 {
                let cam = random_camera(&mut r);
                let pw = scene_points(&mut r, 3);
                let f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, sigma)).collect();
                let best = p3p(&zip(&pw, &f))
                    .unwrap()
                    .iter()
                    .map(|s| pose_error(s, &cam).1)
                    .fold(f64::INFINITY, f64::min);
                if best.is_finite() {
                    acc.push(best);
                }
            }
            acc.sort_by(f64::total_cmp);
            errs.push(acc[acc.len() / 2]);
        }
        println!("MEASURE p3p median trans err sigma 5e-4/1e-3: {errs:?}");
        let ratio = errs[1] / errs[0];
        assert!(ratio > 1.5 && ratio < 2.6, "{errs:?} {ratio}");
    }

    #[test]
    fn p3p_reports_degenerate_input() {
        let pw = [
            Vector3::new(0.0, 0.0, 5.0),
            Vector3::new(1.0, 1.0, 6.0),
            Vector3::new(2.0, 2.0, 7.0),
        ];
        let f: Vec<_> = pw.iter().map(|p| p / p.z).collect();
        assert!(matches!(
            p3p(&zip(&pw, &f)),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            p3p(&zip(&pw[..2], &f[..2])),
            Err(GeometryError::InvalidInput(_))
        ));
    }
}
