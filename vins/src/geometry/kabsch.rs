//! Kabsch / Umeyama alignment of two 3-D point sets.
//!
//! Given corresponding points `src_i`, `dst_i`, find the similarity
//! `dst_i ≈ s R src_i + t` minimising `Σ |dst_i − (s R src_i + t)|²`
//! (Umeyama 1991, "Least-squares estimation of transformation parameters between two point
//! patterns"):
//!
//! ```text
//! μ_s = mean(src), μ_d = mean(dst), σ_s² = mean |src_i − μ_s|²
//! Σ   = (1/n) Σ (dst_i − μ_d)(src_i − μ_s)ᵀ = U D Vᵀ
//! S   = diag(1, 1, sign(det U · det V))          (reflection fix)
//! R   = U S Vᵀ,   s = tr(D S) / σ_s²  (s = 1 for Kabsch),   t = μ_d − s R μ_s
//! ```
//!
//! The resulting [`Sim3`] maps the **source frame into the destination frame**.

use super::error::{GeometryError, Result};
use super::linalg::svd3;
use super::pose::is_finite3;
use factorgraph::lie::Sim3;
use nalgebra::{Matrix3, Vector3};

/// Relative threshold on the singular values of the cross-covariance below which the
/// configuration is considered degenerate (collinear / coincident points).
const DEGENERACY_TOL: f64 = 1e-10;

/// Rigid alignment (Kabsch): `dst ≈ R src + t`, scale fixed to 1.
///
/// Errors: [`GeometryError::NotEnoughData`] for fewer than 3 pairs,
/// [`GeometryError::LengthMismatch`], [`GeometryError::InvalidInput`] for non-finite input and
/// [`GeometryError::Degenerate`] for collinear or coincident points (rotation about the line
/// is unobservable). Coplanar point sets are fine.
pub fn kabsch(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Result<Sim3> {
    umeyama(src, dst, false)
}

/// Umeyama alignment: `dst ≈ s R src + t`, with the scale `s` estimated when `with_scale`
/// is `true` (otherwise `s = 1`, i.e. [`kabsch`]). Same errors as [`kabsch`].
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>], with_scale: bool) -> Result<Sim3> {
    let weights = vec![1.0; src.len()];
    weighted_umeyama(src, dst, &weights, with_scale)
}

/// Weighted Umeyama alignment minimising `Σ w_i |dst_i − (s R src_i + t)|²` (weights
/// `w_i ≥ 0`, not all zero). Same errors as [`kabsch`].
pub fn weighted_umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: &[f64],
    with_scale: bool,
) -> Result<Sim3> {
    if src.len() != dst.len() {
        return Err(GeometryError::LengthMismatch {
            left: src.len(),
            right: dst.len(),
        });
    }
    if weights.len() != src.len() {
        return Err(GeometryError::LengthMismatch {
            left: src.len(),
            right: weights.len(),
        });
    }
    if src.len() < 3 {
        return Err(GeometryError::NotEnoughData {
            needed: 3,
            got: src.len(),
        });
    }
    if !src.iter().chain(dst).all(is_finite3) {
        return Err(GeometryError::InvalidInput("non-finite point"));
    }
    if !weights.iter().all(|w| w.is_finite() && *w >= 0.0) {
        return Err(GeometryError::InvalidInput(
            "weights must be finite and non-negative",
        ));
    }
    let wsum: f64 = weights.iter().sum();
    if wsum <= 0.0 {
        return Err(GeometryError::InvalidInput("all weights are zero"));
    }
    let mut mu_s = Vector3::zeros();
    let mut mu_d = Vector3::zeros();
    for ((s, d), w) in src.iter().zip(dst).zip(weights) {
        mu_s += *w * s;
        mu_d += *w * d;
    }
    mu_s /= wsum;
    mu_d /= wsum;
    let mut sigma = Matrix3::zeros();
    let mut var_s = 0.0;
    let mut var_d = 0.0;
    for ((s, d), w) in src.iter().zip(dst).zip(weights) {
        let (cs, cd) = (s - mu_s, d - mu_d);
        sigma += *w * cd * cs.transpose();
        var_s += *w * cs.norm_squared();
        var_d += *w * cd.norm_squared();
    }
    sigma /= wsum;
    var_s /= wsum;
    var_d /= wsum;
    if var_s <= f64::MIN_POSITIVE || var_d <= f64::MIN_POSITIVE {
        return Err(GeometryError::Degenerate("coincident points"));
    }
    let (u, d, v) = svd3(&sigma)?;
    // Rank ≥ 2 is required: σ₂ relative to the point spread of both sets.
    if d[1] <= DEGENERACY_TOL * (var_s * var_d).sqrt() {
        return Err(GeometryError::Degenerate("collinear points"));
    }
    let mut s_fix = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v.determinant() < 0.0 {
        s_fix.z = -1.0;
    }
    let rotation = u * Matrix3::from_diagonal(&s_fix) * v.transpose();
    let scale = if with_scale {
        d.component_mul(&s_fix).sum() / var_s
    } else {
        1.0
    };
    let translation = mu_d - scale * (rotation * mu_s);
    Ok(Sim3::from_matrix_parts(rotation, translation, scale))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::gauss;
    use super::*;
    use factorgraph::lie::exp_so3_matrix;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cloud(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.5..3.0),
                )
            })
            .collect()
    }

    #[test]
    fn kabsch_and_umeyama_recover_truth_noise_free() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r = exp_so3_matrix(&Vector3::new(0.4, -1.1, 2.0));
        let t = Vector3::new(3.0, -1.0, 0.5);
        let src = cloud(&mut rng, 50);
        let dst: Vec<_> = src.iter().map(|p| r * p + t).collect();
        let k = kabsch(&src, &dst).unwrap();
        assert!(
            (k.rotation_matrix() - r).norm() < 1e-12,
            "{}",
            (k.rotation_matrix() - r).norm()
        );
        assert!((k.translation - t).norm() < 1e-12);
        assert_eq!(k.scale, 1.0);
        // Umeyama with scale 2.5
        let dst_s: Vec<_> = src.iter().map(|p| 2.5 * (r * p) + t).collect();
        let u = umeyama(&src, &dst_s, true).unwrap();
        assert!((u.scale - 2.5).abs() < 1e-12);
        assert!((u.rotation_matrix() - r).norm() < 1e-12);
        assert!((u.translation - t).norm() < 1e-11);
        assert!(u.rms(&src, &dst_s) < 1e-12);
        // Minimal: three points; coplanar sets are fine and the reflection fix keeps det = +1.
        let k3 = kabsch(&src[..3], &dst[..3]).unwrap();
        assert!((k3.rotation_matrix() - r).norm() < 1e-10);
        assert!((k3.rotation_matrix().determinant() - 1.0).abs() < 1e-12);
        let planar: Vec<_> = src.iter().map(|p| Vector3::new(p.x, p.y, 0.0)).collect();
        let planar_dst: Vec<_> = planar.iter().map(|p| r * p + t).collect();
        let kp = kabsch(&planar, &planar_dst).unwrap();
        assert!((kp.rotation_matrix() - r).norm() < 1e-12);
    }

    #[test]
    fn kabsch_error_grows_with_noise() {
        let r = exp_so3_matrix(&Vector3::new(-0.3, 0.2, 0.9));
        let t = Vector3::new(0.1, 0.2, 0.3);
        let mut errs = Vec::new();
        for sigma in [1e-3, 1e-2] {
            // Average over trials so that the ratio is stable.
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let mut e = 0.0;
            for _ in 0..20 {
                let src = cloud(&mut rng, 100);
                let dst: Vec<_> = src
                    .iter()
                    .map(|p| {
                        r * p
                            + t
                            + sigma
                                * Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng))
                    })
                    .collect();
                let k = kabsch(&src, &dst).unwrap();
                e += factorgraph::lie::rotation_angle(&(k.rotation_matrix().transpose() * r));
            }
            errs.push(e / 20.0);
        }
        println!("MEASURE kabsch rot err (rad) sigma 1e-3/1e-2: {errs:?}");
        let ratio = errs[1] / errs[0];
        assert!(errs[0] > 1e-5 && errs[0] < 1e-3, "{errs:?}");
        assert!((ratio - 10.0).abs() < 3.0, "ratio {ratio}");
    }

    #[test]
    fn kabsch_reports_degenerate_inputs() {
        let line: Vec<_> = (0..10)
            .map(|i| Vector3::new(1.0, 2.0, 3.0) * i as f64)
            .collect();
        let r = exp_so3_matrix(&Vector3::new(0.1, 0.2, 0.3));
        let line_dst: Vec<_> = line.iter().map(|p| r * p).collect();
        assert_eq!(
            kabsch(&line, &line_dst),
            Err(GeometryError::Degenerate("collinear points"))
        );
        let two = [Vector3::zeros(), Vector3::x()];
        assert_eq!(
            kabsch(&two, &two),
            Err(GeometryError::NotEnoughData { needed: 3, got: 2 })
        );
        let same = [Vector3::x(); 4];
        assert!(matches!(
            kabsch(&same, &same),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            kabsch(&line[..4], &line[..3]),
            Err(GeometryError::LengthMismatch { .. })
        ));
        let mut bad = line_dst.clone();
        bad[0].x = f64::NAN;
        assert!(matches!(
            kabsch(&line, &bad),
            Err(GeometryError::InvalidInput(_))
        ));
    }
}
