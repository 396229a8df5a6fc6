//! Fundamental matrix: normalised 8-point algorithm (Hartley 1997) and its RANSAC estimator.
//!
//! For pixel correspondences `p1 ↔ p2` (homogeneous `p̃ = (u, v, 1)`),
//! `p̃2ᵀ F p̃1 = 0`; with intrinsics `K1, K2` and the relative pose `T_21`,
//! `F = K2⁻ᵀ [t]ₓ R K1⁻¹`.
//!
//! Algorithm: Hartley-normalise each image (`q = T p̃`, centroid 0, mean distance √2), solve
//! the `n×9` linear system in least squares (SVD null vector), project the result to rank 2
//! by zeroing its smallest singular value, de-normalise `F = T2ᵀ F̂ T1`, and scale to unit
//! Frobenius norm. Planar scenes (and pure rotations) give a null space of dimension ≥ 3 and
//! are reported as [`GeometryError::Degenerate`].

use super::correspondences::{split, PointPair};
use super::error::{GeometryError, Result};
use super::essential::{epipolar_matrix, hartley_normalization, mat_from_row_major, RANK_TOL};
use super::linalg::{right_singular, svd3};
use super::ransac::{RansacModel, ResidualUnits};
use nalgebra::{Matrix3, Vector2, Vector3};

/// Closest rank-2 matrix (Frobenius): `U diag(σ₁, σ₂, 0) Vᵀ`.
pub fn enforce_rank2(m: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let (u, s, v) = svd3(m)?;
    Ok(u * Matrix3::from_diagonal(&Vector3::new(s[0], s[1], 0.0)) * v.transpose())
}

/// Normalised 8-point fundamental matrix from `n ≥ 8` pixel correspondences
/// [`PointPair`] `(p1, p2)` (`p̃2ᵀ F p̃1 = 0`), unit Frobenius norm, rank 2.
///
/// Errors: fewer than 8 pairs, non-finite input, and
/// [`GeometryError::Degenerate`] for coincident points or a null space of dimension > 1
/// (planar scene, pure rotation, repeated points).
pub fn fundamental_8point(pairs: &[PointPair]) -> Result<Matrix3<f64>> {
    let (p1, p2) = split(pairs);
    let (p1, p2) = (p1.as_slice(), p2.as_slice());
    if p1.len() < 8 {
        return Err(GeometryError::NotEnoughData {
            needed: 8,
            got: p1.len(),
        });
    }
    if !p1
        .iter()
        .chain(p2)
        .all(|p| p.x.is_finite() && p.y.is_finite())
    {
        return Err(GeometryError::InvalidInput("non-finite pixel coordinate"));
    }
    let t1 = hartley_normalization(p1)?;
    let t2 = hartley_normalization(p2)?;
    let q1: Vec<Vector3<f64>> = p1
        .iter()
        .map(|p| t1 * Vector3::new(p.x, p.y, 1.0))
        .collect();
    let q2: Vec<Vector3<f64>> = p2
        .iter()
        .map(|p| t2 * Vector3::new(p.x, p.y, 1.0))
        .collect();
    let a = epipolar_matrix(&q1, &q2);
    let (v, s) = right_singular(&a)?;
    if s[7] <= RANK_TOL * s[0] {
        return Err(GeometryError::Degenerate(
            "8-point null space has dimension > 1 (planar scene, pure rotation or repeated points)",
        ));
    }
    let col: Vec<f64> = v.column(8).iter().copied().collect();
    let f_hat = enforce_rank2(&mat_from_row_major(&col))?;
    let f = t2.transpose() * f_hat * t1;
    let n = f.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(GeometryError::Numerical("zero fundamental matrix"));
    }
    Ok(f / n)
}

/// Sampson distance (pixels) of a pixel correspondence to `F`:
/// `|p̃2ᵀ F p̃1| / sqrt((F p̃1)₀² + (F p̃1)₁² + (Fᵀ p̃2)₀² + (Fᵀ p̃2)₁²)`.
pub fn sampson_distance_fundamental(f: &Matrix3<f64>, p1: &Vector2<f64>, p2: &Vector2<f64>) -> f64 {
    let (a, b) = (Vector3::new(p1.x, p1.y, 1.0), Vector3::new(p2.x, p2.y, 1.0));
    let fa = f * a;
    let ftb = f.transpose() * b;
    let num = b.dot(&fa);
    let den = fa.x * fa.x + fa.y * fa.y + ftb.x * ftb.x + ftb.y * ftb.y;
    if den <= 0.0 {
        return if num == 0.0 { 0.0 } else { f64::INFINITY };
    }
    num.abs() / den.sqrt()
}

/// RANSAC estimator for `F` with the 8-point solver as minimal solver.
///
/// Datum: a pixel correspondence [`PointPair`] `(p1, p2)`; model: `F`; residual:
/// [`sampson_distance_fundamental`] in pixels; refit: 8-point on all inliers.
#[derive(Debug, Clone, Copy, Default)]
pub struct FundamentalEstimator;

impl RansacModel for FundamentalEstimator {
    type Model = Matrix3<f64>;
    type Datum = PointPair;

    fn sample_size(&self) -> usize {
        8
    }

    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model> {
        fundamental_8point(sample).into_iter().collect()
    }

    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64 {
        sampson_distance_fundamental(model, &datum.0, &datum.1)
    }

    fn residual_units(&self) -> ResidualUnits {
        ResidualUnits::Pixels
    }

    fn refit(&self, inliers: &[Self::Datum], _model: &Self::Model) -> Option<Self::Model> {
        fundamental_8point(inliers).ok()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::super::correspondences::zip;
    use super::super::essential::{essential_from_pose, matrix_distance_up_to_scale};
    use super::super::test_util::{gauss, random_rotation, rng, scene_points, uniform3};
    use super::*;
    use factorgraph::lie::Se3;
    use rand_chacha::ChaCha8Rng;

    pub(crate) fn k() -> Matrix3<f64> {
        Matrix3::new(500.0, 0.0, 320.0, 0.0, 520.0, 240.0, 0.0, 0.0, 1.0)
    }

    pub(crate) fn pixel(k: &Matrix3<f64>, pose: &Se3, p: &Vector3<f64>) -> Vector2<f64> {
        let x = k * pose.transform_point(p);
        Vector2::new(x.x / x.z, x.y / x.z)
    }

    type Scene = (Matrix3<f64>, Se3, Vec<Vector2<f64>>, Vec<Vector2<f64>>);

    /// Two-view pixel scene: returns `(F_true, T_21, p1, p2)` with pixel noise σ.
    pub(crate) fn pixel_scene(r: &mut ChaCha8Rng, pts: &[Vector3<f64>], sigma: f64) -> Scene {
        let rot = random_rotation(r, 0.3);
        let c2 = uniform3(
            r,
            Vector3::new(-1.0, -1.0, -0.5),
            Vector3::new(1.0, 1.0, 0.5),
        )
        .normalize();
        let t21 = Se3::from_matrix_parts(rot, -(rot * c2));
        let kinv = k().try_inverse().unwrap();
        let f = kinv.transpose() * essential_from_pose(&t21) * kinv;
        let noise = |r: &mut ChaCha8Rng| Vector2::new(sigma * gauss(r), sigma * gauss(r));
        let p1 = pts
            .iter()
            .map(|p| pixel(&k(), &Se3::identity(), p) + noise(r))
            .collect();
        let p2 = pts
            .iter()
            .map(|p| pixel(&k(), &t21, p) + noise(r))
            .collect();
        (f, t21, p1, p2)
    }

    #[test]
    fn fundamental_recovers_truth_noise_free() {
        let mut r = rng(61);
        for _ in 0..10 {
            let pts = scene_points(&mut r, 30);
            let (f_true, _, p1, p2) = pixel_scene(&mut r, &pts, 0.0);
            let f = fundamental_8point(&zip(&p1, &p2)).unwrap();
            let d = matrix_distance_up_to_scale(&f, &f_true);
            println!("MEASURE F dist {d:e}");
            assert!(d < 1e-9, "{d}");
            assert!(f.determinant().abs() < 1e-12);
            for (a, b) in p1.iter().zip(&p2) {
                assert!(sampson_distance_fundamental(&f, a, b) < 1e-8);
            }
        }
    }

    /// Whitened error `eᵀ Σ⁻¹ e` of an estimate `F̂` against the Cramér–Rao bound of `F`
    /// (7 dof: unit Frobenius norm, rank 2), from noise-free pixels `c1 ↔ c2` and noise `σ`
    /// (pixels) on every coordinate. Written out here: at the truth the Sampson residual of a
    /// correspondence moves by `rᵢ' = ⟨dF, p̃2 p̃1ᵀ⟩ / dᵢ` (`dᵢ` its denominator, the numerator
    /// being 0), so in an orthonormal basis `B` of the tangent space
    /// `{dF : ⟨F, dF⟩ = 0, u₃ᵀ dF v₃ = 0}` the information is `Σᵢ aᵢaᵢᵀ / σ²`,
    /// `aᵢ = Bᵀ vec(p̃2 p̃1ᵀ) / dᵢ`, and the error is `e = Bᵀ vec(±F̂/|F̂| − F)`. Returns
    /// `(eᵀ Σ_CRB⁻¹ e, eᵀ Σ_8pt⁻¹ e)`, the second against the 8-point's own first-order
    /// covariance.
    fn fundamental_chi2(
        f_true: &Matrix3<f64>,
        f_est: &Matrix3<f64>,
        c1: &[Vector2<f64>],
        c2: &[Vector2<f64>],
        sigma: f64,
    ) -> (f64, f64) {
        use super::super::essential::tests::eight_point_covariance;
        use nalgebra::{SMatrix, SVector};
        let f = f_true / f_true.norm();
        let svd = f.svd(true, true);
        let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
        let k = (0..3)
            .min_by(|a, b| svd.singular_values[*a].total_cmp(&svd.singular_values[*b]))
            .unwrap();
        let null = u.column(k) * vt.row(k);
        // Row-major, as `eight_point_covariance` returns its covariance.
        let vec9 = |m: &Matrix3<f64>| SVector::<f64, 9>::from_row_slice(m.transpose().as_slice());
        let (c_f, c_null) = (vec9(&f), vec9(&null.into_owned()));
        let projector =
            SMatrix::<f64, 9, 9>::identity() - c_f * c_f.transpose() - c_null * c_null.transpose();
        let eig = projector.symmetric_eigen();
        let cols: Vec<SVector<f64, 9>> = (0..9)
            .filter(|&i| eig.eigenvalues[i] > 0.5)
            .map(|i| eig.eigenvectors.column(i).into_owned())
            .collect();
        assert_eq!(cols.len(), 7);
        let basis = SMatrix::<f64, 9, 7>::from_columns(&cols);
        let mut info = SMatrix::<f64, 7, 7>::zeros();
        for (p1, p2) in c1.iter().zip(c2) {
            let (a, b) = (Vector3::new(p1.x, p1.y, 1.0), Vector3::new(p2.x, p2.y, 1.0));
            let (fa, ftb) = (f * a, f.transpose() * b);
            let d = (fa.x * fa.x + fa.y * fa.y + ftb.x * ftb.x + ftb.y * ftb.y).sqrt();
            let ai = basis.transpose() * vec9(&(b * a.transpose())) / d;
            info += ai * ai.transpose() / (sigma * sigma);
        }
        let est = f_est / f_est.norm();
        let est = if (est - f).norm() < (est + f).norm() {
            est
        } else {
            -est
        };
        let e = basis.transpose() * vec9(&(est - f));
        // The 8-point's own first-order covariance: `F = T2ᵀ F̂ T1 = s F_unit`, so the unit
        // error is `Bᵀ δ(T2ᵀ F̂ T1) / s` (the rank-2 projection is, to first order, the
        // orthogonal projection onto the tangent space that `B` spans).
        let (cov, f_denorm) = eight_point_covariance(&f, c1, c2, sigma);
        let scale = f_denorm.dot(&f);
        let g = basis.transpose() / scale;
        let own = g * cov * g.transpose();
        let own_chi2 = (e.transpose() * own.try_inverse().unwrap() * e)[0];
        ((e.transpose() * info * e)[0], own_chi2)
    }

    #[test]
    fn fundamental_error_against_the_cramer_rao_bound() {
        use factorgraph::stats::chi2_quantile;
        let trials = 100;
        let mut rms = Vec::new();
        // 0.1 and 0.2 px: the first-order regime of the 8-point in pixels (measured χ²/k
        // against its own covariance 0.988 at 0.02 px, 0.999 at 0.1 px, then 1.11 at 0.5 px and
        // 1.23 at 1 px, where the second-order bias of the algebraic estimate shows).
        for sigma in [0.1, 0.2] {
            let mut r = rng(62);
            let (mut chi2, mut chi2_own, mut acc) = (0.0, 0.0, 0.0);
            for _ in 0..trials {
                let pts = scene_points(&mut r, 100);
                // The same scene noise-free (clone of the generator: noise draws come after
                // the scene's).
                let (_, _, c1, c2) = pixel_scene(&mut r.clone(), &pts, 0.0);
                let (f_true, t21, p1, p2) = pixel_scene(&mut r, &pts, sigma);
                let f = fundamental_8point(&zip(&p1, &p2)).unwrap();
                let (crb, own) = fundamental_chi2(&f_true, &f, &c1, &c2, sigma);
                chi2 += crb;
                chi2_own += own;
                // RMS epipolar (Sampson) error of fresh noise-free correspondences, reported.
                let test_pts = scene_points(&mut r, 50);
                let mut e = 0.0;
                for p in &test_pts {
                    let (a, b) = (pixel(&k(), &Se3::identity(), p), pixel(&k(), &t21, p));
                    e += sampson_distance_fundamental(&f, &a, &b).powi(2);
                }
                acc += (e / test_pts.len() as f64).sqrt();
            }
            rms.push(acc / trials as f64);
            let dof = 7 * trials;
            println!(
                "MEASURE F σ={sigma} px: χ²/k {:.4} (own first-order covariance {:.4}); fresh-point epipolar rms {:.4} px (ML first order ≈ σ√(7/n) = {:.4})",
                chi2 / dof as f64,
                chi2_own / dof as f64,
                acc / trials as f64,
                sigma * (7.0f64 / 100.0).sqrt()
            );
            // The normalised 8-point F is consistent, so its 7-dof error whitened by the
            // Cramér–Rao bound cannot go below the χ²₇ₙ lower quantile (measured χ²/k ≈ 2.5:
            // the algebraic error and the Frobenius rank-2 projection are not the ML choices).
            let (lo, hi) = (chi2_quantile(dof, 0.001), chi2_quantile(dof, 0.999));
            assert!(chi2 > lo, "F χ² {chi2} below the Cramér–Rao bound {lo}");
            // Against the algorithm's own first-order covariance (derived from its definition
            // in `eight_point_covariance`, not from running it): the two-sided χ² window.
            assert!(
                chi2_own > lo && chi2_own < hi,
                "F χ² against its first-order covariance {chi2_own} not in [{lo}, {hi}]"
            );
        }
        // Linear in the noise (same draws, scaled): the error doubles to first order.
        let ratio = rms[1] / rms[0];
        assert!((ratio - 2.0).abs() < 0.05, "{rms:?} {ratio}");
    }

    #[test]
    fn fundamental_reports_planar_scene_and_too_few_points() {
        let mut r = rng(63);
        let plane: Vec<_> = scene_points(&mut r, 20)
            .iter()
            .map(|p| Vector3::new(p.x, p.y, 6.0 - 0.3 * p.y))
            .collect();
        let (_, _, p1, p2) = pixel_scene(&mut r, &plane, 0.0);
        assert!(matches!(
            fundamental_8point(&zip(&p1, &p2)),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            fundamental_8point(&zip(&p1[..7], &p2[..7])),
            Err(GeometryError::NotEnoughData { needed: 8, got: 7 })
        ));
        let same = vec![Vector2::new(1.0, 2.0); 10];
        assert!(matches!(
            fundamental_8point(&zip(&same, &same)),
            Err(GeometryError::Degenerate(_))
        ));
    }
}
