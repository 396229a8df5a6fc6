//! Homography-versus-essential model selection for two-view initialisation, scored as
//! ORB-SLAM's initialiser does (Mur-Artal et al. 2015, §IV).
//!
//! With correspondences `(x1, x2)` in normalised coordinates, noise `σ` (normalised units,
//! `σ_px / f`), and `Γ = 5.991` (χ²₂ at 95 %):
//!
//! ```text
//! S_H = Σ ρ(d²(x2, H x1)/σ², 5.991) + ρ(d²(x1, H⁻¹ x2)/σ², 5.991)     (transfer errors)
//! S_E = Σ ρ(d²(x2, E x1)/σ², 3.841) + ρ(d²(x1, Eᵀ x2)/σ², 3.841)     (point–line distances)
//! ρ(d², T) = Γ − d²  if d² < T,  else 0
//! R_H = S_H / (S_H + S_E)
//! ```
//!
//! and the homography is chosen when `R_H > 0.40` (planar or low-parallax scenes), the
//! essential matrix otherwise.

use super::correspondences::PointPair;
use super::error::{GeometryError, Result};
use super::homography::homography_transfer_error;
use nalgebra::{Matrix3, Vector2, Vector3};

/// `χ²₂(0.95)`, the score offset and the homography's inlier bound.
const CHI2_2DOF: f64 = 5.991;
/// `χ²₁(0.95)`, the epipolar inlier bound (a point–line distance has one degree of freedom).
const CHI2_1DOF: f64 = 3.841;

/// The model chosen by [`select_two_view_model`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwoViewModel {
    /// Planar or low-parallax scene: initialise from the homography.
    Homography,
    /// General scene: initialise from the essential matrix.
    Essential,
}

/// Scores and the decision of [`select_two_view_model`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSelection {
    /// The chosen model.
    pub model: TwoViewModel,
    /// `S_H`.
    pub homography_score: f64,
    /// `S_E`.
    pub essential_score: f64,
    /// `R_H = S_H / (S_H + S_E)`.
    pub ratio: f64,
}

fn score(d2: f64, bound: f64) -> f64 {
    if d2 < bound {
        CHI2_2DOF - d2
    } else {
        0.0
    }
}

/// Squared distance of `x` to the line `l` (homogeneous), `+∞` for a degenerate line.
fn line_distance2(l: &Vector3<f64>, x: &Vector2<f64>) -> f64 {
    let n2 = l.x * l.x + l.y * l.y;
    if !(n2 > 0.0) {
        return f64::INFINITY;
    }
    let r = l.x * x.x + l.y * x.y + l.z;
    r * r / n2
}

/// Chooses between a homography `h` (`x2 ~ H x1`) and an essential matrix `e`
/// (`x2ᵀ E x1 = 0`) fitted to the same normalised correspondences [`PointPair`] `(x1, x2)`
/// (see the module docs).
///
/// Errors: no correspondence, `σ ≤ 0`, a singular `h`, or both scores zero
/// (neither model explains any correspondence: [`GeometryError::NoSolution`]).
pub fn select_two_view_model(
    pairs: &[PointPair],
    h: &Matrix3<f64>,
    e: &Matrix3<f64>,
    sigma: f64,
) -> Result<ModelSelection> {
    if pairs.is_empty() {
        return Err(GeometryError::NotEnoughData { needed: 1, got: 0 });
    }
    if !(sigma > 0.0 && sigma.is_finite()) {
        return Err(GeometryError::InvalidInput("sigma must be finite and > 0"));
    }
    let h_inv = h
        .try_inverse()
        .ok_or(GeometryError::Degenerate("singular homography"))?;
    let inv_s2 = 1.0 / (sigma * sigma);
    let (mut s_h, mut s_e) = (0.0, 0.0);
    for (a, b) in pairs {
        s_h += score(
            homography_transfer_error(h, a, b).powi(2) * inv_s2,
            CHI2_2DOF,
        );
        s_h += score(
            homography_transfer_error(&h_inv, b, a).powi(2) * inv_s2,
            CHI2_2DOF,
        );
        let p = Vector3::new(a.x, a.y, 1.0);
        let q = Vector3::new(b.x, b.y, 1.0);
        s_e += score(line_distance2(&(e * p), b) * inv_s2, CHI2_1DOF);
        s_e += score(line_distance2(&(e.transpose() * q), a) * inv_s2, CHI2_1DOF);
    }
    if !(s_h + s_e > 0.0) {
        return Err(GeometryError::NoSolution);
    }
    let ratio = s_h / (s_h + s_e);
    Ok(ModelSelection {
        model: if ratio > 0.40 {
            TwoViewModel::Homography
        } else {
            TwoViewModel::Essential
        },
        homography_score: s_h,
        essential_score: s_e,
        ratio,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::correspondences::zip;
    use super::super::essential::{essential_8point, essential_from_pose};
    use super::super::homography::homography_dlt;
    use super::*;
    use factorgraph::lie::{exp_so3_matrix, Se3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn views(planar: bool, seed: u64) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Se3) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sigma = 1.0 / 460.0;
        let noise = Normal::new(0.0, sigma).unwrap();
        let t21 = Se3::from_matrix_parts(
            exp_so3_matrix(&Vector3::new(0.02, -0.05, 0.01)),
            Vector3::new(0.4, 0.05, 0.02),
        );
        let (mut x1, mut x2) = (Vec::new(), Vec::new());
        while x1.len() < 150 {
            let ray = Vector3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.4..0.4),
                1.0,
            );
            let depth = if planar {
                4.0
            } else {
                rng.random_range(2.0..12.0)
            };
            let p1 = ray * depth;
            let p2 = t21.transform_point(&p1);
            x1.push(Vector2::new(p1.x / p1.z, p1.y / p1.z));
            x2.push(Vector2::new(
                p2.x / p2.z + noise.sample(&mut rng),
                p2.y / p2.z + noise.sample(&mut rng),
            ));
        }
        (x1, x2, t21)
    }

    fn hom(x: &[Vector2<f64>]) -> Vec<Vector3<f64>> {
        x.iter().map(|p| Vector3::new(p.x, p.y, 1.0)).collect()
    }

    #[test]
    fn planar_scenes_choose_the_homography_and_general_scenes_the_essential() {
        let sigma = 1.0 / 460.0;
        for seed in 0..5 {
            let (x1, x2, t21) = views(true, seed);
            let h = homography_dlt(&zip(&x1, &x2)).unwrap();
            // The true E fits a planar scene too; the homography still wins (more constraint).
            let e = essential_from_pose(&t21);
            let sel = select_two_view_model(&zip(&x1, &x2), &h, &e, sigma).unwrap();
            assert_eq!(sel.model, TwoViewModel::Homography, "{sel:?}");

            let (x1, x2, _) = views(false, seed + 100);
            let h = homography_dlt(&zip(&x1, &x2)).unwrap();
            let e =
                essential_8point(&hom(&x1).into_iter().zip(hom(&x2)).collect::<Vec<_>>()).unwrap();
            let sel = select_two_view_model(&zip(&x1, &x2), &h, &e, sigma).unwrap();
            assert_eq!(sel.model, TwoViewModel::Essential, "{sel:?}");
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let x = vec![(Vector2::new(0.0, 0.0), Vector2::new(0.0, 0.0))];
        let i = Matrix3::identity();
        assert!(select_two_view_model(&[], &i, &i, 1.0).is_err());
        assert!(select_two_view_model(&x, &i, &i, 0.0).is_err());
        assert!(select_two_view_model(&x, &Matrix3::zeros(), &i, 1.0).is_err());
    }
}
